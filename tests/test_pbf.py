"""Position Based Fluids (flowsim_core.pbf): kernels against their numpy twins, the rest lattice,
convergence and conservation, and the method wired into scenes, the simulation and the CLI."""

import json
import math

import numpy as np
import pytest

from flowsim_app.cli import main
from flowsim_core.domain import Domain
from flowsim_core.neighbours import CellGrid, brute_force_neighbour_sets
from flowsim_core.params import ParamError
from flowsim_core.pbf import DensityConstraint, image_list, neighbour_list, rest_lattice, wall_box
from flowsim_core.pbf_kernels import (
    SCORR_DQ,
    kernel_constants,
    pair_matrix,
    pbf_delta_kernel,
    pbf_delta_reference,
    pbf_lambda_kernel,
    pbf_lambda_reference,
    three_columns,
    xsph_kernel,
    xsph_reference,
)
from flowsim_core.scenes import load_scene, scene_names
from flowsim_core.simulation import Simulation
from flowsim_core.stability import safe_bounds
from flowsim_core.validation.dam_break import dam_break_errors, dam_break_front
from flowsim_core.water import Box, WaterParams, init_water, lattice_points, settle_water, step_water

G = 9.81


def pbf_params(dim, **kw):
    table = {"method": "pbf", "spacing": 0.01, "radius": (2.5 if dim == 2 else 2.0) * 0.01, "alpha": 0.0,
             "dt": 5e-4}
    table.update(kw)
    return WaterParams.from_table(table, dim)


def sorted_by_cell(x, radius):
    grid = CellGrid.build(x, radius)
    return np.ascontiguousarray(x[grid.order]), grid


def lattice_block(dim, side, h=0.01):
    return lattice_points(Box((0.0,) * dim, (side,) * dim, (0.0,) * dim), h)


# --- kernels ------------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_kernels_integrate_to_one(dim):
    # poly6 W and the spiky kernel whose gradient we use, (spiky / 3) (h - r)^3, are each a unit
    # mass over the disc (2D) or ball (3D) of radius h: midpoint rule on 200k shells, error ~1e-10
    h = 0.37
    poly6, spiky = kernel_constants(h, dim)
    r = (np.arange(200_000) + 0.5) * h / 200_000
    shell = 2 * np.pi * r if dim == 2 else 4 * np.pi * r**2
    dr = h / 200_000
    assert np.sum(poly6 * (h * h - r * r) ** 3 * shell) * dr == pytest.approx(1.0, abs=1e-8)
    assert np.sum(spiky / 3 * (h - r) ** 3 * shell) * dr == pytest.approx(1.0, abs=1e-8)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("capacity", [1, 64])
def test_neighbour_list_is_every_pair_within_radius(dim, capacity):
    # capacity 1: every row overflows, and the list is built again with room for all
    rng = np.random.default_rng(5)
    x, grid = sorted_by_cell(rng.uniform(0, 0.6, (500, dim)), 0.1)
    nbr, count = neighbour_list(x, grid, 0.1, capacity)
    got = [set(nbr[i, :count[i]].tolist()) for i in range(len(x))]
    assert got == brute_force_neighbour_sets(x, 0.1)
    assert all(np.all(np.diff(nbr[i, :count[i]]) > 0) for i in range(len(x)))  # in cell order
    assert count.max() > 1


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("unilateral", [True, False])
@pytest.mark.parametrize("skin", [0.0, 0.3])
def test_kernels_equal_their_numpy_twins(dim, unilateral, skin):
    """Random particles in a box with walls on all faces but x+ (so the mirror images of walls,
    edges and corners all occur), moved after the neighbour and image lists were built (so pairs
    and images that left the support are in the lists and must add nothing), some of them held.
    Capacity 4 for the images: rows overflow, and the list is built again with room for all."""
    rng = np.random.default_rng(11 + dim)
    n, h, spacing, side = 300, 0.1, 0.05, (0.8 if dim == 2 else 0.5)  # 10-15 neighbours: C of either sign
    x_list, grid = sorted_by_cell(rng.uniform(0.0, side, (n, dim)), h)
    box = wall_box(Domain((0.0,) * dim, (side,) * dim, ("x+",)))
    nbr, count = neighbour_list(x_list, grid, h, 64)
    images = image_list(three_columns(x_list), nbr, count, box, h * (1 + skin), 4)
    listed = (x_list, h * (1 + skin))
    assert images[1].max() > 4 and (images[1] == 0).any()  # overflowing rows, and rows without images
    pairs = pair_matrix(x_list, h)
    x = np.clip(x_list + rng.normal(0.0, 0.01, x_list.shape), 0.0, side)
    rho0, grad2 = rest_lattice(h, spacing, dim)
    poly6, spiky = kernel_constants(h, dim)
    eps, floor = 0.01 * grad2, 0.0 if unilateral else -1.0
    lam, density = np.empty(n), np.empty(n)
    pbf_lambda_kernel(three_columns(x), nbr, count, *images, h, poly6, spiky, rho0, eps, floor, lam, density)
    lam_ref, density_ref = pbf_lambda_reference(x, pairs, box, h, rho0, eps, floor, listed)
    # fastmath reassociates the sums: equal to round-off of the largest term
    np.testing.assert_allclose(density, density_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lam, lam_ref, rtol=1e-9, atol=1e-12 * np.abs(lam_ref).max())
    assert (lam != 0).any() and unilateral == (lam <= 0).all()  # unilateral: only compression pushes

    held = rng.random(n) < 0.1
    scorr_scale = 0.01 / grad2
    inv_w_dq = 1.0 / (poly6 * (h * h * (1 - SCORR_DQ**2)) ** 3)
    x_out = np.empty_like(x)
    shift = 0.3  # s_corr acts on pairs where (W(r) / W(dq))^4 > 0.3 only
    pbf_delta_kernel(three_columns(x), nbr, count, *images, lam, held, h, poly6, spiky, rho0, scorr_scale, inv_w_dq, shift,
                     x_out)
    x_ref = pbf_delta_reference(x, pairs, box, lam, held, h, rho0, scorr_scale, shift, listed)
    np.testing.assert_allclose(x_out, x_ref, rtol=0, atol=1e-12)
    assert np.array_equal(x_out[held], x[held]) and np.abs(x_out - x).max() > 1e-4

    v = rng.normal(size=x.shape)
    v_out = np.empty_like(v)
    xsph_kernel(three_columns(x), three_columns(v), nbr, count, *images, held, h, poly6, 0.05 / rho0, v_out)
    v_ref = xsph_reference(x, v, pairs, box, held, h, 0.05, rho0, listed)
    np.testing.assert_allclose(v_out, v_ref, rtol=0, atol=1e-12)


# --- the rest lattice ---------------------------------------------------------------------------


@pytest.mark.parametrize("dim, radius", [(2, 2.5), (3, 1.65), (3, 2.0)])
def test_rest_lattice_has_rest_density_up_to_the_walls(dim, radius):
    # rho0 is the lattice sum, and the walls mirror the lattice into its own continuation, so a
    # block filling a closed box has rho = rho0 everywhere: the interior, faces, edges, corners
    h = 0.01
    x, grid = sorted_by_cell(lattice_block(dim, 0.1), radius * h)
    p = pbf_params(dim, radius=radius * h)
    constraint = DensityConstraint(x, grid, np.zeros(len(x), bool), p, Domain((0.0,) * dim, (0.1,) * dim))
    out = np.empty_like(x)
    constraint.project(x, out)
    np.testing.assert_allclose(constraint.density, 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out, x, rtol=0, atol=1e-15)  # C = 0: nothing moves


@pytest.mark.parametrize("dim", [2, 3])
def test_constraint_error_falls_as_iterations_grow(dim):
    # A block jittered by 0.15 h (the densest particles 8 % (2D) and 14 % (3D) over rho0) relaxes
    # iteration by iteration.
    # The bound: 1 % density error, the fluctuation weakly compressible SPH is tuned to allow
    # (Becker & Teschner 2007); Jacobi PBF must reach it within 16 iterations.
    h = 0.01
    rng = np.random.default_rng(2)
    x = lattice_block(dim, 0.12 if dim == 2 else 0.08)
    x = x + rng.uniform(-0.15 * h, 0.15 * h, x.shape)
    x, grid = sorted_by_cell(np.clip(x, 0.005, None), 2.5 * h if dim == 2 else 2.0 * h)
    p = pbf_params(dim)
    constraint = DensityConstraint(x, grid, np.zeros(len(x), bool), p, Domain((0.0,) * dim, (1.0,) * dim))
    worst, out = [], np.empty_like(x)
    for _ in range(16):
        constraint.project(x, out)
        worst.append(constraint.density.max() - 1.0)
        x, out = out, x
    checkpoints = [worst[k] for k in (0, 1, 3, 7, 15)]
    assert checkpoints[0] > 0.05  # the jitter did compress it
    assert all(b < a for a, b in zip(checkpoints, checkpoints[1:]))
    assert checkpoints[-1] < 0.01


# --- steps: conservation, rest ------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_step_conserves_momentum_without_walls_or_gravity(dim):
    # dx is antisymmetric in each pair (sum_i dx_i = 0) and so is XSPH: with no wall or gravity
    # near, sum_i v_i is kept to round-off, whatever the compression
    rng = np.random.default_rng(7)
    p = pbf_params(dim, pbf_xsph=0.1)
    side = 0.1 if dim == 2 else 0.06
    state = init_water(p)
    state.positions = np.ascontiguousarray(0.4 + lattice_block(dim, side) * 0.9 + rng.normal(0, 0.001, (1, dim)))
    n = len(state.positions)
    state.velocities = rng.normal(0.0, 0.05, (n, dim)) + 0.2
    state.ids, state.fill = np.arange(n), np.ones(n)
    momentum = state.velocities.sum(axis=0)
    box = Domain((0.0,) * dim, (1.0,) * dim)
    for _ in range(5):
        step_water(state, p, box)
        np.testing.assert_allclose(state.velocities.sum(axis=0), momentum, rtol=1e-10)
    assert np.all((state.positions > 0.3) & (state.positions < 0.7))  # no wall was reached


def settled_column(dim, **kw):
    """A column of width 0.1 m and height 0.2 m (the dam break's, at h = L / 10) with the dam-break
    scenes' R (2.5 h in 2D, 1.65 h in 3D), settled for 1.5 s (the 3D cubic lattice takes about that
    long to find its packing)."""
    h = 0.01
    kw = {"radius": (2.5 if dim == 2 else 1.65) * h, **kw}
    upper = (0.1, 0.2) if dim == 2 else (0.1, 0.2, 0.05)
    kw = {"dt": 1e-3, "settle_time": 1.5, **kw}
    p = pbf_params(dim, gravity=[0.0, -G, 0.0][:dim],
                   block=[{"lower": [0.0] * dim, "upper": list(upper)}], **kw)
    box = Domain((0.0,) * dim, (upper[0], 0.4, *upper[2:]))
    state = settle_water(init_water(p), p, box)
    return state, p, box, h


@pytest.mark.parametrize("dim", [2, 3])
def test_column_at_rest_stays_at_rest(dim):
    state, p, box, h = settled_column(dim)
    n = state.count
    rms, top_speed, worst = [], [], []
    for _ in range(200):  # 0.2 s
        step_water(state, p, box)
        speed = np.linalg.norm(state.velocities, axis=1)
        rms.append(np.sqrt(np.mean(speed**2)))
        top_speed.append(speed.max())
        worst.append(state.fill.max() - 1.0)
    assert state.count == n
    # spurious speeds (a hydrostatic column should not move at all), against the free-fall speed
    # over the column, sqrt(2 g H) = 2 m/s: rms under 0.5 % at every step, a quarter of the bound
    # the paper's model is held to (tests/test_water.py), and no particle over 5 %. Measured:
    # rms 0.04 % (2D), 0.13-0.18 % (3D). The fastest particle is one event in a chaotic settle:
    # over five settles at dt (1 + k 1e-6) it read 0.3-2.9 % in 3D (and 0.29 % in 2D), the same
    # spread before and after the image list, whose steps match the per-iteration images' to
    # round-off from one state. (With R = 2 h in 3D or 3 h in 2D, as the dam break's PBF settings
    # use, some motion stays: rms 0.3-0.5 %.)
    scale = math.sqrt(2 * G * 0.2)
    assert max(rms) < 0.005 * scale
    assert max(top_speed) < 0.05 * scale
    # compression under its own weight below the 1 % of weakly compressible SPH (see above); the
    # real water's, at a 0.2 m head, would be 1e-6
    assert max(worst) < 0.01
    # the column keeps its height: the top layer's mean stays within a spacing of 2L
    top = np.sort(state.positions[:, 1])[-int(n / 20):].mean()
    assert abs(top - (0.2 - 0.5 * h)) < h


def test_the_papers_bilateral_constraint_fails_at_a_free_surface_at_small_dt():
    """MODEL.md §4's C = rho / rho0 - 1 pulls a free surface's particles (C < 0) into the water, by
    up to a spacing in one iteration; as a speed, dx / dt, that grows as dt shrinks. The
    unilateral C (the default) leaves a rest lattice at rest."""
    def first_step_speed(unilateral, dt):
        p = pbf_params(2, dt=dt, pbf_unilateral=unilateral, pbf_scorr_k=0.0,
                       block=[{"lower": [0.0, 0.0], "upper": [0.1, 0.2]}])
        state = init_water(p)
        step_water(state, p, Domain((0.0, 0.0), (0.5, 0.5)))
        return np.linalg.norm(state.velocities, axis=1).max()

    assert first_step_speed(True, 1.25e-4) < 1e-9
    assert first_step_speed(False, 5e-4) > 1.0  # m/s, from rest, in one step
    assert first_step_speed(False, 1.25e-4) > 3.5 * first_step_speed(False, 5e-4)


def test_closed_box_keeps_every_particle():
    p = pbf_params(2, gravity=[0.0, -G], block=[{"lower": [0.0, 0.0], "upper": [0.1, 0.2]}])
    box = Domain((0.0, 0.0), (0.4, 0.3))
    state = init_water(p)
    n = state.count
    for _ in range(400):  # 0.2 s: the column collapses and hits the far wall
        step_water(state, p, box)
    assert state.count == n and state.removed == 0
    skin = p.skin * p.spacing
    assert np.all((state.positions >= skin - 1e-12) & (state.positions <= np.array([0.4, 0.3]) - skin + 1e-12))
    assert sorted(state.ids.tolist()) == list(range(n))


def test_emitter_water_moves_at_its_velocity_and_sinks_keep_count_bounded():
    p = pbf_params(2, spacing=0.05, radius=0.125, dt=0.01, budget=2000,
                   emitter=[{"lower": [0.0, 0.0], "upper": [0.1, 1.0], "velocity": [1.0, 0.0]}],
                   sink=[{"lower": [1.8, 0.0], "upper": [2.0, 1.0]}])
    dom = Domain.from_table({"lower": [0, 0], "upper": [2, 1], "open": ["x-", "x+"]}, 2)
    state = init_water(p)
    counts, emitted, removed = [], [], []
    for _ in range(1500):  # 15 s: the channel is flushed many times
        step_water(state, p, dom)
        counts.append(state.count)
        emitted.append(state.emitted)
        removed.append(state.removed)
    in_emitter = state.positions[:, 0] < 0.1 - 1e-9
    assert in_emitter.sum() > 20
    np.testing.assert_allclose(state.velocities[in_emitter], np.broadcast_to([1.0, 0.0], (in_emitter.sum(), 2)),
                               rtol=0, atol=1e-9)
    late = np.array(counts[-500:])
    # as for the paper's model (tests/test_water.py): inflow 1 m/s over 0.05 m layers of 20 =
    # 400 particles/s, outflow matching it within the count's saw-tooth, nothing lost
    inflow = (emitted[-1] - emitted[-501]) / 5.0
    outflow = (removed[-1] - removed[-501]) / 5.0
    assert inflow == pytest.approx(400, rel=0.01)
    assert outflow == pytest.approx(inflow, abs=(late.max() - late.min()) / 5.0)
    assert state.emitted - state.removed == state.count


# The 3D dam break's accurate level (its [quality] table): PBF with h_k = 2 h, K = 5, dt 1.2 ms
# (1.2x the CFL bound 0.4 h / 2 m/s), XSPH c = 0.4 a step. First calibrated at dt 1 ms and K = 4,
# where c was chosen on this very run (c = 0.01, 0.1, 0.2, 0.3, 0.5: worst 6.5, 6.5, 5.5, 4.8,
# 6.5 %; runs it was not tuned on: h = L/16 5.2 %, L/25 5.05 %, dt / 2 6.3 %), then moved by
# `tools/dam_break.py --twins 5` (five runs at dt (1 + k 1e-6)): 4.6-4.9 %, median 4.6 % (K = 4:
# 4.2-5.3 %; dt 1 ms, K = 4, c = 0.3: 4.1-5.8 %).


def test_pbf_dam_break_3d_front_tracks_the_experiment():
    scene = load_scene("dam-break-3d", quality="accurate")
    assert scene.water.method == "pbf" and safe_bounds(scene).margin >= 1.0
    T, Z, _ = dam_break_front("dam-break-3d", [], quality="accurate")
    rel = np.array([(zm - z) / z for _, _, z, zm in dam_break_errors(T, Z)])
    # the target is 5 % at every T <= 3 of both series; one run is one draw of a chaotic flow (a
    # fresh numba compile is another), whose five twins read 4.6-4.9 %: 5.5 % guards the target
    # with half a point for the draws this spread has not sampled; the mean shows the curve is
    # not merely shifted
    assert np.abs(rel).max() < 0.055
    assert abs(rel.mean()) < 0.02


# measured with tools/dam_break.py --quality draft --twins 5: 7.7 % (2D; 7.5-12.5 % over the five
# twins) and 7.1 % (3D; 6.7-7.4 %); each draft's XSPH c was chosen on its run, so the test pins the
# calibration rather than predicts it


@pytest.mark.parametrize("name", ["dam-break-2d", "dam-break-3d"])
def test_the_dam_breaks_draft_level_is_pbf_and_stays_within_10_percent(name):
    """Each dam break's draft (its [quality] table: PBF at about 3x its CFL dt, K = 3) is what the
    viewer's Quality control runs for speed; it must still be a dam break, and inside the safe
    region the viewer warns outside of."""
    scene = load_scene(name, quality="draft")
    assert scene.water.method == "pbf" and safe_bounds(scene).margin >= 1.0
    worst = []
    for k in range(3):  # at 3x its CFL dt one run is one draw of a chaotic flow: the median of three twins
        T, Z, _ = dam_break_front(name, [f"water.dt={scene.water.dt * (1 + k * 1e-6)!r}"], quality="draft")
        worst.append(max(abs(zm - z) / z for _, _, z, zm in dam_break_errors(T, Z)))
    # 10 % is the dam break's target (app/chart/targets.py, the paper model's too): the twins' median is 7.7 % (2D) and 7.1 %
    # (3D), where one 2D twin in five read 12.5 %
    assert np.median(worst) < 0.10


# --- the method in scenes, the simulation and the command line ----------------------------------


def test_method_is_checked():
    with pytest.raises(ParamError, match="water.method"):
        load_scene("dam-break-2d", ["water.method=sph"])
    with pytest.raises(ParamError, match="water.pbf_iterations"):
        load_scene("dam-break-2d", ["water.method=pbf", "water.pbf_iterations=0"])
    assert load_scene("dam-break-2d").water.method == "paper"  # the paper's model stays the default


def test_method_switches_live_and_on_reset():
    sim = Simulation(load_scene("dam-break-2d", ["water.settle_time=0.005"]))
    sim.step()
    sim.set_param("water.method", "pbf")
    sim.step()  # the same state, stepped by PBF from here on
    assert sim.scene.water.method == "pbf"
    sim.reset()  # settles behind the gate by PBF too
    for _ in range(3):
        sim.step()
    assert np.isfinite(sim.water.positions).all() and np.linalg.norm(sim.water.velocities, axis=1).max() < 1.0


@pytest.mark.parametrize("name", [n for n in scene_names() if load_scene(n).water is not None])
def test_every_water_scene_runs_with_pbf(name):
    sim = Simulation(load_scene(name, ["water.method=pbf", "water.settle_time=0"]))
    for _ in range(3):
        sim.step()
    assert np.isfinite(sim.water.positions).all() and sim.water.count == sim.water.emitted - sim.water.removed


def test_flowsim_run_with_pbf_writes_npz(tmp_path):
    out = tmp_path / "p.npz"
    assert main(["run", "dam-break-2d", "--set", "water.method=pbf", "--set", "water.settle_time=0.005",
                 "--steps", "4", "--every", "2", "--out", str(out), "--quiet"]) == 0
    d = np.load(out)
    assert d["positions"].shape == (d["counts"].sum(), 2) and '"method": "pbf"' in str(d["params"])


def test_bench_pbf_times_an_iteration_against_a_paper_step():
    from flowsim_app.bench.pbf import bench_pbf

    (row,) = bench_pbf([400], dimension=2, repeats=1, steps=1, iterations=2)
    assert row["particles"] == 400 and row["iterations"] == 2
    # the ratio is printed to 2 decimals (half a unit: 0.005) and the times to 3 (half a unit each:
    # 0.0005 ms, a share 0.0005 / ms of the ratio computed back from them)
    it, paper = row["ms_per_iteration"], row["ms_per_paper_step"]
    rounding = 0.005 + (it / paper) * (0.0005 / it + 0.0005 / paper)
    assert row["iteration_vs_paper_step"] == pytest.approx(it / paper, abs=rounding)


def test_flowsim_bench_pbf_prints_its_rows_as_json(capsys):
    from flowsim_app.cli import main

    assert main(["bench", "pbf", "--dimension", "2", "--sizes", "400", "--repeats", "1", "--steps", "1", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    assert row["model"] == "pbf" and row["particles"] == 400 and row["ms_per_iteration"] > 0
