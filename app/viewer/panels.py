"""`Panels`: every control panel on show (controls.py's `Controls`, one shared or one per presenter),
kept in sync by the simulation thread, and asked by viser's layer for a control's check.
"""

from __future__ import annotations

import threading

from .control_checks import CheckedPanel
from .data import ObstacleView, SceneInfo


class Panels:
    """Every control panel on show. The GUI's threads add and drop panels (a presenter unlocks, a
    browser leaves) while the simulation thread syncs them: all under one lock."""

    def __init__(self):
        self.lock = threading.RLock()
        self._items: list[CheckedPanel] = []

    def __len__(self) -> int:
        return len(self._items)

    def items(self) -> list[CheckedPanel]:
        with self.lock:
            return list(self._items)

    def add(self, controls: CheckedPanel, info: SceneInfo | None) -> None:
        """Show `controls`, built for the running scene (if one runs yet)."""
        with self.lock:
            self._items.append(controls)
            if info is not None:
                controls.build(info)

    def check_for(self, handle):
        """The check of any panel's control or gizmo `handle` (None: none), for viser's layer. Called
        on viser's event loop: no lock (another thread may hold it while it waits on that loop)."""
        for c in list(self._items):
            check = c.check_for(handle)
            if check is not None:
                return check
        return None

    def drop_client(self, client_id: int) -> None:
        with self.lock:
            self._items = [c for c in self._items if c.client is None or c.client.client_id != client_id]

    def build(self, info: SceneInfo) -> None:
        with self.lock:
            for c in self._items:
                c.build(info)

    def show_param(self, key: str, scene, skip: CheckedPanel | None = None) -> None:
        """The scene's value of `key` on every panel but `skip` (the one that set it)."""
        with self.lock:
            for c in self._items:
                if c is not skip:
                    c.show_param(key, scene)

    def show_playing(self, playing: bool) -> None:
        with self.lock:
            for c in self._items:
                c.show_playing(playing)

    def show_recording(self, recording: bool) -> None:
        with self.lock:
            for c in self._items:
                c.show_recording(recording)

    def show_gizmos(self, visible: bool) -> None:
        with self.lock:
            for c in self._items:
                c.show_gizmos(visible)

    def show_auto_dt(self, on: bool) -> None:
        with self.lock:
            for c in self._items:
                c.show_auto_dt(on)

    def sync_gizmos(self, obstacles: tuple[ObstacleView, ...]) -> None:
        with self.lock:
            for c in self._items:
                c.sync_gizmos(obstacles)

    def move_gizmo(self, view: ObstacleView, skip: CheckedPanel | None = None) -> None:
        with self.lock:
            for c in self._items:
                if c is not skip:
                    c.move_gizmo(view.uid, view.position, view.wxyz)
