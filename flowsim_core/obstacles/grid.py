"""The signed-distance grid of a mesh, built once in the mesh's own (local) frame.

3D: a 3D grid of the exact distance to the triangles. 2D: the z = 0 cross-section of the mesh, a
2D grid whose distance is measured in the plane (point-segment distance to the section). The sign
at every node is the mesh's fast winding number (`bvh.py`), inside iff w > 0.5; the spacing and
margin are chosen by `Obstacle.from_mesh` (its module states the rule).

`interpolate_reference` is the numpy twin of the kernels' interpolation in `field.py`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import trimesh

from ..jit import JIT
from .bvh import _BVH, WINDING_BETA, _bvh_dist2, _bvh_winding, _check_winding
from .mesh import _err, _validate

MAX_GRID_NODES = 16_000_000  # 128 MB of float64


@numba.njit(parallel=True, **JIT)
def _grid_3d(nx, ny, nz, ox, oy, oz, h, tri, order, node_f, node_i, beta, dist, wind):
    """Unsigned distance and winding number at every node of an (nx, ny, nz) grid."""
    for ij in numba.prange(nx * ny):
        i = ij // ny
        j = ij % ny
        stack = np.empty(256, np.int64)
        for k in range(nz):
            px = ox + i * h
            py = oy + j * h
            pz = oz + k * h
            dist[i, j, k] = math.sqrt(_bvh_dist2(px, py, pz, tri, order, node_f, node_i, stack))
            wind[i, j, k] = _bvh_winding(px, py, pz, tri, order, node_f, node_i, beta, stack)


@numba.njit(parallel=True, **JIT)
def _grid_2d(nx, ny, ox, oy, h, seg, tri, order, node_f, node_i, beta, dist, wind):
    """Distance to the section segments seg (M, 4) and the 3D winding number at (x, y, 0)."""
    for ij in numba.prange(nx * ny):
        i = ij // ny
        j = ij % ny
        px = ox + i * h
        py = oy + j * h
        best = np.inf
        for m in range(seg.shape[0]):
            ax = seg[m, 0]
            ay = seg[m, 1]
            ex = seg[m, 2] - ax
            ey = seg[m, 3] - ay
            ll = ex * ex + ey * ey
            s = 0.0
            if ll > 0.0:
                s = ((px - ax) * ex + (py - ay) * ey) / ll
                s = min(max(s, 0.0), 1.0)
            dx = px - ax - s * ex
            dy = py - ay - s * ey
            best = min(best, dx * dx + dy * dy)
        stack = np.empty(256, np.int64)
        dist[i, j] = math.sqrt(best)
        wind[i, j] = _bvh_winding(px, py, 0.0, tri, order, node_f, node_i, beta, stack)


@dataclass
class DistanceGrid:
    """A signed-distance grid in a mesh's local frame (negative inside).

    values:  (nx, ny) or (nx, ny, nz) float64, the signed distance at node origin + (i, j, k) spacing
    origin:  (D,) float64, position of node 0
    spacing: node spacing (local units)
    """

    values: np.ndarray
    origin: np.ndarray
    spacing: float

    @property
    def dimension(self) -> int:
        return self.values.ndim

    def lipschitz(self) -> float:
        """A Lipschitz bound of the interpolated field (field.py: multilinear in each cell,
        continued outside the box as the nearest box point's value plus the distance to it).

        In a cell the interpolant's derivative along an axis is a blend of the differences along
        that axis' edges, so |grad| <= sqrt(sum over axes of (the cell's largest edge difference)^2)
        / spacing; the field is continuous across cells, so the largest cell bound holds
        everywhere inside. Outside, beyond a face, the field is the face's interpolant plus the
        distance: |grad| <= sqrt(face bound^2 + 1), with the face bound over its tangential axes
        alone (beyond an edge or a corner fewer axes remain, and the bound is lower). A distance
        field's grid reads about 1.6 (a true distance is 1-Lipschitz; the cells across its kinks
        read more), against the sqrt(D) + 1 that holds for any grid whose edges differ by at most
        a spacing."""
        v = self.values / self.spacing

        def cell_bound(a: np.ndarray) -> float:
            """max over cells of sqrt(sum over axes of the largest |edge difference|^2)."""
            if a.ndim == 0 or min(a.shape) < 2:
                return 0.0
            total = np.zeros(tuple(n - 1 for n in a.shape))
            for axis in range(a.ndim):
                edges = np.abs(np.diff(a, axis=axis))
                for other in range(a.ndim):  # an edge's largest over the cell's 2^(D-1) edges of that axis
                    if other != axis:
                        edges = np.maximum(np.take(edges, range(edges.shape[other] - 1), axis=other),
                                           np.take(edges, range(1, edges.shape[other]), axis=other))
                total += edges**2
            return float(np.sqrt(total.max()))

        inside = cell_bound(v)
        faces = max(cell_bound(np.take(v, side, axis=axis)) for axis in range(v.ndim) for side in (0, -1))
        return max(inside, math.sqrt(faces**2 + 1.0))

    @staticmethod
    def from_mesh(
        mesh: trimesh.Trimesh, dimension: int, spacing: float, margin: float, name: str = "<mesh>"
    ) -> DistanceGrid:
        """Build the grid of `mesh` (3D) or of its z = 0 section (2D), `margin` beyond its box."""
        return _build_grid(mesh, dimension, spacing, margin, name)[0]


def _build_grid(mesh, dimension: int, spacing: float, margin: float, name: str):
    """(DistanceGrid, the validated mesh it was built from: flipped if it was inside-out)."""
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension}")
    if not (spacing > 0 and math.isfinite(spacing)):
        raise ValueError(f"grid spacing must be positive and finite, got {spacing}")
    if not (margin >= 0 and math.isfinite(margin)):
        raise ValueError(f"grid margin must be >= 0 and finite, got {margin}")
    mesh = _validate(mesh, name)
    bvh = _BVH(mesh)
    if _check_winding(mesh, bvh, name):
        mesh = mesh.copy()
        mesh.invert()  # stored inside-out: flip it so that w = +1 inside
        bvh = _BVH(mesh)
    beta = WINDING_BETA
    if dimension == 3:
        lo = mesh.bounds[0] - margin
        hi = mesh.bounds[1] + margin
    else:
        seg3 = trimesh.intersections.mesh_plane(mesh, plane_normal=[0, 0, 1], plane_origin=[0, 0, 0])
        if len(seg3) == 0:
            raise _err(name, "does not cross the plane z = 0, so it has no 2D section")
        seg = np.ascontiguousarray(seg3[:, :, :2].reshape(-1, 4), dtype=np.float64)
        pts = seg.reshape(-1, 2)
        lo = pts.min(axis=0) - margin
        hi = pts.max(axis=0) + margin
    per_axis = np.floor((hi - lo) / spacing) + 2.0  # +2: the last node is >= hi
    # counted in float64: an int64 product of a huge grid's axes wraps round, even below zero
    if not float(np.prod(per_axis)) <= MAX_GRID_NODES:
        raise _err(
            name,
            f"a grid of {' x '.join(f'{n:.0f}' for n in per_axis)} nodes at spacing {spacing:g} exceeds "
            f"MAX_GRID_NODES = {MAX_GRID_NODES}; use a coarser particle spacing or a smaller mesh",
        )
    dims = per_axis.astype(np.int64)
    dist = np.empty(tuple(dims))
    wind = np.empty(tuple(dims))
    if dimension == 3:
        _grid_3d(*dims, *lo, spacing, bvh.tri, bvh.order, bvh.node_f, bvh.node_i, beta, dist, wind)
    else:
        _grid_2d(*dims, *lo, spacing, seg, bvh.tri, bvh.order, bvh.node_f, bvh.node_i, beta, dist, wind)
    # Second guard, on the nodes inside the mesh's own box: a mesh that passed the face probes
    # but leaves w in between nearly everywhere (big holes) has no usable inside.
    box_lo = mesh.bounds[0, :dimension]
    box_hi = mesh.bounds[1, :dimension]
    axes = [lo[d] + spacing * np.arange(dims[d]) for d in range(dimension)]
    sel = np.ix_(*[(ax >= box_lo[d]) & (ax <= box_hi[d]) for d, ax in enumerate(axes)])
    w_box = wind[sel]
    if w_box.size >= 64:
        mid = float(np.mean((w_box > 0.25) & (w_box < 0.75)))
        if mid > 0.5:
            raise _err(name, f"winding number is ambiguous at {100 * mid:.0f}% of the grid nodes in its box")
    values = np.where(wind > 0.5, -dist, dist)
    return DistanceGrid(values, np.asarray(lo, dtype=np.float64), float(spacing)), mesh


def interpolate_reference(grid: DistanceGrid, points: np.ndarray) -> np.ndarray:
    """numpy reference of the kernels' interpolation, in the grid's local frame: (N, D) -> (N,).

    Trilinear (bilinear in 2D) inside the box; outside, the value at the nearest box point plus the
    distance to the box."""
    vals = grid.values
    dim = vals.ndim
    u = (np.asarray(points, dtype=np.float64) - grid.origin) / grid.spacing
    n = np.array(vals.shape)
    uc = np.clip(u, 0.0, n - 1)
    out_dist = np.linalg.norm(u - uc, axis=1) * grid.spacing
    i0 = np.minimum(np.floor(uc).astype(np.int64), n - 2)
    f = uc - i0
    acc = np.zeros(len(u))
    for corner in np.ndindex(*(2,) * dim):
        c = np.array(corner)
        wgt = np.prod(np.where(c == 1, f, 1.0 - f), axis=1)
        acc += wgt * vals[tuple((i0 + c).T)]
    return acc + out_dist
