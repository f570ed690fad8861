"""Rule (d) for every model: the domain's walls, then the obstacles, then the walls again for the few
an obstacle bounced out of the box.

Water, smoke, fire and the free eddies' centres all collide the same way, after their move:

  walls      domain.collide_walls reflects the new positions off the box's wall faces (normal
             speed times the restitution) and flags those beyond an open face: they have left the
             domain and the caller removes them
  obstacles  ObstacleSet.collide traces each particle's whole path, from its old position to the
             new one, so that none is tunnelled through a thin wall and none ends inside; that is
             the obstacles' guarantee, which is why they go last
  strays     a particle bounced off an obstacle near a wall (a corner) can end beyond that wall:
             for those alone, walls and then obstacles again (the path traced afresh from the old
             position, so the obstacles' guarantee holds), at most STRAY_PASSES times; one still
             beyond a wall after that goes back to where its step began (inside the box and clear
             of every obstacle, as the last step left it), keeping its reflected velocity. Where no
             particle strays, nothing changes: the extra cost is one check of the rows the
             obstacles moved
"""

from __future__ import annotations

import numba
import numpy as np

from .domain import Domain, collide_walls
from .jit import JIT

STRAY_PASSES = 4  # walls-then-obstacles passes for a stray; a corner's bounces settle in one or two


def collide(domain: Domain, obstacles, x_old: np.ndarray, x_new: np.ndarray, v: np.ndarray, skin: float,
            restitution: float, clearance: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Walls, then obstacles, then the strays (module docstring), in place on x_new and v ((N, D)
    float64, m and m/s).

    x_old: (N, D) the positions before the move (the start of each path). skin: m kept between a
    particle and any surface. clearance: None, or the obstacles' per-particle bound carried from
    one call to the next (ObstacleSet.collide_flags). Returns (left: (N,) bool, beyond an open face;
    hits: the obstacle collisions, counted in the first pass). `obstacles` may be None or empty.
    """
    lower, upper, open_mask = domain.arrays()
    left = np.zeros(len(x_new), dtype=np.bool_)
    collide_walls(x_new, v, lower, upper, open_mask, restitution, skin, left)
    hits = 0
    if obstacles is not None and len(obstacles):
        moved = np.flatnonzero(obstacles.collide_flags(x_old, x_new, v, skin, restitution, clearance))
        hits = len(moved)
        if hits:  # only an obstacle's bounce can leave a particle beyond a wall the walls put it inside
            settled = _settle_strays(obstacles, x_old, x_new, v, skin, restitution, lower, upper, open_mask, left, moved)
            if clearance is not None:
                clearance[settled] = 0.0  # moved again after the bound was taken: only d >= skin is known
    return left, hits


def carried_clearance(state, obstacles, skin: float) -> np.ndarray | None:
    """A state's `clearance` row for its step's first collision pass, which carries it on (the
    obstacles' bound, ObstacleSet.collide_flags): as the last step left it, where that was taken
    for these obstacles, their poses and this skin (the state's `clearance_for`), else not known
    (-1). None without obstacles."""
    if obstacles is None or not len(obstacles):
        return None
    key = (obstacles.key(), skin)
    if state.clearance_for != key:
        state.clearance = np.full(state.count, -1.0)
        state.clearance_for = key
    return state.clearance


def strays(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, open_mask: np.ndarray, skin: float,
           left: np.ndarray) -> np.ndarray:
    """Indices of the particles not `left` that collide_walls would move: nearer than `skin` to a
    wall face, or beyond it (a particle beyond an open face has left instead, and is flagged)."""
    out = np.empty(len(x), dtype=np.int64)
    return out[:_strays(x, lower, upper, open_mask, skin, left, out)]


@numba.njit(**JIT)
def _strays(x, lower, upper, open_mask, skin, left, out):
    """strays' one pass (it runs after every step with an obstacle hit): flags in `left`, the
    indices into out[:k]; returns k."""
    k = 0
    for i in range(x.shape[0]):
        near = False
        for d in range(x.shape[1]):
            if (x[i, d] < lower[d] and open_mask[d, 0]) or (x[i, d] > upper[d] and open_mask[d, 1]):
                left[i] = True
            if (x[i, d] < lower[d] + skin and not open_mask[d, 0]) or (x[i, d] > upper[d] - skin and not open_mask[d, 1]):
                near = True
        if near and not left[i]:
            out[k] = i
            k += 1
    return k


def _settle_strays(obstacles, x_old, x_new, v, skin, restitution, lower, upper, open_mask, left, moved) -> np.ndarray:
    """The strays' walls-then-obstacles passes, on gathered copies of their rows (they are few).
    `moved`: the rows the obstacles moved, the only ones the walls' pass may have left to do.
    Returns the rows it moved."""
    flags = left[moved]
    idx = moved[strays(x_new[moved], lower, upper, open_mask, skin, flags)]
    left[moved] |= flags
    settled = idx
    for _ in range(STRAY_PASSES):
        if not len(idx):
            return settled
        xo, xn, vs = x_old[idx].copy(), x_new[idx].copy(), v[idx].copy()
        gone = np.zeros(len(idx), dtype=np.bool_)
        collide_walls(xn, vs, lower, upper, open_mask, restitution, skin, gone)
        obstacles.collide(xo, xn, vs, skin, restitution)  # a few rows: on the calling thread
        x_new[idx], v[idx] = xn, vs
        still = strays(xn, lower, upper, open_mask, skin, gone)  # flags in `gone` those an obstacle sent out
        left[idx] |= gone
        idx = idx[still]
    x_new[idx] = x_old[idx]  # still beyond a wall: back to where the step began, clear of everything
    return settled
