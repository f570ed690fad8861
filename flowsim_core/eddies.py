"""The eddies of the smoke and fire models (MODEL.md §2; the paper's §3.1): their birth, motion,
growth and decay. The velocity field they make, wind + Rankine eddies, is `eddy_field.py`.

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

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from .boundaries import collide
from .domain import Domain
from .eddy_field import NO_EXTRA, EddyField, advect_midpoint, build_field
from .jit import serial_if_small
from .params import (
    MAX_ANGULAR_SPEED,
    MAX_COORDINATE,
    MAX_SPEED,
    MIN_DT,
    ParamError,
    Spec,
    check_box,
    check_section,
    split_structured,
)
from .particles import append_rows, keep_rows

# Every point reads every eddy whose disc holds it, and every free eddy reads the others: the field
# costs about eddies x points, so its capacity is bounded (the paper's fields hold tens to hundreds).
MAX_EDDIES = 10_000

# Kinds "table"/"tables" are structured keys checked by the owner's from_table, not by check_section.
EDDY_SPECS = {
    "reference_dt": Spec("float", "s", "the paper's clock dt0: decay and spawn_rate are per this clock "
                         "(inherited from the parent table when absent)", default=1.0 / 30.0, lo=MIN_DT, hi=10.0),
    "wind": Spec("vector", "m/s", "constant wind added to the eddies' field", default=(0.0, 0.0), norm_hi=MAX_SPEED),
    "spawn_rate": Spec("float", "1/clock", "expected births per reference clock (Poisson)", default=0.0, lo=0.0, hi=1e4),
    "initial": Spec("int", "eddies", "free eddies born at full strength when the field is made", default=0, lo=0,
                    hi=MAX_EDDIES),
    "radius_min": Spec("float", "m", "smallest core radius a of a new eddy", default=0.05, lo=1e-6, hi=MAX_COORDINATE),
    "radius_max": Spec("float", "m", "largest core radius a of a new eddy", default=0.2, lo=1e-6, hi=MAX_COORDINATE),
    "omega_min": Spec("float", "rad/s", "smallest |angular speed| of a new eddy's core", default=1.0, lo=0.0,
                      hi=MAX_ANGULAR_SPEED),
    "omega_max": Spec("float", "rad/s", "largest |angular speed| of a new eddy's core", default=4.0, lo=0.0,
                      hi=MAX_ANGULAR_SPEED),
    "growth_time": Spec("float", "s", "time a new eddy takes to ramp up to full strength", default=0.5, lo=0.0, hi=1e4),
    "decay": Spec("float", "1/clock", "strength kept per reference clock after growth",
                  default=0.99, lo=0.0, lo_open=True, hi=1.0),
    "remove_below": Spec("float", "1", "a grown free eddy weaker than this is removed", default=0.05, lo=0.0, hi=1.0),
    "cutoff": Spec("float", "1", "reach of an eddy's tail, in core radii (exact Rankine up to half of it)",
                   default=4.0, lo=2.0, hi=100.0),
    "max_eddies": Spec("int", "eddies", "capacity: most eddies alive at once, fixed ones included",
                       default=256, lo=0, hi=MAX_EDDIES),
    "skin": Spec("float", "m", "distance eddy centres keep from walls and obstacles", default=1e-3, lo=0.0, hi=1.0),
    "spawn": Spec("tables", "", "[[...eddies.spawn]] boxes (lower, upper) where eddies are born; none = the whole domain",
                  default=()),
    "fixed": Spec("tables", "", "[[...eddies.fixed]] eddies fixed in place (centre, radius, omega)", default=()),
}

SPAWN_BOX_SPECS = {
    "lower": Spec("vector", "m", "lower corner", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "upper": Spec("vector", "m", "upper corner", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
}

FIXED_EDDY_SPECS = {
    "centre": Spec("vector", "m", "centre of the eddy", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "radius": Spec("float", "m", "core radius a", required=True, lo=1e-6, hi=MAX_COORDINATE),
    "omega": Spec("float", "rad/s", "signed angular speed of the core (> 0 anticlockwise)", required=True,
                  lo=-MAX_ANGULAR_SPEED, hi=MAX_ANGULAR_SPEED),
}


@dataclass(frozen=True)
class SpawnBox:
    lower: tuple[float, float]
    upper: tuple[float, float]


@dataclass(frozen=True)
class FixedEddy:
    centre: tuple[float, float]
    radius: float
    omega: float


@dataclass(frozen=True)
class EddyParams:
    """Checked eddy-field parameters (units in EDDY_SPECS)."""

    reference_dt: float = 1.0 / 30.0
    wind: tuple[float, float] = (0.0, 0.0)
    spawn_rate: float = 0.0
    initial: int = 0
    radius_min: float = 0.05
    radius_max: float = 0.2
    omega_min: float = 1.0
    omega_max: float = 4.0
    growth_time: float = 0.5
    decay: float = 0.99
    remove_below: float = 0.05
    cutoff: float = 4.0
    max_eddies: int = 256
    skin: float = 1e-3
    spawn: tuple[SpawnBox, ...] = ()
    fixed: tuple[FixedEddy, ...] = ()

    @staticmethod
    def from_table(raw: dict, section: str = "eddies", reference_dt: float | None = None) -> EddyParams:
        """Check one eddies table; `reference_dt` is the parent table's clock, used when absent here."""
        v, nested = split_structured(section, raw, EDDY_SPECS)
        if "reference_dt" not in raw and reference_dt is not None:
            v["reference_dt"] = reference_dt
        spawn = tuple(
            SpawnBox(**check_box(f"{section}.spawn[{k}]", t, SPAWN_BOX_SPECS)) for k, t in enumerate(nested.get("spawn", ()))
        )
        fixed = tuple(
            FixedEddy(**check_section(f"{section}.fixed[{k}]", t, FIXED_EDDY_SPECS, 2))
            for k, t in enumerate(nested.get("fixed", ()))
        )
        return EddyParams(spawn=spawn, fixed=fixed, **v).checked(section)

    def checked(self, section: str = "eddies") -> EddyParams:
        """Cross-parameter checks (each parameter alone is checked by its Spec)."""
        if self.radius_min > self.radius_max:
            raise ParamError(f"{section}.radius_min: {self.radius_min} m exceeds radius_max = {self.radius_max} m")
        if self.omega_min > self.omega_max:
            raise ParamError(f"{section}.omega_min: {self.omega_min} rad/s exceeds omega_max = {self.omega_max} rad/s")
        if len(self.fixed) + self.initial > self.max_eddies:
            raise ParamError(
                f"{section}.max_eddies: {self.max_eddies} is fewer than the {len(self.fixed)} fixed "
                f"+ {self.initial} initial eddies"
            )
        return self


@dataclass
class EddyState:
    """The eddies alive now (K of them; fixed ones first, in the scene's order).

    centres:  (K, 2) float64, m
    radius:   (K,) float64, core radius a, m
    omega:    (K,) float64, signed angular speed of the core at full strength, rad/s (> 0 anticlockwise)
    age:      (K,) float64, s since birth
    strength: (K,) float64, in [0, 1], multiplies omega (growth then decay)
    fixed:    (K,) bool, fixed in place (never moves, decays nor dies)
    ids:      (K,) int64, unique, in order of birth
    births, dropped: eddies born so far; births refused (capacity, or no spot outside the obstacles)
    """

    ROWS: ClassVar[tuple[str, ...]] = ("centres", "radius", "omega", "age", "strength", "fixed", "ids")  # one row per eddy

    centres: np.ndarray
    radius: np.ndarray
    omega: np.ndarray
    age: np.ndarray
    strength: np.ndarray
    fixed: np.ndarray
    ids: np.ndarray
    next_id: int = 0
    births: int = 0
    removed: int = 0
    dropped: int = 0
    time: float = 0.0

    @property
    def count(self) -> int:
        return int(self.centres.shape[0])

    def copy(self) -> EddyState:
        return replace(self, **{k: getattr(self, k).copy() for k in self.ROWS})


def strength_at(age: np.ndarray, params: EddyParams) -> np.ndarray:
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
    _check_spawn_regions(params, domain)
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


def _spawn_boxes(params: EddyParams, domain: Domain) -> tuple[np.ndarray, np.ndarray]:
    """Spawn boxes clipped to the domain: (B, 2) lower, (B, 2) upper; the domain when none given."""
    dlo, dhi = np.array(domain.lower, dtype=np.float64), np.array(domain.upper, dtype=np.float64)
    boxes = params.spawn or (SpawnBox(tuple(dlo), tuple(dhi)),)
    lo = np.maximum(np.array([b.lower for b in boxes], dtype=np.float64), dlo)
    hi = np.minimum(np.array([b.upper for b in boxes], dtype=np.float64), dhi)
    return lo, hi


def _check_spawn_regions(params: EddyParams, domain: Domain) -> None:
    lo, hi = _spawn_boxes(params, domain)
    for k in range(len(lo)):
        if np.any(hi[k] <= lo[k]):
            raise ParamError(f"eddies.spawn[{k}]: the box lies outside the domain")


def _birth(state: EddyState, params: EddyParams, domain: Domain, rng: np.random.Generator, obstacles, n: int, age: float) -> None:
    """Add up to n free eddies; the rest are counted in `dropped`."""
    if n <= 0:
        return
    room = max(params.max_eddies - state.count, 0)
    state.dropped += max(n - room, 0)
    n = min(n, room)
    if n == 0:
        return
    lo, hi = _spawn_boxes(params, domain)
    area = np.prod(hi - lo, axis=1)
    centres = np.empty((0, 2))
    tries = 0
    while len(centres) < n and tries < 32:  # rejection sampling outside the obstacles
        tries += 1
        m = n - len(centres)
        box = rng.choice(len(lo), size=m, p=area / area.sum())
        pts = lo[box] + rng.random((m, 2)) * (hi[box] - lo[box])
        if obstacles is not None and len(obstacles):
            pts = pts[obstacles.signed_distance(pts) > params.skin]
        centres = np.concatenate([centres, pts])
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
