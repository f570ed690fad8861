"""Classroom: who gets the controls, and flowsim's layer around viser's internals.

Without a presenter token every browser shares one control panel (on `server.gui`). With one, the
panel is built per client, only for a client that opened the presenter's link (`presenter_url`,
which carries the token) or typed the token into its "Presenter token" field; every other browser
watches (live panel, charts, its own camera).

The link: viser's client drops a page's own query string, but follows `?websocket=` to the server
it names, and the server sees that websocket's path. So the token travels in the path
(PRESENTER_PATH + the quoted token), which only viser's internals expose.

This is the only module of the viewer that touches viser's private API (tests/test_viewer_classroom.py
checks that): each such use is a function in the last section, checked against VISER_CHECKED, and
each fails soft (returns None) should viser change, so that the viewer keeps working with less.
"""

from __future__ import annotations

import base64
import hmac
from collections.abc import Callable
from pathlib import Path
from urllib.parse import quote, unquote

import viser

from .controls import Controls, Panels
from .data import SceneInfo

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


class Classroom:
    """Gives panels out: one shared (no token), or one per presenter. `new_panel(gui, scene_api,
    client)` makes a panel; `current` gives the running scene's SceneInfo (None before the first)."""

    def __init__(self, server, token: str | None, panels: Panels, new_panel: Callable[..., Controls],
                 current: Callable[[], SceneInfo | None], notify):
        self.server = server
        self.token = token
        self.panels = panels
        self._new_panel = new_panel
        self._current = current
        self._notify = notify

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

        def unlock(_event=None, quiet=False, token=None):
            given = str(text.value) if token is None else token
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                if not quiet:
                    self._notify(client, "Wrong token", "the controls stay locked", "red")
                return
            try:
                folder.remove()
            except Exception:
                return  # unlocked already
            with self.panels.lock:  # the scene read under the lock a scene switch rebuilds under
                self.panels.add(self._new_panel(client.gui, client.scene, client), self._current())
            self._notify(client, "Presenter", "controls unlocked for this browser", "green", auto_close=4)

        text.on_update(lambda e: e.client is not None and unlock(quiet=True))
        button.on_click(unlock)
        path = websocket_path(self.server, client)
        if path is not None and path.startswith(PRESENTER_PATH):
            unlock(token=unquote(path[len(PRESENTER_PATH):]))  # opened the presenter's link

    def on_disconnect(self, client) -> None:
        self.panels.drop_client(client.client_id)


# ------------------------------------------------------------------------------------------------
# viser's internals: everything the viewer needs that viser has no public handle for


VISER_CHECKED = "1.1.1"  # the viser version these functions were read against


def viser_unchecked() -> str | None:
    """A note when the installed viser is not the one this layer was checked against."""
    if viser.__version__ == VISER_CHECKED:
        return None
    return (f"viser {viser.__version__} is installed, flowsim's use of its internals was checked against "
            f"{VISER_CHECKED}: the presenter's link and recordings' pages may not work")


def websocket_path(server, client) -> str | None:
    """The path the client's websocket asked for (None if unknown). viser has no public handle on
    a connection's request, so this reads its server's live connections; should that change, the
    token field still unlocks the controls (and the tests of the link fail)."""
    try:
        return str(server._websock_server._live_connections[client.client_id].request.path)
    except (AttributeError, KeyError, TypeError):
        return None


def embed_recording(data: bytes) -> str | None:
    """viser's client page with a .viser recording embedded (None if its page is not found), as
    viser's own `StateSerializer.as_html` builds it, which cannot follow a `serialize()`: the
    client's built index.html in viser's package, and the recording in window.__VISER_EMBED_DATA__."""
    client = Path(viser.__file__).parent / "client" / "build" / "index.html"
    try:
        html = client.read_text()
        head = html.index("</head>")
    except (OSError, ValueError):
        return None
    inject = (f'<script>window.__VISER_EMBED_DATA__="{base64.b64encode(data).decode("ascii")}";'
              "window.__VISER_EMBED_CONFIG__={darkMode:false};</script>")
    return html[:head] + inject + html[head:]
