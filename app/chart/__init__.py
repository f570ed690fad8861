"""`flowsim chart`: speed against accuracy, per scene (MODEL.md §4).

The points (plan.py) run through the sweep runner (flowsim_app.sweep: a local process pool, or a
Dask cluster with --scheduler), each cached under DIR/cache by its config and the code version;
then table.py turns the results into chart.csv and plot.py draws chart.png.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

from flowsim_core import ParamError, load_scene
from flowsim_core.validation import WARMUP_STEPS

from ..sweep import executor_for, run_points
from . import plan as planning
from .table import build_rows, orders_of, read_csv, write_csv
from .targets import write_targets

COST_NOTE = ("cost: seconds per simulated second of the steps alone (1 / real-time factor) on one core: one numba thread "
             "per point, timed by its CPU clock (its wall time on a free core; the wall clock, swung by other work on "
             "the machine, is in chart.csv as wall_cost), after {warmup} warm-up steps, settling and measuring not "
             "timed; {workers} points at a time on a {cores}-core machine. Each panel's title says what its error is "
             "measured against.")


def cmd_chart(args) -> int:
    # here, not at the top: matplotlib loads only for the chart, and `python -m flowsim_app.chart.ladder`
    # runs the ladder module once
    from .ladder import chart_ladders, start_columns, write_ladders
    from .plot import draw

    if args.workers < 0:
        raise ParamError(f"--workers: must be >= 0, got {args.workers}")
    for name in args.scenes or ():
        load_scene(name)  # an unknown scene is bad input (exit 2), before any work
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if args.replot:  # the points as charted: chart.csv read back, nothing run
        if args.scenes or args.quick:
            raise ParamError("--replot redraws DIR/chart.csv as it stands: --scene and --quick do not apply")
        rows, computed, points = read_csv(out / "chart.csv"), [], []
        orders = orders_of(rows)
    else:
        points = planning.plan(args.scenes, quick=args.quick)
        where = args.scheduler or (f"{args.workers} local workers" if args.workers else "this process")
        print(f"flowsim chart: {len(points)} points ({'quick' if args.quick else 'full'}) on {where}", file=sys.stderr)
        computed = []

        def progress(done, total, point, row):
            computed.append(point)
            print(f"[{done}/{total}] {describe(row)}", file=sys.stderr, flush=True)

        with executor_for(args.scheduler, args.workers) as executor:
            results = run_points(points, executor, out / "cache", progress)
        rows, orders = build_rows(results)
        write_csv(rows, out / "chart.csv")
    ladders = chart_ladders(rows)
    write_ladders(ladders, out / "ladder.csv")
    targets = write_targets(rows, out / "targets.csv", start_columns(ladders))
    note = COST_NOTE.format(warmup=WARMUP_STEPS, workers=args.workers or 1, cores=os.cpu_count())
    draw(rows, orders, out / "chart.png", note, ladders)
    wall = time.perf_counter() - start
    if args.replot:
        print(f"redrew {out / 'chart.png'}, targets.csv and ladder.csv from chart.csv ({len(rows)} rows)", file=sys.stderr)
    else:
        print(f"wrote {out / 'chart.csv'} ({len(rows)} rows) and {out / 'chart.png'}: {len(computed)} points computed, "
              f"{len(points) - len(computed)} from the cache, in {wall:.0f} s", file=sys.stderr)
    for t in targets:
        verdict = "the default is the cheapest" if t["default_is_cheapest"] else f"cheapest: {t['cheapest_meeting']}"
        print(f"  target {t['scene']}: {t['measure']} <= {t['tolerance']:.3g}; default {t['default_error']:.3g} at "
              f"{t['default_cost']:.3g} core-s per s; {verdict} ({t['cheapest_error']:.3g} at {t['cheapest_cost']:.3g})",
              file=sys.stderr)
    for (scene, method), o in sorted(orders.items()):
        print(f"  self-convergence {scene} {method}: order {o.get('dt', math.nan):.2f} in dt, "
              f"{o.get('h', math.nan):.2f} in h", file=sys.stderr)
    return 0


def describe(row: dict) -> str:
    """One line for a finished point."""
    series = row.get("method") or row.get("integrator") or ""
    what = f"{row['scene']} {row['fn']} {row['study']} {series}".strip()
    spacing = row.get("spacing_m")
    h = f" h={spacing:.3g}" if isinstance(spacing, float) and math.isfinite(spacing) else ""
    if row.get("failed") or isinstance(row.get("error"), str):
        return f"{what} dt={row['dt']:.3g}{h}: FAILED {row.get('failed') or row.get('error')}"
    return f"{what} dt={row['dt']:.3g}{h}: {row['cost']:.3g} s per simulated s, {row['particles']:.0f} particles"

