"""Which points the chart runs, per scene: `--quick` or the full sweep.

Around each scene's shipped default the sweep moves one thing at a time (a star, not a grid):
dt as a fraction of the method's stability bound (flowsim_core.stability), the spacing (and so
the count), R / h, the water method, the smoke integrator and the smoke's count. A point that
changes the spacing or R keeps the default's fraction of the bound. For water it adds the two
self-convergence studies, each refining one thing toward the fine run (dt / 8, h / 2):
  conv-dt  at h / 2, dt = dt0, dt0 / 2, dt0 / 4      (only dt differs from the reference)
  conv-h   at dt0 / 8, h = 2 h0, sqrt2 h0, h0        (only h differs from the reference)
so that each order shows alone, and in 2D the reference's twin at a dt larger by one part in a
million: in a chaotic flow (a splash) that alone moves the fields, and the distance between the
twins is the floor below which no run can be said to converge. Smoke and fire compare with a
fine-dt run (dt0 / 8, per integrator) and with its twin of another particle seed (their floor).

Every point is a `flowsim_app.sweep.Point` of plain data: `worker.measure` runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from flowsim_core import INTEGRATORS, lattice_points, load_scene, scene_names
from flowsim_core.stability_cases import shortest_wave_dt
from flowsim_core.validation import refined_overrides, scene_ring, step_bound, water_method, water_methods

from ..sweep import Point

MEASURE = "flowsim_app.chart.worker:measure"
SQRT2 = math.sqrt(2.0)
REFERENCE_DT = 1 / 8  # the fine run: dt / 8 ...
REFERENCE_SPACING = 1 / 2  # ... and h / 2 (water)
CONVERGENCE_DT = (1.0, 0.5, 0.25)  # dt0 times these, at the reference's spacing
CONVERGENCE_SPACING = (2.0, SQRT2, 1.0)  # h0 times these, at the reference's dt
# what a draft quality level may set and still be one of the chart's refinements (_draft_refinement)
DRAFT_REFINEMENT_KEYS = {"water.dt", "water.reference_dt", "water.spacing", "water.radius", "water.alpha",
                         "water.budget", "water.pressure_radius"}
TWIN_DT = 1.0 + 1e-6  # the water reference's twin: a perturbation a chaotic flow amplifies
HYDROSTATIC = {"settle": 1.0, "duration": 0.1}  # s: the column settles for a second, then is watched for 0.1 s


@dataclass(frozen=True)
class Axes:
    """One scene's sweep: dt fractions of the bound, spacing factors, R / h, smoke count factors,
    whether to run the self-convergence studies, and the hydrostatic column's own axes."""

    dt: tuple[float, ...] = ()
    spacing: tuple[float, ...] = ()
    radius: tuple[float, ...] = ()
    count: tuple[float, ...] = ()
    convergence: bool = False
    hydrostatic_dt: tuple[float, ...] | None = None  # None: no column; () the default alone
    hydrostatic_spacing: tuple[float, ...] = ()


@dataclass(frozen=True)
class WaterRun:
    """How a water scene is measured: the observable's time (s) and bin (m), the projection of a
    3D flow, and whether it is a dam break (the front against Martin & Moyce)."""

    observe: float
    bin: float
    plane: tuple[int, int] = (0, 1)
    front: bool = False


@dataclass(frozen=True)
class SmokeRun:
    duration: float = 10.0
    snapshots: int = 4
    image_px: int = 64


@dataclass(frozen=True)
class FireRun:
    """The flame is averaged from `start`, once it has caught: at dt / 8 its first particles, born
    one a clock, go out alone, and it takes about a second, by chance, to catch."""

    duration: float = 8.0
    start: float = 3.0


@dataclass(frozen=True)
class RingRun:
    """A scene of one free vortex ring (vortex-ring): its ring alone (validation.ring_speed), its
    speed against the thin-ring formula and its field's divergence, for `duration` s, one thing at
    a time moved from the scene's ring: R / delta, the node count, dt (times the scene's)."""

    duration: float = 1.0
    r_over_delta: tuple[float, ...] = (5.0, 20.0)
    nodes: tuple[int, ...] = (16, 24, 48, 64)
    dt: tuple[float, ...] = (0.25, 0.5, 2.0)


@dataclass(frozen=True)
class Smoke3DRun:
    """A 3D smoke scene (validation.smoke_flow_3d): its ledger and density grids at `snapshots`
    times, `grid_px` cells along the domain's longest side, against a fine-dt run; dt at these
    multiples of the scene's (the full chart's; the quick one runs the default and its fine run)."""

    duration: float = 4.0
    snapshots: int = 2
    grid_px: int = 24
    dt: tuple[float, ...] = (0.5, 2.0)


DAM_T2 = 2.0 / math.sqrt(2 * 9.81 / 0.1)  # s: T = 2 for the column of width L = 0.1 m (front near Z = 2.3)

RUNS = {
    "dam-break-2d": WaterRun(observe=DAM_T2, bin=0.025, front=True),
    "dam-break-3d": WaterRun(observe=DAM_T2, bin=0.025, front=True),
    "channel-circle": WaterRun(observe=0.5, bin=0.1),
    "channel-u": WaterRun(observe=0.5, bin=0.1),
    "narrows": WaterRun(observe=0.5, bin=0.1),
    "inflow-both-sides": WaterRun(observe=1.0, bin=0.1),
    "stream-3d": WaterRun(observe=0.3, bin=0.1, plane=(0, 2)),  # seen from above: the wakes of the rocks
    "chimney": SmokeRun(),
    "cigarette": SmokeRun(),
    "smoke-obstacle": SmokeRun(),
    "flame": FireRun(),
    "vortex-ring": RingRun(),
}

FULL_2D = Axes(dt=(0.125, 0.5, 1.0, 1.5), spacing=(1 / SQRT2, SQRT2, 2.0), radius=(2.0, 3.0, 3.5), convergence=True)
FULL_3D = Axes(dt=(0.125, 0.5, 1.0, 1.5), spacing=(SQRT2, 2.0), radius=(1.4, 2.0, 2.5), convergence=True)
FULL_SMOKE = Axes(dt=(0.25, 0.5, 1.0, 2.0, 4.0), count=(0.5, 2.0))
FULL_FIRE = Axes(dt=(0.25, 0.5, 1.0, 1.5))
FULL = {
    "dam-break-2d": replace(FULL_2D, hydrostatic_dt=(0.5, 1.0, 1.5), hydrostatic_spacing=(SQRT2, 2.0)),
    "dam-break-3d": replace(FULL_3D, hydrostatic_dt=(1.0,), hydrostatic_spacing=(2.0,)),
    "stream-3d": Axes(dt=(0.5, 1.0, 1.5), spacing=(SQRT2, 2.0), radius=(2.0,), convergence=True),
}
QUICK = {  # the dam break's convergence studies (about 7 minutes of a core per method) only in the full chart
    "dam-break-2d": Axes(dt=(0.5, 1.0), spacing=(SQRT2, 2.0), radius=(2.0, 3.0), hydrostatic_dt=(1.0,),
                         hydrostatic_spacing=(2.0,)),
    "dam-break-3d": Axes(dt=(1.0,), spacing=(2.0,), hydrostatic_dt=()),
    "channel-circle": Axes(dt=(1.0,), spacing=(2.0,), convergence=True),
    "chimney": Axes(dt=(0.25, 1.0, 2.0)),
    "flame": Axes(dt=(0.25, 0.5, 1.5)),
}
QUICK_OTHER = Axes(dt=(1.0,), convergence=True)  # a scene named with --scene --quick that QUICK does not list: its
# default point against its fine run (water: dt / 8, h / 2; smoke: dt / 8)
OTHER_METHOD_CONVERGENCE = {"channel-circle"}  # where the full chart's other water methods converge too


def default_scenes(quick: bool) -> list[str]:
    return list(QUICK) if quick else scene_names()


def axes_for(name: str, quick: bool) -> Axes:
    if quick:
        return QUICK.get(name, QUICK_OTHER)
    scene = load_scene(name)
    if name in FULL:
        return FULL[name]
    if scene.water is not None:
        return FULL_2D if scene.dimension == 2 else FULL_3D
    return FULL_FIRE if "fire" in scene.models else FULL_SMOKE


def run_for(name: str):
    """How to measure a scene: its entry in RUNS, else one made from its models."""
    if name in RUNS:
        return RUNS[name]
    scene = load_scene(name)
    if scene.water is not None:
        extent = min(hi - lo for lo, hi in zip(scene.domain.lower, scene.domain.upper))
        return WaterRun(observe=min(0.5, scene.steps * scene.water.dt / 2), bin=extent / 10)
    if "fire" in scene.models:
        return FireRun()
    return Smoke3DRun() if scene.dimension == 3 else SmokeRun()


def plan(names: list[str] | None = None, quick: bool = False) -> list[Point]:
    """Every point of the chart for these scenes (default: all shipped scenes; with `quick`, the
    quick chart's), the most expensive first so that the pool's last minutes are not one long run."""
    points = []
    for name in names or default_scenes(quick):
        points += scene_points(name, axes_for(name, quick), run_for(name), quick)
    return sorted(points, key=lambda p: -p.labels["estimate"])


def other_method_axes(name: str, axes: Axes, quick: bool) -> Axes:
    """The sweep of a water method that is not the scene's own, kept within the chart's time (PBF
    costs several times the paper's model per simulated second): in the quick chart the scene's
    own settings and dt at the method's own bound (and the column's own point); in the full one
    the whole star, with the convergence studies only where OTHER_METHOD_CONVERGENCE names it."""
    if quick:
        return Axes(dt=(1.0,), hydrostatic_dt=None if axes.hydrostatic_dt is None else ())
    return replace(axes, convergence=axes.convergence and name in OTHER_METHOD_CONVERGENCE)


def scene_points(name: str, axes: Axes, run, quick: bool = False) -> list[Point]:
    """A scene's points on `axes`, for every water method (`other_method_axes`)."""
    scene = load_scene(name)
    if scene.water is not None:
        points = []
        for method in water_methods(name):
            own = method == water_method(scene)
            points += _water_points(scene, method, axes if own else other_method_axes(name, axes, quick), run)
        return points
    if isinstance(run, RingRun):
        return _ring_points(scene, run)
    if isinstance(run, Smoke3DRun):
        return _smoke_3d_points(scene, run, quick)
    if "fire" in scene.models:
        return _fire_points(scene, axes, run)
    return _smoke_points(scene, axes, run)


@dataclass
class _Builder:
    """Makes the points of one scene and series: fills in the labels every row carries."""

    scene: object
    fn: str
    run_args: dict
    series: dict
    estimate_per_step: float
    duration: float
    points: list = field(default_factory=list)

    def add(self, study: str, dt_fraction: float | None = None, dt: float | None = None, seed: int = 0,
            default: bool = False, **change) -> None:
        bound = step_bound(self.scene.name, refined_overrides(self.scene, **change, **self.series))
        dt = dt if dt is not None else dt_fraction * bound
        self._append(study, refined_overrides(self.scene, dt=dt, **change, **self.series), dt, bound, seed, default,
                     change.get("spacing", 1.0))

    def add_level(self, level: str) -> None:
        """The scene's quality level `level` as the viewer runs it: its own overrides."""
        overrides = list(self.scene.quality[level])
        water = load_scene(self.scene.name, overrides).water
        self._append(level, overrides, water.dt, step_bound(self.scene.name, overrides), 0, False,
                     water.spacing / self.scene.water.spacing)

    def _append(self, study: str, overrides: list[str], dt: float, bound: float, seed: int, default: bool,
                spacing: float) -> None:
        name = self.scene.name
        water = load_scene(name, overrides).water
        labels = {
            "scene": name, "study": study, "default": default, "seed": seed,
            "method": self.series.get("method", ""), "integrator": self.series.get("integrator", ""),
            "spacing_m": water.spacing if water is not None else math.nan,
            "R_over_h": water.radius / water.spacing if water is not None else math.nan,
            "dt": dt, "dt_bound": bound, "dt_over_bound": dt / bound,
            "estimate": self.estimate_per_step * spacing ** -self.scene.dimension * (self.duration / dt),
        }
        args = {"fn": self.fn, "scene": name, "overrides": overrides, "seed": seed, **self.run_args}
        self.points.append(Point(MEASURE, args, labels))


def _water_points(scene, method: str, axes: Axes, run: WaterRun) -> list[Point]:
    own = method == water_method(scene)
    series = {"method": method}
    per_step = float(_lattice_count(scene))
    flow = _Builder(scene, "water_flow", {"observe": run.observe, "bin_size": run.bin, "plane": list(run.plane),
                                          "front": run.front}, series, per_step,
                    run.observe if not run.front else 0.23)
    dt0 = scene.water.dt
    base_fraction = dt0 / step_bound(scene.name, refined_overrides(scene, **series))
    flow.add("default" if own else "dt", dt=dt0, default=own)
    draft = _draft_refinement(scene) if own else None
    if draft is not None:  # the viewer's Quality draft: what its speed costs in accuracy
        flow.add("draft", dt=draft[1], spacing=draft[0])
    for level in _levels_of_method(scene, method):
        flow.add_level(level)
    for fraction in axes.dt:
        flow.add("dt", dt_fraction=fraction)
    for f in axes.spacing:
        flow.add("spacing", dt_fraction=base_fraction, spacing=f)
    for q in axes.radius:
        flow.add("radius", dt_fraction=base_fraction, radius_over_h=q)
    if axes.convergence:
        flow.add("reference", dt=dt0 * REFERENCE_DT, spacing=REFERENCE_SPACING)
        if scene.dimension == 2:  # in 3D the twin would cost as much as the reference again
            flow.add("noise", dt=dt0 * REFERENCE_DT * TWIN_DT, spacing=REFERENCE_SPACING)
        for k in CONVERGENCE_DT:
            flow.add("conv-dt", dt=dt0 * k, spacing=REFERENCE_SPACING)
        for f in CONVERGENCE_SPACING:
            flow.add("conv-h", dt=dt0 * REFERENCE_DT, spacing=f)
    points = flow.points
    if axes.hydrostatic_dt is not None:
        column = _Builder(scene, "hydrostatic_column", HYDROSTATIC, series, per_step, sum(HYDROSTATIC.values()))
        column.add("default" if own else "dt", dt=dt0, default=own)
        for fraction in axes.hydrostatic_dt:
            column.add("dt", dt_fraction=fraction)
        for f in axes.hydrostatic_spacing:
            column.add("spacing", dt_fraction=base_fraction, spacing=f)
        points += column.points
    return points


def _draft_refinement(scene) -> tuple[float, float] | None:
    """(spacing factor, dt) of the scene's draft quality level where that level is one of the
    chart's refinements (refine.py: a spacing with R, alpha, the reach and the budget scaled as
    the chart scales them, and a dt with reference_dt kept): such a draft is a point of the chart,
    measured like the others. None for any other draft (a method or an R of its own: dam-break's
    are measured by their own runs)."""
    draft = scene.quality.get("draft", ())
    keys = {item.split("=", 1)[0].strip() for item in draft}
    if not draft or not keys <= DRAFT_REFINEMENT_KEYS:
        return None
    level = load_scene(scene.name, quality="draft").water
    factor = level.spacing / scene.water.spacing
    refined = load_scene(scene.name, refined_overrides(scene, spacing=factor, dt=level.dt)).water
    def same(a, b):  # pressure_radius may be None (the reach is R)
        return a == b if a is None or b is None else math.isclose(a, b, rel_tol=1e-6)

    keys = ("spacing", "radius", "alpha", "reference_dt", "dt", "pressure_radius")
    return (factor, level.dt) if all(same(getattr(level, k), getattr(refined, k)) for k in keys) else None


def _levels_of_method(scene, method: str) -> list[str]:
    """The scene's quality levels that run `method` where it is not the scene's own (the dam breaks'
    PBF levels): no refinement of the scene reaches them (a method, a kernel, a tank of their own),
    so each is a point of that method's series as the viewer's Quality control runs it."""
    if method == water_method(scene):
        return []
    return [level for level in scene.quality if water_method(load_scene(scene.name, quality=level)) == method]


def _lattice_count(scene) -> int:
    """Particles the scene starts with (its blocks on the lattice), at least a thousand (an inflow's)."""
    n = sum(len(lattice_points(b, scene.water.spacing)) for b in scene.water.blocks)
    return max(n, 1000)


def _smoke_points(scene, axes: Axes, run: SmokeRun) -> list[Point]:
    args = {"duration": run.duration, "snapshots": run.snapshots, "image_px": run.image_px}
    own = scene.models_params["smoke"].integrator
    points = []
    for integrator in INTEGRATORS:
        b = _Builder(scene, "smoke_flow", args, {"integrator": integrator}, 1000.0, run.duration)
        b.add("default" if integrator == own else "dt", dt=scene.dt, default=integrator == own)
        for fraction in axes.dt:
            b.add("dt", dt_fraction=fraction)
        b.add("reference", dt=scene.dt * REFERENCE_DT)
        if integrator == own:
            b.add("noise", dt=scene.dt * REFERENCE_DT, seed=1)
            for c in axes.count:
                b.add("count", dt=scene.dt, count=c)
        points += b.points
    return points


def _fire_points(scene, axes: Axes, run: FireRun) -> list[Point]:
    b = _Builder(scene, "flame", {"duration": run.duration, "start": run.start}, {}, 3000.0, run.duration)
    b.add("default", dt=scene.dt, default=True)
    for fraction in axes.dt:
        b.add("dt", dt_fraction=fraction)
    b.add("reference", dt=scene.dt * REFERENCE_DT)
    b.add("noise", dt=scene.dt * REFERENCE_DT, seed=1)
    return b.points


RING_SERIES = "rings"  # the series (an integrator's column) of the rings' own step: midpoint, field rebuilt


def _ring_points(scene, run: RingRun) -> list[Point]:
    """The ring's star about the scene's (RingRun): each point one ring alone, cheap (seconds)."""
    given = scene_ring(scene.name)
    r_over_delta0, nodes0, dt0 = 1.0 / given.core, given.nodes, scene.dt
    star = [("default", r_over_delta0, nodes0, dt0)]
    star += [("R/delta", q, nodes0, dt0) for q in run.r_over_delta]
    star += [("nodes", r_over_delta0, m, dt0) for m in run.nodes]
    star += [("dt", r_over_delta0, nodes0, dt0 * k) for k in run.dt]
    points = []
    for study, q, m, dt in star:
        delta = given.radius / q
        spacing = 2.0 * given.radius * math.sin(math.pi / m) / delta
        bound = shortest_wave_dt(spacing, given.circulation, delta)
        labels = {"scene": scene.name, "study": study, "default": study == "default", "seed": 0, "method": "",
                  "integrator": RING_SERIES, "spacing_m": math.nan, "R_over_h": math.nan, "dt": dt, "dt_bound": bound,
                  "dt_over_bound": dt / bound, "estimate": m * m * run.duration / dt}
        args = {"fn": "ring_speed", "scene": scene.name, "r_over_delta": q, "nodes": m, "dt": dt,
                "duration": run.duration}
        points.append(Point(MEASURE, args, labels))
    return points


def _smoke_3d_points(scene, run: Smoke3DRun, quick: bool) -> list[Point]:
    """Per integrator the scene's dt (and, in the full chart, run.dt's multiples of it) and the
    fine run (dt / 8); the scene's own integrator's fine run has its twin of another seed."""
    args = {"duration": run.duration, "snapshots": run.snapshots, "grid_px": run.grid_px}
    own = scene.models_params["smoke"].integrator
    points = []
    for integrator in INTEGRATORS:
        b = _Builder(scene, "smoke_flow_3d", args, {"integrator": integrator}, 3000.0, run.duration)
        b.add("default" if integrator == own else "dt", dt=scene.dt, default=integrator == own)
        for k in () if quick else run.dt:
            b.add("dt", dt=scene.dt * k)
        b.add("reference", dt=scene.dt * REFERENCE_DT)
        if integrator == own:
            b.add("noise", dt=scene.dt * REFERENCE_DT, seed=1)
        points += b.points
    return points
