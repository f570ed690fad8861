"""Fire: particles from a fuel source, coloured and lifted by their "pressure" (MODEL.md §3; §3.3).

Each clock (`step_fire`, phases in this order):

  emit        the fuel box at the base releases `rate` particles per second (a deterministic
              running count: floor of the accumulated rate * dt), uniformly in the box, outside
              obstacles, with `emit_velocity`
  bin         counting-sort by cell (neighbours.CellGrid, cell >= R)
  pressure    rule (a)'s sums over the neighbours within R (neighbours.inverse_square_sums):
                  P = pressure_coefficient * sum_j 1 / r_eff^2,   r_eff = max(r, softening * R)
              (P is dimensionless; with the defaults, R = 3 cm and 1e-4 m^2, a neighbour at
              distance R adds 0.11, one at 1 cm adds 1)
  extinguish  a particle with P < extinguish_below (well apart from the others: the paper's "the
              fire goes out") and at least grace_time old is removed; with `leaves_smoke` it leaves
              a smoke particle of `smoke_density` where it was, which `take_extinguished` hands over
  forces      v += dt (alpha sum_j n_j / r_eff^2 + buoyancy * P * y_hat)   (rule (a) repulsion and
              the paper's upward push growing with the pressure, both accelerations as for water),
              then v *= damping^(dt/dt0) (the fraction of its own velocity a particle keeps per
              reference clock: without it buoyancy would accelerate a dense flame forever)
  move        x += dt (v + u_flame(x)) through the flame's own eddy field ([fire.eddies], the
              paper's Fig. 3.9), by the midpoint rule for the field part
  collide     walls, then obstacles (elastic by default); beyond an open face: left the domain
  eddies      the flame eddies' own clock

Colour (`fire_colours`): white for P >= white_above (the densest, taken to be the hottest), yellow
for yellow_above <= P < white_above, red below; the pressure shown is the one computed this clock
(from the positions before the move).

The parameters (FireParams) are in fire_params.py.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from .boundaries import collide
from .domain import Domain
from .eddies import EddyState
from .eddy_field import advect_midpoint
from .eddy_life import life_of
from .fire_params import FIRE_SPECS as FIRE_SPECS
from .fire_params import FireParams as FireParams
from .jit import serial_if_small
from .neighbours import CellGrid, inverse_square_sums
from .particles import append_rows, keep_rows, sort_by_cell
from .ring_params import RingState

RED = (220, 40, 0)
YELLOW = (255, 200, 30)
WHITE = (255, 255, 255)


@dataclass
class FireState:
    """Fire particles (N, in cell order after a step) and the flame's eddies.

    positions:  (N, D) float64, m (D = 2, or 3 in a 3D scene; up is +y in both)
    velocities: (N, D) float64, m/s, the particle's own velocity (buoyancy, repulsion), the flame
                eddies' field coming on top of it
    pressure:   (N,) float64, P from this clock's neighbours (dimensionless)
    age:        (N,) float64, s
    ids:        (N,) int64, unique, in order of birth
    extinguished_positions: (M, D) float64 and extinguished_density (M,) float64: the smoke left by
                the particles that went out since the last `take_extinguished` (empty unless
                leaves_smoke)
    """

    ROWS: ClassVar[tuple[str, ...]] = ("positions", "velocities", "pressure", "age", "ids")  # one row per particle

    positions: np.ndarray
    velocities: np.ndarray
    pressure: np.ndarray
    age: np.ndarray
    ids: np.ndarray
    eddies: EddyState | RingState
    extinguished_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    extinguished_density: np.ndarray = field(default_factory=lambda: np.zeros(0))
    emit_carry: float = 0.0
    next_id: int = 0
    emitted: int = 0
    extinguished: int = 0
    left_domain: int = 0
    refused: int = 0
    collisions: int = 0
    time: float = 0.0
    clock: int = 0

    @property
    def count(self) -> int:
        return int(self.positions.shape[0])

    def copy(self) -> FireState:
        arrays = (*self.ROWS, "extinguished_positions", "extinguished_density")
        return replace(self, eddies=self.eddies.copy(), **{k: getattr(self, k).copy() for k in arrays})


_NO_SKIP = np.zeros(0, dtype=np.int64)


def init_fire(params: FireParams, domain: Domain, rng: np.random.Generator, obstacles=None) -> FireState:
    """No fire yet (the fuel starts emitting on the first clock) and the flame's eddies."""
    dim = domain.dimension
    return FireState(
        positions=np.zeros((0, dim)),
        velocities=np.zeros((0, dim)),
        pressure=np.zeros(0),
        age=np.zeros(0),
        ids=np.zeros(0, dtype=np.int64),
        eddies=life_of(params.eddies).init(params.eddies, domain, rng, obstacles),
        extinguished_positions=np.zeros((0, dim)),
    )


def step_fire(state: FireState, params: FireParams, dt: float, rng: np.random.Generator, domain: Domain,
              obstacles=None, timings: dict | None = None) -> None:
    """Advance the fire and its eddies by dt seconds, in place."""
    t0 = _time.perf_counter()
    life = life_of(params.eddies)
    fld = life.field(state.eddies, params.eddies)
    _emit(state, params, dt, rng, obstacles)
    if state.count:
        with serial_if_small(state.count):
            grid = sort_by_cell(state, params.radius)  # bin
            vec = _pressure(state, params, grid)
            vec = _extinguish(state, params, vec)
            _forces(state, params, vec, dt)
            x_new = _move(state, fld, dt)
            _collide(state, params, domain, obstacles, x_new)
        state.age += dt
    life.step(state.eddies, params.eddies, dt, rng, domain, obstacles, field=fld)  # the same snapshot
    state.time += dt
    state.clock += 1
    if timings is not None:
        timings["step"] = timings.get("step", 0.0) + _time.perf_counter() - t0


def take_extinguished(state: FireState) -> tuple[np.ndarray, np.ndarray]:
    """The hook for smoke: (positions (M, D), densities (M,)) left by extinguished particles since
    the last call, then forgotten. Feed them to smoke.add_smoke."""
    out = (state.extinguished_positions, state.extinguished_density)
    state.extinguished_positions = np.zeros((0, state.positions.shape[1]))
    state.extinguished_density = np.zeros(0)
    return out


def fire_colours(pressure: np.ndarray, params: FireParams) -> np.ndarray:
    """(N,) pressure -> (N, 3) uint8: white >= white_above > yellow >= yellow_above > red."""
    p = np.asarray(pressure, dtype=np.float64)
    out = np.empty(p.shape + (3,), dtype=np.uint8)
    out[:] = RED
    out[p >= params.yellow_above] = YELLOW
    out[p >= params.white_above] = WHITE
    return out


# --------------------------------------------------------------------------------------------------
# Phases


def _emit(state: FireState, params: FireParams, dt: float, rng: np.random.Generator, obstacles) -> None:
    state.emit_carry += params.rate * dt
    n = int(math.floor(state.emit_carry + 1e-9))  # the tolerance absorbs the sum's round-off
    if n <= 0:
        return
    state.emit_carry -= n
    room = max(params.max_particles - state.count, 0)
    if n > room:
        state.refused += n - room
        n = room
    lo = np.array(params.fuel_lower, dtype=np.float64)
    hi = np.array(params.fuel_upper, dtype=np.float64)
    x = lo + rng.random((n, len(lo))) * (hi - lo)
    if obstacles is not None and len(obstacles):
        ok = obstacles.signed_distance(x) > params.skin
        state.refused += int((~ok).sum())
        x = x[ok]
        n = len(x)
    if n == 0:
        return
    state.emitted += append_rows(
        state,
        positions=x,
        velocities=np.tile(np.array(params.emit_velocity, dtype=np.float64), (n, 1)),
        pressure=np.zeros(n),
        age=np.zeros(n),
    )


def _pressure(state: FireState, params: FireParams, grid: CellGrid) -> np.ndarray:
    """Rule (a)'s sums: sets state.pressure, returns sum_j n_j / r_eff^2 (N, 2)."""
    vec = np.empty_like(state.positions)
    mag = np.empty(state.count)
    inverse_square_sums(state.positions, state.ids, grid, params.radius, params.r_min, vec, mag)
    state.pressure = params.pressure_coefficient * mag
    return vec


def _extinguish(state: FireState, params: FireParams, vec: np.ndarray) -> np.ndarray:
    out = (state.pressure < params.extinguish_below) & (state.age >= params.grace_time)
    if not out.any():
        return vec
    if params.leaves_smoke:
        state.extinguished_positions = np.concatenate([state.extinguished_positions, state.positions[out]])
        state.extinguished_density = np.concatenate(
            [state.extinguished_density, np.full(int(out.sum()), params.smoke_density)])
    state.extinguished += int(out.sum())
    keep_rows(state, ~out)
    return np.ascontiguousarray(vec[~out])


def _forces(state: FireState, params: FireParams, vec: np.ndarray, dt: float) -> None:
    """Rule (a) repulsion and buoyancy (accelerations), then the per-clock damping."""
    acc = params.repulsion * vec
    acc[:, 1] += params.buoyancy * state.pressure
    keep = params.damping ** (dt / params.reference_dt)
    state.velocities = (state.velocities + dt * acc) * keep


def _move(state: FireState, fld, dt: float) -> np.ndarray:
    """x += dt (v + u(x_mid)): the particle's own velocity plus the flame eddies, midpoint rule."""
    if state.positions.shape[1] == 3:  # the rings' field: x_mid = x + dt/2 (v + u(x))
        mid = state.positions + 0.5 * dt * (state.velocities + fld.velocity(state.positions))
        return state.positions + dt * (state.velocities + fld.velocity(mid))
    x_new = np.empty_like(state.positions)
    v_total = np.empty_like(state.positions)
    advect_midpoint(state.positions, state.velocities, dt, _NO_SKIP, *fld.kernel_args(), x_new, v_total)
    return x_new


def _collide(state: FireState, params: FireParams, domain: Domain, obstacles, x_new) -> None:
    """Walls, then obstacles: positions reflected along the whole path, the particle's own velocity
    turned around where it heads into the surface (the field's part is recomputed every clock)."""
    left, hits = collide(domain, obstacles, state.positions, x_new, state.velocities, params.skin, params.restitution)
    state.collisions += hits
    state.positions = x_new
    if left.any():
        state.left_domain += int(left.sum())
        keep_rows(state, ~left)
