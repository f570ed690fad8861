"""The 3D eddies: vortex filaments born as rings (MODEL.md §5.2), the 3D counterpart of eddies.py.
The field they make, the regularised Biot–Savart law, is `ring_field.py`; their parameters and the
layout of their state, `ring_params.py`.

Life of a ring, each clock (`step_rings`, phases in this order, as for the 2D eddies):
  move     every node of a free ring moves with the wind and the whole field, the ring's own
           included, so a ring travels at its self-induced speed and rings deform and stretch one
           another; second order, by the velocity at the midpoint's nodes with the field REBUILT
           there (a frozen field would be sampled ahead of a travelling ring). `integrator`: the
           midpoint predicted from each node's velocity now (midpoint, RK2, the default: the
           nodes' velocity evaluated twice a clock) or from its last velocity (extrapolated: once,
           as the smoke's default step; a ring born or resampled since the last clock has no last
           velocity and takes the midpoint rule's). Nodes bounce elastically off the walls and
           obstacles; a ring with more than half its nodes beyond an open face has left the domain
           (removed)
  resample segments longer than split_above * delta are split, shorter than merge_below * delta
           merged (MODEL.md §5.2: spacing far below delta blows a ring up), with a cubic midpoint
           through the four nodes about the segment (a chord's midpoint would shrink the ring)
  age      strength s(age) as the 2D eddies' (eddies.strength_at: closed form in age)
  remove   free rings past their growth weaker than `remove_below`
  birth    a Poisson number with mean spawn_rate * dt / dt0, centres uniform in the spawn boxes
           (volume-weighted; the domain when none) and outside obstacles, radius uniform in
           [radius_min, radius_max], |gamma| uniform in [circulation_min, circulation_max], negative
           with probability `reverse`, the axis uniform on the cap within `spread` of `axis`,
           delta = core * R. A birth past max_rings or max_nodes, or with no free spot after 32
           tries, is counted in `dropped`.

Given rings (the scene's [[eddies.fixed]]) come first: fixed ones never move, grow, decay nor die;
free ones (`free = true`: vortex-ring's, leapfrog's) start at full strength and live as born ones.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numba
import numpy as np

from .boundaries import collide
from .domain import Domain
from .eddies import check_spawn_regions, spawn_boxes, spawn_centres, strength_at
from .jit import JIT
from .params import ParamError
from .ring_field import RingField, build_ring_field, ring_centroid, ring_nodes, thin_ring_speed
from .ring_params import MIN_NODES, RingParams, RingState


def init_rings(params: RingParams, domain: Domain, rng: np.random.Generator, obstacles=None) -> RingState:
    """The scene's given rings, then `initial` free rings at full strength (age = growth_time)."""
    _check_fits(params, domain)
    state = empty_rings()
    for ring in params.fixed:
        nodes = ring_nodes(np.array(ring.centre), np.array(ring.normal), ring.radius, ring.nodes)
        _append(state, [nodes], np.array([ring.circulation]), np.array([ring.core * ring.radius]),
                np.array([ring.radius]), np.array([0.0 if not ring.free else params.growth_time]),
                np.array([not ring.free]))
    state.strength[:] = 1.0
    _birth(state, params, domain, rng, obstacles, params.initial, age=params.growth_time)
    return state


def empty_rings() -> RingState:
    return RingState(nodes=np.zeros((0, 3)), ring_start=np.zeros(1, dtype=np.int64), gamma=np.zeros(0),
                     delta=np.zeros(0), radius=np.zeros(0), age=np.zeros(0), strength=np.zeros(0),
                     fixed=np.zeros(0, dtype=np.bool_), ids=np.zeros(0, dtype=np.int64))


def build_field(state: RingState, params: RingParams) -> RingField:
    """The field of the rings as they are now: each ring's reach is `cutoff` times its size (the
    farthest node from its centre), so a stretched ring reaches as far as its farthest part."""
    return build_ring_field(state.nodes, state.ring_start, state.gamma * state.strength, state.delta,
                            params.cutoff * ring_sizes(state), np.array(params.wind, dtype=np.float64))


def ring_centres(state: RingState) -> np.ndarray:
    """(R, 3): the mean of each ring's nodes."""
    if state.count == 0:
        return np.zeros((0, 3))
    return np.add.reduceat(state.nodes, state.ring_start[:-1], axis=0) / state.sizes()[:, None]


def ring_sizes(state: RingState) -> np.ndarray:
    """(R,): each ring's farthest node from its centre (the mean of its nodes), m."""
    out = np.zeros(state.count)
    _ring_sizes(state.nodes, state.ring_start, out)
    return out


@numba.njit(**JIT)  # four times a clock: in numpy, 0.12 ms a call for flame-3d's rings
def _ring_sizes(nodes, ring_start, out):
    for r in range(ring_start.shape[0] - 1):
        s, e = ring_start[r], ring_start[r + 1]
        cx, cy, cz = ring_centroid(nodes, s, e)
        far2 = 0.0
        for k in range(s, e):
            far2 = max(far2, (nodes[k, 0] - cx) ** 2 + (nodes[k, 1] - cy) ** 2 + (nodes[k, 2] - cz) ** 2)
        out[r] = math.sqrt(far2)


def step_rings(state: RingState, params: RingParams, dt: float, rng: np.random.Generator, domain: Domain,
               obstacles=None, field: RingField | None = None) -> None:
    """One clock of the rings, in place: move -> resample -> age -> remove -> birth.

    `field`: the snapshot `build_field(state, params)` if the caller already made it this clock.
    """
    _move(state, params, dt, domain, obstacles, field)
    _resample(state, params)
    _age(state, params, dt)
    _remove_weak(state, params)
    births = int(rng.poisson(params.spawn_rate * dt / params.reference_dt)) if params.spawn_rate > 0 else 0
    _birth(state, params, domain, rng, obstacles, births, age=0.0)
    state.time += dt


def node_velocity(state: RingState, fld: RingField) -> np.ndarray:
    """(M, 3): the velocity of each node, the field (wind and every ring's polygon) plus the part of
    its own ring's curvature that the polygon leaves out.

    Near a node the filament is an arc y(s) = x + s t + kappa s^2 / 2 n; in the Rosenhead–Moore
    integral, dl x (x - y) = kappa s^2 / 2 b ds (b = t x n), so the arc from -l1 to l2 about the node
    induces Gamma kappa b / (4 pi) (f(l1) + f(l2)) / 2 with f(l) = asinh(l / delta) - l / sqrt(l^2 +
    delta^2), while the polygon's two straight segments through the node induce nothing there. Adding
    it back, kappa b from the circle through the node and its two neighbours, brings a polygon ring's
    speed to the thin-ring formula at a node spacing of about 2 delta, where the bare polygon is 15 %
    slow (MODEL.md §5.2; tests/test_rings.py)."""
    return _velocity_of_rings(state, fld, np.ones(state.count, dtype=np.bool_))


def _velocity_of_rings(state: RingState, fld: RingField, rings: np.ndarray) -> np.ndarray:
    """node_velocity of the nodes of the rings picked by `rings` (R,) bool, in their order."""
    if rings.all():
        nodes, start = state.nodes, state.ring_start
    else:
        nodes = state.nodes[np.repeat(rings, state.sizes())]
        start = np.concatenate([[0], np.cumsum(state.sizes()[rings])]).astype(np.int64)
    u = fld.velocity(nodes)
    if rings.any():
        _add_arc_correction(nodes, start, state.delta[rings], (state.gamma * state.strength)[rings], u)
    return u


@numba.njit(**JIT)
def _add_arc_correction(nodes, ring_start, delta, gamma, u):
    """u[i] += node_velocity's arc term at every node, e1 and e2 its segments in and out:
    kappa b = 2 (e1 x e2) / (|e1| |e2| |e1 + e2|), f(l) = asinh(l / delta) - l / sqrt(l^2 + delta^2)."""
    for r in range(ring_start.shape[0] - 1):
        s, e = ring_start[r], ring_start[r + 1]
        d = delta[r]
        coef = gamma[r] / (4.0 * math.pi)
        for i in range(s, e):
            p = i - 1 if i > s else e - 1
            q = i + 1 if i + 1 < e else s
            e1x, e1y, e1z = nodes[i, 0] - nodes[p, 0], nodes[i, 1] - nodes[p, 1], nodes[i, 2] - nodes[p, 2]
            e2x, e2y, e2z = nodes[q, 0] - nodes[i, 0], nodes[q, 1] - nodes[i, 1], nodes[q, 2] - nodes[i, 2]
            l1 = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
            l2 = math.sqrt(e2x * e2x + e2y * e2y + e2z * e2z)
            chord = math.sqrt((e1x + e2x) ** 2 + (e1y + e2y) ** 2 + (e1z + e2z) ** 2)
            f = 0.5 * (math.asinh(l1 / d) - l1 / math.sqrt(l1 * l1 + d * d)
                       + math.asinh(l2 / d) - l2 / math.sqrt(l2 * l2 + d * d))
            w = coef * f * 2.0 / max(l1 * l2 * chord, 1e-300)
            u[i, 0] += w * (e1y * e2z - e1z * e2y)
            u[i, 1] += w * (e1z * e2x - e1x * e2z)
            u[i, 2] += w * (e1x * e2y - e1y * e2x)


def _neighbour_nodes(state: RingState) -> tuple[np.ndarray, np.ndarray]:
    """(M,) int64 each: the node before and after each node round its own ring."""
    i = np.arange(state.node_count, dtype=np.int64)
    ring = state.ring_of_node()
    start, end = state.ring_start[ring], state.ring_start[ring + 1]
    prev = np.where(i == start, end - 1, i - 1)
    nxt = np.where(i == end - 1, start, i + 1)
    return prev, nxt


# --------------------------------------------------------------------------------------------------
# Phases


@numba.njit(**JIT)  # twice a clock: in numpy, 0.29 ms a call for flame-3d's rings
def _due_rings(nodes, ring_start, delta, fixed, merge_below, split_above, due):
    """due[r]: free ring r has a segment longer than split_above delta, or one shorter than
    merge_below delta while it has more than MIN_NODES nodes (_resampled's cases)."""
    for r in range(ring_start.shape[0] - 1):
        if fixed[r]:
            continue
        s, e = ring_start[r], ring_start[r + 1]
        lo = merge_below * delta[r] if e - s > MIN_NODES else -1.0
        hi = split_above * delta[r]
        for k in range(s, e):
            j = k + 1 if k + 1 < e else s
            length = math.sqrt((nodes[j, 0] - nodes[k, 0]) ** 2 + (nodes[j, 1] - nodes[k, 1]) ** 2
                               + (nodes[j, 2] - nodes[k, 2]) ** 2)
            if length < lo or length > hi:
                due[r] = True
                break


def _move(state: RingState, params: RingParams, dt: float, domain: Domain, obstacles, fld) -> None:
    """Free rings' nodes by the velocity at the midpoint, through the field rebuilt there, then
    collide; each node's velocity is kept for the next clock's prediction (module docstring)."""
    free_node = ~np.repeat(state.fixed, state.sizes())
    if not free_node.any():
        return
    x0 = state.nodes
    mid = replace(state, velocity=None).copy()  # the midpoint's nodes: their last velocity is not read
    mid.nodes = np.where(free_node[:, None], x0 + 0.5 * dt * _predicting_velocity(state, params, fld), x0)
    v = node_velocity(mid, build_field(mid, params))
    x_old = np.ascontiguousarray(x0[free_node])
    x_new = x_old + dt * v[free_node]
    v_free = np.ascontiguousarray(v[free_node])
    left, _ = collide(domain, obstacles, x_old, x_new, v_free, params.skin, 1.0)  # elastic
    state.nodes[free_node] = x_new
    v[free_node] = v_free  # as reflected: the velocity it leaves with
    state.velocity = v
    if left.any():
        out = np.zeros(state.node_count, dtype=np.bool_)
        out[np.flatnonzero(free_node)[left]] = True
        gone = np.add.reduceat(out.astype(np.int64), state.ring_start[:-1]) * 2 > state.sizes()
        if gone.any():
            _drop(state, gone)


def _predicting_velocity(state: RingState, params: RingParams, fld) -> np.ndarray:
    """(M, 3): the velocity that predicts each node's midpoint: its last velocity (extrapolated),
    else its velocity now in the clock's field `fld` (midpoint, or a ring with no last velocity)."""
    last = state.velocity if params.integrator == "extrapolated" else None
    fresh = np.ones(state.count, dtype=np.bool_) if last is None else np.isnan(last[state.ring_start[:-1], 0])
    fresh &= ~state.fixed  # born or resampled since (a fixed ring's nodes never move)
    if last is not None and not fresh.any():
        return last
    fld = build_field(state, params) if fld is None else fld
    if last is None:
        return node_velocity(state, fld)
    u = last.copy()
    u[np.repeat(fresh, state.sizes())] = _velocity_of_rings(state, fld, fresh)
    return u


def _resample(state: RingState, params: RingParams) -> None:
    """Split the long segments and merge the short ones of every free ring (module docstring)."""
    if state.count == 0:
        return
    # the rings that have a segment to split or merge, found for all at once: most steps none has
    due = np.zeros(state.count, dtype=np.bool_)
    _due_rings(state.nodes, state.ring_start, state.delta, state.fixed, params.merge_below, params.split_above, due)
    if not due.any():
        return
    rings = []
    changed = np.zeros(state.count, dtype=np.bool_)
    budget = params.max_nodes - state.node_count
    for r in range(state.count):
        nodes = state.nodes[state.ring_start[r]:state.ring_start[r + 1]]
        if due[r]:
            new, refused = _resampled(nodes, state.delta[r], params, budget)
            budget -= len(new) - len(nodes)
            state.split_refused += refused
            changed[r] = len(new) != len(nodes)
            nodes = new
        rings.append(nodes)
    if changed.any():
        sizes = np.array([len(n) for n in rings], dtype=np.int64)
        if state.velocity is not None:  # a resampled ring's nodes have no last velocity
            kept = state.velocity[np.repeat(~changed, state.sizes())]
            state.velocity = np.full((int(sizes.sum()), 3), np.nan)
            state.velocity[np.repeat(~changed, sizes)] = kept
        state.nodes = np.concatenate(rings)
        state.ring_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)


def _resampled(nodes: np.ndarray, delta: float, params: RingParams, budget: int) -> tuple[np.ndarray, int]:
    """One ring's nodes after one pass of merging (non-adjacent short segments, down to MIN_NODES)
    and splitting (the long ones, within `budget` new nodes) -> (nodes, splits refused)."""
    lengths = np.linalg.norm(np.roll(nodes, -1, axis=0) - nodes, axis=1)  # segment k: node k -> k + 1
    short = np.flatnonzero(lengths < params.merge_below * delta)
    if len(short) and len(nodes) > MIN_NODES:
        merge: list[int] = []
        last = -2
        for k in short:  # non-adjacent segments, so that each node is merged at most once
            if k - last >= 2 and not (k == len(nodes) - 1 and merge and merge[0] == 0):
                merge.append(int(k))
                last = int(k)
        merge = merge[:len(nodes) - MIN_NODES]
        mids = _cubic_midpoints(nodes, np.array(merge))
        keep = np.ones(len(nodes), dtype=np.bool_)
        nxt = (np.array(merge) + 1) % len(nodes)
        nodes = nodes.copy()
        nodes[merge] = mids
        keep[nxt] = False
        nodes = nodes[keep]
        lengths = np.linalg.norm(np.roll(nodes, -1, axis=0) - nodes, axis=1)
    long = np.flatnonzero(lengths > params.split_above * delta)
    refused = max(len(long) - max(budget, 0), 0)
    long = long[:max(budget, 0)]
    if len(long) == 0:
        return nodes, refused
    mids = _cubic_midpoints(nodes, long)
    return np.insert(nodes, long + 1, mids, axis=0), refused


def _cubic_midpoints(nodes: np.ndarray, k: np.ndarray) -> np.ndarray:
    """The midpoints of segments k (node k -> k + 1) on the cubic through nodes k-1 .. k+2 of the
    closed loop: (-p0 + 9 p1 + 9 p2 - p3) / 16, exact for a cubic, within O(h^4) of a smooth curve."""
    m = len(nodes)
    p0, p1, p2, p3 = (nodes[(k + s) % m] for s in (-1, 0, 1, 2))
    return (-p0 + 9.0 * p1 + 9.0 * p2 - p3) / 16.0


def _age(state: RingState, params: RingParams, dt: float) -> None:
    state.age += dt
    free = ~state.fixed
    state.strength[free] = strength_at(state.age[free], params)


def _remove_weak(state: RingState, params: RingParams) -> None:
    gone = ~state.fixed & (state.age >= params.growth_time) & (state.strength < params.remove_below)
    if gone.any():
        _drop(state, gone)


def _drop(state: RingState, gone: np.ndarray) -> None:
    """Remove rings (gone (R,) bool) and their nodes."""
    state.removed += int(gone.sum())
    keep_node = ~np.repeat(gone, state.sizes())
    sizes = state.sizes()[~gone]
    state.nodes = state.nodes[keep_node]
    if state.velocity is not None:
        state.velocity = state.velocity[keep_node]
    state.ring_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    for name in RingState.ROWS:
        setattr(state, name, getattr(state, name)[~gone])


def _append(state: RingState, rings: list[np.ndarray], gamma, delta, radius, age, fixed) -> None:
    """Add rings (a list of (m, 3) node arrays) with their rows; ids in order of birth."""
    n = len(rings)
    state.nodes = np.concatenate([state.nodes] + [np.asarray(r, dtype=np.float64) for r in rings])
    if state.velocity is not None:  # a ring just born has no last velocity
        state.velocity = np.concatenate([state.velocity, np.full((len(state.nodes) - len(state.velocity), 3), np.nan)])
    state.ring_start = np.concatenate([state.ring_start, state.ring_start[-1] + np.cumsum([len(r) for r in rings])])
    state.ring_start = state.ring_start.astype(np.int64)
    rows = dict(gamma=gamma, delta=delta, radius=radius, age=age, strength=np.ones(n), fixed=fixed,
                ids=np.arange(state.next_id, state.next_id + n, dtype=np.int64))
    for name, value in rows.items():
        setattr(state, name, np.concatenate([getattr(state, name), np.asarray(value, dtype=getattr(state, name).dtype)]))
    state.next_id += n


def _check_fits(params: RingParams, domain: Domain) -> None:
    """Refuse what cannot live in this domain: a 3D domain, spawn boxes inside it, rings no wider
    than it, given rings inside it."""
    if domain.dimension != 3:
        raise ParamError("eddies: vortex rings need a 3D domain")
    check_spawn_regions(params, domain)
    extent = float(np.min(np.subtract(domain.upper, domain.lower)))
    if (params.spawn_rate > 0 or params.initial > 0) and 2.0 * params.radius_max > extent:
        raise ParamError(f"eddies.radius_max: a ring {2 * params.radius_max:g} m across does not fit in the domain "
                         f"(its smallest side is {extent:g} m)")
    for k, ring in enumerate(params.fixed):
        nodes = ring_nodes(np.array(ring.centre), np.array(ring.normal), ring.radius, ring.nodes)
        if np.any(nodes < domain.lower) or np.any(nodes > domain.upper):
            raise ParamError(f"eddies.fixed[{k}]: a ring of radius {ring.radius:g} m at {ring.centre} does not fit in "
                             "the domain")


def _random_axes(params: RingParams, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) unit axes uniform on the spherical cap within `spread` of `axis`."""
    axis = np.array(params.axis, dtype=np.float64)
    axis /= np.linalg.norm(axis)
    cos_t = 1.0 - rng.random(n) * (1.0 - math.cos(math.radians(params.spread)))
    sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
    phi = rng.random(n) * 2.0 * math.pi
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return (cos_t[:, None] * axis + (sin_t * np.cos(phi))[:, None] * e1 + (sin_t * np.sin(phi))[:, None] * e2)


def _birth(state: RingState, params: RingParams, domain: Domain, rng: np.random.Generator, obstacles, n: int,
           age: float) -> None:
    """Add up to n free rings; the rest are counted in `dropped`."""
    if n <= 0:
        return
    room = min(max(params.max_rings - state.count, 0), max(params.max_nodes - state.node_count, 0) // params.nodes)
    state.dropped += max(n - room, 0)
    n = min(n, room)
    if n == 0:
        return
    centres = spawn_centres(*spawn_boxes(params, domain), n, rng, obstacles, params.skin)
    state.dropped += n - len(centres)
    n = len(centres)
    if n == 0:
        return
    radius = rng.uniform(params.radius_min, params.radius_max, n)
    circulation = rng.uniform(params.circulation_min, params.circulation_max, n)
    sign = np.where(rng.random(n) < params.reverse, -1.0, 1.0)
    axes = _random_axes(params, n, rng)
    rings = [ring_nodes(centres[k], axes[k], radius[k], params.nodes) for k in range(n)]
    _append(state, rings, sign * circulation, params.core * radius, radius, np.full(n, age),
            np.zeros(n, dtype=np.bool_))
    state.strength[-n:] = strength_at(np.full(n, age), params)
    state.births += n


# --------------------------------------------------------------------------------------------------
# Accuracy: an isolated ring's speed against the thin-ring formula


def ring_axes(state: RingState) -> np.ndarray:
    """(R, 3) unit axes: the direction of each polygon's vector area, 1/2 sum y_k x y_(k+1) (the
    right-hand rule of the node order: with positive circulation, the way a ring travels)."""
    if state.count == 0:
        return np.zeros((0, 3))
    _, nxt = _neighbour_nodes(state)
    area = np.add.reduceat(0.5 * np.cross(state.nodes, state.nodes[nxt]), state.ring_start[:-1], axis=0)
    return area / np.linalg.norm(area, axis=1)[:, None]


def ring_radii(state: RingState) -> np.ndarray:
    """(R,): each ring's mean node distance from its centre, m."""
    if state.count == 0:
        return np.zeros(0)
    far = np.linalg.norm(state.nodes - np.repeat(ring_centres(state), state.sizes(), axis=0), axis=1)
    return np.add.reduceat(far, state.ring_start[:-1]) / state.sizes()


def split_note(model: str, state: RingState) -> str | None:
    """One line for people when the node budget has refused splits (the rings then stay as coarse
    as they were, and their field less exact where they stretch), else None."""
    if not state.split_refused:
        return None
    return (f"{model}: the node budget ({model}.eddies.max_nodes) refused {state.split_refused:,} ring splits "
            f"with {state.node_count:,} nodes alive; raise it, or lower {model}.eddies.spawn_rate")


def isolated_ring_speed(start: RingState, end: RingState, elapsed: float) -> tuple[float, float] | None:
    """(measured, formula) m/s for a field of one free ring, alive from `start` to `end` (`elapsed`
    s apart): its centre's travel along its starting axis over the time, against the thin-ring speed
    U = Gamma / (4 pi R) (ln(8 R / delta) - 1) at its starting radius and circulation; None when the
    field holds any other ring (their induction is not in the formula) or none."""
    if start.count != 1 or end.count != 1 or start.ids[0] != end.ids[0] or start.fixed[0] or elapsed <= 0:
        return None
    travel = float(np.dot(ring_centres(end)[0] - ring_centres(start)[0], ring_axes(start)[0]))
    gamma = float(start.gamma[0] * start.strength[0])
    return travel / elapsed, thin_ring_speed(gamma, float(ring_radii(start)[0]), float(start.delta[0]))
