"""Parameter specs and the physical bounds of every setting (flowsim_core.params and the models'
Spec tables): each value past its bound is refused in one short line naming it, and the bounds a
scene derives from its own size and step (scenes.check_speeds, water's budget, settling and
emitter checks) are checked by arithmetic, before anything is built."""

import math

import numpy as np
import pytest

from flowsim_core import params as pm
from flowsim_core.eddies import MAX_EDDIES
from flowsim_core.params import ParamError, Spec
from flowsim_core.scenes import MAX_OBSTACLES, load_scene, scene_names, speed_limit
from flowsim_core.water import MAX_LAYERS_PER_STEP, Box, lattice_count, lattice_points


def refused(scene, *overrides):
    with pytest.raises(ParamError) as info:
        load_scene(scene, list(overrides))
    message = str(info.value)
    assert len(message.splitlines()) == 1 and len(message) < 400, message
    return message


# ------------------------------------------------------------------------------------------------
# Spec itself


def test_a_vector_magnitude_bound_is_checked_once_at_load():
    spec = Spec("vector", "m/s", "", norm_hi=10.0)
    assert spec.coerce("v", [6.0, 8.0], 2) == (6.0, 8.0)  # |v| = 10: on the bound
    with pytest.raises(ParamError, match=r"v: \|v\| = 10.08 m/s is out of range \(must be <= 10 m/s\)"):
        spec.coerce("v", [6.0, 8.1], 2)
    # each component is finite and small, but together they are not: hypot does not overflow
    with pytest.raises(ParamError, match="out of range"):
        Spec("vector", "m/s", "", norm_hi=1e300).coerce("v", [1e300, 1e300], 2)


def test_an_integer_too_big_for_a_float_is_out_of_range_not_an_overflow():
    big = int("1" * 400)  # int has no such limit; float() of it raises OverflowError
    with pytest.raises(ParamError, match=r"x: an integer of about 400 digits is out of range"):
        Spec("float", "m", "").coerce("x", big)
    with pytest.raises(ParamError, match=r"n: an integer of about 400 digits is out of range \(must be <= 10 "):
        Spec("int", "", "", hi=10).coerce("n", big)


def test_error_messages_stay_short_whatever_was_typed():
    with pytest.raises(ParamError) as info:
        Spec("str", "", "", choices=("a", "b")).coerce("k", "x" * 100_000)
    assert len(str(info.value)) < 120
    with pytest.raises(ParamError) as info:
        Spec("float", "m", "").coerce("k", list(range(100_000)))
    assert "a list of 100000 items" in str(info.value)
    assert pm.brief(10**5000 // 9) == "an integer of about 5000 digits"  # repr() itself would raise


# ------------------------------------------------------------------------------------------------
# the physical bounds of the models' settings


@pytest.mark.parametrize(
    "scene, override, message",
    [
        ("channel-circle", "water.gravity=[1e300, 0]", "water.gravity: |gravity| = 1e+300 m/s^2 is out of range"),
        ("channel-circle", "water.gravity=[0, -1000.1]", "water.gravity: |gravity| = 1000 m/s^2 is out of range"),
        ("channel-circle", "water.emitter.0.velocity=[1e300, 0]", "water.emitter[0].velocity: |velocity| = 1e+300"),
        ("channel-circle", "water.block.0.velocity=[0, 1e5]", "water.block[0].velocity: |velocity| = 1e+05"),
        ("channel-circle", "water.dt=1e-300", "water.dt: 1e-300 is out of range"),
        ("channel-circle", "water.spacing=1e-300", "water.spacing: 1e-300 is out of range"),
        ("channel-circle", "domain.upper=[1e300, 0.5]", "domain.upper[0]: 1e+300 is out of range"),
        ("channel-circle", "domain.upper=[1e-300, 0.5]", "domain: upper"),
        ("channel-circle", "obstacle.0.translate=[1e300, 0]", "obstacle[0].translate[0]: 1e+300 is out of range"),
        ("smoke-obstacle", "smoke.eddies.wind=[1e300, 0]", "smoke.eddies.wind: |wind| = 1e+300 m/s is out of range"),
        ("smoke-obstacle", "smoke.eddies.omega_max=1e300", "smoke.eddies.omega_max: 1e+300 is out of range"),
        ("smoke-obstacle", "smoke.eddies.max_eddies=1000000", "smoke.eddies.max_eddies: 1000000 is out of range"),
        ("smoke-obstacle", "smoke.source.0.amount=1e300", "smoke.source[0].amount: 1e+300 is out of range"),
        ("smoke-obstacle", "scene.dt=1e-300", "scene.dt: 1e-300 is out of range"),
        ("flame", "fire.emit_velocity=[0, 1e300]", "fire.emit_velocity: |emit_velocity| = 1e+300"),
        ("flame", "fire.pressure_coefficient=1e300", "fire.pressure_coefficient: 1e+300 is out of range"),
    ],
)
def test_a_setting_past_its_physical_bound_is_refused(scene, override, message):
    assert message in refused(scene, override)


@pytest.mark.parametrize(
    "scene, override, key",
    [
        ("channel-circle", "water.emitter.0.velocity=[1600, 0]", "water.emitter[0].velocity"),
        ("channel-circle", "water.block.0.velocity=[0, 1501]", "water.block[0].velocity"),
        ("smoke-obstacle", "smoke.eddies.wind=[251, 0]", "smoke.eddies.wind"),  # the limit: 4 m in a 16 ms step
        ("smoke-obstacle", "smoke.eddies.omega_max=1100", "smoke.eddies.omega_max"),  # rim speed 275 m/s
        ("flame", "fire.emit_velocity=[0, 100]", "fire.emit_velocity"),
    ],
)
def test_no_speed_a_scene_sets_may_cross_the_domain_in_one_step(scene, override, key):
    s = load_scene(scene)
    limit = speed_limit(s.domain, s.water.dt if s.water is not None else s.dt)
    message = refused(scene, override)
    assert message.startswith(f"{key}: ") and f"speed limit of {limit:.4g} m/s" in message


def test_every_shipped_scene_keeps_within_its_speed_limit():
    for name in scene_names():
        load_scene(name)  # check_speeds runs at every load: none may refuse a shipped scene


# ------------------------------------------------------------------------------------------------
# counted before anything is built


def test_lattice_count_is_the_lattice_points_length():
    for box, h in [(Box((0.0, -0.5), (3.0, 0.5), (0, 0)), 0.02), (Box((0.0, 0, 0), (0.8, 0.4, 0.05), (0, 0, 0)), 0.0117),
                   (Box((0.0, 0.0), (0.01, 1.0), (0, 0)), 0.02)]:
        assert lattice_count(box, h) == len(lattice_points(box, h))
    assert lattice_count(Box((0.0, 0.0, 0.0), (1e6, 1e6, 1e6), (0, 0, 0)), 1e-6) == 10**36  # counted, not built


def test_a_block_far_over_the_budget_is_refused_before_it_is_built():
    # 1000x the channel: 3000 m x 500.5 m / (0.025 m)^2 = 2.40e9 lattice points, 60 GB as the old list of tuples
    message = refused("channel-circle", "water.block.0.upper=[3000, 500]")
    assert message == ("water.block: the initial blocks' lattice holds 2.402e+09 points at spacing 0.025 m, "
                       "over water.budget = 7700")


def test_an_emitter_layer_over_the_budget_and_a_flood_of_layers_are_refused():
    # a layer across 1e6 m at h = 0.025 m: 4e7 points
    assert "water.emitter[0]: one inflow layer holds 4e+07 points" in refused(
        "channel-circle", "water.emitter.0.upper=[1e6, 1e6]")
    # within the speed limit (1500 m/s) but 1400 m/s x 0.0056 s / 0.002 m = 3920 layers a step
    message = refused("channel-circle", "water.spacing=0.002", "water.radius=0.005", "water.budget=5000000",
                      "water.emitter.0.velocity=[1400, 0]")
    assert message.startswith("water.emitter[0].velocity: |v| dt = 3920 spacings a step, over "
                              f"{MAX_LAYERS_PER_STEP}")


def test_settling_longer_than_its_bound_is_refused():
    message = refused("dam-break-2d", "water.settle_time=60", "water.dt=1e-6")
    assert message.startswith("water.settle_time: 60.0 s is 6e+07 steps")


def test_too_many_obstacles_and_eddies_are_refused():
    tables = "[" + ", ".join(['{mesh = "meshes/cylinder.stl"}'] * (MAX_OBSTACLES + 1)) + "]"
    assert refused("channel-circle", f"obstacle={tables}").startswith(f"obstacle: {MAX_OBSTACLES + 1} obstacles")
    assert "out of range" in refused("smoke-obstacle", f"smoke.eddies.initial={MAX_EDDIES + 1}")


def test_a_field_of_many_wide_eddies_lists_a_bounded_number_of_registrations():
    from flowsim_core.eddies import EddyParams, EddyState
    from flowsim_core.eddy_field import MAX_REGISTRATIONS, build_field, field_velocity_reference

    rng = np.random.default_rng(0)
    n = 2000
    radius = np.where(rng.random(n) < 0.5, 0.001, 0.5)  # small eddies set a fine grid, big ones fill it
    state = EddyState(centres=rng.random((n, 2)), radius=radius, omega=np.ones(n), age=np.ones(n),
                      strength=np.ones(n), fixed=np.zeros(n, bool), ids=np.arange(n))
    params = EddyParams(cutoff=4.0)
    field = build_field(state, params)
    assert field.registrations <= MAX_REGISTRATIONS
    points = rng.random((50, 2))
    exact = field_velocity_reference(points, state.centres, state.radius, state.omega, 4.0, params.wind)
    np.testing.assert_allclose(field.velocity(points), exact, rtol=1e-9, atol=1e-9)  # still the whole field
    assert math.isfinite(float(np.abs(exact).max()))
