"""The step guard: non-finite and runaway steps are rolled back and their cause is named and undone."""

import math

import numpy as np
import pytest

from flowsim_core import guard as gd
from flowsim_core import stability as st
from flowsim_core.params import ParamError
from flowsim_core.scenes import load_scene
from flowsim_core.simulation import Simulation

TINY = """
[scene]
name = "tiny"
dimension = 2
models = ["water"]

[domain]
lower = [0.0, -0.1]
upper = [0.4, 0.1]
open = ["x+"]

[water]
spacing = 0.02
radius = 0.05
alpha = 0.02
beta = 0.3
dt = 0.002
budget = 2000

[[water.block]]
lower = [0.0, -0.1]
upper = [0.2, 0.1]
velocity = [1.0, 0.0]

[[water.emitter]]
lower = [0.0, -0.1]
upper = [0.04, 0.1]
velocity = [1.0, 0.0]
"""


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return load_scene(str(path))


def test_characteristic_speed_from_emitters_and_gravity(tiny):
    assert gd.characteristic_speed(tiny) == pytest.approx(1.0)
    falling = tiny.with_overrides(["water.gravity=[0.0, -10.0]"])
    # free fall over the 0.2 m height beats the 1 m/s inflow: sqrt(10 * 0.2)
    assert gd.characteristic_speed(falling) == pytest.approx(math.sqrt(2.0))
    still = tiny.with_overrides(["water.emitter=[]", "water.block.0.velocity=[0.0, 0.0]"])
    assert gd.characteristic_speed(still) == pytest.approx(0.2)  # the smallest extent, per second


def test_characteristic_speed_of_stream_3d_uses_tilted_gravity():
    scene = load_scene("stream-3d")
    g = np.asarray(scene.water.gravity)
    extent = np.subtract(scene.domain.upper, scene.domain.lower)
    height = abs(extent @ g) / np.linalg.norm(g)
    assert gd.characteristic_speed(scene) == pytest.approx(max(1.0, math.sqrt(np.linalg.norm(g) * height)))


def test_lookup_param_reads_checked_values_and_defaults(tiny):
    assert gd.lookup_param(tiny, "water.alpha") == 0.02
    assert gd.lookup_param(tiny, "water.gamma") == 4.6  # a default
    assert gd.lookup_param(tiny, "water.gravity") == (0.0, 0.0)
    assert gd.lookup_param(tiny, "water.nonsense") is None
    assert gd.lookup_param(tiny, "smoke.dissipation") is None


def test_good_steps_pass_through(tiny):
    sim = Simulation(tiny, seed=1)
    guard = gd.Guard(sim)
    for _ in range(5):
        assert guard.step() is None
    assert sim.step_count == 5 and not guard.events


def test_runaway_after_a_change_is_rolled_back_and_the_change_undone(tiny):
    sim = Simulation(tiny, seed=1)
    guard = gd.Guard(sim)
    for _ in range(3):
        assert guard.step() is None
    before = sim.water.positions.copy(), sim.water.ids.copy()
    guard.set_param("water.alpha", 50.0)  # 2500x: the first step throws particles at ~100 m/s
    event = guard.step()
    assert event is not None
    assert event.reason in ("runaway", "non-finite")
    assert event.cause.key == "water.alpha" and event.cause.previous == 0.02 and event.reverted
    assert "water.alpha" in event.message and "rolled back to step 3" in event.message
    assert sim.step_count == 3 and sim.scene.water.alpha == 0.02
    np.testing.assert_array_equal(sim.water.ids, before[1])
    np.testing.assert_array_equal(sim.water.positions, before[0])
    assert guard.step() is None  # the flow goes on with the setting put back


def test_non_finite_state_without_a_change_blames_the_scene(tiny, monkeypatch):
    sim = Simulation(tiny, seed=1)
    guard = gd.Guard(sim)
    guard.step()
    real_step = sim.step

    def poisoned():
        real_step()
        sim.water.velocities[0, 0] = np.nan

    monkeypatch.setattr(sim, "step", poisoned)
    event = guard.step()
    assert event.reason == "non-finite" and "water.velocities" in event.detail
    assert event.cause is None and not event.reverted
    assert "no setting had been changed" in event.message
    assert sim.step_count == 1 and np.isfinite(sim.water.velocities).all()


def test_a_step_that_raises_is_rolled_back(tiny, monkeypatch):
    sim = Simulation(tiny, seed=1)
    guard = gd.Guard(sim)

    def broken():
        sim.step_count += 1
        raise RuntimeError("neighbour grid\noverflow")

    monkeypatch.setattr(sim, "step", broken)
    event = guard.step()
    assert event.reason == "error" and "RuntimeError: neighbour grid overflow" in event.detail
    assert sim.step_count == 0


def test_bad_value_changes_nothing(tiny):
    sim = Simulation(tiny, seed=1)
    guard = gd.Guard(sim)
    with pytest.raises(ParamError):
        guard.set_param("water.beta", 7.0)
    assert guard.last_change is None and sim.scene.water.beta == 0.3


def test_snapshots_every_k_steps_roll_back_further(tiny, monkeypatch):
    sim = Simulation(tiny, seed=1)
    guard = gd.Guard(sim, every=4)
    for _ in range(6):
        guard.step()
    real_step = sim.step

    def poisoned():
        real_step()
        sim.water.positions[0, 1] = np.inf

    monkeypatch.setattr(sim, "step", poisoned)
    guard.step()
    assert sim.step_count == 4


def test_reset_clears_the_blame(tiny):
    sim = Simulation(tiny, seed=1)
    guard = gd.Guard(sim)
    guard.set_param("water.alpha", 0.03)
    guard.step()
    guard.reset()
    assert sim.step_count == 0 and guard.last_change is None


def test_smoke_scenes_pass_the_guard_with_their_unmoved_particles():
    # smoke's velocity is NaN by design until a particle has moved: not a blow-up
    sim = Simulation(load_scene("cigarette"), seed=2)
    guard = gd.Guard(sim)
    for _ in range(30):
        assert guard.step() is None
    assert np.isnan(sim.smoke.velocity).any() or len(sim.smoke.positions) > 0
    assert gd.lookup_param(sim.scene, "scene.dt") == sim.scene.dt


@pytest.mark.parametrize("model", ["smoke", "fire"])
def test_every_eddy_field_is_checked(model, monkeypatch):
    # the flame has two eddy fields, [fire.eddies] and [smoke.eddies]: a NaN in either is caught
    sim = Simulation(load_scene("flame", ["smoke.eddies.initial=2"]), seed=3)
    guard = gd.Guard(sim)
    assert guard.step() is None
    eddies = getattr(sim, model).eddies
    assert eddies.count > 0
    good = eddies.omega.copy()
    real_step = sim.step

    def poisoned():
        real_step()
        getattr(sim, model).eddies.omega[0] = np.nan

    monkeypatch.setattr(sim, "step", poisoned)
    event = guard.step()
    assert event is not None and event.reason == "non-finite"
    assert f"{model}.eddies.omega has 1 non-finite values" in event.detail
    assert sim.step_count == 1  # rolled back
    np.testing.assert_array_equal(getattr(sim, model).eddies.omega, good)


# ----------------------------------------------------------------------------------------------
# The energy check: water that heats past all the energy its scene could free (stability's bound)


def test_water_heated_past_the_energy_bound_but_under_the_speed_limit_is_rolled_back(tiny):
    sim = Simulation(tiny)
    guard = gd.Guard(sim)
    assert guard.step() is None
    bound = st.specific_energy_bound(tiny)

    def boil():  # every particle at the speed whose KE is 3x the bound: 2.4x U, far under 50 U
        sim.water.velocities[:] = 0.0
        sim.water.velocities[:, 1] = math.sqrt(2 * 3.0 * bound)
        sim.step_count += 1
    sim.step = boil
    event = guard.step()
    assert event is not None and event.reason == "runaway" and "3x the most the scene can free" in event.message
    assert math.sqrt(2 * 3.0 * bound) < guard.speed_limit  # the speed check alone would have let it pass
    assert gd.energy_ratio(sim) < 1.0  # rolled back to the sound state


def test_the_emitters_zone_is_left_out_of_the_mean(tiny):
    sim = Simulation(tiny)
    sim.step()
    ratio = gd.energy_ratio(sim)
    zone = np.all((sim.water.positions >= [0.0, -0.1]) & (sim.water.positions <= [0.04, 0.1]), axis=1)
    assert zone.any() and not zone.all()
    sim.water.velocities[zone] *= 100.0  # what PBF's wall push on a fresh layer reads as (the docstring)
    assert gd.energy_ratio(sim) == ratio  # the emitter sets their velocity: not the flow's energy


def test_pbf_inflows_first_layers_do_not_trip_the_guard():
    # inflow-both-sides under PBF: the step after each of the first layers, the wall's push within
    # the skin reads as 9 m/s on the whole new layer (81x the inflow's energy: the mean over all
    # particles tripped the check); leaving the emitters' zones out, the free water moves at the
    # inflow's speed
    scene = load_scene("inflow-both-sides", ['water.method="pbf"'])
    sim = Simulation(scene)
    guard = gd.Guard(sim)
    for _ in range(40):  # (test_the_emitters_zone_is_left_out_of_the_mean holds the rule without PBF)
        assert guard.step() is None
        # the bound is the inflow's head v^2, so free water at the inflow's speed reads 0.5
        assert gd.energy_ratio(sim) <= 0.5 + 1e-9


@pytest.mark.parametrize("name, quality, method, steps, closed", [
    ("dam-break-2d", "balanced", "paper", 200, True),  # a closed box under gravity: the bound holds as it is
    ("inflow-both-sides", "draft", "paper", 150, False),  # its peak, 1.09x, at step 109 (the full run's too)
    ("inflow-both-sides", "draft", "pbf", 60, False),  # PBF's emission kick, then free water at 1.41x the inflow
    ("channel-circle", "draft", "pbf", 60, False),  # an inflow squeezed past an obstacle
])
def test_shipped_scenes_never_trip_the_energy_check(name, quality, method, steps, closed):
    # as `flowsim run` steps them (cli.check_run: check_state at the run's speed limit after each
    # step). Every shipped scene's full run (min(its steps, 2000), draft and balanced, both methods)
    # was checked the same way by hand; these are the short runs that meet each source of heat
    from flowsim_core.scenes import speed_limit

    scene = load_scene(name, [f'water.method="{method}"'], quality=quality)
    sim = Simulation(scene)
    peak = 0.0
    for _ in range(steps):
        lost = gd.lost_paths(sim)
        sim.step()
        assert gd.check_state(sim, speed_limit(scene.domain, sim.dt), lost) is None
        peak = max(peak, gd.energy_ratio(sim))
    assert 0.0 < peak < st.ENERGY_FACTOR
    if closed:  # energy conservation (viscosity only removes energy): no factor needed
        assert peak < 1.0


def test_the_energy_bound_the_guard_keeps_is_the_scenes_as_it_stands():
    # the guard keeps the bound between steps (guard.energy_bound); it must be the one the scene
    # and its obstacles give now: after a live edit (a new scene) and after an obstacle moves into
    # the inflow's way (a narrower section: a faster inflow, stability.inflow_speed)
    sim = Simulation(load_scene("channel-circle", quality="draft"))
    first = gd.energy_bound(sim)
    assert first == st.specific_energy_bound(sim.scene, sim.obstacles)
    sim.set_param("water.emitter.0.velocity", [2.0, 0.0])
    assert gd.energy_bound(sim) == st.specific_energy_bound(sim.scene, sim.obstacles) > first
    edited = gd.energy_bound(sim)
    sim.obstacles[0].set_pose(scale=3.0)
    assert gd.energy_bound(sim) == st.specific_energy_bound(sim.scene, sim.obstacles) > edited
