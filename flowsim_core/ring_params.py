"""The 3D eddies' parameters and their state's layout (flowsim_core.rings, MODEL.md §5): a 3D eddy
is a vortex filament, a closed polygon of nodes born as a ring. The [<table>.eddies] specs of a 3D
scene, a checked `RingParams`, and `RingState`, the filaments alive. Plain data that the rings'
life (rings) and the field they make (ring_field) both read, in a module of its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from .params import (
    BOX_CORNER_SPECS,
    INTEGRATORS,
    MAX_COORDINATE,
    MAX_SPEED,
    MIN_DT,
    ParamError,
    Spec,
    check_eddy_table,
)

MAX_RINGS = 2_000
# Every point reads the segments of every ring whose cut-off sphere holds it, and every node reads
# every ring near it: nodes x segments per clock, so the nodes alive are bounded.
MAX_NODES = 200_000
MAX_CIRCULATION = 1e3  # m^2/s: |gamma| of a ring (a 1 m ring at 1e3 m^2/s turns at ~160 m/s at its core)
MIN_NODES = 6  # a ring never merges below this many nodes (a hexagon: still a loop, not a line)

RING_SPECS = {
    "reference_dt": Spec("float", "s", "the paper's clock dt0: decay and spawn_rate are per this clock "
                         "(inherited from the parent table when absent)", default=1.0 / 30.0, lo=MIN_DT, hi=10.0),
    "wind": Spec("vector", "m/s", "constant wind added to the rings' field", default=(0.0, 0.0, 0.0), norm_hi=MAX_SPEED),
    "spawn_rate": Spec("float", "1/clock", "expected births per reference clock (Poisson)", default=0.0, lo=0.0, hi=1e4),
    "initial": Spec("int", "rings", "free rings born at full strength when the field is made", default=0, lo=0,
                    hi=MAX_RINGS),
    "radius_min": Spec("float", "m", "smallest radius R of a new ring", default=0.05, lo=1e-6, hi=MAX_COORDINATE),
    "radius_max": Spec("float", "m", "largest radius R of a new ring", default=0.15, lo=1e-6, hi=MAX_COORDINATE),
    "circulation_min": Spec("float", "m^2/s", "smallest |circulation| of a new ring", default=0.01, lo=0.0,
                            hi=MAX_CIRCULATION),
    "circulation_max": Spec("float", "m^2/s", "largest |circulation| of a new ring", default=0.04, lo=0.0,
                            hi=MAX_CIRCULATION),
    "core": Spec("float", "1", "delta / R: a new ring's core radius over its radius", default=0.1, lo=1e-3, hi=1.0),
    "axis": Spec("vector", "1", "the axis new rings travel along, with positive circulation", default=(0.0, 1.0, 0.0),
                 lo=-1.0, hi=1.0),
    "spread": Spec("float", "deg", "a new ring's axis lies within this angle of `axis` (180: any direction)",
                   default=30.0, lo=0.0, hi=180.0),
    "reverse": Spec("float", "1", "share of new rings born with negative circulation (travelling against "
                    "their axis)", default=0.0, lo=0.0, hi=1.0),
    "nodes": Spec("int", "nodes", "nodes of a new ring", default=32, lo=MIN_NODES, hi=4096),
    "split_above": Spec("float", "delta", "a segment longer than this many core radii is split",
                        default=3.0, lo=0.5, hi=1e3),
    "merge_below": Spec("float", "delta", "a segment shorter than this many core radii is merged",
                        default=0.8, lo=0.0, hi=1e3),
    "growth_time": Spec("float", "s", "time a new ring takes to ramp up to full strength", default=0.5, lo=0.0, hi=1e4),
    "decay": Spec("float", "1/clock", "strength kept per reference clock after growth",
                  default=0.99, lo=0.0, lo_open=True, hi=1.0),
    "remove_below": Spec("float", "1", "a grown free ring weaker than this is removed", default=0.05, lo=0.0, hi=1.0),
    "cutoff": Spec("float", "1", "reach of a ring's field, in ring radii from its centre (exact up to half of it)",
                   default=4.0, lo=2.0, hi=100.0),
    "max_rings": Spec("int", "rings", "capacity: most rings alive at once, fixed ones included",
                      default=64, lo=0, hi=MAX_RINGS),
    "max_nodes": Spec("int", "nodes", "capacity: most nodes alive at once (splits pause at it)",
                      default=8192, lo=MIN_NODES, hi=MAX_NODES),
    "skin": Spec("float", "m", "distance nodes keep from walls and obstacles", default=1e-3, lo=0.0, hi=1.0),
    "integrator": Spec("str", "", "the nodes' own step: midpoint (RK2: the nodes' velocity evaluated twice a "
                       "clock) or extrapolated (the midpoint predicted from each node's last velocity: once)",
                       default="midpoint", choices=INTEGRATORS),
    "spawn": Spec("tables", "", "[[...eddies.spawn]] boxes (lower, upper) where ring centres are born; none = the "
                  "whole domain", default=()),
    "fixed": Spec("tables", "", "[[...eddies.fixed]] rings fixed in place (centre, normal, radius, circulation, "
                  "core, nodes)", default=()),
}

SPAWN_BOX_SPECS = BOX_CORNER_SPECS

FIXED_RING_SPECS = {
    "centre": Spec("vector", "m", "centre of the ring", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "normal": Spec("vector", "1", "the ring's axis (its direction of travel with positive circulation)", required=True,
                   lo=-1e3, hi=1e3),
    "radius": Spec("float", "m", "radius R", required=True, lo=1e-6, hi=MAX_COORDINATE),
    "circulation": Spec("float", "m^2/s", "signed circulation gamma", required=True,
                        lo=-MAX_CIRCULATION, hi=MAX_CIRCULATION),
    "core": Spec("float", "1", "delta / R", default=0.1, lo=1e-3, hi=1.0),
    "nodes": Spec("int", "nodes", "nodes round the ring", default=32, lo=MIN_NODES, hi=4096),
    "free": Spec("bool", "", "the ring moves, deforms and decays like a born one (false: fixed in place)",
                 default=False),
}


@dataclass(frozen=True)
class SpawnBox3:
    lower: tuple[float, float, float]
    upper: tuple[float, float, float]


@dataclass(frozen=True)
class GivenRing:
    """A ring the scene places: fixed in place (never moves, decays nor dies), or free (a ring the
    scene starts with, such as vortex-ring's and leapfrog's, living as born ones do)."""

    centre: tuple[float, float, float]
    normal: tuple[float, float, float]
    radius: float
    circulation: float
    core: float = 0.1
    nodes: int = 32
    free: bool = False


@dataclass(frozen=True)
class RingParams:
    """Checked 3D eddy-field parameters (units in RING_SPECS)."""

    SPECS: ClassVar[dict[str, Spec]] = RING_SPECS

    reference_dt: float = 1.0 / 30.0
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spawn_rate: float = 0.0
    initial: int = 0
    radius_min: float = 0.05
    radius_max: float = 0.15
    circulation_min: float = 0.01
    circulation_max: float = 0.04
    core: float = 0.1
    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    spread: float = 30.0
    reverse: float = 0.0
    nodes: int = 32
    split_above: float = 3.0
    merge_below: float = 0.8
    growth_time: float = 0.5
    decay: float = 0.99
    remove_below: float = 0.05
    cutoff: float = 4.0
    max_rings: int = 64
    max_nodes: int = 8192
    skin: float = 1e-3
    integrator: str = "midpoint"
    spawn: tuple[SpawnBox3, ...] = ()
    fixed: tuple[GivenRing, ...] = ()

    @staticmethod
    def from_table(raw: dict, section: str = "eddies", reference_dt: float | None = None) -> RingParams:
        """Check one 3D eddies table; `reference_dt` is the parent table's clock, used when absent here."""
        return RingParams(**check_eddy_table(section, raw, RING_SPECS, 3, reference_dt, SpawnBox3, SPAWN_BOX_SPECS,
                                             GivenRing, FIXED_RING_SPECS)).checked(section)

    def replaced(self, raw: dict, section: str = "eddies", **changes) -> RingParams:
        """A checked copy with `changes` (values each checked by its Spec already)."""
        return replace(self, **changes).checked(section)

    def checked(self, section: str = "eddies") -> RingParams:
        """Cross-parameter checks (each parameter alone is checked by its Spec)."""
        if self.radius_min > self.radius_max:
            raise ParamError(f"{section}.radius_min: {self.radius_min} m exceeds radius_max = {self.radius_max} m")
        if self.circulation_min > self.circulation_max:
            raise ParamError(f"{section}.circulation_min: {self.circulation_min} m^2/s exceeds circulation_max = "
                             f"{self.circulation_max} m^2/s")
        if math.hypot(*self.axis) < 1e-6:
            raise ParamError(f"{section}.axis: {self.axis} has no direction (length 0)")
        if self.merge_below * 2.0 > self.split_above:
            # a split halves a segment: its halves must stay above the merge length, or they flip back
            raise ParamError(f"{section}.merge_below: {self.merge_below} must be at most half of split_above = "
                             f"{self.split_above} (a split segment would merge again)")
        for k, ring in enumerate(self.fixed):
            if math.hypot(*ring.normal) < 1e-6:
                raise ParamError(f"{section}.fixed[{k}].normal: {ring.normal} has no direction (length 0)")
        if len(self.fixed) + self.initial > self.max_rings:
            raise ParamError(f"{section}.max_rings: {self.max_rings} is fewer than the {len(self.fixed)} given "
                             f"+ {self.initial} initial rings")
        given_nodes = sum(r.nodes for r in self.fixed) + self.initial * self.nodes
        if given_nodes > self.max_nodes:
            raise ParamError(f"{section}.max_nodes: {self.max_nodes} is fewer than the {given_nodes} nodes of the "
                             "given and initial rings")
        return self

    def fastest_turn(self) -> float:
        """rad/s: the fastest rotation in any ring's core, Gamma / (2 pi delta^2) at its centre (a
        Rosenhead–Moore core turns as a rigid body there; stability.scene_bounds)."""
        born = self.circulation_max / (2.0 * math.pi * (self.core * self.radius_min) ** 2)
        return max([born] + [abs(r.circulation) / (2.0 * math.pi * (r.core * r.radius) ** 2) for r in self.fixed])

    def smallest_core(self) -> float:
        """m: the smallest core radius delta of any ring (stability.scene_bounds)."""
        return min([self.core * self.radius_min] + [r.core * r.radius for r in self.fixed])

    def core_speeds(self, section: str) -> list[tuple[str, float, str]]:
        """(key, speed m/s, what) of the fastest speeds round the rings' cores (scenes.check_speeds):
        a Rosenhead–Moore core turns fastest at delta from the filament, at |gamma| / (4 pi delta)."""
        born = self.circulation_max / (4.0 * math.pi * self.core * self.radius_min)
        return [(f"{section}.circulation_max", born, "the core speed circulation_max / (4 pi core radius_min)")] + [
            (f"{section}.fixed[{k}].circulation", abs(r.circulation) / (4.0 * math.pi * r.core * r.radius),
             "the core speed |circulation| / (4 pi core radius)") for k, r in enumerate(self.fixed)]


@dataclass
class RingState:
    """The rings alive now (R of them; the scene's given rings first, in its order), their nodes
    contiguous ring by ring.

    nodes:      (M, 3) float64, m; ring r is nodes[ring_start[r]:ring_start[r + 1]], closed (the last
                node joins the first), its sense the right-hand rule of the node order
    ring_start: (R + 1,) int64, prefix sums of the rings' node counts
    gamma:      (R,) float64, signed circulation at full strength, m^2/s
    delta:      (R,) float64, core radius, m
    radius:     (R,) float64, the radius it was born with, m (its reach is cutoff x its size now)
    age:        (R,) float64, s since birth
    strength:   (R,) float64, in [0, 1], multiplies gamma (growth then decay)
    fixed:      (R,) bool, fixed in place (never moves, decays nor dies)
    ids:        (R,) int64, unique, in order of birth
    velocity:   (M, 3) float64, each node's velocity over its last step (m/s), NaN rows for the nodes
                of rings born or resampled since; None before the first step (rings._move)
    births, removed, dropped: rings born so far; removed (weak, or left the domain); births refused
    split_refused: splits the node budget refused
    """

    ROWS: ClassVar[tuple[str, ...]] = ("gamma", "delta", "radius", "age", "strength", "fixed", "ids")  # one row per ring
    FINITE: ClassVar[tuple[str, ...]] = ("nodes", "gamma", "delta", "strength")  # the guard's check

    nodes: np.ndarray
    ring_start: np.ndarray
    gamma: np.ndarray
    delta: np.ndarray
    radius: np.ndarray
    age: np.ndarray
    strength: np.ndarray
    fixed: np.ndarray
    ids: np.ndarray
    next_id: int = 0
    births: int = 0
    removed: int = 0
    dropped: int = 0
    split_refused: int = 0
    time: float = 0.0
    velocity: np.ndarray | None = None

    @property
    def count(self) -> int:
        return int(self.gamma.shape[0])

    @property
    def node_count(self) -> int:
        return int(self.nodes.shape[0])

    def sizes(self) -> np.ndarray:
        """(R,) int64: the nodes of each ring."""
        return np.diff(self.ring_start)

    def ring_of_node(self) -> np.ndarray:
        """(M,) int64: the ring each node belongs to."""
        return np.repeat(np.arange(self.count, dtype=np.int64), self.sizes())

    def copy(self) -> RingState:
        return replace(self, nodes=self.nodes.copy(), ring_start=self.ring_start.copy(),
                       velocity=None if self.velocity is None else self.velocity.copy(),
                       **{k: getattr(self, k).copy() for k in self.ROWS})
