"""Smoke particles: ledger, passive sources, dissipation, advection, collisions, kernels, determinism."""

import math

import numpy as np
import pytest

from flowsim_core.domain import Domain, in_boxes
from flowsim_core.eddies import EddyParams, FixedEddy
from flowsim_core.eddy_field import build_field
from flowsim_core.neighbours import CellGrid, inverse_square_sums
from flowsim_core.params import ParamError
from flowsim_core.smoke import SMOKE_SPECS, SmokeParams, Source, add_smoke, init_smoke, step_smoke
from flowsim_core.smoke_kernels import (
    fade_and_compact,
    fade_and_compact_reference,
    repulsion_reference,
    smoke_move_kernel,
    smoke_move_reference,
)

DT0 = 1.0 / 30.0
BOX = Domain((0.0, 0.0), (2.0, 1.0), ())
CHIMNEY = Domain((0.0, 0.0), (2.0, 1.0), ("x+", "y+"))
SOURCE = Source((0.1, 0.1), (0.2, 0.3), 20.0)


def windy_params(**kw):
    eddies = EddyParams(wind=(0.4, 0.05), spawn_rate=0.3, initial=6, radius_min=0.05, radius_max=0.15,
                        omega_min=1.0, omega_max=4.0, max_eddies=40,
                        fixed=(FixedEddy((0.6, 0.5), 0.1, 3.0),))
    base = dict(sources=(SOURCE,), repulsion=2e-6, repulsion_radius=0.03, dissipation=0.02, remove_below=0.1,
                eddies=eddies)
    base.update(kw)
    return SmokeParams(**base)


def lone_particles(params, domain, positions, density=1.0):
    state = init_smoke(params, domain, np.random.default_rng(0))
    add_smoke(state, params, np.asarray(positions, float), np.full(len(positions), density))
    return state


# ----------------------------------------------------------------------------------------------
# Ledger and sources


def test_ledger_balances_every_clock_over_a_long_run():
    params = windy_params()
    rng = np.random.default_rng(7)
    state = init_smoke(params, CHIMNEY, rng)
    assert state.ledger.emitted > 0 and state.ledger.imbalance == 0  # clock 0: the initial fill is present
    for _ in range(400):
        step_smoke(state, params, DT0, rng, CHIMNEY)
        led = state.ledger
        assert led.present == pytest.approx(float(state.density.sum()), rel=0, abs=0)
        # tolerance: each clock adds a handful of float sums of <= N terms (pairwise summation,
        # relative error ~ log2(N) eps ~ 1e-15); over 400 clocks 1e-12 of the total is ample
        assert abs(led.imbalance) <= 1e-12 * led.emitted
    # every route out of the ledger was exercised
    assert led.dissipated > 0 and led.removed > 0 and led.left_domain > 0
    assert state.eddies.births > 0


def test_a_source_with_no_wind_and_no_eddies_emits_nothing_after_its_initial_fill():
    params = SmokeParams(sources=(SOURCE,), repulsion=5e-6, repulsion_radius=0.05, dissipation=0.05,
                         eddies=EddyParams())
    rng = np.random.default_rng(0)
    state = init_smoke(params, BOX, rng)
    filled = state.ledger.emitted
    assert filled == pytest.approx(20.0)  # 20 particles of density 1
    start = state.positions[np.argsort(state.ids)].copy()
    for _ in range(200):
        step_smoke(state, params, DT0, rng, BOX)
    assert state.ledger.emitted == filled
    assert state.ledger.dissipated == 0.0  # the source holds its smoke: it does not fade
    assert np.array_equal(state.positions[np.argsort(state.ids)], start)  # nor diffuse


def test_a_source_keeps_its_box_within_half_a_particle_of_its_target():
    params = windy_params()
    rng = np.random.default_rng(1)
    state = init_smoke(params, CHIMNEY, rng)
    lo, hi = np.array(SOURCE.lower), np.array(SOURCE.upper)
    for _ in range(100):
        step_smoke(state, params, DT0, rng, CHIMNEY)
        inside = np.all((state.positions >= lo) & (state.positions <= hi), axis=1)
        amount = state.density[inside].sum()
        # the refill tops up to within half a particle (plus round-off), never beyond
        assert abs(amount - SOURCE.amount) <= 0.5 * params.particle_density + 1e-9
    assert state.ledger.emitted > 2 * SOURCE.amount  # the wind did sweep smoke out and it was replaced


def test_budget_caps_particles_and_counts_what_it_refused():
    params = windy_params(max_particles=60, dissipation=0.0)
    rng = np.random.default_rng(2)
    state = init_smoke(params, BOX, rng)  # walls all round: nothing leaves, the source fills up to 60
    for _ in range(200):
        step_smoke(state, params, DT0, rng, BOX)
        assert state.count <= 60
    assert state.refused > 0
    assert abs(state.ledger.imbalance) <= 1e-12 * state.ledger.emitted


# ----------------------------------------------------------------------------------------------
# Dissipation and removal


def test_dissipation_keeps_one_minus_lambda_per_clock_and_removes_below_the_threshold():
    lam, thr = 0.1, 0.2
    params = SmokeParams(dissipation=lam, remove_below=thr, repulsion=0.0, eddies=EddyParams())
    state = lone_particles(params, BOX, [[1.0, 0.5]])
    n_gone = math.ceil(math.log(thr) / math.log(1 - lam))  # first n with 0.9^n < 0.2: 16
    for n in range(1, n_gone):
        step_smoke(state, params, DT0, np.random.default_rng(0), BOX)
        # tolerance: n float multiplications by the same factor
        assert state.density[0] == pytest.approx((1 - lam) ** n, rel=1e-13)
    step_smoke(state, params, DT0, np.random.default_rng(0), BOX)
    assert state.count == 0
    assert state.ledger.removed == pytest.approx((1 - lam) ** n_gone, rel=1e-13)


def test_dissipation_is_dt_consistent():
    lam = 0.05
    params = SmokeParams(dissipation=lam, remove_below=0.0, repulsion=0.0, eddies=EddyParams())
    for dt in (DT0, DT0 / 4, 2 * DT0):
        state = lone_particles(params, BOX, [[1.0, 0.5]])
        for _ in range(int(round(20 * DT0 / dt))):
            step_smoke(state, params, dt, np.random.default_rng(0), BOX)
        assert state.density[0] == pytest.approx((1 - lam) ** 20, rel=1e-12)  # round-off of the exponent


# ----------------------------------------------------------------------------------------------
# Advection and collisions


def core_recursion(th, steps, extrapolate):
    """The exact linear map of one step on a rigid rotation by th = omega dt (complex x, last v)."""
    x, v = 1.0 + 0j, None
    for _ in range(steps):
        if extrapolate:
            v = 1j * th * (x + 0.5 * (v if v is not None else 1j * th * x))  # first step: v from the field
        else:
            v = 1j * th * (x + 0.5j * th * x)
        x = x + v
    return x


@pytest.mark.parametrize("integrator", ["midpoint", "extrapolated"])
@pytest.mark.parametrize("r_over_a", [0.5, 1.5])
def test_particles_follow_an_eddys_circular_streamlines(r_over_a, integrator):
    a, w, c = 0.2, 2.0, np.array([1.0, 0.5])
    eddies = EddyParams(fixed=(FixedEddy(tuple(c), a, w),))
    params = SmokeParams(dissipation=0.0, repulsion=0.0, eddies=eddies, integrator=integrator)
    r0 = r_over_a * a
    state = lone_particles(params, Domain((0.0, 0.0), (2.0, 1.0)), [c + [r0, 0.0]])
    omega_r = w if r0 <= a else w * a * a / r0**2  # angular speed of the streamline
    steps = 200
    dt = 2 * np.pi / omega_r / steps
    for _ in range(steps):
        step_smoke(state, params, dt, np.random.default_rng(0), BOX)
    d = state.positions[0] - c
    r, phase = np.hypot(*d), math.atan2(d[1], d[0])
    th = omega_r * dt
    if r0 <= a:
        # Inside the core the field is a rigid rotation, linear in x, and each step is an exact linear
        # map (midpoint: x (1 + i th - th^2/2)); the kernel must reproduce it to round-off.
        z = r0 * core_recursion(th, steps, integrator == "extrapolated")
        assert r == pytest.approx(abs(z), rel=1e-12)
        assert phase == pytest.approx(np.angle(z), abs=1e-11)
    # Either way the streamline is kept: per step the radius grows by k th^4 (k = 1/8 midpoint, 1/4
    # extrapolated), 200 steps of th = 0.031: <= 5e-5 relative (1e-4 leaves room; Euler's
    # (1 + th^2)^(1/2) per step, 10% over a turn, fails it); the phase lags th^3 / 6 (midpoint) or
    # th^3 / 2.4 (extrapolated) per step: 1.0e-3 or 2.6e-3 rad over the turn.
    assert r == pytest.approx(r0, rel=1e-4)
    assert abs(phase) < (1.5e-3 if integrator == "midpoint" else 3.5e-3)


def test_wind_carries_smoke_and_walls_reflect_it():
    skin = 1e-4
    params = SmokeParams(dissipation=0.0, repulsion=0.0, skin=skin, eddies=EddyParams(wind=(1.0, 0.0)))
    state = lone_particles(params, BOX, [[1.95, 0.5]])
    step_smoke(state, params, 0.1, np.random.default_rng(0), BOX)
    # x + u dt = 2.05 overshoots the wall's skin line (2 - skin) by 0.05 + skin: mirrored back
    assert state.positions[0] == pytest.approx([2.0 - skin - (0.05 + skin), 0.5], abs=1e-12)


def test_smoke_leaving_through_an_open_face_is_counted():
    params = SmokeParams(dissipation=0.0, repulsion=0.0, eddies=EddyParams(wind=(1.0, 0.0)))
    state = lone_particles(params, CHIMNEY, [[1.95, 0.5], [1.0, 0.5]], density=2.5)
    step_smoke(state, params, 0.1, np.random.default_rng(0), CHIMNEY)
    assert state.count == 1
    assert state.ledger.left_domain == 2.5
    assert state.ledger.imbalance == 0.0


def test_repulsion_spreads_a_cloud_like_diffusion():
    rng = np.random.default_rng(3)
    cloud = np.array([1.0, 0.5]) + rng.normal(size=(400, 2)) * 0.01
    spread = {}
    for kappa in (0.0, 1e-6):
        params = SmokeParams(dissipation=0.0, repulsion=kappa, repulsion_radius=0.02, eddies=EddyParams())
        state = lone_particles(params, BOX, cloud)
        for _ in range(30):
            step_smoke(state, params, DT0, rng, BOX)
        spread[kappa] = state.positions.var(axis=0).sum()
    assert spread[0.0] == pytest.approx(cloud.var(axis=0).sum(), rel=1e-12)  # no field, no push: still
    assert spread[1e-6] > 2 * spread[0.0]  # the push spreads it


def test_no_smoke_particle_ends_inside_an_obstacle():
    from flowsim_core.obstacles import Obstacle, ObstacleSet

    cyl = Obstacle.from_file("assets/meshes/cylinder.stl", dimension=2, spacing=0.02, translate=(0.7, 0.25), scale=0.3)
    obstacles = ObstacleSet([cyl])
    params = windy_params()
    rng = np.random.default_rng(4)
    state = init_smoke(params, CHIMNEY, rng, obstacles)
    for _ in range(200):
        step_smoke(state, params, DT0, rng, CHIMNEY, obstacles)
        assert not obstacles.exact_inside(state.positions).any()
        assert obstacles.signed_distance(state.positions).min() > 0
        assert not obstacles.exact_inside(state.eddies.centres).any()
    assert state.collisions > 50  # the smoke did meet the cylinder


# ----------------------------------------------------------------------------------------------
# Kernel against its numpy reference


def test_move_kernel_equals_dense_reference_and_the_shared_repulsion_sums():
    params = windy_params(repulsion=3e-6, repulsion_radius=0.05)
    rng = np.random.default_rng(5)
    state = init_smoke(params, BOX, rng)
    x = rng.random((500, 2)) * [0.6, 0.6] + 0.2
    x[1] = x[0]  # a coincident pair: pushed apart along x by id
    ids = rng.permutation(500).astype(np.int64)
    held = rng.random(500) < 0.2
    grid = CellGrid.build(x, params.repulsion_radius)
    xs, ids_s, held_s = x[grid.order], ids[grid.order], held[grid.order]
    fld = build_field(state.eddies, params.eddies)
    v_prev = rng.normal(size=xs.shape) * 0.3
    for extrapolate in (False, True):
        x_out, v_out = np.empty_like(xs), np.empty_like(xs)
        smoke_move_kernel(xs, v_prev, ids_s, held_s, grid.cell_start, grid.dims, grid.chunks(8),
                          grid.max_block_count(), params.repulsion_radius, params.r_min, params.repulsion, 0.02,
                          extrapolate, *fld.kernel_args(), x_out, v_out)
        xr, vr = smoke_move_reference(xs, ids_s, held_s, params, state.eddies, 0.02, v_prev if extrapolate else None)
        # tolerance: the kernels reassociate the sums (SIMD); terms are at most 1/r_min^2, so 1e-12 of
        # the largest velocity is far above round-off and far below any real difference
        assert np.allclose(v_out, vr, rtol=0, atol=1e-12 * np.abs(vr).max())
        assert np.allclose(x_out, xr, rtol=0, atol=1e-12)
    # the dense reference agrees with the shared rule (a) kernel in neighbours.py
    vec, mag = np.empty_like(xs), np.empty(len(xs))
    inverse_square_sums(xs, ids_s, grid, params.repulsion_radius, params.r_min, vec, mag)
    vec_r, mag_r = repulsion_reference(xs, ids_s, params.repulsion_radius, params.r_min)
    assert np.allclose(vec, vec_r, rtol=0, atol=1e-12 * np.abs(vec_r).max())
    assert np.allclose(mag, mag_r, rtol=1e-12)


def test_fade_and_compact_kernel_equals_reference():
    rng = np.random.default_rng(6)
    n = 5000
    x, v = rng.random((n, 2)), rng.random((n, 2))
    d = rng.uniform(0.0, 1.0, n) * rng.choice([1e-3, 1.0, 1e3], n)  # amounts of very different sizes
    ids = rng.permutation(n).astype(np.int64)
    held, left = rng.random(n) < 0.3, rng.random(n) < 0.1
    kept, d_ref, sums_ref = fade_and_compact_reference(d, held, left, 0.9, 0.05)
    xk, vk, ik = x[kept], v[kept], ids[kept]
    sums = np.zeros(3)
    k = fade_and_compact(x, v, d, ids, held, left, 0.9, 0.05, sums)
    assert k == len(kept)
    assert np.array_equal(x[:k], xk) and np.array_equal(v[:k], vk) and np.array_equal(ids[:k], ik)
    assert np.array_equal(d[:k], d_ref)  # the same multiplication, element by element
    # tolerance: the kernel's compensated serial sums against numpy's pairwise sums: round-off
    assert np.allclose(sums, sums_ref, rtol=1e-13)


@pytest.mark.parametrize("dim", [2, 3])
def test_in_boxes_kernel_equals_numpy(dim):
    rng = np.random.default_rng(7)
    x = rng.random((3000, dim)) * 2
    x[:10, 0] = 0.1  # on a face: inside
    lo, hi = rng.random((2, dim)) * 0.5, 1.0 + rng.random((2, dim))
    lo[0, 0] = 0.1
    out = np.zeros(len(x), dtype=bool)
    in_boxes(x, lo, hi, out)
    ref = np.zeros(len(x), dtype=bool)
    for b in range(2):
        ref |= np.all((x >= lo[b]) & (x <= hi[b]), axis=1)
    assert np.array_equal(out, ref) and 0 < out.sum() < len(x)


# ----------------------------------------------------------------------------------------------
# Determinism and parameters


def test_same_seed_same_smoke():
    params = windy_params()
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(99)
        state = init_smoke(params, CHIMNEY, rng)
        for _ in range(150):
            step_smoke(state, params, DT0, rng, CHIMNEY)
        runs.append(state)
    a, b = runs
    for name in ("positions", "density", "ids"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert np.array_equal(a.eddies.centres, b.eddies.centres)
    assert a.ledger == b.ledger


def test_params_from_table_nests_sources_and_eddies():
    raw = {
        "reference_dt": 0.02, "dissipation": 0.03, "repulsion": 1e-6,
        "source": [{"lower": [0.1, 0.1], "upper": [0.2, 0.3], "amount": 30.0}],
        "eddies": {"wind": [0.5, 0.0], "spawn_rate": 0.1, "fixed": [{"centre": [0.5, 0.5], "radius": 0.1, "omega": 2.0}]},
    }
    p = SmokeParams.from_table(raw)
    assert p.sources == (Source((0.1, 0.1), (0.2, 0.3), 30.0),)
    assert p.eddies.wind == (0.5, 0.0) and p.eddies.reference_dt == 0.02  # inherited clock
    assert len(p.eddies.fixed) == 1
    assert set(SMOKE_SPECS) >= set(raw)


@pytest.mark.parametrize("raw", [
    {"dissipaton": 0.1},
    {"dissipation": 1.0},
    {"particle_density": 0.05, "remove_below": 0.1},
    {"source": [{"lower": [0.1, 0.1], "upper": [0.2, 0.3]}]},
    {"source": [{"lower": [0.1, 0.1], "upper": [0.2, 0.3], "amount": 1.0, "rate": 2.0}]},
    {"eddies": {"decay": 0.0}},
    {"eddies": [1, 2]},
])
def test_bad_params_are_refused(raw):
    with pytest.raises(ParamError):
        SmokeParams.from_table(raw)
