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
reads only the eddies of its own cell (`EddyField`, built once per clock by `build_field`).

Life of an eddy, each clock (`step_eddies`, phases in this order):
  move    free eddies move with the wind plus the OTHER eddies' velocity at their centre (an eddy
          does not move itself), by the midpoint rule; they bounce elastically off the domain walls
          and obstacles, and leave through open faces (removed)
  age     strength s(age) = ramp(age / growth_time) * decay^((age - growth_time)_+ / dt0), with a
          smoothstep ramp 0 -> 1 over growth_time (s), then the paper's per-clock decay, written in
          closed form so that any dt gives the same s at the same age; fixed eddies keep s = 1
  remove  free eddies past their growth whose strength is below `remove_below`
  birth   a Poisson number of births with mean spawn_rate * dt / dt0 (spawn_rate is the expected
          births per reference clock: the expected count over a time t is spawn_rate * t / dt0 for
          any dt; at dt = dt0 and spawn_rate = p << 1 it is the paper's "born with probability p"
          to O(p^2)); radius uniform in [radius_min, radius_max], |omega| uniform in
          [omega_min, omega_max], direction +/- with even odds, centre uniform in the spawn boxes
          (area-weighted; the whole domain when none is given), never inside an obstacle. A birth
          over `max_eddies` or with no free spot after 32 tries is counted in `dropped`, never
          silently lost.

Fixed eddies (the hatched circles of the paper's Fig. 3.5, 3.6, 3.9) are given by the scene; they
never move, grow, decay nor die.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numba
import numpy as np

from .boundaries import collide
from .domain import Domain
from .jit import JIT, serial_if_small
from .params import ParamError, Spec, check_box, check_section, split_structured
from .particles import append_rows, keep_rows

# Kinds "table"/"tables" are structured keys checked by the owner's from_table, not by check_section.
EDDY_SPECS = {
    "reference_dt": Spec("float", "s", "the paper's clock dt0: decay and spawn_rate are per this clock "
                         "(inherited from the parent table when absent)", default=1.0 / 30.0, lo=0.0, lo_open=True, hi=10.0),
    "wind": Spec("vector", "m/s", "constant wind added to the eddies' field", default=(0.0, 0.0)),
    "spawn_rate": Spec("float", "1/clock", "expected births per reference clock (Poisson)", default=0.0, lo=0.0, hi=1e4),
    "initial": Spec("int", "eddies", "free eddies born at full strength when the field is made", default=0, lo=0, hi=1_000_000),
    "radius_min": Spec("float", "m", "smallest core radius a of a new eddy", default=0.05, lo=0.0, lo_open=True),
    "radius_max": Spec("float", "m", "largest core radius a of a new eddy", default=0.2, lo=0.0, lo_open=True),
    "omega_min": Spec("float", "rad/s", "smallest |angular speed| of a new eddy's core", default=1.0, lo=0.0),
    "omega_max": Spec("float", "rad/s", "largest |angular speed| of a new eddy's core", default=4.0, lo=0.0),
    "growth_time": Spec("float", "s", "time a new eddy takes to ramp up to full strength", default=0.5, lo=0.0, hi=1e4),
    "decay": Spec("float", "1/clock", "strength kept per reference clock after growth",
                  default=0.99, lo=0.0, lo_open=True, hi=1.0),
    "remove_below": Spec("float", "1", "a grown free eddy weaker than this is removed", default=0.05, lo=0.0, hi=1.0),
    "cutoff": Spec("float", "1", "reach of an eddy's tail, in core radii (exact Rankine up to half of it)",
                   default=4.0, lo=2.0, hi=100.0),
    "max_eddies": Spec("int", "eddies", "capacity: most eddies alive at once, fixed ones included",
                       default=256, lo=0, hi=1_000_000),
    "skin": Spec("float", "m", "distance eddy centres keep from walls and obstacles", default=1e-3, lo=0.0, hi=1.0),
    "spawn": Spec("tables", "", "[[...eddies.spawn]] boxes (lower, upper) where eddies are born; none = the whole domain",
                  default=()),
    "fixed": Spec("tables", "", "[[...eddies.fixed]] eddies fixed in place (centre, radius, omega)", default=()),
}

SPAWN_BOX_SPECS = {
    "lower": Spec("vector", "m", "lower corner", required=True),
    "upper": Spec("vector", "m", "upper corner", required=True),
}

FIXED_EDDY_SPECS = {
    "centre": Spec("vector", "m", "centre of the eddy", required=True),
    "radius": Spec("float", "m", "core radius a", required=True, lo=0.0, lo_open=True),
    "omega": Spec("float", "rad/s", "signed angular speed of the core (> 0 anticlockwise)", required=True),
}


@dataclass(frozen=True)
class SpawnBox:
    lower: tuple[float, float]
    upper: tuple[float, float]


@dataclass(frozen=True)
class FixedEddy:
    centre: tuple[float, float]
    radius: float
    omega: float


@dataclass(frozen=True)
class EddyParams:
    """Checked eddy-field parameters (units in EDDY_SPECS)."""

    reference_dt: float = 1.0 / 30.0
    wind: tuple[float, float] = (0.0, 0.0)
    spawn_rate: float = 0.0
    initial: int = 0
    radius_min: float = 0.05
    radius_max: float = 0.2
    omega_min: float = 1.0
    omega_max: float = 4.0
    growth_time: float = 0.5
    decay: float = 0.99
    remove_below: float = 0.05
    cutoff: float = 4.0
    max_eddies: int = 256
    skin: float = 1e-3
    spawn: tuple[SpawnBox, ...] = ()
    fixed: tuple[FixedEddy, ...] = ()

    @staticmethod
    def from_table(raw: dict, section: str = "eddies", reference_dt: float | None = None) -> EddyParams:
        """Check one eddies table; `reference_dt` is the parent table's clock, used when absent here."""
        v, nested = split_structured(section, raw, EDDY_SPECS)
        if "reference_dt" not in raw and reference_dt is not None:
            v["reference_dt"] = reference_dt
        spawn = tuple(
            SpawnBox(**check_box(f"{section}.spawn[{k}]", t, SPAWN_BOX_SPECS)) for k, t in enumerate(nested.get("spawn", ()))
        )
        fixed = tuple(
            FixedEddy(**check_section(f"{section}.fixed[{k}]", t, FIXED_EDDY_SPECS, 2))
            for k, t in enumerate(nested.get("fixed", ()))
        )
        return EddyParams(spawn=spawn, fixed=fixed, **v).checked(section)

    def checked(self, section: str = "eddies") -> EddyParams:
        """Cross-parameter checks (each parameter alone is checked by its Spec)."""
        if self.radius_min > self.radius_max:
            raise ParamError(f"{section}.radius_min: {self.radius_min} m exceeds radius_max = {self.radius_max} m")
        if self.omega_min > self.omega_max:
            raise ParamError(f"{section}.omega_min: {self.omega_min} rad/s exceeds omega_max = {self.omega_max} rad/s")
        if len(self.fixed) + self.initial > self.max_eddies:
            raise ParamError(
                f"{section}.max_eddies: {self.max_eddies} is fewer than the {len(self.fixed)} fixed "
                f"+ {self.initial} initial eddies"
            )
        return self


@dataclass
class EddyState:
    """The eddies alive now (K of them; fixed ones first, in the scene's order).

    centres:  (K, 2) float64, m
    radius:   (K,) float64, core radius a, m
    omega:    (K,) float64, signed angular speed of the core at full strength, rad/s (> 0 anticlockwise)
    age:      (K,) float64, s since birth
    strength: (K,) float64, in [0, 1], multiplies omega (growth then decay)
    fixed:    (K,) bool, fixed in place (never moves, decays nor dies)
    ids:      (K,) int64, unique, in order of birth
    births, dropped: eddies born so far; births refused (capacity, or no spot outside the obstacles)
    """

    ROWS: ClassVar[tuple[str, ...]] = ("centres", "radius", "omega", "age", "strength", "fixed", "ids")  # one row per eddy

    centres: np.ndarray
    radius: np.ndarray
    omega: np.ndarray
    age: np.ndarray
    strength: np.ndarray
    fixed: np.ndarray
    ids: np.ndarray
    next_id: int = 0
    births: int = 0
    removed: int = 0
    dropped: int = 0
    time: float = 0.0

    @property
    def count(self) -> int:
        return int(self.centres.shape[0])

    def copy(self) -> EddyState:
        return replace(self, **{k: getattr(self, k).copy() for k in self.ROWS})


def strength_at(age: np.ndarray, params: EddyParams) -> np.ndarray:
    """s(age): smoothstep ramp over growth_time, then decay per reference clock (closed form in age)."""
    age = np.asarray(age, dtype=np.float64)
    if params.growth_time > 0:
        q = np.clip(age / params.growth_time, 0.0, 1.0)
        ramp = q * q * (3.0 - 2.0 * q)
    else:
        ramp = np.ones_like(age)
    past = np.maximum(age - params.growth_time, 0.0) / params.reference_dt
    return ramp * np.power(params.decay, past)


def init_eddies(params: EddyParams, domain: Domain, rng: np.random.Generator, obstacles=None) -> EddyState:
    """The scene's fixed eddies, then `initial` free eddies at full strength (age = growth_time)."""
    _check_spawn_regions(params, domain)
    k = len(params.fixed)
    state = EddyState(
        centres=np.array([f.centre for f in params.fixed], dtype=np.float64).reshape(k, 2),
        radius=np.array([f.radius for f in params.fixed], dtype=np.float64),
        omega=np.array([f.omega for f in params.fixed], dtype=np.float64),
        age=np.zeros(k),
        strength=np.ones(k),
        fixed=np.ones(k, dtype=np.bool_),
        ids=np.arange(k, dtype=np.int64),
        next_id=k,
    )
    _birth(state, params, domain, rng, obstacles, params.initial, age=params.growth_time)
    return state


def step_eddies(state: EddyState, params: EddyParams, dt: float, rng: np.random.Generator, domain: Domain,
                obstacles=None, field: EddyField | None = None) -> None:
    """One clock of the eddy field, in place: move -> age -> remove -> birth.

    `field`: the snapshot `build_field(state, params)` if the caller already made it this clock.
    """
    _move(state, params, dt, domain, obstacles, field)
    _age(state, params, dt)
    _remove_weak(state, params)
    births = int(rng.poisson(params.spawn_rate * dt / params.reference_dt)) if params.spawn_rate > 0 else 0
    _birth(state, params, domain, rng, obstacles, births, age=0.0)
    state.time += dt


def _move(state: EddyState, params: EddyParams, dt: float, domain: Domain, obstacles, fld) -> None:
    """Free eddies move with the wind and the other eddies (midpoint rule), then collide."""
    free = np.nonzero(~state.fixed)[0]
    if len(free) == 0:
        return
    if fld is None:
        fld = build_field(state, params)
    x_old = np.ascontiguousarray(state.centres[free])
    x_new = np.empty_like(x_old)
    v = np.empty_like(x_old)
    with serial_if_small(len(free)):
        advect_midpoint(x_old, _NO_EXTRA, dt, free.astype(np.int64), *fld.kernel_args(), x_new, v)
        left, _ = collide(domain, obstacles, x_old, x_new, v, params.skin, 1.0)  # elastic
    state.centres[free] = x_new
    if left.any():
        gone = np.zeros(state.count, dtype=np.bool_)
        gone[free[left]] = True
        _drop(state, gone)


def _age(state: EddyState, params: EddyParams, dt: float) -> None:
    state.age += dt
    free = ~state.fixed
    state.strength[free] = strength_at(state.age[free], params)


def _remove_weak(state: EddyState, params: EddyParams) -> None:
    gone = ~state.fixed & (state.age >= params.growth_time) & (state.strength < params.remove_below)
    if gone.any():
        _drop(state, gone)


def _drop(state: EddyState, gone: np.ndarray) -> None:
    state.removed += int(gone.sum())
    keep_rows(state, ~gone)


def _spawn_boxes(params: EddyParams, domain: Domain) -> tuple[np.ndarray, np.ndarray]:
    """Spawn boxes clipped to the domain: (B, 2) lower, (B, 2) upper; the domain when none given."""
    dlo, dhi = np.array(domain.lower, dtype=np.float64), np.array(domain.upper, dtype=np.float64)
    boxes = params.spawn or (SpawnBox(tuple(dlo), tuple(dhi)),)
    lo = np.maximum(np.array([b.lower for b in boxes], dtype=np.float64), dlo)
    hi = np.minimum(np.array([b.upper for b in boxes], dtype=np.float64), dhi)
    return lo, hi


def _check_spawn_regions(params: EddyParams, domain: Domain) -> None:
    lo, hi = _spawn_boxes(params, domain)
    for k in range(len(lo)):
        if np.any(hi[k] <= lo[k]):
            raise ParamError(f"eddies.spawn[{k}]: the box lies outside the domain")


def _birth(state: EddyState, params: EddyParams, domain: Domain, rng: np.random.Generator, obstacles, n: int, age: float) -> None:
    """Add up to n free eddies; the rest are counted in `dropped`."""
    if n <= 0:
        return
    room = max(params.max_eddies - state.count, 0)
    state.dropped += max(n - room, 0)
    n = min(n, room)
    if n == 0:
        return
    lo, hi = _spawn_boxes(params, domain)
    area = np.prod(hi - lo, axis=1)
    centres = np.empty((0, 2))
    tries = 0
    while len(centres) < n and tries < 32:  # rejection sampling outside the obstacles
        tries += 1
        m = n - len(centres)
        box = rng.choice(len(lo), size=m, p=area / area.sum())
        pts = lo[box] + rng.random((m, 2)) * (hi[box] - lo[box])
        if obstacles is not None and len(obstacles):
            pts = pts[obstacles.signed_distance(pts) > params.skin]
        centres = np.concatenate([centres, pts])
    state.dropped += n - len(centres)
    n = len(centres)
    if n == 0:
        return
    radius = rng.uniform(params.radius_min, params.radius_max, n)
    speed = rng.uniform(params.omega_min, params.omega_max, n)
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    state.births += append_rows(
        state,
        centres=centres,
        radius=radius,
        omega=sign * speed,
        age=np.full(n, age),
        strength=strength_at(np.full(n, age), params),
        fixed=np.zeros(n, dtype=np.bool_),
    )


# --------------------------------------------------------------------------------------------------
# The field: a snapshot of the eddies, binned, for fast queries


_NO_EXTRA = np.zeros((0, 2))
# Reassociation lets LLVM run the sum over a cell's eddies in SIMD lanes (a fixed order per build,
# so still deterministic); no flag that assumes away NaN or infinity.
_FAST = True
_NO_SKIP = np.zeros(0, dtype=np.int64)

# Rows of EddyField.items: one column per (cell, eddy) registration, the eddy's data copied so that a
# cell's eddies are contiguous in memory, and stored row-wise so the inner loop runs in SIMD lanes.
_CX, _CY, _A2, _W, _RT2, _INVSPAN = range(6)
_NROW = 6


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
    dims = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
    rt = 0.5 * rc
    data = np.empty((_NROW, len(live)))
    data[_CX] = c[:, 0]
    data[_CY] = c[:, 1]
    data[_A2] = a * a
    data[_W] = w[live]
    data[_RT2] = rt * rt
    data[_INVSPAN] = 1.0 / (rc * rc - rt * rt)
    counts = np.zeros(int(dims[0] * dims[1]) + 1, dtype=np.int64)
    _register(data[_CX], data[_CY], rc, lo, 1.0 / cell, cell, dims, counts, counts, _NO_SKIP, True)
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


def field_velocity_reference(points, centres, radius, omega_eff, cutoff, wind, skip=None) -> np.ndarray:
    """The field by the dense sum over all eddies (numpy reference of field_velocity)."""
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
