"""The viewer's `auto` quality level: a ladder of settings from the chart, and a controller that moves
along it to the most accurate rung that keeps up with real time. No viser here.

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
  cost     N / dt (particle-steps per simulated second, N ~ h^-D: so h^-(D+1) under CFL) times the
           method's measured cost per particle-step (interpolated in log against log h between its
           charted anchors, the nearest one's outside them); a method with no charted cost has
           none, and where no method has one the ladder is ordered by N / dt alone;
  error    the anchor's own where the rung is one; between two charted spacings of the method,
           interpolated in log error against log h; elsewhere unknown. Where errors are known the
           ladder keeps the rungs with a known one and drops every rung whose error is not below
           ERROR_STEP times a cheaper rung's (the front of cost against error, less the charts'
           noise); where none is known, all, by cost.

The controller (`AutoQuality`) is fed real-time factor samples with their times (`observe`):
  down  when the median over the last DOWN_WINDOW s is under 1 (the host slowed: well within
        DOWN_WITHIN of the slowdown), one rung cheaper;
  up    when the next rung's predicted factor, the lower quartile over the last UP_WINDOW s times
        the ratio of the two rungs' costs, is at least HEADROOM; once both rungs of a pair have
        been run, their measured ratio replaces the predicted one (a cost model that was wrong does
        not send it up again to a rung that could not keep up);
  hold  at most one change in HOLD s, and the samples of the first SETTLE s on a new rung are not
        counted (a relay, the first steps at another count).
Its `text` says what it chose and why, for the Live panel.

Applying a rung (`tick`, from the simulation thread between steps): the rung's scene is the scene
file with the rung's overrides, then the command line's (which win, as over a fixed level); where
only the water's parameters differ it is swapped in live, the water re-laid at the new spacing
(flowsim_core.relay); a change of method, of the domain or of anything else the initial state is
built from, or water the relay refuses, needs the scene restarted at the rung (the caller does
it). A slider's change holds until the next rung change.
"""

from __future__ import annotations

import csv
import functools
import io
import math
from collections import deque
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from flowsim_core import (
    QUALITY_LEVELS,
    ParamError,
    RelayRefused,
    lattice_count,
    load_scene,
    quality_overrides,
    relay_water,
    safe_bounds,
    scene_bounds,
)
from flowsim_core.validation import refined_overrides, water_method

from ..chart.targets import TARGETS
from .bounds import rtf_text

AUTO = "auto"
VIEWER_QUALITY_LEVELS = (AUTO, *QUALITY_LEVELS)  # the viewer's Quality control; a headless run has no auto
RUNG_RATIO = 2 ** 0.25  # the largest spacing step between rungs
HEADROOM = 1.15  # step up only where the next rung is predicted to run at this many times real time
HOLD = 10.0  # s: at most one change in this long
DOWN_WINDOW = 1.5  # s of samples whose median under 1 steps down
DOWN_WITHIN = 3.0  # s: the longest a slowdown may go unanswered once the hold is over
UP_WINDOW = 5.0  # s of samples a step up is judged on
SETTLE = 1.0  # s after a change whose samples are not counted
SAMPLE_EVERY = 0.25  # s between the loop's real-time factor samples
# a dearer rung must cut the error below this share of the best cheaper one's: closer is the charts'
# noise (dam-break-3d's accurate level read 4.6-4.9 % over five dt twins)
ERROR_STEP = 0.95
RESTART_WAIT = 30.0  # s: a restart asked for that has not come by then is given up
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

    @property
    def key(self) -> float:
        """What orders the ladder and predicts the next rung's speed: the cost, else the work."""
        return self.cost if self.cost is not None else self.work

    def label(self) -> str:
        method = "PBF" if self.method == "pbf" else self.method
        if self.spacing is None:
            return f"{method}, dt = {1e3 * self.dt:.3g} ms"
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
    return rows


def _number(text) -> float | None:
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _share(scene) -> float:
    return scene.water.dt / scene_bounds(scene).dt_bound if scene.water is not None else 1.0


def _particles(scene) -> float:
    water = scene.water
    return float(sum(lattice_count(b, water.spacing) for b in water.blocks) or 1) if water is not None else 1.0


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
    found = anchors(name, tuple(user), rows)
    scene = load_scene(name, list(user))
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
    return _front(candidates)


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
    better, else the cheapest (the controller climbs from there)."""
    fits = [k for k, r in enumerate(ladder) if r.cost is not None and r.cost * HEADROOM <= 1.0]
    return fits[-1] if fits else 0


def ladder_table(ladder: list[Rung]) -> str:
    """The ladder as lines of text (the report, `python -m flowsim_app.viewer.auto_quality NAME`)."""
    lines = [f"{'rung':>4}  {'method':12} {'h (m)':>8} {'dt (s)':>9} {'N/dt (1/s)':>11} {'cost':>8} {'error':>7}  basis"]
    for k, r in enumerate(ladder):
        cost = f"{r.cost:8.3g}" if r.cost is not None else f"{'-':>8}"
        error = f"{100 * r.error:6.2f}%" if r.error is not None else f"{'-':>7}"
        h = f"{r.spacing:8.4g}" if r.spacing is not None else f"{'-':>8}"
        lines.append(f"{k:>4}  {r.method:12} {h} {r.dt:9.3g} {r.work:11.4g} {cost} {error}  {r.basis}")
    return "\n".join(lines)


# -- the controller --------------------------------------------------------------------------------


@dataclass
class AutoQuality:
    """Moves along `ladder` one rung at a time (module docstring); `observe(t, rtf)` returns the
    new rung's index when it changes, else None."""

    ladder: list[Rung]
    index: int = 0
    reason: str = "starting"
    rtf: float | None = None  # the last window's median
    changed_at: float | None = None  # s, the last change (or the first sample)
    changes: int = 0
    samples: deque = field(default_factory=deque)
    measured: dict = field(default_factory=dict)  # rung -> the median over UP_WINDOW last measured on it

    @property
    def rung(self) -> Rung:
        return self.ladder[self.index]

    def observe(self, t: float, rtf: float) -> int | None:
        if self.changed_at is None:
            self.changed_at = t
        if t - self.changed_at >= SETTLE and math.isfinite(rtf) and rtf >= 0:
            self.samples.append((t, float(rtf)))
        while self.samples and self.samples[0][0] < t - UP_WINDOW:
            self.samples.popleft()
        recent = [x for s, x in self.samples if s >= t - DOWN_WINDOW]
        if not recent:
            return None
        self.rtf = float(np.median(recent))
        window = [x for _, x in self.samples]
        self.measured[self.index] = float(np.median(window))  # the longer window: the ratios' noise
        held = t - self.changed_at < HOLD
        covered = self.samples[0][0] <= t - DOWN_WINDOW + SAMPLE_EVERY
        if self.rtf < 1.0:
            if self.index == 0:
                self.reason = "the cheapest rung, and still under real time"
            elif held:
                self.reason = f"under real time: a rung down once {HOLD:.0f} s have passed since the last change"
            elif covered:
                # what this rung runs at now, not over a window that may reach back before a slowdown
                self.measured[self.index] = self.rtf
                return self._change(t, self.index - 1, f"stepped down: {rtf_text(self.rtf)} is under 1")
            return None
        if self.index + 1 >= len(self.ladder):
            self.reason = "the most accurate rung"
            return None
        predicted = float(np.percentile(window, 25)) * self._ratio(self.index, self.index + 1)
        up = self.ladder[self.index + 1]
        if predicted < HEADROOM:
            self.reason = f"next rung ({up.label()}) predicted at {rtf_text(predicted)}: under {HEADROOM:g}×"
        elif held:
            self.reason = f"next rung predicted at {rtf_text(predicted)}: up once {HOLD:.0f} s have passed"
        elif self.samples[0][0] <= t - UP_WINDOW + SAMPLE_EVERY + 1e-9:
            return self._change(t, self.index + 1, f"stepped up: predicted {rtf_text(predicted)} ≥ {HEADROOM:g}×")
        return None

    def _ratio(self, k: int, up: int) -> float:
        """The real-time factor of rung `up` over rung `k`'s: measured where both were run, else the
        ratio of their expected costs."""
        if k in self.measured and up in self.measured and self.measured[k] > 0:
            return self.measured[up] / self.measured[k]
        return self.ladder[k].key / self.ladder[up].key

    def _change(self, t: float, index: int, reason: str) -> int:
        self.index, self.reason, self.changed_at = index, reason, t
        self.changes += 1
        self.samples.clear()
        return index

    def restarted(self, index: int, reason: str) -> None:
        """The caller applied rung `index` by restarting the scene."""
        self.index, self.reason = index, reason

    def text(self) -> str:
        """For the Live panel: "auto: PBF, h = 2.5 cm, dt = 3 ms (rung 3 of 5), 1.1× real time: why"."""
        speed = f", {rtf_text(self.rtf)}" if self.rtf is not None else ""
        return f"auto: {self.rung.label()} (rung {self.index + 1} of {len(self.ladder)}){speed}: {self.reason}"


# -- the viewer's side -----------------------------------------------------------------------------


@dataclass
class AutoSession:
    """A session's auto quality: its controller, the scene's source and the command line's
    overrides the rungs are laid on, and the loop's real-time factor sampling."""

    controller: AutoQuality
    source: str
    overrides: tuple[str, ...]
    mark: tuple[float, float] | None = None  # (wall s, simulated s) of the last sample
    restart: tuple[float, int] | None = None  # (wall s, the rung this session runs) while a restart is asked for

    def sample(self, now: float, sim_time: float, playing: bool) -> float | None:
        """The real-time factor since the last sample, every SAMPLE_EVERY s while playing; None
        between samples, while paused and after a reset or rollback (the clock went back)."""
        if not playing or self.mark is None or sim_time < self.mark[1]:
            self.mark = (now, sim_time)
            return None
        t0, s0 = self.mark
        if now - t0 < SAMPLE_EVERY:
            return None
        self.mark = (now, sim_time)
        return (sim_time - s0) / (now - t0)


@dataclass(frozen=True)
class RungChange:
    """What `tick` did: the rung `index`, applied `live`, or to be applied by a restart (`message` why);
    `keys`: the parameters the rung sets (for the panels' sliders)."""

    index: int
    live: bool
    message: str
    keys: tuple[str, ...] = ()


@functools.lru_cache(maxsize=32)
def cached_ladder(name: str, user: tuple[str, ...]) -> tuple[Rung, ...]:
    return tuple(build_ladder(name, user))


def scene_for(name: str, overrides: tuple[str, ...], quality: str, rung: int | None = None):
    """(scene, AutoSession or None): the scene at a fixed level, or at auto's start rung (`rung`:
    at that one). A scene whose ladder cannot be built runs balanced, with no controller."""
    if quality != AUTO:
        return load_scene(name, list(overrides), quality=quality), None
    scene = load_scene(name, list(overrides))
    ladder = list(cached_ladder(str(name), tuple(overrides)))
    if not ladder:
        return scene, None
    index = start_rung(ladder) if rung is None else max(0, min(int(rung), len(ladder) - 1))
    controller = AutoQuality(ladder, index, reason="the start rung" if rung is None else "restarted at this rung")
    return load_scene(name, [*ladder[index].overrides, *overrides]), AutoSession(controller, str(name), tuple(overrides))


def live_blocker(old, new) -> str | None:
    """Why scene `new` cannot replace the running `old` between steps (None: it can)."""
    why = []
    if old.water is not None and new.water is not None and old.water.method != new.water.method:
        why.append(f"a change of method ({old.water.method} to {new.water.method}): the paper's water rests "
                   "compressed, PBF's at its lattice's density")
    for name in ("domain", "obstacles", "models"):
        if getattr(old, name) != getattr(new, name):
            why.append(f"the {name} differ" if name != "domain" else "the domain differs")
    if (old.water is None) != (new.water is None):
        why.append("the water differs")
    elif old.water is not None:
        why += [f"water.{name} differs" for name in ("blocks", "emitters", "sinks", "settle_time", "settle_upper",
                                                     "gravity") if getattr(old.water, name) != getattr(new.water, name)]
    return "; ".join(why) or None


def tick(session, now: float, playing: bool) -> RungChange | None:
    """The auto level's turn, after a frame is published (simulation thread, between steps): one
    sample, and a rung change where the controller makes one. A live change is applied here; one
    that needs a restart is returned for the caller to restart the scene at the rung."""
    auto: AutoSession | None = getattr(session, "auto_quality", None)
    if auto is None:
        return None
    if auto.restart is not None:  # this session is about to be replaced: nothing it runs now is the rung's
        asked, running = auto.restart
        if now - asked < RESTART_WAIT:
            return None
        auto.restart = None  # the restart did not come (the caller was told why): go on from the rung it runs
        auto.controller.restarted(running, "the restart at another rung did not happen: staying")
    rtf = auto.sample(now, session.sim.time, playing)
    if rtf is None:
        return None
    controller = auto.controller
    running = controller.index
    index = controller.observe(now, rtf)
    if index is None:
        return None
    rung = controller.ladder[index]
    sim = session.sim
    try:
        new = load_scene(auto.source, [*rung.overrides, *auto.overrides])
    except ParamError as exc:  # the scene file changed since the ladder was built: stay
        controller.restarted(running, f"{rung.label()} no longer loads: {exc}")
        return None
    blocker = live_blocker(sim.scene, new)
    if blocker is None and sim.water is not None and new.water.spacing != sim.scene.water.spacing:
        try:
            water = relay_water(sim.water, sim.scene.water, new.water.spacing, new.domain, sim.obstacles,
                                budget=new.water.budget)
        except RelayRefused as exc:
            blocker = str(exc)
        else:
            sim.water = water
    if blocker is not None:
        auto.restart = (now, running)
        controller.reason = f"restarting: {blocker}"
        return RungChange(index, False, f"restarting at {rung.label()}: {blocker}")
    sim.scene = new
    session.guard.mark_good()  # a rollback must not bring back the water of the old spacing
    session.guard.last_change = None
    keys = tuple(dict.fromkeys(item.partition("=")[0] for item in rung.overrides))
    return RungChange(index, True, f"{rung.label()}: {controller.reason}", keys)


def panel_text(session) -> str | None:
    """The Live panel's line for the auto level (None: a fixed level)."""
    auto = getattr(session, "auto_quality", None) if session is not None else None
    return None if auto is None else auto.controller.text()


def main(argv: list[str] | None = None) -> int:
    """Print the ladder of each scene named (the report's tables)."""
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
