"""The filament field of the 3D smoke and fire (docs/MODEL.md, "The filament field"): wind + vortex rings.

    u(x) = U_wind + sum_r u_r(x)

Each ring r is a closed polygon of nodes y_0 .. y_{M-1} (the last joined back to the first) with
circulation Gamma_r (m^2/s, signed: the right-hand rule of the node order) and core radius delta_r.
Its field is the Rosenhead-Moore law, the curl of a regularised vector potential:

    A_r(x) = Gamma/(4 pi) oint dl / sqrt(|x - y|^2 + delta^2),    u_r = curl A_r.

Each straight segment a -> b is integrated in closed form (no sampling). With r0 = b - a,
r1 = x - a, r2 = x - b, R_i = sqrt(|r_i|^2 + delta^2), D = |r0 x r1|^2 + delta^2 |r0|^2:

    u_seg = Gamma/(4 pi) (r0 x r1) / D [ r0.r1 / R1 - r0.r2 / R2 ]
    A_seg = Gamma/(4 pi) r0/|r0| [ asinh((L - s0)/rho) + asinh(s0/rho) ]

(L = |r0|, s0 = r0.r1 / L the foot of x on the segment's line, rho^2 = D / L^2 = d_perp^2 + delta^2).
A point on a segment's own line gets 0 from it, so the same law gives a ring's self-induced motion
at its nodes.

Cut-off, per ring, on the potential: A_c = T(|x - c_r|) A_r with c_r the ring's centroid and T = 1 up
to reach_r / 2, then 1 - smootherstep in |x - c_r|^2 down to 0 at reach_r (C^2 at both ends), so

    u_c = curl(T A_r) = T u_r + grad T x A_r,

which is the curl of a field, hence exactly divergence-free. Tapering the whole ring (not each
segment) keeps the cancellation between its segments: a ring's A falls as a dipole's, 1/r^2, while
one segment's falls as 1/r. Inside reach/2 the field is the exact closed form; A (the asinh) is
evaluated only in the taper shell; beyond reach a ring adds nothing.

The far model: beyond FAR_FROM sizes (its farthest node from c_r) a ring's potential is its
polygon's dipole, A_far = a x d / |d|^3 per unit Gamma/(4 pi) with d = x - c_r and a the vector area,
blended in from FAR_BLEND sizes by S (1 - smootherstep in |d|^2, as T), so that

    u = curl(T (S A + (1 - S) A_far))

is still a curl (field_at has it term by term). There a point reads none of the ring's segments.

Binning. Rings are few and the query points many (smoke particles), so each ring is registered in
every cell of a 3D grid that its cut-off sphere (centre c_r, radius reach_r) overlaps; a point reads
the rings of its own cell, skips those whose sphere does not hold it, and loops over the segments of
the rest (a ring's segments are contiguous in a table of their constants, `_ring_tables`, read in
SIMD lanes). `RingField.reads` counts the segments a point evaluates: 0 beyond every reach. The
registrations are capped (MAX_REGISTRATIONS): past it the cells double until the list fits, so
memory stays bounded and the field stays exact, only slower.

The field is a snapshot of the rings (`RingField`, built by `build_ring_field`); the rings' life
(birth, motion, resampling) is elsewhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .jit import JIT
from .params import ParamError

# Columns of RingField.ring_data, one row per ring: centroid, Gamma / (4 pi), delta^2, the taper's
# inner and outer radius squared, 1 / (r_cut^2 - r_taper^2); the vector area (the far model's
# dipole, per unit Gamma), the far model's blend radii squared and 1 / (their difference); the
# squared distance from the centroid past which the shell's short series holds (ATANH_SHORT_BELOW).
_CX, _CY, _CZ, _COEF, _DELTA2, _RT2, _RC2, _INVSPAN, _AX_, _AY_, _AZ_, _RB1, _RB2, _INVBLEND, _RSHORT2 = range(15)
_NCOL = 15
# The far model: beyond FAR_FROM ring sizes (its farthest node from its centroid) a ring's potential
# is its dipole's, blended in from FAR_BLEND sizes (module docstring)
FAR_BLEND = 2.5
FAR_FROM = 3.0
# Rows of RingField.segments, one column per segment (segment k of ring r runs from node k to the
# next node of the ring): its ends a and b, r0 = b - a, delta^2 |r0|^2 (1 for a zero-length segment,
# whose terms are then exactly 0), |r0| and 1 / |r0| (0 for a zero-length segment). Stored row-wise
# so that a ring's segments are contiguous in each row and its loop runs in SIMD lanes.
_AX, _AY, _AZ, _BX, _BY, _BZ, _R0X, _R0Y, _R0Z, _DL2, _LEN, _INVLEN = range(12)
_NSEGROW = 12
# Reassociation (the sum over a ring's segments in SIMD lanes, a fixed order per build, so still
# deterministic) and contraction (fused multiply-adds): round-off only. No flag that assumes away
# NaN or infinity, and none that approximates a function.
_FAST = {"reassoc", "contract"}
# The field is spread over the threads from this many points: each point sums the segments of the
# rings round it, often hundreds (a node of chimney-3d reads about 290: 4 us), against some 10 us
# to wake the threads
PARALLEL_FROM = 128
MAX_REGISTRATIONS = 4_000_000  # (cell, ring) pairs a field lists: 32 MB of indices (memory stays capped)
MAX_CELLS_PER_AXIS = 64  # 262,144 cells at most: 2 MB of cell starts


@dataclass
class RingField:
    """u(x) = wind + the tapered filament field of the rings, binned by cell (a snapshot).

    wind:       (3,) float64, m/s
    origin:     (3,) float64, lower corner of the grid, m
    inv_cell:   1 / side of a cell, 1/m
    dims:       (3,) int64, cells along x, y, z (cell index (k dims[1] + j) dims[0] + i)
    cell_start: (C + 1,) int64, the registrations of cell c are cell_rings[cell_start[c]:cell_start[c+1]]
    cell_rings: (G,) int64, the ring of each registration
    nodes:      (M, 3) float64, every ring's nodes, ring r's are nodes[ring_start[r]:ring_start[r+1]]
    segments:   (12, M) float64, the segment table (rows _AX .. _INVLEN): column k is the segment from
                node k to the next node of its ring
    ring_start: (R + 1,) int64
    ring_data:  (R, 15) float64, per ring: centroid (3), Gamma/(4 pi), delta^2, (reach/2)^2, reach^2,
                1/(reach^2 - (reach/2)^2), vector area (3), the far blend's radii squared (2) and
                1/(their difference) (inf, inf, 0 for a ring with no far zone: reach within FAR_FROM
                sizes), and the squared distance from the centroid past which every segment's
                z = L / (R1 + R2) is within ATANH_SHORT_BELOW
    """

    wind: np.ndarray
    origin: np.ndarray
    inv_cell: float
    dims: np.ndarray
    cell_start: np.ndarray
    cell_rings: np.ndarray
    nodes: np.ndarray
    segments: np.ndarray
    ring_start: np.ndarray
    ring_data: np.ndarray

    def kernel_args(self) -> tuple:
        """The arrays and scalars the field kernels (field_at, field_velocity) take, in their order."""
        return (self.wind, self.origin, self.inv_cell, self.dims, self.cell_start, self.cell_rings,
                self.segments, self.ring_start, self.ring_data)

    def velocity(self, points: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """u at points (N, 3) -> (N, 3) m/s; a few points (under PARALLEL_FROM) on the calling thread."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(points) if out is None else out
        kernel = field_velocity if len(points) >= PARALLEL_FROM else field_velocity_serial
        kernel(points, *self.kernel_args(), out)
        return out

    @property
    def registrations(self) -> int:
        return int(self.cell_rings.shape[0])

    def reads(self, points: np.ndarray) -> np.ndarray:
        """(N,) int64: how many segments the lookup of each point evaluates (those of the rings of
        its cell whose cut-off sphere holds it): the field's cost per point, beyond the wind."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(points), dtype=np.int64)
        _reads(points, *self.kernel_args(), out)
        return out


def _checked(nodes, ring_start, gamma, delta, reach, wind):
    """The inputs as contiguous float64/int64 arrays, or a one-line ParamError naming what is wrong."""
    nodes = np.ascontiguousarray(nodes, dtype=np.float64)
    ring_start = np.ascontiguousarray(ring_start, dtype=np.int64)
    gamma, delta, reach = (np.ascontiguousarray(a, dtype=np.float64).reshape(-1) for a in (gamma, delta, reach))
    wind = np.ascontiguousarray(wind, dtype=np.float64).reshape(-1)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise ParamError(f"ring nodes must be an (M, 3) array, got shape {nodes.shape}")
    if wind.shape != (3,) or not np.all(np.isfinite(wind)):
        raise ParamError(f"wind must be 3 finite numbers, got {wind.tolist()[:6]}")
    if ring_start.ndim != 1 or len(ring_start) < 1:
        raise ParamError("ring_start must be a 1D array of R + 1 offsets")
    n_rings = len(ring_start) - 1
    for name, a in (("gamma", gamma), ("delta", delta), ("reach", reach)):
        if a.shape != (n_rings,):
            raise ParamError(f"{name} must have one value per ring ({n_rings}), got {a.shape[0]}")
    if _all_valid(nodes, ring_start, gamma, delta, reach):  # the checks below in one pass, as a step's rings pass
        return nodes, ring_start, gamma, delta, reach, wind
    for name, a in (("gamma", gamma), ("delta", delta), ("reach", reach)):
        if not np.all(np.isfinite(a)):
            raise ParamError(f"{name} of ring {int(np.argmin(np.isfinite(a)))} is not finite")
    if ring_start[0] != 0 or ring_start[-1] != len(nodes):
        raise ParamError(f"ring_start must run from 0 to the node count {len(nodes)}, "
                         f"got {int(ring_start[0])} .. {int(ring_start[-1])}")
    sizes = np.diff(ring_start)
    if np.any(sizes < 3):
        r = int(np.argmax(sizes < 3))
        raise ParamError(f"ring {r} has {int(sizes[r])} nodes (ring_start not increasing by at least 3); "
                         "a closed filament needs 3 or more")
    if not np.all(np.isfinite(nodes)):
        k = int(np.argmax(~np.all(np.isfinite(nodes), axis=1)))
        raise ParamError(f"ring node {k} is not finite: {nodes[k].tolist()}")
    if np.any(delta <= 0.0):
        r = int(np.argmax(delta <= 0.0))
        raise ParamError(f"core radius delta of ring {r} must be > 0 m, got {delta[r]!r}")
    if np.any(reach <= 0.0):
        r = int(np.argmax(reach <= 0.0))
        raise ParamError(f"reach of ring {r} must be > 0 m, got {reach[r]!r}")
    return nodes, ring_start, gamma, delta, reach, wind


def _median(a: np.ndarray) -> float:
    """np.median of a non-empty 1D array, by one partition: np.median took 29 us, an eighth of a build."""
    n = len(a)
    part = np.partition(a, ((n - 1) // 2, n // 2))
    return 0.5 * float(part[(n - 1) // 2] + part[n // 2])


@numba.njit(**JIT)  # four times a clock: the numpy checks took 0.14 ms a call for flame-3d's rings
def _all_valid(nodes, ring_start, gamma, delta, reach):
    """Whether _checked's value checks all pass: ring_start from 0 to the node count by steps of 3
    or more, every node, gamma, delta and reach finite, delta and reach > 0."""
    n_rings = ring_start.shape[0] - 1
    if ring_start[0] != 0 or ring_start[n_rings] != nodes.shape[0]:
        return False
    for r in range(n_rings):
        if ring_start[r + 1] - ring_start[r] < 3:
            return False
        if not (math.isfinite(gamma[r]) and delta[r] > 0.0 and reach[r] > 0.0
                and math.isfinite(delta[r]) and math.isfinite(reach[r])):
            return False
    for k in range(nodes.shape[0]):
        if not (math.isfinite(nodes[k, 0]) and math.isfinite(nodes[k, 1]) and math.isfinite(nodes[k, 2])):
            return False
    return True


def build_ring_field(nodes, ring_start, gamma, delta, reach, wind,
                     max_cells_per_axis: int = MAX_CELLS_PER_AXIS) -> RingField:
    """Bin the rings in a grid over their cut-off spheres; each registers in every cell its sphere meets.

    nodes (M, 3) m; ring_start (R + 1,); gamma (R,) m^2/s; delta, reach (R,) m; wind (3,) m/s.
    Cells are half the median reach (a point then tests few rings whose sphere misses it) but at
    most `max_cells_per_axis` per axis. Points outside the grid are outside every sphere.
    Bad input raises a one-line ParamError (a ValueError).
    """
    nodes, ring_start, gamma, delta, reach, wind = _checked(nodes, ring_start, gamma, delta, reach, wind)
    n_rings = len(ring_start) - 1
    data = np.empty((n_rings, _NCOL))
    if n_rings == 0:
        return RingField(wind, np.zeros(3), 1.0, np.ones(3, dtype=np.int64), np.zeros(2, dtype=np.int64),
                         np.zeros(0, dtype=np.int64), nodes, np.empty((_NSEGROW, 0)), ring_start, data)
    segments = np.empty((_NSEGROW, len(nodes)))
    _ring_tables(nodes, ring_start, gamma, delta, reach, segments, data)
    centre = data[:, _CX:_CZ + 1]
    lo = (centre - reach[:, None]).min(axis=0)
    hi = (centre + reach[:, None]).max(axis=0)
    extent = hi - lo
    # half the median reach: a ring registers in some 4^3 - 5^3 cells (registering each sphere in
    # cells a quarter of the smallest reach cost more than the smoke's move where the reaches differ
    # 3x), and a point tests about twice the rings that hold it, each test a distance
    cell = max(0.5 * _median(reach), float(extent.max()) / max_cells_per_axis)
    # counted before they are listed: past MAX_REGISTRATIONS (many rings with wide spheres) the cells
    # double until the list fits; a point still reads every ring whose sphere holds it
    for _ in range(2 * max_cells_per_axis.bit_length() + 2):
        dims = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
        counts = np.zeros(int(dims[0] * dims[1] * dims[2]) + 1, dtype=np.int64)
        _register(centre, reach, lo, 1.0 / cell, cell, dims, counts, counts, np.zeros(0, dtype=np.int64), True)
        if counts.sum() <= MAX_REGISTRATIONS or dims.max() == 1:
            break
        cell *= 2.0
    cell_start = np.zeros_like(counts)
    np.cumsum(counts[:-1], out=cell_start[1:])
    cell_rings = np.empty(int(cell_start[-1]), dtype=np.int64)
    _register(centre, reach, lo, 1.0 / cell, cell, dims, counts, cell_start, cell_rings, False)
    return RingField(wind, lo, 1.0 / cell, dims, cell_start, cell_rings, nodes, segments, ring_start, data)


@numba.njit(inline="always", **JIT)
def ring_centroid(nodes, s, e):
    """The mean of nodes s .. e - 1 (one ring's centroid c_r)."""
    cx = cy = cz = 0.0
    for k in range(s, e):
        cx += nodes[k, 0]
        cy += nodes[k, 1]
        cz += nodes[k, 2]
    return cx / (e - s), cy / (e - s), cz / (e - s)


@numba.njit(**JIT)
def _ring_tables(nodes, ring_start, gamma, delta, reach, segments, data):
    """The segment table (RingField.segments) and every column of ring_data, one pass per ring.

    Segment k runs from node k to the next node of its ring (the last joins the first): its ends,
    r0 = b - a, delta^2 |r0|^2, |r0| and 1 / |r0| (a zero-length segment: 1, 0, 0, so that its terms
    vanish without a branch). Per ring: the centroid c (the mean of its nodes), Gamma / (4 pi),
    delta^2, the taper's radii (reach / 2, reach) squared and 1 / their difference; the far model's
    vector area a = 1/2 sum (a_k - c) x (b_k - c) (its dipole per unit Gamma, m^2) and blend radii
    squared, (FAR_BLEND size)^2 and (FAR_FROM size)^2, and 1 / their difference, size the farthest
    node from c; a ring whose reach ends within FAR_FROM sizes has no far zone: inf, inf, 0. And the
    short series' radius: every node lies within the size of c, so a point |d| >= size from c has
    R1 + R2 >= 2 sqrt((|d| - size)^2 + delta^2), and z = L / (R1 + R2) <= ATANH_SHORT_BELOW for every
    segment once that is at least the longest L / ATANH_SHORT_BELOW (anywhere if delta alone is)."""
    for r in range(ring_start.shape[0] - 1):
        s, e = ring_start[r], ring_start[r + 1]
        cx, cy, cz = ring_centroid(nodes, s, e)
        d2 = delta[r] * delta[r]
        area_x = area_y = area_z = 0.0
        size2 = 0.0
        l2_max = 0.0
        for k in range(s, e):
            j = k + 1 if k + 1 < e else s
            ax, ay, az = nodes[k, 0], nodes[k, 1], nodes[k, 2]
            bx, by, bz = nodes[j, 0], nodes[j, 1], nodes[j, 2]
            r0x, r0y, r0z = bx - ax, by - ay, bz - az
            l2 = r0x * r0x + r0y * r0y + r0z * r0z
            l2_max = max(l2_max, l2)
            length = math.sqrt(l2)
            segments[_AX, k], segments[_AY, k], segments[_AZ, k] = ax, ay, az
            segments[_BX, k], segments[_BY, k], segments[_BZ, k] = bx, by, bz
            segments[_R0X, k], segments[_R0Y, k], segments[_R0Z, k] = r0x, r0y, r0z
            segments[_DL2, k] = d2 * l2 if l2 > 0.0 else 1.0
            segments[_LEN, k] = length
            segments[_INVLEN, k] = 1.0 / length if l2 > 0.0 else 0.0
            pax, pay, paz = ax - cx, ay - cy, az - cz
            pbx, pby, pbz = bx - cx, by - cy, bz - cz
            area_x += 0.5 * (pay * pbz - paz * pby)
            area_y += 0.5 * (paz * pbx - pax * pbz)
            area_z += 0.5 * (pax * pby - pay * pbx)
            size2 = max(size2, pax * pax + pay * pay + paz * paz)
        rt2 = 0.25 * reach[r] * reach[r]
        data[r, _CX], data[r, _CY], data[r, _CZ] = cx, cy, cz
        data[r, _COEF] = gamma[r] / (4.0 * math.pi)
        data[r, _DELTA2] = d2
        data[r, _RT2] = rt2
        data[r, _RC2] = reach[r] * reach[r]
        data[r, _INVSPAN] = 1.0 / (reach[r] * reach[r] - rt2)
        data[r, _AX_], data[r, _AY_], data[r, _AZ_] = area_x, area_y, area_z
        size = math.sqrt(size2)
        if FAR_FROM * size < reach[r]:
            data[r, _RB1] = (FAR_BLEND * size) ** 2
            data[r, _RB2] = (FAR_FROM * size) ** 2
            data[r, _INVBLEND] = 1.0 / (data[r, _RB2] - data[r, _RB1])
        else:
            data[r, _RB1] = data[r, _RB2] = np.inf
            data[r, _INVBLEND] = 0.0
        gap2 = l2_max / (2.0 * ATANH_SHORT_BELOW) ** 2 - d2  # (|d| - size)^2 needed beyond delta's share
        data[r, _RSHORT2] = (size + math.sqrt(gap2)) ** 2 if gap2 > 0.0 else 0.0


@numba.njit(**JIT)
def _register(centre, reach, origin, inv_cell, cell, dims, counts, cell_start, cell_rings, count_only):
    """Count (count_only) or list the rings of each cell their sphere overlaps, row span by row span.

    Cell (i, j, k) meets the sphere iff dx^2 + dy^2 + dz^2 < rc^2 (the cell's nearest offsets from
    the centre): in layer k and row j that is the cells within sqrt(rc^2 - dy^2 - dz^2) of the
    centre along x. Both ends of a span are rounded outwards: a cell too many costs a distance test.
    """
    fill = cell_start[:-1].copy()
    for r in range(centre.shape[0]):  # serial: rings are few, and the order must be deterministic
        cx, cy, cz = centre[r, 0], centre[r, 1], centre[r, 2]
        rc = reach[r]
        k0 = max(int(np.floor((cz - rc - origin[2]) * inv_cell)), 0)
        k1 = min(int(np.floor((cz + rc - origin[2]) * inv_cell)), dims[2] - 1)
        for k in range(k0, k1 + 1):
            zlo = origin[2] + k * cell
            dz = max(zlo - cz, 0.0, cz - (zlo + cell))
            if dz >= rc:
                continue
            j0 = max(int(np.floor((cy - rc - origin[1]) * inv_cell)), 0)
            j1 = min(int(np.floor((cy + rc - origin[1]) * inv_cell)), dims[1] - 1)
            for j in range(j0, j1 + 1):
                ylo = origin[1] + j * cell
                dy = max(ylo - cy, 0.0, cy - (ylo + cell))
                h2 = rc * rc - dy * dy - dz * dz
                if h2 <= 0.0:
                    continue
                hw = np.sqrt(h2)
                i0 = max(int(np.floor((cx - hw - origin[0]) * inv_cell)), 0)
                i1 = min(int(np.floor((cx + hw - origin[0]) * inv_cell)), dims[0] - 1)
                row = (k * dims[1] + j) * dims[0]
                for i in range(i0, i1 + 1):
                    c = row + i
                    if count_only:
                        counts[c] += 1
                    else:
                        cell_rings[fill[c]] = r
                        fill[c] += 1


@numba.njit(inline="always", **JIT)
def _ring_rows(seg, s, e):
    """Ring s .. e - 1's columns of each row of the segment table: contiguous views indexed from 0,
    so that the loops over them load whole SIMD vectors (an index that may be negative, k in
    range(s, e), would make LLVM wrap it and load lane by lane)."""
    return (seg[_AX, s:e], seg[_AY, s:e], seg[_AZ, s:e], seg[_BX, s:e], seg[_BY, s:e], seg[_BZ, s:e],
            seg[_R0X, s:e], seg[_R0Y, s:e], seg[_R0Z, s:e], seg[_DL2, s:e], seg[_LEN, s:e], seg[_INVLEN, s:e])


@numba.njit(inline="always", **JIT)
def _segment_terms(rows, k, x, y, z, delta2):
    """Segment k of a ring's rows (_ring_rows) at (x, y, z): R1, R2 and its velocity per unit
    Gamma/(4 pi), f (r0 x r1) with f = (r0.r1 / R1 - r0.r2 / R2) / D over one division. Inlined into
    each loop over segments, which LLVM then runs in SIMD lanes; what a loop does not use, it drops."""
    pax, pay, paz, pbx, pby, pbz, p0x, p0y, p0z, pdl2 = rows[:10]
    r0x = p0x[k]
    r0y = p0y[k]
    r0z = p0z[k]
    r1x = x - pax[k]
    r1y = y - pay[k]
    r1z = z - paz[k]
    r2x = x - pbx[k]
    r2y = y - pby[k]
    r2z = z - pbz[k]
    big_r1 = np.sqrt(r1x * r1x + r1y * r1y + r1z * r1z + delta2)
    big_r2 = np.sqrt(r2x * r2x + r2y * r2y + r2z * r2z + delta2)
    cx = r0y * r1z - r0z * r1y
    cy = r0z * r1x - r0x * r1z
    cz = r0x * r1y - r0y * r1x
    d = cx * cx + cy * cy + cz * cz + pdl2[k]
    e1 = r0x * r1x + r0y * r1y + r0z * r1z
    e2 = r0x * r2x + r0y * r2y + r0z * r2z
    f = (e1 * big_r2 - e2 * big_r1) / (big_r1 * big_r2 * d)
    return big_r1, big_r2, f * cx, f * cy, f * cz


@numba.njit(fastmath=_FAST, error_model="numpy", **JIT)
def _ring_velocity(x, y, z, seg, s, e, delta2):
    """The untapered field of one ring per unit Gamma/(4 pi): its segments s .. e - 1 in closed form
    (module docstring), one pass over the segment table with no dependence between segments, so
    LLVM runs it in SIMD lanes."""
    rows = _ring_rows(seg, s, e)
    vx = 0.0
    vy = 0.0
    vz = 0.0
    for k in range(e - s):
        _, _, ux, uy, uz = _segment_terms(rows, k, x, y, z, delta2)
        vx += ux
        vy += uy
        vz += uz
    return vx, vy, vz


# fdlibm's log1p (s_log1p.c): its polynomial for log(1 + f) = 2 atanh(f / (2 + f)) on
# sqrt(2)/2 - 1 <= f <= sqrt(2) - 1 (error below 1 ulp) and ln 2 in two parts
_LP = (6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01, 2.222219843214978396e-01,
       1.818357216161805012e-01, 1.531383769920937332e-01, 1.479819860511658591e-01)
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
SQRT2_M1 = 0.41421356237309503  # just above sqrt(2) - 1: below it f needs no halving
# A segment's asinh sum is 2 atanh(z), z = L / (R1 + R2) (ring_velocity_potential), by its series to
# this z: ATANH_TERMS terms leave less than 2^-53 of the sum (the rest, under 0.5^50 / 51 / 0.75 of
# it). R1 + R2 >= sqrt(L^2 + 4 delta^2), so z < 0.5 wherever segments are shorter than 1.15 delta (the
# scenes' rings are born 1.05 delta apart, the bench's 0.98), and wherever a point is a ring's size
# or more from every node with 12 nodes or more (the shell at cutoff >= 2: z <= 0.26)
ATANH_BELOW = 0.5
ATANH_TERMS = 25  # atanh_series is written out for this many
_ATANH = tuple(1.0 / (2 * k + 1) for k in range(ATANH_TERMS))
# Where every segment's z is within ATANH_SHORT_BELOW (a point far from a ring's nodes: the whole
# shell of the bench's thin rings at cutoff 4, where z <= 0.1, the outer part of a fat ring's at
# cutoff 3) the first ATANH_SHORT_TERMS terms leave less than 0.2^24 / 25 / 0.96 < 1e-18 of the sum
ATANH_SHORT_BELOW = 0.2
ATANH_SHORT_TERMS = 12  # atanh_series_short is written out for this many
# Past the series, w = exp(the sum) - 1 = 2 L / (R1 + R2 - L) (_ring_potential_log1p) is past this
# only for a point near the segment (R1 + R2 - L < L / 4), where that quotient's subtraction loses up
# to 1 + w / 2 ulps: there the ring's potential is summed again on one lane by _asinh_sum_expm1, which
# has no cancellation
CLOSE_W = 8.0
# log1p_lanes halves 1 + w this many times at most (before fdlibm's own step at sqrt 2), so its domain
# is w < 2^(LOG1P_HALVINGS + 1) - 1, which holds CLOSE_W
LOG1P_HALVINGS = 3
LOG1P_BELOW = 2.0 ** (LOG1P_HALVINGS + 1) - 1.0


@numba.njit(error_model="numpy", **JIT)  # no fastmath: the order of these operations is their accuracy
def log1p_lanes(w):
    """log(1 + w) for 0 <= w < LOG1P_BELOW: fdlibm's algorithm with its exponent extraction done by
    selects, so it runs in SIMD lanes. u = 1 + w is halved k times (exactly) into [1, 2), and once
    more from sqrt(2) up: f = u / 2^k - 1 is then exact by Sterbenz (f = w where k = 0), and c, the
    rounding error of 1 + w divided by it, corrects for it (w - (u - 1) is that error exactly: u - 1
    is a multiple of ulp(u) below u, so exact). One formula for c at every w: with a branch on w
    there, LLVM no longer inlined this function into the shell's loop, which then ran on one lane.
    Tested against math.log1p to 1 ulp."""
    u = 1.0 + w
    c = (w - (u - 1.0)) / u
    m = u
    k = 0.0
    for _ in range(LOG1P_HALVINGS):
        big = m >= 2.0
        m = 0.5 * m if big else m
        k += 1.0 if big else 0.0
    g = w if k == 0.0 else m - 1.0
    big = g >= SQRT2_M1
    f = (0.5 * m - 1.0) if big else g
    k += 1.0 if big else 0.0
    c = c if k > 0.0 else 0.0
    hfsq = 0.5 * f * f
    t = f / (2.0 + f)
    z = t * t
    r = z * (_LP[0] + z * (_LP[1] + z * (_LP[2] + z * (_LP[3] + z * (_LP[4] + z * (_LP[5] + z * _LP[6]))))))
    return k * _LN2_HI - ((hfsq - (t * (hfsq + r) + (k * _LN2_LO + c))) - f)


@numba.njit(inline="always", **JIT)
def _asinh_sum_expm1(e1, e2, big_r1, big_r2, ln, d):
    """w = exp(asinh((L - s0) / rho) + asinh(s0 / rho)) - 1 >= 0 for one segment (its potential per
    unit Gamma/(4 pi) is log1p(w) / L r0), with no cancellation anywhere. With sqrt(1 + p^2) = R2 / rho
    and sqrt(1 + q^2) = R1 / rho the sum is the log of (L R2 - e2)(L R1 + e1) / D (e1 = r0.r1 = L s0,
    e2 = r0.r2 = e1 - L^2). Where the foot of x lies on the segment (e1 >= 0 >= e2) both factors are
    sums of positive terms, and so is the product minus D:
        w D (L^2 R1 R2 + D) = e1^2 e2^2 + D (e1^2 + e2^2) + (L (R2 e1 - R1 e2) - e1 e2)(L^2 R1 R2 + D).
    Beyond the end b (e2 > 0) one factor is rationalised, L R2 - e2 = D / (L R2 + e2), and
    R1 - R2 = (e1 + e2) / (R1 + R2):  w = L (e1 + e2 + L (R1 + R2)) / ((R1 + R2)(L R2 + e2));
    beyond a (e1 < 0), the mirror image:  w = L (L (R1 + R2) - (e1 + e2)) / ((R1 + R2)(L R1 - e1))."""
    s = big_r1 + big_r2
    if e1 >= 0.0 and e2 <= 0.0:
        g = ln * ln * big_r1 * big_r2 + d
        num = e1 * e1 * e2 * e2 + d * (e1 * e1 + e2 * e2) + (ln * (big_r2 * e1 - big_r1 * e2) - e1 * e2) * g
        den = d * g
    elif e2 > 0.0:
        num = ln * (e1 + e2 + ln * s)
        den = s * (ln * big_r2 + e2)
    else:
        num = ln * (ln * s - (e1 + e2))
        den = s * (ln * big_r1 - e1)
    return num / den


@numba.njit(inline="always", **JIT)
def atanh_series(x):
    """sum_k x^k / (2k + 1), k < 25 (ATANH_TERMS), by Estrin's scheme: atanh(z) / z for x = z^2.
    Horner's 24 dependent fused multiply-adds were the loop's critical path; Estrin's tree is five
    deep. Every term is positive, so either order rounds to a few ulps of the sum."""
    c = _ATANH
    x2 = x * x
    x4 = x2 * x2
    x8 = x4 * x4
    r0 = (c[0] + c[1] * x) + (c[2] + c[3] * x) * x2
    r1 = (c[4] + c[5] * x) + (c[6] + c[7] * x) * x2
    r2 = (c[8] + c[9] * x) + (c[10] + c[11] * x) * x2
    r3 = (c[12] + c[13] * x) + (c[14] + c[15] * x) * x2
    r4 = (c[16] + c[17] * x) + (c[18] + c[19] * x) * x2
    r5 = (c[20] + c[21] * x) + (c[22] + c[23] * x) * x2
    return ((r0 + r1 * x4) + (r2 + r3 * x4) * x8) + ((r4 + r5 * x4) + c[24] * x8) * (x8 * x8)


@numba.njit(inline="always", **JIT)
def atanh_series_short(x):
    """atanh_series' first 12 terms (ATANH_SHORT_TERMS) by Estrin's scheme, for x = z^2 with
    z <= ATANH_SHORT_BELOW."""
    c = _ATANH
    x2 = x * x
    x4 = x2 * x2
    return (((c[0] + c[1] * x) + (c[2] + c[3] * x) * x2) + ((c[4] + c[5] * x) + (c[6] + c[7] * x) * x2) * x4
            + ((c[8] + c[9] * x) + (c[10] + c[11] * x) * x2) * (x4 * x4))


@numba.njit(fastmath=_FAST, error_model="numpy", **JIT)
def ring_velocity_potential(x, y, z, seg, s, e, delta2):
    """_ring_velocity and the ring's potential per unit Gamma/(4 pi), for a point in its taper shell.

    A segment's asinh sum, asinh((L - s0) / rho) + asinh(s0 / rho), is the potential of a straight
    segment with the core's delta as a fourth coordinate of the distances, ln((R1 + R2 + L) /
    (R1 + R2 - L)) = 2 atanh(z) with z = L / (R1 + R2) < 1, so its potential is

        2 / (R1 + R2) sum_k z^2k / (2k + 1) r0:

    one division and a polynomial a segment, in SIMD lanes. Where some segment's z is past
    ATANH_BELOW (a point within a few lengths of it) the potential is summed again by
    _ring_potential_log1p."""
    rows = _ring_rows(seg, s, e)
    p0x, p0y, p0z, plen = rows[6], rows[7], rows[8], rows[10]
    vx = 0.0
    vy = 0.0
    vz = 0.0
    ax = 0.0
    ay = 0.0
    az = 0.0
    steep = 0
    for k in range(e - s):
        big_r1, big_r2, ux, uy, uz = _segment_terms(rows, k, x, y, z, delta2)
        vx += ux
        vy += uy
        vz += uz
        inv_sum = 1.0 / (big_r1 + big_r2)
        t = plen[k] * inv_sum  # z; 0 for a zero-length segment, whose r0 is 0
        steep += 0 if t <= ATANH_BELOW else 1
        h = 2.0 * inv_sum * atanh_series(t * t)
        ax += h * p0x[k]
        ay += h * p0y[k]
        az += h * p0z[k]
    if steep:
        ax, ay, az = _ring_potential_log1p(x, y, z, seg, s, e, delta2)
    return vx, vy, vz, ax, ay, az


# A function of its own, chosen by the caller: with the choice made inside ring_velocity_potential,
# the call cost a flame-3d ring's shell point a fifth more on either path (140 against 115 ns)
@numba.njit(fastmath=_FAST, error_model="numpy", **JIT)
def ring_velocity_potential_short(x, y, z, seg, s, e, delta2):
    """ring_velocity_potential where every segment's z is within ATANH_SHORT_BELOW (field_at's bound
    from the ring's size): the series' first ATANH_SHORT_TERMS terms, and no z can be steep."""
    rows = _ring_rows(seg, s, e)
    p0x, p0y, p0z, plen = rows[6], rows[7], rows[8], rows[10]
    vx = 0.0
    vy = 0.0
    vz = 0.0
    ax = 0.0
    ay = 0.0
    az = 0.0
    for k in range(e - s):
        big_r1, big_r2, ux, uy, uz = _segment_terms(rows, k, x, y, z, delta2)
        vx += ux
        vy += uy
        vz += uz
        inv_sum = 1.0 / (big_r1 + big_r2)
        t = plen[k] * inv_sum
        h = 2.0 * inv_sum * atanh_series_short(t * t)
        ax += h * p0x[k]
        ay += h * p0y[k]
        az += h * p0z[k]
    return vx, vy, vz, ax, ay, az


@numba.njit(fastmath=_FAST, error_model="numpy", **JIT)
def _ring_potential_log1p(x, y, z, seg, s, e, delta2):
    """The ring's potential per unit Gamma/(4 pi) where the series does not reach: each segment's
    log1p(w) / |r0| r0 with w = exp(its asinh sum) - 1 = 2 L / (R1 + R2 - L), one division and
    log1p_lanes, in SIMD lanes. Where some segment's w reaches CLOSE_W (the point is near it, where
    the subtraction loses digits) it is summed again on one lane, every w by _asinh_sum_expm1 and
    every log1p by math.log1p."""
    rows = _ring_rows(seg, s, e)
    p0x, p0y, p0z, plen, pinv = rows[6], rows[7], rows[8], rows[10], rows[11]
    ax = 0.0
    ay = 0.0
    az = 0.0
    close = 0
    for k in range(e - s):
        big_r1, big_r2, _, _, _ = _segment_terms(rows, k, x, y, z, delta2)
        w = 2.0 * plen[k] / (big_r1 + big_r2 - plen[k])  # 0 for a zero-length segment
        far = w < CLOSE_W
        close += 0 if far else 1
        h = log1p_lanes(w if far else 0.0) * pinv[k]
        ax += h * p0x[k]
        ay += h * p0y[k]
        az += h * p0z[k]
    if close:  # the whole potential again, one segment at a time
        ax = 0.0
        ay = 0.0
        az = 0.0
        for k in range(s, e):
            h = math.log1p(_segment_expm1(x, y, z, seg, k, delta2)) * seg[_INVLEN, k]
            ax += h * seg[_R0X, k]
            ay += h * seg[_R0Y, k]
            az += h * seg[_R0Z, k]
    return ax, ay, az


@numba.njit(fastmath=_FAST, error_model="numpy", **JIT)
def _segment_expm1(x, y, z, seg, j, delta2):
    """_asinh_sum_expm1 of segment j at (x, y, z), on its own (the shell's close case)."""
    r1x = x - seg[_AX, j]
    r1y = y - seg[_AY, j]
    r1z = z - seg[_AZ, j]
    r2x = x - seg[_BX, j]
    r2y = y - seg[_BY, j]
    r2z = z - seg[_BZ, j]
    big_r1 = np.sqrt(r1x * r1x + r1y * r1y + r1z * r1z + delta2)
    big_r2 = np.sqrt(r2x * r2x + r2y * r2y + r2z * r2z + delta2)
    cx = seg[_R0Y, j] * r1z - seg[_R0Z, j] * r1y
    cy = seg[_R0Z, j] * r1x - seg[_R0X, j] * r1z
    cz = seg[_R0X, j] * r1y - seg[_R0Y, j] * r1x
    d = cx * cx + cy * cy + cz * cz + seg[_DL2, j]
    e1 = seg[_R0X, j] * r1x + seg[_R0Y, j] * r1y + seg[_R0Z, j] * r1z
    e2 = seg[_R0X, j] * r2x + seg[_R0Y, j] * r2y + seg[_R0Z, j] * r2z
    return _asinh_sum_expm1(e1, e2, big_r1, big_r2, seg[_LEN, j], d)


@numba.njit(inline="always", **JIT)
def _smooth_step_down(d2, r2, inv):
    """(1 - smootherstep(q), its gradient over the offset d), q = (d2 - r2) inv, for d2 > r2:
    1 - q^3 (10 - 15 q + 6 q^2) and -60 q^2 (1 - q)^2 inv (the offset's 2 from d(d^2))."""
    q = min((d2 - r2) * inv, 1.0)
    return 1.0 - q * q * q * (10.0 - q * (15.0 - 6.0 * q)), -60.0 * q * q * (1.0 - q) * (1.0 - q) * inv


@numba.njit(inline="always", **JIT)
def field_at(x, y, z, wind, origin, inv_cell, dims, cell_start, cell_rings, segments, ring_start, ring_data):
    """u(x, y, z): the wind plus every ring whose cut-off sphere holds the point (its cell's list).

    Per ring, with offset d from its centroid: u = curl(T (S A + (1 - S) A_far)) =
    T S u + T (1 - S) u_far + d x [(T g_S + g_T S) A + (g_T (1 - S) - T g_S) A_far], the taper T and
    the blend S each 1 - smootherstep in |d|^2 (grad = g d). Near the ring (T = S = 1) that is its
    closed form alone; the exact potential A only where T or S varies, the far model where S < 1."""
    ux = wind[0]
    uy = wind[1]
    uz = wind[2]
    ci = int(np.floor((x - origin[0]) * inv_cell))
    cj = int(np.floor((y - origin[1]) * inv_cell))
    ck = int(np.floor((z - origin[2]) * inv_cell))
    if ci < 0 or cj < 0 or ck < 0 or ci >= dims[0] or cj >= dims[1] or ck >= dims[2]:
        return ux, uy, uz  # outside every ring's sphere
    c = (ck * dims[1] + cj) * dims[0] + ci
    for m in range(cell_start[c], cell_start[c + 1]):
        r = cell_rings[m]
        dx = x - ring_data[r, 0]
        dy = y - ring_data[r, 1]
        dz = z - ring_data[r, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= ring_data[r, 6]:
            continue  # beyond reach: T = 0
        coef = ring_data[r, 3]
        rt2 = ring_data[r, 5]
        rb1 = ring_data[r, 11]
        if d2 <= rt2 and d2 <= rb1:  # T = S = 1: the ring itself
            vx, vy, vz = _ring_velocity(x, y, z, segments, ring_start[r], ring_start[r + 1], ring_data[r, 4])
            ux += coef * vx
            uy += coef * vy
            uz += coef * vz
            continue
        t, g_t = (1.0, 0.0) if d2 <= rt2 else _smooth_step_down(d2, rt2, ring_data[r, 7])
        s, g_s = (1.0, 0.0) if d2 <= rb1 else _smooth_step_down(d2, rb1, ring_data[r, 13])
        vx = vy = vz = 0.0
        bx = by = bz = 0.0  # the vector the offset is crossed with
        if s > 0.0:  # the ring's closed form and its potential
            if d2 >= ring_data[r, 14]:  # every segment's z within the short series' bound
                ex, ey, ez, ax, ay, az = ring_velocity_potential_short(x, y, z, segments, ring_start[r],
                                                                        ring_start[r + 1], ring_data[r, 4])
            else:
                ex, ey, ez, ax, ay, az = ring_velocity_potential(x, y, z, segments, ring_start[r], ring_start[r + 1],
                                                                  ring_data[r, 4])
            w, h = t * s, t * g_s + g_t * s
            vx += w * ex
            vy += w * ey
            vz += w * ez
            bx += h * ax
            by += h * ay
            bz += h * az
        if s < 1.0:  # the far model: the dipole of vector area a, A = a x d / |d|^3
            px, py, pz = ring_data[r, 8], ring_data[r, 9], ring_data[r, 10]
            inv3 = 1.0 / (d2 * np.sqrt(d2))
            ad = 3.0 * (px * dx + py * dy + pz * dz) / d2
            w, h = t * (1.0 - s), g_t * (1.0 - s) - t * g_s
            vx += w * (ad * dx - px) * inv3
            vy += w * (ad * dy - py) * inv3
            vz += w * (ad * dz - pz) * inv3
            bx += h * (py * dz - pz * dy) * inv3
            by += h * (pz * dx - px * dz) * inv3
            bz += h * (px * dy - py * dx) * inv3
        ux += coef * (vx + dy * bz - dz * by)
        uy += coef * (vy + dz * bx - dx * bz)
        uz += coef * (vz + dx * by - dy * bx)
    return ux, uy, uz


@numba.njit(parallel=True, **JIT)
def field_velocity(points, wind, origin, inv_cell, dims, cell_start, cell_rings, segments, ring_start, ring_data, out):
    """out[i] = u(points[i]), points spread over the threads."""
    for i in numba.prange(points.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = field_at(points[i, 0], points[i, 1], points[i, 2], wind, origin,
                                                   inv_cell, dims, cell_start, cell_rings, segments, ring_start, ring_data)


@numba.njit(**JIT)
def field_velocity_serial(points, wind, origin, inv_cell, dims, cell_start, cell_rings, segments, ring_start, ring_data, out):
    """field_velocity on the calling thread (a few points: no thread to wake)."""
    for i in range(points.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = field_at(points[i, 0], points[i, 1], points[i, 2], wind, origin,
                                                   inv_cell, dims, cell_start, cell_rings, segments, ring_start, ring_data)


@numba.njit(**JIT)
def _reads(points, wind, origin, inv_cell, dims, cell_start, cell_rings, segments, ring_start, ring_data, out):
    """out[i] = the segments field_at evaluates for points[i] (its test of each ring, counted; a
    ring's far model alone reads none)."""
    for i in range(points.shape[0]):
        ci = int(np.floor((points[i, 0] - origin[0]) * inv_cell))
        cj = int(np.floor((points[i, 1] - origin[1]) * inv_cell))
        ck = int(np.floor((points[i, 2] - origin[2]) * inv_cell))
        if ci < 0 or cj < 0 or ck < 0 or ci >= dims[0] or cj >= dims[1] or ck >= dims[2]:
            continue
        c = (ck * dims[1] + cj) * dims[0] + ci
        for m in range(cell_start[c], cell_start[c + 1]):
            r = cell_rings[m]
            dx = points[i, 0] - ring_data[r, 0]
            dy = points[i, 1] - ring_data[r, 1]
            dz = points[i, 2] - ring_data[r, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < ring_data[r, 6] and d2 < ring_data[r, 12]:  # within reach, short of the far model alone
                out[i] += ring_start[r + 1] - ring_start[r]


# --------------------------------------------------------------------------------------------------
# Closed forms for rings, and the numpy reference (dense: every point against every segment), for tests


def thin_ring_speed(gamma: float, radius: float, delta: float) -> float:
    """U = Gamma / (4 pi R) [ln(8 R / delta) - 1]: a thin circular Rosenhead-Moore ring's speed (m/s)."""
    return gamma / (4.0 * math.pi * radius) * (math.log(8.0 * radius / delta) - 1.0)


def ring_nodes(centre, normal, radius: float, m: int) -> np.ndarray:
    """(m, 3): a regular m-gon inscribed in the circle of `radius` about `centre`, its nodes in the
    right-handed order about `normal` (with Gamma > 0 the ring travels along +normal)."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    # any unit vector across n, then e2 = n x e1 makes (e1, e2, n) right-handed
    seed = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = seed - np.dot(seed, n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    theta = 2.0 * np.pi * np.arange(m) / m
    return (np.asarray(centre, dtype=np.float64)[None, :]
            + radius * (np.cos(theta)[:, None] * e1[None, :] + np.sin(theta)[:, None] * e2[None, :]))


def segment_terms_reference(points, a, b, delta2):
    """(N, S, 3) each segment's untapered u and A per unit Gamma/(4 pi), numpy; complex points allowed
    (branches chosen on real parts, every operation analytic, for complex-step derivatives)."""
    r0 = (b - a)[None, :, :]
    r1 = points[:, None, :] - a[None, :, :]
    r2 = points[:, None, :] - b[None, :, :]
    big_r1 = np.sqrt(np.sum(r1 * r1, axis=2) + delta2)
    big_r2 = np.sqrt(np.sum(r2 * r2, axis=2) + delta2)
    cr = np.stack([r0[..., 1] * r1[..., 2] - r0[..., 2] * r1[..., 1],
                   r0[..., 2] * r1[..., 0] - r0[..., 0] * r1[..., 2],
                   r0[..., 0] * r1[..., 1] - r0[..., 1] * r1[..., 0]], axis=2)
    l2 = np.sum(r0 * r0, axis=2)
    d = np.sum(cr * cr, axis=2) + delta2 * l2
    live = d.real > 0.0
    d_safe = np.where(live, d, 1.0)
    e1 = np.sum(r0 * r1, axis=2)
    e2 = np.sum(r0 * r2, axis=2)
    u = np.where(live, (e1 / big_r1 - e2 / big_r2) / d_safe, 0.0)[..., None] * cr
    ln = np.sqrt(np.where(live, l2, 1.0))
    on = (e1.real >= 0.0) & (e2.real <= 0.0)
    den = np.where(on, 1.0, e2 * big_r1 + e1 * big_r2)
    arg = np.where(on, ln * (e1 * big_r2 - e2 * big_r1) / d_safe, ln * (e1 + e2) / den)
    pot = np.where(live, np.arcsinh(arg) / ln, 0.0)[..., None] * r0
    return u, pot


def ring_velocity_reference(points, nodes, ring_start, gamma, delta, reach, wind, taper=True):
    """The field by the dense sum over every segment of every ring (numpy reference of
    field_velocity), real or complex points (N, 3); taper False: the untapered Rosenhead-Moore sum."""
    points = np.asarray(points)
    points = points.astype(np.complex128 if np.iscomplexobj(points) else np.float64).reshape(-1, 3)
    nodes = np.asarray(nodes, dtype=np.float64)
    u = np.zeros(points.shape, dtype=points.dtype) + np.asarray(wind, dtype=np.float64)
    for r in range(len(ring_start) - 1):
        a = nodes[ring_start[r]:ring_start[r + 1]]
        b = np.roll(a, -1, axis=0)
        seg_u, seg_a = segment_terms_reference(points, a, b, float(delta[r]) ** 2)
        v = seg_u.sum(axis=1)
        coef = gamma[r] / (4.0 * np.pi)
        if not taper:
            u += coef * v
            continue
        pot = seg_a.sum(axis=1)
        c = a.mean(axis=0)
        d = points - c
        d2 = np.sum(d * d, axis=1)
        rc2, rt2 = reach[r] ** 2, (0.5 * reach[r]) ** 2
        t, g_t = _step_down_reference(d2, rt2, rc2)
        size = float(np.sqrt(np.max(np.sum((a - c) ** 2, axis=1))))
        s, g_s = np.ones_like(t), np.zeros_like(g_t)
        u_far = a_far = np.zeros_like(v)
        if FAR_FROM * size < reach[r]:  # the far model: the polygon's dipole
            s, g_s = _step_down_reference(d2, (FAR_BLEND * size) ** 2, (FAR_FROM * size) ** 2)
            area = 0.5 * np.sum(np.cross(a - c, b - c), axis=0)
            safe = np.where(d2.real > 0.0, d2, 1.0)[:, None]
            a_far = np.cross(area, d) / safe**1.5
            u_far = (3.0 * (d @ area)[:, None] * d / safe - area) / safe**1.5
        u += coef * (t * s * v + t * (1.0 - s) * u_far
                     + np.cross(d, (t * g_s + g_t * s) * pot + (g_t * (1.0 - s) - t * g_s) * a_far))
    return u


def _step_down_reference(d2, r2_in, r2_out):
    """(N, 1) 1 - smootherstep of (d2 - r2_in) / (r2_out - r2_in), clamped to [0, 1], and its
    gradient over the offset (field_at's _smooth_step_down, numpy, complex d2 allowed)."""
    inv = 1.0 / (r2_out - r2_in)
    q = np.where(d2.real <= r2_in, 0.0, np.where(d2.real >= r2_out, 1.0, (d2 - r2_in) * inv))
    return ((1.0 - q**3 * (10.0 - 15.0 * q + 6.0 * q * q))[:, None],
            (-60.0 * q * q * (1.0 - q) ** 2 * inv)[:, None])
