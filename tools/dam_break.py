"""Dam-break validation: run dam-break-2d / -3d, compare the surge front with Martin & Moyce (1952).

    python tools/dam_break.py                      # both scenes: docs/dam_break.txt and docs/dam_break.png
    python tools/dam_break.py --scene dam-break-2d --set water.beta=0.1 --no-plot
    python tools/dam_break.py --sweep water.beta=0.1,0.2,0.3 --scene dam-break-2d
    python tools/dam_break.py --quality draft --no-plot   # the scenes' draft levels
    python tools/dam_break.py --scene dam-break-3d --twins 5 --no-plot   # the spread of a chaotic flow
    python tools/dam_break.py --scene dam-break-2d --sweep water.alpha=0.08,0.12 --tune-on 1.125 --no-plot

`--tune-on A` (A = 1.125 or 2.25, the column's width in inches) scores each setting of a sweep by its
worst error on that series alone (the median over the twins), picks the best, and prints the other
series' worst and mean error for it: the held-out score of a setting chosen on data it is not
scored on. Without a sweep it marks the series in the table and the figure as tuned / held out.

The flow is chaotic: a dt larger by one part in a million moves the worst error by up to a point.
`--twins N` runs each setting N times at dt (1 + k 1e-6), k < N, and reports the median and the
range of the worst error and of the cost. Cost is wall seconds of the simulation (settling behind the
gate and the steps, counted as simulated time; not the front's measurement) per simulated second,
on all cores, with numba's kernels loaded before the clock starts (a short untimed run).

The measure itself is `flowsim_core.validation` (the front, the errors); this script runs it over
scenes and settings, prints the table and draws the figure.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from flowsim_core.metrics import martin_moyce
from flowsim_core.scenes import QUALITY_LEVELS, load_scene
from flowsim_core.simulation import Simulation
from flowsim_core.validation import T_MAX, dam_break_errors, dam_break_front


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", action="append", default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--quality", default="balanced", choices=QUALITY_LEVELS, help="the scenes' quality level")
    ap.add_argument("--sweep", action="append", default=[], help="key=v1,v2,... (grid over all)")
    ap.add_argument("--no-plot", action="store_true", help="no docs/dam_break.png nor docs/dam_break.txt")
    ap.add_argument("--json", default=None, help="write the curves and errors here")
    ap.add_argument("--twins", type=int, default=1, help="runs per setting, at dt (1 + k 1e-6)")
    ap.add_argument("--tune-on", default=None, metavar="A",
                    help="the series (1.125 or 2.25) a sweep's setting is chosen on; the other is held out")
    args = ap.parse_args()
    series_names = [series.name for series in martin_moyce()]
    tuned = tuned_series(args.tune_on, series_names) if args.tune_on else None
    role = {name: ("tuned" if name == tuned else "held out") for name in series_names} if tuned else {}
    scenes = args.scene or ["dam-break-2d", "dam-break-3d"]
    grid = [[f"{k}={v}" for v in vals.split(",")] for k, vals in (s.split("=", 1) for s in args.sweep)]
    results, table = {}, []
    for name in scenes:
        scores = []  # (setting, tuned series' worst, held-out worst, held-out mean), medians over twins
        for combo in itertools.product(*grid) if grid else [()]:
            overrides = args.overrides + list(combo)
            label = " ".join([name, *([args.quality] if args.quality != "balanced" else []), *overrides])
            water = load_scene(name, overrides, quality=args.quality).water
            load_kernels(name, overrides, args.quality)
            worst, costs, by_series = [], [], []
            for k in range(args.twins):
                twin = overrides + ([f"water.dt={water.dt * (1 + k * 1e-6)!r}"] if k else [])
                clock = []
                T, Z, L = dam_break_front(name, twin, args.quality, clock)
                wall = clock[0]
                errs = dam_break_errors(T, Z)
                rel = [(zm - z) / z for _, _, z, zm in errs]
                released = T[-1] * np.sqrt(L / (2 * np.linalg.norm(water.gravity)))
                worst.append(max(map(abs, rel)))
                by_series.append(series_scores(errs, rel))
                costs.append(wall / (released + water.settle_time))
                if k == 0:
                    lines = [f"{label}: max |error| {worst[0]:.1%}, mean error {np.mean(rel):+.1%}"]
                    lines += [f"   {series:10s} T={t:5.2f}  experiment Z={z:5.2f}  model Z={zm:5.2f}  error {r:+6.1%}"
                              + (f"  ({role[series]})" if role else "")
                              for (series, t, z, zm), r in zip(errs, rel)]
                    results[label] = {"T": T.tolist(), "Z": Z.tolist(), "errors": errs}
            lines.append(f"   wall {costs[0]:.1f} s per simulated second (settling {water.settle_time} s counted)")
            if args.twins > 1:
                lines.append(f"   {args.twins} twins: max |error| median {np.median(worst):.1%} "
                             f"({min(worst):.1%}-{max(worst):.1%}), cost median {np.median(costs):.1f} s "
                             f"({min(costs):.1f}-{max(costs):.1f}) per simulated second")
                results[label]["twins"] = {"worst": worst, "cost": costs}
            if tuned:
                held = [n for n in series_names if n != tuned]
                score = [np.median([b[tuned][0] for b in by_series]),
                         np.median([max(b[n][0] for n in held) for b in by_series]),
                         np.median([np.mean([b[n][1] for n in held]) for b in by_series])]
                lines.append(f"   tuned on {tuned}: max |error| {score[0]:.1%}; held out {', '.join(held)}: "
                             f"max |error| {score[1]:.1%}, mean error {score[2]:+.1%}"
                             + (" (medians over the twins)" if args.twins > 1 else ""))
                scores.append((" ".join(combo) or "(the scene's own)", *score))
            print("\n".join(lines))
            table += lines
        if tuned and len(scores) > 1:
            lines = [f"{name}: {len(scores)} settings ranked by their worst error on {tuned} (tuned on) alone"]
            lines += [f"   {s:40s} tuned {t:5.1%}   held out max {h:5.1%} mean {m:+5.1%}"
                      for s, t, h, m in sorted(scores, key=lambda r: r[1])]
            best = min(scores, key=lambda r: r[1])
            lines.append(f"   chosen on {tuned}: {best[0]}; held-out score: max |error| {best[2]:.1%}, "
                         f"mean error {best[3]:+.1%}")
            print("\n".join(lines))
            table += lines
    if args.json:
        Path(args.json).write_text(json.dumps(results))
    if not args.no_plot:
        Path("docs/dam_break.txt").write_text("\n".join(table) + "\n")
        plot(results, Path("docs/dam_break.png"), role)


def load_kernels(name: str, overrides: list[str], quality: str) -> None:
    """Load (or compile) numba's kernels for this setting, untimed: a few steps with no settling."""
    sim = Simulation(load_scene(name, overrides + ["water.settle_time=0"], quality=quality))
    for _ in range(3):
        sim.step()


def tuned_series(width: str, names: list[str]) -> str:
    """The series name for a column width given as '1.125' or 'a=1.125in'; a clear error otherwise."""
    for name in names:
        if width in (name, name.removeprefix("a=").removesuffix("in")):
            return name
    raise SystemExit(f"--tune-on {width!r}: no such series; Martin & Moyce's are "
                     + ", ".join(n.removeprefix("a=").removesuffix("in") for n in names))


def series_scores(errs: list[tuple[str, float, float, float]], rel: list[float]) -> dict[str, tuple[float, float]]:
    """{series: (its worst |relative error|, its mean signed relative error)}."""
    out = {}
    for name in dict.fromkeys(series for series, *_ in errs):
        mine = [r for (series, *_), r in zip(errs, rel) if series == name]
        out[name] = (max(map(abs, mine)), float(np.mean(mine)))
    return out


def plot(results: dict, path: Path, role: dict[str, str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for series, marker in zip(martin_moyce(), "os"):
        mark = f" ({role[series.name]})" if role else ""
        ax.plot(series.T, series.Z, marker, mfc="none", color="k", label=f"Martin & Moyce 1952, {series.name}{mark}")
    for label, r in results.items():
        ax.plot(r["T"], r["Z"], "-", label=f"flowsim {label}")
    ax.axvline(T_MAX, color="0.7", lw=0.8, ls="--")
    ax.set(xlabel="T = t sqrt(2g/L)", ylabel="Z = front / L", xlim=(0, 4), ylim=(1, 6))
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    path.parent.mkdir(exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
