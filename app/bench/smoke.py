"""`flowsim bench smoke`: full smoke clocks on a chimney-like scene, with each integrator's accuracy."""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from flowsim_core import (
    SMOKE_SPECS,
    Domain,
    EddyParams,
    SmokeParams,
    Source,
    add_smoke,
    colormap,
    core_orbit_drift,
    grid_3d,
    init_smoke,
    splat,
    step_smoke,
)
from flowsim_core.stability_cases import ring_core_orbit


def bench_smoke(n_particles: int = 100_000, n_eddies: int = 100, image_px: int = 512, clocks: int = 60,
                seed: int = 0, repeats: int = 3, integrator: str = SMOKE_SPECS["integrator"].default) -> dict:
    """Time full smoke clocks on a chimney-like scene; returns ms per clock (median of `repeats` runs)
    and, for the integrator's accuracy at the same clock, `core_orbit_drift` at the largest |omega|.

    Scene: a 3 m x 3 m box, open on the right and at the top, wind 0.3 m/s to the right, `n_eddies`
    free eddies (core radii 5-25 cm, cutoff 4 core radii, |omega| 1-3 rad/s), `n_particles` smoke
    particles spread over it (repulsion radius 1.5 mean spacings), one source; each clock also splats
    an image_px x image_px density image and colours it.

    The bench runs the workload it names at every timed clock: the eddies do not decay, and births
    (capped at `n_eddies`) replace those the wind carries out; before each clock, untimed, the
    particles that left by the open faces are replaced at random places. The mean counts over the
    timed clocks are reported.
    """
    domain = Domain((0.0, 0.0), (3.0, 3.0), ("x+", "y+"))
    spacing = math.sqrt(9.0 / max(n_particles, 1))
    dt = 1.0 / 60.0
    # births (about n/5 a clock, capped at n) replace the eddies the wind carries out
    births = 0.2 * n_eddies * EddyParams().reference_dt / dt
    eddy = EddyParams(
        wind=(0.3, 0.0), spawn_rate=births, initial=n_eddies, radius_min=0.05, radius_max=0.25,
        omega_min=1.0, omega_max=3.0, growth_time=0.0, decay=1.0, remove_below=0.0, cutoff=4.0,
        max_eddies=n_eddies,
    )
    params = SmokeParams(
        max_particles=2 * n_particles, dissipation=0.002, remove_below=0.05, repulsion=1e-7,
        repulsion_radius=1.5 * spacing, sources=(Source((0.2, 0.2), (0.4, 0.4), 50.0),), eddies=eddy,
        integrator=integrator,
    )
    timings = {"total": [], "splat": [], "colormap": []}
    counts, eddy_counts = [], []
    phases: dict = {}
    for rep in range(repeats + 1):  # the first run compiles and warms up
        rng = np.random.default_rng(seed)
        state = init_smoke(params, domain, rng)
        extra = rng.random((n_particles, 2)) * 3.0
        add_smoke(state, params, extra, np.ones(n_particles))
        image = np.zeros((image_px, image_px))
        t_total = t_splat = t_cmap = 0.0
        for _ in range(clocks):
            deficit = n_particles - state.count
            if deficit > 0:
                add_smoke(state, params, rng.random((deficit, 2)) * 3.0, np.ones(deficit))
            if rep:
                counts.append(state.count)
                eddy_counts.append(state.eddies.count)
            t0 = time.perf_counter()
            step_smoke(state, params, dt, rng, domain, timings=phases if rep else None)
            t1 = time.perf_counter()
            splat(state.positions, state.density, domain.lower, domain.upper, image.shape, out=image)
            t2 = time.perf_counter()
            colormap(image, 2.0 / (spacing * spacing))  # twice the mean density: opaque
            t3 = time.perf_counter()
            t_total += t3 - t0
            t_splat += t2 - t1
            t_cmap += t3 - t2
        if rep:
            timings["total"].append(1e3 * t_total / clocks)
            timings["splat"].append(1e3 * t_splat / clocks)
            timings["colormap"].append(1e3 * t_cmap / clocks)
    med = {k: float(np.median(v)) for k, v in timings.items() if v}
    per_phase = {f"ms_{k}": 1e3 * t / (clocks * repeats) for k, t in phases.items()}
    return per_phase | {
        "ms_per_clock": med["total"],
        "clocks_per_s": 1e3 / med["total"],
        "ms_splat": med["splat"],
        "ms_colormap": med["colormap"],
        "ms_step": med["total"] - med["splat"] - med["colormap"],
        "particles": round(float(np.mean(counts))),
        "eddies": round(float(np.mean(eddy_counts)), 1),
        "image_px": image_px,
        "integrator": integrator,
        "core_orbit_drift": core_orbit_drift(integrator, omega=eddy.omega_max, dt=dt),
        "threads": numba.get_num_threads(),
    }


BOX_3D = ((0.0, 0.0, -1.0), (4.0, 3.0, 1.0))  # m: chimney-3d's domain, closed


def smoke_3d_table(n_particles: int, n_rings: int, nodes: int, integrator: str) -> dict:
    """The [smoke] table of the 3D workload (SmokeParams.from_table(..., dimension=3)): rings of radii
    12-30 cm, core 0.2 R, |circulation| 0.05-0.15 m^2/s, any orientation, half of them reversed (at
    32 nodes their spacing is 0.98 delta: a fatter core, as chimney-3d's 0.5 R, would put 32 nodes
    0.39 delta apart, where a ring breaks up: `flowsim stability`'s rings-spacing map), `n_rings` of
    them given at full strength and HELD: no births, no decay, no removal, and resampling off
    (split_above 1000 delta, merge_below 0), so every timed clock steps the same rings and nodes;
    the box is closed, so neither rings nor smoke leave it. In the 1 s a timed run lasts the rings
    deform one another (the median grows to 1.25x its size, the same at dt / 4: the flow, not the step)."""
    lo, hi = BOX_3D
    spacing = (math.prod(b - a for a, b in zip(lo, hi)) / max(n_particles, 1)) ** (1.0 / 3.0)
    margin = 0.35  # m: the largest ring's radius and then some, so that every ring fits at birth
    return {
        "max_particles": 2 * n_particles, "dissipation": 0.002, "remove_below": 0.05, "repulsion": 2e-7,
        "repulsion_radius": 1.5 * spacing, "integrator": integrator,
        "source": [{"lower": [0.42, 1.0, -0.08], "upper": [0.58, 1.08, 0.08], "amount": 150.0}],
        "eddies": {
            "initial": n_rings, "spawn_rate": 0.0, "radius_min": 0.12, "radius_max": 0.3,
            "circulation_min": 0.05, "circulation_max": 0.15, "core": 0.2, "spread": 180.0, "reverse": 0.5,
            "nodes": nodes, "growth_time": 0.0, "decay": 1.0, "remove_below": 0.0, "split_above": 1000.0,
            "merge_below": 0.0, "max_rings": n_rings, "max_nodes": max(n_rings * nodes, 6),
            "spawn": [{"lower": [lo[k] + margin for k in range(3)], "upper": [hi[k] - margin for k in range(3)]}],
        },
    }


def bench_smoke_3d(n_particles: int = 100_000, n_rings: int = 50, nodes: int = 32, grid_px: int = 64,
                   clocks: int = 30, seed: int = 0, repeats: int = 3,
                   integrator: str = SMOKE_SPECS["integrator"].default) -> dict:
    """Time full 3D smoke clocks: ms per clock (median of `repeats` runs), per phase, and the
    density grid (density.grid_3d, `grid_px` cells along the longest side, as Simulation.density_grid
    makes it for the viewer) beside them.

    Workload (smoke_3d_table): a closed box of chimney-3d's size, 4 m x 3 m x 2 m, `n_rings` held rings of
    `nodes` nodes moving by their own field and one another's, `n_particles` smoke particles spread
    over the box (repulsion radius 1.5 mean spacings) and one source; before each clock, untimed,
    particles that faded out are replaced at random places. The counts reported are the means over
    the timed clocks (the rings' and nodes' stay at n_rings and n_rings x nodes).
    """
    params = SmokeParams.from_table(smoke_3d_table(n_particles, n_rings, nodes, integrator), dimension=3)
    domain = Domain(*BOX_3D)
    lo, hi = np.array(BOX_3D[0]), np.array(BOX_3D[1])
    dt = 1.0 / 30.0  # the 3D scenes' clock
    timings = {"total": [], "grid": []}
    counts, ring_counts, node_counts = [], [], []
    phases: dict = {}
    for rep in range(repeats + 1):  # the first run compiles and warms up
        rng = np.random.default_rng(seed)
        state = init_smoke(params, domain, rng)
        t_total = t_grid = 0.0
        for _ in range(clocks):
            deficit = n_particles - state.count
            if deficit > 0:
                add_smoke(state, params, lo + rng.random((deficit, 3)) * (hi - lo), np.ones(deficit))
            if rep:
                counts.append(state.count)
                ring_counts.append(state.eddies.count)
                node_counts.append(state.eddies.node_count)
            t0 = time.perf_counter()
            step_smoke(state, params, dt, rng, domain, timings=phases if rep else None)
            t1 = time.perf_counter()
            grid_3d(state.positions, state.density, domain.lower, domain.upper, grid_px)
            t2 = time.perf_counter()
            t_total += t2 - t0
            t_grid += t2 - t1
        if rep:
            timings["total"].append(1e3 * t_total / clocks)
            timings["grid"].append(1e3 * t_grid / clocks)
    med = {k: float(np.median(v)) for k, v in timings.items()}
    per_phase = {f"ms_{k}": 1e3 * t / (clocks * repeats) for k, t in phases.items()}
    return per_phase | {
        "ms_per_clock": med["total"],
        "clocks_per_s": 1e3 / med["total"],
        "ms_grid": med["grid"],
        "ms_step": med["total"] - med["grid"],
        "dimension": 3,
        "particles": round(float(np.mean(counts))),
        "rings": round(float(np.mean(ring_counts)), 1),
        "nodes": round(float(np.mean(node_counts)), 1),
        "grid_px": grid_px,
        "integrator": integrator,
        # the integrator's accuracy at the same clock: a tracer's drift per turn at half a core
        # radius from the workload's fastest core (its smallest, strongest ring)
        "ring_core_drift": ring_core_orbit(integrator, dt, circulation=0.15, radius=0.12, core=0.2)["drift"],
        "threads": numba.get_num_threads(),
    }
