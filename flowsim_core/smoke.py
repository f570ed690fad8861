"""Smoke: particles carrying density, moved by the eddy field (MODEL.md §2; the paper's §3.1-3.2).

A smoke particle is a point (of the plane, or of space in a 3D scene) carrying an amount of smoke ("its density"; unit: smoke,
arbitrary). Each clock (`step_smoke`, phases in this order):

  field     a snapshot of the eddy field (the plane's eddies, eddy_field; in 3D the vortex rings,
            ring_field): every particle reads the same one
  held      which particles lie inside a source box: the source holds them (see below)
  bin       counting-sort the particles by cell (neighbours.CellGrid, cell >= repulsion_radius)
  move      one fused kernel (in 3D: the drift by neighbours.inverse_square_sums, then a step
            through the rings' field): rule (a)'s repulsion as a drift velocity
                e = kappa * sum_j n_j / r_eff^2,   r_eff = max(r, softening * R)
            (the paper: smoke particles repel one another as fluid particles do, which gives
            diffusion), then a second-order step through the field plus that drift, by the
            `integrator`:
              midpoint      x_mid = x + dt/2 (u(x) + e), v = u(x_mid) + e, x += dt v (RK2; two field
                            evaluations; on an eddy core's circular streamlines the radius grows by
                            (omega dt)^4 / 8 a step, the phase lags (omega dt)^3 / 6)
              extrapolated  (the default) the same, with the midpoint predicted from the particle's
                            last velocity, x_mid = x + dt/2 v_prev: one field evaluation a step, still
                            second order (on a core: radius (omega dt)^4 / 4 a step, phase
                            (omega dt)^3 / 2.4; the second root of the two-step recursion is damped by
                            omega dt / 2 a step). At the scenes' clock, 1/30 s, and omega = 4 rad/s a
                            core's streamline grows 0.4% a turn (midpoint 0.2%, forward Euler 50%),
                            and the field evaluation is half the cost of a step, so the default
                            evaluates it once (`flowsim bench smoke` times both integrators and
                            measures their drift on a core)
  collide   elastic reflection off the domain walls, then off the obstacles (they go last: no
            particle ends inside one); a particle beyond an open face has left the domain
  dissipate each particle keeps (1 - lambda)^(dt/dt0) of its density (MODEL.md's first reading of
  + remove  "moves a certain fraction of its density": it moves with the field and fades), then
            particles below `remove_below` and those that left the domain are dropped; one serial
            pass (fade_and_compact) with compensated sums for the ledger
  refill    each passive source tops its box back up to its target amount (see below)
  eddies    the eddy field's own clock (eddies.py, rings.py); one-way coupling: smoke never changes it

Why the repulsion is a velocity, not an acceleration as for water: smoke particles are massless
tracers of the field; an acceleration with no drag would let the push build up forever, while a
drift proportional to the push is what spreads a cloud like diffusion (kappa in m^3/s: the paper's
per-clock displacement is kappa * dt0 * sum).

Passive sources. A source box holds a target amount of smoke; smoke inside a source box is held by
it: it does not diffuse and does not fade, it moves only with the field (wind and eddies). After the
move, the source makes up its deficit (target minus the smoke now inside its box) with new
particles of `particle_density` each, ceil(deficit / particle_density - 1/2) of them, uniformly in
the box and outside obstacles; so a source keeps its box within half a particle of the target, and
with no wind and no eddies nothing leaves it and it emits nothing after its initial fill (done by
`init_smoke`, which counts it as emitted). A puff (`puff = true`) is only that initial fill: its
smoke is free from the start (not held), and its box is never refilled (a smoke ring's charge).

Ledger: emitted = present + dissipated + removed + left_domain, to round-off, at every clock.

The parameters (SmokeParams) are in smoke_params.py. Speed (`flowsim bench smoke`): the kernels are
in smoke_kernels.py. The particles stay in cell
order, which also keeps the field lookups (eddies' binned registrations) in cache.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from .boundaries import collide
from .domain import Domain, in_boxes
from .eddies import EddyParams, EddyState, FixedEddy
from .eddy_life import life_of
from .jit import N_CHUNKS, serial_if_small
from .neighbours import CellGrid, inverse_square_sums
from .particles import append_rows, gather, keep_rows, sort_by_cell
from .ring_params import RingState
from .smoke_kernels import fade_and_compact, smoke_move_3d, smoke_move_kernel
from .smoke_params import INTEGRATORS as INTEGRATORS
from .smoke_params import SMOKE_SPECS as SMOKE_SPECS
from .smoke_params import SOURCE_SPECS as SOURCE_SPECS
from .smoke_params import SmokeParams as SmokeParams
from .smoke_params import Source as Source


@dataclass
class SmokeLedger:
    """Amounts of smoke (unit: smoke) since the start; emitted = present + dissipated + removed + left_domain."""

    emitted: float = 0.0
    present: float = 0.0
    dissipated: float = 0.0
    removed: float = 0.0
    left_domain: float = 0.0

    @property
    def imbalance(self) -> float:
        return self.emitted - (self.present + self.dissipated + self.removed + self.left_domain)


@dataclass
class SmokeState:
    """Smoke particles (N of them, in cell order after each step) and the eddy field moving them.

    positions: (N, D) float64, m (D = 2, or 3 in a 3D scene)
    velocity:  (N, D) float64, m/s, the velocity of the last step (field + drift, after bounces);
               NaN for a particle that has not moved yet
    density:   (N,) float64, smoke carried by each particle
    ids:       (N,) int64, unique, in order of birth
    eddies:    the [smoke.eddies] field: EddyState in 2D, RingState (vortex rings) in 3D
    ledger:    SmokeLedger
    refused:   smoke the sources could not emit because of the budget (not in the ledger)
    """

    ROWS: ClassVar[tuple[str, ...]] = ("positions", "velocity", "density", "ids")  # one row per particle

    positions: np.ndarray
    velocity: np.ndarray
    density: np.ndarray
    ids: np.ndarray
    eddies: EddyState | RingState
    ledger: SmokeLedger = field(default_factory=SmokeLedger)
    next_id: int = 0
    time: float = 0.0
    clock: int = 0
    refused: float = 0.0
    collisions: int = 0

    @property
    def count(self) -> int:
        return int(self.positions.shape[0])

    def copy(self) -> SmokeState:
        return replace(self, eddies=self.eddies.copy(), ledger=replace(self.ledger),
                       **{k: getattr(self, k).copy() for k in self.ROWS})


def init_smoke(params: SmokeParams, domain: Domain, rng: np.random.Generator, obstacles=None) -> SmokeState:
    """The eddy field, then every source filled to its target (counted as emitted)."""
    dim = domain.dimension
    state = SmokeState(
        positions=np.zeros((0, dim)),
        velocity=np.zeros((0, dim)),
        density=np.zeros(0),
        ids=np.zeros(0, dtype=np.int64),
        eddies=life_of(params.eddies).init(params.eddies, domain, rng, obstacles),
    )
    _refill(state, params, domain, rng, obstacles, first=True)
    state.ledger.present = float(np.sum(state.density))  # the ledger balances from clock 0
    return state


def step_smoke(state: SmokeState, params: SmokeParams, dt: float, rng: np.random.Generator, domain: Domain,
               obstacles=None, timings: dict | None = None) -> None:
    """Advance the smoke and its eddy field by dt seconds, in place.

    `timings`, when given, accumulates the seconds spent in each phase (for benchmarks).
    """
    clock = _PhaseClock(timings)
    life = life_of(params.eddies)
    fld = life.field(state.eddies, params.eddies)  # field: one snapshot for every particle
    clock.lap("field")
    if state.count:
        with serial_if_small(state.count):
            held = _held(state, params)
            grid, held = _bin(state, params, held)
            clock.lap("bin")
            x_new, v = _move(state, params, grid, held, fld, dt)
            clock.lap("move")
            left = _collide(state, params, domain, obstacles, x_new, v)
            clock.lap("collide")
            _fade_and_remove(state, params, held, left, dt)
            clock.lap("dissipate+remove")
    with serial_if_small(state.count):
        _refill(state, params, domain, rng, obstacles)
    clock.lap("refill")
    life.step(state.eddies, params.eddies, dt, rng, domain, obstacles, field=fld)  # the same snapshot
    clock.lap("eddies")
    state.ledger.present = float(np.sum(state.density))
    state.time += dt
    state.clock += 1


class _PhaseClock:
    """Adds the time since the last lap to timings[name]; does nothing without a dict."""

    def __init__(self, timings: dict | None):
        self.timings = timings
        self.t = _time.perf_counter() if timings is not None else 0.0

    def lap(self, name: str) -> None:
        if self.timings is not None:
            t = _time.perf_counter()
            self.timings[name] = self.timings.get(name, 0.0) + t - self.t
            self.t = t


def add_smoke(state: SmokeState, params: SmokeParams, positions: np.ndarray, densities: np.ndarray) -> int:
    """Add particles made elsewhere (e.g. by extinguished fire), within the budget; returns how many.

    Positions are taken as given (fire particles are already outside obstacles and in the domain).
    The added smoke counts as emitted; what the budget refuses counts in `refused`.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, state.positions.shape[1])
    densities = np.asarray(densities, dtype=np.float64).reshape(-1)
    room = max(params.max_particles - state.count, 0)
    if len(densities) > room:
        state.refused += float(np.sum(densities[room:]))
        positions, densities = positions[:room], densities[:room]
    _append(state, positions, densities)
    state.ledger.present = float(np.sum(state.density))
    return len(densities)


# --------------------------------------------------------------------------------------------------
# Phases


def _held(state: SmokeState, params: SmokeParams) -> np.ndarray:
    """(N,) bool: inside a source box (held by the source: no repulsion, no dissipation)."""
    held = np.zeros(state.count, dtype=np.bool_)
    holding = [s for s in params.sources if not s.puff]
    if holding:
        lo = np.array([s.lower for s in holding], dtype=np.float64)
        hi = np.array([s.upper for s in holding], dtype=np.float64)
        in_boxes(state.positions, lo, hi, held)
    return held


def _bin(state: SmokeState, params: SmokeParams, held: np.ndarray) -> tuple[CellGrid, np.ndarray]:
    """Counting-sort the particles by cell so that each one's neighbours lie close in memory."""
    grid = sort_by_cell(state, params.repulsion_radius)
    return grid, gather(held, grid.order)


def _move(state: SmokeState, params: SmokeParams, grid: CellGrid, held: np.ndarray, fld, dt: float):
    extrapolate = params.integrator == "extrapolated"
    if extrapolate:
        fresh = np.isnan(state.velocity[:, 0])
        if fresh.any():  # no last velocity yet: predict the midpoint from the field alone
            state.velocity[fresh] = fld.velocity(state.positions[fresh])
    x_new = np.empty_like(state.positions)
    v = np.empty_like(state.positions)
    kappa = params.repulsion
    if state.positions.shape[1] == 3:
        drift = np.zeros_like(state.positions)
        if kappa > 0:
            mag = np.empty(state.count)
            inverse_square_sums(state.positions, state.ids, grid, params.repulsion_radius, params.r_min, drift, mag)
            drift *= kappa
            drift[held] = 0.0
        smoke_move_3d(state.positions, state.velocity, drift, dt, extrapolate, x_new, v, *fld.kernel_args())
        return x_new, v
    smoke_move_kernel(
        state.positions, state.velocity, state.ids, held,
        grid.cell_start, grid.dims, grid.chunks(N_CHUNKS), grid.max_block_count() if kappa > 0 else 0,
        params.repulsion_radius, params.r_min, kappa, dt, extrapolate,
        *fld.kernel_args(), x_new, v,
    )
    return x_new, v


def _collide(state: SmokeState, params: SmokeParams, domain: Domain, obstacles, x_new, v) -> np.ndarray:
    """Walls, then obstacles (boundaries.collide: no particle ends inside); -> left (N,) bool."""
    left, hits = collide(domain, obstacles, state.positions, x_new, v, params.skin, params.restitution)
    state.collisions += hits
    state.positions = x_new
    state.velocity = v
    return left


def _fade_and_remove(state: SmokeState, params: SmokeParams, held: np.ndarray, left: np.ndarray, dt: float) -> None:
    """Dissipation (each particle not held by a source keeps (1 - lambda)^(dt/dt0) of its density),
    then removal of the thin ones and of those that left the domain, in one pass (in place)."""
    keep = (1.0 - params.dissipation) ** (dt / params.reference_dt)
    sums = np.zeros(3)
    n = fade_and_compact(state.positions, state.velocity, state.density, state.ids, held, left, keep,
                         params.remove_below, sums)
    state.ledger.dissipated += float(sums[0])
    state.ledger.removed += float(sums[1])
    state.ledger.left_domain += float(sums[2])
    if n < state.count:
        keep_rows(state, slice(0, n))  # fade_and_compact moved the kept rows to the front


def _refill(state: SmokeState, params: SmokeParams, domain: Domain, rng: np.random.Generator, obstacles,
            first: bool = False) -> None:
    """Each passive source makes up what has left its box (to within half a particle); a puff only
    on the `first` fill."""
    if not params.sources:
        return
    pd = params.particle_density
    dlo, dhi = np.array(domain.lower, dtype=np.float64), np.array(domain.upper, dtype=np.float64)
    for src in params.sources:
        if src.puff and not first:
            continue
        lo = np.maximum(np.array(src.lower, dtype=np.float64), dlo)
        hi = np.minimum(np.array(src.upper, dtype=np.float64), dhi)
        if np.any(hi <= lo):
            continue
        inside = np.zeros(state.count, dtype=np.bool_)
        in_boxes(state.positions, lo[None, :], hi[None, :], inside)
        deficit = src.amount - float(np.sum(state.density[inside]))
        n = int(math.ceil(deficit / pd - 0.5 - 1e-9))
        if n <= 0:
            continue
        room = max(params.max_particles - state.count, 0)
        if n > room:
            state.refused += (n - room) * pd
            n = room
        pts = _sample_box(lo, hi, n, rng, obstacles, params.skin)
        state.refused += (n - len(pts)) * pd
        _append(state, pts, np.full(len(pts), pd))


def _sample_box(lo, hi, n: int, rng: np.random.Generator, obstacles, skin: float) -> np.ndarray:
    """n points uniform in the box and outside the obstacles (fewer if the box is nearly all obstacle)."""
    pts = np.zeros((0, len(lo)))
    for _ in range(32):
        if len(pts) >= n:
            break
        cand = lo + rng.random((n - len(pts), len(lo))) * (hi - lo)
        if obstacles is not None and len(obstacles):
            cand = cand[obstacles.signed_distance(cand) > skin]
        pts = np.concatenate([pts, cand])
    return pts[:n]


def _append(state: SmokeState, x: np.ndarray, d: np.ndarray) -> None:
    """New particles of densities d at x, not moved yet (velocity NaN), counted as emitted."""
    if append_rows(state, positions=x, velocity=np.full((len(d), x.shape[1]), np.nan), density=d):
        state.ledger.emitted += float(np.sum(d))


# --------------------------------------------------------------------------------------------------
# Accuracy beside speed: the integrator's drift on an analytic orbit (the smoke benchmark prints it)


def core_orbit_drift(integrator: str, omega: float = 3.0, dt: float = 1.0 / 60.0, r_over_a: float = 0.5) -> float:
    """Accuracy beside speed: |r - r0| / r0 after one turn of a particle round a Rankine eddy's core
    (a circular streamline), stepped by `integrator` at clock dt (no repulsion, no dissipation)."""
    a, centre = 0.2, np.array([1.0, 1.0])
    params = SmokeParams(dissipation=0.0, repulsion=0.0, integrator=integrator,
                         eddies=EddyParams(fixed=(FixedEddy(tuple(centre), a, omega),)))
    domain = Domain((0.0, 0.0), (2.0, 2.0))
    rng = np.random.default_rng(0)
    state = init_smoke(params, domain, rng)
    r0 = r_over_a * a
    add_smoke(state, params, centre[None, :] + [r0, 0.0], np.ones(1))
    for _ in range(int(round(2 * math.pi / abs(omega) / dt))):
        step_smoke(state, params, dt, rng, domain)
    return abs(float(np.hypot(*(state.positions[0] - centre))) - r0) / r0
