"""The 3D eddies' life (flowsim_core.rings): a vortex ring's speed against the thin-ring formula,
leapfrogging, resampling, births, decay, walls and open faces, and bad input."""

import math

import numpy as np
import pytest

from flowsim_core.domain import Domain
from flowsim_core.params import INTEGRATORS, ParamError
from flowsim_core.ring_field import ring_nodes, thin_ring_speed
from flowsim_core.ring_params import MIN_NODES, GivenRing, RingParams, RingState, SpawnBox3
from flowsim_core.rings import (
    _birth,
    _drop,
    _resampled,
    build_field,
    init_rings,
    isolated_ring_speed,
    node_velocity,
    ring_axes,
    ring_centres,
    ring_radii,
    step_rings,
)

BOX = Domain.from_table({"lower": [-1.0, -1.0, -1.0], "upper": [1.0, 3.0, 1.0]}, 3)


def lone_ring(radius=0.1, gamma=0.05, core=0.1, nodes=32, **kw) -> RingParams:
    """One free ring at the origin travelling up +y; no decay, no births."""
    return RingParams(fixed=(GivenRing((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), radius, gamma, core, nodes, True),),
                      decay=1.0, growth_time=0.0, **kw)


def travel(params: RingParams, seconds: float, dt: float = 1.0 / 60.0, domain: Domain = BOX):
    rng = np.random.default_rng(0)
    state = init_rings(params, domain, rng)
    start = state.copy()
    steps = int(round(seconds / dt))
    for _ in range(steps):
        step_rings(state, params, dt, rng, domain)
    return start, state, steps * dt


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("r_over_delta, nodes", [(10, 32), (20, 64)])
def test_a_thin_ring_travels_at_the_formulas_speed(r_over_delta, nodes, integrator):
    # U = Gamma/(4 pi R) (ln(8R/delta) - 1) for a Rosenhead-Moore core; direct quadrature puts the
    # formula within 0.17 % of the exact integral at R/delta = 10 (0.04 % at 20). The polygon's nodes
    # (spacing 2 delta here) with their curvature term measure +1.25 % and +0.6 %: 2 % is the
    # tolerance the model promises from R/delta = 10 at this spacing. A ring travelling uniformly is
    # followed exactly by either step (its velocity is the same at every clock).
    start, end, elapsed = travel(lone_ring(core=1.0 / r_over_delta, nodes=nodes, integrator=integrator), 1.0)
    measured, formula = isolated_ring_speed(start, end, elapsed)
    assert formula == pytest.approx(thin_ring_speed(0.05, 0.1, 0.1 / r_over_delta))
    assert measured == pytest.approx(formula, rel=0.02)
    # it travels along its axis, neither sideways nor out of round (a ring's symmetry)
    assert np.allclose(ring_centres(end)[0][[0, 2]], 0.0, atol=1e-9)
    assert ring_radii(end)[0] == pytest.approx(0.1, rel=1e-3)


def test_the_curvature_term_is_what_the_straight_segments_leave_out():
    # A 32-gon's nodes with the arc term move as the nodes of a 2048-gon (a close approximation of
    # the smooth ring, its spacing delta/32) move by the segments alone; without the term the
    # 32-gon lags by 15 % (the local induction of the arc its two segments through the node miss).
    coarse = init_rings(lone_ring(nodes=32), BOX, np.random.default_rng(0))
    fine = init_rings(lone_ring(nodes=2048), BOX, np.random.default_rng(0))
    params = lone_ring()
    u_fine = build_field(fine, params).velocity(fine.nodes)[:, 1].mean()
    u_coarse = node_velocity(coarse, build_field(coarse, params))[:, 1].mean()
    u_bare = build_field(coarse, params).velocity(coarse.nodes)[:, 1].mean()
    assert u_coarse == pytest.approx(u_fine, rel=0.015)
    assert u_bare < 0.9 * u_fine


def test_two_coaxial_rings_leapfrog():
    # The classic (Helmholtz): of two coaxial rings of equal circulation, the rear one shrinks, speeds
    # up and passes through the front one, which widens; then they swap. Here 6 cm apart, R = 10 cm.
    rings = tuple(GivenRing((0.0, y, 0.0), (0.0, 1.0, 0.0), 0.1, 0.05, 0.1, 32, True) for y in (0.0, 0.06))
    params = RingParams(fixed=rings, decay=1.0, growth_time=0.0)
    rng = np.random.default_rng(0)
    state = init_rings(params, BOX, rng)
    leader = []
    passing_radii = []
    for _ in range(150):  # 2.5 s
        step_rings(state, params, 1.0 / 60.0, rng, BOX)
        y = ring_centres(state)[:, 1]
        r = ring_radii(state)
        if leader and leader[-1] != int(np.argmax(y)):
            passing_radii.append(r[int(np.argmax(y))] < r[int(np.argmin(y))])  # the one passing is the smaller
        leader.append(int(np.argmax(y)))
    assert leader[0] == 1  # the front ring leads at first
    assert len(passing_radii) >= 2  # the rear one passes, then the other passes back
    assert all(passing_radii)


def leapfrog_nodes(integrator: str, dt: float, seconds: float = 1.0) -> np.ndarray:
    """The nodes of two leapfrogging rings (test_two_coaxial_rings_leapfrog's) after `seconds`,
    their node count held (no resampling), so that runs at every dt compare node by node."""
    rings = tuple(GivenRing((0.0, y, 0.0), (0.0, 1.0, 0.0), 0.1, 0.05, 0.1, 32, True) for y in (0.0, 0.06))
    params = RingParams(fixed=rings, decay=1.0, growth_time=0.0, split_above=1000.0, merge_below=0.0,
                        integrator=integrator)
    rng = np.random.default_rng(0)
    state = init_rings(params, BOX, rng)
    for _ in range(int(round(seconds / dt))):
        step_rings(state, params, dt, rng, BOX)
    return state.nodes


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_both_ring_steps_are_second_order_where_rings_deform_one_another(integrator):
    # Two leapfrogging rings shrink, widen and pass through each other: their nodes' paths curve,
    # unlike a lone ring's. Against a run at dt/8 by the midpoint rule, a second-order step's error
    # falls by 2^2 = 4 when dt halves; measured 4.5 (midpoint) and 5.0 (extrapolated) at these dt
    # (the next order's terms), so at least 3 is asked. At the scenes' clock of 1/60 s both stay
    # within 1 % of R after the second.
    reference = leapfrog_nodes("midpoint", 1.0 / 480.0)
    errors = [np.abs(leapfrog_nodes(integrator, dt) - reference).max() for dt in (1.0 / 30.0, 1.0 / 60.0)]
    assert errors[0] / errors[1] > 3.0
    assert errors[1] < 0.01 * 0.1


def test_the_extrapolated_step_predicts_a_ring_with_no_last_velocity_by_its_velocity_now():
    rings = tuple(GivenRing((0.0, y, 0.0), (0.0, 1.0, 0.0), 0.1, 0.05, 0.1, 32, True) for y in (0.0, 0.06))
    params = {k: RingParams(fixed=rings, decay=1.0, growth_time=0.0, integrator=k) for k in INTEGRATORS}
    dt = 1.0 / 60.0
    # no ring has a last velocity before the first clock: that clock is the midpoint rule's, to the bit
    first = {}
    for name, p in params.items():
        rng = np.random.default_rng(0)
        first[name] = init_rings(p, BOX, rng)
        step_rings(first[name], p, dt, rng, BOX)
    assert np.array_equal(first["extrapolated"].nodes, first["midpoint"].nodes)
    state = first["extrapolated"]
    assert state.velocity.shape == state.nodes.shape and np.isfinite(state.velocity).all()
    # a ring born since has none: its nodes are predicted by their velocity now, the others' by their last
    p = params["extrapolated"]
    _birth(state, p, BOX, np.random.default_rng(1), None, 1, age=0.0)
    born = np.arange(state.node_count) >= state.ring_start[2]
    assert np.isnan(state.velocity[born]).all() and np.isfinite(state.velocity[~born]).all()
    given = state.copy()
    given.velocity[born] = node_velocity(state, build_field(state, p))[born]
    for s in (state, given):
        step_rings(s, p, dt, np.random.default_rng(2), BOX)
    assert np.array_equal(state.nodes, given.nodes)
    # a ring removed takes its nodes' velocities with it
    _drop(state, np.array([False, True, False]))
    assert np.array_equal(state.velocity, given.velocity[np.repeat([True, False, True], given.sizes())])
    assert len(state.velocity) == state.node_count
    # so has a ring resampled since: a 12-gon at 5.2 delta spacing is split as it ends its first clock
    coarse = lone_ring(nodes=12, integrator="extrapolated")
    rng = np.random.default_rng(0)
    state = init_rings(coarse, BOX, rng)
    step_rings(state, coarse, dt, rng, BOX)
    assert state.node_count == 24 and state.velocity.shape == (24, 3) and np.isnan(state.velocity).all()


def test_resampling_splits_long_segments_on_the_curve_and_merges_short_ones():
    params = RingParams(split_above=3.0, merge_below=0.8)
    delta = 0.01
    coarse = ring_nodes(np.zeros(3), np.array([0.0, 1.0, 0.0]), 0.1, 12)  # spacing 5.2 delta: all split
    split, refused = _resampled(coarse, delta, params, budget=1000)
    assert len(split) == 24 and refused == 0
    # the cubic midpoint of nodes at angles -t, 0, t, 2t of a circle lies at radius
    # R (18 cos(t/2) - 2 cos(3t/2)) / 16, within O(t^4) of R: here 1.7e-3 R (a chord's midpoint: 3.4e-2 R)
    t = 2 * math.pi / 12
    expected = 0.1 * (18 * math.cos(t / 2) - 2 * math.cos(3 * t / 2)) / 16
    radii = np.linalg.norm(split, axis=1)
    assert np.allclose(radii[1::2], expected, rtol=1e-12) and np.allclose(radii[::2], 0.1, rtol=1e-12)
    few, refused = _resampled(coarse, delta, params, budget=5)
    assert len(few) == 17 and refused == 7  # the node budget is kept and what it refused counted
    dense = ring_nodes(np.zeros(3), np.array([0.0, 1.0, 0.0]), 0.1, 200)  # spacing 0.31 delta: merged
    merged, _ = _resampled(dense, delta, params, budget=0)
    assert len(merged) == 100  # one pass merges every other segment
    t = 2 * math.pi / 200
    assert np.allclose(np.linalg.norm(merged, axis=1), 0.1 * (18 * math.cos(t / 2) - 2 * math.cos(3 * t / 2)) / 16,
                       rtol=1e-12)
    tiny = ring_nodes(np.zeros(3), np.array([0.0, 1.0, 0.0]), 0.001, 8)
    assert len(_resampled(tiny, delta, params, budget=0)[0]) == MIN_NODES  # never fewer


def test_births_follow_the_spawn_rate_boxes_cone_and_sense():
    params = RingParams(spawn_rate=0.5, radius_min=0.05, radius_max=0.08, circulation_min=0.01,
                        circulation_max=0.02, axis=(0.0, 0.0, 1.0), spread=20.0, reverse=0.25, growth_time=0.0,
                        decay=1.0, max_rings=2000, max_nodes=200_000,
                        spawn=(SpawnBox3((-0.5, 1.0, -0.5), (0.5, 2.0, 0.5)),))
    state = init_rings(params, BOX, np.random.default_rng(1))
    rng = np.random.default_rng(2)
    clocks = 1200
    for _ in range(clocks):
        births = int(rng.poisson(params.spawn_rate))
        _birth(state, params, BOX, rng, None, births, age=0.0)
    # Poisson: mean spawn_rate per reference clock; 600 expected, sd 24.5: 5 sd
    assert abs(state.count - 600) < 5 * math.sqrt(600)
    c = ring_centres(state)
    assert np.all((c >= [-0.5, 1.0, -0.5]) & (c <= [0.5, 2.0, 0.5]))
    cos_axis = ring_axes(state) @ np.array([0.0, 0.0, 1.0])
    assert cos_axis.min() >= math.cos(math.radians(20.0)) - 1e-9
    assert np.all((ring_radii(state) > 0.05 * 0.99) & (ring_radii(state) < 0.08))
    negative = np.mean(state.gamma < 0)
    assert abs(negative - 0.25) < 5 * math.sqrt(0.25 * 0.75 / state.count)  # binomial, 5 sd
    assert np.allclose(state.delta, params.core * state.radius)


def test_strength_decays_in_closed_form_in_age_whatever_the_clock():
    # the same age gives the same strength at dt and dt / 4 (eddies.strength_at, as in 2D)
    params = RingParams(initial=1, decay=0.97, growth_time=0.2, radius_min=0.05, radius_max=0.05)
    out = []
    for dt in (1.0 / 30.0, 1.0 / 120.0):
        rng = np.random.default_rng(0)
        state = init_rings(params, BOX, rng)
        for _ in range(int(round(1.0 / dt))):
            step_rings(state, params, dt, rng, BOX)
        out.append(state.strength[0])
    past = (1.0 + params.growth_time - params.growth_time) / params.reference_dt  # age 1.2 s: 1 s past growth
    assert out[0] == pytest.approx(out[1], rel=1e-9)
    assert out[0] == pytest.approx(0.97 ** past, rel=1e-9)


def test_a_ring_bounces_off_a_closed_wall_and_leaves_through_an_open_face():
    closed = Domain.from_table({"lower": [-0.5, -0.5, -0.5], "upper": [0.5, 0.3, 0.5]}, 3)
    _, state, _ = travel(lone_ring(), 4.0, domain=closed)  # at 0.135 m/s it reaches y = 0.3 in 2.2 s
    assert state.count == 1
    assert np.all(state.nodes[:, 1] <= 0.3) and np.all(state.nodes >= -0.5)
    opened = Domain.from_table({"lower": [-0.5, -0.5, -0.5], "upper": [0.5, 0.3, 0.5], "open": ["y+"]}, 3)
    _, state, _ = travel(lone_ring(), 4.0, domain=opened)
    assert state.count == 0 and state.removed == 1


@pytest.mark.parametrize("raw, words", [
    ({"radius_max": 1.5, "initial": 1}, "does not fit in the domain"),
    ({"core": 0.0}, "out of range"),
    ({"core": -0.1}, "out of range"),
    ({"wind": [float("nan"), 0.0, 0.0]}, "must be finite"),
    ({"max_nodes": 10**9}, "out of range"),
    ({"merge_below": 2.0, "split_above": 3.0}, "at most half of split_above"),
    ({"axis": [0.0, 0.0, 0.0]}, "no direction"),
    ({"fixed": [{"centre": [0.0, 0.0, 0.0], "normal": [0.0, 1.0, 0.0], "radius": 5.0, "circulation": 0.1}]},
     "does not fit in the domain"),
    ({"fixed": [{"centre": [0.0, float("nan"), 0.0], "normal": [0.0, 1.0, 0.0], "radius": 0.1, "circulation": 0.1}]},
     "must be finite"),
    ({"wind": [1.0, 0.0]}, "expected 3 components"),
])
def test_bad_ring_settings_are_refused_in_one_line(raw, words):
    with pytest.raises(ParamError, match=words) as info:
        init_rings(RingParams.from_table(raw), BOX, np.random.default_rng(0))
    assert "\n" not in str(info.value)


def test_state_copy_is_deep_and_rows_stay_aligned():
    state = init_rings(RingParams(initial=3, spawn_rate=0.0), BOX, np.random.default_rng(0))
    copy = state.copy()
    copy.nodes[0] += 1.0
    assert not np.allclose(copy.nodes[0], state.nodes[0])
    assert isinstance(copy, RingState)
    assert all(len(getattr(state, k)) == state.count for k in RingState.ROWS)
    assert state.ring_start[-1] == state.node_count
