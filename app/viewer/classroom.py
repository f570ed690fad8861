"""Classroom: who gets the controls.

Without a presenter token every browser shares one control panel (on `server.gui`). With one, the
panel is built per client, only for a client that opened the presenter's link (`presenter_url`,
which carries the token) or typed the token into its "Presenter token" field; every other browser
watches (live panel, charts, its own camera).

The link: viser's client drops a page's own query string, but follows `?websocket=` to the server
it names, and the server sees that websocket's path. So the token travels in the path
(PRESENTER_PATH + the quoted token), which only viser's internals expose (browser_gate.py).

Guessing the token: each try is compared in constant time (hmac.compare_digest of two digests, so
not even its length shows); a browser may make TOKEN_TRIES wrong tries in TOKEN_WINDOW_S, then its
tries are refused for TOKEN_LOCKOUT_S; all browsers together SERVER_TRIES (a new websocket is a
new browser), and the presenters are told of every lock-out. The field is tried once typing pauses
(TOKEN_SETTLE_S), so typing a token by hand is one try. A browser unlocks once, however many tries
arrive at once.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import threading
import time
from collections.abc import Callable
from urllib.parse import quote, unquote

from .browser_gate import websocket_path
from .controls import Controls, Panels
from .data import SceneInfo

TOKEN_TRIES = 5  # wrong tries a browser may make in TOKEN_WINDOW_S ...
TOKEN_WINDOW_S = 60.0
TOKEN_LOCKOUT_S = 60.0  # ... before its tries are refused for this long
SERVER_TRIES = 30  # wrong tries of all browsers together in TOKEN_WINDOW_S (reconnecting is free)
TOKEN_SETTLE_S = 0.8  # the token field is tried when typing has paused this long

PRESENTER_PATH = "/presenter/"  # a websocket asking for this path + the token gets the controls


def url_host(host: str) -> str:
    """The host a browser should use for a server bound to `host`."""
    return "localhost" if host in ("0.0.0.0", "::") else host


def presenter_url(host: str, port: int, token: str | None) -> str | None:
    """The page with the token in it (None without a token): the viewer's page, told to open its
    websocket at PRESENTER_PATH + token."""
    if token is None:
        return None
    h = url_host(host)
    ws = f"ws://{h}:{port}{PRESENTER_PATH}{quote(token, safe='')}"
    return f"http://{h}:{port}/?websocket={quote(ws, safe=':/')}"


def same_token(given: str, token: str) -> bool:
    """Constant time, whatever the lengths: the digests are compared."""
    def digest(text: str) -> bytes:
        return hashlib.sha256(text.encode("utf-8", "surrogatepass")).digest()

    return hmac.compare_digest(digest(given), digest(token))


class TokenGate:
    """The presenter token's tries: `attempt(client_id, given)` returns (verdict, seconds) with
    verdict "ok", "wrong", "locked" (seconds: until tries are taken again) or "locked now" (this
    wrong try locked the browser, or every browser, out). `clock` is for the tests."""

    def __init__(self, token: str, clock: Callable[[], float] = time.monotonic):
        self.token = token
        self._clock = clock
        self._lock = threading.Lock()
        self._wrong: dict[int, list[float]] = {}  # per browser: times of its wrong tries in the window
        self._all: list[float] = []  # every browser's
        self._locked_until: dict[int, float] = {}
        self._all_locked_until = 0.0

    def attempt(self, client_id: int, given: str) -> tuple[str, float]:
        with self._lock:
            now = self._clock()
            until = max(self._locked_until.get(client_id, 0.0), self._all_locked_until)
            if now < until:
                return "locked", until - now
            if same_token(given, self.token):
                self._wrong.pop(client_id, None)
                return "ok", 0.0
            mine = [t for t in self._wrong.get(client_id, []) if now - t < TOKEN_WINDOW_S] + [now]
            self._wrong[client_id] = mine
            self._all = [t for t in self._all if now - t < TOKEN_WINDOW_S] + [now]
            if len(self._all) >= SERVER_TRIES:
                self._all_locked_until = now + TOKEN_LOCKOUT_S
                self._all = []
                return "locked now", TOKEN_LOCKOUT_S
            if len(mine) >= TOKEN_TRIES:
                self._locked_until[client_id] = now + TOKEN_LOCKOUT_S
                self._wrong.pop(client_id, None)
                return "locked now", TOKEN_LOCKOUT_S
            return "wrong", 0.0

    def forget(self, client_id: int) -> None:
        """A browser left: viser never gives its id again (a new websocket is a new browser, held
        back by the server-wide budget)."""
        with self._lock:
            self._wrong.pop(client_id, None)
            self._locked_until.pop(client_id, None)


class Classroom:
    """Gives panels out: one shared (no token), or one per presenter. `new_panel(gui, scene_api,
    client)` makes a panel; `current` gives the running scene's SceneInfo (None before the first);
    `notify(client, title, body, color, auto_close=)` tells a browser, `log(text)` the server's log."""

    def __init__(self, server, token: str | None, panels: Panels, new_panel: Callable[..., Controls],
                 current: Callable[[], SceneInfo | None], notify, log: Callable[[str], None] = lambda m: None):
        self.server = server
        self.token = token
        self.panels = panels
        self._new_panel = new_panel
        self._current = current
        self._notify = notify
        self._log = log
        self.gate = TokenGate(token) if token is not None else None
        self._lock = threading.Lock()
        self._unlocked: set[int] = set()  # browsers with a panel of their own
        self._settle: dict[int, threading.Timer] = {}

    def show_scene(self, info: SceneInfo) -> None:
        """A new scene runs: every panel is rebuilt for it (the first time, without a token, the
        shared panel is made)."""
        with self.panels.lock:
            if self.token is None and not len(self.panels):
                self.panels.add(self._new_panel(self.server.gui, self.server.scene, None), None)
            self.panels.build(info)

    def on_connect(self, client) -> None:
        if self.token is None:
            return
        gui = client.gui
        folder = gui.add_folder("Presenter", order=0)
        with folder:
            gui.add_markdown("Watching. The presenter's link carries the token, or enter it here.")
            text = gui.add_text("Presenter token", "")
            button = gui.add_button("Unlock controls")
        tried = {"text": None}  # the field's text last tried, so that a settled field is not tried twice
        told = {"locked": -math.inf}

        def attempt(given: str, loud: bool) -> None:
            if client.client_id in self._unlocked:
                return
            tried["text"] = given
            verdict, seconds = self.gate.attempt(client.client_id, given)
            if verdict == "ok":
                self._unlock(client, folder)
            elif verdict == "locked":
                if loud and time.monotonic() - told["locked"] > TOKEN_SETTLE_S:  # one note a burst
                    told["locked"] = time.monotonic()
                    self._notify(client, "Locked", f"too many wrong tokens: try again in {seconds:.0f} s", "red")
            else:
                self._log(f"browser {client.client_id}: wrong presenter token")
                if verdict == "locked now":
                    self._locked_out(client, seconds)
                elif loud:
                    self._notify(client, "Wrong token", "the controls stay locked", "red")

        def settled() -> None:
            given = str(text.value)
            if given and given != tried["text"]:
                attempt(given, loud=False)

        def typed(event) -> None:
            if event.client is None:
                return
            with self._lock:
                old = self._settle.pop(client.client_id, None)
                if old is not None:
                    old.cancel()
                timer = threading.Timer(TOKEN_SETTLE_S, settled)
                timer.daemon = True
                self._settle[client.client_id] = timer
            timer.start()

        text.on_update(typed)
        button.on_click(lambda _event: attempt(str(text.value), loud=True))
        path = websocket_path(self.server, client)
        if path is not None and path.startswith(PRESENTER_PATH):
            attempt(unquote(path[len(PRESENTER_PATH):]), loud=True)  # opened the presenter's link

    def _unlock(self, client, folder) -> None:
        """Once per browser, however many right tries arrive at once."""
        with self._lock:
            if client.client_id in self._unlocked:
                return
            self._unlocked.add(client.client_id)
        try:
            folder.remove()
        except Exception:
            pass
        with self.panels.lock:  # the scene read under the lock a scene switch rebuilds under
            self.panels.add(self._new_panel(client.gui, client.scene, client), self._current())
        self._notify(client, "Presenter", "controls unlocked for this browser", "green", auto_close=4)

    def _locked_out(self, client, seconds: float) -> None:
        self._notify(client, "Locked", f"too many wrong tokens: the token field is locked for {seconds:.0f} s", "red")
        self._log(f"browser {client.client_id}: too many wrong presenter tokens, locked out for {seconds:.0f} s")
        for panel in self.panels.items():
            if panel.client is not None and panel.client.client_id != client.client_id:
                self._notify(panel.client, "Presenter token", f"browser {client.client_id} made too many wrong "
                             f"tries: locked out for {seconds:.0f} s", "orange", auto_close=15)

    def on_disconnect(self, client) -> None:
        with self._lock:
            self._unlocked.discard(client.client_id)
            timer = self._settle.pop(client.client_id, None)
        if timer is not None:
            timer.cancel()
        if self.gate is not None:
            self.gate.forget(client.client_id)
        self.panels.drop_client(client.client_id)
