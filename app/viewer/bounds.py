"""Speed against accuracy, as the viewer shows and uses it (MODEL.md §4): the margin to the explicit
steps' stability bounds (flowsim_core.stability), the warning when a setting leaves the safe region,
auto dt, and the real-time factor's text. No viser here.

  * `BoundsWatch.at(scene, speed)`: `safe_bounds(scene, speed=...)` (rule (a) cut to the share the
    stability maps measured safe), cheap enough for every step.
  * `level(bounds)`: "safe" (margin above SAFE_MARGIN), "near" (1 to SAFE_MARGIN) or "outside"
    (below 1, or rule (c)'s beta S above 1); LEVEL_COLOURS colour them.
  * `settings_warning(before, after)`: what to tell the one who moved a slider that took the scene
    (its bounds at its characteristic speed) out of the safe region, or further out.
  * `AutoDt`: each step, dt = AUTO_FRACTION x the bound at the fastest particle's speed, within
    AUTO_RANGE of the scene's own dt either way; after a step the guard rolled back, it backs off.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flowsim_core import DT_RANGE, MODELS, Bounds, characteristic_speed, safe_bounds

SAFE_MARGIN = 1.5  # a margin above this is safe; from 1 to this, near the bound
LEVEL_COLOURS = {"safe": "#2b8a3e", "near": "#e67700", "outside": "#e03131"}  # green, amber, red
AUTO_FRACTION = 0.9  # auto dt: this fraction of the bound
AUTO_RANGE = 16.0  # auto dt stays within the scene's dt / this and the scene's dt x this
AUTO_FLOOR = 0.1  # auto dt backs off after a rollback, to this fraction of the bound at the least
SPEED_ARRAYS = {entry.name: entry.speed_arrays for entry in MODELS}  # each model's velocities (the registry's)


def max_speed(sim) -> float:
    """The fastest particle's speed, m/s, over every model (a smoke particle that has not moved yet
    has a NaN velocity: left out)."""
    top = 0.0
    for model, names in SPEED_ARRAYS.items():
        for name in names:
            v = getattr(getattr(sim, model, None), name, None)
            if isinstance(v, np.ndarray) and v.ndim == 2 and len(v):
                sq = np.einsum("ij,ij->i", v, v)
                if np.any(sq >= 0):  # not all NaN
                    top = max(top, float(np.nanmax(sq)))
    return math.sqrt(top)


def is_cfl(name: str) -> bool:
    return name.endswith("CFL")


class BoundsWatch:
    """`safe_bounds(scene, speed=...)` without its cost at every step. Only the CFL bounds depend
    on the speed, as C h / |v| (stability.cfl_dt_bound), and the rest cost up to milliseconds (the
    eddies' bound is a bisection): so the bounds at the characteristic speed U are computed once
    per set of parameters, and the CFL bounds scaled by U / speed. A new dt alone (auto dt) is not
    a new set of parameters."""

    def __init__(self):
        self._key: tuple | None = None
        self._ref: Bounds | None = None
        self._speed = 1.0

    @property
    def reference(self) -> Bounds | None:
        """The bounds at U of the set of parameters last asked about (None before the first)."""
        return self._ref

    def at(self, scene, speed: float | None = None) -> Bounds:
        """The bounds of `scene` at `speed` (default: U), for the scene's dt."""
        ref = self._reference(scene)
        dt = scene.water.dt if scene.water is not None else scene.dt
        if speed is None:
            return replace(ref, dt=dt)
        scale = self._speed / speed if speed > 0 else math.inf
        limits = {k: (v * scale if is_cfl(k) else v) for k, v in ref.limits.items()}
        return Bounds(dt=dt, limits=limits, beta_fill=ref.beta_fill)

    def _reference(self, scene) -> Bounds:
        # every parameter but dt: the models' tables (a new dict on every set_param, the same one
        # after set_dt), the water's parameters but their dt, and the domain (U depends on it)
        water = None if scene.water is None else replace(scene.water, dt=1.0)
        key = (scene.models_params, water, scene.domain)
        old = self._key
        if old is None or old[0] is not key[0] or old[1:] != key[1:]:
            self._key = key
            self._speed = characteristic_speed(scene)
            self._ref = safe_bounds(scene, speed=self._speed)
        return self._ref


def level(bounds: Bounds) -> str:
    """"safe", "near" or "outside" (module docstring)."""
    if bounds.margin < 1.0 or (bounds.beta_fill is not None and bounds.beta_fill > 1.0):
        return "outside"
    return "near" if bounds.margin < SAFE_MARGIN else "safe"


def ms(seconds: float) -> str:
    return "∞" if not math.isfinite(seconds) else f"{1e3 * seconds:.3g} ms"


def margin_text(bounds: Bounds) -> str:
    """e.g. "margin 2.50× to water CFL (1.1 ms)" (two decimals: 1.49 is amber, 1.50 green)."""
    if not bounds.limits or not math.isfinite(bounds.dt_bound):
        return "no bound at this speed"
    m = bounds.margin
    return f"margin {m:.{2 if m < 10 else 0}f}× to {bounds.binding} ({ms(bounds.dt_bound)})"


def outside_text(bounds: Bounds) -> str:
    """Why `bounds` are outside the safe region: which bound, by how much."""
    parts = []
    if bounds.margin < 1.0:
        over = 1.0 / bounds.margin - 1.0
        parts.append(f"dt {ms(bounds.dt)} is {100 * over:.0f} % past the {bounds.binding} bound ({ms(bounds.dt_bound)})")
    if bounds.beta_fill is not None and bounds.beta_fill > 1.0:
        parts.append(f"rule (c): β S = {bounds.beta_fill:.2f} at rest, past 1")
    return "; ".join(parts)


def settings_warning(before: Bounds, after: Bounds) -> str | None:
    """The warning for a change from `before` to `after` (each at the scene's characteristic
    speed) that leaves the safe region or goes further out of it; None for any other change."""
    if level(after) != "outside":
        return None
    worse_margin = after.margin < 1.0 and after.margin < before.margin * (1 - 1e-9)
    worse_fill = (after.beta_fill or 0.0) > max(1.0, before.beta_fill or 0.0)
    if not (worse_margin or worse_fill):
        return None
    return outside_text(after) + " at the scene's speed: the flow may blow up (the guard rolls it back)"


class AutoDt:
    """Auto dt for one scene: `pick(bounds)` is the dt of the next step; `base_dt` the scene's own
    (restored when auto dt is switched off); `back_off()` after a rollback halves the fraction of the
    bound taken, down to AUTO_FLOOR (False: already there)."""

    def __init__(self, base_dt: float):
        self.base_dt = float(base_dt)
        self.fraction = AUTO_FRACTION

    def pick(self, bounds: Bounds) -> float:
        """Within AUTO_RANGE of the scene's dt, and within the dt any scene may have (DT_RANGE,
        which Simulation.set_dt holds to); the scene's dt when the bound is not a number."""
        dt = self.fraction * bounds.dt_bound
        if math.isnan(dt):
            dt = self.base_dt
        dt = min(max(dt, self.base_dt / AUTO_RANGE), self.base_dt * AUTO_RANGE)
        return min(max(dt, DT_RANGE[0]), DT_RANGE[1])

    def back_off(self) -> bool:
        if self.fraction <= AUTO_FLOOR:
            return False
        self.fraction = max(AUTO_FLOOR, 0.5 * self.fraction)
        return True


def rtf_text(rtf: float) -> str:
    """The real-time factor with two significant digits: "0.018× real time", "1.5× real time"."""
    digits = max(0, 1 - math.floor(math.log10(rtf))) if rtf > 0 else 0
    return f"{rtf:.{digits}f}× real time"
