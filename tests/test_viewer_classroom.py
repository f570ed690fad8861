"""Classroom (app/viewer/classroom.py): the presenter's link carries the token to a websocket path,
the server reads that path (viser's internals), and only that client gets the controls. The same
in a real browser: tests/test_viewer_browser.py."""

from contextlib import contextmanager
from urllib.parse import parse_qs, unquote, urlsplit

import viser
from websockets.sync.client import connect

from flowsim_app.bench.viewer import CAMERA  # viser counts a websocket as a client from its first camera message
from flowsim_app.viewer import PRESENTER_PATH, Viewer
from flowsim_app.viewer.classroom import websocket_path
from tests.browser import wait_until


def test_the_presenter_link_names_a_websocket_path_that_carries_the_token():
    token = "a b/c?&"  # any text: quoted in the path, then the path in the query
    v = Viewer("channel-circle", host="0.0.0.0", port=8123, presenter_token=token)
    page = urlsplit(v.presenter_url)
    assert (page.scheme, page.netloc, page.path) == ("http", "localhost:8123", "/")
    ws = urlsplit(parse_qs(page.query)["websocket"][0])  # what viser's client connects to
    assert (ws.scheme, ws.netloc) == ("ws", "localhost:8123")
    assert ws.path.startswith(PRESENTER_PATH) and unquote(ws.path[len(PRESENTER_PATH):]) == token
    assert Viewer("channel-circle", port=8123).presenter_url is None




@contextmanager
def browser_at(url: str):
    """A websocket client at `url`, as viser's client opens one."""
    with connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
        ws.send(CAMERA)
        yield ws


def test_only_the_websocket_at_the_presenter_path_gets_the_controls():
    v = Viewer("narrows", port=0, presenter_token="s3cret", log=lambda m: None, sim_threads=1, playing=False)
    v.start()
    try:
        v.wait_ready(120)
        base = f"ws://127.0.0.1:{v.port}"
        with browser_at(f"{base}/"), browser_at(f"{base}/presenter/guess"):
            wait_until(lambda: len(v.server.get_clients()) == 2, what="two watchers")
            assert len(v.controls) == 0
            with browser_at(f"{base}{PRESENTER_PATH}s3cret"):
                wait_until(lambda: len(v.controls) == 1, what="the presenter's panel")
                presenter = v.controls[0].client
                assert websocket_path(v.server, presenter) == f"{PRESENTER_PATH}s3cret"  # viser's internals still hold
                paths = {websocket_path(v.server, c) for c in v.server.get_clients().values()}
                assert paths == {"/", f"{PRESENTER_PATH}guess", f"{PRESENTER_PATH}s3cret"}
            wait_until(lambda: len(v.controls) == 0, what="the presenter's panel gone with its browser")
    finally:
        v.stop()
