"""Position Based Fluids' numba kernels and their numpy twins (MODEL.md §4; the step and its
settings are flowsim_core.pbf). The kernels run over the particles in cell order and the
neighbour list of the step's predicted positions; each has a numpy twin on dense pairs (for small
N) below it, and tests/test_pbf.py holds each pair equal.

The pair kernels read positions (and XSPH velocities) in three columns, a 2D scene's with z = 0
(`three_columns`): with a branch on the dimension inside them, their loops ran 2x slower (the
delta pass's neighbour loop 0.89 against 0.46 ms at 8,000 particles).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .domain import in_box
from .jit import JIT
from .neighbours import gather_block

SCORR_N = 4  # the paper's exponent of s_corr
SCORR_DQ = 0.2  # the paper's dq, as a fraction of h_k


def three_columns(a: np.ndarray) -> np.ndarray:
    """`a` (N, 3) itself, or a 2D scene's (N, 2) with a zero z column (the module docstring)."""
    return a if a.shape[1] == 3 else np.hstack([a, np.zeros((len(a), 1))])


def kernel_constants(h: float, dimension: int) -> tuple[float, float]:
    """(poly6 W(r) / (h^2 - r^2)^3, spiky |gradW(r)| / (h - r)^2): each kernel integrates to 1
    over the ball (3D) or disc (2D) of radius h (Müller et al. 2003)."""
    if dimension == 3:
        return 315.0 / (64.0 * math.pi * h**9), 45.0 / (math.pi * h**6)
    return 4.0 / (math.pi * h**8), 30.0 / (math.pi * h**5)


# --------------------------------------------------------------------------------------------------
# Kernels (particles in cell order; each has a numpy twin below, tests/test_pbf.py holds them equal)


@numba.njit(**JIT)  # a pass of a few operations a particle: on the calling thread (jit.py)
def hold_kernel(x, v, v_pred, lo, hi, vel, coast, held):
    """A particle in a zone is held: v_pred = the zone's velocity (an emitter) or v (a sink, which
    wins where zones overlap, as in water_kernels.hold_zones_kernel); faces count as inside."""
    n, dim = x.shape
    for i in range(n):
        for z in range(lo.shape[0]):
            if in_box(x, i, lo[z], hi[z]):
                held[i] = True
                for d in range(dim):
                    v_pred[i, d] = v[i, d] if coast[z] else vel[z, d]


@numba.njit(parallel=True, fastmath=True, **JIT)
def neighbour_list_kernel(x, cell_start, origin, cell_size, dims, chunks, block, radius, nbr, count):
    """count[i] = the number of j != i closer than `radius`, and the first nbr.shape[1] of them
    (in cell order) into nbr[i]. Chunks of whole cells: the 3^D block around a cell is gathered once
    (neighbours.gather_block; `block` = the most any holds), then each particle of the cell runs
    over it, as in water_kernels.water_velocity_kernel."""
    dim = x.shape[1]
    capacity = nbr.shape[1]
    r2max = radius * radius
    for chunk in numba.prange(chunks.shape[0] - 1):
        bx = np.zeros(block)
        by = np.zeros(block)
        bz = np.zeros(block)
        bj = np.zeros(block, dtype=np.int32)
        row_buffer = np.zeros(block + 1, dtype=np.int32)
        for c in range(chunks[chunk], chunks[chunk + 1]):
            if cell_start[c] == cell_start[c + 1]:
                continue
            m, base = gather_block(c, x, cell_start, origin, cell_size, dims, r2max, bx, by, bz, bj)
            for i in range(cell_start[c], cell_start[c + 1]):
                k_self = base + i - cell_start[c]
                px = x[i, 0]
                py = x[i, 1]
                pz = x[i, 2] if dim == 3 else 0.0
                out = 0
                for k in range(m):  # branch-free: write every candidate, keep it by moving on
                    dx = px - bx[k]
                    dy = py - by[k]
                    dz = pz - bz[k]
                    row_buffer[out] = bj[k]
                    out += dx * dx + dy * dy + dz * dz < r2max and k != k_self
                count[i] = out
                for k in range(min(out, capacity)):
                    nbr[i, k] = row_buffer[k]


@numba.njit(inline="always", fastmath=True, **JIT)
def _near_plane(x, i, box, h, d):
    """(1, plane) if a wall of axis d is within h of particle i (the nearer where two are), else (0, 0)."""
    walls = int(box[2, d])
    lo = x[i, d] - box[0, d]
    hi = box[1, d] - x[i, d]
    if (walls & 1) and lo < h and not ((walls & 2) and hi < lo):
        return 1, box[0, d]
    if (walls & 2) and hi < h:
        return 1, box[1, d]
    return 0, 0.0


@numba.njit(inline="always", fastmath=True, **JIT)
def mirror_planes(x, i, box, h):
    """(near, p0, p1, p2): bit d of `near` set where a wall is within h of particle i on axis d,
    p_d that wall's plane. No NaN flags: the kernels run fastmath."""
    n0, p0 = _near_plane(x, i, box, h, 0)
    n1, p1 = _near_plane(x, i, box, h, 1)
    n2, p2 = _near_plane(x, i, box, h, 2) if x.shape[1] == 3 else (0, 0.0)
    return n0 | (n1 << 1) | (n2 << 2), p0, p1, p2


@numba.njit(inline="always", fastmath=True, **JIT)
def _image(xj, plane, mirrored):
    """A coordinate of a neighbour's image: reflected in the plane on a mirrored axis."""
    return 2.0 * plane - xj if mirrored else xj


# The kernels below run over particle i's neighbours j, then over its image list (image_list_kernel:
# the images of i and its neighbours in the walls near i, mirror_planes; `mask` picks the axes an
# image is mirrored on). Like the neighbour list, the image list is found once a step, at x*; it
# reaches past h by a skin (pbf.IMAGE_SKIN_MOVES) so that an image moving into the support during
# the iterations counts, and one beyond h adds nothing. (Found per iteration among all
# neighbours instead, the images cost 1.4x as much in the constraint passes of the calibrated 3D dam
# break: 2.9 against 2.0 ms an iteration at 8,000 particles.) The walls are
# mirrors (free slip): on the rest lattice the images continue it exactly, so rho = rho0 up to the
# walls, edges and corners; beside a thin sheet they are a thin sheet, so a wall adds no density the
# water lacks. An image moves with its particle, so it enters every sum as a neighbour does,
# lambda_j included (for i's own image, d(x_i - M x_i)/dx_i = 2: lambda_i + lambda_i), and the
# projection stays a sum of constraint gradients (without that, a resting column gains energy).


@numba.njit(inline="always", fastmath=True, **JIT)
def _pair(dx, dy, dz, h, poly6, spiky):
    """(W, s, r^2) of a pair at separation (dx, dy, dz): gradW = s (dx, dy, dz), toward the
    other particle; W = s = 0 from h on, s = 0 at r = 0."""
    r2 = dx * dx + dy * dy + dz * dz
    t = max(h * h - r2, 0.0)
    r = math.sqrt(r2)
    q = max(h - r, 0.0)
    return poly6 * t * t * t, -spiky * q * q / max(r, 1e-300), r2


@numba.njit(inline="always", fastmath=True, **JIT)
def _image_offset(x, i, j, p0, p1, p2, m0, m1, m2):
    """x_i - (the image of x_j mirrored on the axes m0, m1, m2 in the planes p0, p1, p2)."""
    dx = x[i, 0] - _image(x[j, 0], p0, m0)
    dy = x[i, 1] - _image(x[j, 1], p1, m1)
    dz = x[i, 2] - _image(x[j, 2], p2, m2)
    return dx, dy, dz


@numba.njit(parallel=True, fastmath=True, **JIT)
def image_list_kernel(x, nbr, count, box, reach, images, image_count, planes):
    """The images within `reach` of particle i (h_k plus a skin), in the walls within `reach` of
    it, found once a step from the same positions as its neighbours and kept for the step's
    iterations: image_count[i] entries, the first images.shape[1] of them in images[i] as
    8 j + mask (j = i: i's own image; `mask` the axes mirrored), and planes[i] the walls' planes
    (mirror_planes)."""
    n, dim = x.shape
    capacity = images.shape[1]
    for i in numba.prange(n):
        near, p0, p1, p2 = mirror_planes(x, i, box, reach)
        planes[i, 0] = p0
        planes[i, 1] = p1
        planes[i, 2] = p2
        out = 0
        for mask in range(1, 1 << dim):
            if mask & near != mask:
                continue
            for k in range(-1, count[i]):
                j = np.int64(i) if k < 0 else np.int64(nbr[i, k])
                dx, dy, dz = _image_offset(x, i, j, p0, p1, p2, mask & 1, mask & 2, mask & 4)
                if dx * dx + dy * dy + dz * dz < reach * reach:  # most images lie beyond it
                    if out < capacity:
                        images[i, out] = 8 * j + mask
                    out += 1
        image_count[i] = out


@numba.njit(inline="always", fastmath=True, **JIT)
def _neighbour_at(x, i, nbr, k):
    """(j, x_i - x_j) for i's k-th neighbour, j unsigned: no wraparound check on the gathers."""
    j = np.uint64(nbr[i, k])
    return j, x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]


@numba.njit(inline="always", fastmath=True, **JIT)
def _image_at(x, i, entry, planes):
    """(j, mask, x_i - the image of x_j) for an entry 8 j + mask of i's image list."""
    j = np.int64(entry >> 3)
    mask = entry & 7
    dx, dy, dz = _image_offset(x, i, j, planes[i, 0], planes[i, 1], planes[i, 2], mask & 1, mask & 2, mask & 4)
    return j, mask, dx, dy, dz


# Each kernel's two loops, over the neighbours and over the images, are functions of their own, not
# inlined: compiled as one loop nest, the neighbour loop ran 1.6x slower (lambda's pass 0.83 against
# 0.52 ms at 8,000 particles of the calibrated 3D dam break).


@numba.njit(fastmath=True, **JIT)
def _density_sums(x, i, nbr, count, h, poly6, spiky):
    """(rho, rho0 grad_i C_i (3), rho0^2 sum_j |grad_j C_i|^2) over i's neighbours. Pairs of the
    list farther than h apart (they moved) add nothing."""
    rho = gx = gy = gz = g2 = 0.0
    for k in range(count[i]):
        j, dx, dy, dz = _neighbour_at(x, i, nbr, k)
        w, s, r2 = _pair(dx, dy, dz, h, poly6, spiky)
        rho += w
        gx += s * dx
        gy += s * dy
        gz += s * dz
        g2 += s * s * r2
    return rho, gx, gy, gz, g2


@numba.njit(fastmath=True, **JIT)
def _image_density_sums(x, i, images, image_count, planes, h, poly6, spiky):
    """_density_sums over i's images: its own image's gradient counts twice and adds no g2 term
    (d(x_i - M x_i)/dx_i = 2; the cross terms left out)."""
    rho = gx = gy = gz = g2 = 0.0
    for k in range(image_count[i]):
        j, _, dx, dy, dz = _image_at(x, i, images[i, k], planes)
        if dx * dx + dy * dy + dz * dz >= h * h:
            continue  # listed within the reach, now beyond h: nothing to add, so skip the sqrt
        w, s, r2 = _pair(dx, dy, dz, h, poly6, spiky)
        rho += w
        if j == i:
            s *= 2.0
        else:
            g2 += s * s * r2
        gx += s * dx
        gy += s * dy
        gz += s * dz
    return rho, gx, gy, gz, g2


@numba.njit(parallel=True, fastmath=True, **JIT)
def pbf_lambda_kernel(x, nbr, count, images, image_count, planes, h, poly6, spiky, rho0, eps, c_floor, lam_out, density_out):
    """Eq. (1), (11): lam_out[i] = lambda_i and density_out[i] = rho_i / rho0, for every i from the
    same positions x, with C_i floored at c_floor (0: unilateral; -1: the paper's C)."""
    for i in numba.prange(x.shape[0]):
        rho, gx, gy, gz, g2 = _density_sums(x, i, nbr, count, h, poly6, spiky)
        rho_m, gx_m, gy_m, gz_m, g2_m = _image_density_sums(x, i, images, image_count, planes, h, poly6, spiky)
        rho += rho_m + poly6 * h**6  # self: W(0)
        gx += gx_m
        gy += gy_m
        gz += gz_m
        density_out[i] = rho / rho0
        c = max(rho / rho0 - 1.0, c_floor)
        lam_out[i] = -c / ((gx * gx + gy * gy + gz * gz + g2 + g2_m) / (rho0 * rho0) + eps)


@numba.njit(inline="always", fastmath=True, **JIT)
def _scorr(w, scorr_scale, inv_w_dq, scorr_shift):
    """Eq. (13), less its value at the rest spacing: -scorr_scale max((W / W(dq))^4 - shift, 0)."""
    ratio = w * inv_w_dq
    ratio *= ratio
    return -scorr_scale * max(ratio * ratio - scorr_shift, 0.0)  # n = SCORR_N = 4


@numba.njit(fastmath=True, **JIT)
def _move_sums(x, i, nbr, count, lam, h, poly6, spiky, scorr_scale, inv_w_dq, scorr_shift):
    """rho0 dx_i over i's neighbours (Eq. 12, 14). (The s_corr constants come as three numbers: as
    a tuple, the loop ran 1.9x slower.)"""
    li = lam[i]
    mx = my = mz = 0.0
    for k in range(count[i]):
        j, dx, dy, dz = _neighbour_at(x, i, nbr, k)
        w, s, _ = _pair(dx, dy, dz, h, poly6, spiky)
        s *= li + lam[j] + _scorr(w, scorr_scale, inv_w_dq, scorr_shift)
        mx += s * dx
        my += s * dy
        mz += s * dz
    return mx, my, mz


@numba.njit(fastmath=True, **JIT)
def _image_move_sums(x, i, images, image_count, planes, lam, h, poly6, spiky, scorr_scale, inv_w_dq, scorr_shift):
    """_move_sums over i's images."""
    li = lam[i]
    mx = my = mz = 0.0
    for k in range(image_count[i]):
        j, _, dx, dy, dz = _image_at(x, i, images[i, k], planes)
        if dx * dx + dy * dy + dz * dz >= h * h:
            continue  # beyond h: nothing to add (as in _image_density_sums)
        w, s, _ = _pair(dx, dy, dz, h, poly6, spiky)
        s *= li + lam[j] + _scorr(w, scorr_scale, inv_w_dq, scorr_shift)
        mx += s * dx
        my += s * dy
        mz += s * dz
    return mx, my, mz


@numba.njit(parallel=True, fastmath=True, **JIT)
def pbf_delta_kernel(x, nbr, count, images, image_count, planes, lam, held, h, poly6, spiky, rho0, scorr_scale, inv_w_dq,
                     scorr_shift, x_out):
    """Eq. (12)-(14): x_out[i] = x_i + dx_i, with s_corr = -scorr_scale max((W(r) / W(dq))^4 -
    scorr_shift, 0) (scorr_scale = k / D_rest, m^2: module docstring); a held particle stays."""
    dim = x_out.shape[1]
    for i in numba.prange(x.shape[0]):
        mx = my = mz = 0.0
        if not held[i]:
            mx, my, mz = _move_sums(x, i, nbr, count, lam, h, poly6, spiky, scorr_scale, inv_w_dq, scorr_shift)
            mx_m, my_m, mz_m = _image_move_sums(x, i, images, image_count, planes, lam, h, poly6, spiky, scorr_scale,
                                                inv_w_dq, scorr_shift)
            mx += mx_m
            my += my_m
            mz += mz_m
        x_out[i, 0] = x[i, 0] + mx / rho0
        x_out[i, 1] = x[i, 1] + my / rho0
        if dim == 3:
            x_out[i, 2] = x[i, 2] + mz / rho0


@numba.njit(fastmath=True, **JIT)
def _xsph_sums(x, v, i, nbr, count, h, poly6):
    """sum_j (v_j - v_i) W_ij over i's neighbours (Eq. 17)."""
    ax = ay = az = 0.0
    for k in range(count[i]):
        j, dx, dy, dz = _neighbour_at(x, i, nbr, k)
        w, _, _ = _pair(dx, dy, dz, h, poly6, 0.0)
        ax += w * (v[j, 0] - v[i, 0])
        ay += w * (v[j, 1] - v[i, 1])
        az += w * (v[j, 2] - v[i, 2])
    return ax, ay, az


@numba.njit(fastmath=True, **JIT)
def _image_xsph_sums(x, v, i, images, image_count, planes, h, poly6):
    """_xsph_sums over i's images, each image's velocity mirrored."""
    ax = ay = az = 0.0
    for k in range(image_count[i]):
        j, mask, dx, dy, dz = _image_at(x, i, images[i, k], planes)
        if dx * dx + dy * dy + dz * dz >= h * h:
            continue  # beyond h: nothing to add (as in _image_density_sums)
        w, _, _ = _pair(dx, dy, dz, h, poly6, 0.0)
        ax += w * ((-v[j, 0] if mask & 1 else v[j, 0]) - v[i, 0])
        ay += w * ((-v[j, 1] if mask & 2 else v[j, 1]) - v[i, 1])
        az += w * ((-v[j, 2] if mask & 4 else v[j, 2]) - v[i, 2])
    return ax, ay, az


@numba.njit(parallel=True, fastmath=True, **JIT)
def xsph_kernel(x, v, nbr, count, images, image_count, planes, held, h, poly6, c_over_rho0, v_out):
    """Eq. (17): v_out[i] = v_i + (c / rho0) sum_j (v_j - v_i) W_ij over the neighbours and their
    images (an image's velocity mirrored), from one snapshot of v; a held particle keeps v_i."""
    dim = v_out.shape[1]
    for i in numba.prange(x.shape[0]):
        ax = ay = az = 0.0
        if not held[i]:
            ax, ay, az = _xsph_sums(x, v, i, nbr, count, h, poly6)
            ax_m, ay_m, az_m = _image_xsph_sums(x, v, i, images, image_count, planes, h, poly6)
            ax += ax_m
            ay += ay_m
            az += az_m
        v_out[i, 0] = v[i, 0] + c_over_rho0 * ax
        v_out[i, 1] = v[i, 1] + c_over_rho0 * ay
        if dim == 3:
            v_out[i, 2] = v[i, 2] + c_over_rho0 * az


# --------------------------------------------------------------------------------------------------
# numpy twins: dense pairs, for small N. `pairs` (N, N) bool is the neighbour list as a matrix.


def pair_matrix(x: np.ndarray, radius: float) -> np.ndarray:
    """The neighbour list by brute force: |x_i - x_j| < radius, i != j."""
    r2 = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1)
    return (r2 < radius * radius) & ~np.eye(len(x), dtype=bool)


def image_pairs(x, v, pairs, box, h, listed):
    """Every (neighbour or image) pair of the kernels, particle by particle: for each i, the list
    of (j (M,), x_i - image of x_j (M, D), image velocities (M, D)) over its neighbours (mask 0) and
    the images of itself and its neighbours in the walls near it. Which images, and in which
    planes, is decided as image_list_kernel decides it: `listed` = (x_list, reach), the positions
    the lists were built from and the image list's reach; the separations are taken at x."""
    x_list, reach = listed
    n, dim = x.shape
    out = []
    for i in range(n):
        lo, hi = x_list[i] - box[0, :dim], box[1, :dim] - x_list[i]
        walls = box[2, :dim].astype(int)
        use_lo = (walls & 1 > 0) & (lo < reach) & ~((walls & 2 > 0) & (hi < lo))
        use_hi = ~use_lo & (walls & 2 > 0) & (hi < reach)
        plane = np.where(use_lo, box[0, :dim], box[1, :dim])
        js, diffs, vels = [], [], []
        for mask in range(1 << dim):
            axes = np.array([(mask >> d) & 1 for d in range(dim)], dtype=bool)
            if (axes & ~(use_lo | use_hi)).any():
                continue
            j = np.nonzero(pairs[i])[0]
            if mask:
                j = np.concatenate([[i], j])
                offset = x_list[i] - np.where(axes, 2.0 * plane - x_list[j], x_list[j])
                j = j[np.sum(offset**2, axis=-1) < reach * reach]
            js.append(j)
            diffs.append(x[i] - np.where(axes, 2.0 * plane - x[j], x[j]))
            vels.append(np.where(axes, -v[j], v[j]))
        out.append((np.concatenate(js), np.concatenate(diffs), np.concatenate(vels)))
    return out


def _weights(diff, h, dim):
    """(W, gradW (M, D)) of pair separations, zero at or beyond h (and gradW at r = 0)."""
    poly6, spiky = kernel_constants(h, dim)
    r2 = np.sum(diff**2, axis=-1)
    inside = r2 < h * h
    w = np.where(inside, poly6 * np.clip(h * h - r2, 0.0, None) ** 3, 0.0)
    r = np.sqrt(r2)
    moving = inside & (r > 0)
    s = np.where(moving, -spiky * (h - r) ** 2 / np.where(moving, r, 1.0), 0.0)
    return w, s[:, None] * diff


def pbf_lambda_reference(x, pairs, box, h, rho0, eps, c_floor, listed):
    """Eq. (1), (11) by numpy: (lambda (N,), rho / rho0 (N,)); `listed` as in image_pairs."""
    n, dim = x.shape
    poly6, _ = kernel_constants(h, dim)
    lam, density = np.zeros(n), np.zeros(n)
    for i, (j, diff, _) in enumerate(image_pairs(x, x, pairs, box, h, listed)):
        w, grad = _weights(diff, h, dim)
        own = np.where((j == i)[:, None], 2.0, 1.0) * grad
        rho = poly6 * h**6 + w.sum()
        denom = (np.sum(own.sum(axis=0) ** 2) + np.sum(grad[j != i] ** 2)) / rho0**2 + eps
        density[i] = rho / rho0
        lam[i] = -max(rho / rho0 - 1.0, c_floor) / denom
    return lam, density


def pbf_delta_reference(x, pairs, box, lam, held, h, rho0, scorr_scale, scorr_shift, listed):
    """Eq. (12)-(14) by numpy: the new positions."""
    n, dim = x.shape
    poly6, _ = kernel_constants(h, dim)
    w_dq = poly6 * (h * h * (1.0 - SCORR_DQ**2)) ** 3
    x_out = x.copy()
    for i, (j, diff, _) in enumerate(image_pairs(x, x, pairs, box, h, listed)):
        if held[i]:
            continue
        w, grad = _weights(diff, h, dim)
        scorr = -scorr_scale * np.maximum((w / w_dq) ** SCORR_N - scorr_shift, 0.0)
        x_out[i] += np.sum((lam[i] + lam[j] + scorr)[:, None] * grad, axis=0) / rho0
    return x_out


def xsph_reference(x, v, pairs, box, held, h, c, rho0, listed):
    """Eq. (17) by numpy: the new velocities."""
    v_out = v.copy()
    for i, (_, diff, v_img) in enumerate(image_pairs(x, v, pairs, box, h, listed)):
        if not held[i]:
            w, _ = _weights(diff, h, x.shape[1])
            v_out[i] += (c / rho0) * (w @ (v_img - v[i]))
    return v_out
