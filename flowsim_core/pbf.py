"""Position Based Fluids (Macklin & Müller, SIGGRAPH 2013; MODEL.md §4): water's second method.

Where the paper's model pushes particles apart by a behavioural rule, PBF moves them to positions
that keep each particle's density at the rest density rho0, by K Jacobi iterations per step:

  1. predict  v* = v + dt g,  x* = x + dt v*;  walls and obstacles along x -> x*
  2. bin      the cell grid of x* and the neighbour list: the pairs closer than h_k at x*, kept for
              the whole step (the paper's Algorithm 1 finds neighbours once per step)
  3. K times, every lambda from one snapshot, then every dx:
              rho_i = sum_j W(x*_i - x*_j) (self included),  C_i = max(rho_i / rho0 - 1, 0)   Eq. (1)
              lambda_i = -C_i / (sum_k |grad_k C_i|^2 + eps)                                Eq. (11)
              dx_i = (1/rho0) sum_j (lambda_i + lambda_j + s_corr) gradW(x*_i - x*_j)       Eq. (12), (14)
              x* += dx, then walls and obstacles along the move (positions only)
  4. update   v = (x* - x) / dt;  XSPH  v_i += c sum_j (v_j - v_i) W_ij / rho0;  x = x*      Eq. (17)

W is poly6 (density) and gradW the spiky kernel's gradient, each normalised in 2D and 3D, with
support h_k = the scene's perception radius R. Particles have unit mass, so rho is a number density
(1/m^D) and rho0 the lattice sum of W(|k| h) over the rest lattice, self included: the same lattice
as rule (c)'s W_C, so rho = rho0 exactly on the initial lattice. D_rest below is the denominator
sum_k |grad_k C_i|^2 of an interior particle of that lattice (1/m^2).

Decisions the paper leaves open, or that measurement overturned (tests/test_pbf.py pins each):
- C is unilateral, max(rho / rho0 - 1, 0), as in SPlisHSPlasH's and Bender's PBF: water resists
  compression only. The paper's C = rho / rho0 - 1 (water.pbf_unilateral = false) also pulls a
  free surface's particles (C < 0) inward, by up to a spacing in one iteration; as a speed, dx / dt,
  that grows as dt shrinks: at the paper's dt = 1.25e-4 s a rest lattice's surface leaves at
  metres per second in the first step, and a resting column boils.
- s_corr = -k max((W(r) / W(dq))^4 - (W(h) / W(dq))^4, 0) / D_rest, with the paper's n = 4,
  dq = 0.2 h_k and k = 0.1. Two changes. Divided by D_rest: s_corr is added to lambda (m^2), and
  the paper's dimensionless form only fits units where D_rest is about 1 (at h = 2.5 mm, k = 0.1
  moves a surface particle by metres in one iteration); so k reads as an extra compression, the
  same at every spacing. Less its value at the rest spacing h: it then acts only on pairs closer
  than the lattice's, which is all that is left to do against clumping once C is unilateral (the
  paper's form also pushes a free surface outward, which nothing holds back (k = 0.01: a column
  grows 2 %; at small dt its surface sprays). Without s_corr a resting column clumps into pairs (nearest
  neighbours at 0.05 h) and churns at 0.2 m/s; with it, it rests (the test: rms 0.04 % of the
  free-fall speed in 2D).
- eps is a fraction of D_rest (MODEL.md: "small against the sum at rest"): the paper's eps = 600
  is in its own units; a fraction means the same softening at every spacing.
- XSPH is weighted by W_ij / rho0 (the SPH volume m / rho of a particle at rest), so c is a plain
  number: sum_j W_ij / rho0 < 1, and c is at most the share of the way to the neighbours' mean
  velocity taken per step, at any spacing. The paper's c is per step; here, as rule (c)'s beta,
  it is per reference clock dt0 (water.reference_dt, the scene's dt unless set), applied as
  1 - (1 - c)^(dt / dt0) per step, so the viscosity per second does not change with dt (with
  the paper's per-step c, halving dt doubles it: the dam break's front moved by 7 %). The paper's
  c = 0.01 is the default.
- Walls are mirrors (free slip): a particle near a wall sees the images of itself and its
  neighbours in it (and in two or three walls at an edge or a corner). On the rest lattice the
  images continue it exactly, so rho = rho0 up to the walls; beside a thin sheet they are a thin
  sheet. Images move with their particles, so they enter lambda, dx and XSPH as neighbours do
  (mirrored velocities): the projection stays a sum of constraint gradients. Without walls' density
  the water by a wall is under-dense and packs against it; with the images as fixed points instead,
  a resting column gains energy. Obstacles add no density: they only collide.
- Emitter and sink zones (water.py, _hold_boundary_zones): a particle inside one is held, as in the
  paper's model: an emitter's particles move at its velocity, a sink's coast (no gravity, no
  constraint), and both still count in their neighbours' densities. Their dx is zero, so the
  constraint pushes free water away from them as from water of infinite mass.
- Collisions are the paper's model's (boundaries.collide: the walls, then the obstacles' sphere
  tracing) on each move of a particle, with a scratch velocity: positions only. The new velocity
  comes from the positions, so a reflected path gives a reflected velocity.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from .boundaries import collide
from .domain import in_box
from .jit import JIT, N_CHUNKS
from .neighbours import CellGrid
from .params import Spec
from .particles import gather

PBF_SPECS = {
    "pbf_iterations": Spec("int", "1", "PBF: constraint iterations K per step", default=4, lo=1, hi=100),
    "pbf_relaxation": Spec("float", "1", "PBF: eps, as a fraction of D_rest (module docstring)", default=0.01, lo=0.0,
                           lo_open=True, hi=100.0),
    "pbf_scorr_k": Spec("float", "1", "PBF: artificial pressure k of s_corr (module docstring)", default=0.1, lo=0.0, hi=1.0),
    "pbf_unilateral": Spec("bool", "", "PBF: C = max(rho/rho0 - 1, 0), else the paper's C = rho/rho0 - 1",
                           default=True),
    "pbf_xsph": Spec("float", "1", "PBF: XSPH viscosity c, per reference clock (module docstring)", default=0.01, lo=0.0,
                     hi=1.0),
}

SCORR_N = 4  # the paper's exponent of s_corr
SCORR_DQ = 0.2  # the paper's dq, as a fraction of h_k


def kernel_constants(h: float, dimension: int) -> tuple[float, float]:
    """(poly6 W(r) / (h^2 - r^2)^3, spiky |gradW(r)| / (h - r)^2): each kernel integrates to 1
    over the ball (3D) or disc (2D) of radius h (Müller et al. 2003)."""
    if dimension == 3:
        return 315.0 / (64.0 * math.pi * h**9), 45.0 / (math.pi * h**6)
    return 4.0 / (math.pi * h**8), 30.0 / (math.pi * h**5)


def _lattice_distances(radius: float, spacing: float, dimension: int) -> np.ndarray:
    """|k| h for the points k of the lattice of spacing h with |k| h < radius (0 included)."""
    m = int(math.ceil(radius / spacing))
    axis = np.arange(-m, m + 1) * spacing
    r = np.sqrt(sum(g * g for g in np.meshgrid(*([axis] * dimension), indexing="ij"))).ravel()
    return r[r < radius]


@functools.lru_cache(maxsize=64)
def rest_lattice(radius: float, spacing: float, dimension: int) -> tuple[float, float]:
    """(rho0, D_rest = sum_k |grad_k C_i|^2) of an interior particle of the rest lattice of spacing h.

    rho0 = sum of W(|k| h) over the lattice points k with |k| h < h_k, self included (so C = 0 on
    the lattice). There grad_i C_i = 0 by symmetry, so D_rest = (1/rho0^2) sum_{k != 0} |gradW|^2.
    """
    poly6, spiky = kernel_constants(radius, dimension)
    r = _lattice_distances(radius, spacing, dimension)
    rho0 = float(np.sum(poly6 * (radius**2 - r**2) ** 3))
    grad = spiky * (radius - r[r > 0]) ** 2
    return rho0, float(np.sum(grad**2)) / rho0**2


def lattice_neighbours(radius: float, spacing: float, dimension: int) -> int:
    """The neighbours a particle of the rest lattice has within h_k."""
    return len(_lattice_distances(radius, spacing, dimension)) - 1


def wall_box(domain) -> np.ndarray:
    """(3, 3) float64: per axis (columns), the lower and upper faces' positions (rows 0, 1) and
    row 2 a bit set: 1 the lower face is a wall, 2 the upper (0 for an open face or a 2D z)."""
    lower, upper, open_mask = domain.arrays()
    box = np.zeros((3, 3))
    for d in range(len(lower)):
        box[0, d], box[1, d] = lower[d], upper[d]
        box[2, d] = (0 if open_mask[d, 0] else 1) + (0 if open_mask[d, 1] else 2)
    return box


# --------------------------------------------------------------------------------------------------
# The step: predict -> bin -> K x (lambda, dx, collide) -> velocities, XSPH


def step_pbf(state, params, domain, obstacles, dt: float) -> np.ndarray:
    """One PBF step of the water `state` (water.WaterState) in place, with the checked
    water.WaterParams `params`; returns the mask of particles that left by an open face (the
    caller removes them). state.fill becomes rho / rho0 of the last iteration."""
    skin, e = params.skin * params.spacing, params.restitution
    scratch = np.zeros_like(state.velocities)  # collisions move positions only: reflections land here

    # 1. predict; a held particle (an emitter's, a sink's) moves at its zone's velocity
    x0 = state.positions
    v_pred = state.velocities + dt * np.array(params.gravity)
    held = np.zeros(len(x0), dtype=np.bool_)
    if params.emitters or params.sinks:
        hold_kernel(x0, state.velocities, v_pred, *_zone_arrays(params, x0.shape[1]), held)
    x_pred = x0 + dt * v_pred
    _, collisions = collide(domain, obstacles, x0, x_pred, scratch, skin, e)  # who left: after the last iteration

    # 2. bin by x* so that each particle's neighbours lie close in memory; the list for the step
    grid = CellGrid.build(x_pred, params.radius)
    x0, x_pred, state.ids, held = (gather(a, grid.order) for a in (x0, x_pred, state.ids, held))
    constraint = DensityConstraint(x_pred, grid, held, params, domain)

    # 3. K Jacobi iterations of the density constraint, each followed by rule (d)
    x_next = np.empty_like(x_pred)
    for _ in range(params.pbf_iterations):
        constraint.project(x_pred, x_next)
        left, hits = collide(domain, obstacles, x_pred, x_next, scratch, skin, e)
        collisions += hits
        x_pred, x_next = x_next, x_pred

    # 4. velocities from the move, then XSPH viscosity
    c = 1.0 - (1.0 - params.pbf_xsph) ** (dt / params.reference_dt)  # c per reference clock (docstring)
    state.velocities = constraint.xsph(x_pred, (x_pred - x0) / dt, c)
    state.positions, state.fill = x_pred, constraint.density
    state.collisions += collisions
    return left


class DensityConstraint:
    """What one step's iterations share: the neighbour list of x*, the held mask, the walls and
    the kernels' constants. `project` is one Jacobi iteration, `xsph` the viscosity."""

    def __init__(self, x: np.ndarray, grid: CellGrid, held: np.ndarray, params, domain):
        n, dim = x.shape
        self.h = h = params.radius
        self.rho0, grad2_rest = rest_lattice(h, params.spacing, dim)
        self.poly6, self.spiky = kernel_constants(h, dim)
        self.eps = params.pbf_relaxation * grad2_rest
        self.c_floor = 0.0 if params.pbf_unilateral else -1.0  # C >= -1 always: -1 clamps nothing
        self.scorr_scale = params.pbf_scorr_k / grad2_rest
        self.inv_w_dq = 1.0 / (self.poly6 * (h * h * (1.0 - SCORR_DQ**2)) ** 3)
        self.scorr_shift = (((h * h - params.spacing**2) / (h * h * (1.0 - SCORR_DQ**2))) ** 3) ** SCORR_N
        self.box = wall_box(domain)
        self.held = held
        self.nbr, self.count = neighbour_list(x, grid, h, 2 * lattice_neighbours(h, params.spacing, dim) + 8)
        self.lam = np.empty(n)
        self.density = np.empty(n)

    def project(self, x: np.ndarray, x_out: np.ndarray) -> None:
        """Every lambda from x, then x_out = x + dx."""
        pbf_lambda_kernel(x, self.nbr, self.count, self.box, self.h, self.poly6, self.spiky, self.rho0, self.eps,
                          self.c_floor, self.lam, self.density)
        pbf_delta_kernel(x, self.nbr, self.count, self.box, self.lam, self.held, self.h, self.poly6, self.spiky,
                         self.rho0, self.scorr_scale, self.inv_w_dq, self.scorr_shift, x_out)

    def xsph(self, x: np.ndarray, v: np.ndarray, c: float) -> np.ndarray:
        v_out = np.empty_like(v)
        xsph_kernel(x, v, self.nbr, self.count, self.box, self.held, self.h, self.poly6, c / self.rho0, v_out)
        return v_out


def _zone_arrays(params, dim: int):
    """Emitters then sinks: lower (Z, D), upper (Z, D), velocity (Z, D), coast (Z,) bool."""
    zones = (*params.emitters, *params.sinks)
    lo = np.array([z.lower for z in zones], dtype=np.float64).reshape(-1, dim)
    hi = np.array([z.upper for z in zones], dtype=np.float64).reshape(-1, dim)
    vel = np.array([z.velocity for z in zones], dtype=np.float64).reshape(-1, dim)
    coast = np.arange(len(zones)) >= len(params.emitters)
    return lo, hi, vel, coast


def neighbour_list(x: np.ndarray, grid: CellGrid, radius: float, capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """The pairs closer than `radius`, for particles in the grid's cell order: particle i's
    neighbours (itself excluded, in cell order) are nbr[i, :count[i]] (nbr (N, C) int32). C starts
    at `capacity`; a particle with more neighbours (the overflow the kernel reports in count) makes
    the list be built again with room for the most any has, so none is ever dropped."""
    n = len(x)
    chunks, block = grid.chunks(N_CHUNKS), grid.max_block_count()
    count = np.zeros(n, dtype=np.int64)
    while True:
        nbr = np.empty((n, capacity), dtype=np.int32)
        neighbour_list_kernel(x, grid.cell_start, grid.origin, grid.cell_size, grid.dims, chunks, block, radius, nbr,
                              count)
        most = int(count.max()) if n else 0
        if most <= capacity:
            return nbr, count
        capacity = most


# --------------------------------------------------------------------------------------------------
# Kernels (particles in cell order; each has a numpy twin below, tests/test_pbf.py holds them equal)


@numba.njit(parallel=True, **JIT)
def hold_kernel(x, v, v_pred, lo, hi, vel, coast, held):
    """A particle in a zone is held: v_pred = the zone's velocity (an emitter) or v (a sink, which
    wins where zones overlap, as in water_kernels.hold_zones_kernel); faces count as inside."""
    n, dim = x.shape
    for i in numba.prange(n):
        for z in range(lo.shape[0]):
            if in_box(x, i, lo[z], hi[z]):
                held[i] = True
                for d in range(dim):
                    v_pred[i, d] = v[i, d] if coast[z] else vel[z, d]


@numba.njit(parallel=True, fastmath=True, **JIT)
def neighbour_list_kernel(x, cell_start, origin, cell_size, dims, chunks, block, radius, nbr, count):
    """count[i] = the number of j != i closer than `radius`, and the first nbr.shape[1] of them
    (in cell order) into nbr[i]. Chunks of whole cells: the 3^D block around a cell is gathered once
    (`block` = the most any holds; candidates farther than `radius` from the cell's box dropped),
    then each particle of the cell runs over it, as in water_kernels.water_velocity_kernel."""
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
            cx = c % dims[0]
            cy = (c // dims[0]) % dims[1]
            cz = c // (dims[0] * dims[1])
            lox = origin[0] + cx * cell_size
            loy = origin[1] + cy * cell_size
            loz = origin[2] + cz * cell_size
            m = 0
            base = 0  # where the cell's own particles start in the buffers
            for zz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
                for yy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                    row = (zz * dims[1] + yy) * dims[0]
                    for j in range(cell_start[row + max(cx - 1, 0)], cell_start[row + min(cx + 1, dims[0] - 1) + 1]):
                        ex = max(lox - x[j, 0], 0.0, x[j, 0] - lox - cell_size)
                        ey = max(loy - x[j, 1], 0.0, x[j, 1] - loy - cell_size)
                        ez = max(loz - x[j, 2], 0.0, x[j, 2] - loz - cell_size) if dim == 3 else 0.0
                        if j == cell_start[c]:
                            base = m
                        elif ex * ex + ey * ey + ez * ez >= r2max:
                            continue
                        bx[m] = x[j, 0]
                        by[m] = x[j, 1]
                        bz[m] = x[j, 2] if dim == 3 else 0.0
                        bj[m] = j
                        m += 1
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


# The kernels below run over particle i's neighbours j, then over their images in the walls near i
# (mirror_planes): `mask` picks the axes an image is mirrored on; the images include i's own
# (k = -1 stands for j = i). The walls are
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
    dim = x.shape[1]
    dx = x[i, 0] - _image(x[j, 0], p0, m0)
    dy = x[i, 1] - _image(x[j, 1], p1, m1)
    dz = x[i, 2] - _image(x[j, 2], p2, m2) if dim == 3 else 0.0
    return dx, dy, dz


@numba.njit(parallel=True, fastmath=True, **JIT)
def pbf_lambda_kernel(x, nbr, count, box, h, poly6, spiky, rho0, eps, c_floor, lam_out, density_out):
    """Eq. (1), (11): lam_out[i] = lambda_i and density_out[i] = rho_i / rho0, for every i from the
    same positions x, with C_i floored at c_floor (0: unilateral; -1: the paper's C). Pairs of the
    list farther than h apart (they moved) add nothing."""
    n, dim = x.shape
    for i in numba.prange(n):
        rho = poly6 * h**6  # self: W(0)
        gx = 0.0  # rho0 grad_i C_i
        gy = 0.0
        gz = 0.0
        g2 = 0.0  # rho0^2 sum_{j != i} |grad_j C_i|^2 (an image's own share, cross terms left out)
        for k in range(count[i]):
            j = np.uint64(nbr[i, k])  # unsigned: no wraparound check on the gathers
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2] if dim == 3 else 0.0
            w, s, r2 = _pair(dx, dy, dz, h, poly6, spiky)
            rho += w
            gx += s * dx
            gy += s * dy
            gz += s * dz
            g2 += s * s * r2
        near, p0, p1, p2 = mirror_planes(x, i, box, h)
        for mask in range(1, 1 << dim):
            if mask & near != mask:
                continue
            for k in range(-1, count[i]):
                j = np.int64(i) if k < 0 else np.int64(nbr[i, k])
                dx, dy, dz = _image_offset(x, i, j, p0, p1, p2, mask & 1, mask & 2, mask & 4)
                if dx * dx + dy * dy + dz * dz >= h * h:
                    continue  # most images lie beyond h: they add nothing, so skip the sqrt
                w, s, r2 = _pair(dx, dy, dz, h, poly6, spiky)
                rho += w
                if j == i:
                    s *= 2.0
                else:
                    g2 += s * s * r2
                gx += s * dx
                gy += s * dy
                gz += s * dz
        density_out[i] = rho / rho0
        c = max(rho / rho0 - 1.0, c_floor)
        lam_out[i] = -c / ((gx * gx + gy * gy + gz * gz + g2) / (rho0 * rho0) + eps)


@numba.njit(inline="always", fastmath=True, **JIT)
def _scorr(w, scorr_scale, inv_w_dq, scorr_shift):
    """Eq. (13), less its value at the rest spacing: -scorr_scale max((W / W(dq))^4 - shift, 0)."""
    ratio = w * inv_w_dq
    ratio *= ratio
    return -scorr_scale * max(ratio * ratio - scorr_shift, 0.0)  # n = SCORR_N = 4


@numba.njit(parallel=True, fastmath=True, **JIT)
def pbf_delta_kernel(x, nbr, count, box, lam, held, h, poly6, spiky, rho0, scorr_scale, inv_w_dq, scorr_shift, x_out):
    """Eq. (12)-(14): x_out[i] = x_i + dx_i, with s_corr = -scorr_scale max((W(r) / W(dq))^4 -
    scorr_shift, 0) (scorr_scale = k / D_rest, m^2: module docstring); a held particle stays."""
    n, dim = x.shape
    for i in numba.prange(n):
        mx = 0.0
        my = 0.0
        mz = 0.0
        if not held[i]:
            li = lam[i]
            for k in range(count[i]):
                j = np.uint64(nbr[i, k])  # unsigned: no wraparound check on the gathers
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                dz = x[i, 2] - x[j, 2] if dim == 3 else 0.0
                w, s, _ = _pair(dx, dy, dz, h, poly6, spiky)
                s *= li + lam[j] + _scorr(w, scorr_scale, inv_w_dq, scorr_shift)
                mx += s * dx
                my += s * dy
                mz += s * dz
            near, p0, p1, p2 = mirror_planes(x, i, box, h)
            for mask in range(1, 1 << dim):
                if mask & near != mask:
                    continue
                for k in range(-1, count[i]):
                    j = np.int64(i) if k < 0 else np.int64(nbr[i, k])
                    dx, dy, dz = _image_offset(x, i, j, p0, p1, p2, mask & 1, mask & 2, mask & 4)
                    if dx * dx + dy * dy + dz * dz >= h * h:
                        continue  # beyond h: nothing to add (as in pbf_lambda_kernel)
                    w, s, _ = _pair(dx, dy, dz, h, poly6, spiky)
                    s *= li + lam[j] + _scorr(w, scorr_scale, inv_w_dq, scorr_shift)
                    mx += s * dx
                    my += s * dy
                    mz += s * dz
        x_out[i, 0] = x[i, 0] + mx / rho0
        x_out[i, 1] = x[i, 1] + my / rho0
        if dim == 3:
            x_out[i, 2] = x[i, 2] + mz / rho0


@numba.njit(parallel=True, fastmath=True, **JIT)
def xsph_kernel(x, v, nbr, count, box, held, h, poly6, c_over_rho0, v_out):
    """Eq. (17): v_out[i] = v_i + (c / rho0) sum_j (v_j - v_i) W_ij over the neighbours and their
    images (an image's velocity mirrored), from one snapshot of v; a held particle keeps v_i."""
    n, dim = x.shape
    for i in numba.prange(n):
        ax = 0.0
        ay = 0.0
        az = 0.0
        if not held[i]:
            for k in range(count[i]):
                j = np.uint64(nbr[i, k])  # unsigned: no wraparound check on the gathers
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                dz = x[i, 2] - x[j, 2] if dim == 3 else 0.0
                w, _, _ = _pair(dx, dy, dz, h, poly6, 0.0)
                ax += w * (v[j, 0] - v[i, 0])
                ay += w * (v[j, 1] - v[i, 1])
                if dim == 3:
                    az += w * (v[j, 2] - v[i, 2])
            near, p0, p1, p2 = mirror_planes(x, i, box, h)
            for mask in range(1, 1 << dim):
                if mask & near != mask:
                    continue
                for k in range(-1, count[i]):
                    j = np.int64(i) if k < 0 else np.int64(nbr[i, k])
                    dx, dy, dz = _image_offset(x, i, j, p0, p1, p2, mask & 1, mask & 2, mask & 4)
                    if dx * dx + dy * dy + dz * dz >= h * h:
                        continue  # beyond h: nothing to add (as in pbf_lambda_kernel)
                    w, _, _ = _pair(dx, dy, dz, h, poly6, 0.0)
                    ax += w * ((-v[j, 0] if mask & 1 else v[j, 0]) - v[i, 0])
                    ay += w * ((-v[j, 1] if mask & 2 else v[j, 1]) - v[i, 1])
                    if dim == 3:
                        az += w * ((-v[j, 2] if mask & 4 else v[j, 2]) - v[i, 2])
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


def image_pairs(x, v, pairs, box, h):
    """Every (neighbour or image) pair of the kernels, particle by particle: for each i, the list
    of (j (M,), x_i - image of x_j (M, D), image velocities (M, D)) over its neighbours (mask 0) and
    the images of itself and its neighbours in the walls near it."""
    n, dim = x.shape
    out = []
    for i in range(n):
        lo, hi = x[i] - box[0, :dim], box[1, :dim] - x[i]
        walls = box[2, :dim].astype(int)
        use_lo = (walls & 1 > 0) & (lo < h) & ~((walls & 2 > 0) & (hi < lo))
        use_hi = ~use_lo & (walls & 2 > 0) & (hi < h)
        plane = np.where(use_lo, box[0, :dim], box[1, :dim])
        js, diffs, vels = [], [], []
        for mask in range(1 << dim):
            axes = np.array([(mask >> d) & 1 for d in range(dim)], dtype=bool)
            if (axes & ~(use_lo | use_hi)).any():
                continue
            j = np.nonzero(pairs[i])[0]
            if mask:
                j = np.concatenate([[i], j])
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


def pbf_lambda_reference(x, pairs, box, h, rho0, eps, c_floor):
    """Eq. (1), (11) by numpy: (lambda (N,), rho / rho0 (N,))."""
    n, dim = x.shape
    poly6, _ = kernel_constants(h, dim)
    lam, density = np.zeros(n), np.zeros(n)
    for i, (j, diff, _) in enumerate(image_pairs(x, x, pairs, box, h)):
        w, grad = _weights(diff, h, dim)
        own = np.where((j == i)[:, None], 2.0, 1.0) * grad
        rho = poly6 * h**6 + w.sum()
        denom = (np.sum(own.sum(axis=0) ** 2) + np.sum(grad[j != i] ** 2)) / rho0**2 + eps
        density[i] = rho / rho0
        lam[i] = -max(rho / rho0 - 1.0, c_floor) / denom
    return lam, density


def pbf_delta_reference(x, pairs, box, lam, held, h, rho0, scorr_scale, scorr_shift):
    """Eq. (12)-(14) by numpy: the new positions."""
    n, dim = x.shape
    poly6, _ = kernel_constants(h, dim)
    w_dq = poly6 * (h * h * (1.0 - SCORR_DQ**2)) ** 3
    x_out = x.copy()
    for i, (j, diff, _) in enumerate(image_pairs(x, x, pairs, box, h)):
        if held[i]:
            continue
        w, grad = _weights(diff, h, dim)
        scorr = -scorr_scale * np.maximum((w / w_dq) ** SCORR_N - scorr_shift, 0.0)
        x_out[i] += np.sum((lam[i] + lam[j] + scorr)[:, None] * grad, axis=0) / rho0
    return x_out


def xsph_reference(x, v, pairs, box, held, h, c, rho0):
    """Eq. (17) by numpy: the new velocities."""
    v_out = v.copy()
    for i, (_, diff, v_img) in enumerate(image_pairs(x, v, pairs, box, h)):
        if not held[i]:
            w, _ = _weights(diff, h, x.shape[1])
            v_out[i] += (c / rho0) * (w @ (v_img - v[i]))
    return v_out
