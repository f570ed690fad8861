"""The auto quality level's ladder: the settings of a scene it moves along, built from the chart
(docs/chart*/chart.csv) and the scene's own quality levels; the viewer's controller is
flowsim_app.viewer.auto_quality, and `flowsim chart` writes each scene's ladder beside its chart
(ladder.csv) and draws it. No viser here.

The ladder (`build_ladder`), per scene, is built from measured points, never picked by hand:
  anchors  the scene's own quality levels (draft, balanced, accurate) and the chart's points of the
           scene (docs/chart*/chart.csv, the rows of its target's measure, app/chart/targets.py)
           inside the safe region (stability.safe_bounds), each with its method, spacing h, dt as a
           share of its stability bound, and where charted its error and cost (wall s per
           simulated s);
  rungs    for each method, spacings in equal steps of at most 2^(1/4) from the scene's coarsest
           anchor to its balanced spacing; each rung is the method's nearest anchor (the cheapest
           of those at one spacing) moved to that spacing as the chart moves a point
           (validation.refined_overrides: alpha, R, the reach and the budget with h), at the
           share of the bound interpolated (log share against log h) between the method's anchors
           round it, cut to the safe bound; the anchors are rungs too.
  cost     N / dt (particle-steps per simulated second, N ~ h^-D: so h^-(D+1) under CFL; without
           water, N is the fire's particles released a second, or 1: `_particles`) times the
           method's measured cost per particle-step (interpolated in log against log h between its
           charted anchors, the nearest one's outside them); a method with no charted cost has
           none, and where no method has one the ladder is ordered by N / dt alone;
  error    the anchor's own where the rung is one; between two charted spacings of the method,
           interpolated in log error against log h; elsewhere unknown. Where errors are known the
           ladder keeps the rungs with a known one and drops every rung whose error is not below
           ERROR_STEP times a cheaper rung's (the front of cost against error, less the charts'
           noise); where none is known, all, by cost.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from flowsim_core import (
    QUALITY_LEVELS,
    ParamError,
    lattice_count,
    load_scene,
    quality_overrides,
    safe_bounds,
    scene_bounds,
)
from flowsim_core.validation import refined_overrides, water_method

from .table import typed
from .targets import TARGETS, tolerance

RUNG_RATIO = 2 ** 0.25  # the largest spacing step between rungs
HEADROOM = 1.15  # step up only where the next rung is predicted to run at this many times real time
# a dearer rung must cut the error below this share of the best cheaper one's: closer is the charts'
# noise (dam-break-3d's accurate level read 4.6-4.9 % over five dt twins)
ERROR_STEP = 0.95
CHART_FILES = ("chart/chart.csv", "chart-scenes/chart.csv", "chart-smoke/chart.csv")  # under docs/
CHARTED_STUDIES = {"default", "draft", "accurate", "dt", "spacing", "radius", "count"}  # not the fine runs


def docs_root():
    """Where the chart's files are (a Traversable): docs/, installed as the package
    `flowsim_assets.charts` (pyproject.toml), so that an installed copy builds the same ladder; an
    editable install maps only top-level packages, so there it is the checkout's docs/ itself."""
    try:
        return resources.files("flowsim_assets.charts")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "docs"


@dataclass(frozen=True)
class Anchor:
    """A measured setting of the scene: one of its levels or a chart point."""

    label: str
    overrides: tuple[str, ...]  # on top of the scene file and the command line's overrides
    method: str
    spacing: float | None  # m (None: no water)
    dt: float
    share: float  # dt / the stability bound (stability.scene_bounds), as the chart's dt/bound
    particles: float
    error: float | None = None
    cost: float | None = None  # wall s per simulated s, as charted


@dataclass(frozen=True)
class Rung:
    """One setting of the ladder and what is expected of it."""

    overrides: tuple[str, ...]
    method: str
    spacing: float | None
    dt: float
    work: float  # particle-steps per simulated second (N / dt)
    error: float | None  # expected, against the scene's target measure
    cost: float | None  # expected wall s per simulated s, on the chart's machine
    basis: str  # where the rung comes from
    within_target: bool | None = None  # its error is within the scene's accuracy target (None: unknown)

    @property
    def key(self) -> float:
        """What orders the ladder and predicts the next rung's speed: the cost, else the work."""
        return self.cost if self.cost is not None else self.work

    def label(self) -> str:
        method = "PBF" if self.method == "pbf" else self.method
        if self.spacing is None:  # smoke and fire: the level names what its rungs differ by
            level = f"{self.basis}: " if self.basis in QUALITY_LEVELS else ""
            return f"{level}{method}, dt = {1e3 * self.dt:.3g} ms"
        return f"{method}, h = {100 * self.spacing:.3g} cm, dt = {1e3 * self.dt:.3g} ms"


# -- the ladder ------------------------------------------------------------------------------------


def chart_rows(name: str, root=None) -> list[dict]:
    """The chart's rows of scene `name`, from every chart file under docs/ (or `root`, a folder or
    Traversable) that exists."""
    root = docs_root() if root is None else root
    rows = []
    for rel in CHART_FILES:
        path = root
        for part in rel.split("/"):
            path = path.joinpath(part)
        if path.is_file():
            rows += [r for r in csv.DictReader(io.StringIO(path.read_text())) if r.get("scene") == name]
    return typed(rows)


def _number(text) -> float | None:
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _share(scene) -> float:
    return scene.water.dt / scene_bounds(scene).dt_bound if scene.water is not None else 1.0


def _particles(scene) -> float:
    """The particles a level's work scales with, where no chart row measured them: the water's
    lattice; a fire's particles released a second (its own, and the smoke each leaves as it goes
    out: flame-3d's balanced level, at twice its draft's rate, costs 2.08 times as much, `python -m
    tools.level_cost flame-3d`); else 1. (A 3D smoke scene's draft, with half the smoke particles,
    costs 1.11-1.69 times less: its rings' own step is much of its cost, so its count predicts little.)"""
    water, fire = scene.water, scene.models_params.get("fire")
    if water is not None:
        return float(sum(lattice_count(b, water.spacing) for b in water.blocks) or 1)
    return fire.rate if fire is not None else 1.0


def _anchor(name: str, user: tuple[str, ...], label: str, overrides: tuple[str, ...], row: dict | None) -> Anchor:
    scene = load_scene(name, [*overrides, *user])
    water = scene.water
    particles = _number(row.get("particles")) if row else None
    smoke = scene.models_params.get("smoke")
    method = water_method(scene) if water else getattr(smoke, "integrator", "")  # smoke: its integrator
    return Anchor(label=label, overrides=tuple(overrides), method=method,
                  spacing=water.spacing if water else None, dt=water.dt if water else scene.dt, share=_share(scene),
                  particles=particles or _particles(scene), error=_number(row.get("error")) if row else None,
                  cost=_number(row.get("cost")) if row else None)


def anchors(name: str, user: tuple[str, ...] = (), rows: list[dict] | None = None) -> list[Anchor]:
    """The scene's levels and its charted points inside the safe region (module docstring)."""
    raw = load_scene(name, list(user)).raw
    scene_name = raw["scene"]["name"]
    rows = chart_rows(scene_name) if rows is None else rows
    target = TARGETS.get(scene_name)
    measured = [r for r in rows if target is None or r.get("measure") == target.measure]
    measured = [r for r in measured if not r.get("status") and r.get("study") in CHARTED_STUDIES]
    out, used = [], set()
    for level in QUALITY_LEVELS:
        overrides = quality_overrides(raw, level)
        row = next((r for r in measured if r.get("overrides", "") == " ".join(overrides)), None)
        out.append(_anchor(name, user, level, overrides, row))
        used.add(" ".join(overrides))
    for row in measured:
        text = row.get("overrides", "")
        if text in used or any(c in text for c in "[]\""):  # a level, or a value split by the csv's spaces
            continue
        used.add(text)
        try:
            a = _anchor(name, user, f"chart: {row.get('study')} {row.get('method')}", tuple(text.split()), row)
            if safe_bounds(load_scene(name, [*a.overrides, *user])).margin >= 1.0:
                out.append(a)
        except ParamError:
            continue  # a point of an older chart that the scene no longer loads with
    return out


def _spacings(coarsest: float, finest: float) -> list[float]:
    if coarsest <= finest * (1 + 1e-9):
        return [finest]
    n = math.ceil(math.log(coarsest / finest) / math.log(RUNG_RATIO) - 1e-9)
    return [finest * (coarsest / finest) ** (k / n) for k in range(n + 1)]


def _merged(overrides) -> tuple[str, ...]:
    """Overrides with each key once, its last value (as load_scene would apply them)."""
    last = {}
    for item in overrides:
        last.pop(item.partition("=")[0], None)
        last[item.partition("=")[0]] = item
    return tuple(last.values())


def _share_at(own: list[Anchor], spacing: float) -> float:
    """dt's share of the bound at `spacing`: interpolated in log share against log h between the
    method's two anchors round it (the cheapest at each spacing), else the nearest anchor's."""
    by_spacing: dict[float, float] = {}
    for a in sorted(own, key=lambda a: a.particles / a.dt):
        by_spacing.setdefault(a.spacing, a.share)
    points = sorted(by_spacing.items())
    for (h0, s0), (h1, s1) in zip(points, points[1:]):
        if h0 <= spacing <= h1:
            t = math.log(spacing / h0) / math.log(h1 / h0)
            return math.exp((1 - t) * math.log(s0) + t * math.log(s1))
    return min(points, key=lambda p: abs(math.log(spacing / p[0])))[1]


def _moved(name: str, user: tuple[str, ...], base: Anchor, spacing: float, share: float) -> tuple[str, ...] | None:
    """The overrides that put anchor `base` at `spacing`, at `share` of the bound there (cut to
    the safe bound); None where the scene refuses them."""
    try:
        scene = load_scene(name, [*base.overrides, *user])
        factor = spacing / base.spacing
        moved = refined_overrides(scene, spacing=factor)
        at = load_scene(name, [*base.overrides, *moved, *user])
        dt = min(share * scene_bounds(at).dt_bound, safe_bounds(at).dt_bound)
        dt = float(f"{dt:.4g}")
        overrides = _merged((*base.overrides, *refined_overrides(scene, spacing=factor, dt=dt)))
        if safe_bounds(load_scene(name, [*overrides, *user])).margin < 1.0:
            return None
        return overrides
    except ParamError:
        return None


def _interpolated(points: list[tuple[float, float]], spacing: float) -> float | None:
    """log y against log h between the two charted spacings round `spacing` (None outside)."""
    points = sorted(points)
    for (h0, e0), (h1, e1) in zip(points, points[1:]):
        if h0 <= spacing <= h1 and h1 > h0 and e0 > 0 and e1 > 0:
            t = math.log(spacing / h0) / math.log(h1 / h0)
            return math.exp((1 - t) * math.log(e0) + t * math.log(e1))
    return next((e for h, e in points if abs(math.log(h / spacing)) < 1e-9), None)


def build_ladder(name: str, user: tuple[str, ...] = (), rows: list[dict] | None = None) -> list[Rung]:
    """The scene's ladder, cheapest rung first (module docstring)."""
    scene = load_scene(name, list(user))
    rows = chart_rows(scene.name) if rows is None else rows
    found = anchors(name, tuple(user), rows)
    dim = scene.dimension
    per_work = {}  # method -> [(h, measured cost per particle-step)], the cheapest anchor's at each h
    for method in {a.method for a in found}:
        points: dict = {}
        for a in sorted(found, key=lambda a: a.particles / a.dt):
            if a.method == method and a.cost is not None:
                points.setdefault(a.spacing, a.cost / (a.particles / a.dt))
        per_work[method] = list(points.items())

    def cost_of(method: str, spacing, work: float) -> float | None:
        points = per_work[method]
        if not points:
            return None
        if spacing is None or len(points) == 1:
            return work * points[0][1]
        k = _interpolated(points, spacing)
        if k is None:  # outside the charted spacings: the nearest one's cost per particle-step
            k = min(points, key=lambda p: abs(math.log(spacing / p[0])))[1]
        return work * k

    candidates: list[Rung] = []
    for a in found:
        work = a.particles / a.dt
        cost = a.cost if a.cost is not None else cost_of(a.method, a.spacing, work)
        candidates.append(Rung(a.overrides, a.method, a.spacing, a.dt, work, a.error, cost, a.label))
    if scene.water is not None:
        coarsest = max(a.spacing for a in found)
        for method in sorted({a.method for a in found}):
            own = [a for a in found if a.method == method]
            errors = {}
            for a in sorted(own, key=lambda a: a.cost if a.cost is not None else a.particles / a.dt):
                if a.error is not None:
                    errors.setdefault(a.spacing, a.error)  # the cheapest anchor's at each spacing
            for h in _spacings(coarsest, scene.water.spacing):
                if any(abs(math.log(h / a.spacing)) < 1e-6 for a in own):
                    continue  # the anchor is its own rung
                base = min(own, key=lambda a: (round(abs(math.log(h / a.spacing)), 6),
                                               a.cost if a.cost is not None else a.particles / a.dt))
                overrides = _moved(name, tuple(user), base, h, _share_at(own, h))
                if overrides is None:
                    continue
                at = load_scene(name, [*overrides, *user])
                work = base.particles * (base.spacing / h) ** dim / at.water.dt
                candidates.append(Rung(overrides, method, h, at.water.dt, work,
                                       _interpolated(list(errors.items()), h), cost_of(method, h, work),
                                       f"{base.label} at h x {h / base.spacing:.3g}"))
    tol = _tolerance(scene.name, rows)
    return [replace(r, within_target=None if r.error is None or tol is None else r.error <= tol)
            for r in _front(candidates)]


def _tolerance(scene_name: str, rows: list[dict]) -> float | None:
    """The error the scene's target allows (targets.tolerance, from its chart rows); None without a
    target, or without the noise floor a target of the noise needs."""
    target = TARGETS.get(scene_name)
    tol = tolerance(target, rows, scene_name) if target is not None else math.nan
    return tol if math.isfinite(tol) else None


def _front(candidates: list[Rung]) -> list[Rung]:
    costed = [r for r in candidates if r.cost is not None]
    pool = costed if costed else candidates
    if any(r.error is not None for r in pool):
        pool = [r for r in pool if r.error is not None]
    pool = sorted(pool, key=lambda r: (r.key, r.error if r.error is not None else 0.0))
    ladder: list[Rung] = []
    for r in pool:
        if ladder and abs(r.key - ladder[-1].key) <= 1e-9 * r.key and r.overrides == ladder[-1].overrides:
            continue
        known = [x.error for x in ladder if x.error is not None]
        if r.error is not None and known and r.error >= ERROR_STEP * min(known):
            continue  # a cheaper rung is as accurate, to within the chart's noise
        ladder.append(r)
    return ladder


def start_rung(ladder: list[Rung]) -> int:
    """Where auto starts: the most accurate rung the chart puts at HEADROOM times real time or
    better; else the cheapest not known to miss the scene's accuracy target (a rung outside it is
    worth running only for real time), else the cheapest (the controller climbs from there)."""
    fits = [k for k, r in enumerate(ladder) if r.cost is not None and r.cost * HEADROOM <= 1.0]
    if fits:
        return fits[-1]
    return next((k for k, r in enumerate(ladder) if r.within_target is not False), 0)


def ladder_table(ladder: list[Rung]) -> str:
    """The ladder as lines of text (`python -m flowsim_app.chart.ladder NAME`)."""
    lines = [f"{'rung':>4}  {'method':12} {'h (m)':>8} {'dt (s)':>9} {'N/dt (1/s)':>11} {'cost':>8} {'error':>7}  basis"]
    for k, r in enumerate(ladder):
        cost = f"{r.cost:8.3g}" if r.cost is not None else f"{'-':>8}"
        error = f"{100 * r.error:6.2f}%" if r.error is not None else f"{'-':>7}"
        h = f"{r.spacing:8.4g}" if r.spacing is not None else f"{'-':>8}"
        lines.append(f"{k:>4}  {r.method:12} {h} {r.dt:9.3g} {r.work:11.4g} {cost} {error}  {r.basis}")
    return "\n".join(lines)


LADDER_COLUMNS = ("scene", "rung", "start", "method", "spacing", "dt", "work", "error", "cost", "within_target", "basis",
                  "overrides")


def chart_ladders(rows: list[dict]) -> dict[str, list[Rung]]:
    """The ladder of each scene of a chart, built from the chart's own `rows` (its points), as the
    viewer builds it from the chart files; scenes with no ladder are left out."""
    out = {}
    for scene in sorted({r["scene"] for r in rows}):
        ladder = build_ladder(scene, rows=[r for r in rows if r["scene"] == scene])
        if ladder:
            out[scene] = ladder
    return out


def write_ladders(ladders: dict[str, list[Rung]], path) -> None:
    """ladder.csv: one row per rung, cheapest first, `start` where auto starts; error and cost are
    what the ladder expects (measured at a charted point, interpolated between two, blank where
    unknown); `within_target`: the error is within the scene's target (targets.py; blank where
    either is unknown)."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(LADDER_COLUMNS)
        for scene, ladder in ladders.items():
            start = start_rung(ladder)
            for k, r in enumerate(ladder):
                writer.writerow([scene, k, k == start, r.method, _cell(r.spacing), _cell(r.dt), _cell(r.work),
                                 _cell(r.error), _cell(r.cost), "" if r.within_target is None else r.within_target,
                                 r.basis, " ".join(r.overrides)])


def start_columns(ladders: dict[str, list[Rung]]) -> dict[str, dict]:
    """Per scene, targets.csv's columns for the auto level: its rung count, the rung it starts at,
    and that rung's expected error and cost (NaN where unknown)."""
    out = {}
    for scene, ladder in ladders.items():
        k = start_rung(ladder)
        r = ladder[k]
        out[scene] = {"auto_rungs": len(ladder), "auto_start": f"rung {k}: {r.label()}",
                      "auto_start_error": math.nan if r.error is None else r.error,
                      "auto_start_cost": math.nan if r.cost is None else r.cost}
    return out


def _cell(x: float | None) -> str:
    return "" if x is None else f"{x:.6g}"


def main(argv: list[str] | None = None) -> int:
    """Print the ladder of each scene named (`python -m flowsim_app.chart.ladder NAME ...`)."""
    import sys

    for name in (argv if argv is not None else sys.argv[1:]) or ["stream-3d", "dam-break-3d"]:
        ladder = build_ladder(name)
        print(f"{name}: {len(ladder)} rungs, auto starts at rung {start_rung(ladder)}")
        print(ladder_table(ladder))
        for k, r in enumerate(ladder):
            print(f"  {k}: {' '.join(r.overrides) or '(the scene as written)'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
