"""The smoke's parameters (flowsim_core.smoke, the paper's §3.1-3.2): the [smoke] table's specs,
its passive sources and a checked `SmokeParams`. Their own module, so that the kernels
(smoke_kernels) name the parameters without importing the step.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar

from .eddy_params import EddyParams, eddies_from_table, with_eddy_clock
from .params import INTEGRATORS as INTEGRATORS
from .params import MAX_AMOUNT, MAX_COORDINATE, MIN_DT, ParamError, Spec, check_box, split_structured
from .ring_params import RingParams

SMOKE_SPECS = {
    "reference_dt": Spec("float", "s", "the paper's clock dt0: dissipation is per this clock",
                         default=1.0 / 30.0, lo=MIN_DT, hi=10.0),
    "max_particles": Spec("int", "particles", "particle budget: sources pause at it", default=200_000, lo=1, hi=10_000_000),
    "particle_density": Spec("float", "smoke", "amount of smoke a new particle carries (amount / it counts particles)",
                             default=1.0, lo=1.0 / MAX_AMOUNT, hi=MAX_AMOUNT),
    "dissipation": Spec("float", "1/clock", "lambda: fraction of its density a particle loses per reference clock",
                        default=0.01, lo=0.0, hi=0.999),
    "remove_below": Spec("float", "smoke", "a particle thinner than this is removed", default=0.05, lo=0.0),
    "repulsion": Spec("float", "m^3/s", "kappa: rule (a) drift coefficient (diffusion)", default=2e-6, lo=0.0, hi=1.0),
    "repulsion_radius": Spec("float", "m", "R: perception radius of the repulsion", default=0.03, lo=1e-6, hi=10.0),
    "softening": Spec("float", "1", "r_eff = max(r, softening * R) in rule (a)", default=0.2, lo=0.0, lo_open=True, hi=1.0),
    "integrator": Spec("str", "", "field step: extrapolated (one field evaluation) or midpoint (RK2, two)",
                       default="extrapolated", choices=INTEGRATORS),
    "restitution": Spec("float", "1", "normal speed kept at a wall or obstacle (1 = elastic)", default=1.0, lo=0.0, hi=1.0),
    "skin": Spec("float", "m", "distance particles keep from walls and obstacles", default=1e-4, lo=0.0, hi=1.0),
    "source": Spec("tables", "", "[[smoke.source]] passive sources: lower, upper (m), amount (smoke)", default=()),
    "eddies": Spec("table", "", "[smoke.eddies] the eddy field that moves the smoke (eddies.EDDY_SPECS; in 3D, "
                   "vortex rings: ring_params.RING_SPECS)", default=None),
}

SOURCE_SPECS = {
    "lower": Spec("vector", "m", "lower corner of the source box", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "upper": Spec("vector", "m", "upper corner of the source box", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "amount": Spec("float", "smoke", "target amount of smoke the source holds", required=True, lo=0.0, lo_open=True,
                   hi=MAX_AMOUNT),
    "puff": Spec("bool", "", "a puff: the box is filled once, at the start, then neither refilled nor held",
                 default=False),
}


@dataclass(frozen=True)
class Source:
    lower: tuple[float, ...]  # D components
    upper: tuple[float, ...]
    amount: float
    puff: bool = False


@dataclass(frozen=True)
class SmokeParams:
    """Checked smoke parameters (units in SMOKE_SPECS); `eddies` is the [smoke.eddies] table: the
    plane's eddies in 2D, vortex rings in 3D."""

    SPECS: ClassVar[dict[str, Spec]] = SMOKE_SPECS

    reference_dt: float = 1.0 / 30.0
    max_particles: int = 200_000
    particle_density: float = 1.0
    dissipation: float = 0.01
    remove_below: float = 0.05
    repulsion: float = 2e-6
    repulsion_radius: float = 0.03
    softening: float = 0.2
    integrator: str = "extrapolated"
    restitution: float = 1.0
    skin: float = 1e-4
    sources: tuple[Source, ...] = ()
    eddies: EddyParams | RingParams = field(default_factory=EddyParams)

    @staticmethod
    def from_table(raw: dict, section: str = "smoke", dimension: int = 2) -> SmokeParams:
        v, nested = split_structured(section, raw, SMOKE_SPECS)
        sources = tuple(
            Source(**check_box(f"{section}.source[{k}]", t, SOURCE_SPECS, dimension))
            for k, t in enumerate(nested.get("source", ()))
        )
        eddies = eddies_from_table(nested.get("eddies", {}), f"{section}.eddies", v["reference_dt"], dimension)
        return SmokeParams(sources=sources, eddies=eddies, **v).checked(section)

    def replaced(self, raw: dict, section: str = "smoke", **changes) -> SmokeParams:
        """A checked copy with `changes` (values each checked by its Spec already), as from_table
        would build it from `raw`, the table before them: the eddies' clock follows reference_dt
        where [smoke.eddies] leaves its own unset."""
        return replace(self, **with_eddy_clock(self.eddies, raw, section, changes)).checked(section)

    def checked(self, section: str = "smoke") -> SmokeParams:
        if self.particle_density <= self.remove_below:
            raise ParamError(
                f"{section}.particle_density: {self.particle_density} must exceed remove_below = {self.remove_below}, "
                "or new particles are removed at once"
            )
        return self

    @property
    def r_min(self) -> float:
        return self.softening * self.repulsion_radius
