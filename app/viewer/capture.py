"""Capture: "Record" (what is shown, as a .viser file that viser replays, and the same recording in
one HTML page any browser replays offline) and "Snapshot" (what one browser renders, as a PNG).

Files are named from a slug of the scene's name (a scene file names itself: `../x` must not write
outside the output folder) and the time, inside the output folder (checked after resolving), and
never overwrite one: each is created exclusively, with a counter suffix when the name is taken.

Both are capped, as a browser could otherwise fill the server's memory: a recording stops itself
(and is saved, its recorder told) at MAX_RECORDING_BYTES held or after MAX_RECORDING_SECONDS; a
snapshot asks for at most MAX_SNAPSHOT_PIXELS, and a reply of more is refused before it is decoded
(its PNG header is read first: browser_gate.py).
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .browser_gate import RecordingMeter, embed_recording
from .controls import Panels

MAX_RECORDING_BYTES = 256 * 2**20  # held in memory until saved (2.6 MB/s on channel-circle: 100 s)
MAX_RECORDING_SECONDS = 600.0
MAX_SNAPSHOT_PIXELS = 3840 * 2160  # 4K UHD: 33 MB decoded


def recording_html(data: bytes) -> str | None:
    """A standalone page replaying a .viser recording (None if viser's client page is not found)."""
    return embed_recording(data)


SLUG_LENGTH = 60  # characters of a scene's name kept in a file name
SAVE_EVERY_S = 1.0  # a browser may start a recording, or take a snapshot, at most this often: each is a file


def slug(name) -> str:
    """A file name's stem from a scene's name: letters, digits, '.', '_' and '-' only, no leading
    dot, at most SLUG_LENGTH characters ("scene" if nothing is left)."""
    text = re.sub(r"[^A-Za-z0-9._-]+", "-", str(name)).strip(".-_")
    return re.sub(r"-{2,}", "-", text)[:SLUG_LENGTH].rstrip(".-_") or "scene"


def claim(out_dir: Path, stem: str, suffixes: tuple[str, ...]) -> list[Path]:
    """New, empty files `out_dir / (stem + suffix)` for every suffix, created exclusively (never an
    existing file, nor a link's target), with "-2", "-3", ... after the stem when one is taken.
    Each lies in `out_dir` once resolved."""
    folder = Path(out_dir).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    for n in range(1, 10_000):
        name = slug(stem) + ("" if n == 1 else f"-{n}")
        paths = [folder / f"{name}{suffix}" for suffix in suffixes]
        if any(p.resolve().parent != folder for p in paths):
            continue  # a link that leads out of the folder holds the name: taken
        made = []
        try:
            for path in paths:
                with open(path, "xb"):
                    made.append(path)
            return paths
        except FileExistsError:
            for path in made:
                path.unlink(missing_ok=True)
    raise FileExistsError(f"{folder}: every name for {stem} is taken")


def snapshot_size(width, height, max_pixels: int = MAX_SNAPSHOT_PIXELS) -> tuple[int, int]:
    """The render asked of a browser whose view is width x height (as its camera message says):
    scaled down, keeping its shape, to at most `max_pixels`."""
    w, h = max(1, min(int(width), 1 << 15)), max(1, min(int(height), 1 << 15))
    if w * h > max_pixels:
        k = (max_pixels / (w * h)) ** 0.5
        w, h = max(1, int(w * k)), max(1, int(h * k))
    return w, h


def on_white(image: np.ndarray) -> np.ndarray:
    """A render (H, W, 4) with a transparent background, over white as the browser shows it."""
    if image.ndim != 3 or image.shape[2] != 4:
        return image
    alpha = image[..., 3:4].astype(np.float32) / 255.0
    return (image[..., :3] * alpha + 255.0 * (1.0 - alpha)).astype(np.uint8)


class Capture:
    """Recording and snapshots for one server. `name()` names the files (the running scene's);
    files go to `out_dir`."""

    def __init__(self, server, out_dir: Path, name: Callable[[], str], panels: Panels, notify, log):
        self.server = server
        self.out_dir = out_dir
        self._name = name
        self._panels = panels
        self._notify = notify
        self._log = log
        self._lock = threading.RLock()
        self._serializer = None
        self._last = 0.0
        self._meter: RecordingMeter | None = None
        self._recorder = None  # the browser that started the recording
        self._started = 0.0
        self._snapping = threading.Lock()  # one snapshot at a time: each can wait on a browser for 20 s
        self._asked = {"record": -SAVE_EVERY_S, "snapshot": -SAVE_EVERY_S}  # when a browser last asked

    @property
    def recording(self) -> bool:
        return self._serializer is not None

    def tick(self, now: float) -> None:
        """Stream thread, before each frame is shown: the recording keeps the time between frames."""
        with self._lock:
            if self._serializer is not None:
                self._serializer.insert_sleep(max(0.0, now - self._last))
                self._last = now
                self._check_caps(now)

    def _check_caps(self, now: float) -> None:
        """Stop a recording at its caps: saved on a thread of its own (compressing is slow), the
        recorder told why."""
        held = self._meter.update() if self._meter is not None else None
        if held is not None and held > MAX_RECORDING_BYTES:
            why = f"it held {held / 2**20:.0f} MiB, the most a recording may"
        elif now - self._started > MAX_RECORDING_SECONDS:
            why = f"it ran {MAX_RECORDING_SECONDS / 60:.0f} minutes, the longest a recording may"
        else:
            return
        serializer, self._meter = self._serializer, None  # checked once

        def stop():
            with self._lock:
                if self._serializer is not serializer:
                    return  # stopped by hand meanwhile
                self._notify(self._recorder, "Recording stopped", why, "orange", auto_close=15)
                self._log(f"recording stopped: {why}")
                self.toggle_record(self._recorder)

        threading.Thread(target=stop, name="flowsim-record-cap", daemon=True).start()

    def _too_soon(self, what: str, client) -> bool:
        """A browser's second recording or snapshot within SAVE_EVERY_S (a flood of clicks would
        fill the disk): refused, the browser told. The code (client None) is not limited."""
        now = time.perf_counter()
        if client is None:
            return False
        if now - self._asked[what] < SAVE_EVERY_S:
            self._notify(client, "Busy", f"one {what} a second at most", "yellow", auto_close=5)
            return True
        self._asked[what] = now
        return False

    def toggle_record(self, client=None) -> Path | None:
        """Start recording what is shown, or stop and write it to a .viser file (viser replays it)."""
        path = None
        with self._lock:
            if self._serializer is None:
                if self._too_soon("record", client):
                    return None
                self._serializer = self.server.get_scene_serializer()
                self._last = self._started = time.perf_counter()
                self._meter = RecordingMeter(self._serializer)
                self._recorder = client
                self._notify(None, "Recording", "the scene is being recorded", "blue", auto_close=4)
            else:
                serializer, self._serializer = self._serializer, None
                data = serializer.serialize()
                try:
                    path, html = claim(self.out_dir, f"{self._name()}-{time.strftime('%Y%m%d-%H%M%S')}",
                                       (".viser", ".html"))
                    path.write_bytes(data)
                    page = recording_html(data)
                    if page is not None:  # the same recording in one file that any browser replays offline
                        html.write_text(page)
                    else:
                        html.unlink(missing_ok=True)
                except (OSError, ValueError) as exc:
                    path = None
                    self._notify(client, "Recording not saved", str(exc), "red", auto_close=15)
                    self._log(f"recording not saved: {exc}")
                else:
                    self._notify(client, "Recording saved", f"{path.name} ({len(data) / 1e6:.1f} MB)", "green",
                                 auto_close=15)
                    self._log(f"recording saved: {path}")
        self._panels.show_recording(self._serializer is not None)
        return path

    def snapshot(self, client=None) -> Path | None:
        """Save what `client` (default: any connected one) shows as a PNG. One at a time."""
        if not self._snapping.acquire(blocking=False):
            self._notify(client, "Busy", "a snapshot is being taken", "yellow", auto_close=5)
            return None
        if self._too_soon("snapshot", client):
            self._snapping.release()
            return None
        try:
            return self._snapshot(client)
        finally:
            self._snapping.release()

    def _snapshot(self, client) -> Path | None:
        import imageio.v3 as iio

        if client is None:
            clients = list(self.server.get_clients().values())
            if not clients:
                return None
            client = clients[0]
        try:
            cam = client.camera
            width, height = snapshot_size(cam.image_width, cam.image_height)
            image = client.get_render(height=height, width=width, transport_format="png", timeout=20.0)
        except Exception as exc:
            self._notify(client, "Snapshot failed", str(exc), "red")
            return None
        try:
            (path,) = claim(self.out_dir, f"{self._name()}-{time.strftime('%Y%m%d-%H%M%S')}", (".png",))
            iio.imwrite(path, on_white(image), extension=".png")
        except (OSError, ValueError) as exc:
            self._notify(client, "Snapshot not saved", str(exc), "red")
            return None
        self._notify(client, "Snapshot saved", path.name, "green", auto_close=8)
        return path
