"""Which eddies move a smoke or a flame: the 2D eddies (eddies.py, Rankine vortices) or, in a 3D
scene, vortex rings (rings.py), told apart by their parameters. Both lives answer the same three
calls, so the smoke and the fire step either without naming it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from . import eddies, rings
from .eddy_field import build_field as build_eddy_field
from .ring_params import RingParams


@dataclass(frozen=True)
class EddyLife:
    """init(params, domain, rng, obstacles) -> state; field(state, params) -> a snapshot with
    `velocity(points)` and `kernel_args()`; step(state, params, dt, rng, domain, obstacles, field)."""

    init: Callable
    field: Callable
    step: Callable


PLANE_EDDIES = EddyLife(eddies.init_eddies, build_eddy_field, eddies.step_eddies)
VORTEX_RINGS = EddyLife(rings.init_rings, rings.build_field, rings.step_rings)


def life_of(params) -> EddyLife:
    """The life of the eddies these parameters describe."""
    return VORTEX_RINGS if isinstance(params, RingParams) else PLANE_EDDIES
