"""The Viewer: one simulation, streamed live to any number of browsers; its server's life cycle and
threads, and the thread-safe methods the GUI (and the tests) call.

Threads, after viser's boids example (build once; callbacks change a parameter or raise a flag; the
loop steps, then pushes every changed handle inside `server.atomic()`):

  * the simulation thread (loop.py) owns the Simulation and its Guard: it runs what the GUI
    posted, steps, and at most `fps` times a second copies what is shown into a Frame (frame.py).
  * the stream thread (frame.py's FrameStream) turns the latest Frame into scene-node updates
    (nodes.py) and the live panel (live_panel.py); it never touches the simulation, so a slow browser or
    a slow encode never slows the steps, and a slow step never blocks the GUI.
  * the surface thread (surface.py's SurfaceWorker) builds 3D water's surface from the latest
    frame the stream thread showed, in a child process, at a rate and resolution it lowers when
    short of CPU or of bandwidth; the stream thread shows each new one.
  * viser's own threads run the GUI callbacks (controls.py) and send to the browsers; a client
    that falls behind gets only the latest state of each node (viser drops superseded updates).

Who gets the controls is classroom.py's; recording and snapshots are capture.py's; what a browser
may send at all (and what viser's own threads need to be safe) is browser_gate.py's, installed on the
server as it starts.
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import viser

from flowsim_core import MAX_MESH_BYTES, load_scene, scene_names

from . import auto_quality
from .browser_gate import BrowserGate, viser_unchecked
from .capture import MAX_SNAPSHOT_PIXELS, Capture
from .classroom import Classroom, presenter_url, url_host
from .controls import Controls, Panels
from .data import DisplaySettings, Frame, ObstacleView, SceneInfo
from .frame import FrameStream
from .live_panel import BuildNote
from .loop import SimLoop
from .message_checks import allowed_origins
from .nodes import SceneNodes
from .obstacle_map import mesh_choices
from .surface import SurfaceWorker

FPS = 30.0  # frames streamed per second, at most
PREFERRED_DEFAULT = ("stream-3d", "channel-circle")


def default_scene() -> str:
    names = scene_names()
    for name in PREFERRED_DEFAULT:
        if name in names:
            return name
    return names[0]


class Viewer:
    """`Viewer(scene).start()` serves the scene; `stop()` ends it. `requests` (request_queue.py,
    thread-safe) is what the GUI, the tests and scripts change things by; the Viewer is the panels'
    `Commands`."""

    def __init__(self, scene: str | None = None, *, host: str = "127.0.0.1", port: int = 8080,
                 presenter_token: str | None = None, seed: int | None = None, fps: float = FPS,
                 out_dir: str | Path = ".", log=None, sim_threads: int | None = None, playing: bool = True,
                 overrides: tuple[str, ...] = (), quality: str = "balanced", allow_origins: tuple[str, ...] = (),
                 water_display: str = DisplaySettings.water_display):
        self.scene_names = scene_names()
        self.initial_scene = scene or default_scene()
        self._overrides = tuple(overrides)  # `key=value` for the first scene only
        # an unknown or broken scene, or a bad quality level, fails here, before anything starts
        if quality not in auto_quality.VIEWER_QUALITY_LEVELS:
            load_scene(self.initial_scene, self._overrides, quality=quality)  # refused, naming the levels
        load_scene(self.initial_scene, self._overrides, quality="balanced" if quality == auto_quality.AUTO else quality)
        self._initial_seed = seed
        self.host, self.port = host, port
        self.presenter_token = presenter_token or None
        self.allow_origins = tuple(allow_origins)  # web pages' origins let in besides the server's own
        self.out_dir = Path(out_dir)
        self.log = log or (lambda msg: print(f"flowsim-viewer: {msg}", file=sys.stderr, flush=True))
        self.display = DisplaySettings(water_display=water_display)  # a bad value fails here (ValueError)
        self.server: viser.ViserServer | None = None
        self.panels = Panels()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._stream = FrameStream(self._stop, self._ready, self.log)
        self._build_note = BuildNote()  # the live panel's line while a session is built (the loop writes it)
        self._loop = SimLoop(panels=self.panels, stream=self._stream, stop=self._stop, ready=self._ready,
                             log=self.log, notify=self.notify, show_scene=self._show_scene, fps=fps,
                             playing=playing, sim_threads=sim_threads, quality=quality, display=self.display,
                             build_note=self._build_note)
        self.requests = self._loop.requests  # the simulation thread's inbox: every change is posted to it
        self._surface = SurfaceWorker(log=self.log, clients=self.streams, on_ready=self._surface_ready,
                                      behind=self._simulation_behind)
        self._nodes: SceneNodes | None = None  # made by start(), with the server
        self._capture: Capture | None = None
        self._classroom: Classroom | None = None
        self.guard: BrowserGate | None = None
        self._threads: list[threading.Thread] = []

    # -- what it runs, read-only (the tests watch these) ------------------------------------------

    @property
    def nodes(self) -> SceneNodes | None:
        """The scene nodes and panels every browser is sent (None before start)."""
        return self._nodes

    @property
    def stream(self) -> FrameStream:
        """The frames the simulation thread publishes."""
        return self._stream

    @property
    def surface(self) -> SurfaceWorker:
        """The water surface's builder."""
        return self._surface

    @property
    def loop(self) -> SimLoop:
        """The simulation thread's loop."""
        return self._loop

    # -- life cycle -------------------------------------------------------------------------------

    def start(self) -> Viewer:
        note = viser_unchecked()
        if note is not None:
            self.log(note)
        self.guard = BrowserGate(None, origins=frozenset(), upload_bytes=MAX_MESH_BYTES,
                                render_pixels=MAX_SNAPSHOT_PIXELS, notify=self.notify, log=self.log,
                                value_check=self.panels.check_for)
        # the guard's hook is on before the server accepts a websocket (those before install() wait for it)
        self.server = self.guard.serve(host=self.host, port=self.port, verbose=False)
        self.port = self.server.get_port()
        self.guard.origins = allowed_origins(self.host, self.port, self.allow_origins)  # the port, now known
        for note in self.guard.install():
            self.log(note)
        self.server.gui.configure_theme(control_width="medium", show_share_button=False,
                                        titlebar_content=None)
        self._nodes = SceneNodes(self.server, self.display, self._build_note, self._surface)
        self._capture = Capture(self.server, self.out_dir, lambda: self.info.name, self.panels, self.notify, self.log)
        self._classroom = Classroom(self.server, self.presenter_token, self.panels, self._new_panel,
                                    lambda: self.info, self.notify, self.log)
        self.server.on_client_connect(self._classroom.on_connect)
        self.server.on_client_disconnect(self._classroom.on_disconnect)
        threads = ((self._loop.run, (self.initial_scene, self._initial_seed, self._overrides), "flowsim-sim"),
                   (self._stream.run, (self._show, self._panel, self._frame_sent), "flowsim-stream"),
                   (self._surface.run, (self._stop,), "flowsim-surface"))
        for target, args, name in threads:
            t = threading.Thread(target=target, args=args, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    @property
    def url(self) -> str:
        return f"http://{url_host(self.host)}:{self.port}/"

    @property
    def presenter_url(self) -> str | None:
        """The page with the token in it, for the presenter (see classroom.py); None without a token."""
        return presenter_url(self.host, self.port, self.presenter_token)

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Block until the first frame was shown (or raise what stopped the simulation)."""
        if not self._ready.wait(timeout):
            raise TimeoutError(f"no frame within {timeout} s")
        if self.fatal is not None:
            raise self.fatal

    @property
    def fatal(self) -> BaseException | None:
        """What stopped the simulation before its first frame (a broken scene), else None."""
        return self._loop.fatal

    def stop(self) -> None:
        self._stop.set()
        self.requests.wake()
        self._stream.wake()
        self._surface.wake()
        for t in self._threads:
            t.join(timeout=5.0)
        if self.server is not None:
            self.server.stop()

    # -- state (read from any thread) ---------------------------------------------------------------

    @property
    def info(self) -> SceneInfo | None:
        return self._loop.running.info

    @property
    def sim(self):
        return self._loop.running.session.sim

    @property
    def scene(self):
        return self._loop.running.session.sim.scene

    @property
    def playing(self) -> bool:
        return self._loop.running.playing

    @property
    def recording(self) -> bool:
        return self._capture is not None and self._capture.recording

    @property
    def auto_dt(self) -> bool:
        return self._loop.running.auto is not None

    @property
    def quality(self) -> str:
        """The quality level scenes are loaded at (the Quality control's)."""
        return self._loop.running.quality

    @property
    def controls(self) -> list[Controls]:
        return self.panels.items()

    @property
    def frames_shown(self) -> int:
        return self._stream.frames_shown

    @property
    def first_frame_at(self) -> float | None:
        return self._stream.first_frame_at

    def stream_rate(self) -> float:
        """Frames shown per second over the last second."""
        return self._stream.rate()

    def streams(self) -> int:
        """The websockets every scene node goes to, camera message or not (the surface's byte cap
        divides among them)."""
        streams = None if self.guard is None else self.guard.streams()
        if streams is not None:
            return streams
        return 0 if self.server is None else len(self.server.get_clients())

    def obstacle_list(self) -> tuple[ObstacleView, ...]:
        return self._loop.running.obstacle_views

    def mesh_choices(self) -> list[str]:
        return mesh_choices()

    def set_display(self, attr: str, value) -> None:
        setattr(self.display, attr, value)
        if attr == "gizmos":
            self.panels.show_gizmos(bool(value))
        self.requests.frame()

    def toggle_record(self, client=None) -> Path | None:
        """Start recording what is shown, or stop and write it to a .viser file (viser replays it)."""
        return self._capture.toggle_record(client)

    def snapshot(self, client=None) -> Path | None:
        """Save what `client` (default: any connected one) shows as a PNG."""
        return self._capture.snapshot(client)

    def notify(self, client, title: str, body: str, color, *, loading=False, auto_close=8):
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

    # -- wiring ---------------------------------------------------------------------------------------

    def _new_panel(self, gui, scene_api, client) -> Controls:
        return Controls(self, gui, scene_api, client)

    def _show_scene(self, info: SceneInfo) -> None:
        self._classroom.show_scene(info)

    def _show(self, frame: Frame, now: float) -> bool:
        """Stream thread: show `frame` unless it is of an older session."""
        info = self.info
        if info is None or frame.gen != info.gen:
            return False
        self._capture.tick(now)
        self._nodes.show(frame, info)
        return True

    def _frame_sent(self) -> tuple[int, int]:
        """Stream thread: the bytes the frame just shown sent, and the websockets it went to."""
        return self._nodes.frame_bytes, self.streams()

    def _simulation_behind(self) -> bool:
        """Surface thread: whether the simulation plays at under real time (0: not yet measured)."""
        return self.playing and 0.0 < self._loop.clock.rtf < 1.0

    def _surface_ready(self) -> None:
        """Surface thread: a new surface. Paused, the stream shows the last frame again to show it;
        playing, the next frame does."""
        if not self.playing:
            self._stream.wake()

    def _panel(self, stats: dict, stream_rate: float) -> None:
        auto = auto_quality.panel_text(self._loop.running.session)  # the auto level's choice and its reason
        self._nodes.panel.show(self.info, self.playing, stats if auto is None else {**stats, "auto_quality": auto},
                               stream_rate)
