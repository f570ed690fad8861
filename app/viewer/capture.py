"""Capture: "Record" (what is shown, as a .viser file that viser replays, and the same recording in
one HTML page any browser replays offline) and "Snapshot" (what one browser renders, as a PNG)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .classroom import embed_recording
from .controls import Panels


def recording_html(data: bytes) -> str | None:
    """A standalone page replaying a .viser recording (None if viser's client page is not found)."""
    return embed_recording(data)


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
        self._lock = threading.Lock()
        self._serializer = None
        self._last = 0.0

    @property
    def recording(self) -> bool:
        return self._serializer is not None

    def tick(self, now: float) -> None:
        """Stream thread, before each frame is shown: the recording keeps the time between frames."""
        with self._lock:
            if self._serializer is not None:
                self._serializer.insert_sleep(max(0.0, now - self._last))
                self._last = now

    def toggle_record(self, client=None) -> Path | None:
        """Start recording what is shown, or stop and write it to a .viser file (viser replays it)."""
        path = None
        with self._lock:
            if self._serializer is None:
                self._serializer = self.server.get_scene_serializer()
                self._last = time.perf_counter()
                self._notify(None, "Recording", "the scene is being recorded", "blue", auto_close=4)
            else:
                serializer, self._serializer = self._serializer, None
                data = serializer.serialize()
                self.out_dir.mkdir(parents=True, exist_ok=True)
                path = self.out_dir / f"{self._name()}-{time.strftime('%Y%m%d-%H%M%S')}.viser"
                path.write_bytes(data)
                page = recording_html(data)
                if page is not None:  # the same recording in one file that any browser replays offline
                    path.with_suffix(".html").write_text(page)
                self._notify(client, "Recording saved", f"{path} ({len(data) / 1e6:.1f} MB)", "green", auto_close=15)
                self._log(f"recording saved: {path}")
        self._panels.show_recording(self._serializer is not None)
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
        path = self.out_dir / f"{self._name()}-{time.strftime('%Y%m%d-%H%M%S')}.png"
        iio.imwrite(path, on_white(image))
        self._notify(client, "Snapshot saved", str(path), "green", auto_close=8)
        return path
