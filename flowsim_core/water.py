"""Water as "fluid particles" (MODEL.md §1; the paper's §2), in 2D and 3D from one code path.

Each particle o perceives the ball C of radius R around it and follows four rules, all read from
the same snapshot of positions and velocities (Jacobi style: deterministic, parallel, independent
of particle order):

  (a) pressure   v += dt * alpha * sum_j n_j / r_eff^2       n_j: unit vector from j to o
  (b) gravity    v += dt * g
  (c) viscosity  v += (1 - (1 - beta*S)^(dt/dt0)) * (vbar - v)
                 vbar = sum_j w_j v_j / sum_j w_j,  S = sum_j w_j / W_C,  w(r) = exp(-gamma r / R)
  (d) collision  elastic reflection off obstacles and walls (restitution e)

then symplectic Euler: velocity first, then position, then collisions. At the scene's reference
clock dt0 this is the paper's per-clock update exactly (its per-clock alpha is alpha*dt0, its beta
is beta); as dt -> 0 it converges. W_C is the paper's lattice normaliser: the weights of the points
of a lattice of spacing h inside C, so a particle with few neighbours (spray, a free surface) feels
proportionally less viscosity. r_eff = max(r, softening*h) is the named softening of rule (a)'s
1/r^2: without it two particles that meet get an unbounded push (tests show that failure).

Rule (a) has three forms (`water.pressure`):
  paper    alpha sum_{j in C} n_j / r_eff^2: the paper's. It always pushes, so water behaves like a
           gas: with nothing to hold it, a block expands, and under gravity it is held up only by
           compression (a dam-break column that rests at its height 2L has S ~ 2 at its foot).
  contact  alpha sum_{r_j < rho} n_j (1/r_eff^2 - 1/rho^2), rho = pressure_radius <= R: a push
           between near neighbours only, which vanishes at rho, so a free surface holds; but a
           column still rests on compression (S ~ 1.8 at the foot at alpha = 30 g h^2).
  density  alpha sum_{j in C} n_j / r_eff^2 * (P_o + P_j) / 2,  P = max(0, S - 1): the paper's
           sum referenced to a rest density. Water at or below the rest lattice's fill is not
           pushed, only compression pushes, as pressure does in a liquid; each pair's weight is the
           mean of its two excesses, so the pair's pushes still cancel (momentum is conserved) and
           a surface particle (S < 1) is held up by the compressed water beneath it. S comes from
           a first pass over the same snapshot (fill_kernel), not from the previous step: a lagged
           S would be a delayed spring, and the step would depend on the last one's positions.
           Here alpha is a stiffness (a sound speed of about sqrt(alpha pi R / 2 h^2) in 2D,
           sqrt(alpha pi R^2 / 3 h^3) in 3D, from the sum's continuum limit) and must be far larger
           than in the other forms for the same compression.

This module holds the state and the step; the parameters are in water_params.py, and the numba
kernels, with the numpy twin of rules (a)-(c), in water_kernels.py.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from .boundaries import carried_clearance, collide
from .domain import Domain
from .jit import N_CHUNKS, serial_if_small
from .neighbours import CellGrid
from .params import ParamError
from .particles import append_rows, keep_rows, sort_by_cell
from .pbf import step_pbf
from .water_kernels import fill_kernel, hold_zones_kernel, water_velocity_kernel
from .water_params import BOX_SPECS as BOX_SPECS
from .water_params import MAX_LAYERS_PER_STEP as MAX_LAYERS_PER_STEP
from .water_params import MAX_SETTLE_STEPS as MAX_SETTLE_STEPS
from .water_params import METHODS as METHODS
from .water_params import PRESSURE_FORMS as PRESSURE_FORMS
from .water_params import WATER_SPECS as WATER_SPECS
from .water_params import Box as Box
from .water_params import WaterParams as WaterParams
from .water_params import lattice_count as lattice_count
from .water_params import lattice_weight as lattice_weight

SETTLE_PROGRESS_EVERY = 0.1  # s between calls of settle_water's progress callback, at least


@dataclass
class WaterState:
    """Particles of one water body.

    positions:  (N, D) float64, m
    velocities: (N, D) float64, m/s
    ids:        (N,) int64, unique, in order of birth (particles are reordered by cell every step)
    fill:       (N,) float64, S = sum_j w_j / W_C from the last step (1 inside a rest lattice)
    emit_phase: (E,) float64, m travelled by each emitter's inflow since its last layer
    clearance:  (N,) float64, m: how far each particle may move and stay clear of the obstacles'
                collision skin, as the last step's collisions left it (ObstacleSet.collide_flags;
                negative: not known), valid for the obstacles, poses and skin in `clearance_for`
    """

    ROWS: ClassVar[tuple[str, ...]] = ("positions", "velocities", "ids", "fill", "clearance")  # one row per particle

    positions: np.ndarray
    velocities: np.ndarray
    ids: np.ndarray
    fill: np.ndarray
    emit_phase: np.ndarray
    next_id: int = 0
    time: float = 0.0
    emitted: int = 0
    removed: int = 0
    collisions: int = 0
    budget_hits: int = 0
    image_skin: float | None = None  # m, PBF: how far the image list reaches past h_k (pbf.step_pbf; None: h_k)
    clearance: np.ndarray = None  # type: ignore[assignment]  # None: made not known (-1) by __post_init__
    clearance_for: tuple | None = None  # (ObstacleSet.key(), skin) the clearance was taken for

    def __post_init__(self):
        if self.clearance is None:
            self.clearance = np.full(len(self.positions), -1.0)

    @property
    def count(self) -> int:
        return int(self.positions.shape[0])

    def copy(self) -> WaterState:
        return replace(self, emit_phase=self.emit_phase.copy(), **{k: getattr(self, k).copy() for k in self.ROWS})


def lattice_points(box: Box, spacing: float) -> np.ndarray:
    """Points of the lattice of spacing h that fill `box`, half a spacing in from each face."""
    axes = []
    for lo, hi in zip(box.lower, box.upper):
        n = int(math.floor((hi - lo) / spacing + 1e-9))
        axes.append(lo + (np.arange(n) + 0.5) * spacing + 0.5 * ((hi - lo) - n * spacing))
    if any(len(a) == 0 for a in axes):
        return np.zeros((0, len(box.lower)))
    # the points in itertools.product's order (last axis fastest), built as arrays, not as tuples
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack(grids, axis=-1).astype(np.float64).reshape(-1, len(box.lower))


def init_water(params: WaterParams, obstacles=None) -> WaterState:
    """Fill the scene's blocks with particles on the rest lattice, outside every obstacle."""
    chunks, vels = [], []
    for block in params.blocks:
        pts = lattice_points(block, params.spacing)
        pts = _outside(pts, obstacles, params.skin * params.spacing)
        chunks.append(pts)
        vels.append(np.broadcast_to(np.array(block.velocity, dtype=np.float64), pts.shape))
    d = params.dimension
    x = np.concatenate(chunks) if chunks else np.zeros((0, d))
    v = np.concatenate(vels) if vels else np.zeros((0, d))
    if len(x) > params.budget:
        raise ParamError(f"water.budget: the initial blocks hold {len(x)} particles, over the budget of {params.budget}")
    n = len(x)
    return WaterState(
        positions=np.ascontiguousarray(x),
        velocities=np.ascontiguousarray(v),
        ids=np.arange(n, dtype=np.int64),
        fill=np.ones(n),
        emit_phase=np.zeros(len(params.emitters)),
        next_id=n,
        emitted=n,
    )


class SettleBlowup(RuntimeError):
    """The water left finite values while it settled (settle_water), before t = 0."""


def settle_water(state: WaterState, params: WaterParams, domain: Domain, obstacles=None,
                 progress=None) -> WaterState:
    """Let the initial water come to rest before t = 0, as in an experiment's tank behind a gate.

    A lattice block is not at rest under rule (a) and gravity: released at once, its free surface
    would spring up. Settling runs the same steps inside the gate's box (`settle_upper`) with a
    little damping, then stops every particle; the clock stays at 0. `progress(fraction done)`,
    if given, is called as the steps go, at most once per SETTLE_PROGRESS_EVERY, and with 1.0 at
    the end (a viewer shows it: a 3D settle takes seconds). settle_cache keeps the outcome on disk.
    """
    if params.settle_time <= 0 or not state.count:
        return state
    gate = domain
    if params.settle_upper is not None:
        gate = replace(domain, upper=params.settle_upper, open=())
    keep = 1.0 - params.settle_damping
    steps = int(math.ceil(params.settle_time / params.dt))
    told = -math.inf
    for k in range(steps):
        if progress is not None and time.monotonic() - told >= SETTLE_PROGRESS_EVERY:
            told = time.monotonic()
            progress(k / steps)
        step_water(state, params, gate, obstacles)
        state.velocities *= keep
        if not (np.isfinite(state.positions).all() and np.isfinite(state.velocities).all()):
            # said here, in the settle's terms: the next step would only find positions it cannot bin
            raise SettleBlowup(f"the water blew up while settling: non-finite after settle step {k + 1} of {steps} "
                               f"(dt = {params.dt:.3g} s)")
    state.velocities[:] = 0.0
    state.time = 0.0
    if progress is not None:
        progress(1.0)
    return state


def _outside(points: np.ndarray, obstacles, skin: float) -> np.ndarray:
    if obstacles is None or len(points) == 0 or not len(obstacles):
        return points
    return points[obstacles.signed_distance(points) >= skin]


# --------------------------------------------------------------------------------------------------
# The step: bin -> forces -> boundary zones -> integrate -> collide -> emit


def step_water(state: WaterState, params: WaterParams, domain: Domain, obstacles=None, dt: float | None = None) -> WaterState:
    """Advance the water by one step of `dt` seconds (the scene's dt by default), in place."""
    dt = params.dt if dt is None else dt
    with serial_if_small(state.count):
        _step(state, params, domain, obstacles, dt)
    return state


def _step(state: WaterState, params: WaterParams, domain: Domain, obstacles, dt: float) -> None:
    if state.count and params.method == "pbf":
        _leave(state, step_pbf(state, params, domain, obstacles, dt))
    elif state.count:
        grid = sort_by_cell(state, params.radius)  # bin
        v_new, fill = compute_velocities(state, params, grid, dt)
        state.fill = fill
        _hold_boundary_zones(state, params, v_new)
        x_new = state.positions + dt * v_new  # symplectic Euler: the new velocity moves the particle
        _collide(state, params, domain, obstacles, x_new, v_new)
    _emit(state, params, obstacles, dt)
    state.time += dt


def compute_velocities(state: WaterState, params: WaterParams, grid: CellGrid, dt: float):
    """Rules (a), (b), (c) from one snapshot; returns the new velocities and the fill fractions S.

    `grid`: the state's particles sorted by cell of side >= params.radius (particles.sort_by_cell).
    """
    n, dim = state.positions.shape
    v_new = np.empty_like(state.velocities)
    fill = np.empty(n)
    g = np.zeros(3)
    g[:dim] = params.gravity
    chunks, capacity = grid.chunks(N_CHUNKS), grid.max_block_count()
    if params.pressure == "density":  # a first pass: every S of this snapshot before any pair weight
        fill_kernel(state.positions, grid.cell_start, grid.origin, grid.cell_size, grid.dims, chunks, capacity,
                    params.radius, params.gamma, params.lattice_weight, fill)
        half_weight = 0.5 * np.maximum(fill - 1.0, 0.0)
    else:
        half_weight = None
    water_velocity_kernel(
        state.positions, state.velocities, state.ids, half_weight,
        grid.cell_start, grid.origin, grid.cell_size, grid.dims, chunks, capacity,
        params.radius, params.softening * params.spacing, params.alpha,
        params.pressure_reach**2, params.pressure_shift, params.gamma, params.lattice_weight, params.beta,
        dt / params.reference_dt, g, dt, v_new, fill,
    )
    return v_new, fill


def _hold_boundary_zones(state: WaterState, params: WaterParams, v_new: np.ndarray) -> None:
    """Inflow and outflow zones, so that a channel's open ends do not act as a vacuum.

    Rule (a) is a repulsion with no rest density: at an open end with nothing beyond it, water
    would expand into the void like a gas and drain the channel far faster than it is fed.
    Particles inside an emitter box are driven at the emitter's velocity, and particles inside a
    sink box coast with the velocity they arrived with (rules (a)-(c) skip them), until they leave
    through an open face. Both still act on their neighbours, so the water near either end sees
    water beyond it, as in a longer channel.
    """
    if not (params.emitters or params.sinks):
        return
    dim = state.positions.shape[1]

    def boxes(zones):
        lo = np.array([z.lower for z in zones], dtype=np.float64).reshape(-1, dim)
        hi = np.array([z.upper for z in zones], dtype=np.float64).reshape(-1, dim)
        return lo, hi

    em_velocity = np.array([em.velocity for em in params.emitters], dtype=np.float64).reshape(-1, dim)
    hold_zones_kernel(state.positions, state.velocities, v_new, *boxes(params.emitters), em_velocity,
                      *boxes(params.sinks))


def _collide(state: WaterState, params: WaterParams, domain: Domain, obstacles, x_new, v_new) -> None:
    """Rule (d): the box walls, then the obstacles, traced along each particle's whole path so that
    none is tunnelled and none ends inside (boundaries.collide); those beyond an open face leave."""
    skin = params.skin * params.spacing
    left, hits = collide(domain, obstacles, state.positions, x_new, v_new, skin, params.restitution,
                         carried_clearance(state, obstacles, skin))
    state.collisions += hits
    state.positions, state.velocities = x_new, v_new
    _leave(state, left)


def _leave(state: WaterState, left: np.ndarray) -> None:
    """Remove the particles beyond an open face."""
    if left.any():
        state.removed += int(left.sum())
        keep_rows(state, ~left)


def _emit(state: WaterState, params: WaterParams, obstacles, dt: float) -> None:
    """Emitters release a lattice layer each time their inflow has moved one spacing h.

    The layer lies on the emitter box's upstream face (across the velocity's main axis), moved
    downstream by the distance the inflow has travelled since that layer was due, so the inflow
    arrives at the rest spacing whatever dt is. At the budget the emitter waits (its phase is kept
    below one layer, so it does not burst when room frees up).
    """
    h = params.spacing
    for k, em in enumerate(params.emitters):
        u = np.array(em.velocity)
        speed = float(np.linalg.norm(u))
        axis = int(np.argmax(np.abs(u)))
        state.emit_phase[k] += speed * dt
        while state.emit_phase[k] >= h:
            state.emit_phase[k] -= h
            layer_box = list(zip(em.lower, em.upper))
            face = em.lower[axis] if u[axis] > 0 else em.upper[axis]
            layer_box[axis] = (face, face + h)  # one lattice layer across the flow
            pts = lattice_points(Box(tuple(b[0] for b in layer_box), tuple(b[1] for b in layer_box), em.velocity), h)
            pts[:, axis] = face
            pts += (u / speed) * state.emit_phase[k]
            pts = _outside(pts, obstacles, params.skin * h)
            if state.count + len(pts) > params.budget:
                state.budget_hits += 1
                state.emit_phase[k] = min(state.emit_phase[k], 0.0)
                break
            state.emitted += append_rows(state, positions=pts, velocities=np.broadcast_to(u, pts.shape),
                                         fill=np.ones(len(pts)), clearance=np.full(len(pts), -1.0))
