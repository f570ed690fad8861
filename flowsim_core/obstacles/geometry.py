"""Exact geometry of triangles: solid angle, point-triangle distance and the winding number.

Sign of the distance field: the generalized winding number w (a sum of triangle solid angles,
van Oosterom & Strackee 1983), inside iff w > 0.5. Unlike ray parity it degrades gracefully for
meshes that are not watertight (a hole lowers w near the hole only). `winding_exact` is the exact
sum (used by `Obstacle.exact_inside`); the grid build uses the hierarchical version in `bvh.py`.

Triangles are rows of a (F, 9) float64 array: the three corners' xyz, one after the other.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..jit import JIT

_FOUR_PI = 4.0 * math.pi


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
