"""The fire's parameters (flowsim_core.fire, the paper's §3.3): the [fire] table's specs and a
checked `FireParams`, in a module of their own as the other models' are.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar

from .eddy_params import EddyParams, eddies_from_table, with_eddy_clock
from .params import MAX_AMOUNT, MAX_COORDINATE, MAX_SPEED, MIN_DT, ParamError, Spec, split_structured
from .ring_params import RingParams

FIRE_SPECS = {
    "reference_dt": Spec("float", "s", "the paper's clock dt0: damping is per this clock",
                         default=1.0 / 30.0, lo=MIN_DT, hi=10.0),
    "max_particles": Spec("int", "particles", "particle budget: the fuel pauses at it", default=20_000, lo=1, hi=10_000_000),
    "fuel_lower": Spec("vector", "m", "lower corner of the fuel box at the flame's base", required=True,
                       lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "fuel_upper": Spec("vector", "m", "upper corner of the fuel box", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "rate": Spec("float", "particles/s", "fire particles the fuel releases per second", default=600.0, lo=0.0, hi=1e7),
    "emit_velocity": Spec("vector", "m/s", "velocity of a new fire particle", default=(0.0, 0.0), norm_hi=MAX_SPEED),
    "radius": Spec("float", "m", "R: perception radius of the pressure and repulsion",
                   default=0.03, lo=1e-6, hi=10.0),
    "softening": Spec("float", "1", "r_eff = max(r, softening * R) in rule (a)", default=0.2, lo=0.0, lo_open=True, hi=1.0),
    "repulsion": Spec("float", "m^3/s^2", "alpha: rule (a) repulsion coefficient", default=3e-5, lo=0.0, hi=1e3),
    "pressure_coefficient": Spec("float", "m^2", "P = coefficient * sum 1/r_eff^2 (dimensionless P)",
                                 default=1e-4, lo=0.0, lo_open=True, hi=1.0),
    "buoyancy": Spec("float", "m/s^2", "upward acceleration per unit of pressure", default=0.1, lo=0.0, hi=1e4),
    "damping": Spec("float", "1/clock", "fraction of its own velocity a particle keeps per reference clock",
                    default=0.9, lo=0.0, hi=1.0),
    "extinguish_below": Spec("float", "1", "a particle whose pressure falls below this goes out", default=2.0, lo=0.0),
    "yellow_above": Spec("float", "1", "pressure from which a particle is yellow (red below)", default=6.0, lo=0.0),
    "white_above": Spec("float", "1", "pressure from which a particle is white", default=12.0, lo=0.0),
    "grace_time": Spec("float", "s", "a particle younger than this does not go out", default=0.0, lo=0.0, hi=100.0),
    "leaves_smoke": Spec("bool", "", "an extinguished particle leaves a smoke particle", default=False),
    "smoke_density": Spec("float", "smoke", "smoke left by an extinguished particle", default=1.0, lo=0.0, lo_open=True,
                          hi=MAX_AMOUNT),
    "restitution": Spec("float", "1", "normal speed kept at a wall or obstacle (1 = elastic)", default=1.0, lo=0.0, hi=1.0),
    "skin": Spec("float", "m", "distance particles keep from walls and obstacles", default=1e-4, lo=0.0, hi=1.0),
    "eddies": Spec("table", "", "[fire.eddies] the flame's eddy arrangement (eddies.EDDY_SPECS; in 3D, vortex "
                   "rings: ring_params.RING_SPECS)", default=None),
}


@dataclass(frozen=True)
class FireParams:
    """Checked fire parameters (units in FIRE_SPECS); `eddies` is the [fire.eddies] table."""

    SPECS: ClassVar[dict[str, Spec]] = FIRE_SPECS

    fuel_lower: tuple[float, ...]  # D components
    fuel_upper: tuple[float, ...]
    reference_dt: float = 1.0 / 30.0
    max_particles: int = 20_000
    rate: float = 600.0
    emit_velocity: tuple[float, ...] = (0.0, 0.0)
    radius: float = 0.03
    softening: float = 0.2
    repulsion: float = 3e-5
    pressure_coefficient: float = 1e-4
    buoyancy: float = 0.1
    damping: float = 0.9
    extinguish_below: float = 2.0
    yellow_above: float = FIRE_SPECS["yellow_above"].default  # the palette's bands: FIRE_SPECS is their one source
    white_above: float = FIRE_SPECS["white_above"].default
    grace_time: float = 0.0
    leaves_smoke: bool = False
    smoke_density: float = 1.0
    restitution: float = 1.0
    skin: float = 1e-4
    eddies: EddyParams | RingParams = field(default_factory=EddyParams)

    @staticmethod
    def from_table(raw: dict, section: str = "fire", dimension: int = 2) -> FireParams:
        v, nested = split_structured(section, raw, FIRE_SPECS, dimension)
        if "emit_velocity" not in raw:
            v["emit_velocity"] = (0.0,) * dimension
        _check_fuel(section, v["fuel_lower"], v["fuel_upper"])
        eddies = eddies_from_table(nested.get("eddies", {}), f"{section}.eddies", v["reference_dt"], dimension)
        return FireParams(eddies=eddies, **v).checked(section)

    def replaced(self, raw: dict, section: str = "fire", **changes) -> FireParams:
        """A checked copy with `changes` (values each checked by its Spec already), as from_table
        would build it from `raw`, the table before them: the eddies' clock follows reference_dt
        where [fire.eddies] leaves its own unset."""
        out = replace(self, **with_eddy_clock(self.eddies, raw, section, changes))
        _check_fuel(section, out.fuel_lower, out.fuel_upper)
        return out.checked(section)

    def checked(self, section: str = "fire") -> FireParams:
        if not self.extinguish_below <= self.yellow_above <= self.white_above:
            raise ParamError(
                f"{section}: thresholds must rise: extinguish_below {self.extinguish_below} <= "
                f"yellow_above {self.yellow_above} <= white_above {self.white_above}"
            )
        return self

    @property
    def r_min(self) -> float:
        return self.softening * self.radius


def _check_fuel(section: str, lower, upper) -> None:
    if any(hi <= lo for lo, hi in zip(lower, upper)):
        raise ParamError(f"{section}.fuel_upper: {upper} must exceed fuel_lower {lower} on every axis")
