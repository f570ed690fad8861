"""The simulation loop (app/viewer/loop.py) without a server, run by hand one turn at a time: every
request is checked before it is queued and again when it is applied, and a request that fails is
reported to its sender while the loop goes on."""

import math
import threading

import numpy as np
import pytest

from flowsim_app.viewer.controls import Panels
from flowsim_app.viewer.data import Requester
from flowsim_app.viewer.loop import SimLoop
from flowsim_app.viewer.request_handlers import MAX_PENDING_STEPS
from flowsim_app.viewer.request_queue import LABEL_LENGTH, MAX_OBSTACLES, MAX_QUEUED, upload_label
from tests.browser import wait_until
from tests.hostile.test_controls import SCENE


class Stream:
    def __init__(self):
        self.frames = 0

    def publish(self, frame):
        self.frames += 1


class Notes:
    """The loop's `notify`: (client, title, body) of each notification."""

    def __init__(self):
        self.sent: list[tuple] = []

    def __call__(self, client, title, body, colour, **kw):
        self.sent.append((client, title, body))
        return []

    def to(self, client, title=None) -> list[str]:
        return [b for c, t, b in self.sent if c is client and (title is None or t == title)]


@pytest.fixture
def loop(tmp_path):
    path = tmp_path / "hostile.toml"
    path.write_text(SCENE)
    notes = Notes()
    stop = threading.Event()
    lp = SimLoop(panels=Panels(), stream=Stream(), stop=stop, ready=threading.Event(), log=lambda m: None,
                 notify=notes, show_scene=lambda info: None, fps=30, playing=True, sim_threads=None)
    lp.notes, lp.path, lp.stop_event = notes, path, stop  # what the test reads back, kept beside the loop
    lp.requests.allow_source(path)
    lp.running.swap(lp.make_session(str(path), 3))
    for _ in range(3):
        lp.running.session.guard.step()
    return lp


def snapshot(lp) -> dict:
    s = lp.running.session
    return {"seed": s.sim.seed, "step": s.sim.step_count, "raw": repr(s.sim.scene.raw),
            "water": s.sim.water.positions.copy(),
            "poses": [(o.uid, o.position, o.wxyz, o.scale) for o in lp.running.obstacle_views]}


def assert_same(lp, before) -> None:
    now = snapshot(lp)
    assert (now["seed"], now["step"], now["raw"]) == (before["seed"], before["step"], before["raw"])
    np.testing.assert_array_equal(now["water"], before["water"])
    assert repr(now["poses"]) == repr(before["poses"])
    assert lp.running.playing


def test_bad_values_are_refused_before_they_are_queued(loop):
    client = object()
    requester = Requester(None, client)
    uid = loop.running.obstacle_views[0].uid
    before = snapshot(loop)
    loop.requests.reset(-1, requester)
    loop.requests.reset(1e30, requester)
    loop.requests.scale(uid, math.nan, requester)
    loop.requests.scale(uid, 0.0, requester)
    loop.requests.pose(uid, (0.2, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), requester)
    loop.requests.pose(uid, (math.nan, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), requester)
    loop.requests.param("water.alpha", math.nan, requester)
    loop.requests.param("water.alpha", "x" * 1000, requester)
    loop.requests.quality("ultra", requester)
    loop.requests.switch(str(loop.path.parent / "elsewhere.toml"), requester)
    loop.requests.switch("../../etc/passwd", requester)
    assert loop.requests.add_asset("/etc/passwd", client) is None
    assert loop.requests.add_asset("../meshes/cylinder.stl", client) is None
    assert len(loop.notes.to(client, "Refused")) == 13
    assert loop.requests.pending() == 0
    loop.run_commands()
    assert_same(loop, before)


def test_a_bad_value_past_the_requests_is_refused_when_applied_and_the_loop_goes_on(loop):
    """Before: each of these raised in the simulation thread, which paused everyone and told no one."""
    client = object()
    requester = Requester(None, client)
    uid = loop.running.obstacle_views[0].uid
    before = snapshot(loop)
    # past the requests' checks, as code posting its own might
    post = loop.requests.post
    post("reset", loop.running.reset, -1, requester=requester)
    post("scale", loop.running.scale, uid, math.nan, requester=requester)
    post("scale", loop.running.scale, uid, -1.0, requester=requester)
    post("moving obstacle", loop.running.apply_pose, uid, np.array([0.2, 0.0, 0.0]), np.zeros(4), requester,
         requester=requester)
    post("setting water.alpha", loop.running.apply_param, "water.alpha", "abc", requester, requester=requester)
    loop.run_commands()
    failed = loop.notes.to(client, "Request failed") + loop.notes.to(client, "Setting refused")
    assert len(failed) == 5, loop.notes.sent
    assert_same(loop, before)


def test_a_reset_that_fails_puts_the_scene_back(loop, monkeypatch):
    client = object()
    before = snapshot(loop)
    sim = loop.running.session.sim

    def broken():
        sim.water = None  # half done
        raise RuntimeError("broken reset")

    monkeypatch.setattr(sim, "reset", broken)
    loop.requests.reset(9, Requester(None, client))
    loop.run_commands()
    assert any("broken reset" in b for b in loop.notes.to(client, "Request failed"))
    assert_same(loop, before)


def test_pending_steps_and_queued_commands_are_bounded(loop):
    loop.running.playing = False
    for _ in range(10 * MAX_PENDING_STEPS):
        loop.requests.step()
    loop.run_commands()
    assert loop.running.session.step_requests == MAX_PENDING_STEPS
    client = object()
    for _ in range(MAX_QUEUED + 10):
        loop.requests.remove(99, Requester(None, client))
    assert loop.requests.pending() == MAX_QUEUED
    assert len(loop.notes.to(client, "Refused")) == 10


def test_resets_asked_for_while_one_waits_are_that_one(loop):
    """1,000 Reset clicks are one reset, with the latest seed: the loop is not kept resetting."""
    for seed in range(1000):
        loop.requests.reset(seed)
    assert loop.requests.pending() == 1
    loop.run_commands()
    assert loop.running.session.sim.seed == 999 and loop.running.session.sim.step_count == 0
    loop.requests.reset(5)
    loop.run_commands()
    assert loop.running.session.sim.seed == 5


def test_the_operator_s_scenes_may_be_reloaded_from_a_browser_and_no_other_path(loop, tmp_path):
    client = object()
    other = tmp_path / "other.toml"
    other.write_text(SCENE.replace('name = "hostile"', 'name = "other"'))
    loop.requests.switch(str(other), Requester(None, client), wait=True)
    assert loop.notes.to(client, "Refused") and loop.requests.pending() == 0
    loop.requests.switch(str(loop.path), Requester(None, client), wait=True)  # the operator's: allowed
    loop.run_commands()
    assert loop.running.info.source == str(loop.path) and len(loop.notes.to(client, "Refused")) == 1


def test_an_upload_s_label_is_short_printable_and_never_a_path():
    assert upload_label("cube.stl") == "cube.stl"
    assert upload_label("../../etc/cube.stl") == "cube.stl"
    label = upload_label("\x1b[31m" + "x" * 500 + "\n.stl")
    assert len(label) <= LABEL_LENGTH and label.isprintable() and label.endswith(".stl")
    assert upload_label(None) == upload_label("") == upload_label("/") == "upload"


def test_a_failing_step_pauses_tells_everyone_and_the_loop_goes_on(loop, monkeypatch):
    """A step that raises (not a request) pauses the scene: the Play button and every browser are
    told, and the loop keeps serving requests."""
    notes = loop.notes
    shown = []
    loop.running.panels.show_playing = shown.append
    first = loop.running.session
    thread = threading.Thread(target=loop.run, args=(str(loop.path), 3, ()), daemon=True)
    thread.start()
    try:
        wait_until(lambda: loop.running.session is not first and loop.running.session.sim.step_count > 2, 30, "steps")
        monkeypatch.setattr(loop.running.session.guard, "step", lambda: 1 / 0)
        wait_until(lambda: not loop.running.playing, 10, "paused")
        assert shown and shown[-1] is False
        assert any(c is None and t == "Simulation paused" for c, t, _ in notes.sent)
        monkeypatch.undo()
        loop.requests.play(True)
        steps = loop.running.session.sim.step_count
        wait_until(lambda: loop.running.session.sim.step_count > steps + 2, 10, "steps again")
    finally:
        loop.stop_event.set()
        loop.requests.wake()
        thread.join(5)
    assert not thread.is_alive()


def test_obstacles_are_added_one_at_a_time_and_at_most_max_obstacles(loop):
    """Each Add mesh builds a distance grid and costs every step after it: a flood of clicks would
    fill the scene with obstacles."""
    client = object()
    have = len(loop.running.obstacle_views)
    loop.requests._adding.acquire()  # internal on purpose: a mesh being built, held open, so the next is told Busy
    assert loop.requests.add_asset("cylinder.stl", client) is None
    loop.requests._adding.release()
    assert loop.notes.to(client, "Refused") == ["Busy: another mesh is being added"]
    for _ in range(MAX_OBSTACLES + 3 - have):
        loop.requests.add_asset("cylinder.stl", client)
        loop.run_commands()
    assert len(loop.running.obstacle_views) == MAX_OBSTACLES == len(loop.running.session.sim.obstacles)
    assert sum("the most it may" in b for b in loop.notes.to(client, "Refused")) == 3


@pytest.fixture
def rings_loop():
    """chimney-3d, whose smoke's eddies are vortex rings (their wind a 3-vector, two ranges)."""
    notes = Notes()
    lp = SimLoop(panels=Panels(), stream=Stream(), stop=threading.Event(), ready=threading.Event(), log=lambda m: None,
                 notify=notes, show_scene=lambda info: None, fps=30, playing=True, sim_threads=None)
    lp.notes = notes
    lp.running.swap(lp.make_session("chimney-3d", 3))
    lp.running.session.guard.step()
    return lp


def test_a_hostile_value_for_a_ring_slider_is_refused_to_its_sender_and_changes_nothing(rings_loop):
    loop, client, other = rings_loop, object(), object()
    requester = Requester(None, client)
    scene = loop.running.session.sim.scene
    before = (repr(scene.raw), repr(scene.models_params), loop.running.session.sim.step_count)
    early = [  # refused before they are queued: not a finite number, or not a setting's kind
        ("smoke.eddies.wind", [math.nan, 0.0, 0.0]), ("smoke.eddies.wind", [0.0, math.inf, 0.0]),
        ("smoke.eddies.circulation_range", [0.01, math.nan]), ("smoke.eddies.circulation_range", [1e300, 1e301]),
        ("smoke.eddies.circulation_range", {"min": 0.01}), ("smoke.eddies.wind", None),
        ("smoke.eddies.radius_range", [0.1, True]),
    ]
    for key, value in early:
        loop.requests.param(key, value, requester)
    assert len(loop.notes.to(client, "Refused")) == len(early) and loop.requests.pending() == 0
    late = [  # refused when applied: the scene's own rules, or not a range
        ("smoke.eddies.wind", [0.5, 0.0]),  # a 2D wind in a 3D scene
        ("smoke.eddies.wind", [2e4, 0.0, 0.0]),  # past the Spec's |wind| bound
        ("smoke.eddies.wind", "north"),
        ("smoke.eddies.circulation_range", [0.2, 0.1]),  # not ordered
        ("smoke.eddies.circulation_range", [0.05, 2e3]),  # the maximum past its Spec: the minimum is put back
        ("smoke.eddies.circulation_range", [-1.0, 0.05]),  # a negative circulation
        ("smoke.eddies.circulation_range", 0.05), ("smoke.eddies.circulation_range", [0.01, 0.02, 0.03]),
        ("smoke.eddies.speed_range", [0.1, 0.2]),  # no such pair
    ]
    for key, value in late:
        loop.requests.param(key, value, requester)
        loop.run_commands()
    refused = loop.notes.to(client, "Setting refused")
    assert len(refused) == len(late), refused
    assert any("not ordered" in r for r in refused) and any("expected 3 components" in r for r in refused)
    assert not loop.notes.to(other) and not any(c is None for c, _, _ in loop.notes.sent), loop.notes.sent
    scene = loop.running.session.sim.scene
    assert (repr(scene.raw), repr(scene.models_params), loop.running.session.sim.step_count) == before
    assert loop.running.playing and loop.running.session.guard.step() is None  # the scene runs on
