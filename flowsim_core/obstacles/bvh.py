"""A bounding-volume hierarchy over a mesh's triangles: nearest distance and fast winding number.

Grid nodes use a fast, hierarchical winding number (Barill et al. 2018: a bounding-volume
hierarchy; clusters far from the query become a dipole, near ones are summed exactly). A mesh
whose winding number separates nothing (an open sheet) raises MeshError: see `_check_winding`.

Unsigned distance (3D): exact point-triangle distance, nearest-first over the same hierarchy.

The hierarchy is a build-time helper (`_BVH`): obstacles keep only the grid built with it.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import trimesh

from ..jit import JIT
from .geometry import _FOUR_PI, _point_triangle_dist2, _solid_angle
from .mesh import _err

WINDING_BETA = 3.0  # fast winding number: a cluster is a dipole beyond beta x its radius
LEAF_SIZE = 8

# The hierarchy's node tables, one row per node (named columns; numba compiles them as constants).
# node_f (M, NODE_F_COLUMNS) float64:
NODE_LO = 0  # 3 columns, lo xyz, and
NODE_HI = 3  # 3 columns, hi xyz: the bounding box of the node's triangles
NODE_AX, NODE_AY, NODE_AZ = 6, 7, 8  # A: vector area, the sum of n_f area_f
NODE_CX, NODE_CY, NODE_CZ = 9, 10, 11  # c: area-weighted centroid
NODE_R = 12  # r: radius about c
NODE_F_COLUMNS = 13
# node_i (M, NODE_I_COLUMNS) int64:
NODE_LEFT = 0  # left child (-1 for a leaf)
NODE_RIGHT = 1  # right child (-1 for a leaf)
NODE_FIRST = 2  # first triangle: the node's triangles are order[first:first + count]
NODE_COUNT = 3  # triangle count
NODE_I_COLUMNS = 4


@numba.njit(**JIT)
def _bvh_build(tri, cent, leaf_size, order, node_f, node_i, stack):
    """Median-split BVH over triangles (rows of tri, centroids cent); permutes `order` so that a
    node's triangles are order[first:first+count]. Returns the number of nodes written."""
    n_tri = tri.shape[0]
    for k in range(n_tri):
        order[k] = k
    n_nodes = 1
    sp = 0
    stack[sp, 0] = 0
    stack[sp, 1] = 0
    stack[sp, 2] = n_tri
    sp += 1
    while sp > 0:
        sp -= 1
        node = stack[sp, 0]
        s = stack[sp, 1]
        e = stack[sp, 2]
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        clo = np.full(3, np.inf)
        chi = np.full(3, -np.inf)
        ax = 0.0
        ay = 0.0
        az = 0.0
        cx = 0.0
        cy = 0.0
        cz = 0.0
        area_sum = 0.0
        for k in range(s, e):
            f = order[k]
            for v in range(3):
                for d in range(3):
                    x = tri[f, 3 * v + d]
                    lo[d] = min(lo[d], x)
                    hi[d] = max(hi[d], x)
            for d in range(3):
                clo[d] = min(clo[d], cent[f, d])
                chi[d] = max(chi[d], cent[f, d])
            e1x = tri[f, 3] - tri[f, 0]
            e1y = tri[f, 4] - tri[f, 1]
            e1z = tri[f, 5] - tri[f, 2]
            e2x = tri[f, 6] - tri[f, 0]
            e2y = tri[f, 7] - tri[f, 1]
            e2z = tri[f, 8] - tri[f, 2]
            nx = 0.5 * (e1y * e2z - e1z * e2y)
            ny = 0.5 * (e1z * e2x - e1x * e2z)
            nz = 0.5 * (e1x * e2y - e1y * e2x)
            ax += nx
            ay += ny
            az += nz
            area = math.sqrt(nx * nx + ny * ny + nz * nz)
            area_sum += area
            cx += area * cent[f, 0]
            cy += area * cent[f, 1]
            cz += area * cent[f, 2]
        if area_sum > 0.0:
            cx /= area_sum
            cy /= area_sum
            cz /= area_sum
        else:
            cx = 0.5 * (lo[0] + hi[0])
            cy = 0.5 * (lo[1] + hi[1])
            cz = 0.5 * (lo[2] + hi[2])
        r2 = 0.0
        for k in range(s, e):
            f = order[k]
            for v in range(3):
                dx = tri[f, 3 * v] - cx
                dy = tri[f, 3 * v + 1] - cy
                dz = tri[f, 3 * v + 2] - cz
                r2 = max(r2, dx * dx + dy * dy + dz * dz)
        for d in range(3):
            node_f[node, NODE_LO + d] = lo[d]
            node_f[node, NODE_HI + d] = hi[d]
        node_f[node, NODE_AX] = ax
        node_f[node, NODE_AY] = ay
        node_f[node, NODE_AZ] = az
        node_f[node, NODE_CX] = cx
        node_f[node, NODE_CY] = cy
        node_f[node, NODE_CZ] = cz
        node_f[node, NODE_R] = math.sqrt(r2)
        node_i[node, NODE_FIRST] = s
        node_i[node, NODE_COUNT] = e - s
        axis = 0
        ext = chi[0] - clo[0]
        for d in range(1, 3):
            if chi[d] - clo[d] > ext:
                ext = chi[d] - clo[d]
                axis = d
        if e - s <= leaf_size or ext <= 0.0:
            node_i[node, NODE_LEFT] = -1
            node_i[node, NODE_RIGHT] = -1
            continue
        sub = order[s:e].copy()
        keys = np.empty(e - s)
        for k in range(e - s):
            keys[k] = cent[sub[k], axis]
        idx = np.argsort(keys)
        for k in range(e - s):
            order[s + k] = sub[idx[k]]
        mid = s + (e - s) // 2
        left = n_nodes
        n_nodes += 2
        node_i[node, NODE_LEFT] = left
        node_i[node, NODE_RIGHT] = left + 1
        stack[sp, 0] = left
        stack[sp, 1] = s
        stack[sp, 2] = mid
        sp += 1
        stack[sp, 0] = left + 1
        stack[sp, 1] = mid
        stack[sp, 2] = e
        sp += 1
    return n_nodes


@numba.njit(inline="always", **JIT)
def _axis_gap2(x, lo, hi):
    if x < lo:
        return (lo - x) * (lo - x)
    if x > hi:
        return (x - hi) * (x - hi)
    return 0.0


@numba.njit(inline="always", **JIT)
def _box_dist2(px, py, pz, node_f, n):
    return (
        _axis_gap2(px, node_f[n, NODE_LO], node_f[n, NODE_HI])
        + _axis_gap2(py, node_f[n, NODE_LO + 1], node_f[n, NODE_HI + 1])
        + _axis_gap2(pz, node_f[n, NODE_LO + 2], node_f[n, NODE_HI + 2])
    )


@numba.njit(**JIT)
def _bvh_dist2(px, py, pz, tri, order, node_f, node_i, stack):
    """Squared distance from p to the nearest triangle, nearest child first."""
    best = np.inf
    sp = 0
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        n = stack[sp]
        if _box_dist2(px, py, pz, node_f, n) >= best:
            continue
        left = node_i[n, NODE_LEFT]
        if left < 0:
            s = node_i[n, NODE_FIRST]
            for k in range(s, s + node_i[n, NODE_COUNT]):
                d2 = _point_triangle_dist2(px, py, pz, tri, order[k])
                if d2 < best:
                    best = d2
        else:
            right = node_i[n, NODE_RIGHT]
            dl = _box_dist2(px, py, pz, node_f, left)
            dr = _box_dist2(px, py, pz, node_f, right)
            if dl <= dr:  # push the farther first so the nearer is searched first
                stack[sp] = right
                stack[sp + 1] = left
            else:
                stack[sp] = left
                stack[sp + 1] = right
            sp += 2
    return best


@numba.njit(**JIT)
def _bvh_winding(px, py, pz, tri, order, node_f, node_i, beta, stack):
    """Fast winding number (Barill et al. 2018, first order): a cluster seen from farther than
    beta x its radius contributes its dipole A.(c - p)/|c - p|^3; nearer ones are summed exactly."""
    w = 0.0
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        n = stack[sp]
        dx = node_f[n, NODE_CX] - px
        dy = node_f[n, NODE_CY] - py
        dz = node_f[n, NODE_CZ] - pz
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dist > beta * node_f[n, NODE_R]:
            a_dot_r = node_f[n, NODE_AX] * dx + node_f[n, NODE_AY] * dy + node_f[n, NODE_AZ] * dz
            w += a_dot_r / (dist * dist * dist)
        elif node_i[n, NODE_LEFT] < 0:
            s = node_i[n, NODE_FIRST]
            for k in range(s, s + node_i[n, NODE_COUNT]):
                w += _solid_angle(px, py, pz, tri, order[k])
        else:
            stack[sp] = node_i[n, NODE_LEFT]
            stack[sp + 1] = node_i[n, NODE_RIGHT]
            sp += 2
    return w / _FOUR_PI


@numba.njit(parallel=True, **JIT)
def winding_fast(tri, order, node_f, node_i, beta, points, out):
    """Fast winding number at points (N, 3) -> out (N,)."""
    for i in numba.prange(points.shape[0]):
        stack = np.empty(256, np.int64)
        out[i] = _bvh_winding(
            points[i, 0], points[i, 1], points[i, 2], tri, order, node_f, node_i, beta, stack
        )


class _BVH:
    """Triangles of a mesh with their hierarchy (build-time helper, not kept by obstacles)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.tri = np.ascontiguousarray(mesh.triangles.reshape(-1, 9), dtype=np.float64)
        cent = self.tri.reshape(-1, 3, 3).mean(axis=1)
        n = len(self.tri)
        self.order = np.empty(n, np.int64)
        node_f = np.zeros((2 * n, NODE_F_COLUMNS))
        node_i = np.zeros((2 * n, NODE_I_COLUMNS), np.int64)
        stack = np.empty((2 * n + 2, 3), np.int64)
        m = _bvh_build(self.tri, cent, LEAF_SIZE, self.order, node_f, node_i, stack)
        self.node_f = node_f[:m].copy()
        self.node_i = node_i[:m].copy()

    def winding(self, points: np.ndarray, beta: float = WINDING_BETA) -> np.ndarray:
        out = np.empty(len(points))
        pts = np.ascontiguousarray(points, dtype=np.float64)
        winding_fast(self.tri, self.order, self.node_f, self.node_i, beta, pts, out)
        return out


def _check_winding(mesh: trimesh.Trimesh, bvh: _BVH, name: str) -> bool:
    """Does the winding number separate an inside from an outside? Returns True for an inside-out
    mesh (normals pointing in), raises MeshError when it is ambiguous.

    w jumps by exactly 1 across any face; what tells a solid from an open sheet is the level:
    just behind a face of a closed, outward mesh w = 1 and just in front w = 0, while an open
    sheet reads +-1/2 there, and a missing face or a hole only lowers w near it. So probes are
    put a hair's breadth either side of (up to 2048) face centroids, and the mesh is accepted when
    faces holding at least half of the sampled area read w > 0.75 behind and w < 0.25 in front.
    """
    tri = bvh.tri.reshape(-1, 3, 3)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(normals, axis=1)
    good = area > 0
    idx = np.flatnonzero(good)
    if len(idx) == 0:
        raise _err(name, "all faces are degenerate (zero area)")
    if len(idx) > 2048:
        idx = np.random.default_rng(0).choice(idx, 2048, replace=False)
    n = normals[idx] / (2.0 * area[idx, None])
    c = tri[idx].mean(axis=1)
    # eps far below any feature a grid could resolve, far above round-off
    eps = 1e-5 * float(np.linalg.norm(mesh.extents))
    w_in = bvh.winding(c - eps * n)
    w_out = bvh.winding(c + eps * n)
    a = area[idx]
    share = a[(w_in > 0.75) & (w_out < 0.25)].sum() / a.sum()
    if share >= 0.5:
        return False
    inverted = a[(w_out < -0.75) & (w_in > -0.25)].sum() / a.sum()
    if inverted >= 0.5:
        return True
    raise _err(
        name,
        f"winding number is ambiguous: only {100 * share:.0f}% of the surface separates an inside "
        f"(w > 0.75) from an outside (w < 0.25); is it an open surface?",
    )
