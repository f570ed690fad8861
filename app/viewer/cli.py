"""`flowsim-viewer`: serve a scene to browsers (see app/viewer/server.py).

Bad arguments (an unknown scene, a broken scene file) exit with code 2 and one line on stderr.
Ctrl-C stops the server cleanly.
"""

from __future__ import annotations

import argparse
import re
import sys
import time

from flowsim_core import MeshError, ParamError

from .auto_quality import AUTO, VIEWER_QUALITY_LEVELS
from .data import WATER_DISPLAYS, DisplaySettings
from .server import FPS, Viewer

EXIT_BAD_INPUT = 2
SWITCH_INTERVAL = 1e-3  # s, see main()


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"flowsim-viewer: error: {message}\n")


def main(argv: list[str] | None = None) -> int:
    parser = _Parser(prog="flowsim-viewer", description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default=None, help="scene name (see `flowsim scenes`); default stream-3d")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken)")
    parser.add_argument("--presenter-token", default=None, metavar="T",
                        help="only a browser that opens the presenter's link (printed, it carries T) or enters T "
                             "gets the controls")
    parser.add_argument("--allow-origin", dest="allow_origins", action="append", default=[], metavar="ORIGIN",
                        help="also accept browsers on web pages of ORIGIN, e.g. https://classroom.example "
                             "(repeatable; default: only this server's own pages)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default: the scene's)")
    parser.add_argument("--out", default=".", help="folder for recordings (.viser) and snapshots (.png)")
    parser.add_argument("--fps", type=float, default=FPS, help="most frames streamed per second")
    parser.add_argument("--threads", type=int, default=None, help="threads for the simulation's kernels (default: all cores)")
    parser.add_argument("--paused", action="store_true", help="start paused")
    parser.add_argument("--quality", default=AUTO, choices=VIEWER_QUALITY_LEVELS,
                        help="the scenes' quality level: auto (the default: the chart's ladder of settings, moved "
                             "along to keep up with real time) or one of their [quality] tables (balanced: the scene "
                             "as written)")
    parser.add_argument("--water-display", default=DisplaySettings.water_display, choices=WATER_DISPLAYS,
                        help="3D water as a surface built from the particles, as the particles (points), or both "
                             f"(default {DisplaySettings.water_display}; 2D water is always its particles)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a parameter of the first scene, e.g. water.budget=80000 (repeatable)")
    args = parser.parse_args(argv)
    if not 0 <= args.port <= 65535:
        parser.error(f"--port {args.port}: not a port number")
    if not args.fps > 0:
        parser.error("--fps must be positive")
    for origin in args.allow_origins:
        if not re.fullmatch(r"https?://[^/\s]+", origin.strip().rstrip("/")):
            parser.error(f"--allow-origin {origin}: not an origin (scheme://host[:port], e.g. https://classroom.example)")

    # The simulation thread takes the GIL back after each numba kernel (they release it); with the
    # stream and server threads busy it waits up to the switch interval each time. 1 ms instead of
    # 5 ms gave about 9 % more steps per second streaming stream-3d (50k particles) to a browser.
    sys.setswitchinterval(SWITCH_INTERVAL)

    try:
        viewer = Viewer(args.scene, host=args.host, port=args.port, presenter_token=args.presenter_token,
                        seed=args.seed, fps=args.fps, out_dir=args.out,
                        sim_threads=args.threads, playing=not args.paused, overrides=args.overrides,
                        quality=args.quality, allow_origins=tuple(args.allow_origins),
                        water_display=args.water_display)
    except (ParamError, MeshError) as exc:
        print(f"flowsim-viewer: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        viewer.start()
        print(f"flowsim-viewer: serving {viewer.initial_scene} at {viewer.url}", flush=True)
        if args.presenter_token:
            print(f"flowsim-viewer: presenter's link (the controls): {viewer.presenter_url}", flush=True)
            print("flowsim-viewer: every other browser watches", flush=True)
        while True:
            time.sleep(0.5)
            if viewer.fatal is not None:
                print(f"flowsim-viewer: error: {viewer.fatal}", file=sys.stderr)
                viewer.stop()
                return 1
    except KeyboardInterrupt:
        print("flowsim-viewer: stopping", file=sys.stderr, flush=True)
        viewer.stop()
        return 0


if __name__ == "__main__":
    sys.exit(main())
