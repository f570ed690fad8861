"""Fire particles: pressure, colours, going out, buoyancy, emission, smoke hook, determinism."""

import math

import numpy as np
import pytest

from flowsim_core.domain import Domain
from flowsim_core.eddies import EddyParams, FixedEddy
from flowsim_core.fire import (
    FIRE_SPECS,
    RED,
    WHITE,
    YELLOW,
    FireParams,
    fire_colours,
    init_fire,
    step_fire,
    take_extinguished,
)
from flowsim_core.params import ParamError
from flowsim_core.smoke import SmokeParams, add_smoke, init_smoke, step_smoke
from flowsim_core.smoke_kernels import repulsion_reference

DT = 1.0 / 60.0
ROOM = Domain((0.0, 0.0), (1.0, 1.5), ("y+",))
FUEL = dict(fuel_lower=(0.45, 0.02), fuel_upper=(0.55, 0.05))


def flame_params(**kw):
    eddies = EddyParams(initial=4, radius_min=0.02, radius_max=0.05, omega_min=2.0, omega_max=5.0, spawn_rate=0.2,
                        fixed=(FixedEddy((0.46, 0.2), 0.05, -2.0), FixedEddy((0.54, 0.2), 0.05, 2.0)))
    base = dict(FUEL, eddies=eddies)
    base.update(kw)
    return FireParams(**base)


def place(params, positions, velocities=None):
    """A fire state holding exactly these particles (the fuel is off: rate 0)."""
    state = init_fire(params, ROOM, np.random.default_rng(0))
    n = len(positions)
    state.positions = np.asarray(positions, float).reshape(n, 2)
    state.velocities = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float)
    state.pressure = np.zeros(n)
    state.age = np.zeros(n)
    state.ids = np.arange(n, dtype=np.int64)
    state.next_id = n
    return state


def test_colours_follow_the_pressure_thresholds():
    p = flame_params(extinguish_below=1.0, yellow_above=4.0, white_above=9.0)
    pressure = np.array([0.0, 3.999, 4.0, 8.999, 9.0, 100.0])
    got = fire_colours(pressure, p)
    assert got.dtype == np.uint8 and got.shape == (6, 3)
    assert [tuple(c) for c in got] == [RED, RED, YELLOW, YELLOW, WHITE, WHITE]


def test_pressure_is_the_coefficient_times_rule_a_scalar_sum():
    p = flame_params(rate=0.0, extinguish_below=0.0)
    rng = np.random.default_rng(1)
    x = np.array([0.5, 0.5]) + rng.normal(size=(200, 2)) * 0.02
    state = place(p, x)
    step_fire(state, p, DT, rng, ROOM)
    order = np.argsort(state.ids)
    _, mag = repulsion_reference(x, np.arange(200), p.radius, p.r_min)
    # tolerance: the shared kernel and the dense reference sum in other orders: round-off only
    assert np.allclose(state.pressure[order], p.pressure_coefficient * mag, rtol=1e-12)


def test_an_isolated_particle_goes_out_and_can_leave_smoke():
    p = flame_params(rate=0.0, leaves_smoke=True, smoke_density=0.7)
    state = place(p, [[0.2, 0.5], [0.8, 0.9]])  # 0.72 m apart, R = 3 cm: each alone, pressure 0
    step_fire(state, p, DT, np.random.default_rng(0), ROOM)
    assert state.count == 0 and state.extinguished == 2
    x, d = take_extinguished(state)
    assert np.array_equal(x, [[0.2, 0.5], [0.8, 0.9]]) and np.array_equal(d, [0.7, 0.7])
    x, d = take_extinguished(state)
    assert len(x) == 0 and len(d) == 0  # handed over once


def test_a_dense_cluster_burns_and_a_grace_time_spares_newborns():
    p = flame_params(rate=0.0)
    rng = np.random.default_rng(2)
    cluster = np.array([0.5, 0.3]) + rng.normal(size=(100, 2)) * 0.005
    state = place(p, cluster)
    step_fire(state, p, DT, rng, ROOM)
    assert state.count == 100 and state.pressure.min() > p.white_above  # packed: all white-hot
    p = flame_params(rate=0.0, grace_time=0.05)
    state = place(p, [[0.2, 0.5]])
    for _ in range(3):  # ages 0, 1/60, 2/60 < 0.05 s: spared
        step_fire(state, p, DT, rng, ROOM)
        assert state.count == 1
    step_fire(state, p, DT, rng, ROOM)
    assert state.count == 0


def test_buoyancy_lifts_with_the_pressure_then_damping():
    p = flame_params(rate=0.0, repulsion=0.0, eddies=EddyParams(), buoyancy=0.3, damping=0.8, extinguish_below=0.0)
    d = 0.01
    state = place(p, [[0.5, 0.5], [0.5 + d, 0.5]])
    step_fire(state, p, DT, np.random.default_rng(0), ROOM)
    pressure = p.pressure_coefficient / d**2  # one neighbour at d > r_min
    vy = DT * p.buoyancy * pressure * 0.8 ** (DT / p.reference_dt)
    # tolerance: a few float operations
    assert state.pressure == pytest.approx([pressure, pressure], rel=1e-12)
    assert state.velocities[:, 1] == pytest.approx([vy, vy], rel=1e-12)
    assert state.velocities[:, 0] == pytest.approx([0.0, 0.0], abs=1e-15)
    assert state.positions[:, 1] == pytest.approx([0.5 + DT * vy] * 2, rel=1e-12)


def test_repulsion_pushes_a_pair_apart_symmetrically():
    p = flame_params(rate=0.0, eddies=EddyParams(), buoyancy=0.0, extinguish_below=0.0)
    state = place(p, [[0.5, 0.5], [0.51, 0.5]])
    step_fire(state, p, DT, np.random.default_rng(0), ROOM)
    v = state.velocities[np.argsort(state.ids)]
    dv = DT * p.repulsion / 0.01**2 * p.damping ** (DT / p.reference_dt)
    assert v[:, 0] == pytest.approx([-dv, dv], rel=1e-12)


def test_the_fuel_emits_its_rate_exactly_over_time():
    p = flame_params(rate=1234.0)
    rng = np.random.default_rng(3)
    state = init_fire(p, ROOM, rng)
    for n in range(1, 121):
        step_fire(state, p, DT, rng, ROOM)
        # a running count, floor(rate t): never more than one particle behind the rate
        assert state.emitted == math.floor(1234.0 * n * DT + 1e-9)
    assert state.count + state.extinguished + state.left_domain == state.emitted
    assert state.extinguished > 0  # the flame's tips do go out


def test_flame_particles_stay_in_the_room_and_out_of_obstacles():
    from flowsim_core.obstacles import Obstacle, ObstacleSet

    plate = Obstacle.from_file("assets/meshes/cylinder.stl", dimension=2, spacing=0.01, translate=(0.5, 0.3), scale=0.08)
    obstacles = ObstacleSet([plate])
    p = flame_params(rate=900.0)
    rng = np.random.default_rng(4)
    state = init_fire(p, ROOM, rng, obstacles)
    for _ in range(200):
        step_fire(state, p, DT, rng, ROOM, obstacles)
        assert not obstacles.exact_inside(state.positions).any()
        assert np.all(state.positions[:, 0] > 0) and np.all(state.positions[:, 0] < 1.0)
    assert state.collisions > 0


def test_extinguished_fire_feeds_smoke_through_the_hook():
    p = flame_params(leaves_smoke=True, smoke_density=0.5)
    sp = SmokeParams(eddies=EddyParams(wind=(0.0, 0.2)), dissipation=0.01, remove_below=0.05)
    rng = np.random.default_rng(5)
    fire, smoke = init_fire(p, ROOM, rng), init_smoke(sp, ROOM, rng)
    fed = 0
    for _ in range(200):
        step_fire(fire, p, DT, rng, ROOM)
        x, d = take_extinguished(fire)
        fed += add_smoke(smoke, sp, x, d)
        step_smoke(smoke, sp, DT, rng, ROOM)
    assert fed == fire.extinguished > 0
    assert smoke.ledger.emitted == pytest.approx(0.5 * fed)
    assert abs(smoke.ledger.imbalance) <= 1e-12 * smoke.ledger.emitted  # round-off, as in test_smoke


def test_same_seed_same_fire():
    p = flame_params(rate=800.0)
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(17)
        state = init_fire(p, ROOM, rng)
        for _ in range(150):
            step_fire(state, p, DT, rng, ROOM)
        runs.append(state)
    for name in ("positions", "velocities", "pressure", "age", "ids"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name))
    assert np.array_equal(runs[0].eddies.centres, runs[1].eddies.centres)


def test_params_from_table():
    raw = {"fuel_lower": [0.4, 0.0], "fuel_upper": [0.6, 0.05], "rate": 500.0, "leaves_smoke": True,
           "reference_dt": 0.02, "eddies": {"fixed": [{"centre": [0.5, 0.2], "radius": 0.05, "omega": 3.0}]}}
    p = FireParams.from_table(raw)
    assert p.rate == 500.0 and p.leaves_smoke and p.eddies.reference_dt == 0.02 and len(p.eddies.fixed) == 1
    assert set(FIRE_SPECS) >= set(raw)


@pytest.mark.parametrize("extra", [
    {"rat": 3.0},
    {"fuel_upper": [0.3, 0.05]},
    {"yellow_above": 20.0, "white_above": 10.0},
    {"extinguish_below": 8.0},
    {"damping": 1.5},
    {"eddies": {"omega_max": -1.0}},
])
def test_bad_params_are_refused(extra):
    raw = {"fuel_lower": [0.4, 0.0], "fuel_upper": [0.6, 0.05]} | extra
    with pytest.raises(ParamError):
        FireParams.from_table(raw)
    with pytest.raises(ParamError):
        FireParams.from_table({"rate": 3.0})  # the fuel box is required
