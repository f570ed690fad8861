"""The control panel (app/viewer/controls.py), built on a stand-in for viser's GUI: the Quality
control, Auto dt and the water method's dropdown, and what each sends; and what each control does
with a value its widget would never send (refused, its sender told, the value in force shown)."""

import math
import threading

import pytest

from flowsim_app.viewer.auto_quality import VIEWER_QUALITY_LEVELS
from flowsim_app.viewer.controls import Controls
from flowsim_app.viewer.data import DisplaySettings, ObstacleView
from flowsim_app.viewer.loop import SimLoop
from flowsim_core.water import WATER_SPECS
from tests.gui_stand_in import Gui
from tests.test_viewer import QUALITY, TINY


class Viewer:
    """The panel's Commands, recording what is requested."""

    def __init__(self, scene):
        self.scene, self.scene_names, self.display = scene, [], DisplaySettings()
        self.playing = self.recording = self.auto_dt = False
        self.sent = []
        self.requests = Recorder(self.sent, "requests.")

    def obstacle_list(self):
        return ()

    def mesh_choices(self):
        return []

    def __getattr__(self, name):
        if name not in ("set_display", "notify", "toggle_record", "snapshot"):
            raise AttributeError(name)
        return lambda *args, **kw: self.sent.append((name, args, kw))


class Recorder:
    """Records each call made on it in `sent`, as (prefix + name, args, kwargs)."""

    def __init__(self, sent: list, prefix: str):
        self.sent, self.prefix = sent, prefix

    def __getattr__(self, name):
        return lambda *args, **kw: self.sent.append((self.prefix + name, args, kw))


def build(tmp_path, text: str, named: bool = False):
    """A panel built for the scene `text` (a TOML file's, or a shipped scene's name if `named`)."""
    source = text
    if not named:
        source = tmp_path / "scene.toml"
        source.write_text(text)
    loop = SimLoop(panels=None, stream=None, stop=threading.Event(), ready=threading.Event(), log=print,
                   notify=None, show_scene=None, fps=30, playing=False, sim_threads=None)
    info = loop.make_session(str(source), None).info
    viewer, gui = Viewer(info.scene), Gui()
    controls = Controls(viewer, gui, Gui())
    controls.build(info)
    return controls, viewer, gui


def test_the_quality_control_offers_every_level_and_says_what_each_changes(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY + QUALITY)
    quality = gui.find("Quality")
    assert tuple(quality.options) == VIEWER_QUALITY_LEVELS == ("auto", "draft", "balanced", "accurate")
    assert quality.value == "balanced"
    assert "draft: water.spacing=0.04, water.radius=0.1" in quality.kw["hint"]
    quality.fire("draft")
    name, (level, requester), _ = viewer.sent[-1]
    assert (name, level, requester.panel) == ("requests.quality", "draft", controls)
    quality.fire("auto")
    name, (level, requester), _ = viewer.sent[-1]
    assert (name, level, requester.panel) == ("requests.quality", "auto", controls)
    _, _, plain = build(tmp_path, TINY)
    assert tuple(plain.find("Quality").options) == VIEWER_QUALITY_LEVELS
    assert "draft and accurate are balanced" in plain.find("Quality").kw["hint"]


def test_auto_dt_is_a_toggle_that_takes_the_dt_slider_over(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY)
    box, dt = gui.find("Auto dt"), gui.find("dt time step (s)")
    assert box.value is False and not dt.disabled
    box.fire(True)
    assert viewer.sent[-1] == ("requests.auto_dt", (True,), {})
    controls.show_auto_dt(True)  # as the loop tells every panel
    assert box.value is True and dt.disabled


@pytest.mark.skipif("method" not in WATER_SPECS, reason="the water has one method yet (water.method)")
def test_the_method_dropdown_sets_the_method_with_a_reset(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY)
    method = gui.find("Water method")
    assert set(method.options) >= {"paper", "pbf"} and method.value == "paper"
    method.fire("pbf")
    name, (key, value, requester), kw = viewer.sent[-1]
    assert (name, key, value, requester.panel, kw) == ("requests.param", "water.method", "pbf", controls, {"reset": True})


def test_a_scene_without_water_gets_auto_dt_for_its_own_dt_and_no_method(tmp_path):
    controls, _, gui = build(tmp_path, "cigarette", named=True)
    assert not any(h.label == "Water method" for h in gui.handles)
    controls.show_auto_dt(True)
    assert gui.find("dt time step (s)").disabled  # scene.dt


# what a browser sends: checked here whatever the widget allows


def refusals(viewer) -> list[str]:
    return [args[2] for name, args, _ in viewer.sent if name == "notify" and args[1] == "Refused"]


def requests(viewer) -> list[str]:
    return [name for name, _, _ in viewer.sent if name.startswith("requests.") or name == "set_display"]


def test_every_number_control_holds_a_float(tmp_path):
    """viser casts what a browser sends to the type of the control's value: an int control would
    make 1e30 a Python int too large for msgpack, echoed to every other browser."""
    _, _, gui = build(tmp_path, TINY)
    numbers = [h for h in gui.handles if h.kind in ("number", "slider", "multi_slider")]
    assert {h.label for h in numbers} >= {"Seed", "water budget (particles)", "Trail length (frames)", "Scale (×)"}
    for h in numbers:
        values = h.value if isinstance(h.value, tuple) else (h.value,)
        assert all(type(x) is float for x in values), (h.label, h.value)


def test_a_refused_seed_tells_its_sender_and_reset_uses_the_seed_in_force(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY)
    seed, reset = gui.find("Seed"), gui.find("Reset")
    shown = seed.value
    for bad in (1e30, -1.0, math.nan, 2.5):
        seed.fire(bad)
        assert seed.value == shown
    assert len(refusals(viewer)) == 4 and all(r.startswith("Seed: seed: ") for r in refusals(viewer))
    reset.fire()
    name, (value, requester), _ = viewer.sent[-1]
    assert (name, value, requester.panel) == ("requests.reset", int(shown), controls)
    seed.fire(7.0)
    reset.fire()
    assert viewer.sent[-1][1][0] == 7


def test_a_slider_refuses_what_is_past_its_ends_and_shows_the_scene_s_value(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY)
    alpha = gui.find("α pressure (m³/s²)")
    for bad in (1e3, -1.0, math.inf, math.nan):
        alpha.fire(bad)
        assert alpha.value == 0.02
    budget = gui.find("water budget (particles)")
    budget.fire(budget.value + 0.5)
    assert len(refusals(viewer)) == 5 and "whole number" in refusals(viewer)[-1]
    assert requests(viewer) == []
    alpha.fire(0.03)
    name, (key, value, requester), _ = viewer.sent[-1]
    assert (name, key, value, requester.panel) == ("requests.param", "water.alpha", 0.03, controls)


def test_a_dropdown_refuses_what_is_not_among_its_options(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY)
    for label, bad in (("Scene", "/etc/x.toml"), ("Scene", "../tiny"), ("Quality", "ultra"), ("Obstacle", "1: x")):
        handle = gui.find(label)
        shown = handle.value
        handle.fire(bad)
        assert handle.value == shown
    assert len(refusals(viewer)) == 4 and requests(viewer) == []


def test_a_display_setting_out_of_range_is_refused(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY)
    size = gui.find("Point size (× spacing)")
    size.fire(50.0)
    assert size.value == 1.0 and refusals(viewer) and requests(viewer) == []
    size.fire(2.0)
    assert viewer.sent[-1][:2] == ("set_display", ("point_scale", 2.0))


def test_a_panel_is_built_whole_from_any_stored_display_setting(tmp_path):
    """Before: a stored point size of 50 made viser refuse the slider, and the panel stopped there
    (no Obstacles, no Capture)."""
    controls, viewer, gui = build(tmp_path, TINY)
    whole = [h.label for h in gui.handles]
    object.__setattr__(viewer.display, "point_scale", 50.0)  # past DisplaySettings' own check
    object.__setattr__(viewer.display, "trail_length", math.nan)
    gui.handles.clear()
    controls.build(controls.info)
    assert [h.label for h in gui.handles] == whole
    assert gui.find("Point size (× spacing)").value == 3.0 and gui.find("Trail length (frames)").value == 30.0


def test_a_gizmo_refuses_a_pose_that_is_not_one_and_moves_back(tmp_path):
    view = ObstacleView(4, "cube.stl", None, (0.2, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 1.0)
    controls, viewer, gui = build(tmp_path, TINY)
    viewer.obstacle_list = lambda: (view,)
    controls.sync_gizmos((view,))
    gizmo = controls.scene_api.handles[-1]
    for position, wxyz in (((math.nan, 0, 0), (1, 0, 0, 0)), ((0.2, 0, 0), (0, 0, 0, 0)), ((1e300, 0, 0), (1, 0, 0, 0))):
        gizmo.position, gizmo.wxyz = position, wxyz
        gizmo.fire()
        assert gizmo.position == view.position and gizmo.wxyz == view.wxyz
    assert len([n for n, a, _ in viewer.sent if n == "notify" and a[1] == "Refused"]) == 3
    assert requests(viewer) == []
    gizmo.position, gizmo.wxyz = (0.25, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
    gizmo.fire()
    name, (uid, position, wxyz, requester), _ = viewer.sent[-1]
    assert (name, uid, tuple(position), requester.panel) == ("requests.pose", 4, (0.25, 0.0, 0.0), controls)


# a 3D scene's rings (slider_specs.ring_sliders): the wind's speed and angles, the two ranges

WIND = "smoke.eddies.wind"
SPEED, AZIMUTH, ELEVATION = "wind speed (m/s)", "wind azimuth (° from +x)", "wind elevation (°)"


def wind_of(m: float, azimuth: float, elevation: float) -> tuple[float, float, float]:
    """(m cos e cos a, m sin e, m cos e sin a): azimuth from +x toward +z, elevation above x-z."""
    a, e = math.radians(azimuth), math.radians(elevation)
    return m * math.cos(e) * math.cos(a), m * math.sin(e), m * math.cos(e) * math.sin(a)


def test_the_ring_sliders_send_the_wind_s_3_vector_and_each_range_as_its_own_key(tmp_path):
    controls, viewer, gui = build(tmp_path, "chimney-3d", named=True)
    numbers = [h for h in gui.handles if h.kind in ("slider", "multi_slider")]
    for h in numbers:  # viser casts what a browser sends to the value's type (test_every_number_...)
        assert all(type(x) is float for x in (h.value if isinstance(h.value, tuple) else (h.value,))), h.label
    gui.find(ELEVATION).fire(30.0)  # the speed (0.5 m/s, the file's) and the azimuth (0) kept
    name, (key, value, requester), _ = viewer.sent[-1]
    assert (name, key, requester.panel) == ("requests.param", WIND, controls)
    assert value == pytest.approx(wind_of(0.5, 0.0, 30.0), abs=1e-15)  # the formula, to rounding
    gui.find(AZIMUTH).fire(-120.0)
    assert viewer.sent[-1][1][1] == pytest.approx(wind_of(0.5, -120.0, 30.0), abs=1e-15)
    for label, key in (("ring circulation range (m²/s)", "smoke.eddies.circulation_range"),
                       ("ring radius range (m)", "smoke.eddies.radius_range")):
        lo, hi = gui.find(label).args[:2]
        sent = (lo + 0.25 * (hi - lo), lo + 0.5 * (hi - lo))
        gui.find(label).fire(sent)
        assert viewer.sent[-1][:2] == ("requests.param", (key, sent, viewer.sent[-1][1][2])), viewer.sent[-1]


def test_a_ring_slider_refuses_what_its_widget_would_never_send(tmp_path):
    controls, viewer, gui = build(tmp_path, "chimney-3d", named=True)
    bad = {AZIMUTH: (181.0, -540.0, math.nan, math.inf, 1e30), ELEVATION: (90.5, -91.0, math.nan, -math.inf),
           "ring circulation range (m²/s)": ((0.09, 0.03), (0.03, math.nan), (0.0, 10.0), (0.03,), 0.05),
           "ring radius range (m)": ((0.35, 0.15), (-1.0, 0.2), (0.1, 0.2, 0.3))}
    for label, values in bad.items():
        handle = gui.find(label)
        shown = handle.value
        for value in values:
            handle.fire(value)
            assert handle.value == shown, (label, value)
    assert len(refusals(viewer)) == sum(map(len, bad.values())) and requests(viewer) == []
    assert any("not ordered" in r for r in refusals(viewer))


def test_an_angle_a_zero_or_vertical_wind_has_not_stays_as_last_shown(tmp_path):
    controls, viewer, gui = build(tmp_path, "vortex-ring", named=True)  # no wind
    azimuth, elevation, speed = gui.find(AZIMUTH), gui.find(ELEVATION), gui.find(SPEED)
    assert (azimuth.value, elevation.value, speed.value) == (0.0, 0.0, 0.0)
    azimuth.fire(40.0)
    elevation.fire(10.0)
    assert viewer.sent[-1][1][1] == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)  # still no wind
    controls.show_param(WIND, viewer.scene)  # the loop shows the scene's wind, still zero
    assert (azimuth.value, elevation.value) == (40.0, 10.0)
    azimuth.fire(math.nan)  # refused: the angle in force shown again, the one last shown
    assert azimuth.value == 40.0
    speed.fire(0.2)
    assert viewer.sent[-1][1][1] == pytest.approx(wind_of(0.2, 40.0, 10.0), abs=1e-15)
    viewer.scene = viewer.scene.with_value(WIND, [0.0, 0.3, 0.0])  # set elsewhere: straight up
    controls.show_param(WIND, viewer.scene)
    assert (azimuth.value, elevation.value, speed.value) == (40.0, 90.0, pytest.approx(0.3, abs=1e-15))
    viewer.scene = viewer.scene.with_value(WIND, list(wind_of(0.4, -150.0, -30.0)))
    controls.show_param(WIND, viewer.scene)
    # 1e-12 degrees: atan2 of the rounded components
    assert azimuth.value == pytest.approx(-150.0, abs=1e-12) and elevation.value == pytest.approx(-30.0, abs=1e-12)
