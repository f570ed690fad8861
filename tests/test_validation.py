"""The validation measures (flowsim_core.validation), each on a tiny case against a number from
outside the code: the experiment, an analytic solution, a conservation law or a known order."""

import math

import numpy as np
import pytest

from flowsim_core.scenes import load_scene
from flowsim_core.simulation import Simulation
from flowsim_core.smoke import core_orbit_drift
from flowsim_core.validation import (
    dam_break_errors,
    dam_break_front,
    fit_order,
    hydrostatic_column,
    lattice_column_height,
    refined_overrides,
    relative_l2,
    scheduled_scene,
    smoke_flow,
    step_bound,
    water_flow,
)
from flowsim_core.validation.runs import TimedRun
from flowsim_core.validation.water import fill_fractions, line_fit
from flowsim_core.water import Box, lattice_points


def test_dam_break_2d_front_tracks_the_experiment():
    T, Z, _ = dam_break_front("dam-break-2d", [])
    rel = np.array([(zm - z) / z for _, _, z, zm in dam_break_errors(T, Z)])
    # The goal is 10 % at every measured T <= 3; the calibrated scene (the density form of rule (a),
    # alpha and beta chosen on the 1.125 in series) reaches 5.6 % at worst there, at T = 2.95, and
    # 3.0 % on the held-out 2.25 in series (docs/accuracy.md, Validation). The bounds
    # guard those figures against regressions with about 2 points of slack for platform round-off,
    # which a chaotic flow amplifies (neighbouring settings of alpha and beta land at 5.8-8.7 %);
    # the mean error shows the curve is not merely shifted.
    assert np.abs(rel).max() < 0.08
    assert abs(rel.mean()) < 0.03
    # and the front always advances
    assert np.all(np.diff(Z[::20]) >= -1e-9)


# --------------------------------------------------------------------------------------------------
# The hydrostatic column

# the contact form of rule (a), a push of the pair's distance alone, as the dam breaks were calibrated before
CONTACT = {
    "dam-break-2d": ["water.pressure=contact", "water.pressure_radius=0.0032", "water.alpha=0.001839"],
    "dam-break-3d": ["water.pressure=contact", "water.pressure_radius=0.006", "water.alpha=0.007358"],
}
SINGLE_FILE = {"dam-break-2d": "water.block.0.upper=[0.0025, 0.05]", "dam-break-3d": "water.block.0.upper=[0.005, 0.1, 0.005]"}


@pytest.mark.parametrize("scene", sorted(SINGLE_FILE))
def test_a_single_file_settles_at_the_exact_rest_height_of_rule_a(scene):
    """20 particles stacked in a box one spacing wide: rule (a)'s pushes between them carry the
    weight above each gap, which `lattice_column_height` solves from the rule's formula alone."""
    r = hydrostatic_column(scene, [*CONTACT[scene], SINGLE_FILE[scene]], settle=0.5, duration=0.05)
    exact = lattice_column_height(load_scene(scene, CONTACT[scene]).water, r["layers"], lateral=False)
    # After 0.5 s of damped settling the file still rings (rms speed under 1 % of sqrt(g H), which
    # moves its top by under 0.1 % of H: measured 0.03 %); 0.2 % leaves room for that ringing only.
    assert r["height"] == pytest.approx(exact, rel=2e-3)
    assert r["layers"] == 20 and r["count_end"] == r["count_start"] == 20
    # rule (a) alone compresses the column: its top gaps open towards rho = 1.28 h (no push there)
    # while the bottom ones close, and here the two nearly cancel
    assert abs(r["compression"]) < 0.1


def test_a_wide_column_keeps_its_count_and_comes_to_rest():
    r = hydrostatic_column("dam-break-2d", [*CONTACT["dam-break-2d"], "water.block.0.upper=[0.025, 0.05]"],
                           settle=0.5, duration=0.05)
    assert r["count_end"] == r["count_start"] == 200  # a closed box: not one particle lost or made
    # settled and stopped, the column is left with the ringing of its slowest mode, which 0.5 s of
    # damping at 1 % a step (80 / s) takes down to about 1 % of the free-fall speed sqrt(g H)
    assert r["spurious_speed"] < 0.03
    # a column of many files is not a lattice any more (the files next to the walls close up, the
    # others stagger), so its height is the single file's only to within the rearrangement: 5 %
    exact = lattice_column_height(load_scene("dam-break-2d", CONTACT["dam-break-2d"]).water, r["layers"])
    assert r["height"] == pytest.approx(exact, rel=0.05)


def test_the_fill_of_a_rest_lattice_is_one_inside():
    params = load_scene("dam-break-2d").water
    x = lattice_points(Box((0.0, 0.0), (0.05, 0.05), (0.0, 0.0)), params.spacing)
    inside = np.all((x > params.radius) & (x < 0.05 - params.radius), axis=1)
    # W_C is by definition the lattice's own sum of weights within R: exact up to round-off
    assert fill_fractions(x, params)[inside] == pytest.approx(1.0, abs=1e-12)


def test_the_pressure_line_measures_distance_from_a_line():
    depth = np.linspace(0.0, 1.0, 2001)
    deviation, rise = line_fit(depth, 1.0 + 0.3 * depth)
    assert deviation < 1e-12 and rise == pytest.approx(0.3 / 1.15, rel=1e-9)  # linear: on its line
    deviation, _ = line_fit(depth, 1.0 + depth**2)
    # the rms distance of x^2 from its best line on [0, 1] is 1 / (6 sqrt 5); the mean of 1 + x^2 is 4/3
    assert deviation == pytest.approx(1 / (6 * math.sqrt(5)) / (4 / 3), rel=1e-3)


# --------------------------------------------------------------------------------------------------
# Self-convergence


def test_fit_order_recovers_a_power_law():
    x = np.array([8.0, 4.0, 2.0])
    for p in (0.5, 1.0, 2.0):
        order, c = fit_order(x, 3.0 * x**p)
        assert order == pytest.approx(p, abs=1e-9) and c == pytest.approx(3.0, rel=1e-9)
    assert math.isnan(fit_order([2.0], [0.1])[0])  # one point fixes no order


FLYING_BLOB = [  # 400 particles thrown across an empty box, spreading under rule (a), no gravity, no wall by 20 ms
    *CONTACT["dam-break-2d"], "water.gravity=[0.0, 0.0]", "water.settle_time=0.0",
    "water.block.0.lower=[0.3, 0.1]", "water.block.0.upper=[0.35, 0.15]", "water.block.0.velocity=[1.0, 0.5]",
]


def test_self_convergence_of_a_smooth_flow_is_first_order_in_dt():
    """Symplectic Euler is a first-order method: on a smooth flow (a blob expanding under rule (a)
    and moving, no collision) the fields' distance to a dt/8 run shrinks as dt^1."""
    dt0 = 1.25e-4

    def fields(dt):
        overrides = FLYING_BLOB + refined_overrides(load_scene("dam-break-2d", FLYING_BLOB), dt=dt)
        r = water_flow("dam-break-2d", overrides, observe=0.02, bin_size=0.005)
        return np.array(r["field"])

    reference = fields(dt0 / 8)
    dts = np.array([4 * dt0, 2 * dt0, dt0])
    errors = [relative_l2(fields(dt), reference) for dt in dts]
    order, _ = fit_order(dts, errors)
    # the leading error is first order. The slope reads the dt/8 run as exact: on a smooth flow its
    # error points the way of the others', which tilts the slope over 32, 16 and 8 times its dt to
    # log4(31/7) = 1.07 for a true 1; the next term, O(dt^2), is a few per cent (dt is 1/160 to 1/40
    # of the run). So 1 +- 0.15.
    assert order == pytest.approx(1.0, abs=0.15)


def test_refinement_holds_the_sound_speed_so_the_bound_scales_with_h():
    scene = load_scene("dam-break-2d")
    assert refined_overrides(scene) == []  # the scene's own point changes nothing
    for f in (0.5, 2.0):
        overrides = refined_overrides(scene, spacing=f)
        refined = load_scene("dam-break-2d", overrides)
        assert refined.water.radius / refined.water.spacing == pytest.approx(scene.water.radius / scene.water.spacing)
        assert refined.water.alpha / refined.water.spacing == pytest.approx(scene.water.alpha / scene.water.spacing)
        # rule (a)'s stiffness 2 alpha / h^3 with alpha ~ h gives omega ~ 1 / h, and CFL ~ h: the bound ~ h
        assert step_bound("dam-break-2d", overrides) == pytest.approx(f * step_bound("dam-break-2d", []), rel=1e-9)
    dt = refined_overrides(scene, dt=scene.water.dt / 8)
    assert f"water.reference_dt={scene.water.dt!r}" in dt  # beta stays per the scene's own clock


# --------------------------------------------------------------------------------------------------
# Smoke


@pytest.mark.parametrize("integrator, factor", [("midpoint", math.pi / 4), ("extrapolated", math.pi / 2)])
def test_orbit_drift_per_turn_is_third_order_in_omega_dt(integrator, factor):
    """A second-order step on a rigid rotation: the radius grows by (omega dt)^4 / 8 a step
    (midpoint; / 4 extrapolated), (pi/4) (omega dt)^3 a turn (pi/2 extrapolated)."""
    omega, dt = 3.0, 1.0 / 30.0
    drift = core_orbit_drift(integrator, omega=omega, dt=dt)
    # the next term is O((omega dt)^2) = 1 % relative at omega dt = 0.1; the turn's whole number of
    # steps rounds 2 pi / (omega dt) = 62.8 to 63: 0.3 %
    assert drift == pytest.approx(factor * (omega * dt) ** 3, rel=0.03)
    ratio = drift / core_orbit_drift(integrator, omega=omega, dt=dt / 2)
    assert ratio == pytest.approx(8.0, rel=0.05)  # halving dt divides the drift by 2^3


def test_the_smoke_ledger_balances_to_round_off():
    r = smoke_flow("chimney", [], duration=1.0, snapshots=1, image_px=16)
    # compensated sums: the imbalance is a few ulps of the total, whatever the count
    assert r["ledger_error"] < 1e-13
    assert r["emitted"] > 0 and r["dissipated"] > 0


def test_scheduled_births_give_the_same_eddies_at_any_dt():
    """The eddy births are drawn once in continuous time: runs at dt and dt/4 see the same eddies
    (each born within a clock of its time, at the age it would have had)."""
    runs = []
    for dt in (1 / 30, 1 / 120):
        scene, schedules = scheduled_scene("chimney", [f"scene.dt={dt}"], 3.0, birth_seed=0)
        sim = Simulation(scene)
        TimedRun(sim, schedules).until(3.0)
        runs.append(sim.smoke.eddies)
    coarse, fine = runs
    assert coarse.births == fine.births > 0
    # an eddy near an open face may leave in one run and not yet in the other; the rest are shared
    common, i, j = np.intersect1d(coarse.ids, fine.ids, return_indices=True)
    assert len(common) >= 0.8 * max(coarse.count, fine.count)
    assert np.array_equal(coarse.radius[i], fine.radius[j])  # the same eddies, drawn in the same order
    assert np.allclose(coarse.age[i], fine.age[j], atol=1e-9)  # ages exact, not rounded to a clock
