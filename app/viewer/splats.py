"""3D smoke and fire as Gaussian splats, 3D eddies (vortex rings) as line loops: plain numpy, no viser.

Splats. A particle is drawn as an isotropic Gaussian of standard deviation `base_size` (m). More
particles than the budget are merged cell by cell on a grid whose cell side h grows by 2^(1/3)
(a bisection over that ladder, from the mean spacing to a side that fits the particles' box in
the budget: log2 of the ladder's length tries, about 6, each O(N)) until the cells they occupy
fit the budget. A merged splat sits at its cell's density-weighted centroid and carries the cell's
total density (the total is kept to round-off), and its variance is the cell's: the
density-weighted spread of its particles about the centroid (their mean square distance over 3,
as one isotropic Gaussian) plus the particles' own variance, never below (KH h)^2 so that the
cells' lattice blurs into a continuous cloud (Gaussians at spacing h blend without ripples from a
standard deviation of about h/2).

Opacity. A splat is a column of smoke: its optical depth at the centre grows with the smoke over
its area, tau = k m / (m_ref (sigma / sigma_ref)^2), k chosen so that a splat of the reference
amount m_ref and size sigma_ref has the opacity `reference_opacity`; alpha = 1 - exp(-tau). So
merging n particles into one splat of the same size composites as the n did (1 - (1 - a)^n), and
a splat spread over a larger area is fainter in proportion.

The browser's buffer. viser's splat node (`add_gaussian_splats`) holds one (K, 8) uint32 buffer of
32 bytes a splat (centre as 3 float32, a reserved word, the covariance's upper triangle as 6
float16, RGBA as 4 uint8), and assigning `handle.buffer` sends it whole in one message and keeps
the node. A buffer of another size rebuilds the node's textures in the browser (a flicker), so
`SplatBuffer` has a fixed size, the budget, and the splats it does not use have opacity 0 (the
browser's shader drops them). That shader also drops a splat whose opacity times its footprint
on the screen is small (alpha det(cov_px + 0.3) < 0.25, in pixels): a fresh smoke particle under
about 1.5 px across, seen from far off, is not drawn.

Rings. `ring_loops` draws each ring as a closed loop of segments, coloured by sense as the 2D
eddies are (drawing.eddy_segments): red where the ring's impulse, its circulation times its
vector area (the way a ring travels), points along the scene's ring axis (`axis` of its eddies'
table: the way its rings are born to travel with positive circulation), blue where it points
against it, paler as its strength is lower; fixed rings black, with spokes across them (the 2D
eddies' hatching).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .drawing import EDDY_CCW, EDDY_CW, EDDY_FIXED

GROWTH = 2.0 ** (1.0 / 3.0)  # a try's cell side over the one before: each halves the cell count
KH = 0.45  # a merged splat's standard deviation is at least KH x its cell's side
SPOKES = 3  # diameters drawn across a fixed ring
SMOKE_RGB = (118, 122, 130)  # smoke: a blue-grey that reads on the viewer's white background
SLICE_RGB = (20, 60, 150)  # the 3D smoke's density slice: a deep blue, apart from the smoke's grey
SMOKE_SIZE = 0.8  # a smoke particle's standard deviation over its repulsion radius R (its neighbours' reach)
FIRE_SIZE = 0.5  # a fire particle's over its perception radius R
SMOKE_OPACITY = 0.035  # a fresh smoke particle's (particle_density), alone at its own size
FIRE_OPACITY = 0.4  # a fire particle's, alone at its own size
SMOKE_SHARE = 2.0 / 3.0  # of the budget, where smoke and fire share it (a flame's smoke spreads wider)


class Splats(NamedTuple):
    """Splats as drawn: centres (K, 3), amount (K,) and size (K,) (a standard deviation, m), and
    colours (K, 3) uint8 (the amount-weighted mean of the particles' colours, where given)."""

    centres: np.ndarray
    amount: np.ndarray
    size: np.ndarray
    colours: np.ndarray | None = None


def split_budget(budget: int, smoke: bool, fire: bool) -> tuple[int, int]:
    """The splats a frame for the smoke and for the fire out of `budget`: all of it to a layer alone,
    SMOKE_SHARE of it to the smoke where both are shown."""
    budget = max(int(budget), 2)
    if smoke and fire:
        share = int(budget * SMOKE_SHARE)
        return share, budget - share
    return budget, budget


def splat_sizes(scene) -> tuple[float, float]:
    """A particle's splat size (standard deviation, m) for the smoke and the fire of `scene` (0 for
    a model it does not run)."""
    smoke = scene.models_params.get("smoke")
    fire = scene.models_params.get("fire")
    return (SMOKE_SIZE * smoke.repulsion_radius if smoke is not None else 0.0,
            FIRE_SIZE * fire.radius if fire is not None else 0.0)


def layer_opacity(layer: str, splats: Splats, scene) -> np.ndarray:
    """The opacity of the `layer` ("smoke" or "fire") splats of `scene`: a particle of its fresh
    amount at its own size has SMOKE_OPACITY (FIRE_OPACITY), a splat more as it carries more."""
    smoke_size, fire_size = splat_sizes(scene)
    if layer == "smoke":
        params = scene.models_params["smoke"]
        return opacity(splats.amount, splats.size, params.particle_density, smoke_size, SMOKE_OPACITY)
    return opacity(splats.amount, splats.size, 1.0, fire_size, FIRE_OPACITY)


def merge_to_budget(positions, density, budget: int, base_size: float = 0.0, colours=None) -> Splats:
    """The particles at `positions` (N, 3) carrying `density` (N,) (>= 0), as at most `budget`
    splats (float32): one a particle when they fit, else merged cell by cell (the module's
    docstring). Particles with no density or a position that is not finite draw nothing.
    `colours` (N, 3) uint8: averaged by density into each splat."""
    budget = max(int(budget), 1)
    x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    m = np.asarray(density, dtype=np.float64).reshape(-1)
    keep = (m > 0) & np.isfinite(m + x[:, 0] + x[:, 1] + x[:, 2])  # a sum with an inf or a NaN is not finite
    if not keep.all():
        x, m = x[keep], m[keep]
        colours = None if colours is None else np.asarray(colours)[keep]
    base = max(float(base_size), 0.0)
    if len(m) <= budget:
        rgb = None if colours is None else np.asarray(colours, dtype=np.uint8).reshape(-1, 3).copy()
        return Splats(x.astype(np.float32), m.astype(np.float32), np.full(len(m), base, np.float32), rgb)
    lo = x.min(axis=0)
    cell, _, cell_of = _cells_within(x - lo, budget)
    k = int(cell_of.max()) + 1
    total = np.bincount(cell_of, m, minlength=k)
    w = m / total[cell_of]  # each particle's share of its cell
    centres = np.stack([np.bincount(cell_of, w * x[:, a], minlength=k) for a in range(3)], axis=1)
    d = x - centres[cell_of]  # about the centroid itself: no difference of large squares
    spread = np.bincount(cell_of, w * np.einsum("ij,ij->i", d, d), minlength=k) / 3.0
    size = np.sqrt(np.maximum(spread + base * base, (KH * cell) ** 2))
    rgb = None
    if colours is not None:
        c = np.asarray(colours, dtype=np.float64).reshape(-1, 3)
        rgb = np.stack([np.bincount(cell_of, w * c[:, a], minlength=k) for a in range(3)], axis=1)
        rgb = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    return Splats(centres.astype(np.float32), total.astype(np.float32), size.astype(np.float32), rgb)


def _cells_within(u: np.ndarray, budget: int) -> tuple[float, np.ndarray, np.ndarray]:
    """The smallest cell side on the ladder h0 GROWTH^j whose occupied cells number at most `budget`
    (found by bisection, the cell count falling as h grows), each particle's cell key and each
    particle's cell numbered 0 .. K-1 in key order; `u` (N, 3) the positions from their lower
    corner (>= 0)."""
    extent = u.max(axis=0)
    longest = float(extent.max())
    if longest <= 0:  # every particle at one point: one cell, of no extent
        return 0.0, np.zeros(len(u), np.int64), np.zeros(len(u), np.int64)
    # h0, the finest side tried: the mean spacing were the particles spread evenly over their box
    # (a flat or thin box counted a thousandth of its longest side thick)
    volume = float(np.prod(np.maximum(extent, 1e-3 * longest)))
    h0 = (volume / len(u)) ** (1.0 / 3.0)
    # a side at which the box itself has at most `budget` cells: m per axis, with m^3 <= budget
    per_axis = max(int(math.floor(budget ** (1.0 / 3.0) + 1e-9)), 1)
    h_fit = longest / (per_axis - 0.5) if per_axis > 1 else 2.0 * longest
    top = max(int(math.ceil(3.0 * math.log2(max(h_fit / h0, 1.0)))), 0)
    low, high = 0, top  # ladder indices: `high` always fits
    best = None
    while low <= high:
        j = (low + high) // 2
        h = h0 * GROWTH ** j if j < top else h_fit
        keys, cells = _keys(u, extent, h)
        count, numbering = _occupied(keys, cells)
        if count <= budget:
            best = (h, keys, numbering)
            high = j - 1
        else:
            low = j + 1
    if best is None:  # h_fit holds the box in at most `budget` cells
        keys, cells = _keys(u, extent, h_fit)
        best = (h_fit, keys, _occupied(keys, cells)[1])
    h, keys, numbering = best
    return h, keys, numbering(keys)


def _occupied(keys: np.ndarray, cells: int):
    """How many distinct cells the keys name (of `cells` in all), and a function numbering each
    key's cell 0 .. K-1 in key order: by a count over the cells where they are few (the ladder's
    start keeps them within a few N), by a sort where they are not."""
    if cells <= 16 * len(keys) + 1024:
        number = np.cumsum(np.bincount(keys, minlength=cells) > 0) - 1
        return int(number[-1]) + 1, lambda k: number[k]
    occupied, cell_of = np.unique(keys, return_inverse=True)
    return len(occupied), lambda k: cell_of.reshape(-1)


def _keys(u: np.ndarray, extent: np.ndarray, h: float) -> tuple[np.ndarray, int]:
    """Each particle's cell (u >= 0: truncation is the floor) numbered along x, then y, then z, and
    the number of cells of the box."""
    index = (u * (1.0 / h)).astype(np.int64)
    n = (extent * (1.0 / h)).astype(np.int64) + 1
    return index[:, 0] + int(n[0]) * (index[:, 1] + int(n[1]) * index[:, 2]), int(n[0] * n[1] * n[2])


def opacity(amount, size, reference_amount: float, reference_size: float, reference_opacity: float) -> np.ndarray:
    """(K,) float32 in [0, 1): 1 - exp(-tau), the optical depth tau growing with the amount over the
    splat's area (the module's docstring); `reference_opacity` for the reference amount and size."""
    k = -math.log1p(-min(max(float(reference_opacity), 0.0), 1.0 - 1e-6))
    area = np.maximum(np.asarray(size, dtype=np.float64) / max(float(reference_size), 1e-12), 1e-6) ** 2
    tau = k * np.asarray(amount, dtype=np.float64) / max(float(reference_amount), 1e-300) / area
    return (-np.expm1(-np.maximum(tau, 0.0))).astype(np.float32)


class SplatBuffer:
    """A fixed-size splat buffer in viser's layout ((budget, 8) uint32, 32 bytes a splat), refilled
    each frame: the first K rows hold the splats, the rest have opacity 0."""

    def __init__(self, budget: int):
        self.budget = max(int(budget), 1)
        self.buffer = np.zeros((self.budget, 8), np.uint32)
        self.count = 0

    def fill(self, centres, size, rgb, alpha) -> np.ndarray:
        """Write K <= budget splats: centres (K, 3) m, size (K,) standard deviations m, rgb (K, 3)
        or (3,) uint8, alpha (K,) in [0, 1]. Returns the buffer (the same array each time)."""
        k = len(centres)
        if k > self.budget:
            raise ValueError(f"{k} splats exceed the buffer's {self.budget}")
        b = self.buffer
        b[:k, 0:3] = np.ascontiguousarray(centres, dtype=np.float32).view(np.uint32)
        b[k:, 0:3] = 0
        b[:, 3] = 0
        cov = b[:, 4:7].view(np.uint16)  # the upper triangle xx, xy, xz, yy, yz, zz as float16 bits
        var = (np.asarray(size, dtype=np.float32) ** 2).astype(np.float16).view(np.uint16)
        cov[:] = 0
        cov[:k, 0] = cov[:k, 3] = cov[:k, 5] = var
        rgba = b[:, 7:8].view(np.uint8).reshape(-1, 4)
        rgba[:k, :3] = np.asarray(rgb, dtype=np.uint8)
        rgba[:k, 3] = np.clip(np.rint(255.0 * np.asarray(alpha, dtype=np.float32)), 0, 255).astype(np.uint8)
        rgba[k:] = 0
        self.count = k
        return b


def ring_axis(sim) -> tuple[float, float, float]:
    """The ring axis of the eddies `sim` shows (`axis` of the table whose rings they are); +z where
    none is found."""
    for name, params in sim.scene.models_params.items():
        state = getattr(sim, name, None)
        axis = getattr(getattr(params, "eddies", None), "axis", None)
        if state is not None and axis is not None and getattr(state, "eddies", None) is sim.eddies:
            return tuple(float(a) for a in axis)
    return (0.0, 0.0, 1.0)


def ring_loops(nodes, ring_start, gamma, fixed, strength=None, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Every ring as a closed loop: (S, 2, 3) float32 segments (ring r's nodes
    nodes[ring_start[r]:ring_start[r + 1]], the last joined to the first) and (S, 2, 3) uint8
    colours, by sense (the module's docstring) with `up` the scene's ring axis; fixed rings
    black, with SPOKES diameters across."""
    y = np.asarray(nodes, dtype=np.float64).reshape(-1, 3)
    start = np.asarray(ring_start, dtype=np.int64).reshape(-1)
    g = np.asarray(gamma, dtype=np.float64).reshape(-1)
    f = np.asarray(fixed, dtype=bool).reshape(-1)
    r = len(start) - 1
    s = np.ones(r) if strength is None else np.clip(np.asarray(strength, dtype=np.float64).reshape(-1), 0, 1)
    if r <= 0 or start[-1] == 0:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    count = np.diff(start)
    ring_of = np.repeat(np.arange(r), count)
    following = np.arange(len(y)) + 1
    ends = start[1:][count > 0] - 1
    following[ends] = start[:-1][count > 0]  # each ring's last node joins its first
    a, b = y, y[following]
    # vector area 1/2 sum y_i x y_(i+1); the impulse is gamma times it
    cross = np.cross(a, b)
    area = np.stack([np.bincount(ring_of, cross[:, c], minlength=r) for c in range(3)], axis=1) * 0.5
    along = g * (area @ np.asarray(up, dtype=np.float64))
    colour = np.where((along >= 0)[:, None], EDDY_CCW, EDDY_CW).astype(np.float64)
    colour = (255.0 - (255.0 - colour) * (0.3 + 0.7 * s[:, None])).astype(np.uint8)  # toward white, as in 2D
    colour[f] = EDDY_FIXED
    segs = [np.stack([a, b], axis=1)]
    cols = [colour[ring_of]]
    spokes = [(start[q] + (j * count[q]) // (2 * SPOKES), start[q] + (j * count[q]) // (2 * SPOKES) + count[q] // 2)
              for q in np.flatnonzero(f & (count >= 4)) for j in range(SPOKES)]
    if spokes:
        i, k = np.array(spokes).T
        segs.append(np.stack([y[i], y[k]], axis=1))
        cols.append(np.repeat(EDDY_FIXED[None], len(spokes), axis=0))
    out = np.concatenate(segs).astype(np.float32)
    return out, np.repeat(np.concatenate(cols)[:, None, :], 2, axis=1)
