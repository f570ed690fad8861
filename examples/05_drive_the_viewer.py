"""Start the viewer from Python and drive it: move a slider, load another scene.

The viewer serves one simulation to any number of browsers (open the printed address while it
runs). Everything a control in the page does is a request posted to `viewer.requests`: a slider
posts `requests.param(key, value)`, the scene menu `requests.switch(name)`. Each is checked and applied by
the simulation thread between two steps, so the values are read back once they have taken effect.
Here: the channel's rule (a) coefficient alpha is moved, then the cigarette smoke is loaded and its
dissipation moved; after `--seconds` the server stops.

    python examples/05_drive_the_viewer.py --seconds 10 --out viewer.json
"""

import argparse
import json
import time

from flowsim_app.viewer import Viewer
from flowsim_core import lookup_param


def wait_for(test, timeout: float = 30.0) -> None:
    """Until test() holds: a request takes effect between two steps of the simulation thread."""
    end = time.monotonic() + timeout
    while not test():
        if time.monotonic() > end:
            raise TimeoutError("the viewer did not apply the request in time")
        time.sleep(0.05)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to serve, in all")
    parser.add_argument("--port", type=int, default=8080, help="the port (0: any free one)")
    parser.add_argument("--out", default="viewer.json", help="the JSON of what was read back")
    args = parser.parse_args()

    viewer = Viewer("channel-circle", port=args.port, quality="draft", log=lambda msg: None).start()
    try:
        viewer.wait_ready()
        print(f"serving {viewer.url}")
        log = {"url": viewer.url, "alpha_before": lookup_param(viewer.scene, "water.alpha")}
        viewer.requests.param("water.alpha", 0.05)  # what the alpha slider sends when moved to 0.05
        wait_for(lambda: lookup_param(viewer.scene, "water.alpha") == 0.05)
        log["alpha_after"] = lookup_param(viewer.scene, "water.alpha")
        time.sleep(args.seconds / 2)
        log["channel_steps"] = viewer.sim.step_count

        viewer.requests.switch("cigarette")  # what the scene menu sends: built aside, then swapped in
        wait_for(lambda: viewer.scene.name == "cigarette", timeout=60.0)
        viewer.requests.param("smoke.dissipation", 0.02)
        wait_for(lambda: lookup_param(viewer.scene, "smoke.dissipation") == 0.02)
        time.sleep(args.seconds / 2)
        log.update(scene=viewer.info.name, dissipation=lookup_param(viewer.scene, "smoke.dissipation"),
                   smoke_particles=len(viewer.sim.smoke.positions), sim_time=viewer.sim.time,
                   frames_shown=viewer.frames_shown)
    finally:
        viewer.stop()
    with open(args.out, "w") as f:
        json.dump(log, f, indent=1)
    print(", ".join(f"{k} = {v}" for k, v in log.items() if k != "url") + f": wrote {args.out}")


if __name__ == "__main__":
    main()
