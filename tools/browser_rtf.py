"""The viewer as a class sees it: `flowsim-viewer` in its own process and one real Chromium (Debian's,
drawing in software WebGL on this machine's cores) on its page; the real-time factor the Live panel
shows, the frames the browser draws, and a screenshot of the page.

    python -m tools.browser_rtf [--scene S] [--quality L] [--water-display D] [--seconds 20]
                                [--screenshot docs/screenshots/first-impression.png]

From the repository's root (it imports `tests.browser`). The browser's frames are counted with
requestAnimationFrame inside the page; the real-time factor is the median of the Live panel's
readings over the last `--seconds` (after a warm-up of 5 s), as the viewer's own benchmark reads it.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import time

from flowsim_app.bench.viewer import _RTF, ViewerProcess, _viewer_args, panel_particles
from tests.browser import chromium, missing_browser

COUNT_FRAMES = """(seconds) => new Promise(done => {
    let n = 0; const end = performance.now() + 1000 * seconds;
    const tick = (t) => { n += 1; if (t < end) requestAnimationFrame(tick); else done(n / seconds); };
    requestAnimationFrame(tick);
})"""


def measure(scene: str | None, quality: str | None, water_display: str | None, seconds: float,
            screenshot: str | None) -> dict:
    extra = _viewer_args((), quality, water_display)
    with ViewerProcess(scene, extra) as viewer, chromium() as (_, new_page):
        page = new_page(viewer.url)
        time.sleep(5.0)  # the page's first frames, the scene's first steps
        rtf, particles, drawn = [], None, []
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            drawn.append(page.evaluate(COUNT_FRAMES, 1.0))
            text = page.inner_text("body")
            r = _RTF.search(text)
            if r:
                rtf.append(float(r.group(1)))
            particles = panel_particles(text) or particles
        auto = re.search(r"(auto: [^\n]*)", page.inner_text("body"))
        if screenshot:
            page.screenshot(path=screenshot)
        return {"scene": scene or "the viewer's default", "quality": quality or "the viewer's default",
                "water_display": water_display or "the viewer's default", "seconds": seconds,
                "real_time_factor_median": statistics.median(rtf) if rtf else 0.0,
                "browser_frames_per_s_median": statistics.median(drawn) if drawn else 0.0,
                "particles": particles, "auto": auto.group(1) if auto else None,
                "launch_to_first_frame_s": viewer.launch_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=None, help="default: none given, as `flowsim-viewer` alone")
    ap.add_argument("--quality", default=None)
    ap.add_argument("--water-display", default=None)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--screenshot", default=None)
    args = ap.parse_args()
    why = missing_browser()
    if why:
        raise SystemExit(f"browser_rtf: {why}")
    print(json.dumps(measure(args.scene, args.quality, args.water_display, args.seconds, args.screenshot), indent=2))


if __name__ == "__main__":
    main()
