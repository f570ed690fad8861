"""Rules (a)-(d) of the fluid particles against formulas, the numpy reference and conservation."""

import math

import numpy as np
import pytest

from flowsim_core.domain import Domain
from flowsim_core.params import ParamError
from flowsim_core.particles import sort_by_cell
from flowsim_core.water import (
    WaterParams,
    WaterState,
    compute_velocities,
    init_water,
    lattice_weight,
    step_water,
)
from flowsim_core.water_kernels import hold_zones_kernel, water_velocity_reference


def params(dim=2, **kw):
    table = {"spacing": 0.1, "radius": 0.25, "alpha": 1.0, "beta": 0.0, "dt": 0.01}
    table.update(kw)
    return WaterParams.from_table(table, dim)


def state_of(x, v=None):
    x = np.array(x, dtype=np.float64)
    v = np.zeros_like(x) if v is None else np.array(v, dtype=np.float64)
    n = len(x)
    return WaterState(x, v, np.arange(n, dtype=np.int64), np.ones(n), np.zeros(0))


def new_velocities(p, st):
    grid = sort_by_cell(st, p.radius)
    v, fill = compute_velocities(st, p, grid, p.dt)
    order = np.argsort(st.ids)
    return v[order], fill[order]


# --- rule (a) ---------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_rule_a_pair_pushes_apart_by_inverse_square(dim):
    p = params(dim)
    r = 0.2
    x = np.zeros((2, dim))
    x[1, 0] = r
    v, _ = new_velocities(p, state_of(x))
    # dv = dt * alpha / r^2 along the unit vector from the other particle (exact to round-off)
    expected = p.dt * p.alpha / r**2
    np.testing.assert_allclose(v[0, 0], -expected, rtol=1e-12)
    np.testing.assert_allclose(v[1, 0], +expected, rtol=1e-12)
    np.testing.assert_allclose(v[:, 1:], 0.0, atol=1e-15)


def test_rule_a_triple_sums_vectors():
    p = params(2)
    x = np.array([[0.0, 0.0], [0.15, 0.0], [0.0, 0.2]])
    v, _ = new_velocities(p, state_of(x))
    # particle 0 feels n = (-1, 0) / 0.15^2 from particle 1 and (0, -1) / 0.2^2 from particle 2
    np.testing.assert_allclose(v[0], p.dt * p.alpha * np.array([-1 / 0.15**2, -1 / 0.2**2]), rtol=1e-12)
    # particles 1 and 2 are 0.25 apart: exactly R, outside the open ball, so they ignore each other
    np.testing.assert_allclose(v[1], p.dt * p.alpha * np.array([1 / 0.15**2, 0.0]), rtol=1e-12)
    # momentum is conserved: rule (a) is antisymmetric in each pair
    np.testing.assert_allclose(v.sum(axis=0), 0.0, atol=1e-9)


def test_softening_bounds_the_push_where_the_bare_form_fails():
    x = [[0.0, 0.0], [1e-7, 0.0]]  # two particles that have all but met
    soft = params(2, softening=0.3)
    bare = params(2, softening=1e-9)  # r_min = 1e-10 m: effectively the unsoftened 1/r^2
    v_soft, _ = new_velocities(soft, state_of(x))
    v_bare, _ = new_velocities(bare, state_of(x))
    # softened: at most dt * alpha / (0.3 h)^2 = 11.1 m/s; bare: dt * alpha / r^2 = 1e12 m/s, a
    # runaway no time step survives
    assert np.abs(v_soft).max() <= soft.dt * soft.alpha / (0.3 * soft.spacing) ** 2 * (1 + 1e-12)
    assert np.abs(v_bare).max() > 1e11


def test_coincident_particles_separate_deterministically():
    p = params(2)
    v, _ = new_velocities(p, state_of([[0.5, 0.5], [0.5, 0.5]]))
    # the pair is pushed apart along x, the sign set by the ids: higher id to +x
    assert v[0, 0] < 0 < v[1, 0]
    np.testing.assert_allclose(v[0] + v[1], 0.0, atol=1e-12)


def test_contact_form_pushes_only_within_its_radius():
    p = params(2, pressure_radius=0.15)
    x = [[0.0, 0.0], [0.12, 0.0], [0.0, 0.2]]
    v, _ = new_velocities(p, state_of(x))
    # particle 0: only particle 1 (0.12 < 0.15) pushes, by alpha (1/r^2 - 1/rho^2)
    np.testing.assert_allclose(v[0], [-p.dt * p.alpha * (1 / 0.12**2 - 1 / 0.15**2), 0.0], rtol=1e-12)


def test_pressure_form_and_its_reach_go_together():
    assert params(2).pressure == "paper"  # unset, and no reach: the paper's form, as before
    assert params(2, pressure_radius=0.15).pressure == "contact"
    for bad in ({"pressure": "contact"}, {"pressure": "paper", "pressure_radius": 0.15},
                {"pressure": "density", "pressure_radius": 0.15}, {"pressure": "gas"}):
        with pytest.raises(ParamError):
            params(2, **bad)

@pytest.mark.parametrize("dim", [2, 3])
def test_density_form_leaves_the_rest_lattice_alone(dim):
    # a block on the rest lattice: S <= 1 everywhere (1 inside, less at the faces), so the density
    # form exerts no force at all, where the paper's form pushes every face outward
    x = np.stack(np.meshgrid(*[np.arange(7) * 0.1] * dim, indexing="ij"), -1).reshape(-1, dim)
    radius = 0.25 if dim == 2 else 0.165
    v_density, fill = new_velocities(params(dim, radius=radius, pressure="density"), state_of(x))
    v_paper, _ = new_velocities(params(dim, radius=radius), state_of(x))
    assert fill.max() == pytest.approx(1.0, rel=1e-7)
    # round-off: S - 1 <= 4e-8 (the exp series) in the interior gives a push under 1e-6 m/s
    assert np.abs(v_density).max() < 1e-6
    assert np.abs(v_paper).max() > 0.1


@pytest.mark.parametrize("dim", [2, 3])
def test_density_form_pushes_a_compressed_pair_apart(dim):
    # R = 1.1 h: the rest lattice's neighbours inside C are the 2D nearest ones at h, so
    # W_C = 2D exp(-gamma h / R), and a pair at r = h/2 has S = exp(-gamma r / R) / W_C = 2.02 > 1
    p = params(dim, radius=0.11, pressure="density")
    h, r = p.spacing, 0.05
    fill = math.exp(-p.gamma * r / p.radius) / (2 * dim * math.exp(-p.gamma * h / p.radius))
    x = np.zeros((2, dim))
    x[1, 0] = r
    v, s = new_velocities(p, state_of(x))
    np.testing.assert_allclose(s, fill, rtol=1e-7)
    # the pair's weight is the mean of the two excess fills, (S - 1 + S - 1) / 2 = S - 1
    expected = p.dt * p.alpha * (fill - 1) / r**2
    np.testing.assert_allclose(v[:, 0], [-expected, expected], rtol=1e-6)  # 1e-6: the exp series in S
    np.testing.assert_allclose(v[:, 1:], 0.0, atol=1e-15)
    # stretched to where S <= 1, the pair feels nothing: water below rest density is not pulled
    # together nor pushed apart
    x[1, 0] = 0.09
    v, s = new_velocities(p, state_of(x))
    assert s.max() < 1 and np.all(v == 0.0)


def test_density_form_conserves_momentum_and_supports_the_surface():
    # a compressed clump: the weight of each pair is symmetric, so rule (a) still cancels pair by
    # pair (Newton's third law); a particle with S < 1 beside compressed water is pushed too, by its
    # neighbours' excess (this is what holds a free surface up)
    rng = np.random.default_rng(3)
    p = params(2, pressure="density")
    x = rng.uniform(0, 0.6, (80, 2))
    v, fill = new_velocities(p, state_of(x))
    assert fill.min() < 1 < fill.max()
    np.testing.assert_allclose(v.sum(axis=0), 0.0, atol=1e-12 * np.abs(v).sum())
    assert np.all(np.abs(v[fill < 1]).max(axis=1) > 0)


# --- rule (c) and the lattice normaliser ------------------------------------------------------


@pytest.mark.parametrize("dim, radius, spacing", [(2, 0.25, 0.1), (3, 0.165, 0.1), (3, 0.3, 0.1)])
def test_lattice_weight_is_the_lattice_sum(dim, radius, spacing):
    gamma = 4.6
    m = int(radius / spacing) + 1
    total = 0.0
    for k in np.ndindex(*([2 * m + 1] * dim)):
        r = spacing * math.sqrt(sum((ki - m) ** 2 for ki in k))
        if 0 < r < radius:
            total += math.exp(-gamma * r / radius)
    assert lattice_weight(radius, spacing, gamma, dim) == pytest.approx(total, rel=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_interior_of_rest_lattice_has_fill_one(dim):
    p = params(dim, radius=0.165 if dim == 3 else 0.25)
    side = 9
    x = np.stack(np.meshgrid(*[np.arange(side) * p.spacing] * dim, indexing="ij"), -1).reshape(-1, dim)
    _, fill = new_velocities(p, state_of(x))
    centre = np.all(np.abs(x - (side // 2) * p.spacing) < 1e-9, axis=1)
    # S = sum_j w_j / W_C is 1 where the neighbourhood is the full lattice (to round-off)
    assert fill[centre][0] == pytest.approx(1.0, rel=1e-7)
    # at a corner, a quarter (2D) or an eighth (3D) of the ball is water: S well below 1
    assert fill[0] < 0.5


def test_viscosity_at_reference_clock_is_the_papers_update():
    # at dt = dt0, rule (c) adds exactly beta * sum_j w_j (v_j - v_o) / W_C
    p = params(2, beta=0.4, alpha=0.0)
    x = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.12]])
    vel = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, -2.0]])
    v, _ = new_velocities(p, state_of(x, vel))
    r = np.array([0.1, 0.12])
    w = np.exp(-p.gamma * r / p.radius)
    expected = p.beta * (w[0] * vel[1] + w[1] * vel[2]) / p.lattice_weight
    np.testing.assert_allclose(v[0], expected, rtol=1e-7)  # 1e-7: the kernel's exp series (< 4e-8)


def test_viscosity_converges_as_dt_shrinks():
    # Two particles relaxing towards each other's velocity: the exact decay of their velocity
    # difference over time t is (1 - 2 beta S)^(t / dt0) for the dt-consistent form at any dt.
    x = np.array([[0.0, 0.0], [0.1, 0.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    finals = []
    for substeps in (1, 2, 4, 8):
        p = params(2, alpha=0.0, beta=0.3, dt=0.01 / substeps, reference_dt=0.01)
        st = state_of(x, vel)
        for _ in range(substeps * 5):
            st.positions = x.copy()  # hold the distance fixed so S is constant
            st.ids = np.arange(2)
            v, _ = new_velocities(p, st)
            st.velocities = v
        finals.append(st.velocities[1, 0] - st.velocities[0, 0])
    # the update is applied to both particles at once from one snapshot, so each clock multiplies
    # the difference by (1 - k)(1 - k) - k^2 ... the sequence must converge: successive changes shrink
    diffs = np.abs(np.diff(finals))
    assert diffs[1] < diffs[0] and diffs[2] < diffs[1]
    assert abs(finals[-1]) < 2.0  # and the particles do relax (|dv| was 2)


# --- the kernel against its numpy reference ---------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("pressure", ["paper", "contact", "density"])
def test_kernel_equals_numpy_reference(dim, pressure):
    rng = np.random.default_rng(7)
    table = dict(alpha=0.3, beta=0.4, dt=1e-2, reference_dt=2e-2, gravity=[0.0, -9.81, 0.0][:dim], pressure=pressure)
    if pressure == "contact":
        table["pressure_radius"] = 0.2
    p = params(dim, **table)
    n = 300
    # a box that holds about the rest lattice's count (S near 1), so that the density form's
    # weights are zero for some particles and not for others
    x = rng.uniform(0, 1.6 if dim == 2 else 0.6, (n, dim))
    x[5] = x[7]  # a coincident pair
    x[9] = np.round(x[9] * 4) / 4  # on cell faces
    st = state_of(x, rng.normal(0, 1, (n, dim)))
    grid = sort_by_cell(st, p.radius)
    v, fill = compute_velocities(st, p, grid, p.dt)
    v_ref, fill_ref = water_velocity_reference(st.positions, st.velocities, st.ids, p, p.dt)
    # 1e-9 relative: the kernel's exp series (< 4e-8 relative in w) and summation order
    np.testing.assert_allclose(v, v_ref, rtol=1e-7, atol=1e-9 * np.abs(v_ref).max())
    np.testing.assert_allclose(fill, fill_ref, rtol=1e-7, atol=1e-12)
    assert 0.05 < np.mean(fill > 1) < 0.95


# --- rule (d): walls --------------------------------------------------------------------------


def test_wall_reflection_keeps_speed_and_mirrors_normal():
    p = params(2, alpha=0.0, dt=0.01)
    dom = Domain.from_table({"lower": [0, 0], "upper": [1, 1]}, 2)
    st = state_of([[0.5, 0.02]], [[0.7, -3.0]])
    step_water(st, p, dom)
    np.testing.assert_allclose(st.velocities[0], [0.7, 3.0], rtol=1e-12)
    assert st.positions[0, 1] >= p.skin * p.spacing


# --- whole-body behaviour ---------------------------------------------------------------------


def test_box_of_water_under_gravity_comes_to_rest_and_stays_in():
    # a 12 x 24 column in a closed box, the contact form of rule (a) (as in the dam-break scenes)
    h, g = 0.01, 9.81
    p = WaterParams.from_table(
        {
            "spacing": h, "radius": 2.5 * h, "pressure_radius": 1.2 * h, "alpha": 30 * g * h * h,
            "beta": 0.3, "dt": 2.5e-4, "gravity": [0.0, -g],
            "block": [{"lower": [0.0, 0.0], "upper": [0.12, 0.24]}],
        },
        2,
    )
    box = Domain.from_table({"lower": [0.0, 0.0], "upper": [0.12, 0.4]}, 2)
    st = init_water(p)
    n = st.count
    speeds = []
    for k in range(4000):  # 1 s
        step_water(st, p, box)
        if k % 100 == 99:
            speeds.append(np.sqrt(np.mean(np.sum(st.velocities**2, axis=1))))
    assert st.count == n  # nothing leaves a closed box
    assert np.all((st.positions >= 0) & (st.positions <= [0.12, 0.4]))
    # "at rest": the rms speed falls to under 2 % of the free-fall speed over the column's height,
    # sqrt(2 g H) = 2.2 m/s, and below a tenth of its early sloshing
    scale = math.sqrt(2 * g * 0.24)
    assert speeds[-1] < 0.02 * scale
    assert speeds[-1] < 0.1 * max(speeds[:3])


def test_density_form_column_rests_at_about_rest_density():
    # the same column under the density form: at rest, and compressed by a few per cent at most
    # (the contact form at the dam-break scenes' alpha = 30 g h^2 squeezes the column's foot to
    # S = 1.8); the top layers, below rest density, sink in until the water beneath holds them, so
    # the column stands a little under its lattice height H = 0.24 m
    h, g = 0.01, 9.81
    p = WaterParams.from_table(
        {
            "spacing": h, "radius": 2.5 * h, "pressure": "density", "alpha": 0.5, "beta": 0.3, "dt": 2.5e-4,
            "gravity": [0.0, -g], "block": [{"lower": [0.0, 0.0], "upper": [0.12, 0.24]}],
        },
        2,
    )
    box = Domain.from_table({"lower": [0.0, 0.0], "upper": [0.12, 0.4]}, 2)
    st = init_water(p)
    for _ in range(4000):  # 1 s
        step_water(st, p, box)
    rms = np.sqrt(np.mean(np.sum(st.velocities**2, axis=1)))
    assert rms < 0.02 * math.sqrt(2 * g * 0.24)
    assert st.fill.max() < 1.05
    assert 0.9 * 0.24 < st.positions[:, 1].max() + 0.5 * h < 0.24 * 1.02


def test_emitters_and_sinks_keep_count_bounded():
    p = WaterParams.from_table(
        {
            "spacing": 0.05, "radius": 0.125, "alpha": 0.1, "beta": 0.3, "dt": 0.01, "budget": 2000,
            "emitter": [{"lower": [0.0, 0.0], "upper": [0.1, 1.0], "velocity": [1.0, 0.0]}],
            "sink": [{"lower": [1.8, 0.0], "upper": [2.0, 1.0]}],
        },
        2,
    )
    dom = Domain.from_table({"lower": [0, 0], "upper": [2, 1], "open": ["x-", "x+"]}, 2)
    st = init_water(p)
    counts, emitted, removed = [], [], []
    for _ in range(1500):  # 15 s: the channel is flushed many times
        step_water(st, p, dom)
        counts.append(st.count)
        emitted.append(st.emitted)
        removed.append(st.removed)
    late = np.array(counts[-500:])
    assert late.max() <= p.budget
    # steady state over the last 5 s: the count stays within 15 % of its mean (layers arrive one
    # at a time, so it saw-tooths), and outflow matches inflow, 1 m/s / 0.05 m layers of 20
    # particles = 400 particles/s, to within the count's own swing
    assert late.max() - late.min() < 0.15 * late.mean()
    inflow = (emitted[-1] - emitted[-501]) / 5.0
    outflow = (removed[-1] - removed[-501]) / 5.0
    assert inflow == pytest.approx(400, rel=0.01)
    assert outflow == pytest.approx(inflow, abs=(late.max() - late.min()) / 5.0)
    assert st.emitted - st.removed == st.count  # every particle is accounted for


def test_budget_pauses_emitters():
    p = WaterParams.from_table(
        {
            "spacing": 0.05, "radius": 0.125, "alpha": 0.1, "dt": 0.01, "budget": 300,
            "emitter": [{"lower": [0.0, 0.0], "upper": [0.1, 1.0], "velocity": [1.0, 0.0]}],
        },
        2,
    )
    dom = Domain.from_table({"lower": [0, 0], "upper": [2, 1]}, 2)
    st = init_water(p)
    for _ in range(800):
        step_water(st, p, dom)
    assert st.count <= 300 and st.budget_hits > 0


@pytest.mark.parametrize("dim", [2, 3])
def test_zones_drive_emitter_water_and_let_sink_water_coast(dim):
    """Inside an emitter box v = the emitter's velocity; inside a sink box v = the old velocity
    (rules (a)-(c) skipped), a sink winning where the two overlap; elsewhere v_new is untouched."""
    rng = np.random.default_rng(3)
    x = rng.random((4000, dim))
    v_old, v_new = rng.normal(size=(2, 4000, dim))
    em_lo, em_hi = np.zeros((1, dim)), np.full((1, dim), 0.3)
    em_v = np.full((1, dim), 2.0)
    sink_lo, sink_hi = np.full((1, dim), 0.25), np.full((1, dim), 0.6)
    in_em = np.all((x >= em_lo[0]) & (x <= em_hi[0]), axis=1)
    in_sink = np.all((x >= sink_lo[0]) & (x <= sink_hi[0]), axis=1)
    expected = np.where(in_sink[:, None], v_old, np.where(in_em[:, None], em_v[0], v_new))
    hold_zones_kernel(x, v_old, v_new, em_lo, em_hi, em_v, sink_lo, sink_hi)
    assert np.array_equal(v_new, expected)
    assert (in_em & in_sink).any() and (in_em & ~in_sink).any()  # every case was exercised


@pytest.mark.parametrize("method", ["paper", "pbf"])
def test_an_obstacle_moved_onto_the_water_between_steps_pushes_it_out(method):
    # each particle carries its clearance from the obstacles from step to step (WaterState.clearance);
    # one taken before the cylinder moved must not let a particle skip the collision with it where
    # it is now: after the next step no particle may be inside it or within its skin
    from flowsim_core import Simulation, load_scene

    sim = Simulation(load_scene("channel-circle", [f"water.method={method}"]))
    for _ in range(3):
        sim.step()
    cylinder = sim.obstacles[0]
    water = sim.water
    skin = sim.scene.water.skin * sim.scene.water.spacing
    far = sim.obstacles.signed_distance(water.positions) > 0.3  # clear by far before the move
    target = water.positions[far][0]
    cylinder.set_pose(translate=tuple(target))  # now centred on a particle that was far away
    assert (sim.obstacles.signed_distance(water.positions) < skin).sum() > 10  # the move covered water
    sim.step()
    # the field is interpolated: a particle is put at d >= skin of it, to round-off
    assert sim.obstacles.signed_distance(sim.water.positions).min() >= skin - 1e-9
