"""The viewer's server against hostile browsers (docs/security.md): a real Viewer on 127.0.0.1, port 0, and
clients speaking viser's protocol as a browser would not (tests/hostile/viser_client.py).

Each case: the bad request is refused (its sender told, where a person could have made it), the
running scene is untouched, and every other browser keeps being served. The holes are in viser's
layer (flowsim's guard: app/viewer/browser_gate.py; the token's tries: classroom.py; the caps:
capture.py); the cases that held before the guard are here too, so that they keep holding.
Everything speaks to loopback only and ends by itself: every wait has a timeout.

FLOWSIM_LONG=1 makes the connect-and-leave churn a minute (default 25 s).
"""

from __future__ import annotations

import asyncio
import hmac
import os
import random
import struct
import sys
import threading
import time

import numpy as np
import pytest

from flowsim_app.viewer import Viewer, capture
from flowsim_app.viewer import classroom as token_rules
from flowsim_app.viewer.cli import main as viewer_main
from flowsim_app.viewer.message_checks import allowed_origins, png_size, same_address_origin, value_fits
from flowsim_app.viewer.refusal_notes import NOTE_EVERY_S, NOTES_BURST
from flowsim_core import lookup_param
from tests import viser_internals as vi
from tests.hostile.viser_client import PART_BYTES, HostileClient, png_header

SCENE = "channel-circle"
CHURN_S = 60.0 if os.environ.get("FLOWSIM_LONG") == "1" else 25.0
UPLOAD = "Upload mesh (STL, OBJ, PLY, GLB)"


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class Log(list):
    """The viewer's log, kept (an empty one is still a log)."""

    def __call__(self, line: str) -> None:
        self.append(line)

    def __bool__(self) -> bool:
        return True


def start_viewer(tmp_path, **kwargs) -> Viewer:
    kwargs = {"port": 0, "out_dir": tmp_path, "sim_threads": 1, "fps": 15, **kwargs}
    v = Viewer(SCENE, log=Log(), **kwargs)
    v.start()
    v.wait_ready(120)
    return v


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    """Open mode (no token): every browser shares one panel."""
    v = start_viewer(tmp_path_factory.mktemp("open"))
    yield v
    v.stop()


@pytest.fixture
def client(viewer):
    """A browser of the open viewer's; the test's hostile one."""
    with HostileClient(viewer.port) as c:
        c.wait_uuid("Reset")
        yield c


@pytest.fixture
def watcher(viewer):
    """Another browser, which must keep being served."""
    with HostileClient(viewer.port) as c:
        c.wait_frames(1)
        yield c


def still_served(v: Viewer, *others: HostileClient, frames: int = 2) -> None:
    """The scene runs on and every other browser gets frames, its connection open."""
    assert v.fatal is None and v.info.name == SCENE
    for other in others:
        other.wait_frames(frames, timeout=30)
        assert other.close_code is None and other.error is None


def click_capture(c: HostileClient, label: str) -> None:
    """Click Record or Snapshot, again if the server says it is busy (captures are rate-limited)."""
    for _ in range(5):
        busy = sum(1 for t in c.titles() if t == "Busy")
        c.click(label)
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            if sum(1 for t in c.titles() if t == "Busy") > busy:
                break
            time.sleep(0.05)
        else:
            return
        time.sleep(1.0)
    raise AssertionError(f"{label}: busy five times")


# -- 6: a public tunnel on request -------------------------------------------------------------------


def test_a_share_url_request_opens_no_tunnel(viewer, client, watcher, monkeypatch):
    opened = []

    class Tunnel:  # viser's tunnel, stubbed: nothing leaves this machine even before the fix
        def __init__(self, *args, **kwargs):
            opened.append(args)
            raise RuntimeError("stub tunnel")

    monkeypatch.setattr(vi.tunnel_module(), "ViserTunnel", Tunnel)
    client.share_url_request()
    client.send("ShareUrlDisconnect")
    client.wait_told("public link")
    time.sleep(0.5)  # viser ran the request on its thread pool: give it the time
    assert opened == []
    still_served(viewer, client, watcher)


# -- 7: only values, of the right kind ---------------------------------------------------------------


def test_a_browser_cannot_overwrite_a_control_s_callbacks_or_fields(viewer, client, watcher):
    """In plain viser a forged update of `update_cb`, `removed`, `props` or `label` leaves Pause, Reset
    and the γ slider dead for everyone (docs/viser-notes.md §2)."""
    play = client.uuid_of("Pause") or client.wait_uuid("Play")
    gamma = client.uuid_starting("γ")
    reset = client.wait_uuid("Reset")
    for uuid, updates in ((play, {"update_cb": []}), (reset, {"removed": True}), (gamma, {"props": {}}),
                          (gamma, {"update_cb": [], "value": 1.0}), (play, {"label": "pwned"}),
                          (gamma, {"sync_cb": None})):
        client.update(uuid, **updates)
    client.wait_told("only a control's value")
    # everyone's panel still works: the watcher plays, pauses, moves γ and resets
    was = viewer.playing
    watcher.update(watcher.uuid_of("Pause") or watcher.uuid_of("Play"), value=True)
    watcher.wait_for(lambda: viewer.playing != was, 10, "Play/Pause to work")
    watcher.update(watcher.uuid_starting("γ"), value=2.5)
    watcher.wait_for(lambda: lookup_param(viewer.scene, "water.gamma") == pytest.approx(2.5), 10, "γ to work")
    viewer.requests.play(True)
    time.sleep(1.0)
    t0 = viewer.sim.time
    watcher.update(watcher.uuid_of("Reset"), value=True)
    watcher.wait_for(lambda: viewer.sim.time < t0, 10, "Reset to work")
    still_served(viewer, client, watcher)


@pytest.mark.parametrize("label, value", [
    ("Seed", "12"), ("Seed", [1, 2]),
    ("γ", "abc"), ("γ", [1.0, 2.0]), ("γ", True), ("γ", {"a": 1}), ("γ", None),
    ("Auto dt", 1), ("Auto dt", "yes"),
    ("Scene", 3), ("Scene", ["channel-u"]), ("Scene", "x" * 10_000),
])
def test_a_value_of_the_wrong_kind_is_refused_and_shown_back(viewer, client, watcher, label, value):
    uuid = client.uuid_starting(label)
    before = client.value_of(uuid)
    client.update(uuid, value=value)
    client.wait_told("is not a value for this control")
    client.wait_for(lambda: client.value_of(uuid) == before, 10, "the sender's control shown its value again")
    assert watcher.value_of(watcher.uuid_starting(label)) == before
    still_served(viewer, client, watcher)
    assert watcher.close_code is None  # no 1011: nothing unencodable reached the others


def test_an_integer_too_big_for_a_browser_is_refused(viewer, client, watcher):
    """viser casts a browser's number to the control's type: 1e30 for an integer control becomes a
    Python int that viser then echoes to every browser and cannot encode, closing them all
    with code 1011 (docs/viser-notes.md §3)."""
    probe = viewer.server.gui.add_number("Integer probe", 7, min=0, step=1)  # flowsim's panel has none now
    uuid = vi.state_of(probe).uuid
    client.wait_uuid("Integer probe"), watcher.wait_uuid("Integer probe")
    before = client.value_of(uuid)
    for value in (1e30, 2**60, float("nan")):
        client.update(uuid, value=value)
    client.wait_told("is not a value for this control")
    client.wait_for(lambda: client.value_of(uuid) == before, 10, "the sender's control shown its value again")
    time.sleep(0.5)
    assert watcher.value_of(uuid) == before and probe.value == 7
    probe.remove()
    still_served(viewer, client, watcher)


def test_a_flood_of_refusals_is_a_few_notifications_and_the_last_is_told(viewer, client, watcher):
    """200 bad values at once: the sender gets NOTES_BURST notifications, then one a NOTE_EVERY_S
    at most, not 200. Before: a refusal past the burst was told only with the sender's next one,
    so the last of a flood (or a sixth bad value in a second) was never told at all."""
    uuid = client.uuid_starting("γ")
    since = len(client.notifications)
    t0 = time.monotonic()
    for k in range(200):
        client.update(uuid, value=f"abc{k}")
    client.wait_told("abc199", timeout=10)
    with client.lock:
        notes = client.notifications[since:]
    elapsed = time.monotonic() - t0
    assert len(notes) <= NOTES_BURST + elapsed / NOTE_EVERY_S + 1, len(notes)
    last = notes[-1]
    assert "abc199" in last["body"] and "more since" in last["body"], last  # the latest, and the count
    assert not watcher.told("abc")
    still_served(viewer, client, watcher)


def test_unknown_controls_malformed_and_unused_messages_are_dropped(viewer, client, watcher):
    client.update("0" * 36, value=1.0)  # no such control
    client.send("GuiUpdateMessage", uuid=["not", "a", "uuid"], updates=[1, 2])  # fields of the wrong type
    client.send("GuiFormDirtyMessage", uuid=client.uuid_of("Reset"))  # viser rebroadcasts it as sent
    client.send("NoSuchMessage")  # viser's decoder fails (before: it closed this browser's connection, 1011)
    client.send("ViewerCameraMessage", wxyz="abcd", position=None)  # fields it cannot cast: the same
    client.send_raw(b"\xc1 not msgpack")
    time.sleep(0.5)
    still_served(viewer, client, watcher)  # the sender too: its bad messages are dropped, logged
    assert sum("malformed" in what for _, what in viewer.guard.refused[-5:]) >= 3


# -- 8: memory a browser can fill --------------------------------------------------------------------


def held(v: Viewer) -> int:
    """Uploads viser holds parts of (the shared panel's, and every browser's own panel's)."""
    apis = [v.server.gui] + [c.gui for c in v.server.get_clients().values()]
    return sum(vi.held_uploads(api) for api in apis)


def test_an_upload_over_the_cap_is_refused_as_it_is_announced(viewer, client, watcher):
    size = 84 + 50 * 2_000_000  # a binary STL of 2 million triangles: 100 MB
    client.start_upload(UPLOAD, "big.stl", size)
    client.wait_told("Upload refused")
    assert held(viewer) == 0
    still_served(viewer, client, watcher)


def test_an_upload_bigger_than_announced_is_refused_as_it_streams(viewer, client, watcher):
    transfer = client.start_upload(UPLOAD, "liar.stl", 1000, parts=1)  # 1000 bytes, it says
    client.send_part(transfer, 0, bytes(8 * PART_BYTES))  # viser kept any part until the last
    client.wait_told("bigger than")
    assert held(viewer) == 0
    client.send_part(transfer, 0, bytes(PART_BYTES))  # again: of no transfer now
    time.sleep(0.3)
    assert held(viewer) == 0
    still_served(viewer, client, watcher)


def test_uploads_in_tiny_parts_or_too_many_are_refused(viewer, client, watcher):
    client.start_upload(UPLOAD, "dust.stl", 10 * 2**20, parts=10 * 2**20)  # a part a byte: a dict of 10 M entries
    client.wait_told("parts")
    first = client.start_upload(UPLOAD, "one.stl", 2 * 2**20)
    client.send_part(first, 0, bytes(PART_BYTES))
    client.start_upload(UPLOAD, "two.stl", 2 * 2**20)  # a second at once from the same browser
    client.wait_told("still in progress")
    assert held(viewer) == 1
    client.close()
    watcher.wait_for(lambda: held(viewer) == 0, 10, "the departed browser's upload freed")
    still_served(viewer, watcher)


def test_a_departed_browser_frees_its_upload_camera_message_or_not(viewer, watcher):
    """A websocket that never sends a camera message is not a client to viser, which frees its
    uploads only for clients: unguarded, 394 -> 691 MB over three cycles (docs/viser-notes.md §5)."""
    button = watcher.wait_uuid(UPLOAD)
    grown = []
    for _ in range(4):  # the first warms the allocators (the clients are in this process too)
        start = rss_mb()
        quiet = [HostileClient(viewer.port, camera=False) for _ in range(4)]
        try:
            for c in quiet:
                transfer = c.start_upload(button, "partial.stl", 30 * 2**20)
                for i in range(20):  # 10 MiB of 30, then gone
                    c.send_part(transfer, i, os.urandom(PART_BYTES), source=button)
            watcher.wait_for(lambda: held(viewer) == 4, 20, "four partial uploads held")
        finally:
            for c in quiet:
                c.close()
        watcher.wait_for(lambda: held(viewer) == 0, 10, "the partial uploads freed")
        grown.append(rss_mb() - start)
    assert sum(grown[1:]) < 40, grown  # 3 x 40 MiB held for ever before
    still_served(viewer, watcher)


def test_a_finished_upload_leaves_no_acknowledgements_behind(viewer, client, watcher):
    """viser acknowledges each part in the shared buffer, which keeps them for ever and replays
    them to every new browser."""
    mesh = (viewer.mesh_choices() or [None])[0]
    from flowsim_core.scenes import assets_root

    data = (assets_root() / "meshes" / mesh).read_bytes()
    client.upload(UPLOAD, mesh, data)
    client.wait_for(lambda: held(viewer) == 0, 20, "the upload taken")
    time.sleep(0.5)
    buffer = vi.broadcast_buffer(viewer.server)
    acks = [m for m in list(buffer.message_from_id.values()) if type(m).__name__ == "FileTransferPartAck"]
    assert acks == []
    still_served(viewer, client, watcher)


def ply_of(faces: int) -> bytes:
    """A binary PLY of `faces` triangles (a fan over a grid of vertices)."""
    n = max(3, faces // 2 + 2)
    vertices = np.random.default_rng(0).random((n, 3), dtype=np.float32)
    tri = np.zeros(faces, dtype=[("n", "u1"), ("v", "<i4", (3,))])
    tri["n"] = 3
    idx = np.arange(faces, dtype=np.int64)
    tri["v"] = np.stack([idx % n, (idx + 1) % n, (idx + 2) % n], axis=1)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n"
              f"property float z\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n")
    return header.encode() + vertices.tobytes() + tri.tobytes()


def test_a_2_million_triangle_upload_is_refused_while_frames_flow(viewer, client, watcher):
    """Held before the guard, and still: a mesh too big is refused, and the other browser keeps
    getting frames meanwhile."""
    data = ply_of(2_000_000)  # 38 MB: under the upload cap, over MAX_FACES
    frames = watcher.frames
    t0 = time.monotonic()
    client.upload(UPLOAD, "huge.ply", data)
    client.wait_told("faces", timeout=120)
    seconds = time.monotonic() - t0
    assert watcher.frames - frames >= 2, (watcher.frames - frames, seconds)
    assert held(viewer) == 0 and all(o.label != "huge.ply" for o in viewer.obstacle_list())
    still_served(viewer, client, watcher)


@pytest.fixture(scope="module")
def huge_glb() -> bytes:
    """A GLB of 2 million triangles (36 MB): under the upload cap, ten times MAX_FACES."""
    import trimesh

    faces = 2_000_000
    n = faces // 2 + 2
    vertices = np.random.default_rng(0).random((n, 3)).astype(np.float32)
    idx = np.arange(faces, dtype=np.int64)
    tri = np.stack([idx % n, (idx + 1) % n, (idx + 2) % n], axis=1)
    return trimesh.Trimesh(vertices, tri, process=False).export(file_type="glb")


def mesh_refusals(v: Viewer) -> int:
    return sum(1 for line in list(v.log) if line.startswith("mesh rejected") and "MAX_FACES" in line)


def test_ten_refused_2_million_triangle_glbs_leave_memory_where_it_was(viewer, client, watcher, huge_glb):
    """trimesh builds the whole mesh before its faces can be counted: ten such uploads, built,
    take the server from ~230 MB to 1.5 GB for good. The faces are counted from the GLB's JSON,
    before anything is built, and the frames keep coming meanwhile."""
    viewer.requests.play(True)
    watcher.wait_frames(5)
    frames, t0 = watcher.frames, time.monotonic()
    time.sleep(3.0)
    idle_rate = (watcher.frames - frames) / (time.monotonic() - t0)
    start, refused = rss_mb(), mesh_refusals(viewer)
    frames, t0 = watcher.frames, time.monotonic()
    arrivals, done = [t0], threading.Event()  # when the watcher's frame count last went up

    def sample():
        seen = watcher.frames
        while not done.wait(0.05):
            if watcher.frames != seen:
                seen = watcher.frames
                arrivals.append(time.monotonic())

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        for i in range(10):
            client.upload(UPLOAD, "huge.glb", huge_glb)
            client.wait_for(lambda n=refused + i + 1: mesh_refusals(viewer) >= n, 120, f"upload {i + 1} refused")
    finally:
        done.set()
        sampler.join(5)
    seconds = time.monotonic() - t0
    rate, gap = (watcher.frames - frames) / seconds, max(np.diff(arrivals + [time.monotonic()]))
    grown = rss_mb() - start
    assert grown < 150, (start, grown)  # 36 MB arrives and leaves ten times; building one keeps ~270 MB
    # the watcher's frames keep coming throughout: 13 a second against 15 before the uploads on an
    # idle machine, 5 against 13 with five other jobs on its two cores (this test's client encodes
    # the 360 MB it sends in the viewer's own process), the longest wait 0.8 s; 2 s is the bound
    assert gap < 2.0, (gap, rate, idle_rate, seconds)
    assert held(viewer) == 0 and all(o.label != "huge.glb" for o in viewer.obstacle_list())
    still_served(viewer, client, watcher)


@pytest.fixture(scope="module")
def huge_png():
    return png_header(6000, 6000)  # 140 kB on the wire, 144 MB decoded


def test_a_snapshot_reply_of_too_many_pixels_is_refused_before_it_is_decoded(viewer, watcher, huge_png):
    """viser decodes the browser's PNG whatever its size: 140 kB of 6000 x 6000 takes the server
    to 1.16 GB (docs/viser-notes.md §6)."""
    before = set(viewer.out_dir.glob("*.png"))
    with HostileClient(viewer.port, render=huge_png) as c:
        c.camera(image_width=6000, image_height=6000)  # and its view, it says, is that big
        start = rss_mb()
        click_capture(c, "Snapshot")
        c.wait_told("Snapshot refused")
        c.wait_told("Snapshot failed")
        assert rss_mb() - start < 100
        (request,) = c.render_requests
        assert request["width"] * request["height"] <= capture.MAX_SNAPSHOT_PIXELS  # asked for no more
    assert set(viewer.out_dir.glob("*.png")) == before
    still_served(viewer, watcher)


@pytest.mark.parametrize("payload", [b"", b"not an image", b"GIF89a" + bytes(100)])
def test_a_snapshot_reply_that_is_not_a_png_is_refused(viewer, watcher, payload):
    with HostileClient(viewer.port, render=payload) as c:
        click_capture(c, "Snapshot")
        c.wait_told("Snapshot failed")
    still_served(viewer, watcher)


def test_an_honest_snapshot_is_saved(viewer, watcher):
    with HostileClient(viewer.port, render=lambda m: png_header(m["width"], m["height"])) as c:
        click_capture(c, "Snapshot")
        c.wait_told("Snapshot saved")


def test_a_recording_stops_itself_at_its_size_cap(viewer, watcher, monkeypatch):
    monkeypatch.setattr(capture, "MAX_RECORDING_BYTES", 200_000)
    viewer.requests.play(True)
    before = set(viewer.out_dir.glob("*.viser"))
    with HostileClient(viewer.port) as c:
        click_capture(c, "Record")
        c.wait_told("Recording stopped", timeout=30)
        c.wait_told("Recording saved", timeout=30)
        assert not viewer.recording
    (path,) = set(viewer.out_dir.glob("*.viser")) - before
    assert path.stat().st_size > 0
    still_served(viewer, watcher)


def test_a_recording_stops_itself_at_its_length_cap(viewer, watcher, monkeypatch):
    monkeypatch.setattr(capture, "MAX_RECORDING_SECONDS", 1.0)
    viewer.requests.play(True)
    with HostileClient(viewer.port) as c:
        click_capture(c, "Record")
        c.wait_told("Recording stopped", timeout=30)
        assert c.told("minutes")
        c.wait_for(lambda: not viewer.recording, 10, "the recording stopped")
    still_served(viewer, watcher)


def test_the_caps_size_a_snapshot_and_read_a_png_header():
    assert capture.snapshot_size(640, 480) == (640, 480)
    w, h = capture.snapshot_size(6000, 6000)
    assert w * h <= capture.MAX_SNAPSHOT_PIXELS and abs(w - h) <= 1
    assert capture.snapshot_size(-5, 10**12)[0] == 1
    assert png_size(png_header(7, 5)) == (7, 5)
    assert png_size(b"\x89PNG\r\n\x1a\n" + bytes(40)) is None
    ihdr = png_header(2, 2)
    actl = struct.pack(">I", 8) + b"acTL" + bytes(8) + bytes(4)
    assert png_size(ihdr[:33] + actl + ihdr[33:]) is None  # an animation: every frame would be decoded


# -- 10: the websocket's origin ----------------------------------------------------------------------


def test_a_page_of_another_origin_cannot_connect(viewer, watcher):
    with HostileClient(viewer.port, origin="http://evil.example") as c:
        c.wait_for(lambda: c.closed, 15, "the connection closed")
        assert c.close_code == 1008 and c.frames == 0
    with HostileClient(viewer.port, origin="null") as c:  # a file:// page or a sandboxed frame
        c.wait_for(lambda: c.closed, 15, "the connection closed")
    for origin in (f"http://127.0.0.1:{viewer.port}", f"http://localhost:{viewer.port}", None):
        with HostileClient(viewer.port, origin=origin) as c:
            c.wait_frames(1)
            assert not c.closed
    still_served(viewer, watcher)


def test_the_origin_check_holds_from_the_server_s_first_connection(tmp_path, monkeypatch):
    """viser starts serving inside ViserServer(), before flowsim's guard is installed. Before: a
    page of another origin that connected in that window (a tab retrying, as viser's client does)
    was never checked, and stayed. Now it waits at the guard's gate, then is closed like any other.
    The window is held open here: the page connects from inside install(), before it runs."""
    from flowsim_app.viewer.browser_gate import BrowserGate

    pages = []
    install = BrowserGate.install

    def late_install(self):
        pages.append(HostileClient(self.server.get_port(), origin="http://evil.example", camera=False))
        time.sleep(0.5)
        return install(self)

    monkeypatch.setattr(BrowserGate, "install", late_install)
    v = start_viewer(tmp_path, playing=False)
    try:
        (page,) = pages
        page.wait_for(lambda: page.closed, 15, "the early page closed")
        assert page.close_code == 1008 and page.frames == 0
        assert not any("installed after the server started" in line for line in v.log)
        with HostileClient(v.port, origin=f"http://127.0.0.1:{v.port}") as own:  # the server's own page still is
            own.wait_uuid("Reset")
    finally:
        for page in pages:
            page.close()
        v.stop()


def test_allow_origin_lets_a_named_page_in(tmp_path):
    v = start_viewer(tmp_path, allow_origins=("https://classroom.example",), playing=False)
    try:
        with HostileClient(v.port, origin="https://classroom.example") as c:
            c.wait_uuid("Reset")
            assert not c.closed
        with HostileClient(v.port, origin=f"http://127.0.0.1:{v.port + 1}") as c:  # another port is another origin
            c.wait_for(lambda: c.closed, 15, "the connection closed")
    finally:
        v.stop()


def test_the_allowed_origins_are_this_server_s_own():
    own = allowed_origins("127.0.0.1", 8080)
    assert {"http://127.0.0.1:8080", "http://localhost:8080", "http://[::1]:8080"} <= own
    assert "http://127.0.0.1:8081" not in own and "http://evil.example" not in own
    assert "http://192.168.1.20:9000" in allowed_origins("192.168.1.20", 9000)
    assert "https://a.example" in allowed_origins("127.0.0.1", 1, ["HTTPS://A.example/"])
    # a page served at an address of this machine's (bound to every interface): its Origin is its Host
    assert same_address_origin("http://192.168.1.20:9000", "192.168.1.20:9000", 9000)
    assert same_address_origin("http://[fe80::1]:9000", "[fe80::1]:9000", 9000)
    assert not same_address_origin("http://evil.example:9000", "evil.example:9000", 9000)  # a name: rebinding
    assert not same_address_origin("http://192.168.1.20:9000", "192.168.1.21:9000", 9000)
    assert not same_address_origin("http://192.168.1.20:9001", "192.168.1.20:9001", 9000)
    with pytest.raises(SystemExit) as exit_:
        viewer_main(["--allow-origin", "not an origin"])
    assert exit_.value.code == 2


# -- 11: the presenter token -------------------------------------------------------------------------


@pytest.fixture(scope="class")
def classroom(tmp_path_factory):
    """Presenter mode; stopped once its tests ran (two viewers at once share two cores)."""
    v = start_viewer(tmp_path_factory.mktemp("presenter"), presenter_token="s3cret")
    yield v
    v.stop()


def panels_of(v: Viewer, c: HostileClient) -> int:
    cid = client_id(v, c)
    return sum(1 for p in v.controls if p.client is not None and p.client.client_id == cid)


def client_id(v: Viewer, c: HostileClient) -> int | None:
    """The server's id of the browser `c` (matched on the websocket's local port)."""
    port = c.ws.socket.getsockname()[1]
    for cid, conn in vi.live_connections(v.server).items():
        if conn.remote_address[1] == port:
            return cid
    return None


def test_the_token_gate_counts_wrong_tries_per_browser_and_in_all():
    now = [0.0]
    gate = token_rules.TokenGate("right", clock=lambda: now[0])
    for _ in range(token_rules.TOKEN_TRIES - 1):
        assert gate.attempt(1, "wrong")[0] == "wrong"
    assert gate.attempt(1, "wrong")[0] == "locked now"
    assert gate.attempt(1, "right")[0] == "locked"  # the right token too, while locked
    assert gate.attempt(2, "right")[0] == "ok"  # another browser is not held back
    now[0] += token_rules.TOKEN_LOCKOUT_S + 1
    assert gate.attempt(1, "right")[0] == "ok"
    verdicts = [gate.attempt(100 + i, "wrong")[0] for i in range(40)]  # a new websocket per guess
    assert "locked now" in verdicts and verdicts[-1] == "locked"
    assert gate.attempt(999, "right")[0] == "locked"


class TestPresenterMode:
    """A presenter token: the watchers' token field, and a watcher's forged controls."""

    def test_token_guesses_are_limited_and_the_presenter_is_told(self, classroom):
        v = classroom
        with HostileClient(v.port, "/presenter/s3cret") as presenter, HostileClient(v.port) as guesser:
            presenter.wait_told("controls unlocked")
            field, button = guesser.wait_uuid("Presenter token"), guesser.wait_uuid("Unlock controls")
            t0 = time.monotonic()
            for i in range(200):  # 2,000 wrong guesses took 0.4 s before, and the right one then unlocked
                guesser.update(field, value=f"guess{i}")
                guesser.update(button, value=True)
            guesser.update(field, value="s3cret")
            guesser.update(button, value=True)
            guesser.wait_told("too many wrong tokens")
            presenter.wait_told("too many wrong tries")
            time.sleep(1.5)  # the field's settle time and more
            assert panels_of(v, guesser) == 0
            assert time.monotonic() - t0 < token_rules.TOKEN_LOCKOUT_S
            still_served(v, presenter)

    def test_a_burst_of_unlocks_gives_one_panel(self, classroom):
        """The token and a dozen clicks in one burst gave one browser up to 4 panels: viser's pool
        runs the clicks at once (with flowsim-viewer's switch interval, 1 ms)."""
        v, interval = classroom, sys.getswitchinterval()
        sys.setswitchinterval(1e-3)
        try:
            for _ in range(6):
                with HostileClient(v.port) as c:
                    field, button = c.wait_uuid("Presenter token"), c.wait_uuid("Unlock controls")
                    c.update(field, value="s3cret")
                    for _ in range(12):
                        c.update(button, value=True)
                    c.wait_told("controls unlocked")
                    time.sleep(1.5)
                    assert panels_of(v, c) == 1
        finally:
            sys.setswitchinterval(interval)

    def test_the_token_is_compared_in_constant_time(self, classroom, monkeypatch):
        compared = []
        real = hmac.compare_digest

        def spy(a, b):
            compared.append((len(a), len(b)))
            return real(a, b)

        monkeypatch.setattr(hmac, "compare_digest", spy)
        with HostileClient(classroom.port, "/presenter/x") as c:
            c.wait_told("Wrong token")
        assert compared and all(a == b == 32 for a, b in compared)  # digests: not even the length shows

    def test_a_watcher_s_forged_controls_fail(self, classroom):
        """viser routes each browser's GUI and gizmo messages to its own handles only: a watcher
        that knows the presenter's controls (their uuids, the gizmo's name and scope) moves nothing."""
        v = classroom
        with HostileClient(v.port, "/presenter/s3cret") as presenter, HostileClient(v.port) as watcher:
            presenter.wait_told("controls unlocked")
            gamma, play = presenter.uuid_starting("γ"), presenter.uuid_of("Pause") or presenter.uuid_of("Play")
            upload = presenter.wait_uuid(UPLOAD)
            presenter.wait_for(lambda: any(n.startswith("/gizmos/") for n in presenter.nodes), 20, "a gizmo")
            gizmo = next(m for n, m in presenter.nodes.items() if n.startswith("/gizmos/"))
            obstacles, g0, playing = poses(v), lookup_param(v.scene, "water.gamma"), v.playing
            watcher.update(gamma, value=g0 + 1.0)
            watcher.update(play, value=True)
            transfer = watcher.start_upload(upload, "forged.stl", 100)
            watcher.send_part(transfer, 0, bytes(100), source=upload)
            for owner in (gizmo.get("owner", ""), ""):
                watcher.send("TransformControlsUpdateMessage", name=gizmo["name"], wxyz=[0.0, 1.0, 0.0, 0.0],
                             position=[9.0, 9.0, 0.0], owner=owner)
            time.sleep(1.5)
            assert lookup_param(v.scene, "water.gamma") == g0 and v.playing == playing
            assert poses(v) == obstacles and held(v) == 0
            still_served(v, presenter, watcher)


# -- 13: viser's events set from the simulation's threads --------------------------------------------


def test_viser_s_buffer_events_are_set_on_its_event_loop_only(viewer, watcher, monkeypatch):
    """viser sets an asyncio.Event from the thread queueing a message (the stream thread): seen once
    as 'deque mutated during iteration' and a frame lost (docs/viser-notes.md §9)."""
    loop_thread = vi.loop_thread_id(viewer.server)
    events = {id(e) for e in vi.buffer_events(viewer.server)}
    off_loop, on_loop = [], [0]
    real = asyncio.Event.set

    def spy(self):
        if id(self) in events:
            if threading.get_ident() == loop_thread:
                on_loop[0] += 1
            else:
                off_loop.append(threading.current_thread().name)
        return real(self)

    monkeypatch.setattr(asyncio.Event, "set", spy)
    viewer.requests.play(True)
    watcher.wait_frames(10)
    assert off_loop == [] and on_loop[0] > 0


# -- held before the guard, and must keep holding --------------------------------------------------


def poses(v: Viewer) -> list:
    return [(o.uid, o.label, tuple(o.position), tuple(o.wxyz), o.scale) for o in v.obstacle_list()]


def test_fifty_browsers_come_and_go(viewer, watcher):
    """50 browsers connecting and leaving at once for CHURN_S: no error, and the one that stays is
    served throughout."""
    deadline = time.monotonic() + CHURN_S
    logged = len(viewer.log)
    problems, visits = [], [0]
    lock = threading.Lock()

    def browser(seed):
        rng = random.Random(seed)
        while time.monotonic() < deadline:
            try:
                c = HostileClient(viewer.port, camera=rng.random() < 0.7, decode=False)
                time.sleep(rng.uniform(1.0, 4.0))  # ~20 arrivals a second
                if c.closed or c.error:
                    with lock:
                        problems.append((c.close_code, c.error))
                c.close()
                with lock:
                    visits[0] += 1
            except Exception as exc:
                with lock:
                    problems.append(repr(exc))
                time.sleep(0.5)

    threads = [threading.Thread(target=browser, args=(i,), daemon=True) for i in range(50)]
    for t in threads:
        t.start()
    slots = []  # (frames the watcher got, frames the viewer showed) in each 5 s
    while time.monotonic() < deadline:
        frames, shown = watcher.frames, viewer.frames_shown
        time.sleep(min(5.0, max(0.1, deadline - time.monotonic())))
        slots.append((watcher.frames - frames, viewer.frames_shown - shown))
    for t in threads:
        t.join(timeout=30)
    assert not any(t.is_alive() for t in threads)
    assert problems == [] and visits[0] >= 100, (problems[:5], visits)
    assert all(got > 0 for got, _ in slots), slots  # the watcher got frames in every 5 s
    watcher.wait_for(lambda: len(vi.client_states(viewer.server)) == 1, 20,
                     "every departed browser gone from viser's state")
    assert len(viewer.server.get_clients()) == 1 and held(viewer) == 0
    errors = [line for line in viewer.log[logged:] if "error" in line.lower() or "Traceback" in line]
    assert errors == []
    still_served(viewer, watcher)


def test_value_fits_follows_viser_s_casts():
    assert value_fits(1.0, 2) and value_fits(1.0, 2.5) and value_fits(1.0, float("nan"))  # ranges: controls.py
    assert not value_fits(1.0, "2") and not value_fits(1.0, True) and not value_fits(1.0, [1.0])
    assert value_fits(3, 4.0) and not value_fits(3, 1e30) and not value_fits(3, float("nan"))
    assert value_fits((0.0, 1.0), [0.5, 2]) and not value_fits((0.0, 1.0), [0.5]) and not value_fits((0.0, 1.0), 1.0)
    assert value_fits(True, False) and not value_fits(True, 1)
    assert value_fits("a", "b") and not value_fits("a", 1) and not value_fits("a", "x" * 10_000)
