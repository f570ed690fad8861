"""The eddy field of the smoke and fire models (MODEL.md §2; the paper's §3.1): wind + Rankine eddies.

    u(x) = U_wind + sum_k s_k u_k(x)

Each eddy k is a Rankine vortex about its centre c_k with core radius a_k and signed angular speed
omega_k (> 0 anticlockwise), scaled by its strength s_k in [0, 1]:

    v_theta(r) = omega r            r <= a        (rigid rotation inside the core)
    v_theta(r) = omega a^2 / r      r >= a        (potential vortex outside)

times a smooth cut-off T(r) of the 1/r tail: T = 1 for r <= c a / 2, then the quintic
"smootherstep" down to T = 0 at r = c a (C^2 at both ends), where c = `cutoff` >= 2. Every term is
purely azimuthal, u_k = v_theta(r) T(r) e_theta, so its divergence is exactly zero, and so is the
sum's; the cut-off bounds the cost (only eddies within c a of a point are summed) without breaking
that. The profile is the paper's exactly for r <= c a / 2.

Binning. The eddies are few (tens to hundreds) and the query points many (1e5 smoke particles), so
each eddy is registered in every cell of a square grid that its cut-off disc overlaps; a point
reads only the eddies of its own cell (`EddyField`, built once per clock by `build_field`). So a
point far from every eddy pays only for the wind: outside the grid it reads nothing, and in a cell
that no disc meets it reads an empty run (`EddyField.reads`); "far" is beyond c a_k plus a cell's
diagonal from every centre.

What the cut-off costs in accuracy, against the paper's uncut Rankine sum: it changes only the tails
beyond r_k = c a_k / 2, each by |w_k| a_k^2 / r_k (1 - T(r_k)), so at any point
    |u_cut - u_Rankine| <= sum over k with r_k > c a_k / 2 of |w_k| a_k^2 / r_k  <=  (2 / c) sum_k |w_k| a_k
(w_k = s_k omega_k; a dropped tail is never stronger than its eddy at c a / 2, where it turns at
2 / c of its rim speed): `cutoff_error_bound`, tested against the dense uncut numpy sum. At the
default c = 4 that is half a rim speed where the taper begins, falling as a^2 / r; a point's cost
grows as c^2 (the eddies whose disc reaches it), so a bound of 1% of the rim speed everywhere would
need c = 200, at which a point reads nearly every eddy (the all-eddies sum): the cut-off is part of
the model (MODEL.md §2), not a numerical tolerance.

The field is a snapshot of the eddies (`EddyField`, built by `build_field`); the eddies' own life
(birth, motion, decay) is `eddies.py`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from .jit import JIT

if TYPE_CHECKING:
    from .eddy_params import EddyParams, EddyState


# --------------------------------------------------------------------------------------------------
# The field: a snapshot of the eddies, binned, for fast queries


NO_EXTRA = np.zeros((0, 2))  # no extra velocity term for advect_midpoint
# Reassociation lets LLVM run the sum over a cell's eddies in SIMD lanes (a fixed order per build,
# so still deterministic); no flag that assumes away NaN or infinity.
_FAST = {"reassoc", "contract", "nsz", "arcp", "afn"}  # fastmath less nnan and ninf
_NO_SKIP = np.zeros(0, dtype=np.int64)

# Rows of EddyField.items: one column per (cell, eddy) registration, the eddy's data copied so that a
# cell's eddies are contiguous in memory, and stored row-wise so the inner loop runs in SIMD lanes.
_CX, _CY, _A2, _W, _RT2, _INVSPAN = range(6)
_NROW = 6
MAX_REGISTRATIONS = 4_000_000  # (cell, eddy) pairs a field lists: 250 MB (memory stays capped)


@dataclass
class EddyField:
    """u(x) = wind + sum of the eddies, binned by cell (a snapshot: rebuild after the eddies change).

    wind:       (2,) float64, m/s
    origin:     (2,) float64, lower corner of the grid, m
    inv_cell:   1 / side of a cell, 1/m
    dims:       (2,) int64, cells along x and y
    cell_start: (C + 1,) int64, the registrations of cell c are columns cell_start[c]:cell_start[c+1]
    items:      (6, M) float64, per registration: cx, cy, a^2, omega*strength, r_taper^2,
                1/(r_cut^2 - r_taper^2)
    item_eddy:  (M,) int64, the eddy's index in the state (to leave an eddy out of its own motion)
    """

    wind: np.ndarray
    origin: np.ndarray
    inv_cell: float
    dims: np.ndarray
    cell_start: np.ndarray
    items: np.ndarray
    item_eddy: np.ndarray

    def kernel_args(self) -> tuple:
        """The arrays and scalars the field kernels take, in their order."""
        return (self.wind, self.origin, self.inv_cell, self.dims, self.cell_start, self.items, self.item_eddy)

    def velocity(self, points: np.ndarray, out: np.ndarray | None = None, skip: np.ndarray | None = None) -> np.ndarray:
        """u at points (N, 2) -> (N, 2) m/s; skip[i] = an eddy index left out for point i (-1: none)."""
        points = np.ascontiguousarray(points, dtype=np.float64)
        out = np.empty_like(points) if out is None else out
        field_velocity(points, _NO_SKIP if skip is None else np.ascontiguousarray(skip, dtype=np.int64), *self.kernel_args(), out)
        return out

    @property
    def registrations(self) -> int:
        return int(self.items.shape[1])

    def reads(self, points: np.ndarray) -> np.ndarray:
        """(N,) int64: how many eddy terms the lookup of each point evaluates (field_at's run of its
        cell; 0 outside the grid): the field's cost per point, beyond the wind."""
        points = np.asarray(points, dtype=np.float64)
        cell = np.floor((points - self.origin) * self.inv_cell).astype(np.int64)
        inside = np.all((cell >= 0) & (cell < self.dims), axis=1)
        c = cell[inside, 1] * self.dims[0] + cell[inside, 0]
        out = np.zeros(len(points), dtype=np.int64)
        out[inside] = self.cell_start[c + 1] - self.cell_start[c]
        return out


def build_field(state: EddyState, params: EddyParams, max_cells_per_axis: int = 256) -> EddyField:
    """Bin the eddies in a grid over their cut-off discs; each registers in every cell its disc meets.

    Cells are a quarter of the smallest reach (a point then reads few eddies whose disc misses it)
    but at most `max_cells_per_axis` per axis. Points outside the grid are outside every disc.
    """
    wind = np.array(params.wind, dtype=np.float64)
    w = state.omega * state.strength
    live = np.nonzero(w != 0.0)[0]  # a newborn (strength 0) adds nothing
    if len(live) == 0:
        return EddyField(wind, np.zeros(2), 1.0, np.ones(2, dtype=np.int64), np.zeros(2, dtype=np.int64),
                         np.zeros((_NROW, 0)), _NO_SKIP)
    c = state.centres[live]
    a = state.radius[live]
    rc = params.cutoff * a
    lo = (c - rc[:, None]).min(axis=0)
    hi = (c + rc[:, None]).max(axis=0)
    extent = hi - lo
    cell = max(0.25 * float(rc.min()), float(extent.max()) / max_cells_per_axis)
    rt = 0.5 * rc
    data = np.empty((_NROW, len(live)))
    data[_CX] = c[:, 0]
    data[_CY] = c[:, 1]
    data[_A2] = a * a
    data[_W] = w[live]
    data[_RT2] = rt * rt
    data[_INVSPAN] = 1.0 / (rc * rc - rt * rt)
    # counted before they are listed: past MAX_REGISTRATIONS (many eddies with wide discs) the cells
    # double until the list fits; a point still reads every eddy whose disc holds it, the field
    # stays exact, only slower (one cell of all the eddies at worst)
    for _ in range(2 * max_cells_per_axis.bit_length() + 2):
        dims = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
        counts = np.zeros(int(dims[0] * dims[1]) + 1, dtype=np.int64)
        _register(data[_CX], data[_CY], rc, lo, 1.0 / cell, cell, dims, counts, counts, _NO_SKIP, True)
        if counts.sum() <= MAX_REGISTRATIONS or dims.max() == 1:
            break
        cell *= 2.0
    cell_start = np.zeros_like(counts)
    np.cumsum(counts[:-1], out=cell_start[1:])
    local = np.empty(int(cell_start[-1]), dtype=np.int64)
    _register(data[_CX], data[_CY], rc, lo, 1.0 / cell, cell, dims, counts, cell_start, local, False)
    items = np.empty((_NROW, len(local)))
    _gather_columns(data, local, items)
    return EddyField(wind, lo, 1.0 / cell, dims, cell_start, items, live[local])


@numba.njit(**JIT)
def _gather_columns(data, local, out):
    """out[:, m] = data[:, local[m]], row by row (sequential writes)."""
    for q in range(data.shape[0]):
        for m in range(local.shape[0]):
            out[q, m] = data[q, local[m]]


@numba.njit(**JIT)
def _register(cx, cy, reach, origin, inv_cell, cell, dims, counts, cell_start, local, count_only):
    """Count (count_only) or list the eddies of each cell its disc overlaps, row span by row span.

    Cell (i, j) meets the disc iff dx^2 + dy^2 < rc^2 (dx, dy the cell's nearest offsets from the
    centre): in row j that is the cells within the half-width sqrt(rc^2 - dy^2) of the centre.
    """
    fill = cell_start[:-1].copy()
    for e in range(cx.shape[0]):  # serial: eddies are few, and the order must be deterministic
        rc = reach[e]
        j0 = max(int(np.floor((cy[e] - rc - origin[1]) * inv_cell)), 0)
        j1 = min(int(np.floor((cy[e] + rc - origin[1]) * inv_cell)), dims[1] - 1)
        for j in range(j0, j1 + 1):
            ylo = origin[1] + j * cell
            dy = max(ylo - cy[e], 0.0, cy[e] - (ylo + cell))
            if dy >= rc:
                continue
            hw = np.sqrt(rc * rc - dy * dy)
            i0 = max(int(np.floor((cx[e] - hw - origin[0]) * inv_cell)), 0)
            i1 = min(int(np.ceil((cx[e] + hw - origin[0]) * inv_cell)) - 1, dims[0] - 1)
            row = j * dims[0]
            for i in range(i0, i1 + 1):
                c = row + i
                if count_only:
                    counts[c] += 1
                else:
                    local[fill[c]] = e
                    fill[c] += 1


@numba.njit(inline="always", **JIT)
def _eddy_term(x, y, cx, cy, a2s, ws, rt2s, invs, m):
    """One eddy's (v_theta / r, dx, dy) at (x, y), branch-free so the loop over a cell vectorises.

    v_theta / r = omega a^2 / max(r^2, a^2) is omega in the core and omega a^2 / r^2 outside;
    the cut-off T = 1 - smootherstep(q), q = (r^2 - r_t^2) / (r_c^2 - r_t^2) clamped to [0, 1], is a
    smooth function of r^2 (so of r), 1 up to r_t = c a / 2 and 0 from r_c = c a on.
    """
    dx = x - cx[m]
    dy = y - cy[m]
    r2 = dx * dx + dy * dy
    a2 = a2s[m]
    f = ws[m] * a2 / max(r2, a2)
    q = min(max((r2 - rt2s[m]) * invs[m], 0.0), 1.0)
    f *= 1.0 - q * q * q * (10.0 - q * (15.0 - 6.0 * q))
    return f, dx, dy


@numba.njit(inline="always", fastmath=_FAST, **JIT)
def field_at(x, y, skip, wind, origin, inv_cell, dims, cell_start, items, item_eddy):
    """u(x, y), leaving out eddy `skip` (-1: none)."""
    ux = wind[0]
    uy = wind[1]
    ci = int(np.floor((x - origin[0]) * inv_cell))
    cj = int(np.floor((y - origin[1]) * inv_cell))
    if ci < 0 or cj < 0 or ci >= dims[0] or cj >= dims[1]:
        return ux, uy  # outside every eddy's disc
    c = cj * dims[0] + ci
    # unsigned indices and one row per quantity: no negative-index wraparound, so the loop vectorises
    m0 = np.uint64(cell_start[c])
    m1 = np.uint64(cell_start[c + 1])
    cx = items[0]
    cy = items[1]
    a2s = items[2]
    ws = items[3]
    rt2s = items[4]
    invs = items[5]
    sx = 0.0
    sy = 0.0
    if skip < 0:
        for m in range(m0, m1):
            f, dx, dy = _eddy_term(x, y, cx, cy, a2s, ws, rt2s, invs, m)
            sx -= f * dy
            sy += f * dx
    else:
        for m in range(m0, m1):
            f, dx, dy = _eddy_term(x, y, cx, cy, a2s, ws, rt2s, invs, m)
            if item_eddy[m] != skip:
                sx -= f * dy
                sy += f * dx
    return ux + sx, uy + sy


@numba.njit(parallel=True, fastmath=_FAST, **JIT)
def field_velocity(points, skip, wind, origin, inv_cell, dims, cell_start, items, item_eddy, out):
    """out[i] = u(points[i]) leaving out eddy skip[i] (skip empty: none left out)."""
    n = points.shape[0]
    has_skip = skip.shape[0] > 0
    for i in numba.prange(n):
        sk = skip[i] if has_skip else -1
        ux, uy = field_at(points[i, 0], points[i, 1], sk, wind, origin, inv_cell, dims, cell_start, items, item_eddy)
        out[i, 0] = ux
        out[i, 1] = uy


@numba.njit(parallel=True, fastmath=_FAST, **JIT)
def advect_midpoint(x, extra, dt, skip, wind, origin, inv_cell, dims, cell_start, items, item_eddy, x_out, v_out):
    """One midpoint (RK2) step through the field plus a constant extra velocity, fused.

    x_mid = x + dt/2 (u(x) + e),  x_out = x + dt (u(x_mid) + e),  v_out = u(x_mid) + e
    `extra` (N, 2) or empty (none); `skip` as in field_velocity. Midpoint keeps particles on the
    circular streamlines of an eddy's core: the radius grows by (omega dt)^4 / 8 per step.
    """
    n = x.shape[0]
    has_extra = extra.shape[0] > 0
    has_skip = skip.shape[0] > 0
    half = 0.5 * dt
    for i in numba.prange(n):
        sk = skip[i] if has_skip else -1
        ex = extra[i, 0] if has_extra else 0.0
        ey = extra[i, 1] if has_extra else 0.0
        px = x[i, 0]
        py = x[i, 1]
        ux, uy = field_at(px, py, sk, wind, origin, inv_cell, dims, cell_start, items, item_eddy)
        mx = px + half * (ux + ex)
        my = py + half * (uy + ey)
        ux, uy = field_at(mx, my, sk, wind, origin, inv_cell, dims, cell_start, items, item_eddy)
        vx = ux + ex
        vy = uy + ey
        x_out[i, 0] = px + dt * vx
        x_out[i, 1] = py + dt * vy
        v_out[i, 0] = vx
        v_out[i, 1] = vy


def eddy_velocity(state: EddyState, params: EddyParams, points: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """u at points (N, 2) -> (N, 2) m/s, from a fresh snapshot of the field."""
    return build_field(state, params).velocity(points, out)


# --------------------------------------------------------------------------------------------------
# Numpy references (dense: every point against every eddy), for tests


def cutoff_factor(r: np.ndarray, a: float, cutoff: float) -> np.ndarray:
    """T(r): 1 up to r_t = c a / 2, 0 from r_c = c a on, 1 - smootherstep in r^2 between."""
    rc2, rt2 = (cutoff * a) ** 2, (0.5 * cutoff * a) ** 2
    q = np.clip((np.asarray(r, dtype=np.float64) ** 2 - rt2) / (rc2 - rt2), 0.0, 1.0)
    return 1.0 - q**3 * (10.0 - 15.0 * q + 6.0 * q * q)


def rankine_profile(r: np.ndarray, a: float, omega: float, cutoff: float | None = None) -> np.ndarray:
    """v_theta(r) of one eddy: omega r inside the core, omega a^2 / r outside, times the cut-off T(r)."""
    r = np.asarray(r, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(r <= a, omega * r, omega * a * a / np.where(r > 0, r, 1.0))
    if cutoff is not None:
        v = v * cutoff_factor(r, a, cutoff)
    return v


def cutoff_error_bound(points, centres, radius, omega_eff, cutoff) -> np.ndarray:
    """(N,) m/s: the most the cut-off can change the field at each point against the uncut Rankine
    sum (module docstring): sum over the eddies whose taper the point lies in or beyond,
    r_k > c a_k / 2, of |w_k| a_k^2 / r_k."""
    points = np.asarray(points, dtype=np.float64)
    r = np.hypot(points[:, None, 0] - centres[None, :, 0], points[:, None, 1] - centres[None, :, 1])
    a = np.asarray(radius, dtype=np.float64)[None, :]
    tail = r > 0.5 * cutoff * a
    return np.sum(np.where(tail, np.abs(omega_eff)[None, :] * a * a / np.where(tail, r, 1.0), 0.0), axis=1)


def field_velocity_reference(points, centres, radius, omega_eff, cutoff, wind, skip=None) -> np.ndarray:
    """The field by the dense sum over all eddies (numpy reference of field_velocity); cutoff None:
    the paper's uncut Rankine eddies."""
    points = np.asarray(points, dtype=np.float64)
    u = np.broadcast_to(np.asarray(wind, dtype=np.float64), points.shape).copy()
    for k in range(len(centres)):
        d = points - centres[k]
        r = np.hypot(d[:, 0], d[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(r > 0, rankine_profile(r, radius[k], omega_eff[k], cutoff) / np.where(r > 0, r, 1.0), omega_eff[k])
        if skip is not None:
            f = np.where(skip == k, 0.0, f)
        u[:, 0] -= f * d[:, 1]
        u[:, 1] += f * d[:, 0]
    return u


def advect_midpoint_reference(x, extra, dt, centres, radius, omega_eff, cutoff, wind, skip=None):
    """Numpy reference of advect_midpoint (returns x_out, v_out)."""
    e = np.zeros_like(x) if extra is None or len(extra) == 0 else extra
    u1 = field_velocity_reference(x, centres, radius, omega_eff, cutoff, wind, skip)
    xm = x + 0.5 * dt * (u1 + e)
    v = field_velocity_reference(xm, centres, radius, omega_eff, cutoff, wind, skip) + e
    return x + dt * v, v
