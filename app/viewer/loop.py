"""The simulation thread: it owns the Simulation and its Guard, and is the only thread that changes
them.

The GUI's threads (and the tests) only post, through the thread-safe `request_*` methods:
parameter changes and gizmo poses, coalesced to the latest value per key; commands (play, step,
reset, auto dt, a setting that needs a reset, scale, remove, add, swap) in a queue, run in order.
Each turn the thread runs what was posted, then steps as many times as fit before the next frame is
due (numba's kernels release the GIL), and at most `fps` times a second copies what is shown into a
Frame (frame.py), with the margin to the stability bound at the fastest particle's speed
(bounds.py). A scene switch, or a reload at another quality level, builds the whole new session on
a worker thread while the old one runs on, then swaps it in at once; the quality level chosen holds
for the scenes switched to after it. A step the guard rolls back is reported, and the setting that
caused it undone; with auto dt on and nothing to undo, auto dt backs off instead.

A setting that takes the scene (its bounds at its characteristic speed) out of the safe region is
applied all the same: its sender is told which bound and by how much, and the live panel shows it.
"""

from __future__ import annotations

import queue
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flowsim_core import (
    Guard,
    MeshError,
    ParamError,
    Simulation,
    assets_root,
    characteristic_speed,
    load_mesh,
    load_mesh_bytes,
    load_scene,
    lookup_param,
    obstacle_spacing,
)

from . import drawing as dr
from .bounds import AutoDt, BoundsWatch, level, max_speed, outside_text, settings_warning
from .controls import Controls, Panels
from .data import SceneInfo
from .frame import FrameStream, StepClock, make_frame
from .obstacle_map import ObstacleMap, place_mesh, set_pose


class Session:
    """A scene's simulation, its guard and the viewer's names for its obstacles."""

    def __init__(self, info: SceneInfo, sim: Simulation, obstacles: ObstacleMap):
        self.info = info
        self.sim = sim
        self.guard = Guard(sim)
        self.obstacles = obstacles
        self.step_requests = 0


class SimLoop:
    """The simulation thread (`run`) and what it is asked to do. `notify(client, title, body,
    colour, ...)` tells browsers; `show_scene(info)` rebuilds the panels for a new scene."""

    def __init__(self, *, panels: Panels, stream: FrameStream, stop: threading.Event, ready: threading.Event,
                 log: Callable[[str], None], notify, show_scene: Callable[[SceneInfo], None],
                 fps: float, playing: bool, sim_threads: int | None, quality: str = "balanced"):
        self._panels = panels
        self._stream = stream
        self._stop = stop
        self._ready = ready
        self._log = log
        self._notify = notify
        self._show_scene = show_scene
        self.frame_interval = 1.0 / float(fps)
        self.playing = bool(playing)
        self.sim_threads = sim_threads  # numba threads for the steps (None: all cores)
        self.quality = quality  # the level scenes are loaded at (scenes.QUALITY_LEVELS)
        self.auto: AutoDt | None = None  # auto dt, when on
        self.warning: str | None = None  # why the settings are outside the safe region, after a change
        self.watch = BoundsWatch()
        self.session: Session | None = None
        self.info: SceneInfo | None = None
        self.obstacle_views: tuple = ()
        self.fatal: BaseException | None = None  # what stopped the thread before the first frame
        self.clock = StepClock()
        self._gen = 0
        self._uid = 0
        self._serial = 0
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._params: dict[str, tuple] = {}
        self._poses: dict[int, tuple] = {}
        self._input_lock = threading.Lock()
        self._wake = threading.Event()
        self._dirty = True
        self._switching = threading.Lock()

    # -- what other threads call: they only post ----------------------------------------------------

    def wake(self) -> None:
        self._wake.set()

    def _post(self, fn, *args) -> None:
        self._commands.put((fn, args))
        self._wake.set()

    def request_param(self, key: str, value, origin: Controls | None = None, reset: bool = False) -> None:
        """Set a parameter live; `reset`: one that takes effect only from a reset (the water's
        method), so the simulation is reset with it."""
        if reset:
            self._post(self._do_param_reset, key, value, origin)
            return
        with self._input_lock:
            self._params[key] = (value, origin)
        self._wake.set()

    def request_auto_dt(self, on: bool) -> None:
        self._post(self._do_auto_dt, bool(on))

    def request_play(self, playing: bool) -> None:
        self._post(self._do_play, bool(playing))

    def request_step(self) -> None:
        self._post(self._do_step)

    def request_reset(self, seed: int | None = None) -> None:
        self._post(self._do_reset, seed)

    def request_scale(self, uid: int, factor: float) -> None:
        self._post(self._do_scale, uid, float(factor))

    def request_remove(self, uid: int) -> None:
        self._post(self._do_remove, uid)

    def request_frame(self) -> None:
        """Show again (a display setting changed while paused)."""
        self._post(lambda: None)

    def request_pose(self, uid: int, position, wxyz, origin: Controls | None = None) -> None:
        with self._input_lock:
            self._poses[uid] = (np.asarray(position, float), np.asarray(wxyz, float), origin)
        self._wake.set()

    def request_switch(self, name: str, origin: Controls | None = None, wait: bool = False) -> None:
        """Build the new scene's session on a worker thread (the old one keeps running), then swap."""
        self._load(name, lambda: self.make_session(name, None, (), self.quality), origin, wait)

    def request_quality(self, quality: str, origin: Controls | None = None, wait: bool = False) -> None:
        """Reload the running scene at another quality level (its seed and first overrides kept),
        as a scene switch does."""
        info, seed = self.info, self.session.sim.seed
        self._load(f"{info.name} ({quality})", lambda: self.make_session(info.source, seed, info.overrides, quality),
                   origin, wait)

    def _load(self, name: str, make: Callable[[], Session], origin: Controls | None, wait: bool) -> None:
        client = origin.client if origin else None

        def build():
            if not self._switching.acquire(blocking=False):
                self._notify(client, "Busy", "another scene is loading", "yellow")
                return
            note = None
            try:
                note = self._notify(client, f"Loading {name}", "building the scene and its obstacles", None,
                                    loading=True, auto_close=None)
                self._post(self._do_swap, make())
            except (ParamError, MeshError, ValueError) as exc:
                self._notify(client, "Scene not loaded", str(exc), "red")
            finally:
                self._switching.release()
                for handle in note or ():
                    try:
                        handle.remove()
                    except Exception:
                        pass

        if wait:
            build()
        else:
            threading.Thread(target=build, name="flowsim-load", daemon=True).start()

    def request_add_upload(self, name: str, content: bytes, client=None) -> int | None:
        """An uploaded mesh file: checked and built here (the caller's thread), then added."""
        try:
            mesh = load_mesh_bytes(content, Path(name).suffix, name or "upload")
            return self._add_mesh(mesh, Path(name).name or "upload", client)
        except (MeshError, ValueError) as exc:
            self._notify(client, "Mesh rejected", str(exc), "red", auto_close=15)
            self._log(f"mesh rejected: {exc}")
            return None

    def request_add_asset(self, filename: str, client=None) -> int | None:
        try:
            mesh = load_mesh(assets_root() / "meshes" / filename)
            return self._add_mesh(mesh, filename, client)
        except (MeshError, ValueError) as exc:
            self._notify(client, "Mesh rejected", str(exc), "red", auto_close=15)
            return None

    def _add_mesh(self, mesh, label: str, client) -> int:
        info = self.info
        ob = place_mesh(mesh, label, info)
        uid = self._next_uid()
        self._post(self._do_add, info.gen, ob, uid, label, client)
        return uid

    def _next_uid(self) -> int:
        with self._input_lock:
            self._uid += 1
            return self._uid

    # -- sessions ----------------------------------------------------------------------------------

    def make_session(self, name: str, seed: int | None, overrides: tuple[str, ...] = (),
                     quality: str = "balanced") -> Session:
        scene = load_scene(name, overrides, quality=quality)
        sim = Simulation(scene, seed=seed)
        with self._input_lock:
            self._gen += 1
            gen = self._gen
        view = dr.scene_view(scene.dimension, scene.domain.lower, scene.domain.upper,
                             None if scene.water is None else scene.water.gravity)
        info = SceneInfo(
            gen=gen, name=scene.name, source=str(name), overrides=tuple(overrides), quality=quality, scene=scene,
            seed=sim.seed, dimension=scene.dimension,
            models=tuple(scene.models), lower=tuple(scene.domain.lower), upper=tuple(scene.domain.upper),
            open_faces=tuple(scene.domain.open), spacing=obstacle_spacing(scene),
            speed_scale=dr.SPEED_SCALE * characteristic_speed(scene), view=view,
            has_eddies=sim.eddies is not None,
        )
        return Session(info, sim, ObstacleMap(sim, self._next_uid))

    # -- the thread ---------------------------------------------------------------------------------

    def run(self, initial: str, seed: int | None, overrides: tuple[str, ...]) -> None:
        if self.sim_threads:
            import numba

            # numba's thread count is per calling thread: this limits only the simulation's kernels
            numba.set_num_threads(max(1, min(int(self.sim_threads), numba.config.NUMBA_NUM_THREADS)))
        try:
            self._do_swap(self.make_session(initial, seed, overrides, self.quality))
        except BaseException as exc:  # noqa: BLE001 - reported by wait_ready
            self.fatal = exc
            self._ready.set()
            return
        next_frame = 0.0
        while not self._stop.is_set():
            try:
                self._run_commands()
                s = self.session
                if self.playing or s.step_requests:
                    self._run_steps(s, next_frame)
                now = time.perf_counter()
                # a frame is due when the next step would end nearer the frame's time than this one:
                # with steps of 30 ms and frames every 33 ms, every step is shown, not every other
                if self._dirty and now + 0.5e-3 * self.clock.step_ms >= next_frame:
                    self._publish(s, now)
                    # a frame late by a slow step is made up at the next step; more than one
                    # frame's worth of lateness is let go
                    next_frame = max(next_frame + self.frame_interval, now - self.frame_interval)
                elif not (self.playing or s.step_requests):
                    self._wake.wait(max(0.0, next_frame - now) if self._dirty else 0.2)
                    self._wake.clear()
            except Exception:  # keep serving: say what went wrong
                self._log("simulation thread error:\n" + traceback.format_exc())
                self.playing = False
                time.sleep(0.2)

    def _run_steps(self, s: Session, deadline: float) -> None:
        """Step (at least once) until the next step would end past the next frame's time
        `deadline`, or until something needs doing."""
        while True:
            t0 = time.perf_counter()
            if self.auto is not None:
                s.sim.set_dt(self.auto.pick(self.watch.at(s.sim.scene, max_speed(s.sim))))
            event = s.guard.step()
            t1 = time.perf_counter()
            self.clock.stepped(t1 - t0)
            self._dirty = True
            if event is not None:
                self._serial += 1
                self._log(event.message)
                self._notify(None, "Step rolled back", event.message, "yellow", auto_close=12)
                if event.cause is not None:
                    self._panels.show_param(event.cause.key, s.sim.scene)
                    self._check_settings(s.sim.scene)
                if not event.reverted:
                    if self.auto is not None and self.auto.back_off():  # a smaller dt will not repeat it
                        self._notify(None, "Auto dt backs off", f"to {self.auto.fraction:.2g} × the bound", "yellow")
                    else:
                        self._do_play(False)
                return
            if s.step_requests:
                s.step_requests -= 1
                if not self.playing:
                    return
            if t1 + 1e-3 * self.clock.step_ms > deadline or self._wake.is_set() or self._stop.is_set():
                return

    def _publish(self, s: Session, now: float) -> None:
        live = {"bounds": self.watch.at(s.sim.scene, max_speed(s.sim)), "auto_dt": self.auto is not None,
                "warning": self.warning}
        self._stream.publish(make_frame(s.sim, s.info.gen, self._serial, self.obstacle_views, self.clock, now, live))
        self._dirty = False

    def _run_commands(self) -> None:
        self._wake.clear()
        with self._input_lock:
            params, self._params = self._params, {}
            poses, self._poses = self._poses, {}
        while True:
            try:
                fn, args = self._commands.get_nowait()
            except queue.Empty:
                break
            fn(*args)
            self._dirty = True
        for key, (value, origin) in params.items():
            self._apply_param(key, value, origin)
        for uid, (position, wxyz, origin) in poses.items():
            self._apply_pose(uid, position, wxyz, origin)

    # -- what the thread does ---------------------------------------------------------------------------

    def _apply_param(self, key: str, value, origin) -> bool:
        guard = self.session.guard
        before = self.watch.at(guard.sim.scene)
        try:
            if key.endswith(".radius_range"):  # two parameters that must stay ordered
                prefix = key.rsplit(".", 1)[0]
                lo, hi = value
                order = [(f"{prefix}.radius_min", lo), (f"{prefix}.radius_max", hi)]
                if lo > lookup_param(guard.sim.scene, f"{prefix}.radius_max"):
                    order.reverse()  # raise the maximum first
                for k, v in order:
                    guard.set_param(k, v)
                key = f"{prefix}.radius_min"
            else:
                guard.set_param(key, value)
        except ParamError as exc:
            self._notify(origin.client if origin else None, "Setting refused", str(exc), "red")
            if origin is not None:
                origin.show_param(key, self.session.sim.scene)
            return False
        self._dirty = True
        scene = guard.sim.scene
        self._panels.show_param(key, scene, skip=origin)
        after = self.watch.at(scene)
        warning = settings_warning(before, after)
        if warning is not None:
            self._notify(origin.client if origin else None, "Outside the safe region", f"{key}: {warning}",
                         "orange", auto_close=12)
            self.warning = f"{key}: {outside_text(after)} at the scene's speed"
        self._check_settings(scene)
        return True

    def _check_settings(self, scene) -> None:
        """The live panel's warning goes once the settings are back inside the safe region."""
        if self.warning is not None and level(self.watch.at(scene)) != "outside":
            self.warning = None

    def _do_param_reset(self, key: str, value, origin) -> None:
        if self._apply_param(key, value, origin):
            self._do_reset(None)

    def _do_auto_dt(self, on: bool) -> None:
        sim = self.session.sim
        if on and self.auto is None:
            self.auto = AutoDt(sim.dt)
        elif not on and self.auto is not None:
            sim.set_dt(self.auto.base_dt)
            self.auto = None
        self._panels.show_auto_dt(on)

    def _apply_pose(self, uid: int, position, wxyz, origin) -> None:
        ob = self.session.obstacles.find(uid)
        if ob is None:
            return
        set_pose(ob, position, wxyz)
        self._dirty = True
        self._refresh_obstacles()
        view = next((o for o in self.obstacle_views if o.uid == uid), None)
        if view is not None:
            self._panels.move_gizmo(view, skip=origin)

    def _do_play(self, playing: bool) -> None:
        self.playing = playing
        self._panels.show_playing(playing)

    def _do_step(self) -> None:
        self.session.step_requests += 1

    def _do_reset(self, seed: int | None) -> None:
        s = self.session
        if seed is not None:
            s.sim.seed = int(seed)
        if self.auto is not None:  # the settling before t = 0 runs at the scene's own dt
            s.sim.set_dt(self.auto.base_dt)
            self.auto = AutoDt(self.auto.base_dt)
        s.guard.reset()
        self._serial += 1
        before = [o.uid for o in self.obstacle_views]
        self._refresh_obstacles()
        if [o.uid for o in self.obstacle_views] != before:  # the reset rebuilt the scene's obstacles
            self._panels.sync_gizmos(self.obstacle_views)

    def _do_scale(self, uid: int, factor: float) -> None:
        obstacles = self.session.obstacles
        ob = obstacles.find(uid)
        if ob is not None:
            ob.set_pose(scale=obstacles.base_scale(uid) * factor)
            self._refresh_obstacles()

    def _do_remove(self, uid: int) -> None:
        self.session.obstacles.remove(uid)
        self._refresh_obstacles(gizmos=True)

    def _do_add(self, gen: int, ob, uid: int, label: str, client) -> None:
        if gen != self.session.info.gen:
            return  # the scene was switched meanwhile
        self.session.obstacles.add(ob, uid, label)
        self._refresh_obstacles(gizmos=True)
        self._notify(client, "Obstacle added", f"{label}: drag its gizmo to move it", "green", auto_close=5)

    def _do_swap(self, session: Session) -> None:
        """Swap in a whole new session at once; the panels are rebuilt for its scene."""
        self.session = session
        self.info = session.info
        self.quality = session.info.quality
        self.warning = None
        if self.auto is not None:
            self.auto = AutoDt(session.sim.dt)
        self._serial += 1
        self._dirty = True
        self._refresh_obstacles()
        self._show_scene(session.info)

    def _refresh_obstacles(self, gizmos: bool = False) -> None:
        self.obstacle_views = self.session.obstacles.views()
        if gizmos:
            self._panels.sync_gizmos(self.obstacle_views)
