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

With obstacles, each particle meets all three in turn within one parallel pass (obstacles/field.py,
collide_kernel): no serial pass over the walls, and none over the strays' gathered rows.
"""

from __future__ import annotations

import numpy as np

from .domain import Domain, collide_walls

STRAY_PASSES = 4  # walls-then-obstacles passes for a stray; a corner's bounces settle in one or two


def collide(domain: Domain, obstacles, x_old: np.ndarray, x_new: np.ndarray, v: np.ndarray, skin: float,
            restitution: float, clearance: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Walls, then obstacles, then the strays (module docstring), in place on x_new and v ((N, D)
    float64, m and m/s): one pass over the particles (ObstacleSet.collide_flags, each particle's
    walls, obstacles and strays in turn).

    x_old: (N, D) the positions before the move (the start of each path). skin: m kept between a
    particle and any surface. clearance: None, or the obstacles' per-particle bound carried from
    one call to the next (ObstacleSet.collide_flags). Returns (left: (N,) bool, beyond an open face;
    hits: the obstacle collisions, counted in the first pass). `obstacles` may be None or empty.
    """
    lower, upper, open_mask = domain.arrays()
    left = np.zeros(len(x_new), dtype=np.bool_)
    if obstacles is None or not len(obstacles):
        collide_walls(x_new, v, lower, upper, open_mask, restitution, skin, left)
        return left, 0
    hit = obstacles.collide_flags(x_old, x_new, v, skin, restitution, clearance,
                                  walls=(lower, upper, open_mask, skin, STRAY_PASSES, left))
    return left, int(np.count_nonzero(hit))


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
