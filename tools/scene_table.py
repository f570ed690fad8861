"""docs/benchmarks.md's per-scene table: each shipped scene at each quality level, its method, particle count and
dt, and its real-time factor in the viewer (one websocket client, the live panel's real-time factor,
streaming included) against the same scene, level and particle count headless
(`python -m flowsim_app.bench.viewer --against-headless`), and the auto level's choice.

    python tools/scene_table.py --out docs/scenes.json     # about 25 minutes on 2 free cores
    python tools/scene_table.py --level auto --out docs/scenes/auto.json   # the auto rows alone
    python tools/scene_table.py --markdown docs/scenes.json

Run it on a quiet machine: every figure is a wall-clock one. Each viewer figure is the median of the
live panel's once-a-second readings over the bench's window; its headless twin runs the same
simulated stretch (so a filling scene holds the water the viewer had), right after it.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from flowsim_app.bench.viewer import bench_against_headless, bench_stream
from flowsim_core.scenes import load_scene, scene_names

LEVELS = ("draft", "balanced")


def measure(names: list[str], seconds: float, levels=(*LEVELS, "auto")) -> list[dict]:
    rows = []
    for name in names:
        for level in (lv for lv in LEVELS if lv in levels):
            scene = load_scene(name, quality=level)
            method = scene.water.method if scene.water is not None else "+".join(scene.models)
            both = bench_against_headless(name, seconds=seconds, repeats=1, quality=level)
            row = {"scene": name, "quality": level, "method": method, "dimension": scene.dimension,
                   "dt": scene.water.dt if scene.water is not None else scene.dt,
                   "particles_viewer": both["particles"] or both["headless_particles"],
                   "rtf_headless": both["headless_real_time_factor"], "rtf_viewer": both["real_time_factor_median"],
                   "ratio": both["ratio"], "viewer_frames_per_s": both["frames_per_s_min"]}
            print(json.dumps(row), flush=True)
            rows.append(row)
        if "auto" not in levels:
            continue
        auto = bench_stream(name, seconds=seconds, quality="auto")
        row = {"scene": name, "quality": "auto", "method": auto["auto"] or "", "particles_viewer": auto["particles"],
               "rtf_viewer": auto["real_time_factor_median"], "viewer_frames_per_s": auto["frames_per_s_median"]}
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| scene | quality | method | dt (s) | particles (viewer) | RTF headless | RTF viewer | viewer / headless |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["quality"] == "auto":  # its method cell is the level's own word on the rung it holds
            lines.append(f"| {r['scene']} | auto | {r['method'].removeprefix('auto: ')} | | {r['particles_viewer']:,} | | "
                         f"{r['rtf_viewer']:.2f}× | |")
            continue
        # docs/scenes/run*.json rows (headless timed 0.5 s from the start, not at the viewer's count) have none
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        lines.append(f"| {r['scene']} | {r['quality']} | {r['method']} | {r['dt']:.3g} | {r['particles_viewer']:,} | "
                     f"{r['rtf_headless']:.2f}× | {r['rtf_viewer']:.2f}× | {ratio} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", help="measure, and write the rows here (JSON)")
    ap.add_argument("--markdown", help="print the table of rows written earlier")
    ap.add_argument("--scene", action="append", default=None)
    ap.add_argument("--seconds", type=float, default=10.0, help="the viewer bench's window per row")
    ap.add_argument("--level", dest="levels", action="append", choices=(*LEVELS, "auto"), default=None,
                    help="only this level's rows (repeatable; default: draft, balanced and auto)")
    args = ap.parse_args()
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text())["rows"]))
        return
    start = time.perf_counter()
    rows = measure(args.scene or scene_names(), args.seconds, tuple(args.levels or (*LEVELS, "auto")))
    doc = {"machine": f"{platform.machine()}, {platform.node()}", "date": time.strftime("%Y-%m-%d %H:%M"),
           "wall_s": round(time.perf_counter() - start), "rows": rows}
    if args.out:
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(markdown(rows))


if __name__ == "__main__":
    main()
