"""Stability: both sides of each derived bound (flowsim_core.stability), the runs that classify the
maps (flowsim_core.stability_cases), the guard on blow-ups, and `flowsim stability` end to end."""

import csv
import math
from dataclasses import replace

import numpy as np
import pytest

from flowsim_app.cli import main
from flowsim_app.stability.maps import smoke_maps
from flowsim_core import stability as st
from flowsim_core import stability_cases as sc
from flowsim_core.guard import RUNAWAY_FACTOR, Guard, characteristic_speed, energy_ratio, model_states
from flowsim_core.obstacles import ObstacleSet
from flowsim_core.scenes import load_scene, scene_from_tables
from flowsim_core.simulation import Simulation
from flowsim_core.smoke import core_orbit_drift

STIFF = 100.0  # alpha = 100 x 30 g h^2: rule (a)'s bound (0.21 ms) is well under CFL's (1 ms)
DENSITY = pytest.param("density", marks=pytest.mark.skipif(not sc.available(pressure="density"),
                                                           reason="water.pressure = \"density\" is not there yet"))


def box_bounds(**kw) -> dict:
    return st.scene_bounds(sc.box_scene(1e-4, **kw)).limits


def finite(sim) -> bool:
    return all(np.isfinite(getattr(state, name)).all() for _, state, arrays in model_states(sim) for name in arrays)


# --------------------------------------------------------------------------------------------------
# Rule (a): the rest lattice's modes, and the box on either side of the bound


def test_lattice_modes_match_the_closed_forms():
    h, alpha = 0.0025, 0.001839
    # 2D, 4 neighbours at h (the contact form): at q h = (pi, 0) the two along x each push
    # 2 * 2 alpha / h^3, so omega^2 = 8 alpha / h^3 = MODEL.md's n 2 alpha / h^3 exactly
    assert st.pressure_omega(alpha, h, 1.28 * h, 2, form="contact") == pytest.approx(math.sqrt(8 * alpha / h**3), rel=1e-12)
    assert st.pressure_omega_estimate(alpha, h, 1.28 * h, 2) == pytest.approx(math.sqrt(8 * alpha / h**3), rel=1e-12)
    # 3D, 6 at h: still 8 alpha / h^3 (two in phase), where the estimate says 12
    assert st.pressure_omega(alpha, h, 1.2 * h, 3, form="contact") == pytest.approx(math.sqrt(8 * alpha / h**3), rel=1e-12)
    assert st.pressure_omega_estimate(alpha, h, 1.2 * h, 3) == pytest.approx(math.sqrt(12 * alpha / h**3), rel=1e-12)
    # the paper's form at R = 2.5 h: 20 neighbours, the far ones soft; the estimate is 2.1x high
    ratio = st.pressure_omega_estimate(alpha, h, 2.5 * h, 2) / st.pressure_omega(alpha, h, 2.5 * h, 2)
    assert ratio == pytest.approx(2.09, abs=0.01)


@pytest.mark.parametrize("pressure, alpha_scale, beta", [
    ("contact", 1.6, None), ("contact", 10.0, None), ("paper", 10.0, None),  # the rows that fail first
    pytest.param(*DENSITY.values, 0.8, None, marks=DENSITY.marks),
    pytest.param(*DENSITY.values, 1.0, 0.0, marks=DENSITY.marks),  # no viscosity: its own, smaller share
])
def test_inside_the_safe_region_the_box_stays_stable(pressure, alpha_scale, beta):
    dt = st.safe_bounds(sc.box_scene(1e-4, pressure=pressure, alpha_scale=alpha_scale, beta=beta)).dt_bound
    run = sc.water_box(dt, pressure=pressure, alpha_scale=alpha_scale, beta=beta)
    assert run["class"] == sc.STABLE, run
    # the bound is all the energy the box can free; a stable run stays under it (with no factor;
    # the stiff box frees most of its lattice energy as it springs apart: 0.7 of the bound)
    assert run["energy_ratio"] < 1.0
    assert run["guard_step"] == -1


@pytest.mark.parametrize("pressure", ["contact", DENSITY])
def test_at_4x_the_rule_a_bound_the_box_blows_up_and_the_guard_sees_it(pressure):
    # outside: 4x the derived bound, 10x (paper) to 16x (density, beta = 0) the safe share of it
    bound = box_bounds(pressure=pressure, alpha_scale=STIFF)["rule (a)"]
    run = sc.water_box(4 * bound, pressure=pressure, alpha_scale=STIFF)
    assert run["class"] == sc.BLOWN_UP
    assert run["failed_step"] <= 10  # geometric growth: within a few steps
    assert 0 < run["guard_step"] <= run["failed_step"] + 5


def test_the_guard_rolls_back_every_blow_up_and_no_value_it_leaves_is_non_finite():
    bound = box_bounds(pressure="contact", alpha_scale=STIFF)["rule (a)"]
    sim = Simulation(sc.box_scene(4 * bound, pressure="contact", alpha_scale=STIFF))
    unguarded = Simulation(sim.scene)
    guard = Guard(sim)
    events = []
    for _ in range(40):
        event = guard.step()
        assert finite(sim)  # what the viewer would draw next
        if event is not None:
            events.append(event)
            assert sim.step_count == event.step - 1  # back to the last good step
    assert events and events[0].reason in ("runaway", "non-finite")
    for _ in range(40):  # the same steps without the guard do reach non-finite values or huge speeds
        unguarded.step()
    v = unguarded.water.velocities
    assert not np.isfinite(v).all() or np.abs(v).max() > guard.speed_limit


def test_the_guard_sees_a_box_that_boils_past_the_cfl_bound():
    # at 1.6x CFL the box "boils": unguarded, it reaches 5x and more all the energy it could ever
    # free, while every particle stays under the 50 x U speed limit, so only the energy check sees it
    dt = 1.6 * box_bounds(pressure="contact")["water CFL"]
    sim = Simulation(sc.box_scene(dt, pressure="contact"))
    limit = RUNAWAY_FACTOR * characteristic_speed(sim.scene)
    ratios, speeds = [], []
    for _ in range(sc.MIN_STEPS):
        sim.step()
        ratios.append(energy_ratio(sim))
        speeds.append(float(np.linalg.norm(sim.water.velocities, axis=1).max()))
    assert max(ratios) > 5 and max(speeds) < limit  # the failure is real and large, and no speed shows it
    run = sc.water_box(dt, pressure="contact")
    assert run["class"] == sc.BLOWN_UP and run["energy_ratio"] > st.ENERGY_FACTOR
    assert run["guard_step"] == run["failed_step"] > 0  # the guard's line is the maps': the same step


def test_rule_c_past_beta_s_1_takes_no_power_of_a_negative():
    # beta = 1 with the floor compressed (S > 1) asks for (1 - beta S)^(dt/dt0) with a negative base;
    # the kernel's clamp makes it a full relaxation, so the run stays finite and stable
    dt = 0.5 * min(box_bounds(pressure="contact", beta=1.0).values())
    run = sc.water_box(dt, pressure="contact", beta=1.0)
    assert run["fill_max"] > 1.05  # beta S reached 1.05 or more
    assert run["class"] == sc.STABLE


@pytest.mark.parametrize("radius", [1.5, 4.0])
def test_the_papers_form_follows_the_lattice_bound_not_the_estimate(radius):
    limits = box_bounds(radius=radius, pressure="paper")
    lattice = limits["rule (a)"]
    w = sc.box_scene(1e-4, radius=radius, pressure="paper").water
    estimate = 2 / st.pressure_omega_estimate(w.alpha, w.spacing, w.pressure_reach, 2)
    assert lattice == pytest.approx(1.9e-3, rel=0.03)  # whatever R (stability's docstring)
    assert estimate < 0.8 * lattice
    # inside: half the tightest bound (CFL, 1 ms here) is stable at both ends of R; outside: twice
    # the lattice bound, 2.6x (R = 1.5 h) to 6x (R = 4 h) the estimate, blows up
    assert sc.water_box(0.5 * min(limits.values()), radius=radius, pressure="paper")["class"] == sc.STABLE
    assert sc.water_box(2 * lattice, radius=radius, pressure="paper")["class"] == sc.BLOWN_UP


# --------------------------------------------------------------------------------------------------
# PBF: dt against constraint iterations (only once water.method = "pbf" exists)

needs_pbf = pytest.mark.skipif(not sc.available(method="pbf"), reason="water.method = \"pbf\" is not there yet")


@needs_pbf
@pytest.mark.parametrize("fraction", [0.1, 0.5])
def test_pbf_inside_the_cfl_bound_with_four_iterations_stays_stable(fraction):
    dt = fraction * box_bounds(method="pbf")["water CFL"]
    # the box's form of rule (a) plays no part in PBF; 0.05 s: PBF's old small-dt heating showed in 20 steps
    run = sc.water_box(dt, method="pbf", iterations=4, duration=0.05)
    assert run["class"] == sc.STABLE, run
    assert run["energy_ratio"] < 1.0


@needs_pbf
def test_pbf_far_past_cfl_does_not_blow_up_but_fewer_iterations_leave_it_compressed():
    # the pbf map: no blow-up up to 13x CFL at any K; the cost of a large dt is compression
    dt = 13 * box_bounds(method="pbf")["water CFL"]
    one, eight = (sc.water_box(dt, method="pbf", iterations=k) for k in (1, 8))
    assert one["class"] == eight["class"] == sc.STABLE
    assert one["fill_max"] > eight["fill_max"] + 0.5


# --------------------------------------------------------------------------------------------------
# The energy bound


def test_pair_potential_is_minus_the_integral_of_rule_a():
    h = 0.0025
    reach, r_min = 1.28 * h, 0.3 * h
    for shift in (0.0, 1 / reach**2):
        r = np.linspace(0.05 * h, 0.999 * reach, 2001)
        phi = st.pair_potential(r, reach, r_min, shift)
        force = 1 / np.maximum(r, r_min) ** 2 - shift
        # -dphi/dr = the force, to the central difference's error (tiny against 1/r_min^2)
        np.testing.assert_allclose(-np.gradient(phi, r), force, rtol=1e-3, atol=1e-3 / r_min**2)
        assert st.pair_potential(np.array([reach, 2 * reach]), reach, r_min, shift).tolist() == [0.0, 0.0]


def test_specific_energy_bound_counts_the_fall_the_inflow_and_the_lattice():
    scene = sc.box_scene(1e-4, pressure="contact")
    w = scene.water
    fall = 9.81 * sc.BOX_UPPER[1]
    lattice = 0.5 * w.alpha * 4 * float(st.pair_potential(np.array([w.spacing]), w.pressure_reach,
                                                          w.softening * w.spacing, w.pressure_shift)[0])
    assert st.specific_energy_bound(scene) == pytest.approx(fall + lattice, rel=1e-9)
    moving = scene.with_overrides(["water.block.0.velocity=[3.0, 4.0]"])
    assert st.specific_energy_bound(moving) == pytest.approx(fall + lattice + 12.5, rel=1e-9)
    # a tilted g: the most a particle can fall is corner to corner, max g.(x - y) = sum |g_i| extent_i
    # (3 x 0.15 + 4 x 0.10), not |g . extent| (0.05, the components cancelling)
    tilted = scene.with_overrides(["water.gravity=[3.0, -4.0]"])
    assert st.specific_energy_bound(tilted) == pytest.approx(3.0 * 0.15 + 4.0 * 0.10 + lattice, rel=1e-9)
    if sc.available(pressure="density"):  # the density form holds no energy at rest: S = 1 pushes nothing
        assert st.specific_energy_bound(sc.box_scene(1e-4, pressure="density")) == pytest.approx(fall, rel=1e-9)


@pytest.mark.parametrize("scene, gap", [("channel-u", 0.6), ("narrows", 0.2)])
def test_an_inflow_squeezed_past_the_obstacles_speeds_up_by_continuity(scene, gap):
    # channel-u: the U (0.4 m across) leaves 0.6 of the 1 m channel; narrows: a gap of a fifth.
    # The same flux through the narrowest section: |v| times the emitter's section (the whole
    # channel) over the open one
    s = load_scene(scene)
    w = s.water
    open_area = st.open_section(s.domain, 0, st.table_obstacles(s), w.spacing)
    # sampled at h/2, blocked within half a cell's diagonal of the obstacle (on each side of a gap,
    # and one sample's rounding): the narrowing is overstated by at most 2 (0.71 + 0.5) h/2, never understated
    assert gap - 1.21 * w.spacing <= open_area <= gap
    speed = st.inflow_speed(s.domain, w.emitters[0], st.table_obstacles(s), w.spacing)
    assert speed == pytest.approx(np.linalg.norm(w.emitters[0].velocity) / open_area, rel=1e-12)
    # the bound takes the squeezed inflow's head (its v^2 / 2, plus its push: as much again), with the
    # tables' obstacles as with the built ones
    sim = Simulation(s)
    assert st.specific_energy_bound(s) == st.specific_energy_bound(s, sim.obstacles) >= speed**2  # the head v^2
    assert st.open_section(s.domain, 0, None, w.spacing) == pytest.approx(1.0)  # no obstacle: the channel


def test_an_inflow_into_a_wider_domain_keeps_its_speed():
    # inflow-both-sides: two 0.3 m jets into a 1.2 m box; spreading out, they never speed up
    s = load_scene("inflow-both-sides")
    assert [st.inflow_speed(s.domain, e, None, s.water.spacing) for e in s.water.emitters] == [1.0, 1.0]


# --------------------------------------------------------------------------------------------------
# Smoke: the drift per turn round an eddy's core


@pytest.mark.parametrize("integrator", ["extrapolated", "midpoint"])
def test_the_exact_drift_per_turn_matches_a_tracer(integrator):
    for theta in (0.05, 0.2, 0.4):
        # 2%: the tracer's turn has a whole number of steps, so it runs up to half a step long
        assert core_orbit_drift(integrator, 3.0, theta / 3.0) == pytest.approx(st.turn_drift(integrator, theta), rel=0.02)


@pytest.mark.parametrize("integrator", ["extrapolated", "midpoint"])
def test_smoke_on_either_side_of_its_bound(integrator):
    omega = 4.0
    bound = st.rotation_dt_bound(omega, integrator=integrator)
    assert st.turn_drift(integrator, omega * bound) == pytest.approx(st.TURN_DRIFT, rel=1e-9)
    inside = sc.smoke_orbit(integrator, omega, 0.9 * bound)
    at = sc.smoke_orbit(integrator, omega, bound)
    outside = sc.smoke_orbit(integrator, omega, 1.5 * bound)
    assert inside["class"] == sc.STABLE and inside["drift"] < 0.8 * st.TURN_DRIFT  # ~0.9^3 of it
    assert at["drift"] == pytest.approx(st.TURN_DRIFT, rel=0.02)  # whole steps per turn, as above
    assert outside["class"] == sc.DRIFTED and outside["drift"] > 3 * st.TURN_DRIFT  # ~1.5^3 of it
    assert st.rotation_dt_bound(omega, integrator="extrapolated") < st.rotation_dt_bound(omega, integrator="midpoint")


def test_scene_bounds_use_each_models_integrator():
    scene = load_scene("chimney")
    eddies = scene.models_params["smoke"].eddies
    omega = max([eddies.omega_max] + [abs(e.omega) for e in eddies.fixed])
    limits = st.scene_bounds(scene).limits
    assert limits["smoke eddies"] == pytest.approx(st.rotation_dt_bound(omega, integrator="extrapolated"))
    midpoint = st.scene_bounds(scene.with_overrides(["smoke.integrator=\"midpoint\""])).limits
    assert midpoint["smoke eddies"] > limits["smoke eddies"]


# --------------------------------------------------------------------------------------------------
# Obstacles: a thin plate at any speed


def step_scale() -> tuple[float, float]:
    """The plate case's h and dt (the dam break's): speed * dt / h spacings a step."""
    water = load_scene(sc.BOX_SCENE).water
    return water.spacing, water.dt


@pytest.mark.parametrize("spacings_per_step", [0.5, 16.0])
def test_no_particle_ends_a_step_inside_a_thin_plate(spacings_per_step):
    h, dt = step_scale()
    run = sc.plate_impact(spacings_per_step * h / dt, 0.1)  # a plate a tenth of a spacing thick
    assert run["inside"] == 0 and run["through"] == 0 and run["lost"] == 0
    assert run["energy_ratio"] == pytest.approx(1.0, abs=1e-9)  # elastic: the speed is kept


def test_slow_particles_against_a_plate_stay_in_the_box():
    h, dt = step_scale()
    assert sc.plate_impact(0.5 * h / dt, 0.5)["class"] == sc.STABLE


def test_fast_particles_against_a_plate_stay_in_the_box():
    # 16 spacings a step: a particle bounced off the plate near the floor used to end beyond it
    # (boundaries.collide now walls its strays again)
    h, dt = step_scale()
    assert sc.plate_impact(16 * h / dt, 0.5)["outside"] == 0


def test_the_fault_checks_see_a_particle_inside_behind_and_outside():
    h = 0.0025
    plate = sc.plate_obstacle(0.5 * h, h, centre=(0.06, 0.025), angle_deg=0.0)
    obstacles = ObstacleSet([plate], dimension=2)
    x = np.array([[0.06, 0.025], [0.07, 0.025], [0.03, 0.025], [0.03, -0.001]])  # inside, behind, clear, below
    inside, depth, through = sc.obstacle_faults(obstacles, x, plate)
    assert (inside, through) == (1, 1)
    assert 0 < depth <= 0.25 * h + 1e-12  # the centre of a plate 0.5 h thick
    box = scene_from_tables({"scene": {"name": "b", "dimension": 2, "models": ["water"]},
                                "domain": {"lower": [0.0, 0.0], "upper": list(sc.PLATE_BOX)},
                                "water": {"spacing": h, "radius": 2.5 * h, "alpha": 0.0, "dt": 1e-4}}).domain
    assert sc.outside_box(box, x) == 1


# --------------------------------------------------------------------------------------------------
# The command


def test_flowsim_stability_writes_the_csv_a_png_and_the_captions(tmp_path, capsys, monkeypatch):
    # the command end to end on a 4 x 2 corner of the midpoint smoke map (the real one has 72 runs)
    from flowsim_app.stability import command

    spec = next(m for m in smoke_maps(quick=True) if m.name == "smoke-midpoint")
    tiny = replace(spec, x=replace(spec.x, values=(0.01, 0.04, 0.1, 0.3)), y=replace(spec.y, values=(1.0, 4.0)))
    monkeypatch.setattr(command, "all_maps", lambda quick: [tiny])
    out = tmp_path / "s"
    assert main(["stability", "--quick", "--out", str(out), "--workers", "0", "--quiet"]) == 0
    rows = list(csv.DictReader(open(out / "stability.csv")))
    assert len(rows) == 8 and {r["map"] for r in rows} == {"smoke-midpoint"}
    assert {r["class"] for r in rows} == {sc.STABLE, sc.DRIFTED}
    assert {"dt", "omega", "drift"} <= set(rows[0])
    assert (out / "smoke-midpoint.png").stat().st_size > 10_000
    summary = (out / "summary.txt").read_text()
    assert summary.startswith("smoke-midpoint: ") and "Against drift 1% per turn" in summary
    assert "smoke-midpoint: " in capsys.readouterr().out
    assert len(list((out / "cache").glob("*.json"))) == 8  # a re-run computes nothing new
    # --replot draws the map again from the CSV alone, with the same caption
    (out / "smoke-midpoint.png").unlink()
    monkeypatch.setattr(command, "all_maps", lambda quick: [spec])  # the map's own axes: the CSV's are taken
    assert main(["stability", "--quick", "--replot", str(out / "stability.csv")]) == 0
    assert (out / "smoke-midpoint.png").stat().st_size > 10_000
    assert capsys.readouterr().out.strip() == summary.strip()


def test_flowsim_stability_replot_refuses_a_file_of_no_maps_runs_and_wants_out_otherwise(tmp_path, capsys):
    other = tmp_path / "other.csv"
    other.write_text("scene,error\nstream-3d,0.1\n")
    assert main(["stability", "--replot", str(other)]) == 2
    assert f"--replot: {other} holds no run of these maps" in capsys.readouterr().err
    assert main(["stability"]) == 2
    assert "--out DIR is needed (or --replot CSV)" in capsys.readouterr().err


def test_flowsim_stability_refuses_an_unknown_map(tmp_path, capsys):
    assert main(["stability", "--map", "nonsense", "--out", str(tmp_path)]) == 2
    assert "unknown map nonsense" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------------
# 3D: a vortex ring's nodes, and a smoke tracer round a ring's core


def test_a_ring_of_nodes_far_closer_than_its_core_breaks_up_where_one_two_cores_apart_stays_round():
    # resampling off. 0.4 delta apart (the spacing reported to blow a ring up to 4x its radius)
    # at the 3D scenes' dt, 1/15 s: a node at twice the radius within the second
    close = sc.ring_stability(0.4, 1 / 15)
    assert close["class"] == sc.BLOWN_UP and close["deviation"] > sc.RING_BLOWN
    assert close["nodes"] == 157 and close["spacing_over_delta"] == pytest.approx(0.4, rel=0.01)
    # at 1/60 s the same ring still leaves the 10 % band: what moved it is the short waves, not dt alone
    assert sc.ring_stability(0.4, 1 / 60)["class"] == sc.DRIFTED
    # 2 delta apart (vortex-ring's 32 nodes: 1.96) at its dt: round to the noise put on its nodes
    # (0.01 delta = 0.1 % of R) and travelling at the thin-ring speed (the 31-gon is 1.3 % fast:
    # test_rings pins the polygon's speed; 2 % holds it)
    apart = sc.ring_stability(2.0, 1 / 60)
    assert apart["class"] == sc.STABLE and apart["deviation"] < 0.01
    assert 0.0 <= apart["speed_error"] < 0.02


def test_the_shortest_wave_estimate_lies_between_the_stable_and_the_broken_rings():
    # the ring map's bound is an estimate (stability_cases.shortest_wave_dt); on either side of it
    # by 4x the ring is stable and broken, at 0.4 and at 1 delta
    for spacing in (0.4, 1.0):
        bound = sc.shortest_wave_dt(spacing)
        assert sc.ring_stability(spacing, bound / 4)["class"] == sc.STABLE
        assert sc.ring_stability(spacing, bound * 4)["class"] != sc.STABLE


@pytest.mark.parametrize("integrator", ["extrapolated", "midpoint"])
def test_a_tracer_round_a_rings_core_closes_its_orbit_as_dt_shrinks(integrator):
    # the fixed ring's field is steady and axisymmetric (but for the 64-gon): the exact path is a
    # closed loop, so the drift at the start ray tends to 0; a second-order step's per turn as
    # (omega dt)^3 (smoke.core_orbit_drift's analysis on a circle; measured order 3.7-3.9 here)
    omega = sc.ring_core_omega()
    assert omega == pytest.approx(0.05 / (2 * math.pi * 1.25e-4), rel=1e-12)  # Gamma / (2 pi (r^2 + delta^2))
    coarse, fine = (sc.ring_core_orbit(integrator, dt) for dt in (2e-3, 1e-3))
    order = math.log2(coarse["drift"] / fine["drift"])
    assert 3.0 < order < 4.5
    assert fine["class"] == sc.STABLE and fine["drift"] < 1e-3
    # vortex-ring's dt, 1/60 s: omega dt = 1.06 at half a core from the filament, far past 1 % a turn
    assert sc.ring_core_orbit(integrator, 1 / 60)["class"] == sc.DRIFTED


def test_flowsim_stability_runs_the_ring_maps(tmp_path, monkeypatch):
    from flowsim_app.stability import command
    from flowsim_app.stability.maps import ring_maps

    maps = {m.name: m for m in ring_maps(quick=True)}
    assert set(maps) == {"rings-spacing", "rings-spacing-extrapolated", "rings-core-extrapolated", "rings-core-midpoint"}
    assert maps["rings-core-midpoint"].marks  # vortex-ring's ring is the maps' ring, and its smoke steps by midpoint
    spacing = replace(maps["rings-spacing"], x=replace(maps["rings-spacing"].x, values=(1 / 60, 1 / 15)),
                      y=replace(maps["rings-spacing"].y, values=(0.4, 2.0)))
    monkeypatch.setattr(command, "all_maps", lambda quick: [spacing])
    out = tmp_path / "r"
    assert main(["stability", "--quick", "--out", str(out), "--workers", "0", "--quiet"]) == 0
    rows = {(float(r["dt"]), float(r["spacing"])): r["class"] for r in csv.DictReader(open(out / "stability.csv"))}
    assert rows[(1 / 60, 2.0)] == rows[(1 / 15, 2.0)] == sc.STABLE
    assert rows[(1 / 15, 0.4)] == sc.BLOWN_UP
    assert "shortest wave" in (out / "summary.txt").read_text()
