"""`flowsim stability [--quick] --out DIR`: run every map through the sweep runner, then write
DIR/stability.csv (one row per run), DIR/<map>.png and DIR/summary.txt (each map's caption: the
measured boundary against the derived one). `flowsim stability [--quick] --replot CSV` draws the
maps of a CSV it wrote again, beside it, without running them."""

from __future__ import annotations

import csv
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from flowsim_core import ParamError

from ..sweep import Point, executor_for, run_points
from .maps import MapSpec, all_maps
from .report import caption, plot, read_csv, row_class, write_csv


def points_of(spec: MapSpec) -> list[Point]:
    return [Point(spec.measure, {**spec.fixed, spec.x.arg: x, spec.y.arg: y}, {"map": spec.name})
            for y in spec.y.values for x in spec.x.values]


def run_maps(maps: list[MapSpec], out: Path, executor, progress=None) -> dict[str, str]:
    """Run `maps` on `executor` (cached under out/cache), write the CSV, PNGs and summary;
    returns each map's caption by name."""
    out.mkdir(parents=True, exist_ok=True)
    points = [p for spec in maps for p in points_of(spec)]
    rows = run_points(points, executor, out / "cache", progress)
    write_csv(out / "stability.csv", rows)
    captions = {}
    for spec in maps:
        mine = [r for r in rows if r["map"] == spec.name]
        captions[spec.name] = caption(spec, mine)
        plot(spec, mine, captions[spec.name], out / f"{spec.name}.png")
    (out / "summary.txt").write_text("".join(f"{name}: {text}\n\n" for name, text in captions.items()))
    return captions


def replot(maps: list[MapSpec], path: Path) -> dict[str, str]:
    """Draw again, beside the CSV at `path`, each of `maps` that it holds runs of, on the axis
    values its runs were made at (a map's values may have changed since); returns their captions
    by name."""
    try:
        rows = read_csv(path)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ParamError(f"--replot: cannot read {path}: {exc}") from exc
    captions = {}
    for spec in maps:
        mine = [r for r in rows if r.get("map") == spec.name]
        xs, ys = ({r.get(axis.arg) for r in mine} for axis in (spec.x, spec.y))
        if not mine or not all(isinstance(v, (int, float)) for v in xs | ys):
            continue
        made = replace(spec, x=replace(spec.x, values=tuple(sorted(xs))), y=replace(spec.y, values=tuple(sorted(ys))))
        captions[spec.name] = caption(made, mine)
        plot(made, mine, captions[spec.name], path.parent / f"{spec.name}.png")
    if not captions:
        raise ParamError(f"--replot: {path} holds no run of these maps")
    return captions


def cmd_stability(args) -> int:
    workers = args.workers if args.workers is not None else os.cpu_count() or 1
    if workers < 0:
        raise ParamError(f"--workers: must be >= 0, got {workers}")
    maps = all_maps(args.quick)
    if args.maps:
        known = {m.name for m in maps}
        unknown = [m for m in args.maps if m not in known]
        if unknown:
            raise ParamError(f"--map: unknown map {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        maps = [m for m in maps if m.name in args.maps]
    if args.replot:
        for name, text in replot(maps, Path(args.replot)).items():
            print(f"{name}: {text}\n")
        return 0
    start = time.perf_counter()
    total = sum(len(m.x.values) * len(m.y.values) for m in maps)
    print(f"flowsim stability: {len(maps)} maps, {total} runs", file=sys.stderr)

    def progress(done, n, point, row):
        if not args.quiet:
            axes = " ".join(f"{k}={v:.3g}" for k, v in point.args.items() if isinstance(v, float))
            print(f"[{done}/{n}] {point.labels['map']} {axes}: {row_class(row)}", file=sys.stderr)

    with executor_for(args.scheduler, workers) as executor:
        captions = run_maps(maps, Path(args.out), executor, progress)
    for name, text in captions.items():
        print(f"{name}: {text}\n")
    print(f"wrote {args.out}/stability.csv, {len(maps)} PNGs and summary.txt in {time.perf_counter() - start:.0f} s",
          file=sys.stderr)
    return 0

