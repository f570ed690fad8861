"""The running session and what the simulation thread does to it (`Running`; loop.py calls it
between steps): a setting or a gizmo pose applied, and the queued commands (play, step, reset,
auto dt, a setting that needs a reset, scale, remove, add, swap); and the Session they act on.

A setting that takes the scene (its bounds at its characteristic speed) out of the safe region is
applied all the same: its sender is told which bound and by how much, and the live panel shows it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from flowsim_core import Guard, ParamError, Simulation, lookup_param

from .bounds import AutoDt, BoundsWatch, level, outside_text, settings_warning
from .data import Requester, SceneInfo
from .obstacle_map import ObstacleMap, set_pose
from .sliders import OBSTACLE_SCALE, brief, checked_number, checked_pose, checked_seed, sliders_for

MAX_PENDING_STEPS = 30  # Step clicks waiting at once: more are dropped


class Session:
    """A scene's simulation, its guard and the viewer's names for its obstacles."""

    def __init__(self, info: SceneInfo, sim: Simulation, obstacles: ObstacleMap):
        self.info = info
        self.sim = sim
        self.guard = Guard(sim)
        self.obstacles = obstacles
        self.step_requests = 0


class Running:
    """The session the simulation thread runs, and what it does to it: a setting or a pose applied,
    and the commands the requests (request_queue.py) queued. Only the simulation thread calls these;
    other threads read `session`, `info` and `obstacle_views`, each swapped whole.

    `panels` shows the changes to every browser, `notify(client, title, body, colour, ...)` tells
    them, `show_scene(info)` rebuilds the panels for a new scene."""

    def __init__(self, *, panels, log: Callable[[str], None], notify, show_scene: Callable[[SceneInfo], None],
                 playing: bool, quality: str):
        self.panels = panels
        self.log = log
        self.notify = notify
        self.show_scene = show_scene
        self.playing = bool(playing)
        self.quality = quality  # the level scenes are loaded at (scenes.QUALITY_LEVELS)
        self.session: Session | None = None
        self.info: SceneInfo | None = None
        self.obstacle_views: tuple = ()
        self.auto: AutoDt | None = None  # auto dt, when on
        self.warning: str | None = None  # why the settings are outside the safe region, after a change
        self.watch = BoundsWatch()
        self.serial = 0  # counts what the frames must tell apart: rollbacks, resets, swaps, rungs
        self.dirty = True  # something changed since the last frame

    def apply_param(self, key: str, value, requester) -> bool:
        guard = self.session.guard
        before = self.watch.at(guard.sim.scene)
        try:
            made_for = getattr(requester, "gen", None)
            if made_for is not None and made_for != self.session.info.gen:
                # a value of the scene shown before this one (its slider's range and units): the
                # new scene would run it unseen, its panel showing its own value
                raise ParamError(f"{key}: set on the scene shown before {self.session.info.name} was loaded; "
                                 "not applied")
            if key.endswith("_range") and lookup_param(guard.sim.scene, key) is None:
                key = set_range(guard, key, value)  # a range slider's X_min and X_max
            else:
                guard.set_param(key, value)
        except (ParamError, ValueError, TypeError) as exc:
            self.log(f"setting refused: {key}: {exc}")
            self.notify(client_of(requester), "Setting refused", str(exc), "red")
            self.show_back(requester, key)
            return False
        self.dirty = True
        scene = guard.sim.scene
        self.panels.show_param(key, scene, skip=panel_of(requester))
        after = self.watch.at(scene)
        warning = settings_warning(before, after)
        if warning is not None:
            self.notify(client_of(requester), "Outside the safe region", f"{key}: {warning}",
                        "orange", auto_close=12)
            self.warning = f"{key}: {outside_text(after)} at the scene's speed"
        self.check_settings(scene)
        return True

    def show_back(self, requester: Requester | None, key) -> None:
        """A refused setting: the panel it came from shows the scene's value again."""
        panel, s = panel_of(requester), self.session
        if panel is not None and s is not None and isinstance(key, str):
            panel.show_param(key, s.sim.scene)

    def check_settings(self, scene) -> None:
        """The live panel's warning goes once the settings are back inside the safe region."""
        if self.warning is not None and level(self.watch.at(scene)) != "outside":
            self.warning = None

    def param_reset(self, key: str, value, requester) -> None:
        if self.apply_param(key, value, requester):
            self.reset(None)
            self._show_sliders_of(self.session.sim.scene)

    def _show_sliders_of(self, scene) -> None:
        """A setting that changes which sliders the scene has (the water's method: each has its
        own, from the models' registry) rebuilds the panels for the scene as it now runs."""
        info = self.session.info
        if _slider_set(sliders_for(scene)) != _slider_set(sliders_for(info.scene)):
            info = dataclasses.replace(info, scene=scene)
            self.session.info = self.info = info
            self.show_scene(info)

    def auto_dt(self, on: bool) -> None:
        sim = self.session.sim
        if on and self.auto is None:
            self.auto = AutoDt(sim.dt)
        elif not on and self.auto is not None:
            sim.set_dt(self.auto.base_dt)
            self.auto = None
        self.panels.show_auto_dt(on)

    def apply_pose(self, uid: int, position, wxyz, requester) -> None:
        ob = self.session.obstacles.find(uid)
        if ob is None:
            return
        info = self.session.info
        position, wxyz = checked_pose(position, wxyz, info.lower, info.upper)  # this session's domain
        set_pose(ob, position, wxyz)
        self.dirty = True
        self.refresh_obstacles()
        view = next((o for o in self.obstacle_views if o.uid == uid), None)
        if view is not None:
            self.panels.move_gizmo(view, skip=panel_of(requester))

    def play(self, playing: bool) -> None:
        self.playing = playing
        self.panels.show_playing(playing)

    def step(self) -> None:
        s = self.session
        s.step_requests = min(s.step_requests + 1, MAX_PENDING_STEPS)

    def reset(self, seed: int | None) -> None:
        s = self.session
        seed = None if seed is None else checked_seed(seed)
        old_seed, snap = s.sim.seed, s.sim.snapshot()
        try:
            if seed is not None:
                s.sim.seed = seed
            if self.auto is not None:  # the settling before t = 0 runs at the scene's own dt
                s.sim.set_dt(self.auto.base_dt)
                self.auto = AutoDt(self.auto.base_dt)
            s.guard.reset()
        except Exception:  # the scene as it was, running on
            s.sim.seed = old_seed
            s.sim.restore(snap)
            raise
        self.serial += 1
        before = [o.uid for o in self.obstacle_views]
        self.refresh_obstacles()
        if [o.uid for o in self.obstacle_views] != before:  # the reset rebuilt the scene's obstacles
            self.panels.sync_gizmos(self.obstacle_views)

    def scale(self, uid: int, factor: float) -> None:
        factor = checked_number(factor, *OBSTACLE_SCALE[:2])
        obstacles = self.session.obstacles
        ob = obstacles.find(uid)
        if ob is not None:
            ob.set_pose(scale=obstacles.base_scale(uid) * factor)
            self.refresh_obstacles()

    def remove(self, uid: int) -> None:
        self.session.obstacles.remove(uid)
        self.refresh_obstacles(gizmos=True)

    def add(self, gen: int, ob, uid: int, label: str, client) -> None:
        if gen != self.session.info.gen:
            return  # the scene was switched meanwhile
        self.session.obstacles.add(ob, uid, label)
        self.refresh_obstacles(gizmos=True)
        self.notify(client, "Obstacle added", f"{label}: drag its gizmo to move it", "green", auto_close=5)

    def swap(self, session: Session) -> None:
        """Swap in a whole new session at once; the panels are rebuilt for its scene."""
        self.session = session
        self.info = session.info
        self.quality = session.info.quality
        self.warning = None
        if self.auto is not None:
            self.auto = AutoDt(session.sim.dt)
        self.serial += 1
        self.dirty = True
        self.refresh_obstacles()
        self.show_scene(session.info)

    def refresh_obstacles(self, gizmos: bool = False) -> None:
        self.obstacle_views = self.session.obstacles.views()
        if gizmos:
            self.panels.sync_gizmos(self.obstacle_views)


def set_range(guard: Guard, key: str, value) -> str:
    """A range slider's `X_range` = (lo, hi): `X_min` and `X_max` set in the order that keeps the
    minimum at most the maximum at each step (the maximum first when lo is above it), both or
    neither (the first is put back when the second is refused). Returns `X_min`; ParamError for a
    key with no such pair or a value that is not an ordered pair."""
    stem = key.removesuffix("_range")
    low_key, high_key = stem + "_min", stem + "_max"
    scene = guard.sim.scene
    old_low, old_high = lookup_param(scene, low_key), lookup_param(scene, high_key)
    if old_low is None or old_high is None:
        raise ParamError(f"{key}: no such parameter (nor a range: no {low_key} and {high_key})")
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ParamError(f"{key}: {brief(value)} is not a pair (min, max)")
    lo, hi = (checked_number(x, -1e15, 1e15) for x in value)
    if lo > hi:
        raise ParamError(f"{key}: ({lo:g}, {hi:g}) is not ordered: the minimum is above the maximum")
    order = [(low_key, lo, old_low), (high_key, hi, old_high)]
    if lo > old_high:
        order.reverse()  # raise the maximum first
    blamed = guard.last_change
    guard.set_param(order[0][0], order[0][1])
    try:
        guard.set_param(order[1][0], order[1][1])
    except (ParamError, ValueError, TypeError):
        guard.sim.set_param(order[0][0], order[0][2])  # the scene as it was, the guard's blame too
        guard.last_change = blamed
        raise
    return low_key


def _slider_set(specs) -> list[tuple[str, str, str]]:
    return [(s.key, s.part, s.label) for s in specs]


def client_of(requester: Requester | None):
    """The browser that sent a request (None: the code, or not known)."""
    return None if requester is None else requester.client


def panel_of(requester: Requester | None):
    """The panel a request came from (None: the code)."""
    return None if requester is None else requester.panel

