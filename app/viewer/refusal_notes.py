"""Telling a browser of its refusals, without flooding it: NOTES_BURST notifications at once, then one
each NOTE_EVERY_S; a refusal not told at once is told when the browser may be told again (the latest,
with a count of the others), so that a browser learns of every refusal, soon, however many it caused.
No viser here: `tell(client_id, title, body)` reaches the browser, `log(text)` the server's log, and
the later notes are scheduled on `loop` (the server's asyncio event loop, set once known).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

NOTES_BURST = 5  # a browser is told of this many refusals at once at most ...
NOTE_EVERY_S = 1.0  # ... and of one more each this long (the rest are counted, and told later)


class RefusalNotes:
    """The refusals told to each browser, and those still to tell (see the module's docstring)."""

    def __init__(self, tell: Callable[[int, str, str], None], log: Callable[[str], None]):
        self._tell_browser = tell
        self._log = log
        self.loop = None
        self._lock = threading.Lock()
        self._budget: dict[int, tuple[float, float]] = {}  # per browser: (notes it may get, when)
        self._quiet: dict[int, int] = {}  # refusals not told, per browser
        self._latest: dict[int, tuple] = {}  # per browser: the latest refusal not told yet
        self._later: set[int] = set()  # browsers whose latest refusal is to be told soon
        self.refused: list[tuple[int, str]] = []  # (client id, what), the latest few, for tests and logs
        self.count = 0  # refusals since the start: the latest `count - k` are refused[k - count:]

    def forget(self, client_id: int) -> None:
        """A browser left: nothing more is told to it."""
        with self._lock:
            self._budget.pop(client_id, None)
            self._quiet.pop(client_id, None)
            self._latest.pop(client_id, None)

    def note(self, client_id: int, what: str, *, tell: bool = True, title: str = "", body: str = "") -> None:
        """Log a refusal and tell the browser (NOTES_BURST at once, then one each NOTE_EVERY_S: a
        flood of bad messages is not a flood of notifications). A refusal not told at once is told
        when the browser may be told again, the latest one with a count of the others: a browser
        learns of every refusal, soon, however many it caused."""
        with self._lock:
            self.refused = [*self.refused[-99:], (client_id, what)]
            self.count += 1
            now = time.monotonic()
            budget, then = self._budget.get(client_id, (NOTES_BURST, now))
            budget = min(NOTES_BURST, budget + (now - then) / NOTE_EVERY_S)
            due = budget >= 1.0
            self._budget[client_id] = (budget - 1.0 if due else budget, now)
            if due:
                quiet, self._quiet[client_id] = self._quiet.get(client_id, 0), 0
                self._latest.pop(client_id, None)
            else:
                self._quiet[client_id] = self._quiet.get(client_id, 0) + 1
                self._latest[client_id] = (what, tell, title, body)
                later = client_id not in self._later
                self._later.add(client_id)
        if due:
            self._tell(client_id, what, tell, title, body, quiet)
        elif later:
            delay = (1.0 - budget) * NOTE_EVERY_S
            try:
                self.loop.call_soon_threadsafe(self.loop.call_later, delay, self._tell_latest, client_id)
            except (AttributeError, RuntimeError):  # no loop (not installed), or it is closed
                with self._lock:
                    self._later.discard(client_id)

    def _tell_latest(self, client_id: int) -> None:
        """On the loop, when a browser may be told again: its latest refusal not told yet."""
        with self._lock:
            self._later.discard(client_id)
            latest = self._latest.pop(client_id, None)
            if latest is None or client_id not in self._budget:  # told meanwhile, or gone
                return
            quiet, self._quiet[client_id] = self._quiet.get(client_id, 0), 0
            budget, _ = self._budget[client_id]
            self._budget[client_id] = (max(0.0, budget - 1.0), time.monotonic())
        what, tell, title, body = latest
        self._tell(client_id, what, tell, title, body, quiet - 1)

    def _tell(self, client_id: int, what: str, tell: bool, title: str, body: str, quiet: int) -> None:
        more = f" ({quiet} more since)" if quiet > 0 else ""
        self._log(f"browser {client_id}: {what}{more}")
        if tell:
            self._tell_browser(client_id, title, body + more)
