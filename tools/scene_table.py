"""README's per-scene table: each shipped scene at each quality level, its method, particle count and
dt, and its real-time factor headless (`flowsim bench scenes`) and in the viewer (the viewer bench:
one websocket client, the live panel's real-time factor, streaming included).

    python tools/scene_table.py --out docs/scenes.json     # about 12 minutes on 2 free cores
    python tools/scene_table.py --markdown docs/scenes.json

Run it on a quiet machine: every figure is a wall-clock one. Each headless figure is the median of
`flowsim bench scenes`' five stretches; each viewer figure the median of the live panel's
once-a-second readings over the bench's window.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from flowsim_app.bench.scenes import bench_scene
from flowsim_app.bench.viewer import FULL_STREAM, bench_stream
from flowsim_core.scenes import load_scene, scene_names

LEVELS = ("balanced", "draft")
# stream-3d fills as it runs: its viewer figures are also taken with the channel full from the start
FULL = {"stream-3d": FULL_STREAM}


def measure(names: list[str], seconds: float) -> list[dict]:
    rows = []
    for name in names:
        for level in LEVELS:
            scene = load_scene(name, quality=level)
            method = scene.water.method if scene.water is not None else "+".join(scene.models)
            head = bench_scene(name, sim_seconds=0.5, quality=level)
            variants = [("", ())] + ([("full", FULL[name])] if name in FULL else [])
            for label, overrides in variants:
                view = bench_stream(name, seconds=seconds, quality=level, overrides=overrides)
                row = {"scene": name + (f" ({label})" if label else ""), "quality": level, "method": method,
                       "dimension": scene.dimension, "dt": head["dt"],
                       "particles_headless": head["particles"], "rtf_headless": head["real_time_factor"],
                       # the live panel names water's count only: smoke and fire rows take headless's
                       "particles_viewer": view["particles"] or head["particles"],
                       "rtf_viewer": view["real_time_factor_median"],
                       "viewer_frames_per_s": view["frames_per_s_median"]}
                print(json.dumps(row), flush=True)
                rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| scene | quality | method | dt (s) | particles (viewer) | RTF headless | RTF viewer |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['quality']} | {r['method']} | {r['dt']:.3g} | {r['particles_viewer']:,} | "
                     f"{r['rtf_headless']:.2f}× | {r['rtf_viewer']:.2f}× |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", help="measure, and write the rows here (JSON)")
    ap.add_argument("--markdown", help="print the table of rows written earlier")
    ap.add_argument("--scene", action="append", default=None)
    ap.add_argument("--seconds", type=float, default=10.0, help="the viewer bench's window per row")
    args = ap.parse_args()
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text())["rows"]))
        return
    start = time.perf_counter()
    rows = measure(args.scene or scene_names(), args.seconds)
    doc = {"machine": f"{platform.machine()}, {platform.node()}", "date": time.strftime("%Y-%m-%d %H:%M"),
           "wall_s": round(time.perf_counter() - start), "rows": rows}
    if args.out:
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(markdown(rows))


if __name__ == "__main__":
    main()
