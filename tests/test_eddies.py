"""The eddy field: Rankine profile, divergence, kernels against numpy, births, growth and decay, motion."""

import math

import numpy as np
import pytest

from flowsim_core.domain import Domain
from flowsim_core.eddies import EDDY_SPECS, EddyParams, EddyState, FixedEddy, SpawnBox, init_eddies, step_eddies, strength_at
from flowsim_core.eddy_field import (
    advect_midpoint,
    advect_midpoint_reference,
    build_field,
    cutoff_factor,
    eddy_velocity,
    field_velocity_reference,
    rankine_profile,
)
from flowsim_core.params import ParamError

DOMAIN = Domain((0.0, 0.0), (4.0, 3.0), ())
DT0 = 1.0 / 30.0


def one_eddy(centre=(2.0, 1.5), a=0.2, omega=3.0, cutoff=4.0, wind=(0.0, 0.0)):
    params = EddyParams(cutoff=cutoff, wind=wind, fixed=(FixedEddy(centre, a, omega),))
    return init_eddies(params, DOMAIN, np.random.default_rng(0)), params


def many_eddies(seed=1, n=40, cutoff=4.0):
    params = EddyParams(initial=n, radius_min=0.05, radius_max=0.4, omega_min=0.5, omega_max=5.0, cutoff=cutoff,
                        wind=(0.3, -0.1), fixed=(FixedEddy((1.0, 1.0), 0.3, -2.0),))
    return init_eddies(params, DOMAIN, np.random.default_rng(seed)), params


def ring(centre, r, n=64):
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t)], axis=1), t


# ----------------------------------------------------------------------------------------------
# Rankine profile


@pytest.mark.parametrize("r_over_a", [0.0, 0.3, 0.999, 1.0, 1.001, 1.5, 1.999])
def test_rankine_profile_inside_at_and_outside_the_core(r_over_a):
    c, a, w = (2.0, 1.5), 0.2, 3.0
    state, params = one_eddy(c, a, w)
    r = r_over_a * a
    pts, t = ring(c, r)
    u = eddy_velocity(state, params, pts)
    expected = w * r if r <= a else w * a * a / r  # the paper's Rankine vortex (exact up to c a / 2 = 2a)
    v_theta = -u[:, 0] * np.sin(t) + u[:, 1] * np.cos(t)
    v_r = u[:, 0] * np.cos(t) + u[:, 1] * np.sin(t)
    # tolerance: a few ulps of the speed (the kernel computes (x - c) and omega a^2 / r^2 in floats)
    assert np.allclose(v_theta, expected, rtol=1e-12, atol=1e-14)
    assert np.abs(v_r).max() <= 1e-14  # purely azimuthal, to round-off


def test_profile_is_continuous_at_the_core_and_cut_smoothly_to_zero():
    a, w, c = 0.2, 3.0, 4.0
    r = np.linspace(0.0, 1.2 * c * a, 2001)
    v = rankine_profile(r, a, w, c)
    assert v[r >= c * a].max() == 0.0  # nothing beyond the cut-off radius
    assert np.abs(np.diff(v)).max() < 2 * w * a * (r[1] - r[0]) / a  # no jump anywhere (Lipschitz ~ omega)
    tail = (r > 0.5 * c * a) & (r < c * a)
    assert np.all(np.diff(v[tail]) <= 0)  # the cut-off only ever weakens the tail
    assert cutoff_factor(np.array([0.5 * c * a, c * a]), a, c).tolist() == [1.0, 0.0]


def test_field_is_wind_only_beyond_every_cutoff_and_adds_linearly():
    c, a, w = (2.0, 1.5), 0.2, 3.0
    state, params = one_eddy(c, a, w, wind=(0.5, -0.25))
    pts, _ = ring(c, 4.0 * a * 1.0001)
    u = eddy_velocity(state, params, pts)
    assert np.array_equal(u, np.tile([0.5, -0.25], (len(pts), 1)))


# ----------------------------------------------------------------------------------------------
# Divergence-free


def test_summed_field_is_divergence_free_by_central_differences():
    state, params = many_eddies()
    fld = build_field(state, params)
    rng = np.random.default_rng(5)
    pts = rng.random((4000, 2)) * [4.0, 3.0]
    a = state.radius
    d = np.hypot(pts[:, None, 0] - state.centres[None, :, 0], pts[:, None, 1] - state.centres[None, :, 1])
    h = 1e-5
    # the Rankine profile has a kink at r = a (its derivative jumps): central differences across it
    # are only O(1)-accurate, so points within a few steps of a core circle are left out
    pts = pts[np.all(np.abs(d - a[None, :]) > 4 * h, axis=1)]

    def u(p):
        return fld.velocity(p)

    ex, ey = np.array([h, 0.0]), np.array([0.0, h])
    dudx = (u(pts + ex)[:, 0] - u(pts - ex)[:, 0]) / (2 * h)
    dvdy = (u(pts + ey)[:, 1] - u(pts - ey)[:, 1]) / (2 * h)
    div = dudx + dvdy
    scale = np.abs(state.omega).max()
    # The terms themselves are O(omega): the test is not vacuous.
    assert np.abs(dudx).max() > 0.1 * scale
    # Tolerance: truncation h^2 |u'''| ~ (h / a_min)^2 omega ~ 4e-8 omega, plus round-off
    # eps |u| / h ~ 2e-16 * 2 m/s / 1e-5 m ~ 4e-11 /s; 1e-6 omega leaves a 25x margin.
    assert np.abs(div).max() < 1e-6 * scale


# ----------------------------------------------------------------------------------------------
# Kernels against their numpy references


def test_field_kernel_equals_dense_reference():
    state, params = many_eddies(seed=3, n=60)
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.random((3000, 2)) * [5.0, 4.0] - 0.5, state.centres])  # also outside, at centres
    w = state.omega * state.strength
    ref = field_velocity_reference(pts, state.centres, state.radius, w, params.cutoff, params.wind)
    got = build_field(state, params).velocity(pts)
    # tolerance: the kernel sums the eddies of a cell in another order, and reassociates (SIMD)
    assert np.allclose(got, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    skip = rng.integers(-1, state.count, len(pts))
    ref = field_velocity_reference(pts, state.centres, state.radius, w, params.cutoff, params.wind, skip)
    got = build_field(state, params).velocity(pts, skip=skip)
    assert np.allclose(got, ref, rtol=0, atol=1e-13 * np.abs(ref).max())


def test_advect_midpoint_kernel_equals_reference():
    state, params = many_eddies(seed=4)
    fld = build_field(state, params)
    rng = np.random.default_rng(1)
    x = rng.random((2000, 2)) * [4.0, 3.0]
    extra = rng.normal(size=x.shape) * 0.1
    x_out, v_out = np.empty_like(x), np.empty_like(x)
    advect_midpoint(x, extra, 0.02, np.zeros(0, dtype=np.int64), *fld.kernel_args(), x_out, v_out)
    w = state.omega * state.strength
    xr, vr = advect_midpoint_reference(x, extra, 0.02, state.centres, state.radius, w, params.cutoff, params.wind)
    # tolerance: summation order, as above, carried through one midpoint evaluation
    assert np.allclose(v_out, vr, rtol=0, atol=1e-12 * np.abs(vr).max())
    assert np.allclose(x_out, xr, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------------------------
# Births, growth, decay, removal


def test_births_per_clock_follow_the_spawn_rate():
    rate, n = 0.3, 4000
    params = EddyParams(spawn_rate=rate, growth_time=0.0, decay=0.5, remove_below=0.3, max_eddies=100_000)
    rng = np.random.default_rng(11)
    state = init_eddies(params, DOMAIN, rng)
    births, clocks_with_birth = [], 0
    for _ in range(n):
        before = state.births
        step_eddies(state, params, DT0, rng, DOMAIN)
        births.append(state.births - before)
        clocks_with_birth += births[-1] > 0
    # Poisson(n * rate) total: 4 standard deviations (a 6e-5 chance to fail for a correct model)
    assert abs(sum(births) - n * rate) < 4 * math.sqrt(n * rate)
    # clocks with a birth: Binomial(n, q), q = 1 - exp(-rate); 4 standard deviations again
    q = 1 - math.exp(-rate)
    assert abs(clocks_with_birth - n * q) < 4 * math.sqrt(n * q * (1 - q))
    assert state.dropped == 0


def test_spawn_rate_is_per_reference_clock_for_any_dt():
    rate, t_end = 0.4, 200.0 * DT0 * 10
    params = EddyParams(spawn_rate=rate, growth_time=0.0, decay=0.5, remove_below=0.3, max_eddies=100_000)
    for dt in (DT0, 3 * DT0, DT0 / 2):
        rng = np.random.default_rng(2)
        state = init_eddies(params, DOMAIN, rng)
        for _ in range(int(round(t_end / dt))):
            step_eddies(state, params, dt, rng, DOMAIN)
        expected = rate * t_end / DT0
        assert abs(state.births - expected) < 4 * math.sqrt(expected)  # Poisson, 4 sigma


def test_new_eddies_draw_radius_speed_and_direction_from_the_ranges_inside_the_spawn_boxes():
    boxes = (SpawnBox((0.5, 0.5), (1.0, 1.0)), SpawnBox((3.0, 2.0), (3.5, 2.8)))
    params = EddyParams(initial=2000, radius_min=0.1, radius_max=0.3, omega_min=2.0, omega_max=5.0, spawn=boxes,
                        max_eddies=2000)
    state = init_eddies(params, DOMAIN, np.random.default_rng(3))
    assert state.count == 2000
    assert state.radius.min() >= 0.1 and state.radius.max() <= 0.3
    assert np.abs(state.omega).min() >= 2.0 and np.abs(state.omega).max() <= 5.0
    in_box = [np.all((state.centres >= b.lower) & (state.centres <= b.upper), axis=1) for b in boxes]
    assert np.all(in_box[0] | in_box[1])
    # area-weighted: box areas 0.25 and 0.4 m^2; binomial 4 sigma on the count in the first box
    p = 0.25 / 0.65
    assert abs(in_box[0].sum() - 2000 * p) < 4 * math.sqrt(2000 * p * (1 - p))
    # direction: +/- with even odds (binomial, 4 sigma)
    assert abs((state.omega > 0).sum() - 1000) < 4 * math.sqrt(500)


def test_strength_grows_then_decays_by_the_factor_per_clock():
    decay, growth = 0.95, 0.2
    params = EddyParams(spawn_rate=0.0, growth_time=growth, decay=decay, remove_below=0.0, reference_dt=DT0)
    assert strength_at(np.array([0.0, growth / 2, growth]), params).tolist() == [0.0, 0.5, 1.0]  # smoothstep ramp
    for dt in (DT0, DT0 / 3):
        state = init_eddies(EddyParams(initial=1, growth_time=growth, decay=decay, remove_below=0.0), DOMAIN,
                            np.random.default_rng(0))
        state.age[:] = growth  # grown
        k = int(round(DT0 / dt))
        for n in range(1, 61):
            for _ in range(k):
                step_eddies(state, params, dt, np.random.default_rng(0), DOMAIN)
            # tolerance: the age is a sum of n*k floats, so the exponent is off by ~n*k ulps
            assert state.strength[0] == pytest.approx(decay**n, rel=1e-12)


def test_weak_eddies_are_removed_but_newborns_are_not():
    params = EddyParams(spawn_rate=0.0, growth_time=0.5, decay=0.9, remove_below=0.5)
    rng = np.random.default_rng(0)
    state = init_eddies(EddyParams(initial=1, growth_time=0.5), DOMAIN, rng)
    state.age[:] = 0.0
    state.strength[:] = 0.0  # a newborn is at strength 0, below the threshold, and must live
    n = 0
    while state.count:
        step_eddies(state, params, DT0, rng, DOMAIN)
        n += 1
    # 15 clocks of growth (0.5 s), then 0.9^k < 0.5 first at k = 7
    assert n == 15 + 7


def test_capacity_is_never_exceeded_and_refused_births_are_counted():
    params = EddyParams(spawn_rate=5.0, max_eddies=10, decay=1.0, growth_time=0.0)
    rng = np.random.default_rng(0)
    state = init_eddies(params, DOMAIN, rng)
    for _ in range(20):
        step_eddies(state, params, DT0, rng, DOMAIN)
        assert state.count <= 10
    assert state.births == 10 and state.dropped > 0
    assert state.births + state.dropped - state.removed >= state.count


# ----------------------------------------------------------------------------------------------
# Motion


def test_fixed_eddies_never_move_nor_decay():
    fixed = (FixedEddy((1.0, 1.0), 0.3, 2.0), FixedEddy((1.5, 1.2), 0.2, -3.0))
    params = EddyParams(wind=(0.5, 0.2), spawn_rate=0.5, initial=20, fixed=fixed, decay=0.9, max_eddies=200)
    rng = np.random.default_rng(0)
    state = init_eddies(params, DOMAIN, rng)
    start = state.centres[:2].copy()
    for _ in range(300):
        step_eddies(state, params, DT0, rng, DOMAIN)
        assert np.array_equal(state.centres[:2], start)
        assert state.fixed[:2].all() and np.array_equal(state.strength[:2], [1.0, 1.0])
    assert state.births > 50  # the free ones did come and go around them


def test_a_lone_free_eddy_moves_with_the_wind_only():
    params = EddyParams(wind=(0.3, -0.2), initial=1, decay=1.0, radius_min=0.2, radius_max=0.2)
    rng = np.random.default_rng(0)
    state = init_eddies(params, DOMAIN, rng)
    c0 = state.centres[0].copy()
    for _ in range(10):
        step_eddies(state, params, 0.05, rng, DOMAIN)
    # an eddy does not move itself: its own field at its centre is left out
    assert np.allclose(state.centres[0], c0 + 0.5 * np.array([0.3, -0.2]), rtol=0, atol=1e-14)


def test_two_equal_eddies_orbit_each_other_as_point_vortices():
    a, w, d = 0.1, 2.0, 0.3  # d = 3a: outside the cores, inside the exact part (c a / 2 = 5a)
    params = EddyParams(cutoff=10.0, decay=1.0, growth_time=0.0)
    state = EddyState(
        centres=np.array([[2.0 - d / 2, 1.5], [2.0 + d / 2, 1.5]]), radius=np.full(2, a), omega=np.full(2, w),
        age=np.zeros(2), strength=np.ones(2), fixed=np.zeros(2, bool), ids=np.arange(2),
    )
    rate = 2 * w * a * a / d**2  # each moves at omega a^2 / d about the midpoint, radius d / 2
    dt, steps = 0.01, 500
    rng = np.random.default_rng(0)
    for _ in range(steps):
        step_eddies(state, params, dt, rng, DOMAIN)
    sep = state.centres[1] - state.centres[0]
    angle = math.atan2(sep[1], sep[0])
    # tolerance: each eddy takes its midpoint step with the other held still, a splitting error of
    # O((rate dt)^2) per step; rate dt = 0.0044, so over 500 steps ~1e-2 relative at most
    assert np.linalg.norm(sep) == pytest.approx(d, rel=1e-2)
    assert angle == pytest.approx(rate * dt * steps, rel=1e-2)
    assert np.allclose(state.centres.mean(axis=0), [2.0, 1.5], atol=1e-6)


def test_eddies_bounce_off_walls_and_leave_through_open_faces():
    walls = Domain((0.0, 0.0), (1.0, 1.0), ())
    params = EddyParams(wind=(2.0, 0.0), initial=20, decay=1.0, skin=1e-3)
    rng = np.random.default_rng(0)
    state = init_eddies(params, walls, rng)
    for _ in range(100):
        step_eddies(state, params, DT0, rng, walls)
        assert np.all((state.centres >= 1e-3 - 1e-12) & (state.centres <= 1.0 - 1e-3 + 1e-12))
    assert state.count == 20
    open_right = Domain((0.0, 0.0), (1.0, 1.0), ("x+",))
    state = init_eddies(params, open_right, rng)
    for _ in range(30):
        step_eddies(state, params, DT0, rng, open_right)
    assert state.count == 0 and state.removed == 20


def test_same_seed_same_eddies():
    params = EddyParams(wind=(0.2, 0.1), spawn_rate=0.7, initial=10, max_eddies=64)
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(42)
        state = init_eddies(params, DOMAIN, rng)
        for _ in range(200):
            step_eddies(state, params, DT0, rng, DOMAIN)
        runs.append(state)
    for name in ("centres", "radius", "omega", "age", "strength", "fixed", "ids"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name))


# ----------------------------------------------------------------------------------------------
# Obstacles


def test_eddy_centres_never_inside_an_obstacle():
    from flowsim_core.obstacles import Obstacle, ObstacleSet

    cyl = Obstacle.from_file("assets/meshes/cylinder.stl", dimension=2, spacing=0.02, translate=(2.0, 1.5), scale=0.8)
    obstacles = ObstacleSet([cyl])
    params = EddyParams(wind=(0.8, 0.1), spawn_rate=2.0, initial=50, radius_min=0.05, radius_max=0.2,
                        max_eddies=300, decay=0.995)
    rng = np.random.default_rng(0)
    state = init_eddies(params, DOMAIN, rng, obstacles)
    assert not obstacles.exact_inside(state.centres).any()
    for _ in range(150):
        step_eddies(state, params, DT0, rng, DOMAIN, obstacles)
        assert not obstacles.exact_inside(state.centres).any()
        assert obstacles.signed_distance(state.centres).min() > 0
    assert state.births > 200


# ----------------------------------------------------------------------------------------------
# Parameters


def test_params_from_table_with_spawn_boxes_and_fixed_eddies():
    raw = {
        "wind": [0.5, 0.0], "spawn_rate": 0.2, "radius_min": 0.1, "radius_max": 0.3, "decay": 0.98,
        "spawn": [{"lower": [0.0, 0.0], "upper": [1.0, 1.0]}],
        "fixed": [{"centre": [0.5, 0.5], "radius": 0.2, "omega": -3.0}],
    }
    p = EddyParams.from_table(raw, reference_dt=0.01)
    assert p.wind == (0.5, 0.0) and p.reference_dt == 0.01
    assert p.spawn == (SpawnBox((0.0, 0.0), (1.0, 1.0)),)
    assert p.fixed == (FixedEddy((0.5, 0.5), 0.2, -3.0),)
    assert set(EDDY_SPECS) >= set(raw)


@pytest.mark.parametrize("raw", [
    {"windd": [0.0, 0.0]},
    {"decay": 1.5},
    {"cutoff": 1.0},
    {"radius_min": 0.5, "radius_max": 0.1},
    {"spawn": [{"lower": [1.0, 1.0], "upper": [0.0, 2.0]}]},
    {"spawn": {"lower": [0.0, 0.0], "upper": [1.0, 1.0]}},
    {"fixed": [{"centre": [0.5, 0.5], "radius": 0.2}]},
    {"fixed": [{"centre": [0.5, 0.5], "radius": 0.2, "omega": 1.0}], "max_eddies": 0},
])
def test_bad_params_are_refused(raw):
    with pytest.raises(ParamError):
        EddyParams.from_table(raw)
