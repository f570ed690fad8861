"""Hostile controls (docs/security.md): every value a browser can send through each
control of the panel, sent over viser's websocket protocol by a client that sends whatever it is
told to (tests/hostile/viser_client.py), against a real Viewer on 127.0.0.1, port 0.

Each case asserts that the sender is told, that the running scene is untouched (the same
parameters, its step count still going up, still playing), that every other browser is still
served (frames keep arriving; a browser that connects afterwards is served too), and that nothing
is written outside the output folder. Every test is bounded in time (TEST_SECONDS, by an alarm).

Values of the wrong type (a string, a list or None for a number) are viser's layer's to refuse
(browser_gate.py, tests/hostile/test_server.py): here they must harm nothing. The ranges, and what
each value means, are the panel's and the simulation loop's (controls.py, loop.py): checked here.
"""

from __future__ import annotations

import contextlib
import copy
import math
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from flowsim_app.viewer import Viewer
from flowsim_app.viewer.data import Requester
from tests import viser_internals as vi
from tests.browser import wait_until
from tests.hostile.viser_client import HostileClient, png_header
from tests.test_viewer import TINY
from tests.test_viewer_surface import TANK

TEST_SECONDS = 120  # the longest any test here may take

# the viewer tests' tiny channel, with an obstacle for the gizmo and scale cases
SCENE = TINY.replace('name = "tiny"', 'name = "hostile"') + """
[[obstacle]]
mesh = "meshes/cylinder.stl"
translate = [0.2, 0.0]
scale = 0.05
"""

# every number control of that scene's panel
SLIDERS = ("α pressure (m³/s²)", "β viscosity (per clock)", "R perception (m)", "γ weight decay (1)",
           "|g| gravity (m/s²)", "g direction (° from −y)", "dt time step (s)", "water budget (particles)")
NUMBERS = ("Seed", *SLIDERS, "Trail length (frames)", "Point size (× spacing)", "Scale (×)")
# numbers that reach the viewer's callbacks and that it must refuse, each telling its sender
BAD_NUMBERS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 1e308)
# values of the wrong type, or ints past 2**53: viser's layer refuses them (browser_gate.py), or
# viser's cast turns them into one of the above or drops them; either way they must harm nothing
WRONG_TYPES = ("1e999", "nan", "abc", [1.0, 2.0], None, {"value": 1}, 2**64 - 1, -(2**63))


@pytest.fixture(autouse=True)
def _bounded():
    """Fail a test that runs past TEST_SECONDS rather than hang the suite."""
    def expire(signum, frame):
        raise TimeoutError(f"the test ran past {TEST_SECONDS} s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(TEST_SECONDS)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def places(tmp_path_factory):
    """The scene file (in a folder of its own, where a rogue file name could land) and the output
    folder."""
    root = tmp_path_factory.mktemp("hostile")
    scene = root / "scenes" / "hostile.toml"
    scene.parent.mkdir()
    scene.write_text(SCENE)
    out = root / "out"
    out.mkdir()
    return root, scene, out


@pytest.fixture(scope="module")
def viewer(places):
    _, scene, out = places
    messages: list[str] = []
    v = Viewer(str(scene), port=0, out_dir=out, log=messages.append, sim_threads=1, fps=20)
    v.messages = messages
    v.start()
    v.wait_ready(120)
    yield v
    v.stop()


@pytest.fixture(scope="module")
def hostile(viewer):
    with HostileClient(viewer.port) as c:
        c.wait_uuid("Remove obstacle")
        yield c


@pytest.fixture(scope="module")
def watcher(viewer):
    with HostileClient(viewer.port) as c:
        c.wait_uuid("Remove obstacle")
        yield c


@pytest.fixture(autouse=True)
def _playing(request):
    """Each test starts with the scene playing (a test that pauses it plays it again)."""
    yield
    if "viewer" in request.fixturenames:
        v = request.getfixturevalue("viewer")
        v.requests.play(True)
        wait_until(lambda: v.playing, 10, "playing again")


# ------------------------------------------------------------------------------------------------
# helpers


def value_of(client: HostileClient, label: str):
    uuid = client.wait_uuid(label)
    with client.lock:
        return client.elements[uuid]["value"]


def labels(client: HostileClient) -> list[str]:
    with client.lock:
        return [e["label"] for e in client.elements.values()]


def notes_since(client: HostileClient, mark: int) -> list[dict]:
    with client.lock:
        return list(client.notifications[mark:])


def mark(client: HostileClient) -> int:
    with client.lock:
        return len(client.notifications)


def wait_refused(client: HostileClient, since: int, count: int = 1, timeout: float = 20.0) -> list[dict]:
    """Until `count` "Refused" notifications came after `since`; returns them."""
    def refused():
        return [n for n in notes_since(client, since) if n.get("title") == "Refused"]

    client.wait_for(lambda: len(refused()) >= count, timeout,
                    f"{count} refusals (got {[n.get('title') for n in notes_since(client, since)]})")
    return refused()


def state(viewer) -> dict:
    """What a refused request must leave as it was."""
    return {"raw": copy.deepcopy(viewer.scene.raw), "seed": viewer.sim.seed, "gen": viewer.info.gen,
            "display": copy.copy(viewer.display),
            "obstacles": [(o.uid, o.position, o.wxyz, o.scale) for o in viewer.obstacle_list()]}


def assert_unharmed(viewer, before: dict, *clients: HostileClient) -> None:
    """The scene runs on as it was, and every browser (and a new one) is still served."""
    assert viewer.playing
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 2, 20, "steps going on")
    now = state(viewer)
    assert now["raw"] == before["raw"] and now["seed"] == before["seed"] and now["gen"] == before["gen"]
    assert now["display"] == before["display"]
    assert [o[0] for o in now["obstacles"]] == [o[0] for o in before["obstacles"]]
    for (_, p0, q0, s0), (_, p1, q1, s1) in zip(before["obstacles"], now["obstacles"]):
        assert np.allclose(p0, p1) and np.allclose(q0, q1) and s0 == pytest.approx(s1)
    for c in clients:
        assert not c.closed and c.error is None, (c.close_code, c.error)
        c.wait_frames(2, 20)
        assert value_of(c, "Pause") is not None and "Pause" in labels(c) and "Play" not in labels(c)
    with HostileClient(viewer.port) as late:  # a browser arriving now is served too
        late.wait_frames(2, 30)
        assert not late.closed and late.error is None


def outside_files(root: Path, out: Path, scene: Path) -> list[Path]:
    """Files under `root` that are neither the scene's nor in the output folder."""
    return [p for p in root.rglob("*") if p.is_file() and out not in p.parents and p != scene]


# ------------------------------------------------------------------------------------------------
# item 1, in the viewer: a step that never ends


@pytest.mark.parametrize("key, value, why", [
    ("water.gravity", [0.0, -1e300], "1e+300 is outside"), ("water.gravity", [1e308, 1e308], "1e+308 is outside"),
    ("water.emitter.0.velocity", [1e300, 0.0], "1e+300 is outside"),
    ("water.gravity", [0.0, -1e6], "water.gravity: |gravity|"),  # within what any setting may be: the Spec's bound
    ("water.emitter.0.velocity", [1e4, 0.0], "speed limit"),  # in range, but it would cross the domain in a step
])
def test_a_setting_that_hung_the_step_is_refused_and_reset_still_works(viewer, hostile, watcher, key, value, why):
    """Before: gravity 1e300 or an emitter at 1e300 m/s (sent past the sliders) made the collision
    tracing loop for ever: the simulation thread froze, and Reset and scene switches were ignored.
    Each is refused, to its sender only: a value past any setting's by the loop's first check, the
    rest by the scene's own bounds (by name), as a TOML file's would be."""
    before, since = state(viewer), mark(hostile)
    viewer.requests.param(key, value, Requester(None, sender(viewer)))
    def told():
        return [n for n in notes_since(hostile, since) if why in n.get("body", "") and "refused" in n.get("title", "").lower()]

    hostile.wait_for(lambda: told(), 20, f"a refusal saying {why!r}")
    assert_unharmed(viewer, before, hostile, watcher)
    gen, t = viewer.info.gen, viewer.sim.time
    hostile.click("Reset")
    wait_until(lambda: viewer.sim.time < t, 20, "Reset to work")
    assert viewer.info.gen == gen and not watcher.told(why)


# ------------------------------------------------------------------------------------------------
# item 2: one browser cuts off everyone


def test_a_huge_seed_cuts_off_no_one(viewer, hostile, watcher):
    """Before: viser cast 1e30 to the Seed field's int, echoed it to every other browser and could
    not encode it: each was closed with code 1011, and so was every browser that came after."""
    before, since = state(viewer), mark(hostile)
    seed = value_of(watcher, "Seed")
    hostile.set_value("Seed", 1e30)
    time.sleep(1.0)
    assert_unharmed(viewer, before, hostile, watcher)  # before: the watcher and a late browser closed, 1011
    body = wait_refused(hostile, since)[0]["body"]
    assert "Seed" in body and "1e+30" in body
    watcher.wait_for(lambda: value_of(watcher, "Seed") == seed, 10, "the watcher's Seed back")
    hostile.wait_for(lambda: value_of(hostile, "Seed") == seed, 10, "the sender's Seed back")
    assert not any(n.get("title") == "Refused" for n in notes_since(watcher, 0))  # told: the sender only


@pytest.mark.parametrize("label", NUMBERS)
def test_every_number_refuses_what_it_cannot_take(viewer, hostile, watcher, label):
    before, since, count = state(viewer), mark(hostile), viewer.guard.refusal_count
    shown = value_of(watcher, label)
    for bad in BAD_NUMBERS:
        hostile.set_value(label, bad)

    def refused_here():  # the guard's log of refusals since `count`, for this control
        new = viewer.guard.refusal_count - count
        return [what for _, what in (viewer.guard.refused[-new:] if new else []) if what.startswith(f"Refused: {label}:")]

    wait_until(lambda: len(refused_here()) >= len(BAD_NUMBERS), 20, f"{len(BAD_NUMBERS)} refusals of {label}")
    # and its sender is told: at once, or (past the notes' burst) a second later with a count of the rest
    hostile.wait_for(lambda: any(n.get("title") == "Refused" and str(n.get("body")).startswith(f"{label}:")
                                 for n in notes_since(hostile, since)), 20, f"a note of {label}'s refusal")
    for bad in WRONG_TYPES:
        hostile.set_value(label, bad)
    time.sleep(0.3)
    watcher.wait_for(lambda: value_of(watcher, label) == pytest.approx(shown), 10, f"{label} shown back")
    assert_unharmed(viewer, before, hostile, watcher)


@pytest.mark.parametrize("label", (*SLIDERS, "Trail length (frames)", "Point size (× spacing)", "Scale (×)"))
def test_a_slider_refuses_values_past_its_ends(viewer, hostile, watcher, label):
    """Finite values the widget would never send: below its minimum, above its maximum."""
    uuid = hostile.wait_uuid(label)
    with hostile.lock:
        props = hostile.elements[uuid]["props"]
    lo, hi = float(props["min"]), float(props["max"])
    before, since = state(viewer), mark(hostile)
    for bad in (hi + (hi - lo), lo - (hi - lo) - 1.0):
        hostile.set_value(label, bad)
        wait_refused(hostile, since)
        since = mark(hostile)
    assert_unharmed(viewer, before, hostile, watcher)


def test_a_fraction_for_a_whole_number_is_refused(viewer, hostile, watcher):
    before, since = state(viewer), mark(hostile)
    for label in ("Seed", "water budget (particles)", "Trail length (frames)"):
        hostile.set_value(label, float(value_of(hostile, label)) + 0.5)
        assert "whole number" in wait_refused(hostile, since)[0]["body"]
        since = mark(hostile)
    assert_unharmed(viewer, before, hostile, watcher)


@pytest.mark.parametrize("label, bad", [
    ("Scene", "no-such-scene"), ("Scene", "../../etc/passwd"), ("Quality", "ultra"), ("Water method", "evil"),
    ("Mesh", "none.stl"), ("Obstacle", "99: fake"), ("Obstacle", "(none)"),
])
def test_every_dropdown_refuses_a_value_not_among_its_options(viewer, hostile, watcher, label, bad):
    if hostile.uuid_of(label) is None:
        pytest.skip(f"no {label} dropdown for this scene")
    before, since = state(viewer), mark(hostile)
    shown = value_of(watcher, label)
    hostile.set_value(label, bad)
    assert "not one of the choices" in wait_refused(hostile, since)[0]["body"]
    watcher.wait_for(lambda: value_of(watcher, label) == shown, 10, f"{label} shown back")
    assert_unharmed(viewer, before, hostile, watcher)


def refused_after(viewer, client: HostileClient, send) -> None:
    """`send()`, then until it was refused: by viser's layer (its log of refusals grew; it tells the
    sender at most a few times a second) or by the panel (the sender was told)."""
    count, since = len(viewer.guard.refused), mark(client)
    send()
    wait_until(lambda: len(viewer.guard.refused) > count or notes_since(client, since), 20, "a refusal")


@contextlib.contextmanager
def echoes(holders):
    """What viser echoes to the other browsers for each of `holders` (viser's state of a control or
    of a gizmo, whose `sync_cb` is that echo): a list per holder, of the values it was called with.
    Internal on purpose: the echo and its put-back may leave in one window, so that a browser never
    shows the difference; this is what reaches the wire when they do not."""
    seen, old = [[] for _ in holders], [h.sync_cb for h in holders]
    for h, log, cb in zip(holders, seen, old):
        def spy(client_id, state, log=log, cb=cb):
            log.append(copy.deepcopy(state) if isinstance(state, dict) else
                       (list(map(float, vi.state_of(state).position)), list(map(float, vi.state_of(state).wxyz))))
            return cb(client_id, state)
        h.sync_cb = spy
    try:
        yield seen
    finally:
        for h, cb in zip(holders, old):
            h.sync_cb = cb


def test_a_refused_value_never_reaches_another_browser(viewer, hostile, watcher):
    """Before: viser set the value and echoed it to every other browser before the panel's
    callback refused it and put it back, so the watcher saw Seed -5, |g| 1e6, Point size 50 or an
    unknown scene for a moment (and a browser arriving then kept it). Now viser's layer applies the
    control's own check first: the value never leaves the server, and only its sender is told."""
    before = state(viewer)
    bad = {"Seed": -5.0, "Point size (× spacing)": 50.0, "Trail length (frames)": 500.0,
           "Scene": "no-such-scene", "Quality": "ultra"}
    for label in SLIDERS:
        uuid = hostile.wait_uuid(label)
        with hostile.lock:
            props = hostile.elements[uuid]["props"]
        bad[label] = float(props["max"]) + 2 * (float(props["max"]) - float(props["min"])) + 1.0
    watched = {label: watcher.wait_uuid(label) for label in bad}
    states = [vi.state_of(vi.gui_handle(viewer.server, uuid)) for uuid in watched.values()]
    with echoes(states) as echoed:
        for label, value in bad.items():
            refused_after(viewer, hostile, lambda: hostile.set_value(label, value))  # noqa: B023 (called at once)
            time.sleep(0.5)  # longer than an echo takes to arrive
        watcher.wait_frames(2)
    assert echoed == [[] for _ in bad], dict(zip(bad, echoed))  # before: each bad value, echoed
    with watcher.lock:
        seen = {label: list(watcher.seen.get(uuid, [])) for label, uuid in watched.items()}
    assert all(bad[label] not in values for label, values in seen.items()), seen
    assert hostile.told("Refused") and not watcher.told("Refused")
    assert_unharmed(viewer, before, hostile, watcher)


@pytest.mark.parametrize("position, wxyz, unseen", [([math.nan, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], None),
                                                    ([1e300, 1e300, 0.0], [1.0, 0.0, 0.0, 0.0], [1e300, 1e300, 0.0]),
                                                    ([0.2, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])])
def test_a_refused_pose_never_reaches_another_browser(viewer, hostile, watcher, position, wxyz, unseen):
    """Before: viser echoed a dragged gizmo's pose to every other browser as it came (a NaN, a
    position 1e300 away), and the put-back followed."""
    before = state(viewer)
    uid = before["obstacles"][0][0]
    name = f"/gizmos/{uid}"
    _, pose_state = vi.gizmo(viewer.server, name)
    with echoes([pose_state]) as echoed:
        refused_after(viewer, hostile,
                      lambda: hostile.send("TransformControlsUpdateMessage", name=name, wxyz=wxyz, position=position))
        time.sleep(0.5)
        watcher.wait_frames(2)
    assert echoed == [[]]  # before: the pose, echoed to the others
    with watcher.lock:
        sent = [list(p) for p in watcher.poses.get(name, [])]
    assert not any(p == unseen or any(isinstance(x, float) and math.isnan(x) for x in p) for p in sent), sent
    assert_unharmed(viewer, before, hostile, watcher)


def test_checkboxes_take_only_true_or_false(viewer, hostile, watcher):
    """viser casts what a checkbox gets with bool(): any value is true or false, and a wrong type
    that way is a plain click. The display is changed, nothing else, and nothing breaks."""
    before = state(viewer)
    for bad in ("false", 5, [0], None):
        hostile.set_value("Walls", bad)
    hostile.set_value("Walls", True)
    time.sleep(0.3)
    assert viewer.display.walls is True
    assert_unharmed(viewer, before, hostile, watcher)


# ------------------------------------------------------------------------------------------------
# item 3: a failure in the simulation thread pauses everyone silently


def test_a_negative_seed_with_reset_is_refused_and_the_scene_runs_on(viewer, hostile, watcher):
    """Before: the Seed field took -1, Reset set it on the simulation, numpy refused it in the
    simulation thread, which paused everyone, the button still saying "Pause"."""
    before, since = state(viewer), mark(hostile)
    hostile.set_value("Seed", -1)
    wait_refused(hostile, since)
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 2, 20, "steps")
    hostile.click("Reset")  # with the seed in force: a reset, and it plays on
    wait_until(lambda: viewer.sim.step_count < steps, 20, "the reset")
    assert viewer.sim.seed == before["seed"]
    since = mark(hostile)
    viewer.requests.reset(-1, Requester(None, sender(viewer)))
    assert "seed" in wait_refused(hostile, since)[0]["body"]
    assert viewer.sim.seed == before["seed"] and viewer.playing
    before = state(viewer)
    assert_unharmed(viewer, before, hostile, watcher)


@pytest.mark.parametrize("bad", (math.nan, 0.0, -1.0, math.inf))
def test_a_bad_obstacle_scale_is_refused(viewer, hostile, watcher, bad):
    """Before: NaN, 0 or -1 reached the obstacle's set_pose in the simulation thread and paused
    everyone."""
    before, since = state(viewer), mark(hostile)
    hostile.set_value("Scale (×)", bad)
    wait_refused(hostile, since)
    uid = before["obstacles"][0][0]
    since = mark(hostile)
    viewer.requests.scale(uid, bad, Requester(None, sender(viewer)))
    wait_refused(hostile, since)
    assert_unharmed(viewer, before, hostile, watcher)


@pytest.mark.parametrize("position, wxyz", [
    ([0.2, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]),  # a zero quaternion
    ([math.nan, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
    ([0.2, 0.0, 0.0], [math.nan, 0.0, 0.0, 1.0]),
    ([0.2, math.inf, 0.0], [1.0, 0.0, 0.0, 0.0]),
    ([1e300, 1e300, 0.0], [1.0, 0.0, 0.0, 0.0]),  # far outside: the obstacle's arithmetic overflows
    ([0.2, 0.0, 0.0], [1e308, 1e308, 0.0, 0.0]),
    ([0.2, 0.0], [1.0, 0.0, 0.0, 0.0]),  # too short
    ([0.2, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),  # too long
])
def test_a_bad_gizmo_pose_is_refused_and_the_gizmo_put_back(viewer, hostile, watcher, position, wxyz):
    """Before: a NaN pose or a zero quaternion raised in the simulation thread and paused everyone."""
    before, since = state(viewer), mark(hostile)
    uid = before["obstacles"][0][0]
    hostile.send("TransformControlsUpdateMessage", name=f"/gizmos/{uid}", wxyz=wxyz, position=position)
    assert f"obstacle {uid}" in wait_refused(hostile, since)[0]["body"]
    assert_unharmed(viewer, before, hostile, watcher)
    since = mark(hostile)  # the same pose through the Commands, as the loop checks again
    viewer.requests.pose(uid, position, wxyz, Requester(None, sender(viewer)))
    wait_refused(hostile, since)
    assert_unharmed(viewer, before, hostile, watcher)


@pytest.mark.parametrize("position, wxyz", [("abc", [1.0, 0.0, 0.0, 0.0]), ([0.2, 0.0, 0.0], "wxyz"),
                                            (None, None), ([[0.2], [0.0], [0.0]], [1.0, 0.0, 0.0, 0.0])])
def test_a_pose_that_is_not_numbers_harms_only_its_sender(viewer, hostile, watcher, position, wxyz):
    """Before: viser itself could not read some of these ("abc": it closed that one browser's
    connection, 1011). viser's layer now refuses them before viser reads them: the sender is told
    and stays connected, the others and the scene are untouched."""
    before = state(viewer)
    uid = before["obstacles"][0][0]
    with HostileClient(viewer.port) as rogue:
        rogue.wait_uuid("Remove obstacle")
        rogue.send("TransformControlsUpdateMessage", name=f"/gizmos/{uid}", wxyz=wxyz, position=position)
        rogue.wait_told("Refused")
        time.sleep(0.3)
        assert not rogue.closed and rogue.error is None, (rogue.close_code, rogue.error)
        rogue.wait_frames(2)
        assert_unharmed(viewer, before, hostile, watcher, rogue)
    since = mark(hostile)
    viewer.requests.pose(uid, position, wxyz, Requester(None, sender(viewer)))  # past viser's layer: the loop refuses
    wait_refused(hostile, since)
    assert_unharmed(viewer, before, hostile, watcher)


def test_a_request_that_raises_is_reported_to_its_sender_and_the_loop_goes_on(viewer, hostile, watcher):
    before, since = state(viewer), mark(hostile)
    client = sender(viewer)

    def boom():
        raise RuntimeError("a request that fails")

    viewer.requests.post("boom", boom, requester=Requester(None, client))  # no request of the panels fails so yet
    hostile.wait_told("a request that fails")
    assert any(n.get("title") == "Request failed" for n in notes_since(hostile, since))
    assert_unharmed(viewer, before, hostile, watcher)


# ------------------------------------------------------------------------------------------------
# item 4: display settings poison later panels


@pytest.mark.parametrize("label, bad", [("Point size (× spacing)", 50.0), ("Trail length (frames)", 500.0)])
def test_a_display_setting_out_of_range_is_refused_and_later_panels_are_whole(viewer, hostile, watcher, places,
                                                                              label, bad):
    """Before: point size 50 or trail length 500 was stored, and every later scene switch built a
    broken panel (23 of 38 controls, no Obstacles or Capture), paused at step 0."""
    _, scene, _ = places
    before, since = state(viewer), mark(hostile)
    hostile.set_value(label, bad)
    wait_refused(hostile, since)
    assert viewer.display == before["display"]
    assert_unharmed(viewer, before, hostile, watcher)
    count = len(labels(hostile))
    gen = viewer.info.gen
    viewer.requests.switch(str(scene), wait=True)  # the operator's scene again: a new panel
    wait_until(lambda: viewer.info.gen == gen + 1, 60, "the switch")
    hostile.wait_for(lambda: {"Capture", "Snapshot", "Remove obstacle"} <= set(labels(hostile))
                     and len(labels(hostile)) == count, 30, "a whole panel")
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 2, 20, "steps after the switch")
    assert viewer.playing


# ------------------------------------------------------------------------------------------------
# item 5: paths chosen by the browser


def test_the_scene_dropdown_loads_no_path(viewer, hostile, watcher, places, tmp_path):
    """Before: any existing .toml path loaded, and showed in everyone's Scene dropdown."""
    root, scene, _ = places
    rogue = tmp_path / "rogue.toml"
    rogue.write_text(SCENE.replace('name = "hostile"', 'name = "rogue"'))
    before, since = state(viewer), mark(hostile)
    for bad in (str(rogue), str(scene.parent / ".." / "scenes" / "hostile.toml"), "../../etc/passwd"):
        hostile.set_value("Scene", bad)
        wait_refused(hostile, since)
        since = mark(hostile)
    client = sender(viewer)
    viewer.requests.switch(str(rogue), Requester(None, client), wait=True)  # past the dropdown: the loop refuses
    assert "not one of the scenes offered" in wait_refused(hostile, since)[0]["body"]
    time.sleep(0.5)
    assert viewer.info.name == "hostile"
    for c in (hostile, watcher):
        uuid = c.wait_uuid("Scene")
        with c.lock:
            assert str(rogue) not in c.elements[uuid]["props"]["options"]
    assert_unharmed(viewer, before, hostile, watcher)


def test_the_mesh_dropdown_loads_no_path_and_says_nothing_of_one(viewer, hostile, watcher, tmp_path):
    """Before: absolute and ../ paths loaded, and the error said whether a path existed."""
    cube = tmp_path / "cube.stl"
    cube.write_bytes(trimesh.creation.box().export(file_type="stl"))
    before = state(viewer)
    client = sender(viewer)
    bodies = []
    for bad in (str(cube), str(tmp_path / "missing.stl"), "../meshes/cylinder.stl", "../../../etc/passwd"):
        since = mark(hostile)
        hostile.set_value("Mesh", bad)  # the dropdown
        wait_refused(hostile, since)
        since = mark(hostile)
        assert viewer.requests.add_asset(bad, client) is None  # past the dropdown: the loop
        body = wait_refused(hostile, since)[0]["body"]
        bodies.append(re.sub(r"^Mesh: .* is not", "Mesh: NAME is not", body))
    assert len(set(bodies)) == 1 and "not one of the shipped meshes" in bodies[0]  # the same, existing or not
    hostile.click("Add mesh")  # the Mesh in force, a shipped one, still adds
    wait_until(lambda: len(viewer.obstacle_list()) == len(before["obstacles"]) + 1, 30, "the shipped mesh")
    viewer.requests.remove(viewer.obstacle_list()[-1].uid)
    wait_until(lambda: len(viewer.obstacle_list()) == len(before["obstacles"]), 30, "it removed")
    assert_unharmed(viewer, state(viewer), hostile, watcher)


def test_a_scene_named_like_a_path_writes_only_into_the_output_folder(viewer, hostile, watcher, places):
    """Before: a scene named ../x wrote its recording and snapshot beside the output folder."""
    root, scene, out = places
    rogue = scene.parent / "dotdot.toml"
    rogue.write_text(SCENE.replace('name = "hostile"', 'name = "../../x"'))
    gen = viewer.info.gen
    viewer.requests.switch(str(rogue), wait=True)  # the operator may load it
    wait_until(lambda: viewer.info.gen == gen + 1, 60, "the scene")
    assert viewer.info.name == "../../x"
    hostile.wait_uuid("Record", "GuiButtonMessage")
    time.sleep(0.5)
    with HostileClient(viewer.port, render=png_header(8, 6)) as painter:
        painter.wait_uuid("Snapshot")
        since = mark(painter)
        painter.click("Record")
        painter.wait_frames(3)
        painter.click("Stop recording")
        painter.wait_told("Recording saved")
        painter.click("Snapshot")
        painter.wait_told("Snapshot saved")
        assert not [n for n in notes_since(painter, since) if n.get("color") == "red"]
    made = sorted(p.name for p in out.iterdir())
    assert any(n.endswith(".viser") for n in made) and any(n.endswith(".png") for n in made)
    assert all(n.startswith("x-") for n in made if n.endswith((".viser", ".png"))), made
    assert outside_files(root, out, scene) == [rogue]
    rogue.unlink()
    viewer.requests.switch(str(scene), wait=True)
    wait_until(lambda: viewer.info.name == "hostile", 60, "the scene back")


# ------------------------------------------------------------------------------------------------
# item 9: two recordings in the same second


def test_two_recordings_in_the_same_second_are_two_files(viewer, places):
    """Before: both were named scene-YYYYmmdd-HHMMSS.viser, and the second overwrote the first."""
    _, _, out = places
    if viewer.recording:  # left so by a failed test
        viewer.toggle_record()
    paths = []
    for _ in range(3):
        viewer.toggle_record()
        paths.append(viewer.toggle_record())
    assert len({p for p in paths}) == 3 and all(p.exists() and p.parent == out.resolve() for p in paths)
    assert all(p.with_suffix(".html").exists() for p in paths)
    sizes = {p: p.stat().st_size for p in paths}
    assert all(s > 0 for s in sizes.values())


# ------------------------------------------------------------------------------------------------
# past the list


def test_a_flood_of_resets_runs_as_few_resets(viewer, hostile, watcher):
    """1,000 Reset clicks: the loop is not kept busy resetting for long, nor does its queue grow."""
    for _ in range(1000):
        hostile.click("Reset")
    t0 = time.perf_counter()
    time.sleep(1.0)
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 5, 20, "steps after the flood")
    assert time.perf_counter() - t0 < 15
    assert viewer.loop.requests.pending() < 10  # nothing piled up
    assert_unharmed(viewer, state(viewer), hostile, watcher)


def test_a_flood_of_record_clicks_writes_a_file_a_second_at_most(viewer, hostile, watcher, places):
    """Each Record, Stop pair wrote a recording (and its 800 kB page): 200 clicks, 100 files' worth."""
    _, _, out = places
    if viewer.recording:
        viewer.toggle_record()
    made = set(out.iterdir())
    uuid = hostile.wait_uuid("Record", "GuiButtonMessage")  # its label changes, its uuid does not
    t0 = time.perf_counter()
    for _ in range(200):
        hostile.update(uuid, value=True)
    time.sleep(2.0)
    if viewer.recording:
        viewer.toggle_record()
    elapsed = time.perf_counter() - t0
    recordings = [p for p in set(out.iterdir()) - made if p.suffix == ".viser"]
    assert 1 <= len(recordings) <= elapsed + 2
    assert hostile.told("one record a second")
    assert_unharmed(viewer, state(viewer), hostile, watcher)


def test_an_upload_s_name_is_a_short_label_never_a_path(viewer, hostile, watcher):
    before = state(viewer)
    name = "../../" + "\x1b[31m" + "x" * 200 + "\n.stl"  # viser's layer refuses names past 255 characters
    hostile.upload("Upload mesh (STL, OBJ, PLY, GLB)", name, trimesh.creation.box().export(file_type="stl"))
    wait_until(lambda: len(viewer.obstacle_list()) == len(before["obstacles"]) + 1, 30, "the upload")
    label = viewer.obstacle_list()[-1].label
    assert len(label) <= 60 and label.endswith(".stl") and "/" not in label and label.isprintable()
    viewer.requests.remove(viewer.obstacle_list()[-1].uid)
    wait_until(lambda: len(viewer.obstacle_list()) == len(before["obstacles"]), 30, "it removed")
    assert_unharmed(viewer, state(viewer), hostile, watcher)


def test_snapshots_wait_one_at_a_time_on_a_browser_that_never_answers(viewer, hostile, watcher):
    """A Snapshot waits up to 20 s for the browser's render, on one of viser's few callback
    threads: a flood of them from a browser that never answers would hold them all, and every
    control would stop answering. One at a time; the others are told Busy."""
    since = mark(hostile)
    for _ in range(12):
        hostile.click("Snapshot")
    hostile.wait_for(lambda: sum(n.get("title") == "Busy" for n in notes_since(hostile, since)) >= 10, 20,
                     "Busy for the others")
    before, since = state(viewer), mark(hostile)
    hostile.set_value("Seed", -5)  # the controls still answer at once
    wait_refused(hostile, since, timeout=5)
    assert_unharmed(viewer, before, hostile, watcher)


def test_a_slider_the_method_hid_changes_nothing(viewer, hostile, watcher):
    """With water.method = "pbf" the panel shows PBF's sliders and not the paper's α (which PBF
    never reads): a value a browser still sends to the α slider it had changes nothing."""
    alpha = hostile.wait_uuid("α pressure (m³/s²)")
    shown = viewer.scene.water.alpha
    hostile.set_value("Water method", "pbf")
    try:
        hostile.wait_uuid("K iterations (per step)")
        wait_until(lambda: alpha in hostile.removed and viewer.scene.water.method == "pbf", 20, "the α slider gone")
        # PBF's first steps: on a fresh clone numba compiles its kernels here (a minute or two on
        # two cores), before the frames the attack is judged by can come
        hostile.wait_frames(5, 300)
        before = state(viewer)
        for value in (0.9 * shown, 0.0, 1e30, math.nan):
            hostile.update(alpha, value=value)
        hostile.wait_frames(5, 20)
        assert viewer.scene.water.alpha == shown
        assert_unharmed(viewer, before, hostile, watcher)
    finally:
        hostile.set_value("Water method", "paper")
        wait_until(lambda: viewer.scene.water.method == "paper", 20, "the paper's method back")
        hostile.wait_for(lambda: hostile.uuid_of("α pressure (m³/s²)") not in (None, alpha), 20, "a new α slider")


def sender(viewer):
    """The viser ClientHandle of the module's hostile client: the first to connect, and connected
    throughout (every other client connects after it)."""
    clients = viewer.server.get_clients()
    return clients[min(clients)]


# ------------------------------------------------------------------------------------------------
# 3D water's Water display (points | surface | both): a scene of its own, 3D


@pytest.fixture(scope="module")
def viewer_3d(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile-3d")
    scene = root / "tank-3d.toml"
    scene.write_text(TANK)
    v = Viewer(str(scene), port=0, out_dir=root, log=lambda m: None, sim_threads=1, fps=20)
    v.start()
    v.wait_ready(120)
    yield v
    v.stop()


@pytest.mark.parametrize("bad", ["mesh", "", "Surface", "surface ", "../points", "x" * 10_000, 1.0, None,
                                 ["surface"], {"value": "both"}])
def test_the_water_display_refuses_what_is_not_among_its_options(viewer_3d, bad):
    """A name that is not one of the three (or not a name) is refused to its sender: the display
    is as it was, for every browser, and the scene runs on."""
    with HostileClient(viewer_3d.port) as hostile, HostileClient(viewer_3d.port) as watcher:
        for c in (hostile, watcher):
            c.wait_uuid("Water display")
        before = state(viewer_3d)
        shown = value_of(watcher, "Water display")
        assert shown == viewer_3d.display.water_display == "surface"
        refused_after(viewer_3d, hostile, lambda: hostile.set_value("Water display", bad))
        watcher.wait_for(lambda: value_of(watcher, "Water display") == shown, 10, "the display shown back")
        assert viewer_3d.display.water_display == "surface" and not watcher.told("Refused")
        assert_unharmed(viewer_3d, before, hostile, watcher)


def test_the_water_display_takes_each_of_its_options_from_a_browser(viewer_3d):
    with HostileClient(viewer_3d.port) as hostile:
        hostile.wait_uuid("Water display")
        for choice in ("points", "both", "surface"):
            hostile.set_value("Water display", choice)
            wait_until(lambda: viewer_3d.display.water_display == choice, 10, choice)  # noqa: B023 (now)
        assert not hostile.told("Refused")


# ------------------------------------------------------------------------------------------------
# 3D smoke's vortex rings (slider_specs.ring_sliders): the wind's angles and the two ranges

AZIMUTH, ELEVATION = "wind azimuth (° from +x)", "wind elevation (°)"
CIRCULATION, RADIUS = "ring circulation range (m²/s)", "ring radius range (m)"


@pytest.fixture(scope="module")
def viewer_rings(tmp_path_factory):
    # the smoke kept under jit.SERIAL_BELOW particles: past it the parallel kernels would be compiled
    # mid-test on a fresh clone (a stall of tens of seconds, not what these cases judge)
    v = Viewer("chimney-3d", port=0, out_dir=tmp_path_factory.mktemp("hostile-rings"), log=lambda m: None,
               sim_threads=1, fps=20, overrides=("smoke.max_particles=3000",))
    v.start()
    v.wait_ready(120)
    yield v
    v.stop()


@pytest.mark.parametrize("label, bad", [
    (AZIMUTH, math.nan), (AZIMUTH, 1e30), (AZIMUTH, 181.0), (ELEVATION, -math.inf), (ELEVATION, 90.5),
    (CIRCULATION, [0.09, 0.03]), (CIRCULATION, [0.03, math.nan]), (CIRCULATION, [0.03, 1e30]),
    (CIRCULATION, [0.01, 0.02, 0.03]), (RADIUS, [-1.0, 0.2]), (RADIUS, "abc"),
])
def test_a_ring_slider_refuses_what_it_cannot_take(viewer_rings, label, bad):
    """Past an end, not finite, not ordered, not a pair: refused to its sender; the scene's rings
    are as they were for every browser, and the scene runs on."""
    with HostileClient(viewer_rings.port) as hostile, HostileClient(viewer_rings.port) as watcher:
        for c in (hostile, watcher):
            c.wait_uuid(label)
        before, shown = state(viewer_rings), value_of(watcher, label)
        refused_after(viewer_rings, hostile, lambda: hostile.set_value(label, bad))
        watcher.wait_for(lambda: value_of(watcher, label) == shown, 10, f"{label} shown back")
        assert not watcher.told("Refused")
        assert_unharmed(viewer_rings, before, hostile, watcher)


def test_a_ring_slider_s_value_from_a_browser_is_taken(viewer_rings):
    with HostileClient(viewer_rings.port) as hostile:
        hostile.wait_uuid(AZIMUTH)
        hostile.set_value(AZIMUTH, 90.0)  # the file's 0.5 m/s along +x turned to +z

        def wind():
            return np.asarray(viewer_rings.scene.models_params["smoke"].eddies.wind)

        # 1e-12: cos 90° rounds to 6e-17, not 0
        wait_until(lambda: np.allclose(wind(), (0.0, 0.0, 0.5), atol=1e-12), 20, "the wind turned to +z")
        rings = viewer_rings.scene.raw["smoke"]["eddies"]
        low, high = 1.2 * rings["circulation_max"], 1.5 * rings["circulation_max"]  # wholly above: the maximum first
        hostile.set_value(CIRCULATION, [low, high])
        wait_until(lambda: viewer_rings.scene.models_params["smoke"].eddies.circulation_min == low, 20, "the range")
        assert viewer_rings.scene.models_params["smoke"].eddies.circulation_max == high
        assert not hostile.told("Refused") and not hostile.told("Setting refused")
