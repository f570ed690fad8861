"""`flowsim bench fire`: fire clocks on a candle-like flame, after it reaches its steady size."""

from __future__ import annotations

import time

import numba
import numpy as np

from flowsim_core import RED, WHITE, Domain, EddyParams, FireParams, FixedEddy, SpawnBox, fire_colours, init_fire, step_fire


def bench_fire(rate: float = 600.0, clocks: int = 120, warmup: int = 300, seed: int = 0, repeats: int = 3) -> dict:
    """Time fire clocks on a candle-like flame (the default parameters, a 10 cm fuel box, six fixed
    flame eddies and a few free ones): ms per clock (median of `repeats` runs) after `warmup`
    clocks that let the flame reach its steady size; also the particle count and colour shares."""
    domain = Domain((0.0, 0.0), (1.0, 1.5), ("y+",))
    fixed = tuple(FixedEddy((0.5 + 0.08 * s, 0.25 + 0.15 * k), 0.05, 2.0 * s) for k in range(3) for s in (-1.0, 1.0))
    eddy = EddyParams(
        spawn_rate=0.2, initial=6, radius_min=0.02, radius_max=0.06, omega_min=2.0, omega_max=6.0,
        growth_time=0.2, decay=0.97, max_eddies=40, spawn=(SpawnBox((0.35, 0.1), (0.65, 0.8)),), fixed=fixed,
    )
    params = FireParams(fuel_lower=(0.45, 0.02), fuel_upper=(0.55, 0.05), rate=rate, max_particles=200_000, eddies=eddy)
    dt = 1.0 / 60.0
    runs, counts = [], []
    for rep in range(repeats + 1):  # the first run compiles and warms up
        rng = np.random.default_rng(seed)
        state = init_fire(params, domain, rng)
        for _ in range(warmup):
            step_fire(state, params, dt, rng, domain)
        t0 = time.perf_counter()
        for _ in range(clocks):
            step_fire(state, params, dt, rng, domain)
            colours = fire_colours(state.pressure, params)
        if rep:
            runs.append(1e3 * (time.perf_counter() - t0) / clocks)
            counts.append(state.count)
    ms = float(np.median(runs))
    white = int(np.sum(colours[:, 2] == WHITE[2]))
    red = int(np.sum(colours[:, 1] == RED[1]))
    return {"ms_per_clock": ms, "clocks_per_s": 1e3 / ms, "particles": int(np.median(counts)),
            "white": white, "yellow": state.count - white - red, "red": red,
            "extinguished_per_clock": state.extinguished / (warmup + clocks), "rate": rate,
            "threads": numba.get_num_threads()}
