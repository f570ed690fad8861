"""Re-laying water at a new spacing mid-run: the same body of water, as particles of another size.

The water's volume is the union of balls of radius r = max(h_old, h_new) around its particles
(h_old alone would hold too few points of a coarser lattice), clipped to the domain and kept
`skin * h_new` outside every obstacle, as `water.init_water` fills a block. That volume is filled
with the lattice of spacing h_new aligned to the domain (the lattice `water.lattice_points` lays
in the domain's box). Each new particle gets the mean velocity of the old ones within
q = max(R_old, r) of it, weighted by the paper's w(d) = exp(-gamma d / q) (rule (c)'s weight).

A ball's cap reaches about half a spacing past the water's surface, so the lattice holds more
points than the water has volume for; the count is then set to

    N_new = round(N_old (h_old / h_new)^D)

by keeping the N_new lattice points nearest to an old particle (the surface's outer shell goes).
So what is kept, and how well:
  volume    N h^D, to the rounding of one count: |N_new h_new^D - N_old h_old^D| <= h_new^D / 2;
  momentum  sum_i v_i h^D, exactly (to round-off): after the weighted means, every new particle's
            velocity is shifted by the same dv = (P_old - P_new) / (N_new h_new^D).
A fluid at rest stays exactly at rest (every mean is of zeros, dv = 0). A uniform flow u comes out
as u N_old h_old^D / (N_new h_new^D): u to within the volume's rounding, 1 / (2 N_new) relative.

The new particles sit on the rest lattice (fill S = 1), so water that rested compressed (the
paper's forms hold a column up by compression) springs back by its compression. Where the relay
cannot be done well it refuses with RelayRefused, and the caller restarts the scene instead:
too few particles to stand for a volume (under MIN_PARTICLES before or after), water the
lattice of h_new cannot hold N_new points of within FILL_GROWTH^FILL_TRIES times the ball radius
(water compressed far past its rest lattice: N_old h_old^D is more volume than it occupies), or
more particles than the budget. A spray of drops re-lays (each drop's volume is kept, as a few
particles of h_new or fewer), but what it shows then is a new spray.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from .domain import Domain
from .particles import append_rows, keep_rows
from .water import WaterParams, WaterState

# fewer particles before or after are drops, not a volume (a block 4 spacings a side in 3D: under
# it most particles are surface, and the trim, not the water, decides the shape): restart instead
MIN_PARTICLES = 64
RELAID_ROWS = {"positions", "velocities", "ids", "fill", "clearance"}  # WaterState.ROWS, each re-laid below
# the fill's ball radius grows by FILL_GROWTH this many times (to 3x) before the relay gives up: water
# that rests compressed (the density form's S up to 1.1) or fills a tank's width that is not a whole
# number of new spacings (5 layers of 1 cm in the 5 cm dam-break tank, still 5 of 8.4 mm) needs room
# beyond its old envelope to keep its volume
FILL_TRIES = 5
FILL_GROWTH = 1.25


class RelayRefused(ValueError):
    """The water cannot be re-laid well at the new spacing (the message says why): restart the scene."""


def relaid_count(count: int, old_spacing: float, new_spacing: float, dimension: int) -> int:
    """N_new = round(N_old (h_old / h_new)^D): the count that keeps the volume N h^D."""
    return int(round(count * (old_spacing / new_spacing) ** dimension))


def relay_water(state: WaterState, params: WaterParams, new_spacing: float, domain: Domain, obstacles=None,
                budget: int | None = None) -> WaterState:
    """`state` (laid at params.spacing) re-laid at `new_spacing`, as a new WaterState (the module
    docstring says what is conserved); `state` is left as it was. Raises RelayRefused."""
    if set(WaterState.ROWS) != RELAID_ROWS:  # a row this module does not know how to carry
        raise RelayRefused(f"relay: the water's rows {sorted(WaterState.ROWS)} are not the ones it re-lays "
                           f"{sorted(RELAID_ROWS)}; restart the scene at the new spacing")
    h0, h1, dim = float(params.spacing), float(new_spacing), params.dimension
    if not (math.isfinite(h1) and h1 > 0):
        raise RelayRefused(f"relay: the new spacing {new_spacing!r} is not a positive length")
    n0 = state.count
    target = relaid_count(n0, h0, h1, dim)
    if min(n0, target) < MIN_PARTICLES:
        raise RelayRefused(f"relay: {n0} particles at h = {h0:.4g} m would be {target} at h = {h1:.4g} m, under "
                           f"{MIN_PARTICLES}: too few to stand for a volume; restart the scene at the new spacing")
    if budget is not None and target > budget:
        raise RelayRefused(f"relay: {target} particles at h = {h1:.4g} m, over the budget of {budget}; "
                           "restart the scene at the new spacing")
    x0, v0 = state.positions, state.velocities
    old = cKDTree(x0)
    radius = max(h0, h1)
    for _ in range(FILL_TRIES + 1):
        points, distance = _fill(old, x0, radius, h1, domain, obstacles, params.skin * h1)
        if len(points) >= target:
            break
        radius *= FILL_GROWTH
    else:
        raise RelayRefused(f"relay: the water's volume holds {len(points)} points of the lattice of h = {h1:.4g} m, "
                           f"under the {target} that keep its volume (water compressed past its rest lattice); "
                           "restart the scene at the new spacing")
    nearest = np.argsort(distance, kind="stable")[:target]
    points = points[np.sort(nearest)]  # the lattice's own order, for a deterministic layout
    v1 = _weighted_means(cKDTree(points), old, v0, max(params.radius, radius), params.gamma, len(points))
    momentum_old = v0.sum(axis=0) * h0**dim
    v1 += (momentum_old - v1.sum(axis=0) * h1**dim) / (target * h1**dim)

    out = state.copy()
    keep_rows(out, slice(0, 0))
    # ids: new, unique, in order of birth (append_rows); fill S = 1, the rest lattice's
    append_rows(out, positions=points, velocities=v1, fill=np.ones(target), clearance=np.full(target, -1.0))
    out.emit_phase = state.emit_phase * (h1 / h0)  # each emitter's share of its next layer, kept
    out.emitted = state.emitted + target  # the ledger: the old particles removed, the new ones born
    out.removed = state.removed + n0
    out.image_skin = None  # PBF's image list is rebuilt for the new kernel
    return out


def _fill(old: cKDTree, x0: np.ndarray, radius: float, spacing: float, domain: Domain, obstacles,
          skin: float) -> tuple[np.ndarray, np.ndarray]:
    """The points of the domain's lattice of `spacing` within `radius` of an old particle and `skin`
    outside every obstacle, with their distances to the nearest old particle."""
    lower = np.maximum(np.asarray(domain.lower, float), x0.min(axis=0) - radius)
    upper = np.minimum(np.asarray(domain.upper, float), x0.max(axis=0) + radius)
    lattice = _domain_lattice(domain, spacing, lower, upper)
    distance, _ = old.query(lattice, k=1, distance_upper_bound=radius)
    inside = np.isfinite(distance)
    lattice, distance = lattice[inside], distance[inside]
    if obstacles is not None and len(obstacles) and len(lattice):
        clear = obstacles.signed_distance(lattice) >= skin
        lattice, distance = lattice[clear], distance[clear]
    return np.ascontiguousarray(lattice), distance


def _domain_lattice(domain: Domain, spacing: float, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The points of lattice_points(domain's box, spacing) inside [lower, upper], built only there
    (the whole domain's lattice is never built)."""
    axes = []
    for d, (lo, hi) in enumerate(zip(domain.lower, domain.upper)):
        n = int(math.floor((hi - lo) / spacing + 1e-9))
        first = lo + 0.5 * spacing + 0.5 * ((hi - lo) - n * spacing)  # as lattice_points centres it
        k0 = max(0, int(math.floor((lower[d] - first) / spacing)))
        k1 = min(n - 1, int(math.ceil((upper[d] - first) / spacing)))
        axes.append(first + np.arange(k0, k1 + 1) * spacing)
    if any(len(a) == 0 for a in axes):
        return np.zeros((0, len(axes)))
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack(grids, axis=-1).reshape(-1, len(axes)).astype(np.float64)


def _weighted_means(new: cKDTree, old: cKDTree, v0: np.ndarray, reach: float, gamma: float, count: int) -> np.ndarray:
    """Each new point's mean of the old velocities within `reach`, weighted by exp(-gamma d / reach).
    Every new point lies within `reach` of an old particle (the fill's ball radius is at most it)."""
    pairs = new.sparse_distance_matrix(old, reach, output_type="ndarray")
    w = np.exp(-gamma * pairs["v"] / reach)
    total = np.bincount(pairs["i"], weights=w, minlength=count)
    out = np.empty((count, v0.shape[1]))
    for d in range(v0.shape[1]):
        out[:, d] = np.bincount(pairs["i"], weights=w * v0[pairs["j"], d], minlength=count) / total
    return out
