"""What a scene's balanced level costs against its draft, headless: both in one process, stepped in
turn (20 clocks each) from `--start` to `--end` simulated s, so that the host's drift falls on both
alike; the median wall seconds per simulated second of each, the particles each holds at the end,
and their ratio (the figure auto's ladder predicts a rung's speed by, app/chart/ladder.py).

    python -m tools.level_cost flame-3d [--start 8 --end 16]      # about half a minute
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from flowsim_core import Simulation, load_scene

LEVELS = ("draft", "balanced")


def particles(sim: Simulation) -> int:
    return sum(len(s.positions) for s in (sim.water, sim.smoke, sim.fire) if s is not None)


def stepped_in_turn(sims: dict[str, Simulation], start: float, end: float, clocks: int = 20) -> dict[str, float]:
    """Each simulation run to `start` s, then all stepped in turn, `clocks` clocks each, until every
    one has reached `end` s: the median wall seconds per simulated second of each."""
    for sim in sims.values():
        while sim.time < start:
            sim.step()
    cost: dict[str, list[float]] = {k: [] for k in sims}
    while min(sim.time for sim in sims.values()) < end:
        for k, sim in sims.items():
            t0, s0 = time.perf_counter(), sim.time
            for _ in range(clocks):
                sim.step()
            cost[k].append((time.perf_counter() - t0) / (sim.time - s0))
    return {k: float(np.median(c)) for k, c in cost.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--start", type=float, default=8.0)
    ap.add_argument("--end", type=float, default=16.0)
    args = ap.parse_args()
    sims = {q: Simulation(load_scene(args.scene, quality=q), seed=1) for q in LEVELS}
    med = stepped_in_turn(sims, args.start, args.end)
    print(f"{args.scene}, {args.start:g}-{args.end:g} s: " + ", ".join(
        f"{q} {med[q]:.3f} wall s per simulated s ({particles(sims[q])} particles)" for q in LEVELS)
        + f"; balanced / draft {med['balanced'] / med['draft']:.2f}")


if __name__ == "__main__":
    main()
