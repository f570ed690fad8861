"""Accuracy measured against things outside the model: the dam break against Martin & Moyce (1952).

The front is `metrics.surge_front` (the 99.5 % quantile of the distance from the wall). Errors are
(model - experiment) / experiment at each measured T <= T_MAX, the model's front interpolated
linearly in T between steps.
"""

from __future__ import annotations

import math

import numpy as np

from .metrics import martin_moyce, surge_front
from .scenes import load_scene
from .simulation import Simulation

T_MAX = 3.0  # the experiment's points up to here are compared (the column has hit the far wall after)


def dam_break_front(scene_name: str, overrides: list[str]) -> tuple[np.ndarray, np.ndarray, float]:
    """Run a dam-break scene to T_MAX (+ 0.2): -> (T, Z, L), with T = t sqrt(2 g / L) and Z = front / L."""
    scene = load_scene(scene_name, overrides)
    L = scene.water.settle_upper[0]  # the gate's position is the column's width
    g = float(np.linalg.norm(scene.water.gravity))
    sim = Simulation(scene)
    scale = math.sqrt(2 * g / L)
    Ts, Zs = [0.0], [surge_front(sim.water.positions) / L]
    while sim.time * scale < T_MAX + 0.2:
        sim.step()
        Ts.append(sim.time * scale)
        Zs.append(surge_front(sim.water.positions) / L)
    return np.array(Ts), np.array(Zs), L


def dam_break_errors(T: np.ndarray, Z: np.ndarray) -> list[tuple[str, float, float, float]]:
    """(series, T, experiment Z, model Z) at each of Martin & Moyce's points with T <= T_MAX."""
    out = []
    for series in martin_moyce():
        for t, z in zip(series.T, series.Z):
            if t <= T_MAX:
                out.append((series.name, float(t), float(z), float(np.interp(t, T, Z))))
    return out
