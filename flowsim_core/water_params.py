"""The water's parameters (flowsim_core.water, both methods: the paper's fluid particles and PBF):
the [water] table's specs, a checked `WaterParams`, its boxes, and the lattice counts its checks
use. Their own module, so that the kernels (water_kernels) name the parameters without importing
the step.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from .params import (
    BOX_CORNER_SPECS,
    MAX_ACCELERATION,
    MAX_COORDINATE,
    MAX_SPEED,
    MIN_DT,
    ParamError,
    Spec,
    check_box,
    check_section,
)
from .pbf_params import PBF_SPECS

PRESSURE_FORMS = ("paper", "contact", "density")  # rule (a)'s forms (module docstring)

METHODS = ("paper", "pbf")  # the fluid particles (this module) and Position Based Fluids (flowsim_core.pbf)

WATER_SPECS = {
    "method": Spec("str", "", "paper (the fluid particles, MODEL.md §1) or pbf (Position Based Fluids, MODEL.md §4)",
                   default="paper", choices=METHODS),
    "spacing": Spec("float", "m", "rest spacing h of the particles (the lattice of W_C and of initial blocks); "
                    "1 um to 1 km", required=True, lo=1e-6, hi=1e3),
    "radius": Spec("float", "m", "perception radius R (rule (a) and (c) neighbourhood)", required=True, lo=0.0, lo_open=True),
    "alpha": Spec("float", "m^3/s^2", "rule (a) pressure coefficient", required=True, lo=0.0, hi=1e6),
    "pressure": Spec("str", "", "rule (a)'s form: paper (sum over C), contact (within pressure_radius) or density "
                     "(each pair weighted by its excess fill); unset: contact if pressure_radius is set, else paper "
                     "(see module docstring)", default=None, choices=PRESSURE_FORMS),
    "pressure_radius": Spec("float", "m", "reach rho of the contact form of rule (a), <= R; only with "
                            "pressure = contact", default=None, lo=0.0, lo_open=True),
    "beta": Spec("float", "1", "rule (c) viscosity per reference clock", default=0.1, lo=0.0, hi=1.0),
    "gamma": Spec("float", "1", "viscosity weight decay w(r) = exp(-gamma r / R)", default=4.6, lo=0.0, hi=50.0),
    "softening": Spec("float", "1", "r_eff = max(r, softening*h) in rule (a)", default=0.3, lo=0.0, lo_open=True, hi=1.0),
    "restitution": Spec("float", "1", "rule (d): normal speed kept in a collision (1 = elastic)", default=1.0, lo=0.0, hi=1.0),
    "skin": Spec("float", "1", "collision radius, as a fraction of h, kept between particles and surfaces",
                 default=0.5, lo=0.05, hi=1.0),
    "gravity": Spec("vector", "m/s^2", "rule (b) gravity, |g| <= 100 g", default=None, norm_hi=MAX_ACCELERATION),
    "dt": Spec("float", "s", "time step", required=True, lo=MIN_DT, hi=1.0),
    "reference_dt": Spec("float", "s", "the paper's clock dt0, at which beta is per clock",
                         default=None, lo=MIN_DT, hi=1.0),
    "budget": Spec("int", "particles", "most particles alive at once; emitters pause at it", default=100_000, lo=1, hi=5_000_000),
    "settle_time": Spec("float", "s", "let the blocks come to rest for this long before t = 0 (0: start as placed)",
                        default=0.0, lo=0.0, hi=60.0),
    "settle_upper": Spec("vector", "m", "upper corner of the box the water settles in (a gate, removed at t = 0); "
                         "default: the domain", default=None, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "settle_damping": Spec("float", "1", "fraction of the velocity removed per step while settling",
                           default=0.01, lo=0.0, hi=1.0),
    "block": Spec("tables", "", "initial blocks of water on the lattice", default=()),
    "emitter": Spec("tables", "", "inflow zones: new layers enter at the upstream face, all inside move at the velocity",
                    default=()),
    "sink": Spec("tables", "", "outflow zones: particles coast through them and leave by an open face", default=()),
    **PBF_SPECS,
}

BOX_SPECS = {
    **BOX_CORNER_SPECS,
    # the scene's own speed limit (scenes.check_speeds: a domain's extent per step) is tighter
    "velocity": Spec("vector", "m/s", "velocity of the water", default=None, norm_hi=MAX_SPEED),
}

MAX_SETTLE_STEPS = 1_000_000  # settle_time / dt: the settling runs at every reset, before t = 0
MAX_LAYERS_PER_STEP = 1000  # an emitter's |v| dt / h: the layers _emit releases in one step


@dataclass(frozen=True)
class Box:
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity: tuple[float, ...]

    @staticmethod
    def from_table(section: str, raw: dict, dimension: int) -> Box:
        v = check_box(section, raw, BOX_SPECS, dimension)
        return Box(v["lower"], v["upper"], v["velocity"] or (0.0,) * dimension)


@dataclass(frozen=True)
class WaterParams:
    """Checked water parameters (units in WATER_SPECS)."""

    SPECS: ClassVar[dict[str, Spec]] = WATER_SPECS

    dimension: int
    spacing: float
    radius: float
    alpha: float
    pressure: str = "paper"
    pressure_radius: float | None = None
    beta: float = 0.1
    gamma: float = 4.6
    softening: float = 0.3
    restitution: float = 1.0
    skin: float = 0.5
    gravity: tuple[float, ...] = (0.0, 0.0)
    dt: float = 1e-3
    reference_dt: float = 1e-3
    budget: int = 100_000
    settle_time: float = 0.0
    settle_upper: tuple[float, ...] | None = None
    settle_damping: float = 0.01
    blocks: tuple[Box, ...] = ()
    emitters: tuple[Box, ...] = ()
    sinks: tuple[Box, ...] = ()
    method: str = "paper"
    pbf_iterations: int = PBF_SPECS["pbf_iterations"].default
    pbf_relaxation: float = PBF_SPECS["pbf_relaxation"].default
    pbf_scorr_k: float = PBF_SPECS["pbf_scorr_k"].default
    pbf_xsph: float = PBF_SPECS["pbf_xsph"].default
    pbf_unilateral: bool = PBF_SPECS["pbf_unilateral"].default

    @staticmethod
    def from_table(raw: dict, dimension: int) -> WaterParams:
        v = check_section("water", raw, WATER_SPECS, dimension)
        boxes = {
            name: tuple(Box.from_table(f"water.{name}[{k}]", t, dimension) for k, t in enumerate(v.pop(name)))
            for name in ("block", "emitter", "sink")
        }
        for k, em in enumerate(boxes["emitter"]):
            if not any(em.velocity):
                raise ParamError(f"water.emitter[{k}].velocity: an emitter needs a non-zero velocity")
        params = WaterParams(
            dimension=dimension,
            blocks=boxes["block"],
            emitters=boxes["emitter"],
            sinks=boxes["sink"],
            **{k: val for k, val in v.items() if val is not None},
        )
        if "gravity" not in raw:
            params = replace(params, gravity=(0.0,) * dimension)
        if "reference_dt" not in raw:
            params = replace(params, reference_dt=params.dt)
        if v["pressure"] is None and params.pressure_radius is not None:
            params = replace(params, pressure="contact")
        return params.checked()

    def replaced(self, raw: dict, section: str = "water", **changes) -> WaterParams:
        """A checked copy with `changes` (values each checked by its Spec already), as from_table
        would build it from `raw`, the [water] table before them: where the table leaves
        reference_dt unset, it follows dt; a pressure_radius where no pressure form is set makes
        the form contact."""
        if "dt" in changes and "reference_dt" not in raw and "reference_dt" not in changes:
            changes["reference_dt"] = changes["dt"]
        if "pressure_radius" in changes and raw.get("pressure") is None and "pressure" not in changes:
            changes["pressure"] = "contact"
        return replace(self, **changes).checked()

    def checked(self) -> WaterParams:
        """Cross-parameter checks (each parameter alone is checked by its Spec)."""
        if self.radius <= self.spacing:
            raise ParamError(
                f"water.radius: R = {self.radius} m must exceed the spacing h = {self.spacing} m, "
                "or a particle perceives none of its lattice neighbours"
            )
        if self.radius > 20 * self.spacing:
            raise ParamError(f"water.radius: R = {self.radius} m is over 20 spacings; neighbour sums would be huge")
        if (self.pressure == "contact") != (self.pressure_radius is not None):
            raise ParamError(
                f"water.pressure_radius: the contact form's reach, set exactly when pressure = 'contact' "
                f"(pressure = {self.pressure!r}, pressure_radius = {self.pressure_radius})"
            )
        if self.pressure_radius is not None and not (self.spacing * self.softening < self.pressure_radius <= self.radius):
            raise ParamError(
                f"water.pressure_radius: {self.pressure_radius} m must lie between the softening length "
                f"{self.spacing * self.softening} m and R = {self.radius} m"
            )
        if len(self.gravity) != self.dimension:
            raise ParamError(f"water.gravity: expected {self.dimension} components")
        if self.settle_time / self.dt > MAX_SETTLE_STEPS:
            raise ParamError(f"water.settle_time: {self.settle_time} s is {self.settle_time / self.dt:.3g} steps of "
                             f"dt = {self.dt} s, over {MAX_SETTLE_STEPS} (settling runs at every reset)")
        # counted, not built: a block far bigger than the budget must not be built to be refused
        lattice = sum(lattice_count(block, self.spacing) for block in self.blocks)
        if lattice > self.budget:
            raise ParamError(f"water.block: the initial blocks' lattice holds {lattice:.4g} points at spacing "
                             f"{self.spacing} m, over water.budget = {self.budget}")
        for k, em in enumerate(self.emitters):
            layers = math.hypot(*em.velocity) * self.dt / self.spacing  # released per step (_emit)
            if layers > MAX_LAYERS_PER_STEP:
                raise ParamError(f"water.emitter[{k}].velocity: |v| dt = {layers:.4g} spacings a step, over "
                                 f"{MAX_LAYERS_PER_STEP} (the emitter releases a layer per spacing travelled)")
            layer = lattice_count(em, self.spacing, across=int(np.argmax(np.abs(em.velocity))))
            if layer > self.budget:
                raise ParamError(f"water.emitter[{k}]: one inflow layer holds {layer:.4g} points at spacing "
                                 f"{self.spacing} m, over water.budget = {self.budget}")
        return self

    @property
    def pressure_reach(self) -> float:
        return self.radius if self.pressure_radius is None else self.pressure_radius

    @property
    def pressure_shift(self) -> float:
        """1/rho^2 for the contact form of rule (a), 0 for the paper's form."""
        return 0.0 if self.pressure_radius is None else 1.0 / self.pressure_radius**2

    @functools.cached_property
    def lattice_weight(self) -> float:
        return lattice_weight(self.radius, self.spacing, self.gamma, self.dimension)


def lattice_weight(radius: float, spacing: float, gamma: float, dimension: int) -> float:
    """W_C: sum of w(|k| h) over the lattice points k != 0 with |k| h < R (MODEL.md rule (c))."""
    m = int(math.ceil(radius / spacing))
    axis = np.arange(-m, m + 1) * spacing
    grids = np.meshgrid(*([axis] * dimension), indexing="ij")
    r = np.sqrt(sum(g * g for g in grids)).ravel()
    inside = (r > 0) & (r < radius)
    return float(np.sum(np.exp(-gamma * r[inside] / radius)))


def lattice_count(box: Box, spacing: float, across: int | None = None) -> int:
    """How many points lattice_points(box, spacing) holds (one layer across axis `across`, as an
    emitter releases), by arithmetic: a Python int, so a box of any size is counted, never built."""
    count = 1
    for d, (lo, hi) in enumerate(zip(box.lower, box.upper)):
        if d != across:
            count *= int(math.floor((hi - lo) / spacing + 1e-9))
    return count
