"""The viewer without a browser: display helpers, sliders, the command line, and a live viewer
driven through its request methods and watched by a websocket client speaking viser's protocol."""

import math
import time

import numpy as np
import pytest
import trimesh

from flowsim_app import viewer_controls as vc
from flowsim_app import viewer_display as vd
from flowsim_app.viewer_browser import wait_until
from flowsim_app.viewer_cli import main as viewer_main
from flowsim_core.obstacles import _rotation
from flowsim_core.scenes import load_scene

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
# display helpers


def test_speed_colours_span_the_map_and_saturate():
    c = vd.speed_colours(np.array([0.0, 1.0, 2.0, 5.0]), 2.0)
    assert c.dtype == np.uint8 and c.shape == (4, 3)
    np.testing.assert_array_equal(c[0], vd.SPEED_COLOURS[0])
    np.testing.assert_array_equal(c[2], vd.SPEED_COLOURS[-1])
    np.testing.assert_array_equal(c[3], c[2])


def test_fire_colours_white_yellow_red_by_pressure():
    c = vd.fire_colours(np.array([0.5, 5.0, 20.0]), 4.0, 10.0)
    np.testing.assert_array_equal(c, [vd.FIRE_RED, vd.FIRE_YELLOW, vd.FIRE_WHITE])


def test_eddies_are_one_segment_array_with_sense_by_colour_and_fixed_hatched():
    centres = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    segs, cols = vd.eddy_segments(centres, [0.1, 0.2, 0.3], [2.0, -1.0, 3.0], [False, False, True], z=0.5)
    m = vd.EDDY_SEGMENTS
    assert segs.shape == (3 * m + vd.HATCH_LINES, 2, 3) and cols.shape == segs.shape
    assert np.all(segs[..., 2] == np.float32(0.5))
    np.testing.assert_allclose(np.linalg.norm(segs[:m, :, :2], axis=-1), 0.1, rtol=1e-6)
    assert np.all(cols[:m] == vd.EDDY_CCW) and np.all(cols[m:2 * m] == vd.EDDY_CW)
    assert np.all(cols[2 * m:] == vd.EDDY_FIXED)
    hatch = segs[3 * m:, :, :2] - (2.0, 0.0)
    assert np.all(np.linalg.norm(hatch, axis=-1) <= 0.3 + 1e-6)  # chords inside the fixed eddy
    _, faint = vd.eddy_segments(centres, [0.1, 0.2, 0.3], [2.0, -1.0, 3.0], [False, False, True], strength=[0.0, 1.0, 0.0])
    assert np.all(faint[:m] > vd.EDDY_CCW) and np.all(faint[2 * m:] == vd.EDDY_FIXED)  # weak: paler; fixed: as is
    empty, _ = vd.eddy_segments(np.zeros((0, 2)), [], [], [])
    assert empty.shape == (0, 2, 3)


def test_trail_kernel_matches_its_numpy_reference():
    rng = np.random.default_rng(3)
    rgb = rng.uniform(0, 255, (20, 30, 3)).astype(np.float32)
    bg = np.array([255, 255, 255], np.float32)
    a = rng.uniform(-3, 33, (40, 2))
    b = a + rng.uniform(-6, 6, (40, 2))
    colours = rng.integers(0, 255, (40, 3)).astype(np.uint8)
    for line_px in (1, 2):
        ref_rgb, ref_out = vd.trail_reference(rgb.copy(), bg, 0.8, a, b, colours, line_px)
        out = np.empty((20, 30, 3), np.uint8)
        got = rgb.copy()
        vd.trail_kernel(got, bg, 0.8, a, b, colours, line_px, out)
        np.testing.assert_allclose(got, ref_rgb, atol=1e-3)
        np.testing.assert_array_equal(out, ref_out)


def test_trails_follow_particles_by_id_and_fade():
    canvas = vd.TrailCanvas((0.0, 0.0), (1.0, 0.5), max_pixels=100, line_px=1)
    assert (canvas.width, canvas.height) == (100, 50)
    red = np.array([[200, 0, 0], [0, 0, 200]], np.uint8)
    canvas.draw([7, 3], [[0.105, 0.255], [0.505, 0.105]], red, length=10)
    # the particles come back reordered (the simulation sorts them by cell): matched by id
    canvas.draw([3, 7], [[0.505, 0.105], [0.185, 0.255]], red[::-1], length=10)
    img = canvas.image()
    row = img[50 - 1 - 25]  # y = 0.255
    assert np.all(row[10:19, 0] == 200) and np.all(row[10:19, 2] == 0)  # a red line from x 0.1 to 0.18
    assert np.all(img[50 - 1 - 10, 50] == (0, 0, 200))
    for _ in range(10):
        canvas.draw([3, 7], [[0.905, 0.405], [0.905, 0.455]], red[::-1], length=10)
    faded = canvas.image()[50 - 1 - 25, 20]
    assert np.all(faded >= 240)  # 5 % of the ink left after `length` frames


def test_2d_camera_looks_down_on_the_plane_and_3d_up_is_against_gravity():
    v = vd.scene_view(2, (0.0, -0.5), (3.0, 0.5))
    assert v.up == "+y" and v.look_at == (1.5, 0.0, 0.0) and v.position[:2] == (1.5, 0.0) and v.position[2] > 0
    w = vd.scene_view(3, (0, 0, -0.3), (2, 0.5, 0.3), gravity=(1.365, -9.714, 0.0))
    assert w.up == "+y" and w.position[1] > w.look_at[1]


def test_box_outline_and_euler_angles_round_trip():
    assert vd.box_segments((0, 0), (1, 1)).shape == (4, 2, 3)
    assert vd.box_segments((0, 0, 0), (1, 2, 3)).shape == (12, 2, 3)
    for angles in ((10.0, -20.0, 30.0), (0.0, 0.0, 135.0), (-70.0, 45.0, 5.0)):
        R, _ = _rotation(3, angles)
        np.testing.assert_allclose(vd.rotation_to_euler_xyz(R), angles, atol=1e-9)


def test_measures():
    assert vd.kinetic_energy(np.array([[3.0, 4.0], [0.0, 0.0]])) == pytest.approx(6.25)
    pts = np.array([[1.0, 0.0], [-1.0, 0.0], [5.0, 5.0]])
    assert vd.density_spread(pts, np.array([1.0, 1.0, 0.0])) == pytest.approx(1.0)


# ------------------------------------------------------------------------------------------------
# sliders


def test_sliders_are_only_those_of_the_scene_and_contain_its_values():
    scene = load_scene("channel-circle")
    specs = vc.sliders_for(scene)
    keys = {s.key for s in specs}
    assert keys == {"water.alpha", "water.beta", "water.radius", "water.gamma", "water.gravity", "water.dt", "water.budget"}
    for spec in specs:
        assert "(" in spec.label and spec.label.endswith(")")  # the unit
        if spec.part in ("", "int"):
            lo, hi, step = spec.bounds(float(vc.lookup_param(scene, spec.key)), scene)
            assert lo <= vc.slider_value(spec, scene) <= hi and step > 0
    r = next(s for s in specs if s.key == "water.radius")
    lo, hi, _ = r.bounds(scene.water.radius, scene)
    assert lo > scene.water.spacing  # R must exceed h


def test_gravity_sliders_compose_the_vector():
    scene = load_scene("stream-3d")
    mag = next(s for s in vc.sliders_for(scene) if s.key == "water.gravity" and s.part == "magnitude")
    direction = next(s for s in vc.sliders_for(scene) if s.key == "water.gravity" and s.part == "direction")
    g = vc.compose_vector("water.gravity", vc.slider_value(mag, scene), vc.slider_value(direction, scene), 3,
                          scene.water.gravity)
    np.testing.assert_allclose(g, scene.water.gravity, atol=1e-9)
    wind = vc.compose_vector("smoke.eddies.wind", 2.0, 90.0, 2, (0.0, 0.0))
    np.testing.assert_allclose(wind, (0.0, 2.0), atol=1e-12)


# ------------------------------------------------------------------------------------------------
# the command line


def test_unknown_scene_is_one_line_and_exit_2(capsys):
    assert viewer_main(["--scene", "no-such-scene"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown scene 'no-such-scene'" in err[0]
    with pytest.raises(SystemExit) as exc:
        viewer_main(["--port", "70000"])
    assert exc.value.code == 2


# ------------------------------------------------------------------------------------------------
# a live viewer, no browser


@pytest.fixture(scope="module")
def tiny_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenes") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def viewer(tiny_path, tmp_path_factory):
    from flowsim_app.viewer import Viewer

    messages = []
    v = Viewer(str(tiny_path), port=0, log=messages.append, out_dir=tmp_path_factory.mktemp("out"))
    v.messages = messages
    v.start()
    v.wait_ready(60)
    yield v
    v.stop()


def test_the_stream_reaches_a_protocol_client(viewer):
    from flowsim_app.viewer_bench import count_frames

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
    from flowsim_app.viewer import Viewer

    v = Viewer("cigarette", port=0, log=lambda m: None).start()
    try:
        v.wait_ready(60)
        wait_until(lambda: {"smoke", "eddies"} <= set(v._display.nodes), what="the smoke and eddy nodes")
        keys = {s.key for s in vc.sliders_for(v.scene)}
        assert {"smoke.eddies.wind", "smoke.eddies.spawn_rate", "smoke.eddies.radius_min", "smoke.eddies.decay",
                "smoke.dissipation", "smoke.max_particles", "scene.dt"} <= keys
        assert not any(k.startswith("water.") for k in keys)
        eddies = v.scene.models_params["smoke"].eddies
        # a range above the current maximum: the maximum is raised first, so both are accepted
        lo, hi = eddies.radius_max + 0.01, eddies.radius_max + 0.05
        v.request_param("smoke.eddies.radius_range", (lo, hi))
        v.request_param("smoke.eddies.wind", vc.compose_vector("smoke.eddies.wind", 0.3, 0.0, 2, (0.0, 0.0)))
        v.request_param("smoke.dissipation", 0.02)
        wait_until(lambda: v.scene.models_params["smoke"].dissipation == 0.02, what="dissipation")
        e = v.scene.models_params["smoke"].eddies
        assert (e.radius_min, e.radius_max) == pytest.approx((lo, hi)) and e.wind == pytest.approx((0.3, 0.0))
        wait_until(lambda: "spread" in v._display.history and len(v._display.history["spread"]) >= 2,
                   what="chart samples")
        assert {"ledger_emitted", "ledger_present", "eddies"} <= set(v._display.history)
    finally:
        v.stop()


def test_float16_conversion_is_numpys_bit_for_bit():
    rng = np.random.default_rng(4)
    x = (rng.normal(size=20000) * 10.0 ** rng.uniform(-9, 6, 20000)).astype(np.float32)
    # the edges: signed zeros, inf, NaN, the largest half, halfway cases, subnormals and underflow
    edges = [0.0, -0.0, np.inf, -np.inf, np.nan, 65504, 65519.99, 65520, 1.0009766, 1.00048828125,
             6.1e-5, 5.96e-8, 2.98e-8, 2.99e-8, 1e-8]
    x = np.concatenate([x, np.array(edges, np.float32)])
    with np.errstate(over="ignore", under="ignore"):
        ref = x.astype(np.float16)
    got = vd.to_float16(x)
    same = (got.view(np.uint16) == ref.view(np.uint16)) | (np.isnan(got) & np.isnan(ref))
    assert same.all()
    assert vd.to_float16(np.ones((5, 3), np.float32)).shape == (5, 3)


def test_the_presenter_link_names_a_websocket_path_that_carries_the_token():
    from urllib.parse import parse_qs, unquote, urlsplit

    from flowsim_app.viewer import PRESENTER_PATH, Viewer

    token = "a b/c?&"  # any text: quoted in the path, then the path in the query
    v = Viewer("channel-circle", host="0.0.0.0", port=8123, presenter_token=token)
    page = urlsplit(v.presenter_url)
    assert (page.scheme, page.netloc, page.path) == ("http", "localhost:8123", "/")
    ws = urlsplit(parse_qs(page.query)["websocket"][0])  # what viser's client connects to
    assert (ws.scheme, ws.netloc) == ("ws", "localhost:8123")
    assert ws.path.startswith(PRESENTER_PATH) and unquote(ws.path[len(PRESENTER_PATH):]) == token
    assert Viewer("channel-circle", port=8123).presenter_url is None
