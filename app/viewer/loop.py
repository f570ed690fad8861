"""The simulation thread: it owns the Simulation and its Guard, and is the only thread that changes
them.

The GUI's threads (and the tests) only post, through the thread-safe `requests` (request_queue.py):
parameter changes and gizmo poses, coalesced to the latest value per key; commands (play, step,
reset, auto dt, a setting that needs a reset, scale, remove, add, swap) in a queue, run in order.
Each turn the thread runs what was posted, then steps as many times as fit before the next frame is
due (numba's kernels release the GIL), and at most `fps` times a second copies what is shown into a
Frame (frame.py), with the margin to the stability bound at the fastest particle's speed
(bounds.py). A scene switch, or a reload at another quality level, builds the whole new session on
a worker thread while the old one runs on, then swaps it in at once; the quality level chosen holds
for the scenes switched to after it. A step the guard rolls back is reported, and the setting that
caused it undone; with auto dt on and nothing to undo, auto dt backs off instead.

SimLoop is this thread, composed of its inbox (`requests`, request_queue.py: what other threads
post, checked) and the session it runs (`running`, request_handlers.py: what a request does to it).
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable

from flowsim_core import Simulation, characteristic_speed, obstacle_spacing

from . import auto_quality
from . import drawing as dr
from .bounds import AutoDt, max_speed
from .controls import Panels
from .data import DisplaySettings, SceneInfo
from .frame import FrameStream, StepClock, make_frame
from .live_panel import BuildNote
from .obstacle_map import ObstacleMap
from .request_handlers import Running, Session
from .request_queue import Requests


class SimLoop:
    """The simulation thread (`run`): it takes what was posted to `requests` (request_queue.py),
    applies it to `running` (request_handlers.py), steps, and publishes frames to `stream`.
    `notify(client, title, body, colour, ...)` tells browsers; `show_scene(info)` rebuilds the
    panels for a new scene."""

    def __init__(self, *, panels: Panels, stream: FrameStream, stop: threading.Event, ready: threading.Event,
                 log: Callable[[str], None], notify, show_scene: Callable[[SceneInfo], None],
                 fps: float, playing: bool, sim_threads: int | None, quality: str = "balanced",
                 display: DisplaySettings | None = None, build_note: BuildNote | None = None):
        self.running = Running(panels=panels, log=log, notify=notify, show_scene=show_scene, playing=playing,
                               quality=quality)
        self.requests = Requests(self.running, self.make_session, log=log, notify=notify)
        self._stream = stream
        self._stop = stop
        self._ready = ready
        self.frame_interval = 1.0 / float(fps)
        self.sim_threads = sim_threads  # numba threads for the steps (None: all cores)
        self.display = display or DisplaySettings()  # what is shown: a hidden layer costs nothing
        self.build_note = build_note or BuildNote()  # what a session's build is doing, for the live panel
        self.fatal: BaseException | None = None  # what stopped the thread before the first frame
        self.clock = StepClock()
        self._gen = 0
        self._gen_lock = threading.Lock()

    # -- sessions ----------------------------------------------------------------------------------

    def make_session(self, name: str, seed: int | None, overrides: tuple[str, ...] = (),
                     quality: str = "balanced", rung: int | None = None) -> Session:
        scene, auto = auto_quality.scene_for(name, tuple(overrides), quality, rung)  # auto: at its rung
        try:  # the live panel tells how far the settle is: a dam break's takes seconds, uncached
            sim = Simulation(scene, seed=seed,
                             progress=lambda done: self.build_note.set(f"settling the water: {100 * done:.0f} %"))
        finally:
            self.build_note.clear()
        with self._gen_lock:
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
        session = Session(info, sim, ObstacleMap(sim, self.requests.next_uid))
        session.auto_quality = auto  # the auto level's controller (None at a fixed level)
        return session

    # -- the thread ---------------------------------------------------------------------------------

    def run(self, initial: str, seed: int | None, overrides: tuple[str, ...]) -> None:
        if self.sim_threads:
            import numba

            # numba's thread count is per calling thread: this limits only the simulation's kernels
            numba.set_num_threads(max(1, min(int(self.sim_threads), numba.config.NUMBA_NUM_THREADS)))
        self.requests.allow_source(initial)
        running = self.running
        try:
            running.swap(self.make_session(initial, seed, overrides, running.quality))
        except BaseException as exc:  # noqa: BLE001 - reported by wait_ready
            self.fatal = exc
            self._ready.set()
            return
        next_frame = 0.0
        while not self._stop.is_set():
            try:
                self.run_commands()
                s = running.session
                if running.playing or s.step_requests:
                    self.run_steps(s, next_frame)
                now = time.perf_counter()
                # a frame is due when the next step would end nearer the frame's time than this one:
                # with steps of 30 ms and frames every 33 ms, every step is shown, not every other
                if running.dirty and now + 0.5e-3 * self.clock.step_ms >= next_frame:
                    self._publish(s, now)
                    self.auto_quality_turn(s, now)
                    # a frame late by a slow step is made up at the next step; more than one
                    # frame's worth of lateness is let go
                    next_frame = max(next_frame + self.frame_interval, now - self.frame_interval)
                elif not (running.playing or s.step_requests):
                    self.requests.wait(max(0.0, next_frame - now) if running.dirty else 0.2)
            except Exception:  # a failing step (not a request: those are caught one by one), keep serving
                running.log("simulation thread error:\n" + traceback.format_exc())
                running.dirty = False  # no frame again until something changes
                if running.playing:  # the same step would fail again: pause, and say so
                    running.play(False)
                    running.notify(None, "Simulation paused", "a step failed (the server's log says why)", "red",
                                   auto_close=None)
                time.sleep(0.2)

    def run_steps(self, s: Session, deadline: float) -> None:
        """Step (at least once) until the next step would end past the next frame's time
        `deadline`, or until something needs doing."""
        running = self.running
        while True:
            t0 = time.perf_counter()
            if running.auto is not None:
                s.sim.set_dt(running.auto.pick(running.watch.at(s.sim.scene, max_speed(s.sim))))
            event = s.guard.step()
            t1 = time.perf_counter()
            self.clock.stepped(t1 - t0)
            running.dirty = True
            if event is not None:
                running.serial += 1
                running.log(event.message)
                running.notify(None, "Step rolled back", event.message, "yellow", auto_close=12)
                if event.cause is not None:
                    running.panels.show_param(event.cause.key, s.sim.scene)
                    running.check_settings(s.sim.scene)
                if not event.reverted:
                    if running.auto is not None and running.auto.back_off():  # a smaller dt will not repeat it
                        running.notify(None, "Auto dt backs off", f"to {running.auto.fraction:.2g} × the bound",
                                       "yellow")
                    else:
                        running.play(False)
                return
            if s.step_requests:
                s.step_requests -= 1
                if not running.playing:
                    return
            if t1 + 1e-3 * self.clock.step_ms > deadline or self.requests.woken() or self._stop.is_set():
                return

    def _publish(self, s: Session, now: float) -> None:
        running = self.running
        live = {"bounds": running.watch.at(s.sim.scene, max_speed(s.sim)), "auto_dt": running.auto is not None,
                "warning": running.warning}
        self._stream.publish(make_frame(s.sim, s.info.gen, running.serial, running.obstacle_views, self.clock, now, live,
                                        smoke_image=self.display.smoke, splat_budget=int(self.display.splat_budget),
                                        density_slice=self.display.density_slice))
        running.dirty = False

    def auto_quality_turn(self, s: Session, now: float) -> None:
        """The auto quality level's turn, between steps (auto_quality.tick): a rung it applied live
        is shown on the panels; one that needs a restart reloads the scene at that rung."""
        running = self.running
        change = auto_quality.tick(s, now, running.playing)
        if change is None:
            return
        running.log(f"auto quality: {change.message}")
        if change.live:
            running.serial += 1
            if running.auto is not None:  # auto dt starts again from the rung's dt
                running.auto = AutoDt(s.sim.dt)
            for key in change.keys:
                running.panels.show_param(key, s.sim.scene)
            running.check_settings(s.sim.scene)
            return
        info, seed = s.info, s.sim.seed
        running.notify(None, "Auto quality", change.message, "yellow", auto_close=8)
        self.requests.load(f"{info.name} (auto)",
                           lambda: self.make_session(info.source, seed, info.overrides, info.quality, change.index),
                           None, False)

    def run_commands(self) -> None:
        """Apply what was posted: the queued commands in order, then the latest setting per key
        and pose per obstacle."""
        requests, running = self.requests, self.running
        params, poses = requests.take()
        while (command := requests.next_command()) is not None:
            what, fn, args, requester = command
            running.dirty = True
            try:
                fn(*args)
            except Exception:  # a bad request never stops the loop: its sender is told
                requests.failed(requester, what)
        for key, (value, requester) in params.items():
            try:
                running.apply_param(key, value, requester)
            except Exception:
                requests.failed(requester, f"setting {key}")
        for uid, (position, wxyz, requester) in poses.items():
            try:
                running.apply_pose(uid, position, wxyz, requester)
            except Exception:
                requests.failed(requester, f"moving obstacle {uid}")
