"""The checks on what a browser sends to a control panel, and the refusals: `CheckedPanel`, the base of
a panel (controls.py), registers each control's check with its callback, refuses (tells the sender,
shows the value in force again) what the check refuses, and hands the check to viser's layer
(`check_for`, used by browser_gate.py) so that a refused value is stopped before viser echoes it to
the other browsers. No viser here.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from .commands import Commands


class CheckedPanel:
    """A panel whose controls' values are checked. `viewer` is told of refusals (`notify`)."""

    def __init__(self, viewer: Commands):
        self.viewer = viewer
        self.lock = threading.RLock()
        # id(handle) -> (handle, its check): the handle is kept so that its id is not reused meanwhile
        self._checks: dict[int, tuple[object, Callable]] = {}

    def check_for(self, handle) -> Callable | None:
        """The check of this panel's control (or gizmo) `handle`, None if it is not one of its own.
        Called from viser's event loop: no lock (a dict read is atomic)."""
        entry = self._checks.get(id(handle))
        return entry[1] if entry is not None and entry[0] is handle else None

    def _register_check(self, handle, check: Callable) -> None:
        self._checks[id(handle)] = (handle, check)

    def _forget_checks(self, handle=None) -> None:
        """Forget `handle`'s check (None: every one, the panel is rebuilt)."""
        if handle is None:
            self._checks = {}
        else:
            self._checks.pop(id(handle), None)

    def _on_value(self, handle, check: Callable, act: Callable, in_force: Callable) -> None:
        """When a browser changes `handle`: `act(check(value), client)`. A value `check` refuses
        (ValueError) is not acted on: its sender is told why, and `handle` shows `in_force()`.
        viser's layer applies `check` too, before viser takes the value (`check_for`); this is the
        check that holds without that layer."""
        self._register_check(handle, check)

        def update(event):
            if event.client is None:  # set by code
                return
            try:
                value = check(event.target.value)
            except (ValueError, TypeError) as exc:
                self._refuse(event.client, handle, str(exc), in_force)
                return
            act(value, event.client)

        handle.on_update(update)

    def _refuse(self, client, handle, why: str, in_force: Callable) -> None:
        label = getattr(handle, "label", "")
        self.viewer.notify(client, "Refused", f"{label}: {why}" if label else why, "red", auto_close=10)
        with self.lock:
            try:
                handle.value = in_force()
            except Exception:  # a removed handle (a rebuild meanwhile): the rebuild shows the value
                pass


def shown(value, lo: float, hi: float, default: float) -> float:
    """A stored setting as a slider of [lo, hi] can show it: clamped, `default` if not a number
    (a panel is built whole whatever was stored)."""
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        return float(default)
    return min(max(x, lo), hi) if math.isfinite(x) else float(default)
