"""Position Based Fluids (Macklin & Müller, SIGGRAPH 2013; MODEL.md §4): water's second method.

Where the paper's model pushes particles apart by a behavioural rule, PBF moves them to positions
that keep each particle's density at the rest density rho0, by K Jacobi iterations per step:

  1. predict  v* = v + dt g,  x* = x + dt v*;  walls and obstacles along x -> x*
  2. bin      the cell grid of x* and the neighbour list: the pairs closer than h_k at x*, kept for
              the whole step (the paper's Algorithm 1 finds neighbours once per step); so is the
              list of the walls' mirror images (below) closer than h_k plus a skin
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

import numpy as np

from .boundaries import carried_clearance, collide
from .jit import N_CHUNKS
from .neighbours import CellGrid
from .particles import gather
from .pbf_kernels import (
    SCORR_DQ,
    SCORR_N,
    hold_kernel,
    image_list_kernel,
    kernel_constants,
    neighbour_list_kernel,
    pbf_delta_kernel,
    pbf_lambda_kernel,
    three_columns,
    xsph_kernel,
)

# The image list's skin: this many times the largest move the last step's iterations made (two
# particles of a pair both move, and the moves change from step to step), at most IMAGE_SKIN_CAP h_k.
# Where the steps are calm (the 3D dam break's accurate level: moves of 0.5 % of h_k) the list is as
# short as it can be. In the drafts (PBF at 3x its CFL dt) the iterations move some particle by up to
# h_k a step, and an uncapped skin lists nearly every image (the 3D draft: 14 ms a step, against
# 9.6 ms capped and 11 ms with the images searched among all neighbours every iteration). The 2D
# draft's worst error over 12 dt twins, in the mean: 7.0 % searched every iteration, 7.4 % with the
# uncapped skin, 7.6 % capped, 8.4 % with no skin.
IMAGE_SKIN_MOVES = 4.0
IMAGE_SKIN_CAP = 0.5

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


@functools.lru_cache(maxsize=64)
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
    carried = carried_clearance(state, obstacles, skin)  # the obstacles' bound, carried through every collision pass
    _, collisions = collide(domain, obstacles, x0, x_pred, scratch, skin, e, carried)  # who left: after the last iteration

    # 2. bin by x* so that each particle's neighbours lie close in memory; the list for the step
    grid = CellGrid.build(x_pred, params.radius)
    x0, x_pred, state.ids, held, state.clearance = (gather(a, grid.order) for a in (x0, x_pred, state.ids, held, state.clearance))
    clearance = state.clearance if carried is not None else None
    image_skin = params.radius if state.image_skin is None else state.image_skin
    constraint = DensityConstraint(x_pred, grid, held, params, domain, image_skin)
    x_listed = x_pred.copy()

    # 3. K Jacobi iterations of the density constraint, each followed by rule (d)
    x_next = np.empty_like(x_pred)
    for _ in range(params.pbf_iterations):
        constraint.project(x_pred, x_next)
        left, hits = collide(domain, obstacles, x_pred, x_next, scratch, skin, e, clearance)
        collisions += hits
        x_pred, x_next = x_next, x_pred
    state.image_skin = min(IMAGE_SKIN_MOVES * largest_move(x_listed, x_pred), IMAGE_SKIN_CAP * params.radius)

    # 4. velocities from the move, then XSPH viscosity
    c = 1.0 - (1.0 - params.pbf_xsph) ** (dt / params.reference_dt)  # c per reference clock (docstring)
    state.velocities = constraint.xsph(x_pred, (x_pred - x0) / dt, c)
    state.positions, state.fill = x_pred, constraint.density
    state.collisions += collisions
    return left


class DensityConstraint:
    """What one step's iterations share: the neighbour and image lists of x*, the held mask, the
    walls and the kernels' constants. `project` is one Jacobi iteration, `xsph` the viscosity."""

    def __init__(self, x: np.ndarray, grid: CellGrid, held: np.ndarray, params, domain, image_skin: float = 0.0):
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
        capacity = 2 * lattice_neighbours(h, params.spacing, dim) + 8
        self.nbr, self.count = neighbour_list(x, grid, h, capacity)
        reach = h + image_skin  # room for the images of a ball of that radius: rows rarely overflow
        self.images = image_list(three_columns(x), self.nbr, self.count, self.box, reach, int(capacity * (reach / h) ** dim))
        self.lam = np.empty(n)
        self.density = np.empty(n)

    def project(self, x: np.ndarray, x_out: np.ndarray) -> None:
        """Every lambda from x, then x_out = x + dx."""
        x = three_columns(x)
        pbf_lambda_kernel(x, self.nbr, self.count, *self.images, self.h, self.poly6, self.spiky, self.rho0, self.eps,
                          self.c_floor, self.lam, self.density)
        pbf_delta_kernel(x, self.nbr, self.count, *self.images, self.lam, self.held, self.h, self.poly6, self.spiky,
                         self.rho0, self.scorr_scale, self.inv_w_dq, self.scorr_shift, x_out)

    def xsph(self, x: np.ndarray, v: np.ndarray, c: float) -> np.ndarray:
        v_out = np.empty_like(v)
        xsph_kernel(three_columns(x), three_columns(v), self.nbr, self.count, *self.images, self.held, self.h, self.poly6,
                    c / self.rho0, v_out)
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
    neighbours (itself excluded, in cell order) are nbr[i, :count[i]] (nbr (N, C) int32)."""
    chunks, block = grid.chunks(N_CHUNKS), grid.max_block_count()
    return _with_room(lambda rows, count: neighbour_list_kernel(
        x, grid.cell_start, grid.origin, grid.cell_size, grid.dims, chunks, block, radius, rows, count), len(x), capacity)


def image_list(x, nbr, count, box, reach: float, capacity: int):
    """(images (N, C) int32, image_count (N,), planes (N, 3)): the mirror images within `reach`
    of each particle, of itself and of its neighbours nbr[i, :count[i]], in the walls within
    `reach` of it (pbf_kernels.image_list_kernel: an entry is 8 j + the mask of mirrored axes)."""
    planes = np.zeros((len(x), 3))
    images, image_count = _with_room(lambda rows, n_rows: image_list_kernel(
        x, nbr, count, box, reach, rows, n_rows, planes), len(x), capacity)
    return images, image_count, planes


def largest_move(a: np.ndarray, b: np.ndarray) -> float:
    """max_i |a_i - b_i| (m)."""
    if not len(a):
        return 0.0
    d = a - b
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d))))  # einsum: 4x faster than sum(d**2, axis=1)


def _with_room(fill, n: int, capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows (n, C) int32, counts (n,)) from `fill(rows, counts)`, which writes each row's first C
    entries and its full count. C starts at `capacity`; a row with more (the overflow `fill`
    reports in counts) makes the rows be filled again with room for the most any has, so none is
    ever dropped."""
    counts = np.zeros(n, dtype=np.int64)
    while True:
        rows = np.empty((n, capacity), dtype=np.int32)
        fill(rows, counts)
        most = int(counts.max()) if n else 0
        if most <= capacity:
            return rows, counts
        capacity = most
