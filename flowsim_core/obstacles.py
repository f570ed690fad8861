"""Obstacles: triangle meshes as signed-distance grids, and particle collisions against them.

MODEL.md §1 rule (d), "Collisions" and "2D". An obstacle is a triangle mesh (loaded with trimesh),
turned ONCE into a signed-distance grid in the mesh's own (local) frame and reused under rigid
motion (translate, rotate, uniform scale) without a rebuild. The same code serves 3D (a 3D grid)
and 2D (the z = 0 cross-section of the mesh: a 2D grid whose distance is measured in the plane).
Positions are float64 (N, D), D = 2 or 3; 2D is the plane z = 0; signed distance is negative inside.

Sign: the generalized winding number w (a sum of triangle solid angles, van Oosterom & Strackee
1983), inside iff w > 0.5. Unlike ray parity it degrades gracefully for meshes that are not
watertight (a hole lowers w near the hole only). Grid nodes use a fast, hierarchical winding
number (Barill et al. 2018: a bounding-volume hierarchy; clusters far from the query become a
dipole, near ones are summed exactly); `exact_inside` uses the exact sum. A mesh whose winding
number separates nothing (an open sheet) raises MeshError: see `_check_winding`.

Unsigned distance: exact point-triangle distance (3D) or point-segment distance to the section
(2D), nearest-first over the same hierarchy.

Grid spacing rule (`Obstacle.from_file`). The grid cell is the scene's particle spacing h divided
by CELLS_PER_SPACING = 3 (in world units, at the pose given when it is built). Two facts set it,
for a skin (collision radius) of h/2:
  * A plate thinner than one cell may have no grid node inside it, but the nodes next to it hold
    small unsigned distances (at most one cell away from it), so the interpolated field across
    the plate is at most cell/2: the iso-surface d = skin exists around the plate whenever
    skin > cell/2. Particles are stopped at d = skin, never at d = 0, so a sheet is as solid as a
    block.
  * The interpolant is a weighted mean of exact node values of a 1-Lipschitz function, so where it
    reads >= skin the true distance is >= skin - (sqrt(D)/2)·cell (the mean distance to the cell
    corners, largest at the cell centre). skin >= (sqrt(D)/2)·cell (`min_skin`) therefore proves
    that a particle outside the field is outside the mesh: with cell = h/3 and skin = h/2 the
    true distance is >= 0.21 h, and the obstacle can still be scaled up 1.7x after the build.
    `collide` raises a smaller skin to min_skin (both bounds then hold), rather than failing.
A cell of h/2 would need 3.4x fewer nodes in 3D but leaves only 15% slack in the second bound.

Collision (`ObstacleSet.collide`), after x_new = x_old + v dt: each particle's segment is
sphere-traced against the interpolated field (step (d - skin)/L with L = sqrt(D) + 1, the field's
Lipschitz bound, inside and outside the grid, never below skin/8), so no thin feature is skipped
at any speed; the first crossing of d = skin is bisected, the normal is the normalised gradient of
the interpolant, the normal parts of v and of the remaining path are flipped and scaled by the
restitution e, and the reflected remainder is traced again (MAX_BOUNCES). A particle still
colliding after that (a corner) stays at its last hit point, which is outside by construction
and nearer the true path than x_old; a final check falls back to x_old should it still read
d < skin.

Outside the grid box the field is continued as (distance to the box) + (the interpolated value at
the nearest box point): continuous, positive (the box lies a margin of 2 h + 2 cells beyond the
mesh, more than any skin), and by the triangle inequality an upper bound of the true distance up
to interpolation error, so nothing collides out there and sphere tracing crosses it in long steps.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass

import numba
import numpy as np
import trimesh

from .jit import JIT


MAX_FACES = 200_000  # a bigger mesh makes the grid build and exact_inside slow; decimate it first
MAX_BYTES = 64 * 2**20  # uploads through the viewer
MAX_GRID_NODES = 16_000_000  # 128 MB of float64
CELLS_PER_SPACING = 3.0  # grid cell = particle spacing / 3, see the module docstring
MARGIN_SPACINGS = 2.0  # grid margin around the mesh, in particle spacings (> skin + a cell)
MAX_BOUNCES = 3
WINDING_BETA = 3.0  # fast winding number: a cluster is a dipole beyond beta x its radius
LEAF_SIZE = 8

_FOUR_PI = 4.0 * math.pi


class MeshError(ValueError):
    """A mesh that cannot be used as an obstacle; the message is one line naming the file."""


def _err(name: str, msg: str) -> MeshError:
    return MeshError(f"{name}: {' '.join(str(msg).split())}")


# ------------------------------------------------------------------------------------------------
# loading


def _validate(mesh, name: str) -> trimesh.Trimesh:
    if not isinstance(mesh, trimesh.Trimesh):
        raise _err(name, f"not a triangle mesh (loaded a {type(mesh).__name__})")
    faces = np.asarray(mesh.faces)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    if len(faces) == 0:
        raise _err(name, "empty mesh (no faces)")
    if len(faces) > MAX_FACES:
        raise _err(name, f"{len(faces)} faces, more than MAX_FACES = {MAX_FACES}; decimate it")
    if not np.all(np.isfinite(verts)):
        raise _err(name, "non-finite vertex coordinates (nan or inf)")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise _err(name, "face indices out of range")
    # Loaded with process=False so that trimesh cannot silently drop non-finite vertices; merge
    # duplicates now (STL stores each triangle's corners separately) so edges are shared.
    with np.errstate(all="ignore"):
        return trimesh.Trimesh(vertices=verts, faces=faces, process=True)


def _load(file_obj, file_type, name: str) -> trimesh.Trimesh:
    try:
        # trimesh computes normals on whatever it read; nan there is checked below, not raised
        with np.errstate(all="ignore"):
            mesh = trimesh.load(file_obj, file_type=file_type, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for malformed files
        raise _err(name, f"not a mesh ({type(exc).__name__}: {exc})"[:300]) from exc
    return _validate(mesh, name)


def load_mesh(path) -> trimesh.Trimesh:
    """Load a triangle mesh file (any format trimesh reads), checked. Raises MeshError."""
    name = str(path)
    if not os.path.exists(name):
        raise _err(name, "no such file")
    if not os.path.isfile(name):
        raise _err(name, "not a regular file")
    if not os.access(name, os.R_OK):
        raise _err(name, "cannot read (permission denied)")
    if os.path.getsize(name) == 0:
        raise _err(name, "empty file")
    return _load(name, None, name)


def load_mesh_bytes(data: bytes, file_type: str, name: str) -> trimesh.Trimesh:
    """Load an uploaded mesh from its bytes; `file_type` is an extension ("stl", ".obj")."""
    if len(data) == 0:
        raise _err(name, "empty file")
    if len(data) > MAX_BYTES:
        raise _err(name, f"{len(data)} bytes, more than MAX_BYTES = {MAX_BYTES}")
    ft = str(file_type).lower().lstrip(".")
    return _load(io.BytesIO(bytes(data)), ft, name)


# ------------------------------------------------------------------------------------------------
# geometric kernels (scalars in, scalars out)


@numba.njit(inline="always", **JIT)
def _solid_angle(px, py, pz, t, f):
    """Signed solid angle of triangle f (row of t: 9 coordinates) seen from p.

    van Oosterom & Strackee: tan(Omega/2) = a.(b x c) / (|a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|).
    Positive from the side the (right-handed) normal points away from, so a closed, outward mesh
    sums to 4 pi inside and 0 outside.
    """
    ax = t[f, 0] - px
    ay = t[f, 1] - py
    az = t[f, 2] - pz
    bx = t[f, 3] - px
    by = t[f, 4] - py
    bz = t[f, 5] - pz
    cx = t[f, 6] - px
    cy = t[f, 7] - py
    cz = t[f, 8] - pz
    la = math.sqrt(ax * ax + ay * ay + az * az)
    lb = math.sqrt(bx * bx + by * by + bz * bz)
    lc = math.sqrt(cx * cx + cy * cy + cz * cz)
    det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    den = (
        la * lb * lc
        + (ax * bx + ay * by + az * bz) * lc
        + (ax * cx + ay * cy + az * cz) * lb
        + (bx * cx + by * cy + bz * cz) * la
    )
    return 2.0 * math.atan2(det, den)


@numba.njit(inline="always", **JIT)
def _point_triangle_dist2(px, py, pz, t, f):
    """Squared distance from p to triangle f (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ax = t[f, 0]
    ay = t[f, 1]
    az = t[f, 2]
    abx = t[f, 3] - ax
    aby = t[f, 4] - ay
    abz = t[f, 5] - az
    acx = t[f, 6] - ax
    acy = t[f, 7] - ay
    acz = t[f, 8] - az
    apx = px - ax
    apy = py - ay
    apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx = px - t[f, 3]
        bpy = py - t[f, 4]
        bpz = pz - t[f, 5]
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx = px - t[f, 6]
        cpy = py - t[f, 7]
        cpz = pz - t[f, 8]
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = t[f, 3], t[f, 4], t[f, 5]
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = t[f, 6], t[f, 7], t[f, 8]
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            s = d1 / (d1 - d3)
            qx, qy, qz = ax + s * abx, ay + s * aby, az + s * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            s = d2 / (d2 - d6)
            qx, qy, qz = ax + s * acx, ay + s * acy, az + s * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            s = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx = t[f, 3] + s * (t[f, 6] - t[f, 3])
            qy = t[f, 4] + s * (t[f, 7] - t[f, 4])
            qz = t[f, 5] + s * (t[f, 8] - t[f, 5])
        else:
            den = va + vb + vc
            if den <= 0.0:  # degenerate triangle: its vertices are covered by the cases above
                qx, qy, qz = ax, ay, az
            else:
                v = vb / den
                w = vc / den
                qx = ax + abx * v + acx * w
                qy = ay + aby * v + acy * w
                qz = az + abz * v + acz * w
    dx = px - qx
    dy = py - qy
    dz = pz - qz
    return dx * dx + dy * dy + dz * dz


@numba.njit(parallel=True, **JIT)
def winding_exact(tri, points, out):
    """Exact generalized winding number of triangles `tri` (F, 9) at `points` (N, 3) -> out (N,)."""
    for i in numba.prange(points.shape[0]):
        px = points[i, 0]
        py = points[i, 1]
        pz = points[i, 2]
        s = 0.0
        for f in range(tri.shape[0]):
            s += _solid_angle(px, py, pz, tri, f)
        out[i] = s / _FOUR_PI


def winding_reference(tri: np.ndarray, points: np.ndarray) -> np.ndarray:
    """numpy reference of `winding_exact` (brute force, (N, F) memory: small inputs only)."""
    t = tri.reshape(-1, 3, 3)
    a = t[None, :, 0, :] - points[:, None, :]
    b = t[None, :, 1, :] - points[:, None, :]
    c = t[None, :, 2, :] - points[:, None, :]
    la, lb, lc = (np.linalg.norm(u, axis=-1) for u in (a, b, c))
    det = np.einsum("nfk,nfk->nf", a, np.cross(b, c))
    dot = lambda u, v: np.einsum("nfk,nfk->nf", u, v)  # noqa: E731
    den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
    return (2.0 * np.arctan2(det, den)).sum(axis=1) / _FOUR_PI


# ------------------------------------------------------------------------------------------------
# bounding-volume hierarchy over triangles: nearest distance and fast winding number
#
# node_f (M, 13): lo xyz, hi xyz (bounding box of the node's triangles), A xyz (vector area, the
#                 sum of n_f area_f), c xyz (area-weighted centroid), r (radius about c)
# node_i (M, 4):  left child, right child (-1 for a leaf), first triangle, triangle count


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
            node_f[node, d] = lo[d]
            node_f[node, 3 + d] = hi[d]
        node_f[node, 6] = ax
        node_f[node, 7] = ay
        node_f[node, 8] = az
        node_f[node, 9] = cx
        node_f[node, 10] = cy
        node_f[node, 11] = cz
        node_f[node, 12] = math.sqrt(r2)
        node_i[node, 2] = s
        node_i[node, 3] = e - s
        axis = 0
        ext = chi[0] - clo[0]
        for d in range(1, 3):
            if chi[d] - clo[d] > ext:
                ext = chi[d] - clo[d]
                axis = d
        if e - s <= leaf_size or ext <= 0.0:
            node_i[node, 0] = -1
            node_i[node, 1] = -1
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
        node_i[node, 0] = left
        node_i[node, 1] = left + 1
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
        _axis_gap2(px, node_f[n, 0], node_f[n, 3])
        + _axis_gap2(py, node_f[n, 1], node_f[n, 4])
        + _axis_gap2(pz, node_f[n, 2], node_f[n, 5])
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
        left = node_i[n, 0]
        if left < 0:
            s = node_i[n, 2]
            for k in range(s, s + node_i[n, 3]):
                d2 = _point_triangle_dist2(px, py, pz, tri, order[k])
                if d2 < best:
                    best = d2
        else:
            right = node_i[n, 1]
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
        dx = node_f[n, 9] - px
        dy = node_f[n, 10] - py
        dz = node_f[n, 11] - pz
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dist > beta * node_f[n, 12]:
            w += (node_f[n, 6] * dx + node_f[n, 7] * dy + node_f[n, 8] * dz) / (dist * dist * dist)
        elif node_i[n, 0] < 0:
            s = node_i[n, 2]
            for k in range(s, s + node_i[n, 3]):
                w += _solid_angle(px, py, pz, tri, order[k])
        else:
            stack[sp] = node_i[n, 0]
            stack[sp + 1] = node_i[n, 1]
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


class _BVH:
    """Triangles of a mesh with their hierarchy (build-time helper, not kept by obstacles)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.tri = np.ascontiguousarray(mesh.triangles.reshape(-1, 9), dtype=np.float64)
        cent = self.tri.reshape(-1, 3, 3).mean(axis=1)
        n = len(self.tri)
        self.order = np.empty(n, np.int64)
        node_f = np.zeros((2 * n, 13))
        node_i = np.zeros((2 * n, 4), np.int64)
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


# ------------------------------------------------------------------------------------------------
# the distance grid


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

    @staticmethod
    def from_mesh(
        mesh: trimesh.Trimesh, dimension: int, spacing: float, margin: float, name: str = "<mesh>"
    ) -> "DistanceGrid":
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
    dims = np.floor((hi - lo) / spacing).astype(np.int64) + 2  # +2: the last node is >= hi
    if int(np.prod(dims)) > MAX_GRID_NODES:
        raise _err(
            name,
            f"a grid of {' x '.join(map(str, dims))} nodes at spacing {spacing:g} exceeds "
            f"MAX_GRID_NODES = {MAX_GRID_NODES}; use a coarser particle spacing or a smaller mesh",
        )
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


# ------------------------------------------------------------------------------------------------
# packed obstacles and the collision kernels
#
# values: all grids' values, flattened (C order), one after the other
# ip (K, 4) int64:    offset into values, nx, ny, nz (nz = 1 in 2D)
# fp (K, 17) float64: origin xyz (local), spacing (local), R (3x3 row-major, local -> world),
#                     translation xyz, scale


@numba.njit(inline="always", **JIT)
def _sdf_one(values, ip, fp, k, x, y, z):
    """World-frame signed distance of obstacle k at (x, y, z) and its (unnormalised) gradient."""
    s = fp[k, 16]
    dx = x - fp[k, 13]
    dy = y - fp[k, 14]
    dz = z - fp[k, 15]
    # local = R^T (p - t) / s
    lx = (fp[k, 4] * dx + fp[k, 7] * dy + fp[k, 10] * dz) / s
    ly = (fp[k, 5] * dx + fp[k, 8] * dy + fp[k, 11] * dz) / s
    lz = (fp[k, 6] * dx + fp[k, 9] * dy + fp[k, 12] * dz) / s
    h = fp[k, 3]
    off = ip[k, 0]
    nx = ip[k, 1]
    ny = ip[k, 2]
    nz = ip[k, 3]
    ux = (lx - fp[k, 0]) / h
    uy = (ly - fp[k, 1]) / h
    uz = (lz - fp[k, 2]) / h
    cx = min(max(ux, 0.0), nx - 1.0)
    cy = min(max(uy, 0.0), ny - 1.0)
    cz = min(max(uz, 0.0), nz - 1.0)
    ox = ux - cx
    oy = uy - cy
    oz = uz - cz
    outside = math.sqrt(ox * ox + oy * oy + oz * oz)
    i = min(int(math.floor(cx)), nx - 2)
    j = min(int(math.floor(cy)), ny - 2)
    fx = cx - i
    fy = cy - j
    sy = nz
    sx = ny * nz
    base = off + i * sx + j * sy
    if nz == 1:  # 2D: bilinear
        v00 = values[base]
        v10 = values[base + sx]
        v01 = values[base + sy]
        v11 = values[base + sx + sy]
        d = (1 - fx) * ((1 - fy) * v00 + fy * v01) + fx * ((1 - fy) * v10 + fy * v11)
        gx = ((1 - fy) * (v10 - v00) + fy * (v11 - v01)) / h
        gy = ((1 - fx) * (v01 - v00) + fx * (v11 - v10)) / h
        gz = 0.0
    else:
        kk = min(int(math.floor(cz)), nz - 2)
        fz = cz - kk
        base += kk
        v000 = values[base]
        v001 = values[base + 1]
        v010 = values[base + sy]
        v011 = values[base + sy + 1]
        v100 = values[base + sx]
        v101 = values[base + sx + 1]
        v110 = values[base + sx + sy]
        v111 = values[base + sx + sy + 1]
        c00 = v000 + fz * (v001 - v000)
        c01 = v010 + fz * (v011 - v010)
        c10 = v100 + fz * (v101 - v100)
        c11 = v110 + fz * (v111 - v110)
        c0 = c00 + fy * (c01 - c00)
        c1 = c10 + fy * (c11 - c10)
        d = c0 + fx * (c1 - c0)
        gx = (c1 - c0) / h
        gy = ((1 - fx) * (c01 - c00) + fx * (c11 - c10)) / h
        e00 = v001 - v000
        e01 = v011 - v010
        e10 = v101 - v100
        e11 = v111 - v110
        gz = ((1 - fx) * ((1 - fy) * e00 + fy * e01) + fx * ((1 - fy) * e10 + fy * e11)) / h
    if outside > 0.0:  # continued outside the box: the gradient points away from the box
        d += outside * h
        gx = ox / outside
        gy = oy / outside
        gz = oz / outside
    # world: distance scales with s, gradient rotates with R (s cancels: d_w(p) = s d_l(p / s))
    wx = fp[k, 4] * gx + fp[k, 5] * gy + fp[k, 6] * gz
    wy = fp[k, 7] * gx + fp[k, 8] * gy + fp[k, 9] * gz
    wz = fp[k, 10] * gx + fp[k, 11] * gy + fp[k, 12] * gz
    return s * d, wx, wy, wz


@numba.njit(inline="always", **JIT)
def _box_distance_min(ip, fp, x, y, z):
    """Min over obstacles of the world distance from (x, y, z) to the obstacle's grid box: a lower
    bound of the field (which out there is that distance plus a positive boundary value), read
    from the pose alone, without touching the grid."""
    best = np.inf
    for k in range(ip.shape[0]):
        s = fp[k, 16]
        h = fp[k, 3]
        dx = x - fp[k, 13]
        dy = y - fp[k, 14]
        dz = z - fp[k, 15]
        ux = ((fp[k, 4] * dx + fp[k, 7] * dy + fp[k, 10] * dz) / s - fp[k, 0]) / h
        uy = ((fp[k, 5] * dx + fp[k, 8] * dy + fp[k, 11] * dz) / s - fp[k, 1]) / h
        uz = ((fp[k, 6] * dx + fp[k, 9] * dy + fp[k, 12] * dz) / s - fp[k, 2]) / h
        ox = ux - min(max(ux, 0.0), ip[k, 1] - 1.0)
        oy = uy - min(max(uy, 0.0), ip[k, 2] - 1.0)
        oz = uz - min(max(uz, 0.0), ip[k, 3] - 1.0)
        best = min(best, s * h * math.sqrt(ox * ox + oy * oy + oz * oz))
    return best


@numba.njit(inline="always", **JIT)
def _sdf_min(values, ip, fp, x, y, z):
    """Min over obstacles of the signed distance, with the gradient of the nearest one."""
    best = np.inf
    bx = 0.0
    by = 0.0
    bz = 0.0
    for k in range(ip.shape[0]):
        d, gx, gy, gz = _sdf_one(values, ip, fp, k, x, y, z)
        if d < best:
            best = d
            bx = gx
            by = gy
            bz = gz
    return best, bx, by, bz


@numba.njit(parallel=True, **JIT)
def signed_distance_kernel(values, ip, fp, points, out):
    """Min signed distance over the packed obstacles at points (N, D) -> out (N,)."""
    dim = points.shape[1]
    for i in numba.prange(points.shape[0]):
        z = points[i, 2] if dim == 3 else 0.0
        d, gx, gy, gz = _sdf_min(values, ip, fp, points[i, 0], points[i, 1], z)
        out[i] = d


@numba.njit(**JIT)
def _trace(values, ip, fp, p0x, p0y, p0z, p1x, p1y, p1z, d0, skin, min_step, lip):
    """Sphere-trace p0 -> p1 (d(p0) = d0 >= skin). Returns (hit, f): the path fraction of the last
    point found with d >= skin before the first crossing of d = skin (bisected), or (False, 1)."""
    ex = p1x - p0x
    ey = p1y - p0y
    ez = p1z - p0z
    length = math.sqrt(ex * ex + ey * ey + ez * ez)
    if length == 0.0:
        return False, 1.0
    t = 0.0
    d = d0
    while True:
        # the field is lip-Lipschitz, so no point within (d - skin)/lip of here has d < skin: when
        # that reaches the path's end, the rest is clear (most paths, far from any obstacle, end here)
        clear = (d - skin) / lip
        if t + clear >= length:
            return False, 1.0
        step = max(clear, min_step)
        tn = min(t + step, length)
        f = tn / length
        dn, gx, gy, gz = _sdf_min(values, ip, fp, p0x + f * ex, p0y + f * ey, p0z + f * ez)
        if dn < skin:
            lo = t
            hi = tn
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                fm = mid / length
                dm, gx, gy, gz = _sdf_min(values, ip, fp, p0x + fm * ex, p0y + fm * ey, p0z + fm * ez)
                if dm < skin:
                    hi = mid
                else:
                    lo = mid
            return True, lo / length
        if tn >= length:
            return False, 1.0
        t = tn
        d = dn


@numba.njit(parallel=True, **JIT)
def collide_kernel(values, ip, fp, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit):
    """Rule (d), reflection at obstacles, in place on x_new and v (N, D); hit[i] = 1 if i hit."""
    dim = x_old.shape[1]
    lip = math.sqrt(dim) + 1.0
    for i in numba.prange(x_old.shape[0]):
        ax = x_old[i, 0]
        ay = x_old[i, 1]
        az = x_old[i, 2] if dim == 3 else 0.0
        bx = x_new[i, 0]
        by = x_new[i, 1]
        bz = x_new[i, 2] if dim == 3 else 0.0
        vx = v[i, 0]
        vy = v[i, 1]
        vz = v[i, 2] if dim == 3 else 0.0
        ex = bx - ax
        ey = by - ay
        ez = bz - az
        if _box_distance_min(ip, fp, ax, ay, az) - skin >= lip * math.sqrt(ex * ex + ey * ey + ez * ez):
            continue  # far from every grid box: by the Lipschitz bound the whole path stays clear
        oldx, oldy, oldz = ax, ay, az
        h = 0
        d, gx, gy, gz = _sdf_min(values, ip, fp, ax, ay, az)
        if d < skin:
            # x_old is invalid (should not happen): push it out along the gradient, path with it
            h = 1
            for _ in range(8):
                g = math.sqrt(gx * gx + gy * gy + gz * gz)
                if g == 0.0:
                    break
                st = (skin - d) + 1e-3 * skin
                px = st * gx / g
                py = st * gy / g
                pz = st * gz / g
                ax += px
                ay += py
                az += pz
                bx += px
                by += py
                bz += pz
                d, gx, gy, gz = _sdf_min(values, ip, fp, ax, ay, az)
                if d >= skin:
                    break
            g = math.sqrt(gx * gx + gy * gy + gz * gz)
            if g > 0.0:
                vn = (vx * gx + vy * gy + vz * gz) / g
                if vn < 0.0:
                    c = (1.0 + restitution) * vn / g
                    vx -= c * gx
                    vy -= c * gy
                    vz -= c * gz
            oldx, oldy, oldz = ax, ay, az
            if d < skin:  # cannot get it out (a degenerate field): leave it where it was pushed
                bx, by, bz = ax, ay, az
                d = np.inf  # skip tracing
        if d < np.inf:
            for b in range(max_bounces + 1):
                found, f = _trace(values, ip, fp, ax, ay, az, bx, by, bz, d, skin, min_step, lip)
                if not found:
                    break
                h = 1
                qx = ax + f * (bx - ax)
                qy = ay + f * (by - ay)
                qz = az + f * (bz - az)
                d, gx, gy, gz = _sdf_min(values, ip, fp, qx, qy, qz)
                g = math.sqrt(gx * gx + gy * gy + gz * gz)
                if g > 0.0:
                    nx = gx / g
                    ny = gy / g
                    nz = gz / g
                    # normal part of v flips, scaled by e; tangential part stays
                    vn = vx * nx + vy * ny + vz * nz
                    if vn < 0.0:
                        vx -= (1.0 + restitution) * vn * nx
                        vy -= (1.0 + restitution) * vn * ny
                        vz -= (1.0 + restitution) * vn * nz
                    # the rest of the path is reflected the same way
                    rx = bx - qx
                    ry = by - qy
                    rz = bz - qz
                    rn = rx * nx + ry * ny + rz * nz
                    if rn < 0.0:
                        rx -= (1.0 + restitution) * rn * nx
                        ry -= (1.0 + restitution) * rn * ny
                        rz -= (1.0 + restitution) * rn * nz
                else:
                    rx = 0.0
                    ry = 0.0
                    rz = 0.0
                ax, ay, az = qx, qy, qz
                bx = qx + rx
                by = qy + ry
                bz = qz + rz
                if b == max_bounces:  # still colliding (a corner): stay at the hit point
                    bx, by, bz = qx, qy, qz
            # a path traced clear to its end needs no check; after a bounce or a push-out, d < skin
            # cannot happen by construction either, but there x_old (pushed out) is the safe place
            if h:
                dfin, gx, gy, gz = _sdf_min(values, ip, fp, bx, by, bz)
                if dfin < skin:
                    bx, by, bz = oldx, oldy, oldz
        x_new[i, 0] = bx
        x_new[i, 1] = by
        v[i, 0] = vx
        v[i, 1] = vy
        if dim == 3:
            x_new[i, 2] = bz
            v[i, 2] = vz
        hit[i] = h


# ------------------------------------------------------------------------------------------------
# obstacles


def _rotation(dimension: int, rotate_deg) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), angles (3,) degrees). 3D: extrinsic x, then y, then z (R = Rz Ry Rx)."""
    r = np.atleast_1d(np.asarray(rotate_deg, dtype=np.float64)).ravel()
    if r.size == 1:
        r = np.array([0.0, 0.0, r[0]]) if dimension == 2 else None
    if r is None or r.size != 3 or not np.all(np.isfinite(r)):
        raise ValueError(f"rotate_deg must be 3 finite angles (degrees), got {rotate_deg!r}")
    if dimension == 2 and (r[0] != 0 or r[1] != 0):
        raise ValueError(f"a 2D obstacle turns about z only; got rotate_deg = {rotate_deg!r}")
    rx, ry, rz = np.radians(r)
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx, r


def _translation(dimension: int, translate) -> np.ndarray:
    t = np.asarray(translate, dtype=np.float64).ravel()
    if t.size == 2 and dimension == 2:
        t = np.array([t[0], t[1], 0.0])
    if t.size != 3 or not np.all(np.isfinite(t)):
        raise ValueError(f"translate must be {dimension} finite numbers, got {translate!r}")
    if dimension == 2 and t[2] != 0:
        raise ValueError(f"a 2D obstacle lies in z = 0; got translate = {translate!r}")
    return t


class Obstacle:
    """A mesh, its distance grid (local frame) and a world pose: x_world = R (s x_local) + t.

    mesh_path: the path as given; mesh: the loaded trimesh (local frame); grid: its DistanceGrid;
    dimension: 2 or 3. The pose changes with `set_pose`, never the grid.
    """

    def __init__(self, mesh, grid: DistanceGrid, dimension: int, mesh_path: str = "<mesh>",
                 translate=(0.0, 0.0, 0.0), rotate_deg=(0.0, 0.0, 0.0), scale: float = 1.0):
        if grid.dimension != dimension:
            raise ValueError(f"grid is {grid.dimension}D, obstacle {dimension}D")
        self.mesh = mesh
        self.grid = grid
        self.dimension = dimension
        self.mesh_path = str(mesh_path)
        self._values_flat = np.ascontiguousarray(grid.values).reshape(-1)
        self._ip = np.empty((1, 4), np.int64)
        self._fp = np.empty((1, 17))
        shape = grid.values.shape + (1,) * (3 - dimension)
        self._ip[0] = (0, *shape)
        self._fp[0, :3] = np.concatenate([grid.origin, np.zeros(3 - dimension)])
        self._fp[0, 3] = grid.spacing
        self._tri_local = None
        self.pose_version = 0
        self.set_pose(translate, rotate_deg, scale)

    @classmethod
    def from_mesh(cls, mesh, dimension: int, spacing: float, translate=(0.0, 0.0, 0.0),
                  rotate_deg=(0.0, 0.0, 0.0), scale: float = 1.0, name: str = "<mesh>",
                  cells_per_spacing: float = CELLS_PER_SPACING) -> "Obstacle":
        """Build from a loaded mesh; `spacing` is the scene's particle spacing h (world metres)."""
        if not (spacing > 0 and math.isfinite(spacing)):
            raise ValueError(f"particle spacing must be positive and finite, got {spacing}")
        if not (scale > 0 and math.isfinite(scale)):
            raise ValueError(f"scale must be positive and finite, got {scale}")
        cell_local = spacing / cells_per_spacing / scale
        margin_local = MARGIN_SPACINGS * spacing / scale + 2 * cell_local
        grid, mesh = _build_grid(mesh, dimension, cell_local, margin_local, name)
        return cls(mesh, grid, dimension, name, translate, rotate_deg, scale)

    @classmethod
    def from_file(cls, path, dimension: int, spacing: float, translate=(0.0, 0.0, 0.0),
                  rotate_deg=(0.0, 0.0, 0.0), scale: float = 1.0,
                  cells_per_spacing: float = CELLS_PER_SPACING) -> "Obstacle":
        """Load `path` and build its grid; `spacing` is the scene's particle spacing h (world
        metres): the grid cell is h / cells_per_spacing at the given scale."""
        mesh = load_mesh(path)
        return cls.from_mesh(mesh, dimension, spacing, translate, rotate_deg, scale, str(path),
                             cells_per_spacing)

    def set_pose(self, translate=None, rotate_deg=None, scale=None) -> None:
        """Move the obstacle (no rebuild). None keeps the current value. In 2D, translate is (x, y)
        and rotate_deg one angle about z (or (0, 0, angle))."""
        if translate is not None:
            self._t = _translation(self.dimension, translate)
        if rotate_deg is not None:
            self._R, self._angles = _rotation(self.dimension, rotate_deg)
        if scale is not None:
            if not (scale > 0 and math.isfinite(scale)):
                raise ValueError(f"scale must be positive and finite, got {scale}")
            self._s = float(scale)
        self._fp[0, 4:13] = self._R.ravel()
        self._fp[0, 13:16] = self._t
        self._fp[0, 16] = self._s
        self.pose_version += 1

    @property
    def translate(self) -> np.ndarray:
        return self._t[: self.dimension].copy()

    @property
    def rotate_deg(self) -> np.ndarray:
        return self._angles.copy()

    @property
    def scale(self) -> float:
        return self._s

    @property
    def matrix(self) -> np.ndarray:
        """4x4 float64 world transform of the mesh's local frame: [[R s, t], [0, 1]]."""
        m = np.eye(4)
        m[:3, :3] = self._R * self._s
        m[:3, 3] = self._t
        return m

    @property
    def cell(self) -> float:
        """Grid cell in world units at the current scale."""
        return self.grid.spacing * self._s

    @property
    def min_skin(self) -> float:
        """Smallest skin for which 'interpolated d >= skin' proves 'outside the mesh' (docstring)."""
        return 0.5 * math.sqrt(self.dimension) * self.cell

    def signed_distance(self, points) -> np.ndarray:
        """World-frame signed distance (N, D) -> (N,), interpolated from the grid."""
        pts = _points(points, self.dimension)
        out = np.empty(len(pts))
        signed_distance_kernel(self._values_flat, self._ip, self._fp, pts, out)
        return out

    def to_local(self, points) -> np.ndarray:
        """World points (N, D) -> local points (N, 3) (z = 0 in 2D)."""
        pts = _points(points, self.dimension)
        p3 = np.zeros((len(pts), 3))
        p3[:, : self.dimension] = pts
        return (p3 - self._t) @ self._R / self._s

    def exact_inside(self, points) -> np.ndarray:
        """Exact generalized winding number w > 0.5 against the mesh (not the grid), (N,) bool.

        Points outside the mesh's box are outside without summing (exact for a closed mesh; for
        one with holes w there is bounded by the holes' solid angle, far below 0.5)."""
        loc = self.to_local(points)
        if self._tri_local is None:
            self._tri_local = np.ascontiguousarray(self.mesh.triangles.reshape(-1, 9), dtype=np.float64)
        lo, hi = self.mesh.bounds
        pad = 1e-9 * float(np.linalg.norm(hi - lo))
        near = np.all((loc >= lo - pad) & (loc <= hi + pad), axis=1)
        inside = np.zeros(len(loc), bool)
        idx = np.flatnonzero(near)
        if len(idx):
            w = np.empty(len(idx))
            winding_exact(self._tri_local, np.ascontiguousarray(loc[idx]), w)
            inside[idx] = w > 0.5
        return inside

    def world_segments(self) -> np.ndarray:
        """2D: the z = 0 section in world coordinates, (M, 2, 2)."""
        if self.dimension != 2:
            raise ValueError("world_segments is for 2D obstacles")
        seg = trimesh.intersections.mesh_plane(self.mesh, plane_normal=[0, 0, 1], plane_origin=[0, 0, 0])
        w = (seg.reshape(-1, 3) * self._s) @ self._R.T + self._t
        return w[:, :2].reshape(-1, 2, 2)


def _points(points, dimension: int) -> np.ndarray:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != dimension:
        raise ValueError(f"points must be (N, {dimension}), got shape {pts.shape}")
    return pts


class ObstacleSet:
    """Obstacles of one scene, packed into flat arrays for the kernels.

    The packed grid values are rebuilt when the list changes; the small pose table whenever an
    obstacle's pose changed (checked on every call, so `obstacle.set_pose` needs no notification).
    `version` counts those changes.
    """

    def __init__(self, obstacles=(), dimension: int | None = None):
        self._obstacles: list[Obstacle] = []
        self.dimension = dimension
        self.version = 0
        self._values = np.zeros(0)
        self._ip = np.zeros((0, 4), np.int64)
        self._fp = np.zeros((0, 17))
        self._poses: tuple = ()
        for ob in obstacles:
            self.add(ob)

    def add(self, obstacle: Obstacle) -> int:
        if self.dimension is None:
            self.dimension = obstacle.dimension
        if obstacle.dimension != self.dimension:
            raise ValueError(f"a {obstacle.dimension}D obstacle in a {self.dimension}D set")
        self._obstacles.append(obstacle)
        self._repack_values()
        return len(self._obstacles) - 1

    def remove(self, index: int) -> None:
        del self._obstacles[index]
        self._repack_values()

    def __len__(self) -> int:
        return len(self._obstacles)

    def __iter__(self):
        return iter(self._obstacles)

    def __getitem__(self, index: int) -> Obstacle:
        return self._obstacles[index]

    def _repack_values(self) -> None:
        obs = self._obstacles
        self._values = np.concatenate([o._values_flat for o in obs]) if obs else np.zeros(0)
        self._ip = np.zeros((len(obs), 4), np.int64)
        off = 0
        for k, o in enumerate(obs):
            self._ip[k] = o._ip[0]
            self._ip[k, 0] = off
            off += o._values_flat.size
        self._poses = ()
        self._packed()

    def _packed(self):
        poses = tuple((id(o), o.pose_version) for o in self._obstacles)
        if poses != self._poses:
            self._fp = np.concatenate([o._fp for o in self._obstacles]) if self._obstacles else np.zeros((0, 17))
            self._poses = poses
            self.version += 1
        return self._values, self._ip, self._fp

    @property
    def min_skin(self) -> float:
        return max((o.min_skin for o in self._obstacles), default=0.0)

    def _pts(self, points) -> np.ndarray:
        return _points(points, self.dimension or np.shape(points)[-1])

    def signed_distance(self, points) -> np.ndarray:
        """Min over obstacles of the world signed distance, (N, D) -> (N,); inf with none."""
        pts = self._pts(points)
        out = np.full(len(pts), np.inf)
        if self._obstacles:
            signed_distance_kernel(*self._packed(), pts, out)
        return out

    def deepest_penetration(self, points) -> float:
        """max over points of -signed distance, 0 when none is inside."""
        if len(self._obstacles) == 0 or len(points) == 0:
            return 0.0
        return max(0.0, float(-self.signed_distance(points).min()))

    def exact_inside(self, points) -> np.ndarray:
        """(N,) bool: inside any mesh by the exact winding number (not the grid)."""
        pts = self._pts(points)
        inside = np.zeros(len(pts), bool)
        for o in self._obstacles:
            inside |= o.exact_inside(pts)
        return inside

    def collide(self, x_old, x_new, v, skin: float, restitution: float = 1.0) -> int:
        """Rule (d): after x_new = x_old + v dt, reflect particles at obstacles, IN PLACE on x_new
        and v (float64 (N, D)). On return every particle has interpolated d >= max(skin, min_skin)
        and none has crossed an obstacle. A particle whose x_old is closer than that is first
        pushed out along the gradient. Returns the number of particles that hit."""
        if not self._obstacles or len(x_new) == 0:
            return 0
        for name, a in (("x_old", x_old), ("x_new", x_new), ("v", v)):
            if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 2
                    and a.shape == (len(x_new), self.dimension)):
                raise ValueError(f"{name} must be a float64 array of shape (N, {self.dimension})")
        if not (0.0 <= restitution <= 1.0):
            raise ValueError(f"restitution must be in [0, 1], got {restitution}")
        if not (skin >= 0.0 and math.isfinite(skin)):
            raise ValueError(f"skin must be >= 0 and finite, got {skin}")
        # Below min_skin a plate thinner than a cell may leak and "outside the field" stops
        # proving "outside the mesh" (module docstring), so the skin is raised to it: the contract
        # d >= skin still holds, particles just keep a little farther off than asked.
        skin = max(float(skin), self.min_skin)
        hit = np.zeros(len(x_new), np.int8)
        collide_kernel(*self._packed(), x_old, x_new, v, skin, float(restitution), 0.125 * skin,
                       MAX_BOUNCES, hit)
        return int(hit.sum())
