"""`Commands`: what a control panel sends to the viewer (and the little it reads back), the small
protocol the Viewer implements (server.py) and a panel (controls.py) calls; its callbacks only ask,
the simulation thread does it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

from .data import DisplaySettings, ObstacleView, Requester


class Commands(Protocol):
    """What a panel sends (and the little it reads back): the Viewer is one."""

    scene_names: Sequence[str]  # the scene dropdown's choices
    display: DisplaySettings  # read to set the Display checkboxes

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

    def request_switch(self, name: str, requester: Requester | None = None, wait: bool = False) -> None: ...

    def request_play(self, playing: bool) -> None: ...

    def request_step(self) -> None: ...

    def request_reset(self, seed: int | None = None, requester: Requester | None = None) -> None: ...

    def request_param(self, key: str, value, requester: Requester | None = None, reset: bool = False) -> None: ...

    def request_auto_dt(self, on: bool) -> None: ...

    def request_quality(self, quality: str, requester: Requester | None = None) -> None: ...

    def request_pose(self, uid: int, position, wxyz, requester: Requester | None = None) -> None: ...

    def request_scale(self, uid: int, factor: float, requester: Requester | None = None) -> None: ...

    def request_remove(self, uid: int, requester: Requester | None = None) -> None: ...

    def request_add_asset(self, filename: str, client=None) -> int | None: ...

    def request_add_upload(self, name: str, content: bytes, client=None) -> int | None: ...

    def set_display(self, attr: str, value) -> None: ...

    def toggle_record(self, client=None) -> Path | None: ...

    def snapshot(self, client=None) -> Path | None: ...

    def notify(self, client, title: str, body: str, color, **kw): ...  # to one client (None: all)
