"""The simulation box: walls reflect (rule (d)), open faces let particles leave (a sink).

Faces are named "x-", "x+", "y-", "y+", "z-", "z+". A wall face reflects a particle that crosses it
(the normal velocity component flips, scaled by the restitution e); a particle that crosses an open
face has left the domain and is removed by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .params import MAX_COORDINATE, ParamError, Spec, check_box

FACES = ("x-", "x+", "y-", "y+", "z-", "z+")
MIN_EXTENT = 1e-6  # m: the thinnest box (a particle spacing's lower bound, water.spacing)

DOMAIN_SPECS = {
    "lower": Spec("vector", "m", "lower corner of the simulation box", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "upper": Spec("vector", "m", "upper corner of the simulation box", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "open": Spec("list", "", "faces particles may leave through (the others are walls)", default=(), choices=FACES),
}


@dataclass(frozen=True)
class Domain:
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    open: tuple[str, ...] = ()

    @staticmethod
    def from_table(raw: dict, dimension: int) -> Domain:
        v = check_box("domain", raw, DOMAIN_SPECS, dimension)
        if min(hi - lo for lo, hi in zip(v["lower"], v["upper"])) < MIN_EXTENT:
            raise ParamError(f"domain: upper {v['upper']} must exceed lower {v['lower']} by {MIN_EXTENT} m on every axis")
        for face in v["open"]:
            if "xyz".index(face[0]) >= dimension:
                raise ParamError(f"domain.open: face {face!r} does not exist in a {dimension}D scene")
        return Domain(v["lower"], v["upper"], v["open"])

    @property
    def dimension(self) -> int:
        return len(self.lower)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lower (D,), upper (D,), open_mask (D, 2) bool: [axis, 0] lower face, [axis, 1] upper)."""
        mask = np.zeros((self.dimension, 2), dtype=np.bool_)
        for face in self.open:
            mask["xyz".index(face[0]), 0 if face[1] == "-" else 1] = True
        return np.array(self.lower, dtype=np.float64), np.array(self.upper, dtype=np.float64), mask


@numba.njit(cache=True, nogil=True)  # a few operations a particle: on the calling thread (jit.py)
def collide_walls(x, v, lower, upper, open_mask, restitution, skin, left):
    """Reflect particles off the wall faces; flag in `left` those beyond an open face.

    A particle is kept at least `skin` inside each wall. The mirror image of the overshoot is exact
    reflection for a plane; a step long enough to cross the box twice is clamped to the skin.
    """
    for i in range(x.shape[0]):
        if wall_row(x, v, i, lower, upper, open_mask, restitution, skin):
            left[i] = True


@numba.njit(inline="always", cache=True, nogil=True)
def wall_row(x, v, i, lower, upper, open_mask, restitution, skin):
    """collide_walls for row i, in place; returns whether it lies beyond an open face."""
    gone = False
    for d in range(x.shape[1]):
        lo = lower[d] + skin
        hi = upper[d] - skin
        if x[i, d] < lower[d] and open_mask[d, 0]:
            gone = True
        elif x[i, d] > upper[d] and open_mask[d, 1]:
            gone = True
        elif x[i, d] < lo and not open_mask[d, 0]:
            x[i, d] = min(lo + restitution * (lo - x[i, d]), hi)
            if v[i, d] < 0.0:
                v[i, d] = -restitution * v[i, d]
        elif x[i, d] > hi and not open_mask[d, 1]:
            x[i, d] = max(hi - restitution * (x[i, d] - hi), lo)
            if v[i, d] > 0.0:
                v[i, d] = -restitution * v[i, d]
    return gone


@numba.njit(inline="always", cache=True, nogil=True)
def wall_stray(x, i, lower, upper, open_mask, skin):
    """(beyond an open face, within `skin` of a wall face or beyond it) for row i: whether
    collide_walls would flag it, and whether it would move it."""
    gone = False
    near = False
    for d in range(x.shape[1]):
        if (x[i, d] < lower[d] and open_mask[d, 0]) or (x[i, d] > upper[d] and open_mask[d, 1]):
            gone = True
        if (x[i, d] < lower[d] + skin and not open_mask[d, 0]) or (x[i, d] > upper[d] - skin and not open_mask[d, 1]):
            near = True
    return gone, near


@numba.njit(inline="always", cache=True, nogil=True)
def in_box(x, i, lo, hi):
    """x[i] lies in the box lo..hi (faces included)."""
    for d in range(x.shape[1]):
        if not (lo[d] <= x[i, d] <= hi[d]):
            return False
    return True


@numba.njit(cache=True, nogil=True)  # a few operations a particle: on the calling thread (jit.py)
def in_boxes(x, lower, upper, out):
    """out[i] |= x[i] lies in one of the boxes (lower (B, D), upper (B, D), faces included)."""
    for i in range(x.shape[0]):
        for b in range(lower.shape[0]):
            if in_box(x, i, lower[b], upper[b]):
                out[i] = True
