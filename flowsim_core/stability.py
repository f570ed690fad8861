"""The stability bounds of the explicit steps (MODEL.md §4, "Stability of the explicit steps").

Each bound is a largest safe dt, derived from the scene's own parameters and a speed:

- rule (a), the paper's water: a central pair force f(r) n_j, f = alpha (1/r_eff^2 - s) within the
  reach rho (s = 1/rho^2 in the contact form, 0 in the paper's). Linearised about the rest lattice
  of spacing h, a wave of displacements u exp(i q.x) has omega(q)^2 among the eigenvalues of
      D(q) = sum_j (1 - cos q.r_j) [ |f'(r_j)| n_j n_j^T - (f(r_j) / r_j) (I - n_j n_j^T) ]
  (along the pair the stiffness |f'| = 2 alpha / r^3, across it the pair's push f / r, which
  softens), and symplectic Euler on x'' = -omega^2 x stays bounded while dt < 2 / omega (its step
  matrix has trace 2 - omega^2 dt^2). So dt < 2 / omega_max, omega_max^2 the largest eigenvalue of
  D over q (`pressure_omega`, on a grid of q h over [0, pi]^D, the zone boundary included).
  MODEL.md's estimate omega ~ sqrt(n 2 alpha / h^3) counts all n neighbours as if at h and fully
  in phase (`pressure_omega_estimate`). It is exact for the contact form in 2D (4 neighbours, all
  at h: at q h = (pi, 0) the two along x each give 2 * 2 alpha / h^3), but puts omega too high by
  sqrt(3/2) in 3D (6 at h, but only the 2 along one axis in phase at the zone boundary: 8 alpha /
  h^3 against the estimate's 12) and by 2.1x for the paper's form at R = 2.5 h (20 neighbours,
  the far ones soft as 1/r^3, out of phase at the zone boundary): there the lattice bound is
  1.9 ms at h = 2.5 mm for every R from 1.5 h to 4 h, and the (dt, R) map finds the same:
  blow-ups start at one dt for every R. In the flow, pairs come closer than h (a splash, a
  compressed floor) and stiffen as (h / r)^3, so the measured boundary lies below the lattice's:
  the maps find it at 0.5-0.9x (RULE_A_SAFE below; docs/stability/summary.txt).
  The density form, f = alpha (P_o + P_j) / (2 r_eff^2) with P = max(0, S - 1), pushes nothing at
  rest (S = 1); compressed, its linear part is the change of S: for a wave, delta S = (i / W_C)
  sum_j w'(r_j) sin(q.r_j) n_j.u, and the force alpha / 2 delta S sum_k (n_k / r_k^2)(1 + e^(-i q.r_k))
  gives the rank-one D(q) = (alpha gamma / (2 W_C R)) b a^T with a = sum_j w_j sin(q.r_j) n_j and
  b = sum_j sin(q.r_j) n_j / r_j^2 (w' = -(gamma / R) w), whose eigenvalue is a . b. Where the
  water is compressed to S > 1 the pairs also push as the paper's form times S - 1, which adds
  (S - 1) times its D: at the dam break's alpha that is 4.3 times the density term, so a splash to
  S = 1.5 takes the bound to 0.56x the rest lattice's. For the other forms a fill S is read as the
  lattice squeezed to spacing h S^(-1/D), omega^2 growing as S^(3/D). `fill` (scene_bounds,
  pressure_omega) takes the largest S in the water now: 1, the rest lattice, by default;
- rule (c): the blend 1 - (1 - beta S)^(dt/dt0) is real only while beta S <= 1 (S = 1 at rest on the
  lattice, more under compression): not a dt bound but a margin, reported as beta at rest. The
  water kernel clamps beta S to 1 (full relaxation to the neighbours' mean), so no fractional
  power of a negative is ever taken, and beta S > 1 never blew up a run. Beta matters the other
  way: it damps rule (a)'s instability. In the density form the (dt, beta) map finds the first
  blow-up at 0.32x the lattice bound with beta = 0, 0.51x at 0.1-0.2 and 0.81x from 0.3 on;
- advection, every model: CFL, dt <= C h / |v|max with C = 0.4. For water h is the particles'
  spacing; smoke and fire particles are tracers of an analytic eddy field, so their h is the field's
  smallest scale, the smallest eddy core (a tracer must not jump across a core in one step);
- smoke and fire eddies: inside an eddy's core the field is a rigid rotation, u = omega e_z x r,
  on which a step of theta = omega dt multiplies the complex position z = x + i y by a fixed
  amplification g(theta) (per step; the extrapolated integrator's is the principal root of its
  two-step recursion). After one turn, 2 pi / theta steps, the orbit's radius has grown by
  |g|^(2 pi / theta) - 1 (`turn_drift`, exact for the linear core), and dt <= `rotation_dt_bound`
  keeps that under `tol` per turn. Per integrator (smoke.INTEGRATORS; fire steps by midpoint):
    midpoint      g = 1 + i theta - theta^2 / 2, |g|^2 = 1 + theta^4 / 4: drift ~ (pi/4) theta^3
    extrapolated  x_mid = x + dt/2 v_prev, v = u(x_mid), x += dt v; with w = dt v the step is
                  (z, w_prev) -> (z + w, w), w = i theta (z + w_prev / 2), whose matrix has the
                  characteristic polynomial g^2 - (1 + 3i theta / 2) g + i theta / 2: drift
                  ~ (pi/2) theta^3, twice midpoint's (the second root, |g| ~ theta/2, dies out)
    euler         (the paper's forward step, for reference) g = 1 + i theta: drift ~ pi theta, unstable
                  at every dt, as MODEL.md says
  The leading terms alone put the bound 0.2% (midpoint) and 2.4% (extrapolated) too far out at
  tol = 1% (the drift there is 1.005% and 1.08%), so the bound solves the exact drift by
  bisection. On a tracer (smoke.core_orbit_drift) the exact drift holds to 2% while the tracer
  stays in the core (tests/test_stability.py).

The physical bound on kinetic energy (`specific_energy_bound`, J/kg): water in a box with elastic
walls keeps KE + gravity's potential + rule (a)'s potential (viscosity only removes energy), so
its mean KE per particle can never pass the fastest block's |v|^2 / 2 or inflow's head (an
emitter is a piston: its |v|^2 / 2 at the speed continuity squeezes it to past the obstacles,
`inflow_speed`, plus the work of pushing against at most its stagnation pressure, as much again),
plus the most potential gravity holds across the box (sum_i |g_i| extent_i: everything falling
from the top to the floor), plus rule (a)'s
potential per particle of the rest lattice, (alpha / 2) sum_j phi(|k_j| h) (`pair_potential`: what
the water's expansion can give back; compression beyond rest is paid for by the fall). The density
form holds none at rest (S = 1 pushes nothing), and PBF has no such potential. Past ENERGY_FACTOR
= 2 times it a run has blown up: that leaves room for a stable run's energy error (symplectic
Euler keeps a modified energy within O(dt)) while a blow-up passes it within tens of steps,
growing geometrically. Inside the safe region (`safe_bounds`) no run of the full maps passed 0.7
of the bound; near the boundary runs heat up, and those under 2x count as stable. The guard rolls
back at the same line (guard.energy_ratio: the mean over the water outside the emitters' zones).

|v|max is the scene's characteristic speed (`characteristic_speed`, the scale the guard judges speeds
against too) unless the caller passes the speed it measures now (the viewer's auto dt).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from .simulation import build_obstacles, obstacle_spacing

CFL = 0.4  # C of the advection bound
TURN_DRIFT = 0.01  # outward drift per turn round an eddy's core that the smoke's dt may cost
ENERGY_FACTOR = 2.0  # mean kinetic energy past this many times specific_energy_bound has blown up


def characteristic_speed(scene) -> float:
    """U, m/s: the scale speeds are judged against, here and by the guard (guard's docstring: the
    fastest speed the scene sets, or the free fall over its height)."""
    lower = np.asarray(scene.domain.lower, dtype=float)
    upper = np.asarray(scene.domain.upper, dtype=float)
    extent = upper - lower
    speeds = [0.0]

    def height_along(direction) -> float:
        d = np.zeros(len(extent))
        v = np.asarray(direction, dtype=float)[: len(extent)]
        d[: len(v)] = v
        n = float(np.linalg.norm(d))
        return float(np.abs(extent @ d) / n) if n > 0 else float(extent.max())

    water = scene.water
    if water is not None:
        for box in (*water.blocks, *water.emitters):
            speeds.append(float(np.linalg.norm(box.velocity)))
        g = float(np.linalg.norm(water.gravity))
        if g > 0:
            speeds.append(math.sqrt(g * height_along(water.gravity)))
    up = np.zeros(len(extent))
    up[1] = 1.0  # buoyancy pushes up +y in the 2D plane
    for params in scene.models_params.values():
        for obj in _dataclasses_in(params):
            for name in ("wind", "velocity", "emit_velocity"):
                value = getattr(obj, name, None)
                if isinstance(value, (tuple, list, np.ndarray)) and len(value):
                    speeds.append(float(np.linalg.norm(np.asarray(value, dtype=float))))
            omega, radius = getattr(obj, "omega_max", None), getattr(obj, "radius_max", None)
            if isinstance(omega, (int, float)) and isinstance(radius, (int, float)):
                speeds.append(abs(float(omega)) * float(radius))
            if isinstance(getattr(obj, "circulation_max", None), (int, float)):  # vortex rings' cores
                speeds += [speed for _, speed, _ in obj.core_speeds("")]
            buoyancy = getattr(obj, "buoyancy", None)
            if isinstance(buoyancy, (int, float)) and buoyancy > 0:
                speeds.append(math.sqrt(float(buoyancy) * height_along(up)))
    u = max(s for s in speeds if math.isfinite(s))
    return u if u > 0 else float(extent.min())  # nothing sets a speed: an extent per second


def _dataclasses_in(obj, depth: int = 0):
    """obj and the dataclass instances nested in its fields (tuples of them too)."""
    if depth > 4 or not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        return
    yield obj
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name, None)
        items = value if isinstance(value, (tuple, list)) else (value,)
        for item in items:
            yield from _dataclasses_in(item, depth + 1)


@dataclass(frozen=True)
class Bounds:
    """dt: the step in use; limits: each bound's largest safe dt (s), by name; beta_fill: beta * S at
    rest for the paper's water (must stay <= 1; None without it)."""

    dt: float
    limits: dict[str, float] = field(default_factory=dict)
    beta_fill: float | None = None

    @property
    def dt_bound(self) -> float:
        return min(self.limits.values(), default=math.inf)

    @property
    def binding(self) -> str:
        """The name of the bound that sets dt_bound."""
        return min(self.limits, key=lambda name: self.limits[name]) if self.limits else ""

    @property
    def margin(self) -> float:
        """dt_bound / dt: above 1 the step is inside every bound."""
        return self.dt_bound / self.dt


def _lattice(reach: float, spacing: float, dimension: int) -> np.ndarray:
    """The points k h != 0 of the rest lattice with |k h| < reach (strictly, as the kernel's test),
    (J, D)."""
    m = int(math.floor(reach / spacing))
    axis = np.arange(-m, m + 1) * spacing
    points = np.stack(np.meshgrid(*([axis] * dimension), indexing="ij"), axis=-1).reshape(-1, dimension)
    r = np.linalg.norm(points, axis=1)
    return points[(r > 0) & (r < reach * (1 - 1e-12))]


def lattice_neighbours(reach: float, spacing: float, dimension: int) -> int:
    """Rule (a)'s neighbours of a particle of the rest lattice: the n of MODEL.md's estimate."""
    return len(_lattice(reach, spacing, dimension))


def pressure_omega_estimate(alpha: float, spacing: float, reach: float, dimension: int) -> float:
    """MODEL.md's estimate omega = sqrt(n 2 alpha / h^3): every neighbour at h (module docstring)."""
    n = max(lattice_neighbours(reach, spacing, dimension), 1)
    return math.sqrt(n * 2.0 * alpha / spacing**3)


FORMS = ("paper", "contact", "density")  # rule (a)'s forms (water.pressure)


def pressure_form(water) -> str:
    """The water's rule (a) form; parameters from before `water.pressure`: contact when a
    pressure_radius is set, else the paper's."""
    return getattr(water, "pressure", None) or ("contact" if water.pressure_radius is not None else "paper")


def pressure_omega(alpha: float, spacing: float, reach: float, dimension: int, form: str = "paper",
                   gamma: float = 4.6, fill: float = 1.0) -> float:
    """omega_max of the lattice's modes under rule (a) of the given `form` (module docstring),
    rad/s, at the fill S = `fill` (1: the rest lattice; the largest S in the water now for a live
    bound). `reach`: rho for the contact form, R for the others; `gamma`: rule (c)'s weight decay,
    which sets the fill S."""
    if form not in FORMS:
        raise ValueError(f"form must be one of {', '.join(FORMS)}, got {form!r}")
    rest = _lattice_stiffness(reach / spacing, dimension, form, gamma)
    excess = max(float(fill) - 1.0, 0.0)
    if form == "density":  # the pairs' weight (P_o + P_j) / 2 = S - 1 adds the paper's stiffness times it
        stiffness = rest + excess * _lattice_stiffness(reach / spacing, dimension, "paper", gamma)
    else:  # S of a lattice squeezed to spacing h / S^(1/D): omega^2 grows as 1 / h^3
        stiffness = rest * (1.0 + excess) ** (3.0 / dimension)
    return math.sqrt(alpha / spacing**3 * stiffness)


@functools.lru_cache(maxsize=256)
def _lattice_stiffness(reach: float, dimension: int, form: str, gamma: float, nq: int = 33) -> float:
    """max over q of the largest eigenvalue of D(q) at alpha = h = 1 (omega^2 scales as alpha / h^3)."""
    points = _lattice(reach, 1.0, dimension)
    r = np.linalg.norm(points, axis=1)
    n = points / r[:, None]
    axis = np.linspace(0.0, math.pi, nq)  # q h over a quarter (an eighth) of the zone: D(q) is even in each axis
    q = np.stack(np.meshgrid(*([axis] * dimension), indexing="ij"), axis=-1).reshape(-1, dimension)
    if form == "density":  # D = (gamma / (2 W_C R)) b a^T, rank one: its eigenvalue is a . b
        w = np.exp(-gamma * r / reach)
        sin = np.sin(q @ points.T)
        a, b = sin @ (w[:, None] * n), sin @ (n / r[:, None] ** 2)
        return float(gamma / (2.0 * w.sum() * reach) * np.max(np.sum(a * b, axis=1)))
    nn = n[:, :, None] * n[:, None, :]
    along = 2.0 / r**3  # |f'(r)|
    across = (1.0 / r**2 - (1.0 / reach**2 if form == "contact" else 0.0)) / r  # f(r) / r
    k = along[:, None, None] * nn - across[:, None, None] * (np.eye(dimension) - nn)
    d = np.einsum("qj,jab->qab", 1.0 - np.cos(q @ points.T), k)
    return float(np.linalg.eigvalsh(d).max())


def pressure_dt_bound(alpha: float, spacing: float, reach: float, dimension: int, form: str = "paper",
                      gamma: float = 4.6, fill: float = 1.0) -> float:
    """2 / omega_max: rule (a)'s explicit bound at the fill S = `fill` (pressure_omega)."""
    omega = pressure_omega(alpha, spacing, reach, dimension, form, gamma, fill)
    return 2.0 / omega if omega > 0 else math.inf


def pair_potential(r: np.ndarray, reach: float, r_min: float, shift: float) -> np.ndarray:
    """phi(r) / alpha: the potential of rule (a)'s softened pair force alpha (1/r_eff^2 - shift),
    r_eff = max(r, r_min), zero from the reach on (1/m):
        (1/r - 1/rho) - shift (rho - r)                                 r_min <= r < rho
        phi(r_min) + (1/r_min^2 - shift) (r_min - r)                    r < r_min
    shift = 1/rho^2 in the contact form, 0 in the paper's."""
    r = np.asarray(r, dtype=float)
    rr = np.maximum(r, r_min)
    phi = (1.0 / rr - 1.0 / reach) - shift * (reach - rr) + (1.0 / r_min**2 - shift) * (rr - r)
    return np.where(r < reach, phi, 0.0)


def specific_energy_bound(scene, obstacles=None) -> float:
    """J/kg: the most kinetic energy a particle of the scene's water can have on average (module
    docstring): the fastest block's |v|^2 / 2 or inflow's head v^2 (v = `inflow_speed`, squeezed
    past the obstacles: its kinetic energy plus the work of its push, at most v^2 / 2), plus
    the fall through the domain's height along gravity, plus (the paper's method) rule (a)'s
    potential per particle of the rest lattice. `obstacles`: the ObstacleSet in use (None: the
    scene's [[obstacle]] tables, built once)."""
    water = scene.water
    if water is None:
        return 0.0
    e = 0.5 * max((float(np.linalg.norm(b.velocity)) for b in water.blocks), default=0.0) ** 2
    if water.emitters:
        if obstacles is None and scene.obstacles:
            obstacles = table_obstacles(scene)
        # an inflow's head: its kinetic energy (squeezed past the obstacles), plus the work of its
        # push against the water in its way, at most its stagnation pressure rho v^2 / 2 (a jet
        # against a still pool, two jets head-on): v^2 per unit mass
        e = max([e] + [inflow_speed(scene.domain, em, obstacles, water.spacing) ** 2 for em in water.emitters])
    g = np.asarray(water.gravity, dtype=float)
    if np.any(g):
        extent = np.subtract(scene.domain.upper, scene.domain.lower)
        # the most potential any two points of the box differ by, max g.(x - y): corner to corner,
        # sum_i |g_i| extent_i (|g| times the height when g lies along an axis; with a tilted g,
        # |g . extent| would let the components cancel)
        e += float(np.abs(g) @ extent)
    if getattr(water, "method", "paper") == "paper" and pressure_form(water) != "density":  # density: none at rest
        e += 0.5 * water.alpha * _lattice_potential(water.pressure_reach, water.spacing, water.dimension,
                                                    water.softening * water.spacing, water.pressure_shift)
    return e


def inflow_speed(domain, emitter, obstacles, spacing: float) -> float:
    """m/s: the fastest an emitter's inflow can be on average across the flow, by continuity.

    An emitter holds its particles at its velocity v whatever pushes back, so it does work on the
    water (a piston), and the water it drives speeds up where the flow narrows: the same flux
    through a smaller cross-section. The inflow's own cross-section A_in (its zone's, within the
    domain) through the narrowest cross-section the obstacles leave open across v's main axis,
    A_open (`open_section`), reaches at most |v| max(1, A_in / A_open). A_open is at least one
    spacing's gap (spacing^(D-1)): obstacles that seem to close the channel leave a loose bound,
    not a false alarm. Two emitters never add up: each is its own zone, and their fluxes leave
    through the open faces."""
    v = np.asarray(emitter.velocity, dtype=float)
    axis = int(np.argmax(np.abs(v)))
    lower, upper = np.asarray(domain.lower, dtype=float), np.asarray(domain.upper, dtype=float)
    width = np.clip(np.minimum(emitter.upper, upper) - np.maximum(emitter.lower, lower), 0.0, None)
    inflow = float(np.prod(np.delete(width, axis)))
    open_area = max(open_section(domain, axis, obstacles, spacing), spacing ** (len(lower) - 1))
    return float(np.linalg.norm(v)) * max(1.0, inflow / open_area)


SECTION_SAMPLES = 1_000_000  # most points open_section samples (its step grows past it)
_SECTIONS: dict = {}  # open_section's results by the obstacles' poses (the guard asks every step)


def open_section(domain, axis: int, obstacles, spacing: float) -> float:
    """m^(D-1): the narrowest cross-section across `axis` that the obstacles leave open.

    Sampled on a grid of step spacing / 2 (coarser past SECTION_SAMPLES points), over the
    positions along the axis that some obstacle's bounding box reaches (elsewhere the whole
    section is open); a sample counts as blocked within half a grid cell's diagonal of an
    obstacle, so no obstacle between samples is missed, and the narrowing is overstated by at most
    that much, never understated. `obstacles`: an ObstacleSet (None or empty: the domain's section)."""
    lower, upper = np.asarray(domain.lower, dtype=float), np.asarray(domain.upper, dtype=float)
    extent = upper - lower
    full = float(np.prod(np.delete(extent, axis)))
    if obstacles is None or not len(obstacles):
        return full
    key = (id(obstacles), tuple((id(ob), ob.pose_version) for ob in obstacles), axis, tuple(lower), tuple(upper), spacing)
    if key not in _SECTIONS:
        if len(_SECTIONS) > 64:
            _SECTIONS.clear()
        _SECTIONS[key] = _sample_open_section(lower, upper, axis, obstacles, spacing)
    return _SECTIONS[key]


def _sample_open_section(lower, upper, axis, obstacles, spacing) -> float:
    d = len(lower)
    boxes = obstacle_boxes(obstacles, d)
    lo = max(min(b[0][axis] for b in boxes), lower[axis])
    hi = min(max(b[1][axis] for b in boxes), upper[axis])
    full = float(np.prod(np.delete(upper - lower, axis)))
    if hi < lo:
        return full  # every obstacle lies outside the domain
    step = 0.5 * spacing
    while np.prod(np.maximum(np.ceil((upper - lower) / step), 1)) > SECTION_SAMPLES:
        step *= 1.5
    axes = []
    for b in range(d):  # cell centres, each axis split evenly
        a, z = (lo, hi) if b == axis else (lower[b], upper[b])
        n = max(int(np.ceil((z - a) / step)), 1)
        axes.append(a + (np.arange(n) + 0.5) * (z - a) / n)
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)
    blocked = obstacles.signed_distance(points) < 0.5 * step * math.sqrt(d)
    blocked = np.moveaxis(blocked.reshape([len(a) for a in axes]), axis, 0).reshape(len(axes[axis]), -1)
    open_fraction = 1.0 - blocked.mean(axis=1).max()  # the narrowest section along the axis
    return full * float(open_fraction)


def obstacle_boxes(obstacles, dimension: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The world bounding boxes (lower (D,), upper (D,)) of an ObstacleSet's obstacles at their
    poses now: each mesh's local box, its 8 corners moved by the pose."""
    boxes = []
    for ob in obstacles:
        corners = np.array(np.meshgrid(*np.asarray(ob.mesh.bounds, dtype=float).T, indexing="ij")).reshape(3, -1)
        world = ob.matrix[:3, :3] @ corners + ob.matrix[:3, 3:4]
        boxes.append((world.min(axis=1)[:dimension], world.max(axis=1)[:dimension]))
    return boxes


_TABLE_OBSTACLES: dict = {}  # a scene's [[obstacle]] tables, built once (their distance grids take seconds)


def table_obstacles(scene):
    """The ObstacleSet a Simulation of `scene` starts with (simulation.build_obstacles), cached by
    the tables."""
    key = (scene.obstacles, scene.dimension, obstacle_spacing(scene))
    if key not in _TABLE_OBSTACLES:
        if len(_TABLE_OBSTACLES) > 8:
            _TABLE_OBSTACLES.clear()
        _TABLE_OBSTACLES[key] = build_obstacles(scene)
    return _TABLE_OBSTACLES[key]


@functools.lru_cache(maxsize=256)
def _lattice_potential(reach: float, spacing: float, dimension: int, r_min: float, shift: float) -> float:
    """sum_j phi(|k_j| h) / alpha over a rest-lattice particle's neighbours (cached: the guard asks
    every step)."""
    r = np.linalg.norm(_lattice(reach, spacing, dimension), axis=1)
    return float(np.sum(pair_potential(r, reach, r_min, shift)))


def cfl_dt_bound(length: float, speed: float, courant: float = CFL) -> float:
    return courant * length / speed if speed > 0 else math.inf


def amplification(integrator: str, theta: float) -> float:
    """|g|: the growth of an orbit's radius per step of theta = omega dt on a rigid rotation
    (module docstring), for integrator "midpoint", "extrapolated" or "euler"."""
    if integrator == "midpoint":
        return abs(1.0 + 1j * theta - 0.5 * theta * theta)
    if integrator == "extrapolated":
        return float(np.max(np.abs(np.roots([1.0, -(1.0 + 1.5j * theta), 0.5j * theta]))))
    if integrator == "euler":
        return abs(1.0 + 1j * theta)
    raise ValueError(f"unknown integrator {integrator!r}")


def turn_drift(integrator: str, theta: float) -> float:
    """Relative growth of an orbit's radius over one turn round an eddy's core at omega dt = theta."""
    if theta <= 0:
        return 0.0
    return amplification(integrator, theta) ** (2.0 * math.pi / theta) - 1.0


def rotation_dt_bound(omega_max: float, tol: float = TURN_DRIFT, integrator: str = "extrapolated") -> float:
    """The largest dt whose drift per turn round a core turning at omega_max is `tol`."""
    if omega_max <= 0:
        return math.inf
    lo, hi = 0.0, 1.0  # theta; turn_drift(hi) > 0.01 for every integrator
    while turn_drift(integrator, hi) < tol:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if turn_drift(integrator, mid) < tol else (lo, mid)
    return lo / omega_max


def scene_bounds(scene, speed: float | None = None, dt: float | None = None, fill: float | None = None) -> Bounds:
    """Every bound that applies to `scene`'s models, at |v|max = `speed` (default: the scene's
    characteristic speed), step `dt` (default: the scene's) and the water's largest fill S =
    `fill` (default: 1, the rest lattice; a live bound passes max(sim.water.fill))."""
    u = characteristic_speed(scene) if speed is None else float(speed)
    water = scene.water
    step = dt if dt is not None else (water.dt if water is not None else scene.dt)
    limits: dict[str, float] = {}
    beta_fill = None
    if water is not None:
        limits["water CFL"] = cfl_dt_bound(water.spacing, u)
        if getattr(water, "method", "paper") == "paper":
            limits["rule (a)"] = pressure_dt_bound(water.alpha, water.spacing, water.pressure_reach, water.dimension,
                                                   pressure_form(water), water.gamma, 1.0 if fill is None else fill)
            beta_fill = water.beta
    for model in ("smoke", "fire"):
        params = scene.models_params.get(model)
        if params is not None:
            integrator = getattr(params, "integrator", "midpoint")  # fire steps by midpoint
            limits[f"{model} CFL"] = cfl_dt_bound(params.eddies.smallest_core(), u)
            limits[f"{model} eddies"] = rotation_dt_bound(params.eddies.fastest_turn(), integrator=integrator)
    return Bounds(dt=step, limits=limits, beta_fill=beta_fill)


# The safe region, as the stability maps measured it (`flowsim stability`, docs/stability): the
# share of each derived bound up to which every run of the full maps was stable, rounded down to
# 0.05. The derived bounds are where linear theory puts the edge, on the rest lattice; in a flow
# pairs come closer and the floor is compressed, so water fails earlier. Rule (a), by form (the
# first blow-up of any row, the last stable run below it, as shares of the lattice bound):
#   paper    0.4   (first blow-up 0.52-0.87, last stable 0.41-0.69: (dt, alpha), (dt, R))
#   contact  0.45  (0.62-1.25 and 0.49-1.0: (dt, alpha))
#   density  0.35  (0.46-1.27 and 0.36-1.0: (dt, alpha), (dt, R); higher for stiffer water), and
#            0.25 without viscosity (beta < 0.1: 0.32 and 0.25; beta >= 0.3 holds to 0.64)
# CFL (C = 0.4 at the scene's characteristic speed) was never what failed: its own C is its margin.
# The eddies' bound is a tolerance solved exactly (first drift past it at 1.1-1.2x), its own region.
RULE_A_SAFE = {"paper": 0.4, "contact": 0.45, "density": 0.35}
RULE_A_SAFE_INVISCID = 0.25  # the density form with beta < INVISCID_BETA
INVISCID_BETA = 0.1


def rule_a_safe_fraction(water) -> float:
    """The share of rule (a)'s bound that is safe for this water (the table above)."""
    form = pressure_form(water)
    if form == "density" and water.beta < INVISCID_BETA:
        return RULE_A_SAFE_INVISCID
    return RULE_A_SAFE[form]


# PBF's step is not bounded by its CFL dt: the neighbour list is built on the predicted positions
# and the constraint projection is unconditionally stable. All 200 PBF runs of the full maps were
# stable up to 13x the CFL dt (docs/stability/summary-full.txt); 4x keeps a factor of 3 from the
# largest tried. Past it the front's accuracy falls, not the step (tools/dam_break.py).
PBF_CFL_SAFE = 4.0


def safe_bounds(scene, speed: float | None = None, dt: float | None = None, fill: float | None = None) -> Bounds:
    """scene_bounds with rule (a)'s limit cut to its measured safe share, and PBF's CFL limit
    raised to its measured safe multiple: the region the viewer should warn outside of (`margin`
    < 1). The other limits are their own safe region."""
    bounds = scene_bounds(scene, speed, dt, fill)
    limits = dict(bounds.limits)
    if "rule (a)" in limits:
        limits["rule (a)"] *= rule_a_safe_fraction(scene.water)
    if scene.water is not None and getattr(scene.water, "method", "paper") == "pbf" and "water CFL" in limits:
        limits["water CFL"] *= PBF_CFL_SAFE
    return Bounds(dt=bounds.dt, limits=limits, beta_fill=bounds.beta_fill)
