"""A live viewer without a browser (app/viewer/server.py and loop.py): driven through its request
methods and watched by a websocket client speaking viser's protocol."""

import math
import time

import numpy as np
import pytest
import trimesh

from flowsim_app.bench.viewer import count_frames
from flowsim_app.viewer import Viewer
from flowsim_app.viewer.bounds import LEVEL_COLOURS
from flowsim_app.viewer.sliders import compose_vector, sliders_for
from flowsim_core import safe_bounds
from flowsim_core.water import WATER_SPECS
from tests.browser import wait_until

TINY = """
[scene]
name = "tiny"
dimension = 2
models = ["water"]

[domain]
lower = [0.0, -0.1]
upper = [0.4, 0.1]
open = ["x-", "x+"]

[water]
spacing = 0.02
radius = 0.05
alpha = 0.02
beta = 0.3
dt = 0.002
budget = 2000

[[water.block]]
lower = [0.0, -0.1]
upper = [0.4, 0.1]
velocity = [1.0, 0.0]

[[water.emitter]]
lower = [0.0, -0.1]
upper = [0.04, 0.1]
velocity = [1.0, 0.0]

[[water.sink]]
lower = [0.36, -0.1]
upper = [0.4, 0.1]
"""

QUALITY = """
[quality]
draft = ["water.spacing=0.04", "water.radius=0.1"]
accurate = ["water.spacing=0.015"]
"""


class Sender:
    """A request's requester as the loop sees it (`requester.client`, `requester.panel`), keeping the
    notifications it gets."""

    def __init__(self):
        self.client = self.panel = self
        self.notes: list[tuple[str, str]] = []

    def add_notification(self, title, body, **kw):
        self.notes.append((title, body))

    def show_param(self, key, scene):
        pass


def panel_text(viewer) -> str:
    return viewer.nodes.panel.stats.content  # what every browser is sent


# ------------------------------------------------------------------------------------------------
# a live viewer, no browser


@pytest.fixture(scope="module")
def tiny_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenes") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def viewer(tiny_path, tmp_path_factory):
    messages = []
    v = Viewer(str(tiny_path), port=0, log=messages.append, out_dir=tmp_path_factory.mktemp("out"))
    v.messages = messages
    v.start()
    v.wait_ready(60)
    yield v
    v.stop()


def test_the_stream_reaches_a_protocol_client(viewer):
    counts = count_frames(viewer.url, seconds=1.0, clients=2, warmup=0.5)
    assert all(len(c.frames) > 0 and c.error is None for c in counts)
    assert counts[0].particles > 0


def test_parameters_change_live_and_bad_values_change_nothing(viewer):
    steps = viewer.sim.step_count
    viewer.requests.param("water.alpha", 0.03)
    wait_until(lambda: viewer.scene.water.alpha == 0.03, what="alpha")
    viewer.requests.param("water.gravity", [0.0, -2.0])
    wait_until(lambda: viewer.scene.water.gravity == (0.0, -2.0), what="gravity")
    viewer.requests.param("water.beta", 5.0)  # out of range: refused
    time.sleep(0.3)
    assert viewer.scene.water.beta == 0.3
    assert viewer.sim.step_count > steps


def test_a_runaway_setting_is_rolled_back_and_undone(viewer):
    viewer.requests.param("water.alpha", 50.0)
    wait_until(lambda: any("water.alpha" in m and "rolled back" in m for m in viewer.messages), what="the rollback")
    wait_until(lambda: viewer.scene.water.alpha == 0.03, what="alpha put back")
    assert viewer.playing  # a cause was found and undone: it keeps running
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 2, what="steps after the rollback")


def test_pause_step_reset(viewer):
    viewer.requests.play(False)
    wait_until(lambda: not viewer.playing)
    time.sleep(0.2)
    steps = viewer.sim.step_count
    viewer.requests.step()
    wait_until(lambda: viewer.sim.step_count == steps + 1, what="one step")
    viewer.requests.reset(seed=5)
    wait_until(lambda: viewer.sim.step_count == 0, what="the reset")
    assert viewer.sim.seed == 5
    viewer.requests.play(True)
    wait_until(lambda: viewer.sim.step_count > 2, what="steps after play")


def test_obstacles_upload_move_scale_remove(viewer, tmp_path):
    assert viewer.requests.add_upload("junk.stl", b"solid junk\nnot really\n") is None
    assert viewer.requests.add_upload("empty.ply", b"") is None
    assert any("empty file" in m for m in viewer.messages)
    tri = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]])
    assert viewer.requests.add_upload("flat.stl", tri.export(file_type="stl")) is None  # no volume
    assert len(viewer.sim.obstacles) == 0
    uid = viewer.requests.add_upload("cube.stl", trimesh.creation.box().export(file_type="stl"))
    wait_until(lambda: len(viewer.sim.obstacles) == 1, what="the cube")
    ob = viewer.sim.obstacles[0]
    assert [(o.uid, o.label) for o in viewer.obstacle_list()] == [(uid, "cube.stl")]
    assert not any(k.startswith("viewer") for k in vars(ob))  # the viewer's names stay in the viewer
    assert np.allclose(ob.translate, (0.2, 0.0))
    grid = ob.grid
    viewer.requests.pose(uid, (0.25, 0.03, 0.0), (math.cos(0.3), 0.0, 0.0, math.sin(0.3)))
    wait_until(lambda: np.allclose(ob.translate, (0.25, 0.03)), what="the move")
    assert ob.rotate_deg[2] == pytest.approx(math.degrees(0.6))
    viewer.requests.scale(uid, 1.2)
    wait_until(lambda: ob.scale == pytest.approx(1.2), what="the scale")
    assert ob.grid is grid  # moved and scaled without a rebuild
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 3, what="steps")
    assert not ob.exact_inside(viewer.sim.water.positions).any()
    viewer.requests.remove(uid)
    wait_until(lambda: len(viewer.sim.obstacles) == 0, what="the removal")


def test_recording_writes_a_viser_file(viewer):
    viewer.toggle_record()
    shown = viewer.frames_shown
    wait_until(lambda: viewer.frames_shown > shown + 3, what="frames")
    path = viewer.toggle_record()
    assert path.suffix == ".viser" and path.stat().st_size > 1000
    page = path.with_suffix(".html").read_text()
    assert "__VISER_EMBED_DATA__" in page


def test_the_live_panel_shows_the_real_time_factor_and_the_margin(viewer):
    wait_until(lambda: "× real time" in panel_text(viewer) and "margin" in panel_text(viewer), what="the panel")
    text = panel_text(viewer)
    names = safe_bounds(viewer.scene).limits  # which one binds depends on the fastest particle now
    assert "● dt 2 ms · margin" in text and any(f"to {name} (" in text for name in names)
    assert any(colour in text for colour in LEVEL_COLOURS.values())
    wait_until(lambda: viewer.nodes.panel.history.get("rtf", [0])[-1] > 0, what="a real-time factor measured")


def test_a_setting_that_leaves_the_safe_region_notifies_its_sender(viewer):
    viewer.requests.play(False)  # no steps: nothing blows up and rolls back meanwhile
    sender = Sender()
    try:
        viewer.requests.param("water.alpha", 1.0, sender)  # rule (a)'s safe bound falls below dt = 2 ms
        wait_until(lambda: sender.notes, what="the notification")
        title, body = sender.notes[0]
        past = round(100 * (viewer.scene.water.dt / safe_bounds(viewer.scene).dt_bound - 1))
        assert title == "Outside the safe region" and "rule (a)" in body and f"{past} %" in body
        assert viewer.scene.water.alpha == 1.0  # applied all the same
        wait_until(lambda: f"⚠ water.alpha: dt 2 ms is {past} % past the rule (a) bound" in panel_text(viewer),
                   what="the warning in the panel")
        viewer.requests.param("water.alpha", 0.03, sender)
        wait_until(lambda: "⚠" not in panel_text(viewer), what="the warning gone")
        assert len(sender.notes) == 1  # back inside: no second notification
    finally:
        viewer.requests.play(True)


def test_auto_dt_sets_dt_from_the_speed_and_keeps_the_clock(viewer):
    base, clock = viewer.sim.dt, viewer.scene.water.reference_dt
    viewer.requests.auto_dt(True)
    wait_until(lambda: viewer.auto_dt and viewer.sim.dt != base, what="auto dt")
    wait_until(lambda: "(auto)" in panel_text(viewer), what="the dt in use in the panel")
    assert base / 16 <= viewer.sim.dt <= 16 * base and viewer.scene.water.reference_dt == clock
    viewer.requests.auto_dt(False)
    wait_until(lambda: not viewer.auto_dt and viewer.sim.dt == base, what="the scene's dt back")


@pytest.mark.skipif("method" not in WATER_SPECS, reason="the water has one method yet (water.method)")
def test_the_water_method_switches_the_model_with_a_reset(viewer):
    steps = viewer.sim.step_count
    viewer.requests.param("water.method", "pbf", reset=True)
    wait_until(lambda: viewer.scene.water.method == "pbf", what="pbf")
    assert viewer.sim.step_count < steps
    wait_until(lambda: viewer.sim.step_count > 3, what="pbf steps")
    viewer.requests.param("water.method", "paper", reset=True)
    wait_until(lambda: viewer.scene.water.method == "paper", what="the paper's model")


def test_a_scene_switch_swaps_everything_at_once(viewer, tiny_path, tmp_path):
    other = tmp_path / "tiny3.toml"
    other.write_text(TINY.replace('name = "tiny"', 'name = "tiny-slow"').replace("1.0, 0.0]", "0.5, 0.0]"))
    gen = viewer.info.gen
    viewer.requests.switch(str(other), wait=True)
    wait_until(lambda: viewer.info.gen == gen + 1, what="the swap")
    assert viewer.scene.name == "tiny-slow" and viewer.info.name == "tiny-slow"
    shown = viewer.frames_shown
    wait_until(lambda: viewer.frames_shown > shown + 2, what="frames of the new scene")
    viewer.requests.switch("no-such-scene", wait=True)  # refused: the running scene stays
    time.sleep(0.2)
    assert viewer.scene.name == "tiny-slow"


def test_the_quality_control_reloads_at_that_level_and_holds_for_the_next_scene(viewer, tmp_path):
    path = tmp_path / "tiny-q.toml"
    path.write_text(TINY.replace('name = "tiny"', 'name = "tiny-q"') + QUALITY)
    viewer.requests.switch(str(path), wait=True)
    wait_until(lambda: viewer.info.name == "tiny-q", what="the scene")
    seed, gen = viewer.sim.seed, viewer.info.gen
    viewer.requests.quality("draft", wait=True)
    wait_until(lambda: viewer.info.gen == gen + 1, what="the reload")
    assert viewer.quality == viewer.info.quality == "draft" and viewer.scene.water.spacing == 0.04
    assert viewer.sim.seed == seed and viewer.info.source == str(path)
    other = tmp_path / "tiny-q2.toml"
    other.write_text(path.read_text().replace('name = "tiny-q"', 'name = "tiny-q2"'))
    viewer.requests.switch(str(other), wait=True)
    wait_until(lambda: viewer.info.name == "tiny-q2", what="the next scene")
    assert viewer.info.quality == "draft" and viewer.scene.water.spacing == 0.04
    viewer.requests.quality("balanced", wait=True)
    wait_until(lambda: viewer.info.quality == "balanced" and viewer.scene.water.spacing == 0.02, what="balanced")


def test_the_live_panel_says_when_the_node_budget_refuses_ring_splits():
    # vortex-ring's ring on 12 nodes 5.2 cores apart, with a budget of 12: each step's splits refused
    full = ("smoke.eddies.fixed.0.nodes=12", "smoke.eddies.max_nodes=12")
    v = Viewer("vortex-ring", port=0, log=lambda m: None, overrides=full, sim_threads=1).start()
    try:
        v.wait_ready(60)
        wait_until(lambda: "⚠ smoke: the node budget (smoke.eddies.max_nodes) refused" in panel_text(v),
                   what="the note on the panel")
        assert "raise it, or lower smoke.eddies.spawn_rate" in panel_text(v)
    finally:
        v.stop()


def test_a_smoke_scene_shows_density_and_eddies_and_its_sliders_act_live():
    v = Viewer("cigarette", port=0, log=lambda m: None).start()
    try:
        v.wait_ready(60)
        nodes = v.nodes  # the test checks the nodes sent to viser and the charts' samples
        wait_until(lambda: {"smoke", "eddies"} <= set(nodes.nodes), what="the smoke and eddy nodes")
        keys = {s.key for s in sliders_for(v.scene)}
        assert {"smoke.eddies.wind", "smoke.eddies.spawn_rate", "smoke.eddies.radius_min", "smoke.eddies.decay",
                "smoke.dissipation", "smoke.max_particles", "scene.dt"} <= keys
        assert not any(k.startswith("water.") for k in keys)
        eddies = v.scene.models_params["smoke"].eddies
        # a range above the current maximum: the maximum is raised first, so both are accepted
        lo, hi = eddies.radius_max + 0.01, eddies.radius_max + 0.05
        v.requests.param("smoke.eddies.radius_range", (lo, hi))
        v.requests.param("smoke.eddies.wind", compose_vector("smoke.eddies.wind", 0.3, 0.0, (0.0, 0.0)))
        v.requests.param("smoke.dissipation", 0.02)
        wait_until(lambda: v.scene.models_params["smoke"].dissipation == 0.02, what="dissipation")
        e = v.scene.models_params["smoke"].eddies
        assert (e.radius_min, e.radius_max) == pytest.approx((lo, hi)) and e.wind == pytest.approx((0.3, 0.0))
        wait_until(lambda: "spread" in nodes.panel.history and len(nodes.panel.history["spread"]) >= 2,
                   what="chart samples")
        assert {"ledger_emitted", "ledger_present", "eddies"} <= set(nodes.panel.history)
        # the smoke layer hidden: its node goes invisible and the frames carry no image (none is made)
        v.set_display("smoke", False)
        wait_until(lambda: not nodes.nodes["smoke"].visible, what="the smoke layer hidden")
        stream = v.stream  # the frames the simulation thread publishes
        step = stream.latest().step
        wait_until(lambda: stream.latest().step > step + 2, what="frames while hidden")
        assert stream.latest().smoke_image is None
        v.set_display("smoke", True)
        wait_until(lambda: nodes.nodes["smoke"].visible and stream.latest().smoke_image is not None,
                   what="the smoke layer shown again")
    finally:
        v.stop()
