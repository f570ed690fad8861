"""What a water scene's quality levels cost in accuracy against its balanced level, where the chart
has no fine run to measure them by (stream-3d: its fine run at h/2 would hold about 400k particles).

    python tools/draft_cost.py stream-3d          # about half a minute

Each level runs the chart's flow measure (flowsim_core.validation.water_flow, with the scene's
observation window, bins and plane from app/chart/plan.py) and is compared with the balanced run by
the chart's distance (relative L2 of the binned volume and momentum). The balanced run's twin, its
dt perturbed by 1e-6 as the chart's fine-run twin is, gives the floor below which a distance is
chance. This is a distance from balanced, not an error against a converged flow. Costs are the
chart's: one numba thread, CPU seconds of the steps per simulated second; particles, the mean over
the window (a filling scene holds fewer than it will).

A level that runs another water method than balanced (stream-3d's PBF draft) differs from it by the
model, not only by its resolution: such a level is also measured against its own method's fine run
(h / 2, dt / 8, the chart's self-convergence reference; refine.refined_overrides), which is the
error the chart's flow target bounds.
"""

from __future__ import annotations

import argparse

import numba
import numpy as np

from flowsim_app.chart.plan import TWIN_DT, run_for
from flowsim_core.scenes import load_scene
from flowsim_core.validation import refined_overrides, relative_l2, water_flow, water_method


def distances(name: str) -> list[dict]:
    scene = load_scene(name)
    run = run_for(name)
    kw = dict(observe=run.observe, bin_size=run.bin, plane=tuple(run.plane))
    dt, clock = scene.water.dt, scene.water.reference_dt
    levels = {"balanced twin": [f"water.dt={dt * TWIN_DT!r}", f"water.reference_dt={clock!r}"],
              **{level: list(scene.quality.get(level, ())) for level in ("draft", "accurate")}}
    balanced = water_flow(name, [], **kw)
    rows = [{"level": "balanced", "distance": 0.0, "cost": balanced["cost"], "particles": balanced["particles"]}]
    for level, overrides in levels.items():
        r = water_flow(name, overrides, **kw)
        row = {"level": level, "distance": relative_l2(np.array(r["field"]), np.array(balanced["field"])),
               "cost": r["cost"], "particles": r["particles"]}
        at_level = load_scene(name, overrides)
        if water_method(at_level) != water_method(scene):
            fine = water_flow(name, overrides + refined_overrides(at_level, spacing=0.5, dt=at_level.water.dt / 8), **kw)
            row["own_fine"] = relative_l2(np.array(r["field"]), np.array(fine["field"]))
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    args = ap.parse_args()
    numba.set_num_threads(1)  # as the chart's workers: the cost is one core's
    print(f"{args.scene}: distance from balanced (relative L2, binned flow), cost (s on one core per simulated s)")
    for r in distances(args.scene):
        own = f"   ({100 * r['own_fine']:.2f} % from its own method's fine run)" if "own_fine" in r else ""
        print(f"  {r['level']:<14} {100 * r['distance']:6.2f} %   {r['cost']:8.3g} s   {r['particles']:8.0f} particles{own}")


if __name__ == "__main__":
    main()
