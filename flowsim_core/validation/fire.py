"""Fire measures of a flame at a step: its cost, the flame's height and its colour fractions, each
averaged over the clocks from `start` to the end (a flame flickers: one clock says little).

- height: the 95 % quantile of the fire particles' heights above the fuel box's base (the few
  particles thrown highest do not set it);
- colour fractions: the shares of white, yellow and red particles by `fire_colours` (the paper's
  pressure bands).
Compared with a fine-dt run of the same flame, whose eddies are born at the same times
(runs.BirthSchedule): |height / height_ref - 1| and the largest |fraction - fraction_ref|. The
flame's own smoke ledger is measured too.
"""

from __future__ import annotations

import numpy as np

from ..fire import RED, WHITE, YELLOW
from ..simulation import Simulation
from .runs import TimedRun, scheduled_scene
from .smoke import ledger_error

COLOURS = {"white": WHITE, "yellow": YELLOW, "red": RED}
HEIGHT_QUANTILE = 0.95


def flame(scene_name: str, overrides=(), seed: int = 0, duration: float = 4.0, start: float = 1.0, birth_seed: int = 0) -> dict:
    """Run a fire scene for `duration` s and measure the flame (module docstring)."""
    scene, schedules = scheduled_scene(scene_name, overrides, duration, birth_seed)
    sim = Simulation(scene, seed)
    run = TimedRun(sim, schedules)
    base = scene.models_params["fire"].fuel_lower[1]
    heights: list[float] = []
    shares: dict[str, list[float]] = {name: [] for name in COLOURS}
    worst = 0.0
    while sim.time < duration - 1e-3 * sim.dt:
        run.step()
        if sim.smoke is not None:
            worst = max(worst, ledger_error(sim.smoke.ledger))
        if sim.time < start or not len(sim.fire.positions):
            continue
        heights.append(float(np.quantile(sim.fire.positions[:, 1] - base, HEIGHT_QUANTILE)))
        rgb = sim.fire_colours()
        for name, colour in COLOURS.items():
            shares[name].append(float(np.mean(np.all(rgb == np.array(colour, dtype=np.uint8), axis=1))))
    out = {**run.cost(), "dt": sim.dt, "height": float(np.mean(heights)) if heights else 0.0,
           **{name: float(np.mean(v)) if v else 0.0 for name, v in shares.items()}}
    if sim.smoke is not None:
        out["ledger_error"] = worst
    return out
