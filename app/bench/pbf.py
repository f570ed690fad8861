"""`flowsim bench pbf`: one Position Based Fluids constraint iteration against one step of the
paper's model at equal N, timed in the same run (the target: an iteration costs at most 1.5x a step).

Both run on bench water's case (water_case: a jittered rest lattice filling a closed box, R = 1.65 h
in 3D, 2.5 h in 2D), so the particles and neighbour counts are the same. An iteration is what a PBF
step repeats K times: every lambda, every dx, then the walls and obstacles (DensityConstraint.project
and boundaries.collide) on the step's neighbour list. A whole PBF step (prediction, binning, the
list, K iterations, XSPH) is timed too. Each figure is the median of `repeats` runs of `steps`.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import numpy as np

from flowsim_core import CellGrid, DensityConstraint, collide, serial_if_small, step_water

from .water import mean_neighbours, water_case


def _median_ms(run, repeats: int, steps: int) -> float:
    run()  # compile (or load numba's cache) and warm up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            run()
        times.append((time.perf_counter() - t0) / steps)
    return statistics.median(times) * 1e3


def bench_pbf(sizes, dimension: int = 3, repeats: int = 5, steps: int = 10, iterations: int = 4) -> list[dict]:
    return [_bench_size(n, dimension, repeats, steps, iterations) for n in sizes]


def _bench_size(n: int, dimension: int, repeats: int, steps: int, iterations: int) -> dict:
    state, paper, domain = water_case(n, dimension)
    pbf = replace(paper, method="pbf", pbf_iterations=iterations)
    with serial_if_small(state.count):
        paper_state, pbf_state = state.copy(), state.copy()
        ms_paper = _median_ms(lambda: step_water(paper_state, paper, domain), repeats, steps)
        ms_step = _median_ms(lambda: step_water(pbf_state, pbf, domain), repeats, steps)

        grid = CellGrid.build(state.positions, pbf.radius)
        x = np.ascontiguousarray(state.positions[grid.order])
        constraint = DensityConstraint(x, grid, np.zeros(len(x), dtype=np.bool_), pbf, domain)
        scratch, skin = np.zeros_like(x), pbf.skin * pbf.spacing
        buffers = [x, np.empty_like(x)]

        def iteration():
            constraint.project(buffers[0], buffers[1])
            collide(domain, None, buffers[0], buffers[1], scratch, skin, pbf.restitution)
            buffers.reverse()

        ms_iteration = _median_ms(iteration, repeats, steps)
    return {
        "model": "pbf", "dimension": dimension, "particles": state.count,
        "neighbours": round(mean_neighbours(state, paper), 1), "iterations": iterations,
        "ms_per_paper_step": round(ms_paper, 3),
        "ms_per_iteration": round(ms_iteration, 3),
        "iteration_vs_paper_step": round(ms_iteration / ms_paper, 2),
        "ms_per_pbf_step": round(ms_step, 3),
        "pbf_step_vs_paper_step": round(ms_step / ms_paper, 2),
        "runs": repeats, "steps_per_run": steps,
    }
