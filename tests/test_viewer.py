"""A live viewer without a browser (app/viewer/server.py and loop.py): driven through its request
methods and watched by a websocket client speaking viser's protocol."""

import math
import time

import numpy as np
import pytest
import trimesh

from flowsim_app.viewer import Viewer
from flowsim_app.viewer.sliders import compose_vector, sliders_for
from flowsim_app.bench.viewer import count_frames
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
    viewer.request_param("water.alpha", 0.03)
    wait_until(lambda: viewer.scene.water.alpha == 0.03, what="alpha")
    viewer.request_param("water.gravity", [0.0, -2.0])
    wait_until(lambda: viewer.scene.water.gravity == (0.0, -2.0), what="gravity")
    viewer.request_param("water.beta", 5.0)  # out of range: refused
    time.sleep(0.3)
    assert viewer.scene.water.beta == 0.3
    assert viewer.sim.step_count > steps


def test_a_runaway_setting_is_rolled_back_and_undone(viewer):
    viewer.request_param("water.alpha", 50.0)
    wait_until(lambda: any("water.alpha" in m and "rolled back" in m for m in viewer.messages), what="the rollback")
    wait_until(lambda: viewer.scene.water.alpha == 0.03, what="alpha put back")
    assert viewer.playing  # a cause was found and undone: it keeps running
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 2, what="steps after the rollback")


def test_pause_step_reset(viewer):
    viewer.request_play(False)
    wait_until(lambda: not viewer.playing)
    time.sleep(0.2)
    steps = viewer.sim.step_count
    viewer.request_step()
    wait_until(lambda: viewer.sim.step_count == steps + 1, what="one step")
    viewer.request_reset(seed=5)
    wait_until(lambda: viewer.sim.step_count == 0, what="the reset")
    assert viewer.sim.seed == 5
    viewer.request_play(True)
    wait_until(lambda: viewer.sim.step_count > 2, what="steps after play")


def test_obstacles_upload_move_scale_remove(viewer, tmp_path):
    assert viewer.request_add_upload("junk.stl", b"solid junk\nnot really\n") is None
    assert viewer.request_add_upload("empty.ply", b"") is None
    assert any("empty file" in m for m in viewer.messages)
    tri = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]])
    assert viewer.request_add_upload("flat.stl", tri.export(file_type="stl")) is None  # no volume
    assert len(viewer.sim.obstacles) == 0
    uid = viewer.request_add_upload("cube.stl", trimesh.creation.box().export(file_type="stl"))
    wait_until(lambda: len(viewer.sim.obstacles) == 1, what="the cube")
    ob = viewer.sim.obstacles[0]
    assert [(o.uid, o.label) for o in viewer.obstacle_list()] == [(uid, "cube.stl")]
    assert not any(k.startswith("viewer") for k in vars(ob))  # the viewer's names stay in the viewer
    assert np.allclose(ob.translate, (0.2, 0.0))
    grid = ob.grid
    viewer.request_pose(uid, (0.25, 0.03, 0.0), (math.cos(0.3), 0.0, 0.0, math.sin(0.3)))
    wait_until(lambda: np.allclose(ob.translate, (0.25, 0.03)), what="the move")
    assert ob.rotate_deg[2] == pytest.approx(math.degrees(0.6))
    viewer.request_scale(uid, 1.2)
    wait_until(lambda: ob.scale == pytest.approx(1.2), what="the scale")
    assert ob.grid is grid  # moved and scaled without a rebuild
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 3, what="steps")
    assert not ob.exact_inside(viewer.sim.water.positions).any()
    viewer.request_remove(uid)
    wait_until(lambda: len(viewer.sim.obstacles) == 0, what="the removal")


def test_recording_writes_a_viser_file(viewer):
    viewer.toggle_record()
    shown = viewer.frames_shown
    wait_until(lambda: viewer.frames_shown > shown + 3, what="frames")
    path = viewer.toggle_record()
    assert path.suffix == ".viser" and path.stat().st_size > 1000
    page = path.with_suffix(".html").read_text()
    assert "__VISER_EMBED_DATA__" in page


def test_a_scene_switch_swaps_everything_at_once(viewer, tiny_path, tmp_path):
    other = tmp_path / "tiny3.toml"
    other.write_text(TINY.replace('name = "tiny"', 'name = "tiny-slow"').replace("1.0, 0.0]", "0.5, 0.0]"))
    gen = viewer.info.gen
    viewer.request_switch(str(other), wait=True)
    wait_until(lambda: viewer.info.gen == gen + 1, what="the swap")
    assert viewer.scene.name == "tiny-slow" and viewer.info.name == "tiny-slow"
    shown = viewer.frames_shown
    wait_until(lambda: viewer.frames_shown > shown + 2, what="frames of the new scene")
    viewer.request_switch("no-such-scene", wait=True)  # refused: the running scene stays
    time.sleep(0.2)
    assert viewer.scene.name == "tiny-slow"


def test_a_smoke_scene_shows_density_and_eddies_and_its_sliders_act_live():
    v = Viewer("cigarette", port=0, log=lambda m: None).start()
    try:
        v.wait_ready(60)
        nodes = v._nodes  # internal on purpose: the test checks the nodes sent to viser and the charts' samples
        wait_until(lambda: {"smoke", "eddies"} <= set(nodes.nodes), what="the smoke and eddy nodes")
        keys = {s.key for s in sliders_for(v.scene)}
        assert {"smoke.eddies.wind", "smoke.eddies.spawn_rate", "smoke.eddies.radius_min", "smoke.eddies.decay",
                "smoke.dissipation", "smoke.max_particles", "scene.dt"} <= keys
        assert not any(k.startswith("water.") for k in keys)
        eddies = v.scene.models_params["smoke"].eddies
        # a range above the current maximum: the maximum is raised first, so both are accepted
        lo, hi = eddies.radius_max + 0.01, eddies.radius_max + 0.05
        v.request_param("smoke.eddies.radius_range", (lo, hi))
        v.request_param("smoke.eddies.wind", compose_vector("smoke.eddies.wind", 0.3, 0.0, (0.0, 0.0)))
        v.request_param("smoke.dissipation", 0.02)
        wait_until(lambda: v.scene.models_params["smoke"].dissipation == 0.02, what="dissipation")
        e = v.scene.models_params["smoke"].eddies
        assert (e.radius_min, e.radius_max) == pytest.approx((lo, hi)) and e.wind == pytest.approx((0.3, 0.0))
        wait_until(lambda: "spread" in nodes.panel.history and len(nodes.panel.history["spread"]) >= 2,
                   what="chart samples")
        assert {"ledger_emitted", "ledger_present", "eddies"} <= set(nodes.panel.history)
    finally:
        v.stop()
