"""The fluid particles' kernels (water.py holds the model: its parameters, state and step): the
boundary zones' hold, the fill fraction S (the density form's first pass), rules (a)-(c) fused in
one pass over each cell's gathered block, and that pass's numpy twin.

Each kernel reads one snapshot of positions and velocities and writes new arrays (the Jacobi style
of water.py's docstring), in cell order (particles.sort_by_cell).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np

from .domain import in_box
from .jit import JIT
from .neighbours import gather_block

if TYPE_CHECKING:
    from .water_params import WaterParams


@numba.njit(**JIT)  # a few operations a particle: on the calling thread (jit.py)
def hold_zones_kernel(x, v_old, v_new, em_lo, em_hi, em_velocity, sink_lo, sink_hi):
    """In place on v_new: a particle in an emitter box takes its velocity, then one in a sink box
    keeps its old velocity (a sink wins where boxes overlap); faces count as inside."""
    n, dim = x.shape
    for i in range(n):
        for e in range(em_lo.shape[0]):
            if in_box(x, i, em_lo[e], em_hi[e]):
                for d in range(dim):
                    v_new[i, d] = em_velocity[e, d]
        for e in range(sink_lo.shape[0]):
            if in_box(x, i, sink_lo[e], sink_hi[e]):
                for d in range(dim):
                    v_new[i, d] = v_old[i, d]


@numba.njit(inline="always", fastmath=True, **JIT)
def exp_nonpositive(t):
    """exp(t) for -64 <= t <= 0 (gamma <= 50 keeps rule (c)'s weights there), in plain arithmetic
    so that the pair loop vectorises: Taylor series to degree 9 on u = t / 128 (|u| <= 1/2, relative
    error < 3e-10), then squared 7 times (the error doubles each time: < 4e-8 in all)."""
    u = t * (1.0 / 128.0)
    e = 1.0 + u * (1.0 + u * (0.5 + u * (1.0 / 6 + u * (1.0 / 24 + u * (1.0 / 120 + u * (
        1.0 / 720 + u * (1.0 / 5040 + u * (1.0 / 40320 + u * (1.0 / 362880)))))))))
    e = e * e
    e = e * e
    e = e * e
    e = e * e
    e = e * e
    e = e * e
    return e * e


@numba.njit(parallel=True, fastmath=True, **JIT)
def fill_kernel(x, cell_start, origin, cell_size, dims, chunks, capacity, radius, gamma, lattice_w, fill_out):
    """The fill fraction S = sum_j w_j / W_C of every particle (cell order) into fill_out (N,): the
    first pass of the density form, so that every pair weight comes from the same snapshot."""
    dim = x.shape[1]
    r2max = radius * radius
    decay = -gamma / radius
    for chunk in numba.prange(chunks.shape[0] - 1):
        bx = np.zeros(capacity)
        by = np.zeros(capacity)
        bz = np.zeros(capacity)
        rows = np.zeros(capacity, dtype=np.int64)
        for c in range(chunks[chunk], chunks[chunk + 1]):
            if cell_start[c] == cell_start[c + 1]:
                continue
            m, base = gather_block(c, x, cell_start, origin, cell_size, dims, r2max, bx, by, bz, rows)
            for i in range(cell_start[c], cell_start[c + 1]):
                k_self = base + i - cell_start[c]
                px = x[i, 0]
                py = x[i, 1]
                pz = x[i, 2] if dim == 3 else 0.0
                wsum = 0.0
                for k in range(m):
                    dx = px - bx[k]
                    dy = py - by[k]
                    dz = pz - bz[k]
                    r2 = dx * dx + dy * dy + dz * dz
                    wsum += exp_nonpositive(math.sqrt(r2) * decay) if (r2 < r2max and k != k_self) else 0.0
                fill_out[i] = wsum / lattice_w


@numba.njit(parallel=True, fastmath=True, **JIT)
def water_velocity_kernel(x, v, ids, half_weight, cell_start, origin, cell_size, dims, chunks, capacity, radius, r_min,
                          alpha, pressure_r2, pressure_shift, gamma, lattice_w, beta, relax_exponent, g, dt, v_out,
                          fill_out):
    """Rules (a)-(c) for particles in cell order; writes v_out (N, D) and fill_out (N,).

    half_weight: None for the paper's and the contact form; for the density form (N,) max(0, S - 1) / 2,
    and rule (a)'s term for the pair (o, j) is weighted by half_weight[o] + half_weight[j]. (None
    compiles the kernel without the weights, so those forms' results stay as they were to the bit.)

    Cell by cell: the particles of the 3^D block around a cell are gathered once into contiguous
    buffers (`capacity` = the largest block), then each particle of the cell runs over them with no
    data-dependent branch, so the compiler vectorises the pair loop.
    """
    n, dim = x.shape
    r2max = radius * radius
    inv_soft2 = 1.0 / (r_min * r_min)
    decay = -gamma / radius
    for chunk in numba.prange(chunks.shape[0] - 1):
        bx = np.zeros(capacity)
        by = np.zeros(capacity)
        bz = np.zeros(capacity)
        bvx = np.zeros(capacity)
        bvy = np.zeros(capacity)
        bvz = np.zeros(capacity)
        bid = np.zeros(capacity, dtype=np.int64)
        bhw = np.zeros(capacity)
        rows = np.zeros(capacity, dtype=np.int64)
        for c in range(chunks[chunk], chunks[chunk + 1]):
            if cell_start[c] == cell_start[c + 1]:
                continue
            m, base = gather_block(c, x, cell_start, origin, cell_size, dims, r2max, bx, by, bz, rows)
            for k in range(m):
                j = rows[k]
                bvx[k] = v[j, 0]
                bvy[k] = v[j, 1]
                if dim == 3:
                    bvz[k] = v[j, 2]
                bid[k] = ids[j]
                if half_weight is not None:
                    bhw[k] = half_weight[j]
            for i in range(cell_start[c], cell_start[c + 1]):
                k_self = base + i - cell_start[c]
                px = x[i, 0]
                py = x[i, 1]
                pz = x[i, 2] if dim == 3 else 0.0
                idi = ids[i]
                hwi = 0.0 if half_weight is None else half_weight[i]
                ax = 0.0  # rule (a): sum of n_j / r_eff^2, each times its pair weight
                ay = 0.0
                az = 0.0
                wsum = 0.0  # rule (c): sum of w_j, and of w_j v_j
                wx = 0.0
                wy = 0.0
                wz = 0.0
                for k in range(m):
                    dx = px - bx[k]
                    dy = py - by[k]
                    dz = pz - bz[k]
                    r2 = dx * dx + dy * dy + dz * dz
                    near = r2 < r2max and k != k_self
                    pushes = near and r2 < pressure_r2
                    r = math.sqrt(r2)
                    reff = max(r, r_min)
                    reff2 = reff * reff  # one division: (1/reff^2 - shift) / r
                    s = (1.0 - pressure_shift * reff2) / (reff2 * max(r, 1e-300)) if pushes else 0.0
                    # coincident particles: push apart along x, the sign set by the ids
                    s0 = ((inv_soft2 - pressure_shift if idi > bid[k] else pressure_shift - inv_soft2)
                          if (pushes and r2 == 0.0) else 0.0)
                    if half_weight is not None:
                        s *= hwi + bhw[k]
                        s0 *= hwi + bhw[k]
                    ax += dx * s
                    ay += dy * s
                    az += dz * s
                    ax += s0
                    w = exp_nonpositive(r * decay) if near else 0.0
                    wsum += w
                    wx += w * bvx[k]
                    wy += w * bvy[k]
                    wz += w * bvz[k]
                fill = wsum / lattice_w
                fill_out[i] = fill
                k_relax = 0.0
                if wsum > 0.0:
                    k_relax = 1.0 - (1.0 - min(beta * fill, 1.0)) ** relax_exponent
                    wx /= wsum
                    wy /= wsum
                    wz /= wsum
                v_out[i, 0] = v[i, 0] + dt * (alpha * ax + g[0]) + k_relax * (wx - v[i, 0])
                v_out[i, 1] = v[i, 1] + dt * (alpha * ay + g[1]) + k_relax * (wy - v[i, 1])
                if dim == 3:
                    v_out[i, 2] = v[i, 2] + dt * (alpha * az + g[2]) + k_relax * (wz - v[i, 2])


def water_velocity_reference(x, v, ids, params: WaterParams, dt: float):
    """Rules (a)-(c) by dense numpy over all pairs: the kernel's reference for small N."""
    diff = x[:, None, :] - x[None, :, :]  # x_o - x_j: along n_j
    r = np.sqrt(np.sum(diff**2, axis=-1))
    near = (r < params.radius) & ~np.eye(len(x), dtype=bool)
    reff = np.maximum(r, params.softening * params.spacing)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(r[..., None] > 0, diff / r[..., None], 0.0)
    coincident = near & (r == 0) & (r < params.pressure_reach)
    unit[..., 0] += np.where(coincident, np.sign(ids[:, None] - ids[None, :]), 0.0)
    pushes = near & (r < params.pressure_reach)
    w = np.where(near, np.exp(-params.gamma * r / params.radius), 0.0)
    wsum = w.sum(axis=1)
    fill = wsum / params.lattice_weight
    term = 1.0 / reff**2 - params.pressure_shift
    if params.pressure == "density":  # each pair weighted by its mean excess fill
        excess = np.maximum(fill - 1.0, 0.0)
        term = term * 0.5 * (excess[:, None] + excess[None, :])
    a = np.sum(np.where(pushes[..., None], unit * term[..., None], 0.0), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        vbar = np.where(wsum[:, None] > 0, (w @ v) / wsum[:, None], v)
    k = np.where(wsum > 0, 1.0 - (1.0 - np.minimum(params.beta * fill, 1.0)) ** (dt / params.reference_dt), 0.0)
    v_new = v + dt * (params.alpha * a + np.array(params.gravity)) + k[:, None] * (vbar - v)
    return v_new, fill
