"""`Commands`: what a control panel sends to the viewer (and the little it reads back), the small
protocol the Viewer implements (server.py) and a panel (controls.py) calls; its callbacks only ask
(`requests`, request_queue.py), the simulation thread does it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

from .data import DisplaySettings, ObstacleView, Requester


class Posts(Protocol):
    """What a panel posts to the simulation thread: request_queue.Requests is one."""

    def switch(self, name: str, requester: Requester | None = None, wait: bool = False) -> None: ...

    def play(self, playing: bool) -> None: ...

    def step(self) -> None: ...

    def reset(self, seed: int | None = None, requester: Requester | None = None) -> None: ...

    def param(self, key: str, value, requester: Requester | None = None, reset: bool = False) -> None: ...

    def auto_dt(self, on: bool) -> None: ...

    def quality(self, quality: str, requester: Requester | None = None, wait: bool = False) -> None: ...

    def pose(self, uid: int, position, wxyz, requester: Requester | None = None) -> None: ...

    def scale(self, uid: int, factor: float, requester: Requester | None = None) -> None: ...

    def remove(self, uid: int, requester: Requester | None = None) -> None: ...

    def add_asset(self, filename: str, client=None) -> int | None: ...

    def add_upload(self, name: str, content: bytes, client=None) -> int | None: ...


class Commands(Protocol):
    """What a panel sends (and the little it reads back): the Viewer is one."""

    scene_names: Sequence[str]  # the scene dropdown's choices
    display: DisplaySettings  # read to set the Display checkboxes
    requests: Posts  # where every change is posted (request_queue.py)

    @property
    def playing(self) -> bool: ...

    @property
    def recording(self) -> bool: ...

    @property
    def auto_dt(self) -> bool: ...

    @property
    def scene(self): ...  # the running Scene, with the parameters set so far

    def obstacle_list(self) -> tuple[ObstacleView, ...]: ...

    def mesh_choices(self) -> list[str]: ...

    def set_display(self, attr: str, value) -> None: ...

    def toggle_record(self, client=None) -> Path | None: ...

    def snapshot(self, client=None) -> Path | None: ...

    def notify(self, client, title: str, body: str, color, **kw): ...  # to one client (None: all)
