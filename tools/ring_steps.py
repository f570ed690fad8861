"""The rings' own step, midpoint against extrapolated (`eddies.integrator`), in two places:

- where rings deform one another: leapfrog's two rings alone (no smoke), their node count held (no
  resampling), run for `--seconds` at the scene's dt and at dt/2 and dt/4, each against one run at
  dt/16 by the midpoint rule; the largest node error over R, and the CPU seconds a clock costs;
- where rings make a flame flicker (`--flame N`): flame-3d's draft with both sets of rings by each
  step, over N seeds, measured as the chart measures a flame (validation.flame: the height and the
  colours' shares over 3-8 s). flame-3d has no fine-dt reference (at dt/8 its first particles go out
  alone and the flame never catches), so each step is held against the spread over seeds;
- what it saves (`--flame-speed`): flame-3d's draft by each step, two simulations in one process
  stepped in turn (30 clocks each) from 8 to 20 simulated s, with all the cores: the median ms a clock.

One numba thread (as the chart's workers) but for `--flame-speed`.

    python -m tools.ring_steps [--seconds 6]      # about ten seconds
    python -m tools.ring_steps --flame 4          # about two minutes
    python -m tools.ring_steps --flame-speed      # about half a minute
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numba
import numpy as np

from flowsim_core import INTEGRATORS, Simulation, load_scene
from flowsim_core.rings import init_rings, step_rings
from flowsim_core.validation.fire import flame
from tools.level_cost import stepped_in_turn

FLAME_RUN = dict(duration=8.0, start=3.0)  # s: the chart's FireRun


def leapfrog(integrator: str, dt: float, seconds: float) -> tuple[np.ndarray, float]:
    """(leapfrog's nodes after `seconds`, CPU s per clock)."""
    scene = load_scene("leapfrog")
    params = replace(scene.models_params["smoke"].eddies, split_above=1000.0, merge_below=0.0, integrator=integrator)
    rng = np.random.default_rng(0)
    state = init_rings(params, scene.domain, rng)
    steps = int(round(seconds / dt))
    cpu = 0.0
    for k in range(steps):
        t0 = time.thread_time()
        step_rings(state, params, dt, rng, scene.domain)
        if k:  # the first clock loads the kernels
            cpu += time.thread_time() - t0
    return state.nodes, cpu / max(steps - 1, 1)


def flame_draft(integrator: str) -> list[str]:
    """flame-3d's draft level's overrides with both sets of rings by `integrator`."""
    draft = [o for o in load_scene("flame-3d").quality["draft"] if "eddies.integrator" not in o]
    return draft + [f"{m}.eddies.integrator={integrator}" for m in ("fire", "smoke")]


def flame_by_seed(seeds: int) -> None:
    print("flame-3d's draft, both sets of rings by each step: the flame's height (m), white / yellow / red, CPU s "
          "per simulated s")
    heights: dict[str, list[float]] = {k: [] for k in INTEGRATORS}
    for seed in range(seeds):
        for integrator in INTEGRATORS:
            r = flame("flame-3d", flame_draft(integrator), seed=seed, **FLAME_RUN)
            heights[integrator].append(r["height"])
            print(f"  seed {seed} {integrator:>12}: {r['height']:.4f}, {r['white']:.3f} / {r['yellow']:.3f} / "
                  f"{r['red']:.3f}, {r['cost']:.3f}")
    mid, ext = (np.array(heights[k]) for k in ("midpoint", "extrapolated"))
    print(f"  height: the steps differ by at most {100 * np.abs(ext / mid - 1).max():.2f} % seed by seed; "
          f"one seed to the next moves it by {100 * mid.std(ddof=1) / mid.mean():.2f} % (sd, midpoint)")


def flame_speed() -> None:
    sims = {k: Simulation(load_scene("flame-3d", flame_draft(k)), seed=1) for k in INTEGRATORS}
    cost = stepped_in_turn(sims, 8.0, 20.0, clocks=30)
    mid, ext = (1e3 * cost[k] * sims[k].dt for k in ("midpoint", "extrapolated"))
    print(f"flame-3d's draft, 8-20 s, ms a clock (median): midpoint {mid:.2f}, extrapolated {ext:.2f}: "
          f"{ext / mid:.3f} of the time")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--flame", type=int, default=0, metavar="N", help="flame-3d's draft over N seeds instead")
    ap.add_argument("--flame-speed", action="store_true", help="flame-3d's draft's ms a clock by each step instead")
    args = ap.parse_args()
    if args.flame_speed:
        flame_speed()
        return
    numba.set_num_threads(1)
    if args.flame:
        flame_by_seed(args.flame)
        return
    scene = load_scene("leapfrog")
    radius = scene.models_params["smoke"].eddies.fixed[0].radius
    reference, _ = leapfrog("midpoint", scene.dt / 16, args.seconds)
    print(f"leapfrog's rings after {args.seconds:g} s: the largest node error / R against midpoint at dt/16; "
          "CPU ms a clock")
    for integrator in INTEGRATORS:
        cells = []
        for k in (1, 2, 4):
            nodes, cpu = leapfrog(integrator, scene.dt / k, args.seconds)
            cells.append(f"dt/{k}: {np.abs(nodes - reference).max() / radius:.2e} ({1e3 * cpu:.2f} ms)")
        print(f"  {integrator:>12}: " + ", ".join(cells))


if __name__ == "__main__":
    main()
