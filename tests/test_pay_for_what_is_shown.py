"""Pay only for what is shown or saved, in the core: a scene without water builds and
steps none, and smoke far from every eddy pays only for the wind (the eddy field's binning), at a
cut-off whose error against the paper's uncut Rankine sum is bounded (eddy_field's docstring)."""

import numpy as np
import pytest

from flowsim_core import simulation as simulation_module
from flowsim_core import water as water_module
from flowsim_core.domain import Domain
from flowsim_core.eddies import EddyParams, init_eddies
from flowsim_core.eddy_field import build_field, cutoff_error_bound, field_velocity_reference
from flowsim_core.scenes import load_scene
from flowsim_core.simulation import Simulation

SMOKE_SCENES = ["chimney", "cigarette", "smoke-obstacle", "flame"]


@pytest.mark.parametrize("name", SMOKE_SCENES)
def test_a_scene_without_water_builds_and_steps_none(name, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a scene without water called the water model")

    # every way into the water model (the paper's and PBF, which step_water dispatches to): the
    # names Simulation calls, and the water module's own step, neighbour grid, emitters and kernels
    for target in (simulation_module, water_module):
        for fn in ("init_water", "settle_water", "step_water", "step_pbf"):
            if hasattr(target, fn):
                monkeypatch.setattr(target, fn, refuse)
    for kernel in [k for k in vars(water_module) if k.endswith("_kernel")]:
        monkeypatch.setattr(water_module, kernel, refuse)
    scene = load_scene(name, quality="draft")
    assert scene.water is None
    sim = Simulation(scene)
    assert sim.water is None
    for _ in range(3):
        sim.step()
    assert sim.snapshot()["water"] is None  # nor does the guard's snapshot copy any


DOMAIN = Domain((0.0, 0.0), (4.0, 3.0), ())


def eddies(seed=2, n=30, cutoff=4.0):
    params = EddyParams(initial=n, radius_min=0.05, radius_max=0.3, omega_min=0.5, omega_max=5.0, cutoff=cutoff,
                        wind=(0.3, -0.1))
    return init_eddies(params, DOMAIN, np.random.default_rng(seed)), params


def distances(points, centres):
    return np.hypot(points[:, None, 0] - centres[None, :, 0], points[:, None, 1] - centres[None, :, 1])


def test_a_point_far_from_every_eddy_reads_none_and_gets_the_wind_exactly():
    state, params = eddies()
    fld = build_field(state, params)
    rng = np.random.default_rng(7)
    pts = np.concatenate([rng.random((20000, 2)) * [6.0, 5.0] - 1.0])
    reach = params.cutoff * state.radius
    cell = 1.0 / fld.inv_cell
    # "far": beyond each eddy's disc by a cell's diagonal, so no cell of the point meets a disc
    far = np.all(distances(pts, state.centres) > reach[None, :] + np.sqrt(2) * cell, axis=1)
    assert 1000 < far.sum() < len(pts)  # both kinds are there
    reads = fld.reads(pts)
    assert (reads[far] == 0).all()
    np.testing.assert_array_equal(fld.velocity(pts[far]), np.tile(params.wind, (far.sum(), 1)))
    # a point reads an eddy only if its cell meets that eddy's disc: never more than those within
    # the disc plus a cell's diagonal, and at least those whose disc holds it
    near = distances(pts, state.centres) < reach[None, :] + np.sqrt(2) * cell
    holds = distances(pts, state.centres) < reach[None, :]
    assert (reads <= near.sum(axis=1)).all() and (reads >= holds.sum(axis=1)).all()


@pytest.mark.parametrize("cutoff", [2.0, 4.0, 8.0])
def test_the_cut_off_stays_within_its_bound_of_the_uncut_rankine_sum(cutoff):
    state, params = eddies(cutoff=cutoff)
    w = state.omega * state.strength
    rng = np.random.default_rng(3)
    pts = rng.random((5000, 2)) * [4.0, 3.0]
    got = build_field(state, params).velocity(pts)
    exact = field_velocity_reference(pts, state.centres, state.radius, w, None, params.wind)  # the paper's: no cut-off
    bound = cutoff_error_bound(pts, state.centres, state.radius, w, cutoff)
    err = np.hypot(*(got - exact).T)
    # round-off: the kernel sums in another order (1e-13 of the field, as its twin test)
    assert (err <= bound + 1e-12 * np.abs(exact).max()).all()
    assert bound.max() <= 2.0 / cutoff * np.sum(np.abs(w) * state.radius) + 1e-15  # the global form
    assert np.abs(err).max() > 0.05 * bound.max()  # the cut-off does change the field: not vacuous


def test_the_cut_off_bound_is_exact_for_one_eddy_beyond_its_reach():
    # one eddy, a point beyond c a: the whole tail is dropped, so the error is the tail itself
    from flowsim_core.eddies import FixedEddy

    a, omega, c = 0.2, 3.0, 4.0
    params = EddyParams(cutoff=c, fixed=(FixedEddy((2.0, 1.5), a, omega),))
    state = init_eddies(params, DOMAIN, np.random.default_rng(0))
    pts = np.array([[2.0 + 1.2 * c * a, 1.5], [2.0, 1.5 + 2.0 * c * a]])
    got = build_field(state, params).velocity(pts)
    np.testing.assert_array_equal(got, 0.0)
    bound = cutoff_error_bound(pts, state.centres, state.radius, state.omega * state.strength, c)
    np.testing.assert_allclose(bound, omega * a * a / np.array([1.2 * c * a, 2.0 * c * a]), rtol=1e-12)
