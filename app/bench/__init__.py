"""`flowsim bench`: how fast the models step, as medians of repeated timed runs.

The machines this runs on are shared and noisy, so every figure is a median of `--repeats` timed
runs, with ratios against a baseline measured in the same run. One module per workload.
"""

from __future__ import annotations

import json
import platform

import numba


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {numba.config.NUMBA_NUM_THREADS} threads, numba {numba.__version__}"


DEFAULT_DIMENSION = {"water": 3, "pbf": 3, "smoke": 2}  # --dimension left out


def cmd_bench(args) -> int:
    dimension = args.dimension if args.dimension is not None else DEFAULT_DIMENSION.get(args.model, 3)
    if args.model == "water":
        from .water import bench_water

        sizes = [int(s) for s in args.sizes.split(",")]
        rows = bench_water(sizes, dimension, args.repeats, args.steps)
    elif args.model == "pbf":
        from .pbf import bench_pbf

        rows = bench_pbf([int(s) for s in args.sizes.split(",")], dimension, args.repeats, args.steps)
    elif args.model == "smoke":
        from flowsim_core import INTEGRATORS

        from .smoke import bench_smoke, bench_smoke_3d

        # speed beside accuracy: each integrator's ms per clock and its drift on an eddy's core (in
        # 3D, on a vortex ring's core)
        bench = bench_smoke_3d if dimension == 3 else bench_smoke
        rows = [{"model": "smoke", **bench(repeats=args.repeats, integrator=i)} for i in INTEGRATORS]
        for row in rows:
            row["ms_vs_first"] = round(row["ms_per_clock"] / rows[0]["ms_per_clock"], 2)
    elif args.model == "fire":
        from .fire import bench_fire

        rows = [{"model": "fire", **bench_fire(repeats=args.repeats)}]
    elif args.model == "scenes":
        from flowsim_core import ParamError

        from .scenes import bench_scenes

        if not 0.0 < args.sim_seconds <= 600.0:  # also refuses NaN
            raise ParamError(f"--sim-seconds: must be in (0, 600] s, got {args.sim_seconds}")
        rows = bench_scenes(args.scenes, args.sim_seconds, windows=args.repeats, quality=args.quality)
    else:
        from .viewer import FULL_STREAM, bench_launch, bench_stream

        rows = [{"model": "viewer", **bench_stream(clients=c, overrides=FULL_STREAM)} for c in (1, 30)]
        for row in rows:
            row["frames_per_s"] = f"{len(row['frames_per_s'])} clients"
        rows.append({"model": "viewer", **bench_launch(overrides=FULL_STREAM)})
    if args.json:
        print(json.dumps({"machine": machine(), "rows": rows}, indent=1))
        return 0
    print(f"# {machine()}; median of {args.repeats} runs")
    keys = list(rows[0])
    print(" | ".join(keys))
    for row in rows:
        print(" | ".join(str(row[k]) for k in keys))
    return 0

