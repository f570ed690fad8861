"""The viewer in a real browser: headless Chromium (Debian's, no download) driven by Playwright.

One viewer (channel-circle, in this process, on a free port) and one page serve the module. In CI
(env CI set) a missing browser fails these tests; elsewhere it skips them, saying why.
"""

import os
import time

import numpy as np
import pytest
import trimesh

from flowsim_app.viewer import Viewer
from tests.browser import canvas_variance, chromium, missing_browser, slider, text_field, wait_for_clients, wait_until

MISSING = missing_browser()


def _require_browser():
    if MISSING is None:
        return
    if os.environ.get("CI"):
        pytest.fail(f"CI must run the browser tests, but {MISSING}")
    pytest.skip(MISSING)



def type_into(page, field, text):
    """Replace the field's text, without Playwright's wait for a still page (a software-rendered
    3D view rarely is)."""
    field.focus()
    page.keyboard.press("Control+A")
    page.keyboard.insert_text(text)


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    _require_browser()
    # one core for the steps, the other for the browser's software rendering
    v = Viewer("channel-circle", port=0, out_dir=tmp_path_factory.mktemp("captures"), log=lambda m: None,
               sim_threads=1, fps=15)
    v.start()
    v.wait_ready(120)
    yield v
    v.stop()


@pytest.fixture(scope="module")
def browser(viewer):
    with chromium() as (b, new_page):
        yield new_page


@pytest.fixture(scope="module")
def page(viewer, browser):
    p = browser(viewer.url)
    p.get_by_role("button", name="Pause").wait_for(timeout=60_000)
    wait_for_clients(viewer.server, 1)
    return p


def test_the_scene_nodes_exist(viewer, page):
    scene_nodes = viewer.nodes  # the test checks the nodes sent to viser
    assert {"water", "trails", "walls"} <= set(scene_nodes.nodes)
    assert len(scene_nodes.meshes) == 1  # the circular obstacle
    assert len(viewer.controls) == 1 and viewer.controls[0].client is None  # one panel, shared
    assert page.get_by_text("Live").count() >= 1


def test_the_live_panel_and_the_speed_controls_reach_the_page(viewer, page):
    page.get_by_text("× real time").first.wait_for(timeout=30_000)
    page.get_by_text("margin").first.wait_for(timeout=30_000)
    for label in ("Quality", "Auto dt"):
        assert page.get_by_text(label, exact=True).count() >= 1


def test_moving_a_slider_changes_the_parameter_live(viewer, page):
    beta = viewer.scene.water.beta
    steps = viewer.sim.step_count
    thumb = slider(page, "β viscosity (per clock)")
    thumb.focus()
    for _ in range(5):  # the keyboard, not thumb.press: that waits for the page to be still
        page.keyboard.press("ArrowRight")
    wait_until(lambda: abs(viewer.scene.water.beta - (beta + 0.05)) < 1e-9, what="beta to change by 5 steps")
    assert viewer.sim.step_count >= steps  # live: no reset


def test_pause_stops_the_stream_and_play_resumes_it(viewer, page):
    page.get_by_role("button", name="Pause").dispatch_event("click")
    wait_until(lambda: not viewer.playing, what="pause")
    time.sleep(0.3)
    steps, frames = viewer.sim.step_count, viewer.frames_shown
    time.sleep(1.0)
    assert viewer.sim.step_count == steps
    assert viewer.frames_shown <= frames + 1
    page.get_by_role("button", name="Step").dispatch_event("click")
    wait_until(lambda: viewer.sim.step_count == steps + 1, what="a single step")
    page.get_by_role("button", name="Play").dispatch_event("click")
    wait_until(lambda: viewer.sim.step_count > steps + 3, what="steps after play")
    page.get_by_role("button", name="Pause").wait_for(timeout=10_000)


def test_an_uploaded_stl_becomes_an_obstacle_the_particles_avoid(viewer, page, tmp_path):
    path = tmp_path / "block.stl"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(path)
    before = len(viewer.sim.obstacles)
    page.locator("input[type=file]").set_input_files(str(path))
    wait_until(lambda: len(viewer.sim.obstacles) == before + 1, timeout=60, what="the obstacle")
    ob = viewer.sim.obstacles[before]
    assert np.allclose(ob.translate, (1.5, 0.0))  # at the domain's centre
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 5, what="steps with the obstacle")
    water = viewer.sim.water
    assert ob.exact_inside(water.positions).sum() == 0
    assert viewer.sim.obstacles.deepest_penetration(water.positions) == 0.0
    near = np.abs(water.positions - (1.5, 0.0)).max(axis=1) < 0.25  # particles are all around it
    assert near.sum() > 50
    wait_until(lambda: len(viewer.nodes.meshes) == before + 1, what="its mesh in the scene")
    # moved with its gizmo (as a drag reports it): the flow sees the new pose, the grid is not rebuilt
    grid = ob.grid
    uid = viewer.obstacle_list()[before].uid
    viewer.requests.pose(uid, (1.7, 0.1, 0.0), (1.0, 0.0, 0.0, 0.0))
    wait_until(lambda: np.allclose(ob.translate, (1.7, 0.1)), what="the pose")
    assert ob.grid is grid


def test_a_bad_upload_is_refused_with_a_notification_and_the_scene_runs_on(viewer, page, tmp_path):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"this is not a mesh at all\n" * 10)
    before = len(viewer.sim.obstacles)
    page.locator("input[type=file]").set_input_files(str(bad))
    page.get_by_text("Mesh rejected").first.wait_for(timeout=30_000)
    steps = viewer.sim.step_count
    wait_until(lambda: viewer.sim.step_count > steps + 3, what="steps after the bad upload")
    assert len(viewer.sim.obstacles) == before
    empty = tmp_path / "empty.obj"
    empty.write_bytes(b"")
    page.locator("input[type=file]").set_input_files(str(empty))
    page.get_by_text("empty file").first.wait_for(timeout=30_000)
    assert len(viewer.sim.obstacles) == before


def test_snapshot_and_recording_write_files(viewer, page):
    path = viewer.snapshot()
    assert path is not None and path.suffix == ".png"
    assert canvas_variance(path.read_bytes()) > 100.0
    viewer.toggle_record()
    shown = viewer.frames_shown
    wait_until(lambda: viewer.frames_shown > shown + 3, what="recorded frames")
    out = viewer.toggle_record()
    assert out.suffix == ".viser" and out.stat().st_size > 10_000


def test_a_screenshot_is_not_blank(viewer, page):
    # late in the module: after a screenshot the software-rendered page answers slowly for a while
    shown = viewer.frames_shown
    wait_until(lambda: viewer.frames_shown > shown + 3, what="frames")
    # the 3D view left of the control panel (a page screenshot: an element screenshot waits long
    # for the ever-changing canvas to be "stable")
    size = page.viewport_size
    shot = page.screenshot(clip={"x": 0, "y": 0, "width": size["width"] * 0.6, "height": size["height"]})
    assert canvas_variance(shot) > 100.0


def test_presenter_link_gives_that_browser_the_controls_and_the_others_watch(viewer, browser, page):
    # the last test: the module's page and viewer rest, leaving the CPU to these two browsers
    page.close()
    viewer.requests.play(False)
    v = Viewer("narrows", port=0, presenter_token="s3cret", log=lambda m: None, sim_threads=1, playing=False, fps=15)
    v.start()
    try:
        v.wait_ready(120)
        assert "s3cret" in v.presenter_url
        presenter, watcher = browser(v.presenter_url), browser(v.presenter_url.replace("s3cret", "guess"))
        presenter.get_by_role("button", name="Play").wait_for(timeout=60_000)
        text_field(watcher, "Presenter token").wait_for(timeout=60_000)
        assert watcher.get_by_role("button", name="Play").count() == 0  # a guessed link only watches
        assert watcher.get_by_text("Live").count() >= 1  # watchers still see the live panel
        type_into(watcher, text_field(watcher, "Presenter token"), "wrong")
        watcher.get_by_role("button", name="Unlock controls").dispatch_event("click")
        watcher.get_by_text("Wrong token").first.wait_for(timeout=30_000)
        assert watcher.get_by_role("button", name="Play").count() == 0
        type_into(watcher, text_field(watcher, "Presenter token"), "s3cret")  # the token by hand
        watcher.get_by_role("button", name="Play").wait_for(timeout=30_000)
        presenter.get_by_role("button", name="Play").dispatch_event("click")
        wait_until(lambda: v.playing, what="the presenter's play")
        presenter.close()
        watcher.close()
    finally:
        v.stop()
