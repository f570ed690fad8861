"""The time step set alone (Simulation.set_dt, what the viewer's auto dt calls every step), against
hostile values: the bounds the scene's tables give water.dt and scene.dt hold here too (every
setting has its physical bound), and auto dt never asks for a dt outside them.
"""

import math

import numpy as np
import pytest

from flowsim_app.viewer.bounds import AUTO_RANGE, AutoDt
from flowsim_core import Bounds, Simulation, load_scene
from flowsim_core.params import MIN_DT, ParamError
from flowsim_core.scenes import SCENE_SPECS
from flowsim_core.simulation import DT_RANGE
from flowsim_core.water import WATER_SPECS


@pytest.fixture(scope="module", params=["narrows", "cigarette"])  # with water (water.dt); without (scene.dt)
def sim(request):
    return Simulation(load_scene(request.param))


def test_the_range_is_the_one_the_tables_give():
    assert DT_RANGE == (WATER_SPECS["dt"].lo, WATER_SPECS["dt"].hi) == (SCENE_SPECS["dt"].lo, SCENE_SPECS["dt"].hi)
    assert DT_RANGE[0] == MIN_DT


@pytest.mark.parametrize("bad, message", [
    (math.nan, "must be finite"), (math.inf, "must be finite"), (-math.inf, "must be finite"),
    (0.0, "out of range"), (-0.01, "out of range"), (MIN_DT / 2, "out of range"), (1.5, "out of range"),
    (10**400, "too large"), ("0.01", "expected a number"), (None, "expected a number"), (True, "expected a number"),
    ([0.01], "expected a number"),
])
def test_a_dt_outside_the_tables_bounds_is_refused_by_name_and_changes_nothing(sim, bad, message):
    """Before: set_dt took MIN_DT / 2 (a run covering no time) and a string like "0.01", and its
    error for NaN named no setting."""
    key = "water.dt" if sim.scene.water is not None else "scene.dt"
    dt, raw = sim.dt, repr(sim.scene.raw)
    with pytest.raises(ParamError, match=message) as caught:
        sim.set_dt(bad)
    assert str(caught.value).startswith(f"{key}: ") and "\n" not in str(caught.value)
    assert sim.dt == dt and repr(sim.scene.raw) == raw


def test_a_dt_inside_them_is_taken_whatever_its_number_type(sim):
    dt = sim.dt
    for good in (np.float32(dt / 2), np.float64(dt), 1, DT_RANGE[0], DT_RANGE[1]):
        sim.set_dt(good)
        assert sim.dt == pytest.approx(float(good)) and type(sim.dt) is float
    sim.set_dt(dt)


@pytest.mark.parametrize("base, bound", [(0.1, 1e9), (1.5e-5, 1e-12), (0.01, math.nan), (0.01, math.inf)])
def test_auto_dt_stays_within_the_range(base, bound):
    """Before: a scene's dt of 0.1 with slow particles made auto dt ask for 1.6 s, and one of
    1.5e-5 for 9e-7 s (each now refused by set_dt); a NaN bound gave a NaN dt."""
    pick = AutoDt(base).pick(Bounds(dt=base, limits={"cfl": bound}))
    assert DT_RANGE[0] <= pick <= DT_RANGE[1]
    assert base / AUTO_RANGE <= pick or pick == DT_RANGE[0]
