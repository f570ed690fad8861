"""Uniform cell grid for fixed-radius neighbour search, shared by water, smoke and fire.

Particles are binned into cubic (square in 2D) cells whose side is at least the perception radius
R, then counting-sorted by cell: after `CellGrid.build`, particle `order[k]` is the k-th in cell
order, and the particles of cell c are `order[cell_start[c]:cell_start[c + 1]]`. Callers reorder
their own arrays by `order` (particles.sort_by_cell), so that the 3^D cells a particle reads hold
contiguous, nearby memory. `gather_block` copies the candidates of the 3^D cells around a cell
into contiguous buffers, culled to those within R of the cell's box: the water kernels and PBF's
neighbour list each gather a cell's block once, then run its particles over it.

The grid spans the particles' own bounding box, so any position (outside the domain, exactly on a
cell face) is binned correctly. When the box would need more than `max_cells` cells, the cell side
grows instead: the search stays exact (cells are never smaller than R) and only gets slower —
no particle is ever dropped (STYLE: no silent truncation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .jit import JIT, N_CHUNKS

# Rule (a)'s sums cull a cell's block (gather_block) only where the cell holds this many particles:
# the cull's test is paid once a block, its saving once a pair. Measured in one process, the choices
# alternated: within 5 % either way at the smoke bench's 3 a cell, leapfrog's 2 and flame-3d's 2.6,
# culling 10 % faster at chimney-3d's 7
CULL_FROM = 4
_MAX_GROWTH_STEPS = 4000  # CellGrid.build: log(2e308) / log(1.25) = 3180 passes cover any finite extent


@dataclass
class CellGrid:
    """A binned, sorted particle set.

    order:      (N,) int64, particle index of the k-th particle in cell order
    cell_start: (C + 1,) int64, prefix sums of the per-cell counts
    origin:     (3,) float64, lower corner of the grid (z = 0 in 2D)
    dims:       (3,) int64, cells per axis (dims[2] = 1 in 2D)
    cell_size:  side of a cell, >= the radius it was built for
    """

    order: np.ndarray
    cell_start: np.ndarray
    origin: np.ndarray
    dims: np.ndarray
    cell_size: float

    @staticmethod
    def build(positions: np.ndarray, radius: float, max_cells: int | None = None) -> CellGrid:
        n, dim = positions.shape
        if radius <= 0 or not np.isfinite(radius):
            raise ValueError(f"neighbour radius must be positive and finite, got {radius}")
        if max_cells is None:
            max_cells = max(8 * n, 4096)
        lo = np.zeros(3)
        hi = np.zeros(3)
        if n:
            _bounding_box(positions, lo, hi)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("particle positions are not finite")
        with np.errstate(over="ignore"):  # an extent past float64 (lo -1e308, hi 1e308) reads inf
            extent = hi - lo
            reach = extent / radius
        if not (np.all(np.isfinite(extent)) and np.all(np.isfinite(reach))):
            raise ValueError(f"particle positions span {extent.max():.3g} m: too far to bin at radius {radius:.3g} m")
        cell = float(radius)
        # counted in float64, which cannot wrap; extent / cell starts finite (< 2e308) and falls 1.25x
        # a pass, so _MAX_GROWTH_STEPS passes always end the loop
        for _ in range(_MAX_GROWTH_STEPS):
            per_axis = np.floor(extent[:dim] / cell) + 1.0
            with np.errstate(over="ignore"):
                total = float(np.prod(per_axis))
            if total <= max_cells:
                break
            cell *= 1.25
        else:
            raise AssertionError("the cell grid's growth did not converge")
        dims = np.ones(3, dtype=np.int64)
        dims[:dim] = per_axis.astype(np.int64)
        order = np.empty(n, dtype=np.int64)
        cell_start = np.zeros(int(np.prod(dims)) + 1, dtype=np.int64)
        cell_of = np.empty(n, dtype=np.int64)
        _counting_sort(positions, lo, 1.0 / cell, dims, cell_of, cell_start, order)
        return CellGrid(order, cell_start, lo, dims, cell)


    def chunks(self, n_chunks: int) -> np.ndarray:
        """Cell boundaries of `n_chunks` runs of whole cells holding about equal particle counts,
        so that threads working chunk by chunk share the work evenly wherever the particles are."""
        n = self.cell_start[-1]
        targets = (np.arange(n_chunks + 1) * n) // n_chunks
        bounds = np.searchsorted(self.cell_start, targets, side="left").astype(np.int64)
        bounds[0], bounds[-1] = 0, len(self.cell_start) - 1
        return bounds

    def max_block_count(self) -> int:
        """The most particles in any 3^D block of cells: the capacity a per-cell gather needs."""
        return int(_max_block_count(self.cell_start, self.dims))


@numba.njit(**JIT)
def _max_block_count(cell_start, dims):
    """max over cells of the particles in the 3^D block around it, by separable window sums."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    counts = (cell_start[1:] - cell_start[:-1]).reshape((nz, ny, nx))
    window = np.zeros_like(counts)
    for axis in range(3):
        if dims[axis] == 1:
            continue  # a flat axis (z in 2D): the block has one layer there
        window[:] = 0
        for z in range(nz):
            for y in range(ny):
                for x in range(nx):
                    for d in range(-1, 2):
                        xx, yy, zz = x + (d if axis == 0 else 0), y + (d if axis == 1 else 0), z + (d if axis == 2 else 0)
                        if 0 <= xx < nx and 0 <= yy < ny and 0 <= zz < nz:
                            window[z, y, x] += counts[zz, yy, xx]
        counts = window.copy()
    return counts.max() if counts.size else 0


@numba.njit(**JIT)
def _bounding_box(positions, lo, hi):
    n, dim = positions.shape
    for d in range(dim):
        lo[d] = positions[0, d]
        hi[d] = positions[0, d]
    for i in range(n):
        for d in range(dim):
            x = positions[i, d]
            if x < lo[d]:
                lo[d] = x
            if x > hi[d]:
                hi[d] = x
            if not np.isfinite(x):  # NaN passes both comparisons: record it so build() can refuse
                lo[d] = x


@numba.njit(inline="always", **JIT)
def cell_coord(x: float, origin: float, inv_cell: float, n: int) -> int:
    c = int(np.floor((x - origin) * inv_cell))
    # Positions come from the same array the box was taken from, so c is in range; the clamp only
    # guards the last cell against round-off in (x - origin) * inv_cell.
    if c < 0:
        return 0
    if c >= n:
        return n - 1
    return c


@numba.njit(inline="always", **JIT)
def particle_cell(positions, i, origin, inv_cell, dims):
    """The (x, y, z) cell of particle i (z = 0 in 2D)."""
    cx = cell_coord(positions[i, 0], origin[0], inv_cell, dims[0])
    cy = cell_coord(positions[i, 1], origin[1], inv_cell, dims[1])
    cz = 0
    if positions.shape[1] == 3:
        cz = cell_coord(positions[i, 2], origin[2], inv_cell, dims[2])
    return cx, cy, cz


@numba.njit(inline="always", **JIT)
def gather_block(c, x, cell_start, origin, cell_size, dims, r2max, bx, by, bz, rows, cull=True):
    """The particles of the 3^D block of cells around cell c, into bx, by, bz (positions) and `rows`
    (their rows), in row order: with `cull`, only those that can be within R of some point of the
    cell; without, all of them, a plain copy (for a pair loop that costs no more than the test, over
    cells of a few particles). Returns (m, base): how many, and where the cell's own particles start
    in the buffers."""
    dim = x.shape[1]
    cx = c % dims[0]
    cy = (c // dims[0]) % dims[1]
    cz = c // (dims[0] * dims[1])
    # the cell's box: a candidate farther than R from all of it cannot be anyone's neighbour
    lox = origin[0] + cx * cell_size
    loy = origin[1] + cy * cell_size
    loz = origin[2] + cz * cell_size
    own = cell_start[c]
    m = 0
    base = 0
    for zz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
        for yy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
            row = (zz * dims[1] + yy) * dims[0]
            # the cells of a row are consecutive, so their particles are one run of indices
            start = cell_start[row + max(cx - 1, 0)]
            end = cell_start[row + min(cx + 1, dims[0] - 1) + 1]
            if not cull:
                base = m + own - start if start <= own < end else base
                for j in range(start, end):
                    bx[m + j - start] = x[j, 0]
                    by[m + j - start] = x[j, 1]
                    bz[m + j - start] = x[j, 2] if dim == 3 else 0.0
                    rows[m + j - start] = j
                m += end - start
                continue
            # No branch on the cull: every candidate is written at m and counted only if kept (a third
            # are culled, at random, and a mispredicted branch each cost more than the whole test)
            for j in range(start, end):
                xj = x[j, 0]
                yj = x[j, 1]
                zj = x[j, 2] if dim == 3 else 0.0
                ex = max(lox - xj, 0.0, xj - lox - cell_size)
                ey = max(loy - yj, 0.0, yj - loy - cell_size)
                ez = max(loz - zj, 0.0, zj - loz - cell_size) if dim == 3 else 0.0
                first = j == own
                base = m if first else base
                bx[m] = xj
                by[m] = yj
                bz[m] = zj
                rows[m] = j
                m += np.int64(first | (ex * ex + ey * ey + ez * ez < r2max))  # `|`, not `or`: no branch
    return m, base


@numba.njit(**JIT)  # a few operations a particle: on the calling thread (jit.py)
def _counting_sort(positions, origin, inv_cell, dims, cell_of, cell_start, order):
    n, dim = positions.shape
    for i in range(n):
        cx, cy, cz = particle_cell(positions, i, origin, inv_cell, dims)
        cell_of[i] = (cz * dims[1] + cy) * dims[0] + cx
    counts = cell_start[1:]
    for i in range(n):
        counts[cell_of[i]] += 1
    for c in range(1, cell_start.shape[0]):
        cell_start[c] += cell_start[c - 1]
    fill = cell_start[:-1].copy()
    for i in range(n):  # serial and in index order: a stable sort, so the result is deterministic
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1


def inverse_square_sums(positions, ids, grid: CellGrid, radius: float, r_min: float, vec_out, mag_out) -> None:
    """Rule (a)'s sums for particles already in the cell order of `grid` (cells >= radius).

    vec_out[i] = sum_j n_j / r_eff^2 (n_j the unit vector from j to i), mag_out[i] = sum_j 1 / r_eff^2,
    over the j within `radius`, with r_eff = max(r, r_min) (the softened 1/r^2). Coincident pairs push
    apart along x, the sign set by their ids, so the sum stays antisymmetric and order independent.
    """
    _inverse_square_kernel(positions, ids, grid.cell_start, grid.origin, grid.cell_size, grid.dims,
                           grid.chunks(N_CHUNKS), grid.max_block_count(), radius, r_min, CULL_FROM, vec_out, mag_out)


@numba.njit(parallel=True, fastmath={"reassoc", "contract"}, error_model="numpy", **JIT)
def _inverse_square_kernel(x, ids, cell_start, origin, cell_size, dims, chunks, capacity, radius, r_min, cull_from,
                           vec_out, mag_out):
    """inverse_square_sums cell by cell, as the water kernels: each cell's 3^D block gathered once,
    then each of its particles runs over it with no data-dependent branch (one division a pair), so
    the pair loop runs in SIMD lanes (the sums reassociated: round-off only). Coincident pairs, the
    one case that needs the ids, are summed in a second pass where a particle has any."""
    dim = x.shape[1]
    r2max = radius * radius
    soft2 = r_min * r_min
    inv_soft2 = 1.0 / soft2
    for chunk in numba.prange(chunks.shape[0] - 1):
        bx = np.zeros(capacity)
        by = np.zeros(capacity)
        bz = np.zeros(capacity)
        rows = np.zeros(capacity, dtype=np.int64)
        for c in range(chunks[chunk], chunks[chunk + 1]):
            if cell_start[c] == cell_start[c + 1]:
                continue
            m, base = gather_block(c, x, cell_start, origin, cell_size, dims, r2max, bx, by, bz, rows,
                                   cell_start[c + 1] - cell_start[c] >= cull_from)
            for i in range(cell_start[c], cell_start[c + 1]):
                k_self = base + i - cell_start[c]
                px = x[i, 0]
                py = x[i, 1]
                pz = x[i, 2] if dim == 3 else 0.0
                ax = 0.0
                ay = 0.0
                az = 0.0
                mag = 0.0
                coincident = 0
                for k in range(m):
                    dx = px - bx[k]
                    dy = py - by[k]
                    dz = pz - bz[k]
                    r2 = dx * dx + dy * dy + dz * dz
                    near = r2 < r2max and k != k_self
                    apart = r2 > 0.0
                    r = math.sqrt(r2)
                    q = 1.0 / (max(r2, soft2) * max(r, 1e-300))  # 1 / (r r_eff^2)
                    s = q if (near and apart) else 0.0
                    ax += dx * s
                    ay += dy * s
                    az += dz * s
                    mag += (q * r if apart else inv_soft2) if near else 0.0
                    coincident += 0 if (apart or not near) else 1
                if coincident:
                    for k in range(m):
                        dx = px - bx[k]
                        dy = py - by[k]
                        dz = pz - bz[k]
                        if k != k_self and dx * dx + dy * dy + dz * dz == 0.0:
                            ax += inv_soft2 if ids[i] > ids[rows[k]] else -inv_soft2
                vec_out[i, 0] = ax
                vec_out[i, 1] = ay
                if dim == 3:
                    vec_out[i, 2] = az
                mag_out[i] = mag


@numba.njit(parallel=True, **JIT)
def count_neighbours(positions, cell_start, origin, dims, inv_cell, radius, out):
    """out[i] = number of j != i with |x_i - x_j| < radius, for particles in cell order."""
    n, dim = positions.shape
    r2max = radius * radius
    for i in numba.prange(n):
        count = 0
        cx, cy, cz = particle_cell(positions, i, origin, inv_cell, dims)
        for zz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
            for yy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                row = (zz * dims[1] + yy) * dims[0]
                for j in range(cell_start[row + max(cx - 1, 0)], cell_start[row + min(cx + 1, dims[0] - 1) + 1]):
                    if j == i:
                        continue
                    r2 = 0.0
                    for d in range(dim):
                        dx = positions[i, d] - positions[j, d]
                        r2 += dx * dx
                    if r2 < r2max:
                        count += 1
        out[i] = count


def neighbour_sets(positions: np.ndarray, radius: float) -> list[set[int]]:
    """Neighbour sets through the grid, in the caller's particle indices (for tests and tools)."""
    grid = CellGrid.build(positions, radius)
    sorted_pos = np.ascontiguousarray(positions[grid.order])
    _, dim = positions.shape
    inv = 1.0 / grid.cell_size
    out: list[set[int]] = [set() for _ in range(len(positions))]
    r2max = radius * radius
    for k in range(len(positions)):
        c = [int(np.clip(np.floor((sorted_pos[k, d] - grid.origin[d]) * inv), 0, grid.dims[d] - 1)) for d in range(dim)]
        if dim == 2:
            c.append(0)
        for zz in range(max(c[2] - 1, 0), min(c[2] + 2, grid.dims[2])):
            for yy in range(max(c[1] - 1, 0), min(c[1] + 2, grid.dims[1])):
                for xx in range(max(c[0] - 1, 0), min(c[0] + 2, grid.dims[0])):
                    cell = (zz * grid.dims[1] + yy) * grid.dims[0] + xx
                    for j in range(grid.cell_start[cell], grid.cell_start[cell + 1]):
                        if j != k and np.sum((sorted_pos[k] - sorted_pos[j]) ** 2) < r2max:
                            out[grid.order[k]].add(int(grid.order[j]))
    return out


def brute_force_neighbour_sets(positions: np.ndarray, radius: float) -> list[set[int]]:
    """All pairs within `radius`, by the dense O(N^2) distance matrix (a reference for small N)."""
    d2 = np.sum((positions[:, None, :] - positions[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    return [set(np.nonzero(row < radius * radius)[0].tolist()) for row in d2]
