"""The stability bounds of the explicit steps (MODEL.md §4, "Stability of the explicit steps").

Each bound is a largest safe dt, derived from the scene's own parameters and a speed:

- rule (a), the paper's water: linearised about a neighbour at distance h, the stiffness per
  neighbour is |d(alpha/r^2)/dr| = 2 alpha / h^3; with n neighbours within rule (a)'s reach,
  omega = sqrt(n 2 alpha / h^3) and symplectic Euler stays bounded while dt < 2 / omega;
- rule (c): the blend 1 - (1 - beta S)^(dt/dt0) is real only while beta S <= 1 (S = 1 at rest on the
  lattice, more under compression): not a dt bound but a margin, reported as beta at rest;
- advection, every model: CFL, dt <= C h / |v|max with C = 0.4. For water h is the particles'
  spacing; smoke and fire particles are tracers of an analytic eddy field, so their h is the field's
  smallest scale, the smallest eddy core (a tracer must not jump across a core in one step);
- smoke and fire eddies: an order-2 step drifts outward by about (pi/4)(omega dt)^3 per turn round an
  eddy's core, so dt <= (4 tol / pi)^(1/3) / omega_max keeps that drift under `tol` per turn.

|v|max is the scene's characteristic speed (guard.characteristic_speed) unless the caller passes
the speed it measures now (the viewer's auto dt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .guard import characteristic_speed

CFL = 0.4
TURN_DRIFT = 0.01  # outward drift per turn round an eddy's core that the smoke's dt may cost


@dataclass(frozen=True)
class Bounds:
    """dt: the step in use; limits: each bound's largest safe dt (s), by name; beta_fill: beta * S at
    rest for the paper's water (must stay <= 1; None without it)."""

    dt: float
    limits: dict[str, float] = field(default_factory=dict)
    beta_fill: float | None = None

    @property
    def dt_bound(self) -> float:
        return min(self.limits.values(), default=math.inf)

    @property
    def binding(self) -> str:
        """The name of the bound that sets dt_bound."""
        return min(self.limits, key=self.limits.get) if self.limits else ""

    @property
    def margin(self) -> float:
        """dt_bound / dt: above 1 the step is inside every bound."""
        return self.dt_bound / self.dt


def lattice_neighbours(reach: float, spacing: float, dimension: int) -> int:
    """Points k != 0 of the lattice of spacing h with |k| h <= reach: rule (a)'s neighbours at rest."""
    m = int(math.floor(reach / spacing))
    axis = np.arange(-m, m + 1) * spacing
    grids = np.meshgrid(*([axis] * dimension), indexing="ij")
    r = np.sqrt(sum(g * g for g in grids)).ravel()
    return int(np.sum((r > 0) & (r <= reach * (1 + 1e-12))))


def pressure_dt_bound(alpha: float, spacing: float, reach: float, dimension: int) -> float:
    """2 / omega with omega = sqrt(n 2 alpha / h^3): rule (a)'s explicit bound."""
    n = max(lattice_neighbours(reach, spacing, dimension), 1)
    omega = math.sqrt(n * 2.0 * alpha / spacing**3)
    return 2.0 / omega if omega > 0 else math.inf


def cfl_dt_bound(length: float, speed: float, courant: float = CFL) -> float:
    return courant * length / speed if speed > 0 else math.inf


def rotation_dt_bound(omega_max: float, tol: float = TURN_DRIFT) -> float:
    return (4.0 * tol / math.pi) ** (1.0 / 3.0) / omega_max if omega_max > 0 else math.inf


def _eddy_omega_max(eddies) -> float:
    return max([abs(eddies.omega_max)] + [abs(e.omega) for e in eddies.fixed])


def _eddy_radius_min(eddies) -> float:
    return min([eddies.radius_min] + [e.radius for e in eddies.fixed])


def scene_bounds(scene, speed: float | None = None, dt: float | None = None) -> Bounds:
    """Every bound that applies to `scene`'s models, at |v|max = `speed` (default: the scene's
    characteristic speed) and step `dt` (default: the scene's)."""
    u = characteristic_speed(scene) if speed is None else float(speed)
    water = scene.water
    step = dt if dt is not None else (water.dt if water is not None else scene.dt)
    limits: dict[str, float] = {}
    beta_fill = None
    if water is not None:
        limits["water CFL"] = cfl_dt_bound(water.spacing, u)
        if getattr(water, "method", "paper") == "paper":
            limits["rule (a)"] = pressure_dt_bound(water.alpha, water.spacing, water.pressure_reach, water.dimension)
            beta_fill = water.beta
    for model in ("smoke", "fire"):
        params = scene.models_params.get(model)
        if params is not None:
            limits[f"{model} CFL"] = cfl_dt_bound(_eddy_radius_min(params.eddies), u)
            limits[f"{model} eddies"] = rotation_dt_bound(_eddy_omega_max(params.eddies))
    return Bounds(dt=step, limits=limits, beta_fill=beta_fill)
