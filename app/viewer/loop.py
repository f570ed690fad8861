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
    scene_names,
)
from flowsim_core.scenes import QUALITY_LEVELS

from . import drawing as dr
from .bounds import AutoDt, BoundsWatch, level, max_speed, outside_text, settings_warning
from .controls import Panels
from .data import Origin, SceneInfo
from .frame import FrameStream, StepClock, make_frame
from .obstacle_map import ObstacleMap, mesh_choices, place_mesh, set_pose
from .sliders import (
    OBSTACLE_SCALE,
    brief,
    checked_choice,
    checked_number,
    checked_pose,
    checked_seed,
    checked_setting,
)

MAX_QUEUED = 256  # commands waiting at once: more are refused (Busy), a flood of clicks never piles up
MAX_PENDING_STEPS = 30  # Step clicks waiting at once: more are dropped
LABEL_LENGTH = 60  # characters of an upload's file name kept as its label
MAX_OBSTACLES = 16  # obstacles in a scene at once: each costs every step its distance grid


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
        self._reset: tuple | None = None  # (seed, origin) of the reset waiting in the queue
        self._adding = threading.Lock()  # one mesh built at a time (its distance grid takes a while)
        self._adds_waiting = 0  # meshes built and queued, not yet in the scene
        self._input_lock = threading.Lock()
        self._wake = threading.Event()
        self._dirty = True
        self._switching = threading.Lock()
        self._operator_sources: set[str] = set()  # scenes the code loaded (--scene PATH): a browser may reload them

    # -- what other threads call: they only post ----------------------------------------------------
    #
    # Every value is checked here before it is queued (a refusal is told to its sender at once),
    # and again when the simulation thread applies it; a request that fails when applied is
    # reported to its sender, and the loop goes on as before.

    def wake(self) -> None:
        self._wake.set()

    def _post(self, fn, *args, origin: Origin | None = None) -> bool:
        if self._commands.qsize() >= MAX_QUEUED:
            self._refuse(origin, "Busy", f"{MAX_QUEUED} requests are waiting: try again in a moment")
            return False
        self._commands.put((fn, args, origin))
        self._wake.set()
        return True

    def _refuse(self, origin: Origin | None, what: str, why: str) -> None:
        """A request refused: its sender is told (and the log, for a request from the code)."""
        self._log(f"refused: {what}: {why}")
        client = _client(origin)
        if client is not None:
            self._notify(client, "Refused", f"{what}: {why}", "red", auto_close=10)

    def _failed(self, origin: Origin | None, what: str) -> None:
        """A request that raised when applied: its sender is told (everyone, when no sender is
        known); the loop goes on."""
        self._log(f"request failed: {what}\n" + traceback.format_exc())
        why = traceback.format_exc(limit=0).strip().splitlines()[-1]
        self._notify(_client(origin), "Request failed", f"{what}: {why}", "red", auto_close=12)

    def request_param(self, key: str, value, origin: Origin | None = None, reset: bool = False) -> None:
        """Set a parameter live; `reset`: one that takes effect only from a reset (the water's
        method), so the simulation is reset with it."""
        try:
            if not isinstance(key, str) or len(key) > 100:
                raise ValueError(f"no parameter {brief(key)}")
            value = checked_setting(value)
        except ValueError as exc:
            self._refuse(origin, "Setting", str(exc))
            self._show_back(origin, key)
            return
        if reset:
            self._post(self._do_param_reset, key, value, origin, origin=origin)
            return
        with self._input_lock:
            self._params[key] = (value, origin)
        self._wake.set()

    def _show_back(self, origin: Origin | None, key) -> None:
        panel, s = _panel(origin), self.session
        if panel is not None and s is not None and isinstance(key, str):
            panel.show_param(key, s.sim.scene)

    def request_auto_dt(self, on: bool) -> None:
        self._post(self._do_auto_dt, bool(on))

    def request_play(self, playing: bool) -> None:
        self._post(self._do_play, bool(playing))

    def request_step(self) -> None:
        self._post(self._do_step)

    def request_reset(self, seed: int | None = None, origin: Origin | None = None) -> None:
        if seed is not None:
            try:
                seed = checked_seed(seed)
            except ValueError as exc:
                self._refuse(origin, "Reset", str(exc))
                return
        with self._input_lock:  # resets asked for while one waits are that one (the latest seed)
            waiting, self._reset = self._reset is not None, (seed, origin)
        if not waiting and not self._post(self._do_waiting_reset, origin=origin):
            with self._input_lock:
                self._reset = None

    def request_scale(self, uid: int, factor: float, origin: Origin | None = None) -> None:
        try:
            factor = checked_number(factor, *OBSTACLE_SCALE[:2])
        except ValueError as exc:
            self._refuse(origin, "Scale", str(exc))
            return
        self._post(self._do_scale, uid, factor, origin=origin)

    def request_remove(self, uid: int, origin: Origin | None = None) -> None:
        self._post(self._do_remove, uid, origin=origin)

    def request_frame(self) -> None:
        """Show again (a display setting changed while paused)."""
        self._post(lambda: None)

    def request_pose(self, uid: int, position, wxyz, origin: Origin | None = None) -> None:
        info = self.info
        try:
            if info is None:
                raise ValueError("no scene runs yet")
            position, wxyz = checked_pose(position, wxyz, info.lower, info.upper)
        except ValueError as exc:
            self._refuse(origin, f"obstacle {brief(uid)}", str(exc))
            return
        with self._input_lock:
            self._poses[uid] = (position, wxyz, origin)
        self._wake.set()

    def request_switch(self, name: str, origin: Origin | None = None, wait: bool = False) -> None:
        """Build the new scene's session on a worker thread (the old one keeps running), then swap.
        From a browser (`origin` given) only a shipped scene, or one the operator loaded (the
        command line's --scene PATH), may be named: never a path of the browser's choosing."""
        if origin is None:
            self._operator_sources.add(str(name))
        elif not (isinstance(name, str) and (name in scene_names() or name in self._operator_sources)):
            self._refuse(origin, "Scene", f"{brief(name)} is not one of the scenes offered")
            return
        self._load(name, lambda: self.make_session(name, None, (), self.quality), origin, wait)

    def request_quality(self, quality: str, origin: Origin | None = None, wait: bool = False) -> None:
        """Reload the running scene at another quality level (its seed and first overrides kept),
        as a scene switch does."""
        try:
            quality = checked_choice(quality, QUALITY_LEVELS)
        except ValueError as exc:
            self._refuse(origin, "Quality", str(exc))
            return
        info, seed = self.info, self.session.sim.seed
        self._load(f"{info.name} ({quality})", lambda: self.make_session(info.source, seed, info.overrides, quality),
                   origin, wait)

    def _load(self, name: str, make: Callable[[], Session], origin: Origin | None, wait: bool) -> None:
        client = _client(origin)

        def build():
            if not self._switching.acquire(blocking=False):
                self._notify(client, "Busy", "another scene is loading", "yellow")
                return
            note = None
            try:
                note = self._notify(client, f"Loading {name}", "building the scene and its obstacles", None,
                                    loading=True, auto_close=None)
                self._post(self._do_swap, make(), origin=origin)
            except (ParamError, MeshError, ValueError) as exc:
                self._notify(client, "Scene not loaded", str(exc), "red")
            except Exception as exc:  # noqa: BLE001 - whatever stops a scene, its sender is told
                self._log(f"scene {name} not loaded:\n" + traceback.format_exc())
                self._notify(client, "Scene not loaded", f"{type(exc).__name__}: see the server's log", "red")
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
        """An uploaded mesh file: checked and built here (the caller's thread), then added. It is
        held in memory only: its name is a label, never a path."""
        label = upload_label(name)
        if not self._may_add(client):
            return None
        try:
            if not isinstance(content, (bytes, bytearray)):
                raise MeshError(f"{label}: not a file's content")
            mesh = load_mesh_bytes(bytes(content), Path(label).suffix, label)
            return self._add_mesh(mesh, label, client)
        except (MeshError, ValueError) as exc:
            self._notify(client, "Mesh rejected", str(exc), "red", auto_close=15)
            self._log(f"mesh rejected: {exc}")
        except Exception as exc:  # noqa: BLE001 - a malformed file can make a reader raise anything
            self._log(f"mesh rejected: {label}:\n" + traceback.format_exc())
            self._notify(client, "Mesh rejected", f"{label}: cannot read it ({type(exc).__name__})", "red",
                         auto_close=15)
        finally:
            self._adding.release()
        return None

    def request_add_asset(self, filename: str, client=None) -> int | None:
        """One of the shipped meshes (mesh_choices), by its file name exactly: never a path."""
        if not (isinstance(filename, str) and filename in mesh_choices()):
            self._refuse(Origin(None, client), "Mesh", f"{brief(filename)} is not one of the shipped meshes")
            return None
        if not self._may_add(client):
            return None
        try:
            mesh = load_mesh(assets_root() / "meshes" / filename)
            return self._add_mesh(mesh, filename, client)
        except (MeshError, ValueError) as exc:
            self._notify(client, "Mesh rejected", str(exc), "red", auto_close=15)
            return None
        finally:
            self._adding.release()

    def _may_add(self, client) -> bool:
        """Whether a mesh may be built now (then `_adding` is held): one at a time, and at most
        MAX_OBSTACLES in the scene."""
        if len(self.obstacle_views) + self._adds_waiting >= MAX_OBSTACLES:
            self._refuse(Origin(None, client), "Mesh", f"the scene has {MAX_OBSTACLES} obstacles, the most it may")
            return False
        if not self._adding.acquire(blocking=False):
            self._refuse(Origin(None, client), "Busy", "another mesh is being added")
            return False
        return True

    def _add_mesh(self, mesh, label: str, client) -> int:
        info = self.info
        ob = place_mesh(mesh, label, info)
        uid = self._next_uid()
        with self._input_lock:
            self._adds_waiting += 1
        if not self._post(self._do_add, info.gen, ob, uid, label, client, origin=Origin(None, client)):
            with self._input_lock:
                self._adds_waiting -= 1
            return None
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
        self._operator_sources.add(str(initial))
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
            except Exception:  # a failing step (not a request: those are caught one by one), keep serving
                self._log("simulation thread error:\n" + traceback.format_exc())
                self._dirty = False  # no frame again until something changes
                if self.playing:  # the same step would fail again: pause, and say so
                    self._do_play(False)
                    self._notify(None, "Simulation paused", "a step failed (the server's log says why)", "red",
                                 auto_close=None)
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
                fn, args, origin = self._commands.get_nowait()
            except queue.Empty:
                break
            self._dirty = True
            try:
                fn(*args)
            except Exception:  # a bad request never stops the loop: its sender is told
                self._failed(origin, getattr(fn, "__name__", "request").removeprefix("_do_").replace("_", " "))
        for key, (value, origin) in params.items():
            try:
                self._apply_param(key, value, origin)
            except Exception:
                self._failed(origin, f"setting {key}")
        for uid, (position, wxyz, origin) in poses.items():
            try:
                self._apply_pose(uid, position, wxyz, origin)
            except Exception:
                self._failed(origin, f"moving obstacle {uid}")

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
        except (ParamError, ValueError, TypeError) as exc:
            self._log(f"setting refused: {key}: {exc}")
            self._notify(_client(origin), "Setting refused", str(exc), "red")
            self._show_back(origin, key)
            return False
        self._dirty = True
        scene = guard.sim.scene
        self._panels.show_param(key, scene, skip=_panel(origin))
        after = self.watch.at(scene)
        warning = settings_warning(before, after)
        if warning is not None:
            self._notify(_client(origin), "Outside the safe region", f"{key}: {warning}",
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
        info = self.session.info
        position, wxyz = checked_pose(position, wxyz, info.lower, info.upper)  # this session's domain
        set_pose(ob, position, wxyz)
        self._dirty = True
        self._refresh_obstacles()
        view = next((o for o in self.obstacle_views if o.uid == uid), None)
        if view is not None:
            self._panels.move_gizmo(view, skip=_panel(origin))

    def _do_play(self, playing: bool) -> None:
        self.playing = playing
        self._panels.show_playing(playing)

    def _do_step(self) -> None:
        s = self.session
        s.step_requests = min(s.step_requests + 1, MAX_PENDING_STEPS)

    def _do_waiting_reset(self) -> None:
        with self._input_lock:
            (seed, _), self._reset = self._reset, None
        self._do_reset(seed)

    def _do_reset(self, seed: int | None) -> None:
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
        self._serial += 1
        before = [o.uid for o in self.obstacle_views]
        self._refresh_obstacles()
        if [o.uid for o in self.obstacle_views] != before:  # the reset rebuilt the scene's obstacles
            self._panels.sync_gizmos(self.obstacle_views)

    def _do_scale(self, uid: int, factor: float) -> None:
        factor = checked_number(factor, *OBSTACLE_SCALE[:2])
        obstacles = self.session.obstacles
        ob = obstacles.find(uid)
        if ob is not None:
            ob.set_pose(scale=obstacles.base_scale(uid) * factor)
            self._refresh_obstacles()

    def _do_remove(self, uid: int) -> None:
        self.session.obstacles.remove(uid)
        self._refresh_obstacles(gizmos=True)

    def _do_add(self, gen: int, ob, uid: int, label: str, client) -> None:
        with self._input_lock:
            self._adds_waiting -= 1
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


def _client(origin: Origin | None):
    """The browser that sent a request (None: the code, or not known)."""
    return None if origin is None else origin.client


def _panel(origin: Origin | None):
    """The panel a request came from (None: the code)."""
    return None if origin is None else origin.panel


def upload_label(name) -> str:
    """An uploaded file's label: its base name, printable, at most LABEL_LENGTH characters (the
    suffix kept, it names the format). Never a path: uploads are held in memory."""
    text = Path(str(name) if isinstance(name, str) else "upload").name
    text = "".join(ch for ch in text if ch.isprintable()).strip() or "upload"
    if len(text) > LABEL_LENGTH:
        suffix = Path(text).suffix[:8]
        text = text[: LABEL_LENGTH - len(suffix) - 1] + "…" + suffix
    return text
