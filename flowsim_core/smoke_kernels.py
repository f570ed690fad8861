"""The smoke model's kernels (smoke.py holds the model and its phases): the fade-and-compact pass,
the fused 2D repulsion (rule (a)) with the eddy field's velocity, and their numpy twins.

The 2D repulsion is fused with the field's step rather than a call of neighbours'
inverse_square_sums (which the 3D smoke and the fire use), which it equals to round-off (tested);
both gather each cell's 3^D block into contiguous buffers, as water does.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np

from .eddy_field import advect_midpoint_reference, field_at, field_velocity_reference
from .jit import JIT
from .ring_field import field_at as ring_field_at

if TYPE_CHECKING:
    from .eddy_params import EddyState
    from .smoke_params import SmokeParams


@numba.njit(**JIT)
def fade_and_compact(x, v, d, ids, held, left, keep, remove_below, sums):
    """In place: d *= keep where not held; then drop (left or d < remove_below), keeping the order.

    Returns the count kept; sums += (faded, removed thin, left the domain), added with Neumaier's
    compensated summation so the ledger stays balanced to round-off at any N. Serial: one pass over
    memory, and the order of the sums is fixed.
    """
    totals = np.zeros(3)
    comp = np.zeros(3)
    k = 0
    for i in range(d.shape[0]):
        di = d[i]
        if not held[i] and keep != 1.0:
            new = di * keep
            _neumaier(totals, comp, 0, di - new)
            di = new
        if left[i]:
            _neumaier(totals, comp, 2, di)
            continue
        if di < remove_below:
            _neumaier(totals, comp, 1, di)
            continue
        for a in range(x.shape[1]):
            x[k, a] = x[i, a]
            v[k, a] = v[i, a]
        d[k] = di
        ids[k] = ids[i]
        k += 1
    for q in range(3):
        sums[q] += totals[q] + comp[q]
    return k


def fade_and_compact_reference(d, held, left, keep, remove_below):
    """Numpy reference of fade_and_compact -> (kept index (K,), new densities (K,), sums (3,))."""
    new = np.where(held, d, d * keep)
    thin = ~left & (new < remove_below)
    kept = np.flatnonzero(~left & ~thin)
    return kept, new[kept], np.array([np.sum(d - new), np.sum(new[thin]), np.sum(new[left])])


@numba.njit(inline="always", **JIT)
def _neumaier(total, comp, q, value):
    t = total[q] + value
    if abs(total[q]) >= abs(value):
        comp[q] += (total[q] - t) + value
    else:
        comp[q] += (value - t) + total[q]
    total[q] = t


@numba.njit(inline="always", fastmath=True, **JIT)
def _repulsion_sum(px, py, bx, by, m, r2max, r_min2):
    """Rule (a) over a gathered block, branch-free so the compiler vectorises it.

    Returns (sum_j n_j / r_eff^2 (x, y), how many j lie exactly on the particle) over the j within
    R. The particle itself needs no test: it lies at r = 0, where d = 0 and so is its term (q stays
    finite), and it counts once among those exactly on it.
    """
    ax = 0.0
    ay = 0.0
    on_top = 0.0
    for k in range(m):
        dx = px - bx[k]
        dy = py - by[k]
        r2 = dx * dx + dy * dy
        # 1 / (r_eff^2 r) in one division
        q = 1.0 / (max(r2, r_min2) * math.sqrt(max(r2, 1e-300)))
        q = q if r2 < r2max else 0.0
        ax += dx * q
        ay += dy * q
        on_top += 1.0 if r2 == 0.0 else 0.0
    return ax, ay, on_top


@numba.njit(**JIT)
def _coincident_push(px, py, i, x, ids, cell_start, dims, c):
    """The x-push (in units of 1 / r_min^2) on particle i of cell c from the particles exactly on
    it, read from the block's runs (called only when there are some): +1 for each with a smaller
    id, -1 for each with a larger (antisymmetric and independent of the particles' order)."""
    cx = c % dims[0]
    cy = c // dims[0]
    push = 0.0
    for yy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
        j0, j1 = _row_run(cell_start, dims, cx, yy)
        for j in range(j0, j1):
            if x[j, 0] == px and x[j, 1] == py and j != np.uint64(i):
                push += 1.0 if ids[i] > ids[j] else -1.0
    return push


@numba.njit(inline="always", **JIT)
def _row_run(cell_start, dims, cx, yy):
    """The particles of cells cx - 1 .. cx + 1 of row yy: consecutive cells, so one run of indices,
    [j0, j1), unsigned (which spares numba's negative-index wraparound: the gather takes 40% less
    time)."""
    row = yy * dims[0]
    return np.uint64(cell_start[row + max(cx - 1, 0)]), np.uint64(cell_start[row + min(cx + 1, dims[0] - 1) + 1])


@numba.njit(inline="always", **JIT)
def _gather_block(x, cell_start, dims, c, bx, by):
    """Copy the positions of the 3x3 cells around cell c into the buffers; returns how many."""
    cx = c % dims[0]
    cy = c // dims[0]
    m = np.uint64(0)
    for yy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
        j0, j1 = _row_run(cell_start, dims, cx, yy)
        for j in range(j0, j1):
            k = m + (j - j0)
            bx[k] = x[j, 0]
            by[k] = x[j, 1]
        m += j1 - j0
    return m


@numba.njit(parallel=True, fastmath=True, **JIT)
def smoke_move_kernel(x, v_prev, ids, held, cell_start, dims, chunks, capacity, radius, r_min, kappa, dt, extrapolate,
                      wind, origin, inv_cell, fdims, fcell_start, items, item_eddy, x_out, v_out):
    """Fused repulsion drift + a second-order step through the field, for particles in cell order.

    e_i = kappa * sum_j n_j / r_eff^2 (0 for held particles); x_mid = x + dt/2 (u(x) + e), or
    x + dt/2 v_prev with `extrapolate`; v_out = u(x_mid) + e; x_out = x + dt v_out.
    Reads one snapshot of x (Jacobi): the result does not depend on the particle order.
    """
    r2max = radius * radius
    r_min2 = r_min * r_min
    inv_soft2 = 1.0 / r_min2
    half = 0.5 * dt
    repel = kappa > 0.0
    for chunk in numba.prange(chunks.shape[0] - 1):
        bx = np.empty(capacity)
        by = np.empty(capacity)
        for c in range(chunks[chunk], chunks[chunk + 1]):
            if cell_start[c] == cell_start[c + 1]:
                continue
            m = np.uint64(0)
            if repel:
                m = _gather_block(x, cell_start, dims, c, bx, by)
            for i in range(cell_start[c], cell_start[c + 1]):
                px = x[i, 0]
                py = x[i, 1]
                ex = 0.0
                ey = 0.0
                if repel and not held[i]:
                    ax, ay, on_top = _repulsion_sum(px, py, bx, by, m, r2max, r_min2)
                    if on_top > 1.0:  # others exactly here (rare): pushed apart along x, by id
                        ax += inv_soft2 * _coincident_push(px, py, i, x, ids, cell_start, dims, c)
                    ex = kappa * ax
                    ey = kappa * ay
                if extrapolate:
                    mx = px + half * v_prev[i, 0]
                    my = py + half * v_prev[i, 1]
                else:
                    ux, uy = field_at(px, py, -1, wind, origin, inv_cell, fdims, fcell_start, items, item_eddy)
                    mx = px + half * (ux + ex)
                    my = py + half * (uy + ey)
                ux, uy = field_at(mx, my, -1, wind, origin, inv_cell, fdims, fcell_start, items, item_eddy)
                vx = ux + ex
                vy = uy + ey
                x_out[i, 0] = px + dt * vx
                x_out[i, 1] = py + dt * vy
                v_out[i, 0] = vx
                v_out[i, 1] = vy


@numba.njit(parallel=True, **JIT)
def smoke_move_3d(x, v_prev, drift, dt, extrapolate, x_out, v_out,
                  wind, origin, inv_cell, dims, cell_start, cell_rings, segments, ring_start, ring_data):
    """3D smoke's step through the rings' field (`args`: RingField.kernel_args()) plus the
    repulsion drift e (given, (N, 3)): x_mid = x + dt/2 (u(x) + e), or x + dt/2 v_prev with
    `extrapolate`; v = u(x_mid) + e; x_out = x + dt v."""
    half = 0.5 * dt
    for i in numba.prange(x.shape[0]):
        px, py, pz = x[i, 0], x[i, 1], x[i, 2]
        ex, ey, ez = drift[i, 0], drift[i, 1], drift[i, 2]
        if extrapolate:
            mx, my, mz = px + half * v_prev[i, 0], py + half * v_prev[i, 1], pz + half * v_prev[i, 2]
        else:
            ux, uy, uz = ring_field_at(px, py, pz, wind, origin, inv_cell, dims, cell_start, cell_rings, segments,
                                       ring_start, ring_data)
            mx, my, mz = px + half * (ux + ex), py + half * (uy + ey), pz + half * (uz + ez)
        ux, uy, uz = ring_field_at(mx, my, mz, wind, origin, inv_cell, dims, cell_start, cell_rings, segments,
                                   ring_start, ring_data)
        vx, vy, vz = ux + ex, uy + ey, uz + ez
        x_out[i, 0] = px + dt * vx
        x_out[i, 1] = py + dt * vy
        x_out[i, 2] = pz + dt * vz
        v_out[i, 0] = vx
        v_out[i, 1] = vy
        v_out[i, 2] = vz


def repulsion_reference(x, ids, radius, r_min):
    """Rule (a)'s sums by dense numpy over all pairs -> (vec (N, 2), mag (N,)): reference for small N."""
    diff = x[:, None, :] - x[None, :, :]  # x_i - x_j: along n_j
    r = np.sqrt(np.sum(diff**2, axis=-1))
    near = (r < radius) & ~np.eye(len(x), dtype=bool)
    reff = np.maximum(r, r_min)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(r[..., None] > 0, diff / np.where(r > 0, r, 1.0)[..., None], 0.0)
    unit[..., 0] += np.where(near & (r == 0), np.sign(ids[:, None] - ids[None, :]), 0.0)
    inv = np.where(near, 1.0 / reff**2, 0.0)
    return np.sum(unit * inv[..., None], axis=1), inv.sum(axis=1)


def smoke_move_reference(x, ids, held, params: SmokeParams, eddies: EddyState, dt: float, v_prev=None):
    """Numpy reference of smoke_move_kernel (dense pairs, dense eddies) -> (x_out, v_out);
    v_prev given: the extrapolated integrator."""
    vec, _ = repulsion_reference(x, ids, params.repulsion_radius, params.r_min)
    e = np.where(held[:, None], 0.0, params.repulsion * vec)
    w = eddies.omega * eddies.strength
    args = (eddies.centres, eddies.radius, w, params.eddies.cutoff, params.eddies.wind)
    if v_prev is None:
        return advect_midpoint_reference(x, e, dt, *args)
    v = field_velocity_reference(x + 0.5 * dt * v_prev, *args) + e
    return x + dt * v, v
