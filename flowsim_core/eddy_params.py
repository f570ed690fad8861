"""The eddy field's parameters and its state's layout (flowsim_core.eddies, the paper's §3.1): the
[<table>.eddies] specs, a checked `EddyParams`, and `EddyState`, the arrays of the eddies alive.
The plain data that the eddies' life (eddies) and the field they make (eddy_field) both read, in a
module of its own, so that neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from .params import (
    BOX_CORNER_SPECS,
    MAX_ANGULAR_SPEED,
    MAX_COORDINATE,
    MAX_SPEED,
    MIN_DT,
    ParamError,
    Spec,
    check_eddy_table,
)
from .ring_params import RingParams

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

SPAWN_BOX_SPECS = BOX_CORNER_SPECS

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

    SPECS: ClassVar[dict[str, Spec]] = EDDY_SPECS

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
        return EddyParams(**check_eddy_table(section, raw, EDDY_SPECS, 2, reference_dt, SpawnBox, SPAWN_BOX_SPECS,
                                             FixedEddy, FIXED_EDDY_SPECS)).checked(section)

    def replaced(self, raw: dict, section: str = "eddies", **changes) -> EddyParams:
        """A checked copy with `changes` (values each checked by its Spec already)."""
        return replace(self, **changes).checked(section)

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

    def fastest_turn(self) -> float:
        """rad/s: the fastest rigid rotation of any eddy's core (stability.scene_bounds)."""
        return max([abs(self.omega_max)] + [abs(e.omega) for e in self.fixed])

    def smallest_core(self) -> float:
        """m: the smallest core radius of any eddy (stability.scene_bounds)."""
        return min([self.radius_min] + [e.radius for e in self.fixed])

    def core_speeds(self, section: str) -> list[tuple[str, float, str]]:
        """(key, speed m/s, what) of the fastest rim speeds the eddies can have (scenes.check_speeds)."""
        return [(f"{section}.omega_max", self.omega_max * self.radius_max, "the rim speed omega_max radius_max")] + [
            (f"{section}.fixed[{k}].omega", abs(e.omega) * e.radius, "the rim speed |omega| radius")
            for k, e in enumerate(self.fixed)]


def eddies_from_table(raw: dict, section: str, reference_dt: float, dimension: int) -> EddyParams | RingParams:
    """A smoke's or a flame's eddies: Rankine eddies in the plane, vortex rings in 3D (ring_params)."""
    if dimension == 3:
        return RingParams.from_table(raw, section, reference_dt=reference_dt)
    return EddyParams.from_table(raw, section, reference_dt=reference_dt)


def with_eddy_clock(eddies: EddyParams | RingParams, raw: dict, section: str, changes: dict) -> dict:
    """`changes` to a smoke or fire table (`raw`, before them), with its eddies' clock following a
    new reference_dt where [<section>.eddies] sets none of its own (EddyParams.from_table's rule)."""
    own = raw.get("eddies")
    if "reference_dt" in changes and "eddies" not in changes and "reference_dt" not in (own if isinstance(own, dict) else {}):
        changes = {**changes, "eddies": eddies.replaced({}, f"{section}.eddies", reference_dt=changes["reference_dt"])}
    return changes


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
    FINITE: ClassVar[tuple[str, ...]] = ("centres", "radius", "omega", "strength")  # the guard's check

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
