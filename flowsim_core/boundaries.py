"""Rule (d) for every model: the domain's walls, then the obstacles.

Water, smoke, fire and the free eddies' centres all collide the same way, after their move:

  walls      domain.collide_walls reflects the new positions off the box's wall faces (normal
             speed times the restitution) and flags those beyond an open face: they have left the
             domain and the caller removes them
  obstacles  ObstacleSet.collide traces each particle's whole path, from its old position to the
             new one, so that none is tunnelled through a thin wall and none ends inside; that is
             the obstacles' guarantee, which is why they go last
"""

from __future__ import annotations

import numpy as np

from .domain import Domain, collide_walls


def collide(domain: Domain, obstacles, x_old: np.ndarray, x_new: np.ndarray, v: np.ndarray, skin: float,
            restitution: float) -> tuple[np.ndarray, int]:
    """Walls, then obstacles, in place on x_new and v ((N, D) float64, m and m/s).

    x_old: (N, D) the positions before the move (the start of each path). skin: m kept between a
    particle and any surface. Returns (left: (N,) bool, beyond an open face; hits: the obstacle
    collisions). `obstacles` may be None or empty.
    """
    lower, upper, open_mask = domain.arrays()
    left = np.zeros(len(x_new), dtype=np.bool_)
    collide_walls(x_new, v, lower, upper, open_mask, restitution, skin, left)
    hits = 0
    if obstacles is not None and len(obstacles):
        hits = int(obstacles.collide(x_old, x_new, v, skin, restitution))
    return left, hits
