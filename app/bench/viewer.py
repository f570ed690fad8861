"""Viewer benchmark at the protocol level: websocket clients speaking viser's protocol count the
frames they receive, against a viewer running in its own process (as `flowsim-viewer` does).

viser's wire format (viser/infra/_infra.py, `_message_producer`): each websocket message is a
window of messages: [8 bytes: msgpack length][8 bytes: zstd length][zstd(msgpack)][binary
buffers]. The msgpack holds {"messages": [...]} with each message's "type" and fields; arrays are
placeholders pointing into the binary buffers, which we do not need to read. A frame is a window
that updates a node under /flow/ (the particles, trails, smoke, eddies, fire). The viewer's live
panel (an HTML GUI element) gives the step count, the particle count and the real-time factor
(simulated seconds per wall second over the viewer's last second, streaming included: MODEL.md §4).

`bench_stream(scene, seconds, clients)` is the function for `flowsim bench viewer`.
"""

from __future__ import annotations

import asyncio
import os
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import msgspec
import viser
import websockets
import zstandard

from flowsim_core import QUALITY_LEVELS

FLOW_PREFIX = "/flow/"
# stream-3d started full: the initial block spans the whole channel (2.0 x 0.15 x 0.6 m at h =
# 1.5 cm: 133 x 10 x 40 = 53,200 lattice points, about 50k outside the rocks)
FULL_STREAM = ("water.block.0.upper=[2.0, 0.15, 0.3]", "water.budget=60000")
_STEP = re.compile(r"· step (\d+) · t = ([\d.]+) s")
_COUNTS = re.compile(r"\b(?:water ([\d,]+) particles|smoke ([\d,]+)|fire ([\d,]+))")  # the live panel's counts
_RTF = re.compile(r"([\d.]+)× real time")
_URL = re.compile(r"at (http://\S+)")
_AUTO = re.compile(r"(auto: [^<\n]*)")
# viser counts a websocket as a browser (its panels, the surface's byte cap) from its first camera
# message, which a browser sends as it opens the page: one msgpack map, the fields and the type
CAMERA = msgspec.msgpack.encode({
    "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 1.0], "fov": 1.0,
    "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 1.0, 0.0],
})


def decode_window(payload: bytes, dctx: zstandard.ZstdDecompressor | None = None) -> list[dict]:
    """The messages of one websocket message from a viser server."""
    inner_len = int.from_bytes(payload[0:8], "little")
    comp_len = int.from_bytes(payload[8:16], "little")
    dctx = dctx or zstandard.ZstdDecompressor()
    inner = dctx.decompress(payload[16:16 + comp_len], max_output_size=inner_len)
    return msgspec.msgpack.decode(inner)["messages"]


def panel_particles(text: str) -> int | None:
    """The live panel's water, smoke and fire particles together (None: it names none)."""
    found = _COUNTS.findall(text)
    return sum(int(n.replace(",", "")) for m in found for n in m if n) if found else None


def is_frame(messages: list[dict]) -> bool:
    for m in messages:
        name = m.get("name")
        if isinstance(name, str) and name.startswith(FLOW_PREFIX):
            return True
    return False


@dataclass
class ClientCount:
    frames: list[float] = field(default_factory=list)  # arrival times of frames
    bytes: int = 0
    steps: list[tuple[float, int]] = field(default_factory=list)  # (time, step) from the panel
    sim_times: list[tuple[float, float]] = field(default_factory=list)  # (time, simulated time) from the panel
    rtf: list[tuple[float, float]] = field(default_factory=list)  # (time, real-time factor) from the panel
    particles: int = 0
    particle_counts: list[tuple[float, int]] = field(default_factory=list)  # (time, particles) from the panel
    auto: str | None = None  # the auto quality level's latest word on what it chose (the live panel)
    error: str | None = None


async def _client(url: str, until: float, count: ClientCount, started: asyncio.Event | None = None) -> None:
    ws_url = url.replace("http://", "ws://").rstrip("/")
    protocol = f"viser-v{viser.__version__}"
    dctx = zstandard.ZstdDecompressor()
    try:
        async with websockets.connect(ws_url, subprotocols=[protocol], max_size=None,
                                      open_timeout=30, ping_interval=None) as ws:
            await ws.send(CAMERA)
            while True:
                timeout = until - time.perf_counter()
                if timeout <= 0:
                    return
                try:
                    payload = await asyncio.wait_for(ws.recv(), timeout)
                except TimeoutError:
                    return
                now = time.perf_counter()
                count.bytes += len(payload)
                messages = decode_window(payload, dctx)
                if is_frame(messages):
                    count.frames.append(now)
                    if started is not None:
                        started.set()
                for m in messages:
                    if m.get("type") == "GuiUpdateMessage":
                        updates = m.get("updates") or {}
                        content = updates.get("_markdown", updates.get("content"))
                        if isinstance(content, str):
                            s = _STEP.search(content)
                            if s:
                                count.steps.append((now, int(s.group(1))))
                                count.sim_times.append((now, float(s.group(2))))
                            particles = panel_particles(content)
                            if particles is not None:
                                count.particles = particles
                                count.particle_counts.append((now, particles))
                            a = _AUTO.search(content)
                            if a:
                                count.auto = a.group(1)
                            r = _RTF.search(content)
                            if r:
                                count.rtf.append((now, float(r.group(1))))
    except Exception as exc:  # a refused or dropped connection is a result, not a crash
        count.error = f"{type(exc).__name__}: {exc}"


def count_frames(url: str, seconds: float, clients: int = 1, warmup: float = 1.0) -> list[ClientCount]:
    """Connect `clients` websocket clients to a running viewer for `seconds` (after `warmup`)."""
    counts = [ClientCount() for _ in range(clients)]

    async def run():
        until = time.perf_counter() + warmup + seconds
        await asyncio.gather(*(_client(url, until, c) for c in counts))

    asyncio.run(run())
    return counts


def _rate(times: list[float], start: float, end: float) -> float:
    n = sum(1 for t in times if start <= t <= end)
    return n / (end - start) if end > start else 0.0


def _steps_rate(steps: list[tuple[float, float]], start: float, end: float) -> float:
    """How fast the second of (wall time, count) pairs grew between the first and the last pair
    within [start, end]: steps per second, or simulated seconds per second."""
    inside = [(t, s) for t, s in steps if start <= t <= end]
    if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
        return 0.0
    return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


class ViewerProcess:
    """`flowsim-viewer` in a subprocess on a free port; `url`, `launch_s` (to the first frame).
    `scene` None: the viewer's default, as `flowsim-viewer` alone opens it."""

    def __init__(self, scene: str | None, extra: tuple[str, ...] = ()):
        self.scene = scene
        self.extra = extra
        self.proc: subprocess.Popen | None = None
        self.url: str | None = None
        self.launch_s: float | None = None
        self.output: list[str] = []

    def __enter__(self) -> ViewerProcess:
        t0 = time.perf_counter()
        scene = ("--scene", self.scene) if self.scene else ()  # none: the viewer's default scene
        cmd = [sys.executable, "-m", "flowsim_app.viewer", *scene, "--port", "0", *self.extra]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        found = threading.Event()

        def read():
            for line in self.proc.stdout:
                self.output.append(line.rstrip())
                m = _URL.search(line)
                if m and self.url is None:
                    self.url = m.group(1)
                    found.set()

        threading.Thread(target=read, daemon=True).start()
        if not found.wait(120):
            self.__exit__(None, None, None)
            raise RuntimeError("the viewer did not start:\n" + "\n".join(self.output[-20:]))
        # time to the first frame, as a browser opening the URL at once would see it
        count = ClientCount()

        async def first():
            started = asyncio.Event()
            task = asyncio.create_task(_client(self.url, time.perf_counter() + 120, count, started))
            waiter = asyncio.create_task(started.wait())
            await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
            task.cancel()
            waiter.cancel()

        asyncio.run(first())
        if not count.frames:
            self.__exit__(None, None, None)
            raise RuntimeError(f"no frame from the viewer ({count.error}):\n" + "\n".join(self.output[-20:]))
        self.launch_s = count.frames[0] - t0
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # Ctrl-C: the viewer stops cleanly
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _viewer_args(overrides: tuple[str, ...], quality: str | None, water_display: str | None = None) -> tuple[str, ...]:
    return (tuple(a for o in overrides for a in ("--set", o)) + (("--quality", quality) if quality else ())
            + (("--water-display", water_display) if water_display else ()))


def bench_stream(scene: str = "stream-3d", seconds: float = 10.0, clients: int = 1, warmup: float = 2.0,
                 overrides: tuple[str, ...] = (), quality: str | None = None, water_display: str | None = None) -> dict:
    """Frames per second received by each of `clients` websocket clients over `seconds`, with
    the simulation's steps per second, its real-time factor (the median of the live panel's over
    the same seconds) and the time from launch to the first frame. `overrides` (`key=value`)
    change the scene, e.g. to start stream-3d with 50k particles (FULL_STREAM); `quality` is the
    viewer's level (draft, balanced, accurate: the scene's [quality] table)."""
    with ViewerProcess(scene, _viewer_args(overrides, quality, water_display)) as viewer:
        counts = count_frames(viewer.url, seconds, clients, warmup)
        end = max((c.frames[-1] for c in counts if c.frames), default=time.perf_counter())
        start = end - seconds
        rates = [_rate(c.frames, start, end) for c in counts]
        steps = _steps_rate(counts[0].steps, start, end)
        rtf = [r for t, r in counts[0].rtf if start <= t <= end]
        errors = [c.error for c in counts if c.error]
        shown = [t for now, t in counts[0].sim_times if start <= now <= end]
        held = [n for now, n in counts[0].particle_counts if start <= now <= end]
        return {
            "scene": scene,
            "quality": quality or "auto",  # the viewer's default
            "clients": clients,
            "seconds": seconds,
            "frames_per_s_median": statistics.median(rates) if rates else 0.0,
            "frames_per_s_min": min(rates) if rates else 0.0,
            "frames_per_s": rates,
            "steps_per_s": steps,
            "real_time_factor_median": statistics.median(rtf) if rtf else 0.0,
            # the simulated time the panel showed over the wall time between its first and last
            # readings in the window: the same factor to more digits than the panel's two
            "real_time_factor_window": _steps_rate(counts[0].sim_times, start, end),
            "megabytes_per_s": sum(c.bytes for c in counts) / (seconds + warmup) / 1e6,
            "particles": counts[0].particles,
            "particles_timed_mean": round(statistics.mean(held)) if held else counts[0].particles,
            "sim_time_window": [shown[0], shown[-1]] if shown else None,  # s, simulated, over the timed seconds
            "launch_to_first_frame_s": viewer.launch_s,
            "auto": counts[0].auto,
            "errors": errors,
        }


def bench_against_headless(scene: str = "stream-3d", seconds: float = 10.0, clients: int = 1, repeats: int = 3,
                           overrides: tuple[str, ...] = (), quality: str | None = None,
                           water_display: str | None = None) -> dict:
    """The viewer's real-time factor against the same scene, level and particle count headless,
    alternated `repeats` times in one run (the host's speed drifts: a ratio is only fair between
    runs taken close together). Headless, the scene runs from its start to the simulated time the
    viewer's timed seconds began at (so a filling scene has the count the viewer had), then is
    timed over the same simulated stretch (bench/scenes.py `headless_stretch`)."""
    from .scenes import headless_stretch

    if quality in (None, "auto"):
        raise ValueError("against headless needs a fixed level (draft, balanced or accurate): auto moves between rungs")
    rows = []
    for _ in range(repeats):
        shown = bench_stream(scene, seconds, clients, overrides=overrides, quality=quality, water_display=water_display)
        window = shown["sim_time_window"]
        if window is None or window[1] <= window[0]:
            raise RuntimeError(f"the viewer did not advance {scene} while timed: {shown['errors']}")
        alone = headless_stretch(scene, window[0], window[1], overrides=overrides, quality=quality)
        rows.append({"viewer": shown["real_time_factor_median"], "viewer_window": shown["real_time_factor_window"],
                     "headless": alone["real_time_factor"],
                     "particles": shown["particles_timed_mean"], "headless_particles": alone["particles"],
                     "frames_per_s_min": shown["frames_per_s_min"], "sim_time_window": window})
    viewer_rtf = statistics.median(r["viewer"] for r in rows)
    headless_rtf = statistics.median(r["headless"] for r in rows)
    return {
        "scene": scene, "quality": quality, "water_display": water_display or "the viewer's default",
        "clients": clients, "seconds": seconds, "repeats": repeats,
        "real_time_factor_median": viewer_rtf,
        "real_time_factor_window": statistics.median(r["viewer_window"] for r in rows),
        "headless_real_time_factor": headless_rtf,
        "ratio": viewer_rtf / headless_rtf if headless_rtf > 0 else 0.0,
        "ratio_per_repeat": [r["viewer"] / r["headless"] if r["headless"] > 0 else 0.0 for r in rows],
        "particles": statistics.median(r["particles"] for r in rows),
        "headless_particles": statistics.median(r["headless_particles"] for r in rows),
        "frames_per_s_min": min(r["frames_per_s_min"] for r in rows),
        "runs": rows,
    }


def bench_launch(scene: str = "stream-3d", repeats: int = 3, overrides: tuple[str, ...] = (),
                 quality: str | None = None) -> dict:
    """Launch to first frame, s: the first launch warms numba's cache; the median of the others."""
    times = []
    for _ in range(repeats + 1):
        with ViewerProcess(scene, _viewer_args(overrides, quality)) as viewer:
            times.append(viewer.launch_s)
    warm = times[1:] or times
    return {"scene": scene, "cold_s": times[0], "warm_s": warm, "warm_median_s": statistics.median(warm)}


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m flowsim_app.bench.viewer", description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="stream-3d")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--clients", type=int, default=1)
    p.add_argument("--launch", action="store_true", help="measure launch to first frame instead")
    p.add_argument("--against-headless", action="store_true",
                   help="also run the scene headless at the viewer's particle count, alternating, and report the ratio")
    p.add_argument("--repeats", type=int, default=3, help="with --against-headless: viewer/headless pairs (medians)")
    p.add_argument("--full", action="store_true", help="stream-3d started with ~50k particles (FULL_STREAM)")
    p.add_argument("--quality", default=None, choices=("auto", *QUALITY_LEVELS),
                   help="the viewer's quality level (default: the viewer's, auto)")
    p.add_argument("--water-display", default=None, choices=("points", "surface", "both"),
                   help="3D water drawn as points, a surface or both (default: the viewer's)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    if args.against_headless and args.quality in (None, "auto"):
        p.error("--against-headless compares one fixed level with itself headless: give --quality draft, balanced or "
                "accurate (auto moves between rungs)")
    overrides = tuple(args.overrides) + (FULL_STREAM if args.full else ())
    if args.launch:
        result = bench_launch(args.scene, overrides=overrides, quality=args.quality)
    elif args.against_headless:
        result = bench_against_headless(args.scene, args.seconds, args.clients, max(1, args.repeats),
                                        overrides=overrides, quality=args.quality, water_display=args.water_display)
    else:
        result = bench_stream(args.scene, args.seconds, args.clients, overrides=overrides, quality=args.quality,
                              water_display=args.water_display)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
