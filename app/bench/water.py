"""`flowsim bench water`: how fast the water kernel steps, as medians of repeated timed runs.

The machines this runs on are shared and noisy, so each size is timed `--repeats` times and the
median reported, with its ratio of time per particle-step to the smallest size's, measured in the
same run (the linearity the water issue asks for: within 1.5x from 10k to 400k).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from flowsim_core import CellGrid, Domain, WaterParams, count_neighbours, init_water, step_water


def water_case(n_target: int, dimension: int, seed: int = 0):
    """A closed box filled with water on a jittered rest lattice, R chosen for ~17 neighbours in 3D
    (R = 1.65 h) and ~18 in 2D (R = 2.5 h); no gravity, a gentle rule (a) so the lattice holds."""
    h = 0.01
    side = max(2, round(n_target ** (1.0 / dimension)))
    L = side * h
    radius = 1.65 * h if dimension == 3 else 2.5 * h
    params = WaterParams.from_table(
        {
            "spacing": h, "radius": radius, "alpha": 1e-4, "beta": 0.1, "dt": 1e-3,
            "budget": side**dimension + 1,
            "block": [{"lower": [0.0] * dimension, "upper": [L] * dimension}],
        },
        dimension,
    )
    domain = Domain.from_table({"lower": [0.0] * dimension, "upper": [L] * dimension}, dimension)
    state = init_water(params)
    rng = np.random.default_rng(seed)
    state.positions += rng.uniform(-0.1 * h, 0.1 * h, state.positions.shape)
    return state, params, domain


def mean_neighbours(state, params) -> float:
    grid = CellGrid.build(state.positions, params.radius)
    x = np.ascontiguousarray(state.positions[grid.order])
    out = np.empty(len(x), dtype=np.int64)
    count_neighbours(x, grid.cell_start, grid.origin, grid.dims, 1.0 / grid.cell_size, params.radius, out)
    return float(out.mean())


def bench_water(sizes, dimension=3, repeats=5, steps=10) -> list[dict]:
    rows = []
    for n in sizes:
        state, params, domain = water_case(n, dimension)
        step_water(state, params, domain)  # compile (or load numba's cache) and warm up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(steps):
                step_water(state, params, domain)
            times.append((time.perf_counter() - t0) / steps)
        ms = statistics.median(times) * 1e3
        rows.append({
            "model": "water", "dimension": dimension, "particles": state.count,
            "neighbours": round(mean_neighbours(state, params), 1),
            "ms_per_step": round(ms, 3),
            "particle_steps_per_s": round(state.count / (ms / 1e3)),
            "runs": repeats, "steps_per_run": steps,
        })
    base = rows[0]["ms_per_step"] / rows[0]["particles"]
    for row in rows:
        row["cost_per_particle_vs_first"] = round(row["ms_per_step"] / row["particles"] / base, 2)
    return rows
