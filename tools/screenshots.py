"""Screenshots of every scene for the README: docs/screenshots/<scene>.png.

One viewer, one headless Chromium (the browser tests' own, tests/browser.py); each scene is
switched to, run for a while, and rendered by the browser (the viewer's Snapshot: the 3D canvas
without the control panel). From the repository's root (it imports `tests.browser`):

    python -m tools.screenshots [SCENE ...] [--out docs/screenshots] [--steps N] [--seconds S] [--quality L]
                                [--water-display points|surface|both] [--display NAME=true|false ...]

With --water-display, 3D water is shown so and each file is named <scene>-<display>.png; --display
sets a display toggle (density_slice, eddies, ...) and names the file <scene>-<NAME>.png.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import imageio.v3 as iio

from flowsim_app.viewer import Viewer, on_white
from flowsim_app.viewer.data import WATER_DISPLAYS
from flowsim_core import load_scene, scene_names
from flowsim_core.scenes import QUALITY_LEVELS
from tests.browser import chromium, missing_browser, wait_for_clients

ROOT = Path(__file__).resolve().parents[1]


def shoot(scenes: list[str], out: Path, steps: int | None, seconds: float, size=(1200, 720),
          quality: str = "balanced", water_display: str | None = None,
          display: dict[str, bool] | None = None) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    viewer = Viewer(scenes[0], port=0, log=lambda m: print(f"  viewer: {m}", file=sys.stderr), quality=quality,
                    **({} if water_display is None else {"water_display": water_display}))
    viewer.start()
    viewer.set_display("gizmos", False)
    for key, value in (display or {}).items():
        viewer.set_display(key, value)
    try:
        viewer.wait_ready(300)
        with chromium(viewport=size) as (_, new_page):
            page = new_page(viewer.url)
            wait_for_clients(viewer.server, 1, timeout=120)
            client = next(iter(viewer.server.get_clients().values()))
            for name in scenes:
                if viewer.info.source != name:
                    gen = viewer.info.gen
                    viewer.requests.switch(name, wait=True)
                    deadline = time.time() + 120
                    while viewer.info.gen == gen and time.time() < deadline:
                        time.sleep(0.1)
                viewer.requests.play(True)
                scene = load_scene(name)
                target = steps if steps is not None else max(1, scene.steps // 3)
                t0 = time.time()
                while viewer.sim.step_count < target and time.time() - t0 < seconds:
                    time.sleep(0.2)
                viewer.requests.play(False)
                time.sleep(1.0)  # the last frame reaches the browser
                image = client.get_render(height=size[1], width=size[0], transport_format="png", timeout=60)
                path = out / (f"{name}.png" if quality == "balanced" else f"{name}-{quality}.png")
                if water_display is not None:
                    path = path.with_name(f"{path.stem}-{water_display}.png")
                for key in display or {}:
                    path = path.with_name(f"{path.stem}-{key.replace('_', '-')}.png")
                iio.imwrite(path, on_white(image))
                written.append(path)
                print(f"{path}  ({viewer.sim.step_count} steps, t = {viewer.sim.time:.2f} s)")
            page.close()
    finally:
        viewer.stop()
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenes", nargs="*", help="default: every scene")
    p.add_argument("--out", default=str(ROOT / "docs" / "screenshots"))
    p.add_argument("--steps", type=int, default=None, help="steps before the shot (default: a third of the scene's)")
    p.add_argument("--seconds", type=float, default=60.0, help="most wall-clock seconds per scene")
    p.add_argument("--quality", default="balanced", choices=QUALITY_LEVELS, help="the viewer's quality level")
    p.add_argument("--water-display", default=None, choices=WATER_DISPLAYS,
                   help="how 3D water is shown (default the viewer's); the files are named <scene>-<display>.png")
    p.add_argument("--display", action="append", default=[], metavar="NAME=true|false",
                   help="a display toggle set before the shots (repeatable)")
    args = p.parse_args(argv)
    display = {}
    for item in args.display:
        key, _, value = item.partition("=")
        if value not in ("true", "false"):
            print(f"screenshots: --display {item}: expected NAME=true or NAME=false", file=sys.stderr)
            return 2
        display[key] = value == "true"
    missing = missing_browser()
    if missing:
        print(f"screenshots: {missing}", file=sys.stderr)
        return 2
    names = args.scenes or scene_names()
    unknown = [n for n in names if n not in scene_names()]
    if unknown:
        print(f"screenshots: unknown scene(s) {', '.join(unknown)}", file=sys.stderr)
        return 2
    shoot(names, Path(args.out), args.steps, args.seconds, quality=args.quality, water_display=args.water_display,
          display=display)
    return 0


if __name__ == "__main__":
    sys.exit(main())
