"""A model's sliders as plain data: which parameter each moves, its label (with the unit), and its
range, made from the scene's own value of the parameter so that a slider starts near what the scene
set. The models' registry (models.py) lists each model's; the viewer (flowsim_app.viewer.sliders)
turns them into widgets and checks what a browser sends against them.

A range is a small frozen record whose `bounds(v0, scene)` gives (lo, hi, step) from the scene's
value v0 (for a vector's magnitude or direction slider, v0 is the vector's length).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def nice_step(span: float) -> float:
    """A round step giving about 200 positions over `span`."""
    if not span > 0:
        return 1e-3
    raw = span / 200.0
    p = 10 ** math.floor(math.log10(raw))
    return min((m * p for m in (1, 2, 5, 10) if m * p >= raw), default=raw)


@dataclass(frozen=True)
class Fixed:
    """The same range whatever the scene sets."""

    lo: float
    hi: float
    step: float

    def bounds(self, v0, scene) -> tuple[float, float, float]:
        return self.lo, self.hi, self.step


@dataclass(frozen=True)
class Scaled:
    """From lo x v0 to hi x v0, the top at least `floor` (a scene's zero still gets a range)."""

    lo: float
    hi: float
    floor: float = 0.0

    def bounds(self, v0, scene) -> tuple[float, float, float]:
        top = max(self.hi * v0, self.floor)
        return self.lo * v0, top, nice_step(top)


@dataclass(frozen=True)
class Count:
    """A particle budget: from a tenth of the scene's (at least 100) to twice it, in whole steps."""

    def bounds(self, v0, scene) -> tuple[float, float, float]:
        return max(100, int(v0 // 10)), int(2 * v0), max(1, int(round(nice_step(2 * v0))))


@dataclass(frozen=True)
class Whole:
    """A whole number from `lo` to at least `floor` (and at least `factor` x the scene's), step 1,
    never past `cap` (its Spec's top)."""

    lo: int
    floor: int
    cap: float | None  # a Spec's hi (None: none)
    factor: float = 2.0

    def bounds(self, v0, scene) -> tuple[float, float, float]:
        top = max(self.floor, int(math.ceil(self.factor * v0)))
        return self.lo, top if self.cap is None else min(top, self.cap), 1


@dataclass(frozen=True)
class Perception:
    """The water's perception radius R (or PBF's kernel support h_k, the same key): above the
    spacing h, which it must exceed (WaterParams.checked), and above the contact form's reach;
    `per_spacing`: the slider shows R / h."""

    per_spacing: bool = False

    def bounds(self, v0, scene) -> tuple[float, float, float]:
        h = scene.water.spacing
        unit = h if self.per_spacing else 1.0
        r0 = v0 * unit  # the radius in m
        lo = max(1.1 * h, scene.water.pressure_radius or 0.0) / unit
        hi = max(1.5 * r0, 2.0 * h) / unit
        return lo, hi, nice_step(hi - lo)


@dataclass(frozen=True)
class Slider:
    """One slider. `key` is the scene parameter it sets live (`Simulation.set_param`); `part` picks a
    view of the parameter: "magnitude" of a vector, "direction" (in degrees) of a vector in the
    x-y plane, "azimuth" or "elevation" (in degrees) of a 3D vector (ring_sliders), "int" (whole
    numbers), "range" (on a key `X_min`: the pair `X_min`, `X_max`, from 0 to twice `X_max`, set
    together as `X_range`) or "per_spacing" (the value over its table's `spacing`); `range` gives
    (lo, hi, step) (module docstring; a "range" slider's top only where `X_max` is 0)."""

    key: str
    label: str
    range: Fixed | Scaled | Count | Whole | Perception
    part: str = ""
    hint: str = ""

    def bounds(self, v0, scene) -> tuple[float, float, float]:
        return self.range.bounds(v0, scene)


def ring_sliders(prefix: str) -> tuple[Slider, ...]:
    """The sliders of a 3D eddy field, vortex rings, `prefix` its table (`smoke.eddies`, ...): the
    wind's speed, azimuth (degrees from +x toward +z, about the vertical y) and elevation (degrees
    above the horizontal x-z plane), and the births' ranges ("range": the `_min` key's pair `_max`)."""
    return (
        Slider(f"{prefix}.wind", "wind speed (m/s)", Scaled(0.0, 3.0, 2.0), part="magnitude"),
        Slider(f"{prefix}.wind", "wind azimuth (° from +x)", Fixed(-180.0, 180.0, 1.0), part="azimuth"),
        Slider(f"{prefix}.wind", "wind elevation (°)", Fixed(-90.0, 90.0, 1.0), part="elevation"),
        Slider(f"{prefix}.spawn_rate", "ring spawn rate (per clock)", Scaled(0.0, 4.0, 1.0)),
        Slider(f"{prefix}.radius_min", "ring radius range (m)", Fixed(0.0, 1.0, 0.01), part="range"),
        Slider(f"{prefix}.circulation_min", "ring circulation range (m²/s)", Scaled(0.0, 3.0, 0.01), part="range"),
        Slider(f"{prefix}.decay", "ring decay (strength kept per clock)", Fixed(0.9, 1.0, 0.001)),
    )


def eddy_sliders(prefix: str) -> tuple[Slider, ...]:
    """The sliders of an eddy field, `prefix` its table (`smoke.eddies`, `fire.eddies`)."""
    return (
        Slider(f"{prefix}.wind", "wind speed (m/s)", Scaled(0.0, 3.0, 2.0), part="magnitude"),
        Slider(f"{prefix}.wind", "wind direction (° from +x)", Fixed(-180.0, 180.0, 1.0), part="direction"),
        Slider(f"{prefix}.spawn_rate", "eddy spawn rate (per clock)", Scaled(0.0, 4.0, 1.0)),
        Slider(f"{prefix}.radius_min", "eddy radius range (m)", Fixed(0.0, 1.0, 0.01), part="range"),
        Slider(f"{prefix}.decay", "eddy decay (strength kept per clock)", Fixed(0.9, 1.0, 0.001)),
    )
