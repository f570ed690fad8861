"""The water surface's compute per reconstruction against splashsurf's subdomain size.

    python -m tools.surface_cost [--scene stream-3d --rung 0 --at 8] [--repeats 15]

Runs the scene headless at one of its auto rungs to `--at` simulated seconds, then times
`pysplashsurf.reconstruct_surface` on that frame's particles with the viewer's settings
(surface.splashsurf_options: one thread, its smoothing length and iso level), at each of the
governor's grids (CUBE_SIZES) and for each subdomain size: splashsurf's default of 64 cubes a side,
the viewer's SUBDOMAIN_CUBES, 16, and no subdomains. Compute time (process time), the median of
`--repeats` calls, the sizes alternated within each repeat.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("RAYON_NUM_THREADS", "1")  # as the viewer's surface process runs (surface.py)

import numpy as np  # noqa: E402
import pysplashsurf  # noqa: E402

from flowsim_app.viewer import auto_quality  # noqa: E402
from flowsim_app.viewer import surface as sf  # noqa: E402
from flowsim_core import Simulation  # noqa: E402

SUBDOMAINS = {"64 (splashsurf's)": {"subdomain_num_cubes_per_dim": 64},
              f"{sf.SUBDOMAIN_CUBES} (the viewer's)": {"subdomain_num_cubes_per_dim": sf.SUBDOMAIN_CUBES},
              "16": {"subdomain_num_cubes_per_dim": 16},
              "none": {"subdomain_grid": False}}


def frame(scene_name: str, rung: int, at: float) -> tuple[np.ndarray, float]:
    scene, _ = auto_quality.scene_for(scene_name, (), auto_quality.AUTO, rung)
    sim = Simulation(scene)
    while sim.time < at:
        sim.step()
    return np.ascontiguousarray(sim.water.positions, dtype=np.float32), float(scene.water.spacing)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="stream-3d")
    p.add_argument("--rung", type=int, default=0, help="the auto ladder's rung (0: the cheapest)")
    p.add_argument("--at", type=float, default=8.0, help="simulated seconds before the frame is taken")
    p.add_argument("--repeats", type=int, default=15)
    args = p.parse_args()
    points, spacing = frame(args.scene, args.rung, args.at)
    print(f"{args.scene}, rung {args.rung}, t = {args.at} s: {len(points):,} particles, h = {100 * spacing:.3g} cm")
    print("| cube (radii) | " + " | ".join(f"subdomains {k}, ms" for k in SUBDOMAINS) + " | triangles |")
    print("|---" * (len(SUBDOMAINS) + 2) + "|")
    for cube in sf.CUBE_SIZES:
        times = {k: [] for k in SUBDOMAINS}
        triangles = 0
        for _ in range(args.repeats):
            for name, options in SUBDOMAINS.items():
                t0 = time.process_time()
                result = pysplashsurf.reconstruct_surface(points, **{**sf.splashsurf_options(spacing, cube), **options})
                times[name].append(time.process_time() - t0)
                triangles = len(result.mesh.triangles)
        cells = " | ".join(f"{1e3 * statistics.median(t):.1f}" for t in times.values())
        print(f"| {cube} | {cells} | {triangles:,} |")


if __name__ == "__main__":
    main()
