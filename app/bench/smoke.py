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
    init_smoke,
    splat,
    step_smoke,
)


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
