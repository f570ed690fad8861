"""What other threads ask the simulation thread (loop.py) to do: `Requests`, thread-safe.

The GUI's threads (and the tests) only post: parameter changes and gizmo poses, coalesced to the
latest value per key; commands (play, step, reset, auto dt, a setting that needs a reset, scale,
remove, add, swap) in a queue, run in order on the simulation thread by `Running`
(request_handlers.py). A scene switch, or a reload at
another quality level, builds the whole new session on a worker thread while the old one runs on,
then posts the swap; an uploaded or shipped mesh is built on the caller's thread, then posted.
"""

from __future__ import annotations

import queue
import threading
import traceback
from collections.abc import Callable
from pathlib import Path

from flowsim_core import MeshError, ParamError, assets_root, load_mesh, load_mesh_bytes, scene_names

from .auto_quality import VIEWER_QUALITY_LEVELS
from .data import Requester
from .obstacle_map import mesh_choices, place_mesh
from .request_handlers import Running, Session, client_of, panel_of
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
LABEL_LENGTH = 60  # characters of an upload's file name kept as its label
MAX_OBSTACLES = 16  # obstacles in a scene at once: each costs every step its distance grid


class Requests:
    """The simulation thread's inbox (loop.py takes from it between steps), posted to from any thread.

    Every value is checked here before it is queued (a refusal is told to its sender at once), and
    again when the simulation thread applies it; a request that fails when applied is reported to
    its sender, and the loop goes on as before. `running` is what the queued commands act on,
    `make_session(name, seed, overrides, quality, rung)` builds a session (on a worker thread)."""

    def __init__(self, running: Running, make_session: Callable[..., Session], *, log: Callable[[str], None], notify):
        self._running = running
        self._make_session = make_session
        self._log = log
        self._notify = notify
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._params: dict[str, tuple] = {}
        self._poses: dict[int, tuple] = {}
        self._reset: tuple | None = None  # (seed, requester) of the reset waiting in the queue
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._adding = threading.Lock()  # one mesh built at a time (its distance grid takes a while)
        self._adds_waiting = 0  # meshes built and queued, not yet in the scene
        self._uid = 0
        self._switching = threading.Lock()
        self._operator_sources: set[str] = set()  # scenes the code loaded (--scene PATH): a browser may reload them

    # -- what the simulation thread takes ----------------------------------------------------------

    def take(self) -> tuple[dict, dict]:
        """The settings and poses posted since the last take (the latest per key), for the
        simulation thread; the queued commands follow by `next_command`."""
        self._wake.clear()
        with self._lock:
            params, self._params = self._params, {}
            poses, self._poses = self._poses, {}
        return params, poses

    def next_command(self) -> tuple | None:
        """(what, fn, args, requester) of the oldest queued command, or None."""
        try:
            return self._commands.get_nowait()
        except queue.Empty:
            return None

    def wait(self, timeout: float) -> None:
        """Sleep until something is posted, or `timeout` seconds."""
        self._wake.wait(timeout)
        self._wake.clear()

    def woken(self) -> bool:
        return self._wake.is_set()

    def wake(self) -> None:
        self._wake.set()

    def pending(self) -> int:
        """The requests waiting for the simulation thread: commands, and settings and poses (the
        latest of each)."""
        with self._lock:
            latest = len(self._params) + len(self._poses)
        return self._commands.qsize() + latest

    def allow_source(self, name: str) -> None:
        """A scene the code loaded (the command line's --scene PATH): a browser may reload it."""
        self._operator_sources.add(str(name))

    def next_uid(self) -> int:
        with self._lock:
            self._uid += 1
            return self._uid

    def failed(self, requester: Requester | None, what: str) -> None:
        """A request that raised when applied: its sender is told (everyone, when no sender is
        known); the loop goes on."""
        self._log(f"request failed: {what}\n" + traceback.format_exc())
        why = traceback.format_exc(limit=0).strip().splitlines()[-1]
        self._notify(client_of(requester), "Request failed", f"{what}: {why}", "red", auto_close=12)

    def post(self, what: str, fn, *args, requester: Requester | None = None) -> bool:
        """Queue `fn(*args)` for the simulation thread (`what` names it if it fails, to
        `requester`): the request methods below post so, their values checked first; code that
        posts its own must check its own. False, its sender told, when MAX_QUEUED are waiting."""
        if self._commands.qsize() >= MAX_QUEUED:
            self._refuse(requester, "Busy", f"{MAX_QUEUED} requests are waiting: try again in a moment")
            return False
        self._commands.put((what, fn, args, requester))
        self._wake.set()
        return True

    def _refuse(self, requester: Requester | None, what: str, why: str) -> None:
        """A request refused: its sender is told (and the log, for a request from the code)."""
        self._log(f"refused: {what}: {why}")
        client = client_of(requester)
        if client is not None:
            self._notify(client, "Refused", f"{what}: {why}", "red", auto_close=10)

    # -- the requests -------------------------------------------------------------------------------

    def param(self, key: str, value, requester: Requester | None = None, reset: bool = False) -> None:
        """Set a parameter live; `reset`: one that takes effect only from a reset (the water's
        method), so the simulation is reset with it. The setting is for the session running now
        (or the one `requester.gen` names): a scene switch or a reload that swaps in another session
        before it is applied refuses it (request_handlers.py), as the value was the old scene's."""
        try:
            if not isinstance(key, str) or len(key) > 100:
                raise ValueError(f"no parameter {brief(key)}")
            value = checked_setting(value)
        except ValueError as exc:
            self._refuse(requester, "Setting", str(exc))
            self._running.show_back(requester, key)
            return
        requester = aimed_at(requester, self._running.info)
        if reset:
            self.post(f"setting {key}", self._running.param_reset, key, value, requester, requester=requester)
            return
        with self._lock:
            self._params[key] = (value, requester)
        self._wake.set()

    def auto_dt(self, on: bool) -> None:
        self.post("auto dt", self._running.auto_dt, bool(on))

    def play(self, playing: bool) -> None:
        self.post("play", self._running.play, bool(playing))

    def step(self) -> None:
        self.post("step", self._running.step)

    def reset(self, seed: int | None = None, requester: Requester | None = None) -> None:
        if seed is not None:
            try:
                seed = checked_seed(seed)
            except ValueError as exc:
                self._refuse(requester, "Reset", str(exc))
                return
        with self._lock:  # resets asked for while one waits are that one (the latest seed)
            waiting, self._reset = self._reset is not None, (seed, requester)
        if not waiting and not self.post("reset", self._waiting_reset, requester=requester):
            with self._lock:
                self._reset = None

    def _waiting_reset(self) -> None:
        with self._lock:
            (seed, _), self._reset = self._reset, None
        self._running.reset(seed)

    def scale(self, uid: int, factor: float, requester: Requester | None = None) -> None:
        try:
            factor = checked_number(factor, *OBSTACLE_SCALE[:2])
        except ValueError as exc:
            self._refuse(requester, "Scale", str(exc))
            return
        self.post("scale", self._running.scale, uid, factor, requester=requester)

    def remove(self, uid: int, requester: Requester | None = None) -> None:
        self.post("remove", self._running.remove, uid, requester=requester)

    def frame(self) -> None:
        """Show again (a display setting changed while paused)."""
        self.post("frame", lambda: None)

    def pose(self, uid: int, position, wxyz, requester: Requester | None = None) -> None:
        info = self._running.info
        try:
            if info is None:
                raise ValueError("no scene runs yet")
            position, wxyz = checked_pose(position, wxyz, info.lower, info.upper)
        except ValueError as exc:
            self._refuse(requester, f"obstacle {brief(uid)}", str(exc))
            return
        with self._lock:
            self._poses[uid] = (position, wxyz, requester)
        self._wake.set()

    def switch(self, name: str, requester: Requester | None = None, wait: bool = False) -> None:
        """Build the new scene's session on a worker thread (the old one keeps running), then swap.
        From a browser (`requester` given) only a shipped scene, or one the operator loaded (the
        command line's --scene PATH), may be named: never a path of the browser's choosing."""
        if requester is None:
            self.allow_source(name)
        elif not (isinstance(name, str) and (name in scene_names() or name in self._operator_sources)):
            self._refuse(requester, "Scene", f"{brief(name)} is not one of the scenes offered")
            return
        self.load(name, lambda: self._make_session(name, None, (), self._running.quality), requester, wait)

    def quality(self, quality: str, requester: Requester | None = None, wait: bool = False) -> None:
        """Reload the running scene at another quality level (its seed and first overrides kept),
        as a scene switch does; `auto` is the viewer's own (auto_quality.py)."""
        try:
            quality = checked_choice(quality, VIEWER_QUALITY_LEVELS)
        except ValueError as exc:
            self._refuse(requester, "Quality", str(exc))
            return
        info, seed = self._running.info, self._running.session.sim.seed
        self.load(f"{info.name} ({quality})", lambda: self._make_session(info.source, seed, info.overrides, quality),
                  requester, wait)

    def load(self, name: str, make: Callable[[], Session], requester: Requester | None, wait: bool) -> None:
        """Build a session by `make()` on a worker thread (or this one, `wait`), then queue its swap;
        one build at a time, the others refused as Busy."""
        client = client_of(requester)

        def build():
            if not self._switching.acquire(blocking=False):
                self._notify(client, "Busy", "another scene is loading", "yellow")
                return
            note = None
            try:
                note = self._notify(client, f"Loading {name}", "building the scene and its obstacles", None,
                                    loading=True, auto_close=None)
                self.post("swap", self._running.swap, make(), requester=requester)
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

    def add_upload(self, name: str, content: bytes, client=None) -> int | None:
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

    def add_asset(self, filename: str, client=None) -> int | None:
        """One of the shipped meshes (mesh_choices), by its file name exactly: never a path."""
        if not (isinstance(filename, str) and filename in mesh_choices()):
            self._refuse(Requester(None, client), "Mesh", f"{brief(filename)} is not one of the shipped meshes")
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
        if len(self._running.obstacle_views) + self._adds_waiting >= MAX_OBSTACLES:
            self._refuse(Requester(None, client), "Mesh", f"the scene has {MAX_OBSTACLES} obstacles, the most it may")
            return False
        if not self._adding.acquire(blocking=False):
            self._refuse(Requester(None, client), "Busy", "another mesh is being added")
            return False
        return True

    def _add_mesh(self, mesh, label: str, client) -> int:
        info = self._running.info
        ob = place_mesh(mesh, label, info)
        uid = self.next_uid()
        with self._lock:
            self._adds_waiting += 1
        if not self.post("add", self._added, info.gen, ob, uid, label, client, requester=Requester(None, client)):
            with self._lock:
                self._adds_waiting -= 1
            return None
        return uid

    def _added(self, gen: int, ob, uid: int, label: str, client) -> None:
        with self._lock:
            self._adds_waiting -= 1
        self._running.add(gen, ob, uid, label, client)


def aimed_at(requester: Requester | None, info) -> Requester:
    """`requester` with the session it is for: its own `gen` if it names one (the panel's scene),
    else that of `info`, the session running when the request was made (None: none runs yet)."""
    if getattr(requester, "gen", None) is not None:
        return requester
    return Requester(panel_of(requester), client_of(requester), None if info is None else info.gen)


def upload_label(name) -> str:
    """An uploaded file's label: its base name, printable, at most LABEL_LENGTH characters (the
    suffix kept, it names the format). Never a path: uploads are held in memory."""
    text = Path(str(name) if isinstance(name, str) else "upload").name
    text = "".join(ch for ch in text if ch.isprintable()).strip() or "upload"
    if len(text) > LABEL_LENGTH:
        suffix = Path(text).suffix[:8]
        text = text[: LABEL_LENGTH - len(suffix) - 1] + "…" + suffix
    return text
