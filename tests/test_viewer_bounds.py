"""Speed against accuracy in the viewer (app/viewer/bounds.py): the bounds at any speed, their
colour, the warning a setting earns, auto dt, the real-time factor's text; and the core's
Simulation.set_dt that auto dt steps with."""

import math

import numpy as np
import pytest

from flowsim_app.viewer import bounds as bd
from flowsim_core import Bounds, Simulation, load_scene, safe_bounds


@pytest.mark.parametrize("name", ["stream-3d", "cigarette", "flame"])
def test_the_watch_gives_the_cores_bounds_at_every_speed(name):
    scene = load_scene(name)
    watch = bd.BoundsWatch()
    for speed in (None, 0.05, 0.7, 4.0):
        mine, core = watch.at(scene, speed), safe_bounds(scene, speed=speed)
        assert mine.limits == pytest.approx(core.limits, rel=1e-12) and mine.dt == core.dt
        assert mine.beta_fill == core.beta_fill
    assert math.isinf(watch.at(scene, 0.0).limits[next(k for k in core.limits if bd.is_cfl(k))])


def test_a_new_dt_alone_keeps_the_watchs_bounds_and_a_new_parameter_does_not():
    sim = Simulation(load_scene("cigarette"))
    watch = bd.BoundsWatch()
    ref = watch.at(sim.scene)
    sim.set_dt(0.5 * sim.dt)
    again = watch.at(sim.scene)
    assert again.limits == ref.limits and again.dt == pytest.approx(0.5 * ref.dt)
    cached = watch.reference  # the bounds at U, computed once per set of parameters
    sim.set_dt(0.25 * sim.dt)
    watch.at(sim.scene, 1.0)
    assert watch.reference is cached
    sim.set_param("smoke.eddies.wind", [0.5, 0.0])  # the characteristic speed, and so the CFL bound, change
    assert watch.at(sim.scene).limits == pytest.approx(safe_bounds(sim.scene).limits)
    assert watch.reference is not cached


def test_levels_and_the_warning_for_a_setting():
    safe, near = Bounds(dt=1.0, limits={"water CFL": 2.0}), Bounds(dt=1.0, limits={"water CFL": 1.2})
    out = Bounds(dt=1.0, limits={"water CFL": 3.0, "rule (a)": 0.8}, beta_fill=0.5)
    assert (bd.level(safe), bd.level(near), bd.level(out)) == ("safe", "near", "outside")
    assert bd.level(Bounds(dt=1.0, limits={"water CFL": 2.0}, beta_fill=1.2)) == "outside"  # rule (c)
    warning = bd.settings_warning(safe, out)
    assert "rule (a)" in warning and "25 %" in warning and "800 ms" in warning  # which bound, by how much
    assert bd.settings_warning(out, near) is None  # back inside
    assert bd.settings_warning(Bounds(dt=1.0, limits={"rule (a)": 0.5}), out) is None  # outside, but less so
    fill = bd.settings_warning(safe, Bounds(dt=1.0, limits={"water CFL": 2.0}, beta_fill=1.2))
    assert "β S = 1.20" in fill
    assert set(bd.LEVEL_COLOURS) == {"safe", "near", "outside"}


def test_auto_dt_follows_the_speed_within_its_range_and_backs_off():
    scene = load_scene("dam-break-2d")
    watch, auto = bd.BoundsWatch(), bd.AutoDt(scene.water.dt)
    # at these speeds the water's CFL binds (rule (a)'s bound does not depend on speed): dt ∝ 1 / speed
    slow, fast = auto.pick(watch.at(scene, 20.0)), auto.pick(watch.at(scene, 40.0))
    assert watch.at(scene, 20.0).binding == "water CFL"
    assert fast == pytest.approx(bd.AUTO_FRACTION * watch.at(scene, 40.0).dt_bound)
    assert slow == pytest.approx(2 * fast)
    assert auto.pick(watch.at(scene, 1e3)) == pytest.approx(scene.water.dt / bd.AUTO_RANGE)
    assert auto.pick(watch.at(scene, 0.0)) <= scene.water.dt * bd.AUTO_RANGE
    while auto.back_off():
        pass
    assert auto.fraction == bd.AUTO_FLOOR


def test_set_dt_keeps_the_clocks_that_rates_are_counted_in():
    sim = Simulation(load_scene("dam-break-2d"))
    own = sim.scene.water.reference_dt
    assert own == sim.dt  # the scene names none: beta is per the scene's own step
    sim.set_dt(3 * sim.dt)
    sim.set_param("water.alpha", 1.1 * sim.scene.water.alpha)  # the tables are checked again: still pinned
    assert sim.dt == pytest.approx(3 * own) and sim.scene.water.reference_dt == own
    smoke = Simulation(load_scene("cigarette"))
    clock, dt = smoke.scene.models_params["smoke"].reference_dt, smoke.dt
    smoke.set_dt(0.5 * dt)
    smoke.set_param("smoke.dissipation", 0.01)
    assert smoke.scene.models_params["smoke"].reference_dt == clock and smoke.dt == pytest.approx(0.5 * dt)


def test_max_speed_and_the_real_time_factors_text():
    sim = Simulation(load_scene("cigarette"))
    sim.step()
    assert bd.max_speed(sim) >= 0 and math.isfinite(bd.max_speed(sim))  # unmoved smoke (NaN) left out
    water = Simulation(load_scene("dam-break-2d"))
    water.water.velocities[0] = (3.0, 4.0)
    assert bd.max_speed(water) == pytest.approx(5.0)
    texts = [bd.rtf_text(r) for r in (0.0, 0.00012, 0.018, 0.25, 1.5, 25.0, 250.0)]
    assert texts == ["0× real time", "0.00012× real time", "0.018× real time", "0.25× real time", "1.5× real time",
                     "25× real time", "250× real time"]
    assert np.isfinite([float(t.split("×")[0]) for t in texts]).all()
