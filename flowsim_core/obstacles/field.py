"""The packed distance field of an obstacle set, and the collision kernels on it (rule (d)).

MODEL.md §1 rule (d), "Collisions". The kernels read every obstacle of a set from three flat
arrays (the layout below), packed by `ObstacleSet`: the grids' values, each grid's place and
shape, and each obstacle's grid geometry and world pose. A pose change rebuilds the small pose
table only, never a grid.

Collision (`ObstacleSet.collide`), after x_new = x_old + v dt: each particle's segment is
sphere-traced against the interpolated field (step (d - skin)/L with L the field's Lipschitz bound
inside and outside the grid, DistanceGrid.lipschitz, never below skin/8), so no thin feature is skipped
at any speed; the first crossing of d = skin is bisected, the normal is the normalised gradient of
the interpolant, the normal parts of v and of the remaining path are flipped and scaled by the
restitution e, and the reflected remainder is traced again (MAX_BOUNCES). A particle still
colliding after that (a corner) stays at its last hit point, which is outside by construction
and nearer the true path than x_old; a final check falls back to x_old should it still read
d < skin.

Outside the grid box the field is continued as (distance to the box) + (the interpolated value at
the nearest box point): continuous, positive (the box lies a margin of 2 h + 2 cells beyond the
mesh, `obstacle.MARGIN_SPACINGS`, more than any skin), and by the triangle inequality an upper
bound of the true distance up to interpolation error, so nothing collides out there and sphere
tracing crosses it in long steps.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..domain import wall_row, wall_stray
from ..jit import JIT

MAX_BOUNCES = 3
# Sphere tracing stops after this many steps (or after length / min_step + 2, which any finite path
# needs at most): a path that runs along a surface within the skin for 65536 minimum steps (8192
# skins) is longer than any obstacle grid's perimeter, so only a runaway path meets the cap.
MAX_TRACE_STEPS = 1 << 16
# _trace's outcome, and collide_kernel's hit[i]: the path was clear, it hit, or it could not be traced
TRACE_CLEAR, TRACE_HIT, TRACE_LOST = 0, 1, 2

# The packed layout, K obstacles (named columns; numba compiles them as constants).
#
# values (sum of the grids' sizes,) float64: every grid's values, flattened (C order), one after
# the other.
#
# ip (K, GRID_COLUMNS) int64: where obstacle k's grid lies in `values`, and its shape.
GRID_OFFSET = 0  # index of its node (0, 0, 0) in `values`
GRID_NX, GRID_NY, GRID_NZ = 1, 2, 3  # nodes along x, y, z (nz = 1 in 2D)
GRID_COLUMNS = 4
#
# fp (K, POSE_COLUMNS) float64, the pose table: obstacle k's grid in its local frame, and its pose
# x_world = R (s x_local) + t.
POSE_ORIGIN_X, POSE_ORIGIN_Y, POSE_ORIGIN_Z = 0, 1, 2  # grid node 0 (local; z = 0 in 2D)
POSE_SPACING = 3  # grid spacing (local)
POSE_R00, POSE_R01, POSE_R02 = 4, 5, 6  # R (local -> world), row-major: R_ij is 4 + 3 i + j
POSE_R10, POSE_R11, POSE_R12 = 7, 8, 9
POSE_R20, POSE_R21, POSE_R22 = 10, 11, 12
POSE_TX, POSE_TY, POSE_TZ = 13, 14, 15  # translation t (world)
POSE_SCALE = 16  # uniform scale s
# derived from the columns above by `derive_grid_map` (the kernels multiply where they would divide):
# u = A (x_world - t) - origin / spacing, the point's place in grid cells, with A = R^T / (s spacing)
POSE_A00, POSE_A01, POSE_A02 = 17, 18, 19
POSE_A10, POSE_A11, POSE_A12 = 20, 21, 22
POSE_A20, POSE_A21, POSE_A22 = 23, 24, 25
POSE_UX, POSE_UY, POSE_UZ = 26, 27, 28  # origin / spacing
POSE_CELL = 29  # s spacing: a grid cell in world metres
POSE_COLUMNS = 30
# the same columns as slices, for packing (Python only)
POSE_ORIGIN = slice(POSE_ORIGIN_X, POSE_ORIGIN_Z + 1)
POSE_ROTATION = slice(POSE_R00, POSE_R22 + 1)
POSE_TRANSLATION = slice(POSE_TX, POSE_TZ + 1)
GRID_SHAPE = slice(GRID_NX, GRID_NZ + 1)


def derive_grid_map(fp: np.ndarray) -> None:
    """Fill the derived columns of pose rows `fp` (K, POSE_COLUMNS) from their pose and grid columns."""
    rotation = fp[:, POSE_ROTATION].reshape(-1, 3, 3)
    cell = fp[:, POSE_SCALE] * fp[:, POSE_SPACING]
    fp[:, POSE_A00:POSE_A22 + 1] = (rotation.transpose(0, 2, 1) / cell[:, None, None]).reshape(-1, 9)
    fp[:, POSE_UX:POSE_UZ + 1] = fp[:, POSE_ORIGIN] / fp[:, POSE_SPACING, None]
    fp[:, POSE_CELL] = cell


@numba.njit(inline="always", **JIT)
def _grid_place(fp, k, x, y, z):
    """World point -> its place in obstacle k's grid, in cells (node (0, 0, 0) at 0)."""
    dx = x - fp[k, POSE_TX]
    dy = y - fp[k, POSE_TY]
    dz = z - fp[k, POSE_TZ]
    return (fp[k, POSE_A00] * dx + fp[k, POSE_A01] * dy + fp[k, POSE_A02] * dz - fp[k, POSE_UX],
            fp[k, POSE_A10] * dx + fp[k, POSE_A11] * dy + fp[k, POSE_A12] * dz - fp[k, POSE_UY],
            fp[k, POSE_A20] * dx + fp[k, POSE_A21] * dy + fp[k, POSE_A22] * dz - fp[k, POSE_UZ])


@numba.njit(inline="always", **JIT)
def _sdf_one(values, ip, fp, k, x, y, z):
    """World-frame signed distance of obstacle k at (x, y, z) and its gradient (unnormalised, in
    the grid's units per cell: only its direction is used)."""
    off = ip[k, GRID_OFFSET]
    nx = ip[k, GRID_NX]
    ny = ip[k, GRID_NY]
    nz = ip[k, GRID_NZ]
    ux, uy, uz = _grid_place(fp, k, x, y, z)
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
        gx = (1 - fy) * (v10 - v00) + fy * (v11 - v01)
        gy = (1 - fx) * (v01 - v00) + fx * (v11 - v10)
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
        gx = c1 - c0
        gy = (1 - fx) * (c01 - c00) + fx * (c11 - c10)
        e00 = v001 - v000
        e01 = v011 - v010
        e10 = v101 - v100
        e11 = v111 - v110
        gz = (1 - fx) * ((1 - fy) * e00 + fy * e01) + fx * ((1 - fy) * e10 + fy * e11)
    if outside > 0.0:  # continued outside the box: the gradient points away from the box
        d += outside * fp[k, POSE_SPACING]
        gx = ox / outside
        gy = oy / outside
        gz = oz / outside
    # world: distance scales with s, gradient rotates with R (s cancels: d_w(p) = s d_l(p / s))
    wx = fp[k, POSE_R00] * gx + fp[k, POSE_R01] * gy + fp[k, POSE_R02] * gz
    wy = fp[k, POSE_R10] * gx + fp[k, POSE_R11] * gy + fp[k, POSE_R12] * gz
    wz = fp[k, POSE_R20] * gx + fp[k, POSE_R21] * gy + fp[k, POSE_R22] * gz
    return fp[k, POSE_SCALE] * d, wx, wy, wz


@numba.njit(inline="always", **JIT)
def _box_distance(ip, fp, k, x, y, z):
    """World distance from (x, y, z) to obstacle k's grid box: a lower bound of its field (which
    out there is that distance plus a positive boundary value), read from the pose alone, without
    touching the grid."""
    ux, uy, uz = _grid_place(fp, k, x, y, z)
    ox = ux - min(max(ux, 0.0), ip[k, GRID_NX] - 1.0)
    oy = uy - min(max(uy, 0.0), ip[k, GRID_NY] - 1.0)
    oz = uz - min(max(uz, 0.0), ip[k, GRID_NZ] - 1.0)
    return fp[k, POSE_CELL] * math.sqrt(ox * ox + oy * oy + oz * oz)


@numba.njit(inline="always", **JIT)
def _box_distance_min(ip, fp, x, y, z):
    """Min over obstacles of _box_distance: a lower bound of the whole set's field."""
    best = np.inf
    for k in range(ip.shape[0]):
        best = min(best, _box_distance(ip, fp, k, x, y, z))
    return best


# A call, not inlined into its seven call sites (the collision kernels, _trace): inlined, the serial
# collision kernel alone took 40 s to compile cold (3 s as a call), and the kernels run as fast
# (stream-3d's draft water, 13k particles: 1.2-1.6 ms a pass either way, results bit-identical).
@numba.njit(**JIT)
def _sdf_min(values, ip, fp, x, y, z):
    """Min over obstacles of the signed distance, with the gradient of the nearest one.

    With several obstacles, the one whose grid box is nearest is read first; then an obstacle whose
    box lies no nearer than the best distance so far cannot be the nearest (its field is at least
    its box distance) and its grid is not read: a point near one rock of several reads one grid.
    The result is the same as reading every grid in order (a tie goes to the lower index)."""
    n = ip.shape[0]
    first = 0
    if n > 1:
        nearest_box = np.inf
        for k in range(n):
            box = _box_distance(ip, fp, k, x, y, z)
            if box < nearest_box:
                nearest_box = box
                first = k
    best, bx, by, bz = _sdf_one(values, ip, fp, first, x, y, z)
    best_k = first
    for k in range(n):
        if k == first:
            continue
        box = _box_distance(ip, fp, k, x, y, z)
        if box > 0.0 and box >= best:  # inside its box (0) a field may lie below any bound
            continue
        d, gx, gy, gz = _sdf_one(values, ip, fp, k, x, y, z)
        if d < best or (d == best and k < best_k):
            best = d
            best_k = k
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
    """Sphere-trace p0 -> p1 (d(p0) = d0 >= skin). Returns (status, f): TRACE_HIT and the path
    fraction of the last point found with d >= skin before the first crossing of d = skin
    (bisected); TRACE_CLEAR and 1; or TRACE_LOST and 0 for a path that cannot be traced: its length
    is not finite (a velocity or a step that overflowed), or it needs more than MAX_TRACE_STEPS."""
    ex = p1x - p0x
    ey = p1y - p0y
    ez = p1z - p0z
    length = math.sqrt(ex * ex + ey * ey + ez * ez)
    if length == 0.0:
        return TRACE_CLEAR, 1.0
    if not (math.isfinite(length) and math.isfinite(d0)):
        return TRACE_LOST, 0.0  # inf or nan: every step would land on p0 again, for ever
    # each step but the last advances at least min_step, so this many always reach the end
    budget = float(MAX_TRACE_STEPS)
    if min_step > 0.0:
        budget = min(budget, length / min_step + 2.0)
    t = 0.0
    d = d0
    for _ in range(int(budget)):
        # the field is lip-Lipschitz, so no point within (d - skin)/lip of here has d < skin: when
        # that reaches the path's end, the rest is clear (most paths, far from any obstacle, end here)
        clear = (d - skin) / lip
        if t + clear >= length:
            return TRACE_CLEAR, 1.0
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
            return TRACE_HIT, lo / length
        if tn >= length:
            return TRACE_CLEAR, 1.0
        if math.isnan(dn):  # the field read nan: no step from here is safe
            return TRACE_LOST, 0.0
        t = tn
        d = dn
    return TRACE_LOST, 0.0


@numba.njit(inline="always", **JIT)
def _collide_one(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip):
    """collide_kernel's work for particle i: here, inlined, only the test that its clearance
    covers its move, which most particles pass; the rest in _collide_traced."""
    ex = x_new[i, 0] - x_old[i, 0]
    ey = x_new[i, 1] - x_old[i, 1]
    ez = x_new[i, 2] - x_old[i, 2] if x_old.shape[1] == 3 else 0.0
    length = math.sqrt(ex * ex + ey * ey + ez * ez)
    if clearance[i] >= length:
        clearance[i] -= length
        return
    _collide_traced(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip)


# A call, as _sdf_min is: the collision kernels and the strays' passes (_settle_stray) each inline
# only _collide_one's test, so that this body is compiled once, not in each of them (inlined in the
# three, a cold compile of the collision kernels took 47 s)
@numba.njit(**JIT)
def _collide_traced(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip):
    """_collide_one for a particle whose clearance does not cover its move."""
    dim = x_old.shape[1]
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
    length = math.sqrt(ex * ex + ey * ey + ez * ez)
    box = _box_distance_min(ip, fp, ax, ay, az)
    if box - skin >= length:
        # far from every grid box: the field is at least the box distance, which is 1-Lipschitz,
        # so the whole path stays beyond the skin
        clearance[i] = box - skin - length
        return
    clearance[i] = 0.0
    oldx, oldy, oldz = ax, ay, az
    h = 0
    d, gx, gy, gz = _sdf_min(values, ip, fp, ax, ay, az)
    if d - skin >= lip * length:  # the path stays clear (_trace's first test)
        clearance[i] = (d - skin) / lip - length
        return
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
            status, f = _trace(values, ip, fp, ax, ay, az, bx, by, bz, d, skin, min_step, lip)
            if status == TRACE_LOST:
                # a path that cannot be traced (its length overflowed): the particle stays where
                # its path began, outside, and stops; hit[i] = TRACE_LOST counts it
                h = TRACE_LOST
                bx, by, bz = oldx, oldy, oldz
                vx = 0.0
                vy = 0.0
                vz = 0.0
                break
            if status == TRACE_CLEAR:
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
        if h == 1:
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


@numba.njit(inline="always", **JIT)
def _walls_then_obstacles_one(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance,
                              lip, walls, lower, upper, open_mask, wall_skin, stray_passes, left, stray_lost):
    """collide_kernel's work for particle i: the walls (where `walls`), the obstacles, then the
    strays' passes (boundaries' module docstring)."""
    if walls and wall_row(x_new, v, i, lower, upper, open_mask, restitution, wall_skin):
        left[i] = True
    _collide_one(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip)
    if walls and hit[i] != 0:
        _settle_stray(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip,
                      lower, upper, open_mask, wall_skin, stray_passes, left, stray_lost)


@numba.njit(**JIT)  # a call: only the few particles that an obstacle moved come here
def _settle_stray(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip,
                  lower, upper, open_mask, wall_skin, stray_passes, left, stray_lost):
    """Particle i, which an obstacle has just moved: if that left it beyond a wall, or within the
    wall's skin, walls then obstacles again, its path traced afresh from x_old (its clearance
    unknown), at most `stray_passes` times; one still beyond a wall then goes back to x_old. Its
    clearance is then 0 (moved after the bound was taken: only d >= skin is known). hit[i] keeps
    the first pass's outcome; a path lost in these passes counts in stray_lost[i]."""
    gone, near = wall_stray(x_new, i, lower, upper, open_mask, wall_skin)
    if gone:
        left[i] = True
    if left[i] or not near:
        return
    first = hit[i]
    clearance[i] = 0.0
    for _ in range(stray_passes):
        if wall_row(x_new, v, i, lower, upper, open_mask, restitution, wall_skin):
            left[i] = True
        clearance[i] = -1.0
        _collide_one(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip)
        clearance[i] = 0.0
        if hit[i] == TRACE_LOST:
            stray_lost[i] += 1
        hit[i] = first
        gone, near = wall_stray(x_new, i, lower, upper, open_mask, wall_skin)
        if gone:
            left[i] = True
        if left[i] or not near:
            return
    for d in range(x_new.shape[1]):  # still beyond a wall: back to where its step began, clear of everything
        x_new[i, d] = x_old[i, d]


@numba.njit(parallel=True, **JIT)
def collide_kernel(values, ip, fp, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip,
                   walls, lower, upper, open_mask, wall_skin, stray_passes, left, stray_lost):
    """Rule (d), reflection at obstacles, in place on x_new and v (N, D); hit[i] = 1 if i hit,
    TRACE_LOST if its path could not be traced (it is then put back at x_old, at rest).

    clearance (N,), in and out: how far each particle may move, in any direction, and stay clear of
    every obstacle's skin: from x_old on the way in (negative: not known), from x_new on the way out
    (0 where only the contract d >= skin is known). A particle whose clearance covers its move is
    clear without reading a grid or a pose: repeated calls on small moves (PBF's iterations, the
    next step's) touch only the particles near a surface. Far from the grid boxes the clearance is
    the box distance less the skin (the field is at least the box distance, which is 1-Lipschitz);
    near a surface, (d - skin) / lip (lip: a Lipschitz bound of the field, DistanceGrid.lipschitz).

    With `walls`, each particle first meets the box's walls (domain.collide_walls, `wall_skin`;
    left[i] set beyond an open face) and after the obstacles the strays' passes (_settle_stray),
    so that rule (d) is one pass over the particles; without, left and stray_lost are not read."""
    for i in numba.prange(x_old.shape[0]):
        _walls_then_obstacles_one(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance,
                                  lip, walls, lower, upper, open_mask, wall_skin, stray_passes, left, stray_lost)


@numba.njit(**JIT)
def collide_kernel_serial(values, ip, fp, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance, lip,
                          walls, lower, upper, open_mask, wall_skin, stray_passes, left, stray_lost):
    """collide_kernel on the calling thread, for a few particles (jit.SERIAL_BELOW)."""
    for i in range(x_old.shape[0]):
        _walls_then_obstacles_one(values, ip, fp, i, x_old, x_new, v, skin, restitution, min_step, max_bounces, hit, clearance,
                                  lip, walls, lower, upper, open_mask, wall_skin, stray_passes, left, stray_lost)
