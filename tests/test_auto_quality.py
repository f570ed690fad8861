"""The viewer's auto quality level (app/viewer/auto_quality.py): the controller on a fake clock, the
ladders built from the chart, and a rung change applied to a running simulation."""

import math
import threading
from dataclasses import replace

import numpy as np
import pytest

from flowsim_app.chart.ladder import HEADROOM, RUNG_RATIO, Rung, build_ladder, start_rung
from flowsim_app.viewer import auto_quality as aq
from flowsim_app.viewer.auto_quality import DOWN_WITHIN, HOLD, SAMPLE_EVERY, AutoQuality, tick
from flowsim_core import Guard, Simulation, load_scene
from flowsim_core.stability import safe_bounds


def ladder(costs):
    """Rungs of these expected costs (wall s per simulated s), cheapest first."""
    return [Rung((f"water.dt={k}",), "paper", 0.02 / RUNG_RATIO**k, 1e-3, 1.0, None, c, "test") for k, c in
            enumerate(costs)]


def run(controller, rtf_at, until, start=0.0):
    """Feed the controller a sample every SAMPLE_EVERY s of the fake clock: rtf_at(t, rung index).
    Returns the changes as (t, new index)."""
    changes = []
    t = start
    while t < until:
        index = controller.observe(t, rtf_at(t, controller.index))
        if index is not None:
            changes.append((t, index))
        t += SAMPLE_EVERY
    return changes


def test_hysteresis_no_second_change_within_the_hold():
    c = AutoQuality(ladder([0.01, 0.012, 0.014, 0.017, 0.02, 0.024]), 0)
    changes = run(c, lambda t, k: 50.0, 120.0)  # far faster than real time on every rung: it climbs
    assert [k for _, k in changes] == [1, 2, 3, 4, 5]
    times = [0.0] + [t for t, _ in changes]
    assert all(b - a >= HOLD for a, b in zip(times, times[1:]))


def test_step_down_within_three_seconds_of_a_slowdown():
    costs = [0.5, 0.8, 1.6]  # rung 1 runs at 1.25x, and rung 2 would run at 0.63x: it stays on 1
    c = AutoQuality(ladder(costs), 1)
    slow_from = 40.0

    def rtf(t, k):
        return (1.0 if t < slow_from else 0.5) / costs[k]  # the host halves its speed at 40 s

    changes = run(c, rtf, 60.0)
    assert changes[0][1] == 0
    assert slow_from < changes[0][0] <= slow_from + DOWN_WITHIN
    assert len(changes) == 1  # rung 0 runs at 1.0 / 0.5 * 0.5 = 1x: no lower to go, no reason to climb


@pytest.mark.parametrize("cheapest_cost, host, changes_to", [(1.0, 0.3, []), (1.0, 0.7, [1]), (0.1, 0.3, [1, 0])])
def test_no_step_down_onto_a_rung_outside_the_target_where_no_rung_would_keep_up(cheapest_cost, host, changes_to):
    # rungs 0 and 1 miss the scene's accuracy target, rung 2 (cost 2) meets it; from rung 2 at
    # `host` x real time rung 1 (cost 1.2) reads host x 2 / 1.2 and rung 0 host x 2 / cheapest_cost:
    # at 0.3x neither keeps up with a rung 0 of cost 1 (stay: no real time for the accuracy lost);
    # at 0.7x rung 1 does (1.17x); with a rung 0 of cost 0.1 (6x) it steps down through rung 1 (0.5x)
    costs = [cheapest_cost, 1.2, 2.0]
    rungs = [replace(r, within_target=k == 2) for k, r in enumerate(ladder(costs))]
    c = AutoQuality(rungs, 2)
    changes = run(c, lambda t, k: 2.0 * host / costs[k], 40.0)
    assert [k for _, k in changes] == changes_to
    if not changes_to:
        assert "misses the scene's accuracy target" in c.text()


def test_dam_break_3d_starts_at_its_cheapest_rung_within_the_target():
    # no rung of it keeps up on the chart's one core, and the paper's model at h = 1 cm and 0.84 cm
    # is 16.7 % and 13.4 % from Martin & Moyce, outside the 10 % target: auto starts at the PBF draft
    rungs = build_ladder("dam-break-3d")
    k = start_rung(rungs)
    assert rungs[k].method == "pbf" and rungs[k].within_target and rungs[k].error <= 0.10
    assert all(r.within_target is False for r in rungs[:k])


@pytest.mark.parametrize("next_cost, climbs", [(1.6, True), (1.8, False)])
def test_step_up_only_with_headroom(next_cost, climbs):
    # on rung 0 at 2x real time, rung 1 is predicted at 2 / next_cost: 1.25x climbs, 1.11x does not
    c = AutoQuality(ladder([1.0, next_cost]), 0)
    changes = run(c, lambda t, k: 2.0 / [1.0, next_cost][k], 60.0)
    assert (2.0 / next_cost >= HEADROOM) == climbs
    assert [k for _, k in changes] == ([1] if climbs else [])
    if not climbs:
        assert "predicted at 1.1× real time" in c.text()


def test_no_oscillation_on_a_noisy_rtf():
    # the cost model is wrong about rung 3 (it costs 1.5x what the ladder expects: it runs at 0.87x,
    # not 1.3x); every sample is off by up to 30 %, uniformly at random
    expected = [0.25, 0.4, 0.6, 0.77, 1.2]
    true = [0.25, 0.4, 0.6, 1.15, 1.8]
    rng = np.random.default_rng(1)
    c = AutoQuality(ladder(expected), 0)
    changes = run(c, lambda t, k: (1.0 / true[k]) * rng.uniform(0.7, 1.3), 600.0)
    path = [0] + [k for _, k in changes]
    steps = np.diff(path)
    reversals = int(np.sum(steps[1:] * steps[:-1] < 0))
    # up to 3 (predicted 1.3x), which cannot hold, one corrective step back down, and then its
    # measured ratio keeps it on rung 2 (1.67x) for the remaining nine minutes
    assert path == [0, 1, 2, 3, 2]
    assert reversals == 1
    assert changes[-1][0] < 60.0


def test_text_says_what_and_why():
    c = AutoQuality([Rung(("water.method=pbf",), "pbf", 0.025, 3e-3, 1.0, None, 0.5, "test")], 0)
    run(c, lambda t, k: 1.1, 5.0)
    assert c.text().startswith("auto: PBF, h = 2.5 cm, dt = 3 ms (rung 1 of 1), 1.1× real time: ")
    assert "the most accurate rung" in c.text()


def test_stream_3d_ladder_steps_by_at_most_the_rung_ratio_inside_the_safe_region():
    rungs = build_ladder("stream-3d")
    spacings = sorted({r.spacing for r in rungs}, reverse=True)
    assert spacings[0] == pytest.approx(0.02) and spacings[-1] == pytest.approx(0.015)  # draft ... balanced
    assert all(a / b <= RUNG_RATIO * (1 + 1e-9) for a, b in zip(spacings, spacings[1:]))
    assert len(rungs) > 3  # finer than the three levels
    works = [r.work for r in rungs]
    assert works == sorted(works)  # cheapest first
    for r in rungs:
        assert safe_bounds(load_scene("stream-3d", list(r.overrides))).margin >= 1.0


def test_dam_break_3d_ladder_is_a_front_and_its_costs_scale_as_h_to_the_minus_four():
    rungs = build_ladder("dam-break-3d")
    costs = [r.cost for r in rungs]
    errors = [r.error for r in rungs]
    assert costs == sorted(costs) and errors == sorted(errors, reverse=True)  # dearer is more accurate
    coarse, moved = rungs[0], rungs[1]  # the chart's h = 1 cm point, and it moved one rung finer
    assert coarse.spacing == pytest.approx(0.01) and moved.spacing == pytest.approx(0.01 / RUNG_RATIO)
    # in 3D at a fixed share of a bound that scales as h, the work N / dt ~ h^-4 (dt rounded to 4 digits)
    assert moved.work / coarse.work == pytest.approx(RUNG_RATIO**4, rel=1e-3)
    # and its cost per particle-step lies between the two charted paper points' (h = 1 cm, h = 5 mm)
    per_step = [2.01662 / (1000 / 0.0005), 35.4113 / (8000 / 0.00025)]  # docs/chart/chart.csv
    assert min(per_step) < moved.cost / moved.work < max(per_step)
    # its error lies between the two charted paper points (h = 1 cm: 16.7 %, h = 5 mm: 6.8 %)
    assert 0.068 < moved.error < 0.167


def test_a_fire_draft_that_releases_half_the_particles_is_predicted_to_cost_half():
    # flame-3d's draft releases 750 fire particles a second against balanced's 1500 (balanced costs
    # 2.08x, `python -m tools.level_cost flame-3d`): not charted, its rungs are ordered and predicted
    # by the fire's rate over dt; accurate is a quarter of the clock, four times the work
    draft, balanced, accurate = build_ladder("flame-3d")
    assert balanced.work / draft.work == pytest.approx(2.0)
    assert accurate.work / balanced.work == pytest.approx(4.0, rel=1e-4)
    # so auto does not climb from a draft at 1.2x real time to a balanced level it predicts at 0.6x
    controller = AutoQuality([draft, balanced, accurate], index=0)
    assert run(controller, lambda t, k: 1.2 if k == 0 else 0.6, 60.0) == []


class _Session:
    def __init__(self, scene_name, rung):
        scene, self.auto_quality = aq.scene_for(scene_name, (), aq.AUTO, rung)
        self.sim = Simulation(scene)
        self.guard = Guard(self.sim)


def test_a_finer_rung_is_applied_live_by_relaying_the_water_and_a_method_change_asks_for_a_restart():
    s = _Session("dam-break-3d", 0)
    ladder_ = s.auto_quality.controller.ladder
    for _ in range(20):
        s.guard.step()
    n0, h0 = s.sim.water.count, s.sim.scene.water.spacing
    t, change = 0.0, None
    while change is None and t < 30.0:
        t += SAMPLE_EVERY
        s.sim.time += 10 * SAMPLE_EVERY  # a fake clock at 10x real time: the controller climbs
        change = tick(s, t, playing=True)
    assert change is not None and change.live and change.index == 1
    h1 = ladder_[1].spacing
    assert s.sim.scene.water.spacing == pytest.approx(h1)
    assert s.sim.water.count == round(n0 * (h0 / h1) ** 3)
    assert s.guard.step() is None  # the guard's last good state is the re-laid water's
    change = None
    while change is None and t < 60.0:
        t += SAMPLE_EVERY
        s.sim.time += 10 * SAMPLE_EVERY
        change = tick(s, t, playing=True)
    assert change is not None and not change.live and change.index == 2  # paper -> PBF
    assert "method" in change.message
    assert math.isclose(s.sim.scene.water.spacing, h1)  # left as it was, for the caller's restart


def test_the_viewer_loop_runs_auto_and_applies_a_rung_live_then_restarts_for_a_method_change():
    from flowsim_app.viewer.controls import Panels
    from flowsim_app.viewer.loop import SimLoop
    from tests.browser import wait_until
    from tests.test_viewer_loop import Notes, Stream

    notes = Notes()
    lp = SimLoop(panels=Panels(), stream=Stream(), stop=threading.Event(), ready=threading.Event(), log=lambda m: None,
                 notify=notes, show_scene=lambda info: None, fps=30, playing=True, sim_threads=None, quality=aq.AUTO)
    lp.running.swap(lp.make_session("dam-break-3d", 3, (), lp.running.quality, rung=0))  # its cheapest rung, the paper's model
    s = lp.running.session
    ladder_ = s.auto_quality.controller.ladder
    assert lp.running.quality == s.info.quality == aq.AUTO
    assert s.sim.scene.water.spacing == pytest.approx(ladder_[0].spacing)
    assert aq.panel_text(s).startswith("auto: paper, h = 1 cm")
    t = 0.0
    while s.sim.scene.water.spacing == pytest.approx(ladder_[0].spacing) and t < 30.0:
        t += SAMPLE_EVERY
        s.sim.time += 10 * SAMPLE_EVERY  # 10x real time on a fake clock
        lp.auto_quality_turn(s, t)
    assert s.sim.scene.water.spacing == pytest.approx(ladder_[1].spacing) and lp.running.session is s  # live: no restart
    while s.auto_quality.restart is None and t < 60.0:
        t += SAMPLE_EVERY
        s.sim.time += 10 * SAMPLE_EVERY
        lp.auto_quality_turn(s, t)
    assert any("a change of method" in body for body in notes.to(None, "Auto quality"))
    wait_until(lambda: lp.requests.pending(), what="the restarted session", timeout=60)
    lp.run_commands()
    assert lp.running.session is not s and lp.running.session.sim.scene.water.method == "pbf"
    assert lp.running.session.auto_quality.controller.index == 2 and lp.running.session.info.quality == aq.AUTO


def test_the_command_lines_overrides_win_over_the_rungs_as_over_a_fixed_level():
    scene, auto = aq.scene_for("stream-3d", ("water.budget=55555",), aq.AUTO)
    rung = auto.controller.rung
    assert "water.budget=24000" in rung.overrides  # the draft's budget, which the override replaces
    assert scene.water.budget == 55555 and scene.water.spacing == pytest.approx(rung.spacing)
    assert load_scene("stream-3d", ["water.budget=55555"], quality="draft").water.budget == 55555  # as a level
