"""`flowsim`: the headless command line (scenes, run, bench, export).

Bad input (an unknown scene, an unknown or ill-typed `--set`, a value out of range, a missing or
broken mesh, an `--out` that cannot be written) exits with code 2 and one line on stderr naming the
problem, never a traceback. So does a run whose settings, though each in range, blow the scene up
(a non-finite state, or a particle that crosses the domain in one step): it stops there and writes
nothing.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from flowsim_core import (
    QUALITY_LEVELS,
    SCENE_SPECS,
    MeshError,
    ParamError,
    SettleBlowup,
    brief,
    isolated_ring_speed,
    short,
    split_note,
)

EXIT_BAD_INPUT = 2
MAX_FRAMES = 100_000  # frames a run may save (--steps / --every)
MAX_RECORD_BYTES = 2 << 30  # the frames a run holds until it writes them (the .npz is built from them)


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one (short) line and exit 2, like ours
        self.exit(EXIT_BAD_INPUT, f"flowsim: error: {short(' '.join(message.split()), 300)}\n")


class RunFailed(Exception):
    """A run that cannot go on (its state blew up, its frames outgrew memory); one line."""


def whole(text: str) -> int:
    """argparse type: a whole number, refused in one short line (int() of a 10,000-digit string
    raises, and argparse would echo the whole string)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {brief(text)}") from None


def real(text: str) -> float:
    """argparse type: a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {brief(text)}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {brief(text)}")
    return value


def headless_quality(text: str) -> str:
    """argparse type of `flowsim run --quality`: the viewer's `auto` level is refused by name, in
    one line (it follows the machine's speed, so the same command would not give the same file)."""
    if text == "auto":
        raise argparse.ArgumentTypeError("auto follows the machine's speed, and a headless run must be reproducible: "
                                         f"choose {', '.join(QUALITY_LEVELS)}")
    return text


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="flowsim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("scenes", help="list the scenes, one line each")

    run = sub.add_parser("run", help="run a scene headless and write an .npz")
    run.add_argument("scene", help="a scene name (see `flowsim scenes`) or a path to a .toml")
    run.add_argument("--steps", type=whole, default=None,
                     help="steps to run (default: the scene's simulated time, at this level's dt)")
    run.add_argument("--seed", type=whole, default=None, help="random seed (default: the scene's)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene parameter, e.g. water.alpha=0.05 (repeatable)")
    run.add_argument("--quality", default="balanced", type=headless_quality, choices=QUALITY_LEVELS,
                     help="move the scene along its speed-against-accuracy front (count, dt, method)")
    run.add_argument("--every", type=whole, default=None, help="save a frame every K steps")
    run.add_argument("--out", required=True, help="output .npz path")
    run.add_argument("--quiet", action="store_true", help="no progress bar")

    bench = sub.add_parser("bench", help="benchmarks: ms per step, particle-steps per second, real-time factors")
    bench.add_argument("model", choices=["water", "pbf", "smoke", "fire", "viewer", "scenes"],
                       help="a model's kernel workload (pbf: an iteration against a paper step), the viewer's stream, "
                            "or every shipped scene's real-time factor")
    bench.add_argument("--json", action="store_true", help="print JSON instead of a table")
    bench.add_argument("--dimension", type=whole, choices=[2, 3], default=None,
                       help="water, pbf: 2 or 3 (default 3); smoke: 2 or 3 (default 2; 3: vortex rings)")
    bench.add_argument("--sizes", default="10000,50000,100000,400000", help="water: particle counts")
    bench.add_argument("--repeats", type=whole, default=5, help="timed runs per size (median reported)")
    bench.add_argument("--steps", type=whole, default=10, help="steps per timed run")
    bench.add_argument("--scene", dest="scenes", action="append", default=None,
                       help="scenes: only this scene (repeatable; default: all shipped scenes)")
    bench.add_argument("--sim-seconds", type=real, default=0.5, help="scenes: simulated seconds timed per scene")
    bench.add_argument("--quality", default="balanced", choices=QUALITY_LEVELS, help="scenes: the quality level to run")

    stability = sub.add_parser("stability", help="maps of where each method fails, with the derived bounds over them")
    stability.add_argument("--out", help="output folder: stability.csv, <map>.png, summary.txt")
    stability.add_argument("--replot", metavar="CSV",
                           help="draw the maps of a stability.csv again, beside it, without running them")
    stability.add_argument("--quick", action="store_true", help="coarse maps (about 5 minutes on 2 cores)")
    stability.add_argument("--map", dest="maps", action="append", default=None, help="only this map (repeatable)")
    stability.add_argument("--workers", type=whole, default=None,
                           help="local worker processes, one numba thread each (default: the cores; 0: in this process)")
    stability.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                           help="run the points on this Dask cluster instead of a local pool")
    stability.add_argument("--quiet", action="store_true", help="no line per run")

    chart = sub.add_parser("chart", help="speed against accuracy: error against cost per measure, for every method and scene")
    chart.add_argument("--out", required=True, help="output folder: chart.csv, chart.png, targets.csv, ladder.csv, cache/")
    chart.add_argument("--quick", action="store_true", help="a few points per scene (under 10 minutes on 2 cores)")
    chart.add_argument("--scene", dest="scenes", action="append", default=None,
                       help="only this scene (repeatable; default: every shipped scene, or the quick chart's)")
    chart.add_argument("--workers", type=whole, default=2,
                       help="local worker processes, one numba thread each (default: 2; 0: in this process)")
    chart.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="run the points on this Dask cluster instead of a local pool")
    chart.add_argument("--replot", action="store_true",
                       help="run nothing: redraw chart.png, targets.csv and ladder.csv from DIR/chart.csv as it stands")

    export = sub.add_parser("export", help="a run's .npz as files ParaView, Blender or a spreadsheet opens")
    export.add_argument("run", metavar="RUN.npz", help="the .npz a `flowsim run` wrote")
    export.add_argument("--format", required=True, help="vtu (ParaView: point clouds, density images, .pvd time "
                        "series), ply (Blender: point clouds) or csv (the measures, one row per frame)")
    export.add_argument("--out", required=True, help="output folder (made if missing)")
    export.add_argument("--force", action="store_true", help="replace output files that exist")

    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or argparse's own one-line error (exit 2)
        return int(exc.code or 0)
    try:
        check_flags(args)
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
        if args.command == "export":
            return cmd_export(args)
    except (ParamError, MeshError, RunFailed, SettleBlowup) as exc:
        print(f"flowsim: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # a file that cannot be written after all (a full disk, /proc, a race)
        where = f" {short(str(exc.filename))}" if exc.filename else ""
        print(f"flowsim: error: cannot write{where} ({exc.strerror or type(exc).__name__})", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        print("flowsim: error: out of memory (try fewer particles, a coarser spacing or fewer frames)", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("flowsim: interrupted", file=sys.stderr)
        return 130
    return 0


def check_flags(args) -> None:
    """The numeric flags of every subcommand, in range before anything runs (ParamError)."""
    def within(flag: str, value, lo: int, hi: int) -> None:
        if value is not None and not lo <= value <= hi:
            raise ParamError(f"{flag}: must be in [{lo}, {hi}], got {brief(value)}")

    if args.command == "bench":
        within("--repeats", args.repeats, 1, 1000)
        within("--steps", args.steps, 1, 100_000)
        sizes = [s.strip() for s in args.sizes.split(",")]
        if not (len(sizes) <= 32 and all(s.isascii() and s.isdigit() and len(s) <= 7 and 1 <= int(s) <= 5_000_000
                                         for s in sizes)):
            raise ParamError(f"--sizes: expected up to 32 particle counts in [1, 5000000], comma separated, "
                             f"got {brief(args.sizes)}")
    if args.command in ("stability", "chart"):
        within("--workers", args.workers, 0, 4 * (os.cpu_count() or 1))
        if args.command == "stability" and args.replot:
            check_out_folder("--replot", str(Path(args.replot).parent))  # the pictures go beside the CSV
        elif args.out is None:  # chart's argparse requires it; stability's only without --replot
            raise ParamError("stability: --out DIR is needed (or --replot CSV)")
        else:
            check_out_folder("--out", args.out)


def check_out_folder(flag: str, out: str) -> None:
    """`out` names a folder that is there or can be made (its nearest existing parent is a folder
    we may write in); ParamError otherwise."""
    where = short(out)
    try:
        path = Path(out).absolute()
        if path.exists() and not path.is_dir():
            raise ParamError(f"{flag}: {where} exists and is not a folder")
        base = path
        while not base.exists():
            base = base.parent
        if not base.is_dir():
            raise ParamError(f"{flag}: {short(str(base))} is not a folder, so {where} cannot be made in it")
        if not os.access(base, os.W_OK | os.X_OK):
            raise ParamError(f"{flag}: cannot write in the folder {short(str(base))} (permission denied)")
    except ParamError:
        raise
    except (OSError, ValueError) as exc:  # a name too long, a NUL byte
        raise ParamError(f"{flag}: {where} cannot be a folder name ({' '.join(str(exc).split())[:100]})") from None


def check_out(flag: str, out: str) -> Path:
    """`out` names a file that can be written: its folder exists and is writable, and it is not a
    folder, a device or a pipe itself, nor an existing file other than an .npz (replaced whole),
    and nothing is at its .part. ParamError otherwise, before anything runs."""
    path = Path(out)
    where = short(out)
    try:
        if "\x00" in out:
            raise ParamError(f"{flag}: {where} cannot be a file name (it holds a NUL byte)")
        if path.is_dir():
            raise ParamError(f"{flag}: {where} is a folder; name the .npz file to write")
        part = path.with_name(path.name + ".part")  # write_npz writes the .part (created anew), then renames
        if path.exists() and not path.is_file():
            raise ParamError(f"{flag}: {where} exists and is not a regular file")
        if path.is_file() and path.suffix.lower() != ".npz":
            raise ParamError(f"{flag}: {where} exists and is not an .npz; flowsim run replaces only an .npz")
        if os.path.lexists(part):  # a link there would be written through, a hard link's file overwritten
            kind = "is a link" if part.is_symlink() else "exists"
            raise ParamError(f"{flag}: {short(str(part))} {kind} (left by a run that was killed?); remove it first")
        folder = path.parent
        if not folder.is_dir():
            raise ParamError(f"{flag}: the folder {short(str(folder))} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise ParamError(f"{flag}: cannot write in the folder {short(str(folder))} (permission denied)")
    except ParamError:
        raise
    except (OSError, ValueError) as exc:  # a name too long, a NUL byte
        raise ParamError(f"{flag}: {where} cannot be a file name ({' '.join(str(exc).split())[:100]})") from None
    return path


def cmd_scenes() -> int:
    from flowsim_core import list_scenes

    for scene in list_scenes():
        print(f"{scene.name:20s} {scene.dimension}D  {'+'.join(scene.models):12s} {scene.title}")
    return 0


def cmd_run(args) -> int:
    from flowsim_core import Simulation, load_scene, lost_paths

    from .runfile import FrameRecorder, write_npz

    for flag, value, spec in (("--steps", args.steps, "steps"), ("--every", args.every, "save_every")):
        if value is not None and value < 1:
            raise ParamError(f"{flag}: must be at least 1, got {brief(value)}")
        if value is not None and value > SCENE_SPECS[spec].hi:
            raise ParamError(f"{flag}: must be at most {SCENE_SPECS[spec].hi}, got {brief(value)}")
    if args.seed is not None and not 0 <= args.seed <= SCENE_SPECS["seed"].hi:
        raise ParamError(f"--seed: must be in [0, 2**63 - 1], got {brief(args.seed)}")
    out = check_out("--out", args.out)
    scene = load_scene(args.scene, args.overrides, quality=args.quality)
    scene_steps, scene_every = steps_for_scene_time(load_scene(args.scene), scene)
    steps = args.steps or scene_steps
    every = args.every or scene_every
    if steps // every + 2 > MAX_FRAMES:
        raise ParamError(f"--every: {steps} steps saved every {every} make {steps // every + 2} frames, "
                         f"over {MAX_FRAMES}; save fewer (a larger --every)")
    sim = Simulation(scene, seed=args.seed)
    rings_at_start = {name: rings.copy() for name, rings in sim.ring_states().items()}  # as they start
    recorder = FrameRecorder()
    recorder.add(sim)
    progress = RunProgress(steps, enabled=not args.quiet)
    try:
        for k in range(1, steps + 1):
            lost = lost_paths(sim)
            sim.step()
            check_run(sim, recorder, lost)
            if k % every == 0 or k == steps:
                recorder.add(sim)
            progress.update(k, sim)
    finally:
        progress.close()
    wall = time.perf_counter() - progress.start
    try:
        write_npz(out, recorder.arrays(sim))
    except OSError as exc:
        # the file the system names (the .part written first, or the run's own) kept whole at its end
        what = exc.strerror or type(exc).__name__
        where = f": {short(str(exc.filename))}" if exc.filename else ""
        raise ParamError(f"--out: cannot write {short(args.out)} ({what}{where})") from None
    print(f"wrote {args.out}: {len(recorder.t)} frames, {steps} steps, t = {sim.time:.4g} s "
          f"in {wall:.3g} s wall ({sim.time / max(wall, 1e-9):.3g}x real time)", file=sys.stderr)
    rings_at_end = sim.ring_states()
    for name, start in rings_at_start.items():
        note = split_note(name, rings_at_end[name])
        if note is not None:
            print(f"flowsim: note: {note}", file=sys.stderr)
        check = isolated_ring_speed(start, rings_at_end[name], sim.time)
        if check is not None:
            measured, formula = check
            print(f"{name}: the ring travelled at {measured:.4g} m/s; a thin ring's speed "
                  f"Γ/(4πR)·(ln(8R/δ) − 1) is {formula:.4g} m/s ({100 * (measured / formula - 1):+.2f} %)",
                  file=sys.stderr)
    return 0


def steps_for_scene_time(written, scene) -> tuple[int, int]:
    """(steps, save_every) that run `scene` (the file with a quality level's or --set's overrides)
    for the simulated time of the scene as `written`, steps x dt, saving as many frames: a level
    that halves dt runs twice the steps. Where the overrides set scene.steps or scene.save_every
    themselves, those are kept."""
    dt_written, dt = written.time_step, scene.time_step
    steps = scene.steps if scene.steps != written.steps else max(1, round(written.steps * dt_written / dt))
    every = scene.save_every if scene.save_every != written.save_every else max(1, round(written.save_every * dt_written / dt))
    return steps, every


def cmd_export(args) -> int:
    from .export import FORMATS, export_run

    if args.format not in FORMATS:  # named before the run is read: the cheaper mistake first
        raise ParamError(f"--format: unknown format {brief(args.format)} (known: {', '.join(FORMATS)})")
    check_out_folder("--out", args.out)
    written = export_run(args.run, args.format, args.out, force=args.force)
    print(f"wrote {len(written)} file{'' if len(written) == 1 else 's'} to {short(args.out)}", file=sys.stderr)
    return 0


def check_run(sim, recorder, lost_before: int) -> None:
    """RunFailed when the run cannot go on: a non-finite state or a particle faster than the scene's
    speed limit, its domain's extent per step (a blow-up: settings that are each in range but too
    violent together), or frames past MAX_RECORD_BYTES. The viewer's guard rolls such a step back
    (at a far lower speed); a headless run stops."""
    from flowsim_core import check_state, speed_limit

    problem = check_state(sim, speed_limit(sim.scene.domain, sim.dt), lost_before)
    if problem is not None:
        reason, detail = problem
        what = "produced non-finite values" if reason == "non-finite" else "ran away"
        raise RunFailed(f"step {sim.step_count} {what} ({detail}): the settings are too violent for the scene; "
                        "nothing was written")
    if recorder.nbytes > MAX_RECORD_BYTES:
        raise RunFailed(f"the frames saved so far hold {recorder.nbytes / 2**30:.1f} GiB, over "
                        f"{MAX_RECORD_BYTES / 2**30:.0f} GiB; save fewer (a larger --every or fewer --steps)")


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
