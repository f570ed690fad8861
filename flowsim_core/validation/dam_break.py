"""The dam break against Martin & Moyce (1952).

The front is `metrics.surge_front` (the 99.5 % quantile of the distance from the wall). Errors are
(model - experiment) / experiment at each measured T <= T_MAX, the model's front interpolated
linearly in T between steps.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..metrics import martin_moyce, surge_front
from ..scenes import load_scene, water_of
from ..simulation import Simulation

T_MAX = 3.0  # the experiment's points up to here are compared (the column has hit the far wall after)
T_RUN = T_MAX + 0.2  # a run goes this far, so that the last point is interpolated, not extrapolated


class FrontRecorder:
    """The surge front of a dam-break Simulation, in the experiment's units: T = t sqrt(2 g / L),
    Z = front / L, with L the column's width (the gate's position, water.settle_upper)."""

    def __init__(self, sim: Simulation):
        water = water_of(sim.scene)
        assert water.settle_upper is not None, "a dam break's water settles behind a gate"
        self.L = water.settle_upper[0]
        self.scale = math.sqrt(2 * float(np.linalg.norm(water.gravity)) / self.L)
        self.t_end = T_RUN / self.scale
        self.T: list[float] = []
        self.Z: list[float] = []
        self.record(sim)

    def record(self, sim: Simulation) -> None:
        self.T.append(sim.time * self.scale)
        self.Z.append(surge_front(sim.water.positions) / self.L)

    def errors(self) -> list[tuple[str, float, float, float]]:
        return dam_break_errors(np.array(self.T), np.array(self.Z))


def dam_break_front(scene_name: str, overrides: list[str], quality: str = "balanced",
                    clock: list[float] | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Run a dam-break scene (at its `quality` level) to T_MAX (+ 0.2): -> (T, Z, L), with
    T = t sqrt(2 g / L) and Z = front / L. With `clock`, the wall seconds of the simulation alone
    (building it, which settles the water, and its steps; not the front's measurement) are
    appended to it."""
    scene = load_scene(scene_name, overrides, quality=quality)
    start = time.perf_counter()
    sim = Simulation(scene)
    stepping = time.perf_counter() - start
    front = FrontRecorder(sim)
    while sim.time < front.t_end:
        start = time.perf_counter()
        sim.step()
        stepping += time.perf_counter() - start
        front.record(sim)
    if clock is not None:
        clock.append(stepping)
    return np.array(front.T), np.array(front.Z), front.L


def dam_break_errors(T: np.ndarray, Z: np.ndarray) -> list[tuple[str, float, float, float]]:
    """(series, T, experiment Z, model Z) at each of Martin & Moyce's points with T <= T_MAX."""
    out = []
    for series in martin_moyce():
        for t, z in zip(series.T, series.Z):
            if t <= T_MAX:
                out.append((series.name, float(t), float(z), float(np.interp(t, T, Z))))
    return out


def front_summary(errors: list[tuple[str, float, float, float]]) -> dict:
    """{front_worst: the largest |relative error|, front_mean: the mean signed relative error}."""
    rel = np.array([(zm - z) / z for _, _, z, zm in errors])
    return {"front_worst": float(np.abs(rel).max()), "front_mean": float(rel.mean())}
