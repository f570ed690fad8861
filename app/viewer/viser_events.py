"""viser's message buffers wake their senders on the server's event loop only: one room of flowsim's
layer around viser's internals (with viser_uploads.py and browser_gate.py, which installs it).

viser's buffer sets its asyncio.Event from whichever thread queues a message, and an asyncio.Event
is not thread-safe (once: "deque mutated during iteration", and a frame lost). After
`set_on_its_loop(event, loop)`, a set from any other thread is handed to the loop
(call_soon_threadsafe, as viser itself does right after).
"""

from __future__ import annotations

import asyncio


def set_on_its_loop(event: asyncio.Event, loop) -> None:
    """`event.set()` from now on runs on `loop` (at once on the loop's own thread; dropped if the
    loop is closed, where nothing waits)."""
    def set_on_loop():
        plain = type(event).set  # asyncio.Event's own (the instance's `set` is this function)
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is loop:
            plain(event)
            return
        try:
            loop.call_soon_threadsafe(plain, event)
        except RuntimeError:  # the loop is closed: nothing waits
            pass

    event.set = set_on_loop
