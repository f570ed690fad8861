"""The control panel (app/viewer/controls.py), built on a stand-in for viser's GUI: the Quality
control, Auto dt and the water method's dropdown, and what each sends."""

import threading
from types import SimpleNamespace

import pytest

from flowsim_app.viewer.controls import Controls
from flowsim_app.viewer.data import DisplaySettings
from flowsim_app.viewer.loop import SimLoop
from flowsim_core.scenes import QUALITY_LEVELS
from flowsim_core.water import WATER_SPECS
from tests.test_viewer import QUALITY, TINY


class Handle:
    """A GUI element: its label, value, options and hint, and its callbacks."""

    def __init__(self, kind, label, args, kw):
        self.kind, self.label, self.kw = kind, label, kw
        self.value = kw.get("initial_value", args[-1] if args else None)
        self.options = args[0] if kind == "dropdown" else None
        self.disabled = kw.get("disabled", False)
        self.callbacks = []

    def on_update(self, fn):
        self.callbacks.append(fn)
        return fn

    on_click = on_upload = on_update

    def fire(self, value=None):
        if value is not None:
            self.value = value
        for fn in self.callbacks:
            fn(SimpleNamespace(client=object(), target=self))

    def remove(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass


class Gui:
    """Every `add_*` of viser's GUI and scene API makes a Handle."""

    def __init__(self):
        self.handles: list[Handle] = []

    def __getattr__(self, name):
        if not name.startswith("add_"):
            raise AttributeError(name)

        def add(label="", *args, **kw):
            handle = Handle(name[4:], label, args, kw)
            self.handles.append(handle)
            return handle

        return add

    def find(self, label) -> Handle:
        return next(h for h in self.handles if h.label == label)


class Viewer:
    """The panel's Commands, recording what is requested."""

    def __init__(self, scene):
        self.scene, self.scene_names, self.display = scene, [], DisplaySettings()
        self.playing = self.recording = self.auto_dt = False
        self.sent = []

    def obstacle_list(self):
        return ()

    def mesh_choices(self):
        return []

    def __getattr__(self, name):
        if not name.startswith("request_") and name not in ("set_display", "notify", "toggle_record", "snapshot"):
            raise AttributeError(name)
        return lambda *args, **kw: self.sent.append((name, args, kw))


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
    assert tuple(quality.options) == QUALITY_LEVELS and quality.value == "balanced"
    assert "draft: water.spacing=0.04, water.radius=0.1" in quality.kw["hint"]
    quality.fire("draft")
    name, (level, origin), _ = viewer.sent[-1]
    assert (name, level, origin.panel) == ("request_quality", "draft", controls)
    _, _, plain = build(tmp_path, TINY)
    assert tuple(plain.find("Quality").options) == QUALITY_LEVELS
    assert "draft and accurate are balanced" in plain.find("Quality").kw["hint"]


def test_auto_dt_is_a_toggle_that_takes_the_dt_slider_over(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY)
    box, dt = gui.find("Auto dt"), gui.find("dt time step (s)")
    assert box.value is False and not dt.disabled
    box.fire(True)
    assert viewer.sent[-1] == ("request_auto_dt", (True,), {})
    controls.show_auto_dt(True)  # as the loop tells every panel
    assert box.value is True and dt.disabled


@pytest.mark.skipif("method" not in WATER_SPECS, reason="the water has one method yet (water.method)")
def test_the_method_dropdown_sets_the_method_with_a_reset(tmp_path):
    controls, viewer, gui = build(tmp_path, TINY)
    method = gui.find("Water method")
    assert set(method.options) >= {"paper", "pbf"} and method.value == "paper"
    method.fire("pbf")
    name, (key, value, origin), kw = viewer.sent[-1]
    assert (name, key, value, origin.panel, kw) == ("request_param", "water.method", "pbf", controls, {"reset": True})


def test_a_scene_without_water_gets_auto_dt_for_its_own_dt_and_no_method(tmp_path):
    controls, _, gui = build(tmp_path, "cigarette", named=True)
    assert not any(h.label == "Water method" for h in gui.handles)
    controls.show_auto_dt(True)
    assert gui.find("dt time step (s)").disabled  # scene.dt
