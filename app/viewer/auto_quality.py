"""The viewer's `auto` quality level: a controller that moves along the scene's ladder of settings
(app/chart/ladder.py, built from the chart) to the most accurate rung that keeps up with real
time. No viser here.

The controller (`AutoQuality`) is fed real-time factor samples with their times (`observe`):
  down  when the median over the last DOWN_WINDOW s is under 1 (the host slowed: well within
        DOWN_WITHIN of the slowdown), one rung cheaper; not onto a rung outside the scene's accuracy
        target where even the cheapest rung is predicted under real time (it would lose accuracy and
        gain no real time);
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

import functools
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from flowsim_core import QUALITY_LEVELS, ParamError, RelayRefused, load_scene, relay_water

from ..chart.ladder import HEADROOM, Rung, build_ladder, start_rung
from .bounds import rtf_text

AUTO = "auto"
VIEWER_QUALITY_LEVELS = (AUTO, *QUALITY_LEVELS)  # the viewer's Quality control; a headless run has no auto
HOLD = 10.0  # s: at most one change in this long
DOWN_WINDOW = 1.5  # s of samples whose median under 1 steps down
DOWN_WITHIN = 3.0  # s: the longest a slowdown may go unanswered once the hold is over
UP_WINDOW = 5.0  # s of samples a step up is judged on
SETTLE = 1.0  # s after a change whose samples are not counted
SAMPLE_EVERY = 0.25  # s between the loop's real-time factor samples
RESTART_WAIT = 30.0  # s: a restart asked for that has not come by then is given up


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
            below = self.ladder[self.index - 1] if self.index else None
            cheapest = self.rtf * self._ratio(self.index, 0) if self.index else 0.0  # the fastest any rung below runs
            if self.index == 0:
                self.reason = "the cheapest rung, and still under real time"
            elif below.within_target is False and cheapest < 1.0:
                # a rung outside the scene's accuracy target is worth running only on the way to real time
                self.reason = (f"under real time; the rung below misses the scene's accuracy target, and not even the "
                               f"cheapest would keep up ({rtf_text(cheapest)} predicted)")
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
