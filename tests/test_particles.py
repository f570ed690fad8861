"""The particle-array helpers: every row array of a state appended, kept and reordered together."""

from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np
import pytest

from flowsim_core.domain import Domain
from flowsim_core.eddies import EddyParams, EddyState, init_eddies
from flowsim_core.fire import FireParams, FireState, init_fire, step_fire
from flowsim_core.neighbours import CellGrid
from flowsim_core.particles import append_rows, gather, gather_reference, keep_rows, reorder_rows, sort_by_cell
from flowsim_core.smoke import SmokeParams, SmokeState, Source, init_smoke
from flowsim_core.water import WaterParams, WaterState, init_water, step_water


@dataclass
class Cloud:
    ROWS: ClassVar[tuple[str, ...]] = ("positions", "mass", "ids")

    positions: np.ndarray
    mass: np.ndarray
    ids: np.ndarray
    next_id: int = 0


def cloud(n=0, seed=0):
    rng = np.random.default_rng(seed)
    c = Cloud(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64))
    append_rows(c, positions=rng.random((n, 2)), mass=rng.random(n))
    return c


def test_append_gives_ids_in_order_of_birth():
    c = cloud()
    assert append_rows(c, positions=np.ones((3, 2)), mass=np.full(3, 2.0)) == 3
    assert append_rows(c, positions=np.zeros((2, 2)), mass=np.ones(2)) == 2
    np.testing.assert_array_equal(c.ids, [0, 1, 2, 3, 4])
    assert c.next_id == 5 and c.ids.dtype == np.int64
    np.testing.assert_array_equal(c.mass, [2.0, 2.0, 2.0, 1.0, 1.0])
    assert c.positions.shape == (5, 2) and c.positions.flags.c_contiguous


def test_append_of_nothing_changes_nothing():
    c = cloud(4)
    before = c.positions
    assert append_rows(c, positions=np.zeros((0, 2)), mass=np.zeros(0)) == 0
    assert c.positions is before and c.next_id == 4


def test_append_refuses_a_forgotten_or_ragged_array():
    c = cloud(2)
    with pytest.raises(ValueError, match="mass"):
        append_rows(c, positions=np.zeros((1, 2)))
    with pytest.raises(ValueError, match="lengths"):
        append_rows(c, positions=np.zeros((2, 2)), mass=np.zeros(3))
    assert len(c.ids) == 2 and c.next_id == 2  # nothing appended


def test_keep_by_mask_and_by_leading_slice():
    c = cloud(6, seed=1)
    x, m = c.positions.copy(), c.mass.copy()
    keep = np.array([True, False, True, True, False, True])
    keep_rows(c, keep)
    np.testing.assert_array_equal(c.ids, [0, 2, 3, 5])
    np.testing.assert_array_equal(c.positions, x[keep])
    np.testing.assert_array_equal(c.mass, m[keep])
    keep_rows(c, slice(0, 2))
    np.testing.assert_array_equal(c.ids, [0, 2])
    np.testing.assert_array_equal(c.mass, m[[0, 2]])


@pytest.mark.parametrize("parallel_from", [0, 10**9])  # both kernels: the parallel one, the calling thread's
@pytest.mark.parametrize("shape", [(50,), (50, 1), (50, 2), (50, 3), (50, 5)])
@pytest.mark.parametrize("dtype", [np.float64, np.int64, np.bool_])
def test_gather_equals_numpy_reference(shape, dtype, parallel_from, monkeypatch):
    import flowsim_core.particles

    monkeypatch.setattr(flowsim_core.particles, "GATHER_PARALLEL_FROM", parallel_from)
    rng = np.random.default_rng(2)
    src = (rng.random(shape) * 10).astype(dtype)
    for order in (rng.permutation(50), rng.integers(0, 50, 17)):  # a permutation, and any index
        out = gather(src, order)
        assert out.dtype == src.dtype
        np.testing.assert_array_equal(out, gather_reference(src, order))


def test_reorder_keeps_each_row_with_its_particle():
    c = cloud(40, seed=3)
    by_id = {int(i): (tuple(x), m) for i, x, m in zip(c.ids, c.positions, c.mass)}
    reorder_rows(c, np.random.default_rng(4).permutation(40))
    assert {int(i): (tuple(x), m) for i, x, m in zip(c.ids, c.positions, c.mass)} == by_id


def test_sort_by_cell_leaves_the_particles_in_cell_order():
    c = cloud(300, seed=5)
    grid = sort_by_cell(c, 0.1)
    assert sorted(c.ids.tolist()) == list(range(300))
    # sorted once, a second counting sort (stable) leaves them where they are
    np.testing.assert_array_equal(CellGrid.build(c.positions, 0.1).order, np.arange(300))
    assert grid.cell_start[-1] == 300


def _stepped_states():
    box = Domain((0.0, 0.0), (1.0, 1.0), ())
    rng = np.random.default_rng(6)
    water_params = WaterParams.from_table(
        {"spacing": 0.1, "radius": 0.25, "alpha": 1.0, "dt": 0.01,
         "block": [{"lower": [0.2, 0.2], "upper": [0.6, 0.6]}]}, 2)
    water = init_water(water_params)
    step_water(water, water_params, box)
    smoke = init_smoke(SmokeParams(sources=(Source((0.1, 0.1), (0.3, 0.3), 5.0),)), box, rng)
    fire_params = FireParams(fuel_lower=(0.4, 0.02), fuel_upper=(0.6, 0.05), rate=300.0)
    fire = init_fire(fire_params, box, rng)
    step_fire(fire, fire_params, 1 / 30, rng, box)
    eddies = init_eddies(EddyParams(initial=5), box, rng)
    return water, smoke, fire, eddies


def test_every_model_state_names_its_row_arrays():
    states = _stepped_states()
    assert [type(s) for s in states] == [WaterState, SmokeState, FireState, EddyState]
    for state in states:
        names = {f.name for f in fields(state)}
        assert set(state.ROWS) <= names and "ids" in state.ROWS
        assert state.count > 0
        assert {len(getattr(state, k)) for k in state.ROWS} == {state.count}, type(state).__name__
