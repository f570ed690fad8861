"""A shipped scene at its own settings never trips the guard, whatever a presenter did before.

Every shipped scene at every quality level runs through the viewer's simulation loop (SimLoop,
one turn at a time, as its thread runs them) and its control panel (Controls, on a stand-in for
viser's GUI), with what a presenter does: each slider of the scene moved and put back, Reset, a
switch to another scene and back, a slider of the old panel moved while the new scene loads. No
step may be rolled back, and once every slider is back, and after each switch, the scene runs on
its file's parameters (load_scene's, at that level).

Steps are coarse, for the suite's time: a few after each slider move and put-back (one turn of
the loop's thread runs about that many at a frame's pace), STEPS once every slider is back, after
Reset and after each switch.
"""

from __future__ import annotations

import math
import threading
from dataclasses import asdict

import pytest

from flowsim_app.viewer.controls import Controls, Panels
from flowsim_app.viewer.data import DisplaySettings
from flowsim_app.viewer.loop import SimLoop
from flowsim_app.viewer.sliders import sliders_for
from flowsim_core import load_scene
from flowsim_core.scenes import QUALITY_LEVELS, scene_names
from tests.gui_stand_in import Gui, Handle

STEPS_AFTER_MOVE = 3  # steps after each slider move and after each put-back
STEPS = 24  # steps after Reset and after each switch
MOVE = 0.05  # a slider move: this share of its span, toward its lower end where there is room
AWAY = {"water": "inflow-both-sides", "other": "cigarette"}  # the cheap scene switched to and back from


# -- a panel without a browser ------------------------------------------------------------------


class Presenter:
    """The panel's Commands, as the Viewer is, straight onto the loop: a scene switch or a reload
    builds its session on this thread (the loop swaps it in at its next turn)."""

    def __init__(self, loop: SimLoop):
        self.loop = loop
        self.scene_names = scene_names()
        self.display = DisplaySettings()
        self.recording = False
        self.requests = WaitingRequests(loop.requests)

    playing = property(lambda self: self.loop.running.playing)
    auto_dt = property(lambda self: self.loop.running.auto is not None)
    scene = property(lambda self: self.loop.running.session.sim.scene)

    def obstacle_list(self):
        return self.loop.running.obstacle_views

    def mesh_choices(self):
        return []

    def notify(self, client, title, body, colour, **kw):
        return self.loop.running.notify(client, title, body, colour, **kw)


class WaitingRequests:
    """The loop's requests, with a scene switch or a reload built on the calling thread."""

    def __init__(self, requests):
        self._requests = requests

    def switch(self, name, requester=None, wait=False):
        self._requests.switch(name, requester, wait=True)

    def quality(self, quality, requester=None, wait=False):
        self._requests.quality(quality, requester, wait=True)

    def __getattr__(self, name):
        return getattr(self._requests, name)


class Notes:
    """The loop's `notify`: (title, body) of each notification."""

    def __init__(self):
        self.sent: list[tuple[str, str]] = []

    def __call__(self, client, title, body, colour, **kw):
        self.sent.append((title, body))
        return []

    def titled(self, title) -> list[str]:
        return [b for t, b in self.sent if t == title]


class Frames:
    def publish(self, frame):
        pass


def presenter(scene: str, quality: str):
    """(loop, gui, notes): `scene` at `quality`, swapped in and shown on one panel, paused."""
    notes, panels = Notes(), Panels()
    loop = SimLoop(panels=panels, stream=Frames(), stop=threading.Event(), ready=threading.Event(),
                   log=lambda m: None, notify=notes, show_scene=panels.build, fps=30, playing=False,
                   sim_threads=None, quality=quality)
    gui = Gui()
    panels.add(Controls(Presenter(loop), gui, Gui()), None)
    loop.requests.switch(scene, wait=True)
    loop.run_commands()
    return loop, gui, notes


def run(loop: SimLoop, notes: Notes, steps: int) -> None:
    """One turn of the loop's thread (what was posted), then `steps` steps as Step clicks make
    them; stops at a rolled-back step (the guard would only repeat it)."""
    loop.run_commands()
    s = loop.running.session
    s.step_requests = steps
    while s.step_requests and not notes.titled("Step rolled back"):
        loop.run_steps(s, math.inf)


def scene_sliders(loop: SimLoop, gui: Gui) -> list[Handle]:
    """The parameter sliders of the scene running now, as its panel's last build made them."""
    return [gui.latest(spec.label) for spec in sliders_for(loop.running.session.sim.scene)]


def moved(handle: Handle):
    """A value `handle` can send, MOVE of its span from its own, on one of its steps."""
    lo, hi, step = (float(x) for x in handle.args[:3])
    d = MOVE * (hi - lo)

    def snap(x):
        return min(max(lo + round((x - lo) / step) * step, lo), hi)

    if handle.kind == "multi_slider":  # a range: its upper end moves
        a, b = handle.value
        room = float(handle.kw.get("min_range", step))
        return (a, snap(b - d) if b - d >= a + room else snap(b + d))
    v = float(handle.value)
    return snap(v - d) if v - d >= lo else snap(v + d)


def assert_runs_its_file(loop: SimLoop, quality: str) -> None:
    """The running scene's checked parameters are its file's at `quality` (a slider put back
    writes the default it shows into the tables, as a file might: the checked values are
    compared; a vector slider's put-back goes through a magnitude and a direction)."""
    scene = loop.running.session.sim.scene
    expected = load_scene(loop.running.session.info.source, quality=quality)
    assert_same_tables(checked(scene), checked(expected), scene.name)


def checked(scene) -> dict:
    out = {name: asdict(params) for name, params in scene.models_params.items()}
    out.update(domain=asdict(scene.domain), obstacles=[asdict(o) for o in scene.obstacles], dt=scene.dt)
    if scene.water is not None:
        out["water"] = asdict(scene.water)
    return out


def assert_same_tables(a, b, where: str) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), (where, sorted(a), sorted(b))
        for k in a:
            assert_same_tables(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b):
        for k, (x, y) in enumerate(zip(a, b)):
            assert_same_tables(x, y, f"{where}[{k}]")
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        # 1e-12: cos and sin of the direction slider's atan2 round a vector by a few ulps
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12), (where, a, b)
    else:
        assert a == b, (where, a, b)


# -- the defect: a slider's value for the scene before ------------------------------------------


def test_a_slider_moved_while_another_scene_loads_is_not_applied_to_it():
    """channel-circle's α slider, dragged while narrows loads, sent its last value (0.03 m^3/s^2,
    within the slider's [0, 0.1]) as narrows was swapped in. Applied to narrows, whose own α is
    0.01, it put its dt of 2 ms 31 % past the rule (a) bound, unseen (narrows' panel shows its own
    α); after a Reset, which clears the guard's blame, narrows ran away at step 43 (26.4 m/s, over
    the guard's 25 m/s: 50 times its 0.5 m/s inflow) "with no setting changed"."""
    loop, gui, notes = presenter("channel-circle", "balanced")
    run(loop, notes, STEPS_AFTER_MOVE)
    alpha = gui.latest("α pressure (m³/s²)")
    gui.latest("Scene").fire("narrows")  # built now; the loop swaps it in at its next turn
    alpha.fire(0.03)  # channel-circle's panel, still on show
    run(loop, notes, 1)
    assert loop.running.session.info.name == "narrows"
    gui.latest("Reset").fire()
    run(loop, notes, 60)
    assert loop.running.session.sim.step_count == 60 and not notes.titled("Step rolled back"), notes.titled("Step rolled back")
    assert_runs_its_file(loop, "balanced")
    assert any("water.alpha" in b and "not applied" in b for b in notes.titled("Setting refused")), notes.sent


# -- the sweep ----------------------------------------------------------------------------------


@pytest.mark.parametrize("quality", QUALITY_LEVELS)
@pytest.mark.parametrize("name", scene_names())
def test_a_presenter_s_controls_leave_a_shipped_scene_that_never_trips_the_guard(name, quality):
    loop, gui, notes = presenter(name, quality)
    run(loop, notes, STEPS_AFTER_MOVE)
    sliders = scene_sliders(loop, gui)
    assert sliders, f"{name} has no slider"
    for handle in sliders:
        shown = handle.value
        handle.fire(moved(handle))
        run(loop, notes, STEPS_AFTER_MOVE)
        handle.fire(shown)
        run(loop, notes, STEPS_AFTER_MOVE)
    refused = notes.titled("Setting refused") + notes.titled("Refused")
    assert not refused, refused  # every move was one the panel and the scene take
    assert_runs_its_file(loop, quality)
    run(loop, notes, STEPS)  # on, with every slider back
    gui.latest("Reset").fire()
    run(loop, notes, STEPS)
    assert loop.running.session.sim.step_count == STEPS
    away = AWAY["water" if loop.running.session.sim.water is not None else "other"]
    for there in (away, name):
        before = scene_sliders(loop, gui)
        gui.latest("Scene").fire(there)  # built now; the loop swaps it in at its next turn
        before[0].fire(moved(before[0]))  # the old panel's slider, moved while the new scene loads
        run(loop, notes, STEPS)
        assert loop.running.session.info.name == there
        assert_runs_its_file(loop, quality)
    assert loop.running.session.sim.step_count == STEPS
    assert not notes.titled("Step rolled back"), notes.titled("Step rolled back")
