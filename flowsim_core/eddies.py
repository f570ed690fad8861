"""The eddies of the smoke and fire models (MODEL.md §2; the paper's §3.1): their birth, motion,
growth and decay. The velocity field they make, wind + Rankine eddies, is `eddy_field.py`; their
parameters and the layout of their state, `eddy_params.py`.

Life of an eddy, each clock (`step_eddies`, phases in this order):
  move    free eddies move with the wind plus the OTHER eddies' velocity at their centre (an eddy
          does not move itself), by the midpoint rule; they bounce elastically off the domain walls
          and obstacles, and leave through open faces (removed)
  age     strength s(age) = ramp(age / growth_time) * decay^((age - growth_time)_+ / dt0), with a
          smoothstep ramp 0 -> 1 over growth_time (s), then the paper's per-clock decay, written in
          closed form so that any dt gives the same s at the same age; fixed eddies keep s = 1
  remove  free eddies past their growth whose strength is below `remove_below`
  birth   a Poisson number of births with mean spawn_rate * dt / dt0 (spawn_rate is the expected
          births per reference clock: the expected count over a time t is spawn_rate * t / dt0 for
          any dt; at dt = dt0 and spawn_rate = p << 1 it is the paper's "born with probability p"
          to O(p^2)); radius uniform in [radius_min, radius_max], |omega| uniform in
          [omega_min, omega_max], direction +/- with even odds, centre uniform in the spawn boxes
          (area-weighted; the whole domain when none is given), never inside an obstacle. A birth
          over `max_eddies` or with no free spot after 32 tries is counted in `dropped`, never
          silently lost.

Fixed eddies (the hatched circles of the paper's Fig. 3.5, 3.6, 3.9) are given by the scene; they
never move, grow, decay nor die.
"""

from __future__ import annotations

import numpy as np

from .boundaries import collide
from .domain import Domain
from .eddy_field import NO_EXTRA, EddyField, advect_midpoint, build_field
from .eddy_params import EDDY_SPECS as EDDY_SPECS
from .eddy_params import FIXED_EDDY_SPECS as FIXED_EDDY_SPECS
from .eddy_params import MAX_EDDIES as MAX_EDDIES
from .eddy_params import SPAWN_BOX_SPECS as SPAWN_BOX_SPECS
from .eddy_params import EddyParams as EddyParams
from .eddy_params import EddyState as EddyState
from .eddy_params import FixedEddy as FixedEddy
from .eddy_params import SpawnBox as SpawnBox
from .jit import serial_if_small
from .params import ParamError
from .particles import append_rows, keep_rows
from .ring_params import RingParams


def strength_at(age: np.ndarray, params: EddyParams | RingParams) -> np.ndarray:
    """s(age): smoothstep ramp over growth_time, then decay per reference clock (closed form in age)."""
    age = np.asarray(age, dtype=np.float64)
    if params.growth_time > 0:
        q = np.clip(age / params.growth_time, 0.0, 1.0)
        ramp = q * q * (3.0 - 2.0 * q)
    else:
        ramp = np.ones_like(age)
    past = np.maximum(age - params.growth_time, 0.0) / params.reference_dt
    return ramp * np.power(params.decay, past)


def init_eddies(params: EddyParams, domain: Domain, rng: np.random.Generator, obstacles=None) -> EddyState:
    """The scene's fixed eddies, then `initial` free eddies at full strength (age = growth_time)."""
    check_spawn_regions(params, domain)
    k = len(params.fixed)
    state = EddyState(
        centres=np.array([f.centre for f in params.fixed], dtype=np.float64).reshape(k, 2),
        radius=np.array([f.radius for f in params.fixed], dtype=np.float64),
        omega=np.array([f.omega for f in params.fixed], dtype=np.float64),
        age=np.zeros(k),
        strength=np.ones(k),
        fixed=np.ones(k, dtype=np.bool_),
        ids=np.arange(k, dtype=np.int64),
        next_id=k,
    )
    _birth(state, params, domain, rng, obstacles, params.initial, age=params.growth_time)
    return state


def step_eddies(state: EddyState, params: EddyParams, dt: float, rng: np.random.Generator, domain: Domain,
                obstacles=None, field: EddyField | None = None) -> None:
    """One clock of the eddy field, in place: move -> age -> remove -> birth.

    `field`: the snapshot `build_field(state, params)` if the caller already made it this clock.
    """
    _move(state, params, dt, domain, obstacles, field)
    _age(state, params, dt)
    _remove_weak(state, params)
    births = int(rng.poisson(params.spawn_rate * dt / params.reference_dt)) if params.spawn_rate > 0 else 0
    _birth(state, params, domain, rng, obstacles, births, age=0.0)
    state.time += dt


def _move(state: EddyState, params: EddyParams, dt: float, domain: Domain, obstacles, fld) -> None:
    """Free eddies move with the wind and the other eddies (midpoint rule), then collide."""
    free = np.nonzero(~state.fixed)[0]
    if len(free) == 0:
        return
    if fld is None:
        fld = build_field(state, params)
    x_old = np.ascontiguousarray(state.centres[free])
    x_new = np.empty_like(x_old)
    v = np.empty_like(x_old)
    with serial_if_small(len(free)):
        advect_midpoint(x_old, NO_EXTRA, dt, free.astype(np.int64), *fld.kernel_args(), x_new, v)
        left, _ = collide(domain, obstacles, x_old, x_new, v, params.skin, 1.0)  # elastic
    state.centres[free] = x_new
    if left.any():
        gone = np.zeros(state.count, dtype=np.bool_)
        gone[free[left]] = True
        _drop(state, gone)


def _age(state: EddyState, params: EddyParams, dt: float) -> None:
    state.age += dt
    free = ~state.fixed
    state.strength[free] = strength_at(state.age[free], params)


def _remove_weak(state: EddyState, params: EddyParams) -> None:
    gone = ~state.fixed & (state.age >= params.growth_time) & (state.strength < params.remove_below)
    if gone.any():
        _drop(state, gone)


def _drop(state: EddyState, gone: np.ndarray) -> None:
    state.removed += int(gone.sum())
    keep_rows(state, ~gone)


def spawn_boxes(params: EddyParams | RingParams, domain: Domain) -> tuple[np.ndarray, np.ndarray]:
    """The spawn boxes (the plane's eddies' or the rings') clipped to the domain: (B, D) lower,
    (B, D) upper; the domain when none given."""
    dlo, dhi = np.array(domain.lower, dtype=np.float64), np.array(domain.upper, dtype=np.float64)
    if not params.spawn:
        return dlo[None, :], dhi[None, :]
    lo = np.maximum(np.array([b.lower for b in params.spawn], dtype=np.float64), dlo)
    hi = np.minimum(np.array([b.upper for b in params.spawn], dtype=np.float64), dhi)
    return lo, hi


def check_spawn_regions(params: EddyParams | RingParams, domain: Domain) -> None:
    lo, hi = spawn_boxes(params, domain)
    for k in range(len(lo)):
        if np.any(hi[k] <= lo[k]):
            raise ParamError(f"eddies.spawn[{k}]: the box lies outside the domain")


def spawn_centres(lo: np.ndarray, hi: np.ndarray, n: int, rng: np.random.Generator, obstacles,
                  skin: float) -> np.ndarray:
    """Up to n points uniform in the boxes lo..hi (B, D), weighted by their measure, farther than
    `skin` from every obstacle: rejection sampling, 32 tries at most (fewer points where the boxes
    are nearly all obstacle)."""
    size = np.prod(hi - lo, axis=1)
    centres = np.empty((0, lo.shape[1]))
    tries = 0
    while len(centres) < n and tries < 32:
        tries += 1
        m = n - len(centres)
        box = rng.choice(len(lo), size=m, p=size / size.sum())
        pts = lo[box] + rng.random((m, lo.shape[1])) * (hi[box] - lo[box])
        if obstacles is not None and len(obstacles):
            pts = pts[obstacles.signed_distance(pts) > skin]
        centres = np.concatenate([centres, pts])
    return centres


def _birth(state: EddyState, params: EddyParams, domain: Domain, rng: np.random.Generator, obstacles, n: int, age: float) -> None:
    """Add up to n free eddies; the rest are counted in `dropped`."""
    if n <= 0:
        return
    room = max(params.max_eddies - state.count, 0)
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
    speed = rng.uniform(params.omega_min, params.omega_max, n)
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    state.births += append_rows(
        state,
        centres=centres,
        radius=radius,
        omega=sign * speed,
        age=np.full(n, age),
        strength=strength_at(np.full(n, age), params),
        fixed=np.zeros(n, dtype=np.bool_),
    )
