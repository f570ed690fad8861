"""float32 against float64 in PBF's density pass, the lever of twice the SIMD lanes, on stream-3d's draft.

    python tools/pbf_float32.py          # about a minute

The draft runs 1.5 simulated seconds (the channel filling, about 13k particles), then one step's
neighbour list and positions are taken and the lambda pass (Eq. 1 and 11: each particle's density
and constraint gradient over its neighbours, the pass that costs most) is timed two ways, alternated:
the same loop written once in float64 and once in float32, its literals float32 too (a float64
literal would turn every operation back into float64). Also timed: the project's own kernels
(pbf_kernels.pbf_lambda_kernel and pbf_delta_kernel) given float32 arrays as they are written.
Medians of five runs of 300 passes; the two passes' lambdas compared.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from flowsim_core import Simulation, load_scene
from flowsim_core import pbf as P
from flowsim_core.pbf_kernels import pbf_delta_kernel, pbf_lambda_kernel

REPS = 300
RUNS = 5


def draft_constraint():
    """(DensityConstraint, x) of one step of stream-3d's draft once the channel has filled."""
    sim = Simulation(load_scene("stream-3d", quality="draft"), seed=1)
    while sim.time < 1.5:
        sim.step()
    captured = {}
    project = P.DensityConstraint.project

    def keep(self, x, x_out):
        captured["c"], captured["x"] = self, P.three_columns(x).copy()
        return project(self, x, x_out)

    P.DensityConstraint.project = keep
    try:
        sim.step()
    finally:
        P.DensityConstraint.project = project
    return captured["c"], captured["x"]


def lambda_pass(ft):
    """The lambda pass over the neighbour list in the float type `ft`, every literal of that type."""
    zero, one, tiny = ft(0.0), ft(1.0), ft(1e-30)

    @numba.njit(fastmath=True, inline="always")
    def pair(dx, dy, dz, h, poly6, spiky):
        r2 = dx * dx + dy * dy + dz * dz
        t = max(h * h - r2, zero)
        r = np.sqrt(r2)
        q = max(h - r, zero)
        return poly6 * t * t * t, -spiky * q * q / max(r, tiny), r2

    @numba.njit(fastmath=True)
    def sums(x, i, nbr, count, h, poly6, spiky):
        rho = gx = gy = gz = g2 = zero
        for k in range(count[i]):
            j = np.uint64(nbr[i, k])
            dx, dy, dz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
            w, s, r2 = pair(dx, dy, dz, h, poly6, spiky)
            rho += w
            gx += s * dx
            gy += s * dy
            gz += s * dz
            g2 += s * s * r2
        return rho, gx, gy, gz, g2

    @numba.njit(parallel=True, fastmath=True)
    def kernel(x, nbr, count, h, poly6, spiky, rho0, eps, lam):
        for i in numba.prange(x.shape[0]):
            rho, gx, gy, gz, g2 = sums(x, i, nbr, count, h, poly6, spiky)
            c = max(rho / rho0 - one, zero)
            lam[i] = -c / ((gx * gx + gy * gy + gz * gz + g2) / (rho0 * rho0) + eps)

    return kernel


def alternated_medians(runs: dict) -> dict:
    """{name: median ms a call}, the runs taken in turn, RUNS times REPS calls each."""
    for run in runs.values():
        run()  # compiles
    times: dict = {name: [] for name in runs}
    for _ in range(RUNS):
        for name, run in runs.items():
            t0 = time.perf_counter()
            for _ in range(REPS):
                run()
            times[name].append(1e3 * (time.perf_counter() - t0) / REPS)
    return {name: float(np.median(t)) for name, t in times.items()}


def main() -> None:
    c, x = draft_constraint()
    print(f"stream-3d draft: {len(x)} particles, {numba.get_num_threads()} threads")
    lams, runs = {}, {}
    for name, ft in (("float64", np.float64), ("float32", np.float32)):
        kernel, xs, lam = lambda_pass(ft), np.ascontiguousarray(x, dtype=ft), np.empty(len(x), dtype=ft)
        args = (xs, c.nbr, c.count, ft(c.h), ft(c.poly6), ft(c.spiky), ft(c.rho0), ft(c.eps), lam)
        runs[f"lambda pass, {name}"] = lambda kernel=kernel, args=args: kernel(*args)
        lams[name] = lam
    for name, ft in (("float64", np.float64), ("float32 arrays", np.float32)):
        xs = np.ascontiguousarray(x, dtype=ft)
        lam, dens, out = np.empty(len(x), dtype=ft), np.empty(len(x), dtype=ft), np.empty_like(xs)
        images = (c.images[0], c.images[1], np.ascontiguousarray(c.images[2], dtype=ft))
        lam_args = (xs, c.nbr, c.count, *images, *(ft(v) for v in (c.h, c.poly6, c.spiky, c.rho0, c.eps, c.c_floor)),
                    lam, dens)
        delta_args = (xs, c.nbr, c.count, *images, lam, c.held,
                      *(ft(v) for v in (c.h, c.poly6, c.spiky, c.rho0, c.scorr_scale, c.inv_w_dq, c.scorr_shift)), out)

        def iteration(lam_args=lam_args, delta_args=delta_args):
            pbf_lambda_kernel(*lam_args)
            pbf_delta_kernel(*delta_args)

        runs[f"the project's iteration, {name}"] = iteration
    for name, ms in alternated_medians(runs).items():
        print(f"{name:40s} {ms:.3f} ms")
    rel = np.max(np.abs(lams["float32"] - lams["float64"])) / np.max(np.abs(lams["float64"]))
    print(f"largest lambda difference, float32 against float64: {rel:.2g} of the largest lambda")


if __name__ == "__main__":
    main()
