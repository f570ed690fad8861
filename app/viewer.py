"""The browser viewer (viser): one simulation, streamed live to any number of browsers.

Threads, after viser's boids example (build once; callbacks change a parameter or raise a flag; the
loop steps, then pushes every changed handle inside `server.atomic()`):

  * the simulation thread owns the Simulation and its Guard. It runs the commands the GUI posted
    (parameter changes, coalesced to the latest value per key; flags; obstacle edits; a whole new
    session on a scene switch, built elsewhere and swapped in at once), then steps as many times
    as fit before the next frame is due (numba's kernels release the GIL), and at most FPS times a
    second copies what is shown into a Frame.
  * the stream thread turns the latest Frame into scene-node updates (point clouds, the trail and
    smoke images, the eddy circles, obstacle poses) and the live panel; it never touches the
    simulation, so a slow browser or a slow encode never slows the steps, and a slow step never
    blocks the GUI.
  * viser's own threads run the GUI callbacks and send to the browsers; a client that falls behind
    gets only the latest state of each node (viser drops superseded updates).

Classroom: with a presenter token, the control panel is built per client, only for a client that
opened the presenter's link (`presenter_url`, which carries the token) or entered the token; every
other browser watches (live panel, charts, its own camera).
"""

from __future__ import annotations

import hmac
import math
import queue
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote, unquote

import numpy as np
import trimesh
import viser
import viser.transforms as vtf

from flowsim_core.guard import Guard, characteristic_speed, lookup_param
from flowsim_core.obstacles import MeshError, Obstacle, load_mesh, load_mesh_bytes
from flowsim_core.params import ParamError
from flowsim_core.scenes import assets_root, load_scene, scene_names
from flowsim_core.simulation import Simulation

from . import viewer_display as vd
from .viewer_controls import MESH_SUFFIXES, Controls

FPS = 30.0  # frames streamed per second, at most
PRESENTER_PATH = "/presenter/"  # a websocket asking for this path + the token gets the controls
PANEL_EVERY = 0.25  # s between refreshes of the live panel
MEASURE_EVERY = 0.5  # s between samples of the charts' measures
HISTORY = 600  # chart samples kept (5 minutes at MEASURE_EVERY)
TRAIL_EVERY = 3  # 2D: one particle in this many (by id) draws its trajectory
OBSTACLE_FIT = 0.25  # an added mesh is scaled to this fraction of the domain's smallest extent
PREFERRED_DEFAULT = ("stream-3d", "channel-circle")


def default_scene() -> str:
    names = scene_names()
    for name in PREFERRED_DEFAULT:
        if name in names:
            return name
    return names[0]


# ------------------------------------------------------------------------------------------------
# data passed between threads (immutable, or copies)


@dataclass(frozen=True)
class SceneInfo:
    """What the GUI and the display need to know about a session's scene."""

    gen: int  # counts sessions: a frame of an older session is not shown
    name: str
    source: str  # what load_scene was given: a scene name or a path to a .toml
    scene: object  # the Scene as loaded (slider ranges come from it)
    seed: int
    dimension: int
    models: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    open_faces: tuple[str, ...]
    spacing: float
    speed_scale: float  # m/s at the top of the speed colour map
    view: vd.View
    has_eddies: bool
    fire_bands: tuple[float, float]  # pressure from which fire is yellow, white

    @property
    def min_extent(self) -> float:
        return float(min(h - lo for lo, h in zip(self.lower, self.upper)))


@dataclass(frozen=True)
class ObstacleView:
    uid: int
    label: str
    mesh: object  # trimesh.Trimesh, local frame (never mutated)
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    scale: float


@dataclass
class Frame:
    """A copy of what is shown at one moment."""

    gen: int
    serial: int  # counts resets and rollbacks: trails restart when it changes
    step: int
    time: float
    water_pos: np.ndarray | None = None  # (N, D) float32
    water_speed: np.ndarray | None = None  # (N,) float32
    water_ids: np.ndarray | None = None  # (N,) int64, 2D only (trails)
    eddies: tuple | None = None  # (centres, radius, omega, fixed)
    smoke_image: np.ndarray | None = None  # (ny, nx, 3) uint8, row 0 at the top
    fire_pos: np.ndarray | None = None
    fire_colours: np.ndarray | None = None
    obstacles: tuple = ()
    stats: dict = field(default_factory=dict)
    measures: dict | None = None


@dataclass
class DisplaySettings:
    particles: bool = True
    trails: bool = True
    trail_length: float = 30.0  # frames
    point_scale: float = 1.0  # x the particle spacing
    eddies: bool = True
    smoke: bool = True
    fire: bool = True
    obstacles: bool = True
    gizmos: bool = True  # the obstacles' transform controls
    walls: bool = True


class _Session:
    """A scene's simulation, owned by the simulation thread."""

    def __init__(self, info: SceneInfo, sim: Simulation):
        self.info = info
        self.sim = sim
        self.guard = Guard(sim)
        self.step_requests = 0


# ------------------------------------------------------------------------------------------------


class Viewer:
    """`Viewer(scene).start()` serves the scene; `stop()` ends it. Thread-safe `request_*` methods
    are what the GUI (and the tests) use to change things."""

    def __init__(self, scene: str | None = None, *, host: str = "127.0.0.1", port: int = 8080,
                 presenter_token: str | None = None, seed: int | None = None, fps: float = FPS,
                 out_dir: str | Path = ".", log=None, sim_threads: int | None = None, playing: bool = True,
                 overrides: tuple[str, ...] = ()):
        self.scene_names = scene_names()
        self._initial = scene or default_scene()
        self._overrides = tuple(overrides)  # `key=value` for the first scene only
        load_scene(self._initial, self._overrides)  # an unknown or broken scene fails here, before anything starts
        self._initial_seed = seed
        self.host, self.port = host, port
        self.presenter_token = presenter_token or None
        self.frame_interval = 1.0 / float(fps)
        self.out_dir = Path(out_dir)
        self.log = log or (lambda msg: print(f"flowsim-viewer: {msg}", file=sys.stderr, flush=True))
        self.display = DisplaySettings()
        self.playing = bool(playing)
        self.sim_threads = sim_threads  # numba threads for the steps (None: all cores)
        self.server: viser.ViserServer | None = None
        self.info: SceneInfo | None = None
        self.controls: list[Controls] = []
        self._gui_lock = threading.RLock()
        self._session: _Session | None = None
        self._gen = 0
        self._uid = 0
        self._serial = 0
        self._obstacle_views: tuple[ObstacleView, ...] = ()
        self._base_scale: dict[int, float] = {}
        # simulation thread inputs
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._params: dict[str, tuple] = {}
        self._poses: dict[int, tuple] = {}
        self._input_lock = threading.Lock()
        self._wake = threading.Event()
        self._dirty = True
        self._switching = threading.Lock()
        # stream thread inputs
        self._frame: Frame | None = None
        self._frame_ready = threading.Event()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._fatal: BaseException | None = None
        self._threads: list[threading.Thread] = []
        # statistics
        self._step_ms = 0.0
        self._steps_rate = 0.0
        self._rate_mark = (time.perf_counter(), 0)
        self._last_measure = 0.0
        self.frames_shown = 0
        self.first_frame_at: float | None = None
        self._stream_times: list[float] = []
        # recording
        self._record_lock = threading.Lock()
        self._serializer = None
        self._record_last = 0.0
        self.started_at = 0.0

    # -- life cycle -------------------------------------------------------------------------------

    def start(self) -> "Viewer":
        self.started_at = time.perf_counter()
        self.server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
        self.port = self.server.get_port()
        self.server.gui.configure_theme(control_width="medium", show_share_button=False,
                                        titlebar_content=None)
        self._display = _Display(self)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        for target, name in ((self._sim_main, "flowsim-sim"), (self._stream_main, "flowsim-stream")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    @property
    def url(self) -> str:
        return f"http://{self._url_host}:{self.port}/"

    @property
    def presenter_url(self) -> str | None:
        """The page with the token in it: viser's client drops a page's own query, but follows
        `?websocket=` to the server it names, and the server sees that websocket's path."""
        if self.presenter_token is None:
            return None
        ws = f"ws://{self._url_host}:{self.port}{PRESENTER_PATH}{quote(self.presenter_token, safe='')}"
        return f"{self.url}?websocket={quote(ws, safe=':/')}"

    @property
    def _url_host(self) -> str:
        return "localhost" if self.host in ("0.0.0.0", "::") else self.host

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Block until the first frame was shown (or raise what stopped the simulation)."""
        if not self._ready.wait(timeout):
            raise TimeoutError(f"no frame within {timeout} s")
        if self._fatal is not None:
            raise self._fatal

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._frame_ready.set()
        for t in self._threads:
            t.join(timeout=5.0)
        if self.server is not None:
            self.server.stop()

    # -- what the GUI (and tests) call: thread-safe, they only post ---------------------------------

    @property
    def sim(self) -> Simulation:
        return self._session.sim

    @property
    def scene(self):
        return self._session.sim.scene

    @property
    def recording(self) -> bool:
        return self._serializer is not None

    def obstacle_list(self) -> tuple[ObstacleView, ...]:
        return self._obstacle_views

    def mesh_choices(self) -> list[str]:
        folder = assets_root() / "meshes"
        return sorted(p.name for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)

    def _post(self, fn, *args) -> None:
        self._commands.put((fn, args))
        self._wake.set()

    def request_param(self, key: str, value, origin: Controls | None = None) -> None:
        with self._input_lock:
            self._params[key] = (value, origin)
        self._wake.set()

    def request_play(self, playing: bool) -> None:
        self._post(self._do_play, bool(playing))

    def request_step(self) -> None:
        self._post(self._do_step)

    def request_reset(self, seed: int | None = None) -> None:
        self._post(self._do_reset, seed)

    def request_pose(self, uid: int, position, wxyz, origin: Controls | None = None) -> None:
        with self._input_lock:
            self._poses[uid] = (np.asarray(position, float), np.asarray(wxyz, float), origin)
        self._wake.set()

    def request_scale(self, uid: int, factor: float, origin: Controls | None = None) -> None:
        self._post(self._do_scale, uid, float(factor))

    def request_remove(self, uid: int) -> None:
        self._post(self._do_remove, uid)

    def request_frame(self) -> None:
        """Show again (a display setting changed while paused)."""
        self._post(lambda: None)

    def set_display(self, attr: str, value) -> None:
        setattr(self.display, attr, value)
        if attr == "gizmos":
            with self._gui_lock:
                for c in self.controls:
                    c.show_gizmos(bool(value))
        self.request_frame()

    def request_switch(self, name: str, origin: Controls | None = None, wait: bool = False) -> None:
        """Build the new scene's session on a worker thread (the old one keeps running), then swap."""
        def build():
            if not self._switching.acquire(blocking=False):
                self._notify(origin.client if origin else None, "Busy", "another scene is loading", "yellow")
                return
            note = None
            try:
                client = origin.client if origin else None
                note = self._notify(client, f"Loading {name}", "building the scene and its obstacles", None,
                                    loading=True, auto_close=None)
                session = self._make_session(name, None)
                self._post(self._do_swap, session)
            except (ParamError, MeshError, ValueError) as exc:
                self._notify(origin.client if origin else None, "Scene not loaded", str(exc), "red")
            finally:
                self._switching.release()
                if note is not None:
                    for handle in note:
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
            self.log(f"mesh rejected: {exc}")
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
        m = mesh.copy()
        lo, hi = m.bounds
        extent = hi - lo
        size = float(extent[:2].max() if info.dimension == 2 else extent.max())
        if not size > 0:
            raise MeshError(f"{label}: the mesh is flat (no extent in the plane)")
        m.apply_translation(-(lo + hi) / 2)
        m.apply_scale(OBSTACLE_FIT * info.min_extent / size)
        centre = (np.asarray(info.lower) + np.asarray(info.upper)) / 2
        if info.dimension == 3:
            up_axis = "xyz".index(info.view.up[1])
            sign = 1.0 if info.view.up[0] == "+" else -1.0
            floor = info.lower[up_axis] if sign > 0 else info.upper[up_axis]
            centre[up_axis] = floor + sign * (m.bounds[1][up_axis] - m.bounds[0][up_axis]) / 2
        ob = Obstacle.from_mesh(m, info.dimension, info.spacing, translate=tuple(centre), name=label)
        uid = self._next_uid()
        self._post(self._do_add, info.gen, ob, uid, label, client)
        return uid

    def _next_uid(self) -> int:
        with self._input_lock:
            self._uid += 1
            return self._uid

    # -- classroom ---------------------------------------------------------------------------------

    def _on_connect(self, client) -> None:
        if self.presenter_token is None:
            return
        gui = client.gui
        folder = gui.add_folder("Presenter", order=0)
        with folder:
            gui.add_markdown("Watching. The presenter's link carries the token, or enter it here.")
            text = gui.add_text("Presenter token", "")
            button = gui.add_button("Unlock controls")

        def unlock(_event=None, quiet=False, token=None):
            given = str(text.value) if token is None else token
            if not hmac.compare_digest(given.encode(), self.presenter_token.encode()):
                if not quiet:
                    self._notify(client, "Wrong token", "the controls stay locked", "red")
                return
            try:
                folder.remove()
            except Exception:
                return  # unlocked already
            controls = Controls(self, client.gui, client.scene, client)
            with self._gui_lock:
                self.controls.append(controls)
                if self.info is not None:
                    controls.build(self.info)
            self._notify(client, "Presenter", "controls unlocked for this browser", "green", auto_close=4)

        text.on_update(lambda e: e.client is not None and unlock(quiet=True))
        button.on_click(unlock)
        path = _websocket_path(self.server, client)
        if path is not None and path.startswith(PRESENTER_PATH):
            unlock(token=unquote(path[len(PRESENTER_PATH):]))  # opened the presenter's link

    def _on_disconnect(self, client) -> None:
        with self._gui_lock:
            self.controls = [c for c in self.controls if c.client is None or c.client.client_id != client.client_id]

    def _notify(self, client, title: str, body: str, color, *, loading=False, auto_close=8):
        """A notification to one client, or to all when client is None; returns the handles."""
        if self.server is None:
            return []
        clients = [client] if client is not None else list(self.server.get_clients().values())
        out = []
        for c in clients:
            try:
                out.append(c.add_notification(title, body, loading=loading, with_close_button=not loading,
                                              auto_close_seconds=auto_close, color=color))
            except Exception:
                pass
        return out

    # -- capture -----------------------------------------------------------------------------------

    def toggle_record(self, client=None) -> Path | None:
        """Start recording what is shown, or stop and write it to a .viser file (viser replays it)."""
        path = None
        with self._record_lock:
            if self._serializer is None:
                self._serializer = self.server.get_scene_serializer()
                self._record_last = time.perf_counter()
                self._notify(None, "Recording", "the scene is being recorded", "blue", auto_close=4)
            else:
                serializer, self._serializer = self._serializer, None
                data = serializer.serialize()
                self.out_dir.mkdir(parents=True, exist_ok=True)
                path = self.out_dir / f"{self.info.name}-{time.strftime('%Y%m%d-%H%M%S')}.viser"
                path.write_bytes(data)
                page = recording_html(data)
                if page is not None:  # the same recording in one file that any browser replays offline
                    path.with_suffix(".html").write_text(page)
                self._notify(client, "Recording saved", f"{path} ({len(data) / 1e6:.1f} MB)", "green", auto_close=15)
                self.log(f"recording saved: {path}")
        with self._gui_lock:
            for c in self.controls:
                c.show_recording(self._serializer is not None)
        return path

    def snapshot(self, client=None) -> Path | None:
        """Save what `client` (default: any connected one) shows as a PNG."""
        import imageio.v3 as iio

        if client is None:
            clients = list(self.server.get_clients().values())
            if not clients:
                return None
            client = clients[0]
        try:
            cam = client.camera
            width, height = int(cam.image_width), int(cam.image_height)
            image = client.get_render(height=height, width=width, transport_format="png", timeout=20.0)
        except Exception as exc:
            self._notify(client, "Snapshot failed", str(exc), "red")
            return None
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"{self.info.name}-{time.strftime('%Y%m%d-%H%M%S')}.png"
        iio.imwrite(path, on_white(image))
        self._notify(client, "Snapshot saved", str(path), "green", auto_close=8)
        return path

    # -- the simulation thread ------------------------------------------------------------------------

    def _make_session(self, name: str, seed: int | None, overrides: tuple[str, ...] = ()) -> _Session:
        scene = load_scene(name, overrides)
        sim = Simulation(scene, seed=seed)
        with self._input_lock:
            self._gen += 1
            gen = self._gen
        up = vd.scene_view(scene.dimension, scene.domain.lower, scene.domain.upper,
                           None if scene.water is None else scene.water.gravity)
        fire = scene.models_params.get("fire")
        info = SceneInfo(
            gen=gen, name=scene.name, source=str(name), scene=scene, seed=sim.seed, dimension=scene.dimension,
            models=tuple(scene.models), lower=tuple(scene.domain.lower), upper=tuple(scene.domain.upper),
            open_faces=tuple(scene.domain.open), spacing=_spacing(scene),
            speed_scale=vd.SPEED_SCALE * characteristic_speed(scene), view=up,
            has_eddies=getattr(sim, "eddies", None) is not None,
            fire_bands=(float(getattr(fire, "yellow_above", 4.0)), float(getattr(fire, "white_above", 10.0))),
        )
        session = _Session(info, sim)
        for ob in sim.obstacles:
            ob.viewer_uid = self._next_uid()
            ob.viewer_label = Path(getattr(ob, "mesh_path", "mesh")).name
            self._base_scale[ob.viewer_uid] = ob.scale
        return session

    def _sim_main(self) -> None:
        if self.sim_threads:
            import numba

            # numba's thread count is per calling thread: this limits only the simulation's kernels
            numba.set_num_threads(max(1, min(int(self.sim_threads), numba.config.NUMBA_NUM_THREADS)))
        try:
            self._do_swap(self._make_session(self._initial, self._initial_seed, self._overrides))
        except BaseException as exc:  # noqa: BLE001 - reported by wait_ready
            self._fatal = exc
            self._ready.set()
            return
        next_frame = 0.0
        while not self._stop.is_set():
            try:
                self._run_commands()
                s = self._session
                if self.playing or s.step_requests:
                    self._run_steps(s, next_frame)
                now = time.perf_counter()
                # a frame is due when the next step would end nearer the frame's time than this one:
                # with steps of 30 ms and frames every 33 ms, every step is shown, not every other
                if self._dirty and now + 0.5e-3 * self._step_ms >= next_frame:
                    self._publish(s, now)
                    # a frame late by a slow step is made up at the next step; more than one
                    # frame's worth of lateness is let go
                    next_frame = max(next_frame + self.frame_interval, now - self.frame_interval)
                elif not (self.playing or s.step_requests):
                    self._wake.wait(max(0.0, next_frame - now) if self._dirty else 0.2)
                    self._wake.clear()
            except Exception:  # keep serving: say what went wrong
                self.log("simulation thread error:\n" + traceback.format_exc())
                self.playing = False
                time.sleep(0.2)

    def _run_steps(self, s: _Session, deadline: float) -> None:
        """Step (at least once) until the next step would end past the next frame's time
        `deadline`, or until something needs doing."""
        while True:
            t0 = time.perf_counter()
            event = s.guard.step()
            t1 = time.perf_counter()
            self._step_ms = 1e3 * (t1 - t0) if self._step_ms == 0 else 0.9 * self._step_ms + 100 * (t1 - t0)
            self._dirty = True
            if event is not None:
                self._serial += 1
                self.log(event.message)
                self._notify(None, "Step rolled back", event.message, "yellow", auto_close=12)
                if event.cause is not None:
                    self._sync_param(event.cause.key, None)
                if not event.reverted:
                    self._do_play(False)
                return
            if s.step_requests:
                s.step_requests -= 1
                if not self.playing:
                    return
            if t1 + 1e-3 * self._step_ms > deadline or self._wake.is_set() or self._stop.is_set():
                return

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

    def _apply_param(self, key: str, value, origin) -> None:
        guard = self._session.guard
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
                origin.show_param(key, self.scene)
            return
        self._dirty = True
        self._sync_param(key, origin)

    def _sync_param(self, key: str, origin) -> None:
        scene = self.scene
        with self._gui_lock:
            for c in self.controls:
                if c is not origin:
                    c.show_param(key, scene)

    def _apply_pose(self, uid: int, position, wxyz, origin) -> None:
        ob = self._find(uid)
        if ob is None:
            return
        R = vtf.SO3(wxyz / np.linalg.norm(wxyz)).as_matrix()
        if ob.dimension == 2:
            angle = math.degrees(math.atan2(R[1, 0], R[0, 0]))
            ob.set_pose(translate=(float(position[0]), float(position[1])), rotate_deg=angle)
        else:
            ob.set_pose(translate=tuple(float(p) for p in position), rotate_deg=vd.rotation_to_euler_xyz(R))
        self._dirty = True
        self._refresh_obstacles()
        view = next((o for o in self._obstacle_views if o.uid == uid), None)
        with self._gui_lock:
            for c in self.controls:
                if c is not origin and view is not None:
                    c.move_gizmo(uid, view.position, view.wxyz)

    def _find(self, uid: int):
        for ob in self._session.sim.obstacles:
            if getattr(ob, "viewer_uid", None) == uid:
                return ob
        return None

    def _do_play(self, playing: bool) -> None:
        self.playing = playing
        with self._gui_lock:
            for c in self.controls:
                c.show_playing(playing)

    def _do_step(self) -> None:
        self._session.step_requests += 1

    def _do_reset(self, seed: int | None) -> None:
        s = self._session
        if seed is not None:
            s.sim.seed = int(seed)
        s.guard.reset()
        self._serial += 1

    def _do_scale(self, uid: int, factor: float) -> None:
        ob = self._find(uid)
        if ob is not None:
            ob.set_pose(scale=self._base_scale.get(uid, 1.0) * factor)
            self._refresh_obstacles()

    def _do_remove(self, uid: int) -> None:
        obs = self._session.sim.obstacles
        for k, ob in enumerate(obs):
            if getattr(ob, "viewer_uid", None) == uid:
                obs.remove(k)
                break
        self._refresh_obstacles(gizmos=True)

    def _do_add(self, gen: int, ob: Obstacle, uid: int, label: str, client) -> None:
        if gen != self._session.info.gen:
            return  # the scene was switched meanwhile
        ob.viewer_uid, ob.viewer_label = uid, label
        self._base_scale[uid] = ob.scale
        self._session.sim.obstacles.add(ob)
        self._refresh_obstacles(gizmos=True)
        self._notify(client, "Obstacle added", f"{label}: drag its gizmo to move it", "green", auto_close=5)

    def _do_swap(self, session: _Session) -> None:
        """Swap in a whole new session at once; the panels are rebuilt for its scene."""
        self._session = session
        self.info = session.info
        self._serial += 1
        self._dirty = True
        self._refresh_obstacles()
        with self._gui_lock:
            if self.presenter_token is None and not self.controls:
                self.controls.append(Controls(self, self.server.gui, self.server.scene, None))
            for c in self.controls:
                c.build(session.info)

    def _refresh_obstacles(self, gizmos: bool = False) -> None:
        views = []
        for ob in self._session.sim.obstacles:
            m = ob.matrix
            s = float(ob.scale)
            wxyz = vtf.SO3.from_matrix(m[:3, :3] / s).wxyz
            views.append(ObstacleView(ob.viewer_uid, ob.viewer_label, ob.mesh, tuple(m[:3, 3]), tuple(wxyz), s))
        self._obstacle_views = tuple(views)
        if gizmos:
            with self._gui_lock:
                for c in self.controls:
                    c.sync_gizmos(self._obstacle_views)

    def _publish(self, s: _Session, now: float) -> None:
        sim = s.sim
        f = Frame(gen=s.info.gen, serial=self._serial, step=sim.step_count, time=sim.time,
                  obstacles=self._obstacle_views)
        water = sim.water
        if water is not None and water.count:
            f.water_pos = water.positions.astype(np.float32)
            f.water_speed = vd.speeds(water.velocities)
            if s.info.dimension == 2:
                f.water_ids = water.ids.copy()
        eddies = getattr(sim, "eddies", None)
        if eddies is not None:
            f.eddies = (np.array(eddies.centres), np.array(eddies.radius), np.array(eddies.omega),
                        np.array(eddies.fixed, dtype=bool), np.array(getattr(eddies, "strength", np.ones(len(eddies.radius)))))
        if getattr(sim, "smoke", None) is not None and hasattr(sim, "density_image"):
            image = sim.density_image()
            rgb = image[1] if isinstance(image, tuple) else image  # (density, rgb)
            f.smoke_image = np.ascontiguousarray(rgb, dtype=np.uint8)
        fire = getattr(sim, "fire", None)
        if fire is not None and len(fire.positions):
            f.fire_pos = np.asarray(fire.positions, dtype=np.float32)
            if hasattr(sim, "fire_colours"):
                colours = sim.fire_colours()
            else:
                colours = vd.fire_colours(fire.pressure, *s.info.fire_bands)
            f.fire_colours = np.asarray(colours, dtype=np.uint8).copy()
        # statistics
        t0, n0 = self._rate_mark
        if now - t0 >= 0.5:
            self._steps_rate = (sim.step_count - n0) / (now - t0) if sim.step_count >= n0 else 0.0
            self._rate_mark = (now, sim.step_count)
        f.stats = {
            "step": sim.step_count, "time": sim.time, "step_ms": self._step_ms, "steps_per_s": self._steps_rate,
            "water": 0 if water is None else water.count,
        }
        if eddies is not None:
            f.stats["eddies"] = int(len(eddies.radius))
            f.stats["fixed"] = int(np.count_nonzero(eddies.fixed))
        smoke = getattr(sim, "smoke", None)
        if smoke is not None:
            f.stats["smoke"] = int(len(smoke.positions))
        if fire is not None:
            f.stats["fire"] = int(len(fire.positions))
        if now - self._last_measure >= MEASURE_EVERY:
            self._last_measure = now
            f.measures = self._measures(sim)
        self._frame = f
        self._frame_ready.set()
        self._dirty = False

    def _measures(self, sim) -> dict:
        m = {"t": float(sim.time)}
        water = sim.water
        if water is not None:
            m["ke"] = vd.kinetic_energy(water.velocities)
            m["penetration_mm"] = 1e3 * sim.obstacles.deepest_penetration(water.positions) if len(sim.obstacles) else 0.0
        smoke = getattr(sim, "smoke", None)
        if smoke is not None:
            ledger = getattr(smoke, "ledger", None)
            if ledger is not None:
                for name in ("emitted", "present", "dissipated", "removed", "left_domain"):
                    value = getattr(ledger, name, None)
                    if isinstance(value, (int, float)):
                        m[f"ledger_{name}"] = float(value)
            m["spread"] = vd.density_spread(np.asarray(smoke.positions), np.asarray(smoke.density))
        eddies = getattr(sim, "eddies", None)
        if eddies is not None:
            m["eddies"] = float(len(eddies.radius))
        fire = getattr(sim, "fire", None)
        if fire is not None:
            m["fire"] = float(len(fire.positions))
        return m

    # -- the stream thread ----------------------------------------------------------------------------

    def _stream_main(self) -> None:
        last_panel = 0.0
        while not self._stop.is_set():
            got = self._frame_ready.wait(PANEL_EVERY)
            if self._stop.is_set():
                break
            try:
                if got:
                    self._frame_ready.clear()
                    frame = self._frame
                    if frame is not None:
                        self._show(frame)
                now = time.perf_counter()
                if now - last_panel >= PANEL_EVERY and self._frame is not None:
                    last_panel = now
                    self._display.panel(self._frame.stats, self.stream_rate())
            except Exception:
                self.log("stream thread error:\n" + traceback.format_exc())
                time.sleep(0.2)

    def _show(self, frame: Frame) -> None:
        info = self.info
        if info is None or frame.gen != info.gen:
            return
        now = time.perf_counter()
        with self._record_lock:
            if self._serializer is not None:
                self._serializer.insert_sleep(max(0.0, now - self._record_last))
                self._record_last = now
        self._display.show(frame, info)
        self.frames_shown += 1
        self._stream_times.append(now)
        if len(self._stream_times) > 120:
            del self._stream_times[:60]
        if self.first_frame_at is None:
            self.first_frame_at = now
            self._ready.set()

    def stream_rate(self) -> float:
        """Frames shown per second over the last second."""
        now = time.perf_counter()
        recent = [t for t in self._stream_times if now - t <= 1.0]
        return float(len(recent))


def _websocket_path(server, client) -> str | None:
    """The path the client's websocket asked for (None if unknown). Viser has no public handle on
    a connection's request, so this reads its server's live connections; should that change, the
    token field still unlocks the controls (and the browser test of the link fails)."""
    try:
        return str(server._websock_server._live_connections[client.client_id].request.path)
    except (AttributeError, KeyError, TypeError):
        return None


def recording_html(data: bytes) -> str | None:
    """A standalone page replaying a .viser recording: viser's client with the recording embedded,
    as viser's own `StateSerializer.as_html` builds it (which cannot follow a `serialize()`)."""
    import base64

    client = Path(viser.__file__).parent / "client" / "build" / "index.html"
    try:
        html = client.read_text()
        head = html.index("</head>")
    except (OSError, ValueError):
        return None
    inject = (f'<script>window.__VISER_EMBED_DATA__="{base64.b64encode(data).decode("ascii")}";'
              "window.__VISER_EMBED_CONFIG__={darkMode:false};</script>")
    return html[:head] + inject + html[head:]


def on_white(image: np.ndarray) -> np.ndarray:
    """A render (H, W, 4) with a transparent background, over white as the browser shows it."""
    if image.ndim != 3 or image.shape[2] != 4:
        return image
    alpha = image[..., 3:4].astype(np.float32) / 255.0
    return (image[..., :3] * alpha + 255.0 * (1.0 - alpha)).astype(np.uint8)


def _spacing(scene) -> float:
    """The particle spacing h that sizes obstacle grids (Simulation's own rule)."""
    if scene.water is not None:
        return float(scene.water.spacing)
    try:
        from flowsim_core.simulation import _smallest_length

        return float(_smallest_length(scene))
    except ImportError:
        return float(min(h - lo for lo, h in zip(scene.domain.lower, scene.domain.upper))) / 200.0


# ------------------------------------------------------------------------------------------------
# the scene nodes and the live panel (stream thread only)


class _Display:
    def __init__(self, viewer: Viewer):
        self.viewer = viewer
        self.server = viewer.server
        self.gen = None
        self.nodes: dict[str, object] = {}
        self.meshes: dict[int, tuple] = {}
        self.canvas: vd.TrailCanvas | None = None
        self.trail_state = None
        self.history: dict[str, list[float]] = {}
        self.charts: list[tuple] = []
        gui = self.server.gui
        self.live = gui.add_folder("Live", order=10)
        with self.live:
            self.stats = gui.add_markdown("starting...")
        self.chart_folder = None

    # scene (re)build

    def build(self, info: SceneInfo) -> None:
        scene = self.server.scene
        for handle in self.nodes.values():
            handle.remove()
        for handle, _ in self.meshes.values():
            handle.remove()
        self.nodes, self.meshes = {}, {}
        self.gen = info.gen
        view = info.view
        scene.set_up_direction(view.up)
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = view.position, view.look_at, view.up_vector
        cam.fov = view.fov
        for client in self.server.get_clients().values():
            try:
                client.camera.up_direction = view.up_vector
                client.camera.position = view.position
                client.camera.look_at = view.look_at
                client.camera.fov = view.fov
            except Exception:
                pass  # a client that has not reported its camera yet gets the initial one
        walls = self._wall_segments(info)
        if len(walls):
            width = 0.004 * info.min_extent if info.dimension == 3 else 0.01 * info.min_extent
            self.nodes["walls"] = scene.add_line_segments("/walls", walls, vd.WALL_COLOUR, thickness=width)
        if info.dimension == 2:
            self.canvas = vd.TrailCanvas(info.lower, info.upper)
            self.trail_state = None
        else:
            self.canvas = None
        self._build_charts(info)

    def _wall_segments(self, info: SceneInfo) -> np.ndarray:
        segs = vd.box_segments(info.lower, info.upper)
        if info.dimension == 3:
            return segs
        lo, hi = info.lower, info.upper
        faces = {"y-": ((lo[0], lo[1]), (hi[0], lo[1])), "x+": ((hi[0], lo[1]), (hi[0], hi[1])),
                 "y+": ((hi[0], hi[1]), (lo[0], hi[1])), "x-": ((lo[0], hi[1]), (lo[0], lo[1]))}
        out = [[(a[0], a[1], 0.0), (b[0], b[1], 0.0)] for face, (a, b) in faces.items() if face not in info.open_faces]
        return np.array(out, np.float32).reshape(-1, 2, 3)

    def _build_charts(self, info: SceneInfo) -> None:
        gui = self.server.gui
        if self.chart_folder is not None:
            self.chart_folder.remove()
        self.history = {}
        self.charts = []
        specs = []
        if "water" in info.models:
            specs.append(("Kinetic energy (J/kg)", [("ke", "½|v|² mean", "#1f77b4")]))
            specs.append(("Deepest penetration (mm)", [("penetration_mm", "depth", "#d62728")]))
        if "smoke" in info.models:
            colours = ("#333333", "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd")
            names = ("emitted", "present", "dissipated", "removed", "left_domain")
            specs.append(("Smoke ledger (smoke)", [(f"ledger_{n}", n, c) for n, c in zip(names, colours)]))
            specs.append(("Density spread (m)", [("spread", "RMS radius", "#8c564b")]))
        if info.has_eddies:
            specs.append(("Eddies", [("eddies", "eddies", "#17becf")]))
        if "fire" in info.models:
            specs.append(("Fire particles", [("fire", "particles", "#ff7f0e")]))
        self.chart_folder = gui.add_folder("Charts", order=11, expand_by_default=True)
        with self.chart_folder:
            for title, series in specs:
                data = tuple(np.zeros(1) for _ in range(len(series) + 1))
                handle = gui.add_uplot(
                    data=data,
                    series=({"label": "t (s)"},) + tuple({"label": lab, "stroke": col, "width": 2} for _, lab, col in series),
                    title=title, scales={"x": {"time": False, "auto": True}, "y": {"auto": True}},
                    legend={"show": len(series) > 1}, aspect=2.0,
                )
                self.charts.append((handle, [k for k, _, _ in series]))

    # per frame

    def show(self, frame: Frame, info: SceneInfo) -> None:
        if frame.gen != self.gen:
            self.build(info)
        d = self.viewer.display
        scene = self.server.scene
        with self.server.atomic():
            self._water(frame, info, d, scene)
            self._eddies(frame, d, scene)
            self._smoke(frame, info, d, scene)
            self._fire(frame, info, d, scene)
            self._obstacles(frame, info, d, scene)
            if "walls" in self.nodes:
                self.nodes["walls"].visible = d.walls
        # send the frame now rather than at viser's next 1/60 s window, where a late frame and the
        # next one would share a window and the older be superseded, unseen
        self.server.flush()
        if frame.measures is not None:
            self._record_measures(frame.measures)

    def _water(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        if frame.water_pos is None:
            for key in ("water", "trails"):
                if key in self.nodes:
                    self.nodes[key].visible = False
            return
        n, dim = frame.water_pos.shape
        colours = vd.speed_colours(frame.water_speed, info.speed_scale)
        pts = np.zeros((n, 3), np.float32)
        pts[:, :dim] = frame.water_pos
        size = d.point_scale * info.spacing * (0.35 if dim == 2 else 0.9)
        if dim == 2:
            pts[:, 2] = 0.002 * info.min_extent  # above the trails
        else:
            pts = vd.to_float16(pts)  # the cloud's precision, converted here without the GIL
        node = self.nodes.get("water")
        if node is None:
            self.nodes["water"] = scene.add_point_cloud(
                "/flow/water", pts, colours, point_size=size, point_shape="circle",
                precision="float32" if dim == 2 else "float16", point_shading="flat" if dim == 2 else "gradient")
        else:
            node.points = pts
            node.colors = colours
            node.point_size = size
            node.visible = d.particles
        if dim == 2 and self.canvas is not None:
            self._trails(frame, info, d, scene, colours)

    def _trails(self, frame, info, d, scene, colours) -> None:
        state = (frame.serial, frame.step)
        node = self.nodes.get("trails")
        if not d.trails:
            if node is not None:
                node.visible = False
            self.canvas.clear()
            self.trail_state = None
            return
        if self.trail_state is not None and state[0] != self.trail_state[0]:
            self.canvas.clear()  # a reset or a rollback: start over
        if state != self.trail_state:
            # every TRAIL_EVERY-th particle (by id) draws its trajectory: all of them would fill
            # the channel solid, as the particles do
            some = frame.water_ids % TRAIL_EVERY == 0
            trail_colours = (colours[some].astype(np.float32) * 0.75).astype(np.uint8)  # darker than the points
            self.canvas.draw(frame.water_ids[some], frame.water_pos[some], trail_colours, d.trail_length)
            self.trail_state = state
            self._plane_image("trails", self.canvas.image(), info, scene, depth=0.002, quality=80, visible=True)

    def _eddies(self, frame: Frame, d: DisplaySettings, scene) -> None:
        node = self.nodes.get("eddies")
        if frame.eddies is None:
            return
        centres, radius, omega, fixed, strength = frame.eddies
        segs, cols = vd.eddy_segments(centres, radius, omega, fixed, z=0.001, strength=strength)
        if len(segs) == 0:
            if node is not None:
                node.visible = False
            return
        if node is None:
            self.nodes["eddies"] = scene.add_line_segments("/flow/eddies", segs, cols, thickness=2.0,
                                                           thickness_units="screen")
        else:
            node.points = segs
            node.colors = cols
            node.visible = d.eddies

    def _smoke(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        if frame.smoke_image is None:
            return
        self._plane_image("smoke", frame.smoke_image, info, scene, depth=0.001, quality=85, visible=d.smoke)

    def _plane_image(self, name: str, image, info: SceneInfo, scene, depth: float, quality: int, visible: bool) -> None:
        """Show an image (row 0 at the top of the domain) in the plane, just below z = 0 by `depth`
        times the domain's smallest extent; made once, then only its pixels change."""
        image = np.ascontiguousarray(image[::-1])  # viser draws an image's row 0 at -y
        node = self.nodes.get(name)
        if node is None:
            centre, w, h = vd.plane_pose(info.lower, info.upper, -depth * info.min_extent)
            self.nodes[name] = scene.add_image(f"/flow/{name}", image, w, h, position=centre, format="jpeg",
                                               jpeg_quality=quality, cast_shadow=False, receive_shadow=False)
        else:
            node.image = image
            node.visible = visible

    def _fire(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        node = self.nodes.get("fire")
        if frame.fire_pos is None:
            if node is not None:
                node.visible = False
            return
        n, dim = frame.fire_pos.shape
        pts = np.zeros((n, 3), np.float32)
        pts[:, :dim] = frame.fire_pos
        pts[:, 2] = 0.003 * info.min_extent if dim == 2 else pts[:, 2]
        fire = info.scene.models_params.get("fire")
        size = (0.5 * fire.radius if fire is not None else 0.01 * info.min_extent) * d.point_scale
        if node is None:
            self.nodes["fire"] = scene.add_point_cloud("/flow/fire", pts, frame.fire_colours, point_size=size,
                                                       point_shape="circle", point_shading="flat", precision="float32")
        else:
            node.points = pts
            node.colors = frame.fire_colours
            node.visible = d.fire

    def _obstacles(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        want = {o.uid: o for o in frame.obstacles}
        for uid in list(self.meshes):
            if uid not in want:
                self.meshes.pop(uid)[0].remove()
        for uid, o in want.items():
            pose = (o.position, o.wxyz, o.scale)
            if uid not in self.meshes:
                mesh = o.mesh.copy()
                colour = vd.OBSTACLE_2D if info.dimension == 2 else vd.OBSTACLE_3D
                mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=np.array([*colour, 255], np.uint8))
                handle = scene.add_mesh_trimesh(f"/obstacles/{uid}", mesh, scale=self._mesh_scale(o, info),
                                                position=o.position, wxyz=o.wxyz)
                self.meshes[uid] = (handle, pose)
            else:
                handle, old = self.meshes[uid]
                if old != pose:
                    handle.position = o.position
                    handle.wxyz = o.wxyz
                    handle.scale = self._mesh_scale(o, info)
                    self.meshes[uid] = (handle, pose)
            handle.visible = d.obstacles

    @staticmethod
    def _mesh_scale(o: ObstacleView, info: SceneInfo):
        """3D: the obstacle's scale. 2D: flattened to a thin slab around z = 0, so that it shows its
        z = 0 section (what the water meets) from above, just over the particles."""
        if info.dimension == 3:
            return o.scale
        lo, hi = o.mesh.bounds
        depth = max(float(hi[2] - lo[2]), 1e-12)
        return (o.scale, o.scale, 0.008 * info.min_extent / depth)

    # live panel

    def _record_measures(self, m: dict) -> None:
        for key, value in m.items():
            series = self.history.setdefault(key, [])
            series.append(float(value))
            if len(series) > HISTORY:
                del series[: len(series) - HISTORY]
        t = self.history.get("t", [])
        if len(t) < 2:
            return
        for handle, keys in self.charts:
            cols = [np.asarray(t, np.float64)]
            for k in keys:
                v = self.history.get(k, [])
                cols.append(np.asarray(([math.nan] * (len(t) - len(v)) + v)[-len(t):], np.float64))
            handle.data = tuple(cols)

    def panel(self, stats: dict, stream_rate: float) -> None:
        v = self.viewer
        info = v.info
        lines = [
            f"**{info.name}** · {'running' if v.playing else 'paused'} · step {stats.get('step', 0)} · "
            f"t = {stats.get('time', 0.0):.3f} s",
            f"step {stats.get('step_ms', 0.0):.1f} ms · {stats.get('steps_per_s', 0.0):.1f} steps/s · "
            f"stream {stream_rate:.0f} frames/s",
        ]
        counts = []
        if "water" in info.models:
            counts.append(f"water {stats.get('water', 0):,} particles")
        if "eddies" in stats:
            counts.append(f"{stats['eddies']} eddies ({stats.get('fixed', 0)} fixed)")
        if "smoke" in stats:
            counts.append(f"smoke {stats['smoke']:,}")
        if "fire" in stats:
            counts.append(f"fire {stats['fire']:,}")
        lines.append(" · ".join(counts))
        lines.append(f"{len(self.server.get_clients())} browsers")
        self.stats.content = "  \n".join(lines)
