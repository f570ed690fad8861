"""`flowsim`: the headless command line (scenes, run, bench).

Bad input (an unknown scene, an unknown or ill-typed `--set`, a value out of range, a missing or
broken mesh) exits with code 2 and one line on stderr naming the problem, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time

from flowsim_core.obstacles import MeshError
from flowsim_core.params import ParamError
from flowsim_core.scenes import QUALITY_LEVELS

EXIT_BAD_INPUT = 2


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line and exit 2, like ours
        self.exit(EXIT_BAD_INPUT, f"flowsim: error: {message}\n")


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="flowsim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("scenes", help="list the scenes, one line each")

    run = sub.add_parser("run", help="run a scene headless and write an .npz")
    run.add_argument("scene", help="a scene name (see `flowsim scenes`) or a path to a .toml")
    run.add_argument("--steps", type=int, default=None, help="steps to run (default: the scene's)")
    run.add_argument("--seed", type=int, default=None, help="random seed (default: the scene's)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene parameter, e.g. water.alpha=0.05 (repeatable)")
    run.add_argument("--quality", default="balanced", choices=QUALITY_LEVELS,
                     help="move the scene along its speed-against-accuracy front (count, dt, method)")
    run.add_argument("--every", type=int, default=None, help="save a frame every K steps")
    run.add_argument("--out", required=True, help="output .npz path")
    run.add_argument("--quiet", action="store_true", help="no progress bar")

    bench = sub.add_parser("bench", help="benchmarks: ms per step, particle-steps per second, real-time factors")
    bench.add_argument("model", choices=["water", "smoke", "fire", "viewer", "scenes"],
                       help="a model's kernel workload, the viewer's stream, or every shipped scene's real-time factor")
    bench.add_argument("--json", action="store_true", help="print JSON instead of a table")
    bench.add_argument("--dimension", type=int, choices=[2, 3], default=3, help="water: 2 or 3")
    bench.add_argument("--sizes", default="10000,50000,100000,400000", help="water: particle counts")
    bench.add_argument("--repeats", type=int, default=5, help="timed runs per size (median reported)")
    bench.add_argument("--steps", type=int, default=10, help="steps per timed run")
    bench.add_argument("--scene", dest="scenes", action="append", default=None,
                       help="scenes: only this scene (repeatable; default: all shipped scenes)")
    bench.add_argument("--sim-seconds", type=float, default=0.5, help="scenes: simulated seconds timed per scene")
    bench.add_argument("--quality", default="balanced", choices=QUALITY_LEVELS, help="scenes: the quality level to run")

    stability = sub.add_parser("stability", help="maps of where each method fails, with the derived bounds over them")
    stability.add_argument("--out", required=True, help="output folder: stability.csv, <map>.png, summary.txt")
    stability.add_argument("--quick", action="store_true", help="coarse maps (about 5 minutes on 2 cores)")
    stability.add_argument("--map", dest="maps", action="append", default=None, help="only this map (repeatable)")
    stability.add_argument("--workers", type=int, default=None, help="local worker processes (default: the cores)")
    stability.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                           help="run the points on this Dask cluster instead of a local pool")
    stability.add_argument("--quiet", action="store_true", help="no line per run")

    chart = sub.add_parser("chart", help="speed against accuracy: error against cost per measure, for every method and scene")
    chart.add_argument("--out", required=True, help="output folder: chart.csv, chart.png, cache/")
    chart.add_argument("--quick", action="store_true", help="a few points per scene (under 10 minutes on 2 cores)")
    chart.add_argument("--scene", dest="scenes", action="append", default=None,
                       help="only this scene (repeatable; default: every shipped scene, or the quick chart's)")
    chart.add_argument("--workers", type=int, default=2,
                       help="local worker processes, one numba thread each (default: 2; 0: in this process)")
    chart.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="run the points on this Dask cluster instead of a local pool")

    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or argparse's own one-line error (exit 2)
        return int(exc.code or 0)
    try:
        if args.command == "scenes":
            return cmd_scenes()
        if args.command == "run":
            return cmd_run(args)
        if args.command == "bench":
            from .bench import cmd_bench

            return cmd_bench(args)
        if args.command == "stability":
            from .stability import cmd_stability

            return cmd_stability(args)
        if args.command == "chart":
            from .chart import cmd_chart

            return cmd_chart(args)
    except (ParamError, MeshError) as exc:
        print(f"flowsim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("flowsim: interrupted", file=sys.stderr)
        return 130
    return 0


def cmd_scenes() -> int:
    from flowsim_core.scenes import list_scenes

    for scene in list_scenes():
        print(f"{scene.name:20s} {scene.dimension}D  {'+'.join(scene.models):12s} {scene.title}")
    return 0


def cmd_run(args) -> int:
    from flowsim_core.scenes import load_scene
    from flowsim_core.simulation import Simulation

    from .runfile import FrameRecorder, write_npz

    for flag, value in (("--steps", args.steps), ("--every", args.every)):
        if value is not None and value < 1:
            raise ParamError(f"{flag}: must be at least 1, got {value}")
    if args.seed is not None and args.seed < 0:
        raise ParamError(f"--seed: must be >= 0, got {args.seed}")
    scene = load_scene(args.scene, args.overrides, quality=args.quality)
    steps = args.steps or scene.steps
    every = args.every or scene.save_every
    sim = Simulation(scene, seed=args.seed)
    recorder = FrameRecorder()
    recorder.add(sim)
    progress = RunProgress(steps, enabled=not args.quiet)
    for k in range(1, steps + 1):
        sim.step()
        if k % every == 0 or k == steps:
            recorder.add(sim)
        progress.update(k, sim)
    progress.close()
    wall = time.perf_counter() - progress.start
    write_npz(args.out, recorder.arrays(sim))
    print(f"wrote {args.out}: {len(recorder.t)} frames, {steps} steps, t = {sim.time:.4g} s "
          f"in {wall:.3g} s wall ({sim.time / max(wall, 1e-9):.3g}x real time)", file=sys.stderr)
    return 0


class RunProgress:
    """rich's progress bar on stderr, with steps/s, the particle count and the real-time factor
    (simulated seconds per wall second: the speed a user feels)."""

    def __init__(self, total: int, enabled: bool = True):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.enabled = enabled
        self.start = time.perf_counter()
        self.bar = Progress(
            BarColumn(), MofNCompleteColumn(), TextColumn("steps"), TimeRemainingColumn(),
            TextColumn("{task.fields[rate]:7.1f} steps/s  {task.fields[realtime]}  {task.fields[count]} particles"),
            console=Console(stderr=True), disable=not enabled,
        )
        self.task = self.bar.add_task("run", total=total, rate=0.0, realtime="", count=0)
        self.bar.start()

    def update(self, k: int, sim) -> None:
        if not self.enabled:
            return
        wall = max(time.perf_counter() - self.start, 1e-9)
        count = sum(len(m.positions) for m in (sim.water, sim.smoke, sim.fire) if m is not None)
        self.bar.update(self.task, completed=k, rate=k / wall, realtime=f"{sim.time / wall:.3g}x real time", count=count)

    def close(self) -> None:
        self.bar.stop()


if __name__ == "__main__":
    sys.exit(main())
