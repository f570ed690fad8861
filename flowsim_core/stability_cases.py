"""The runs behind the stability maps (MODEL.md §4, "Stability of the explicit steps").

Each case is a pure function of plain arguments that returns a dict of plain numbers, so that a
sweep can run it in any worker (`flowsim stability`, app/stability). Every run gets one class:

  stable      none of the below
  blown up    a non-finite value, a step that raised, or kinetic energy past ENERGY_FACTOR times the
              scene's physical bound, N times stability.specific_energy_bound (the fastest
              block's or inflow's energy, plus the fall through the domain's height, plus rule
              (a)'s potential per particle at rest: all the energy a closed box's water can
              free; derivation there)
  lost        particles gone from a closed box: fewer than at the start (`lost`), or some outside
              the box at the end of a step (`outside`)
  penetrated  a particle inside an obstacle at the end of a step, by the exact winding number
              (ObstacleSet.exact_inside), or through a wall-to-wall plate to its far side
  drifted     (smoke) the tracer's orbit grew by more than stability.TURN_DRIFT per turn round an
              eddy's core: an accuracy failure, since a tracer of a bounded field cannot blow up;
              (3D rings) a node left the band of RING_BAND about the ring's radius

Each run also records `guard_step`: the first step at which the viewer's guard
(guard.check_state at the Guard's speed limit) would have rolled back, -1 if none, so that the maps
show whether the guard catches every blow-up.
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np
import trimesh
from scipy.spatial import cKDTree  # the nearest pair, a measure only

from .guard import RUNAWAY_FACTOR, characteristic_speed, check_state
from .jit import serial_if_small
from .obstacles import Obstacle, ObstacleSet
from .scenes import Scene, load_scene, scene_from_tables, water_of
from .simulation import Simulation
from .smoke import core_orbit_drift
from .stability import ENERGY_FACTOR, TURN_DRIFT, specific_energy_bound

STABLE = "stable"
BLOWN_UP = "blown up"
LOST = "lost particles"
PENETRATED = "penetrated"
DRIFTED = "drifted"
CLASSES = (STABLE, DRIFTED, PENETRATED, LOST, BLOWN_UP)  # in order of severity (a legend's order)

MIN_STEPS = 200  # a run at a large dt still takes this many steps, enough for an instability to grow
NEAREST_EVERY = 5  # steps between measures of the nearest pair (a k-d tree query)

# The water maps' box: the dam break's water (h = 2.5 mm, R = 2.5 h, beta, its reference clock; rule
# (a)'s form and alpha as box_scene is told) in a closed 0.15 m x 0.10 m box, a block of 0.05 m x 0.075 m (600 particles)
# released at once from the lattice: it springs, falls, and splashes against the far wall within
# BOX_DURATION, so a run meets the compression, the free fall and the splash of a dam break.
BOX_SCENE = "dam-break-2d"
BOX_UPPER = (0.15, 0.10)
BOX_BLOCK = (0.05, 0.075)
BOX_DURATION = 0.15  # s


def kinetic_energy(velocities: np.ndarray) -> float:
    """sum |v|^2 / 2 (J per kg of particle), inf if it overflows."""
    with np.errstate(over="ignore", invalid="ignore"):
        ke = 0.5 * float(np.einsum("ij,ij->", velocities, velocities))
    return ke if math.isfinite(ke) else math.inf


# --------------------------------------------------------------------------------------------------
# Watching a run


def nearest_pair(positions: np.ndarray) -> float:
    """The smallest distance between two particles (inf for fewer than two)."""
    if len(positions) < 2:
        return math.inf
    d, _ = cKDTree(positions).query(positions, k=2)
    return float(d[:, 1].min())


def watch(sim: Simulation, steps: int, plate: Obstacle | None = None) -> dict:
    """Step `sim` (a water scene in a closed box) `steps` times and classify the run.

    Stops at the first non-finite value (nothing after it means anything); after an energy blow-up
    it runs on to the end, so that `guard_step` says whether the guard would have caught it.
    `plate`: an obstacle of the sim that spans its box from wall to wall, local x its normal: a
    particle on its far side (local x > half its thickness) has gone through.
    """
    start = time.perf_counter()
    with serial_if_small(0):  # the cases are small: one thread each, so N workers use N cores
        out = _watch(sim, steps, plate)
    out["wall_s"] = round(time.perf_counter() - start, 3)  # what the run cost (a sweep's budget)
    return out


def outside_box(domain, x: np.ndarray) -> int:
    """How many of the positions x (N, D) lie outside the domain's box."""
    lower, upper = np.asarray(domain.lower), np.asarray(domain.upper)
    return int(np.count_nonzero(np.any((x < lower) | (x > upper), axis=1)))


def obstacle_faults(obstacles: ObstacleSet, x: np.ndarray, plate: Obstacle | None = None) -> tuple[int, float, int]:
    """(inside, depth, through): the positions x inside an obstacle by the exact winding number, the
    deepest of them (m, by the distance grid: 0 where the grid cannot tell), and those on the far
    side of the wall-to-wall `plate` (local x past half its thickness; see `watch`)."""
    inside = obstacles.exact_inside(x) if len(obstacles) else np.zeros(len(x), bool)
    depth = max(0.0, float(-obstacles.signed_distance(x[inside]).min())) if inside.any() else 0.0
    through = 0
    if plate is not None:
        through = int(np.count_nonzero(plate.to_local(x)[:, 0] > plate_thickness(plate) / 2))
    return int(inside.sum()), depth, through


def _watch(sim: Simulation, steps: int, plate: Obstacle | None) -> dict:
    water = sim.water
    params = water_of(sim.scene)
    n0, h = water.count, params.spacing
    bound = max(n0 * specific_energy_bound(sim.scene), 1e-300)
    speed_limit = RUNAWAY_FACTOR * characteristic_speed(sim.scene)
    interacting = params.alpha > 0  # free particles have no nearest pair worth measuring
    out = dict(particles=n0, steps=steps, steps_run=0, energy_ratio=0.0, max_speed=0.0, nearest=math.inf,
               fill_max=0.0, lost=0, outside=0, inside=0, through=0, penetration=0.0, failed_step=-1, guard_step=-1,
               error="")

    def fail():  # the first step that went wrong, whatever went wrong
        if out["failed_step"] < 0:
            out["failed_step"] = k

    def worst(key, value):
        out[key] = max(out[key], value)
        if value:
            fail()

    blown = False
    for k in range(1, steps + 1):
        try:
            sim.step()
        except Exception as exc:  # noqa: BLE001 - a step that raises has blown up
            out["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
            fail()
            blown = True
            break
        water = sim.water
        out["steps_run"] = k
        if out["guard_step"] < 0 and check_state(sim, speed_limit) is not None:
            out["guard_step"] = k
        x, v = water.positions, water.velocities
        if not (np.isfinite(x).all() and np.isfinite(v).all()):
            fail()
            blown = True
            break
        ke = kinetic_energy(v)
        out["max_speed"] = max(out["max_speed"], float(np.sqrt(np.max(np.einsum("ij,ij->i", v, v), initial=0.0))))
        out["fill_max"] = max(out["fill_max"], float(np.max(water.fill, initial=0.0)))
        out["energy_ratio"] = max(out["energy_ratio"], ke / bound)
        if ke > ENERGY_FACTOR * bound:
            fail()
            blown = True
            if out["guard_step"] >= 0:
                break  # blown up and caught: the rest of the run adds nothing
            continue  # run on: does the guard ever see it?
        if interacting and k % NEAREST_EVERY == 0:
            out["nearest"] = min(out["nearest"], nearest_pair(x) / h)
        worst("lost", n0 - water.count)
        worst("outside", outside_box(sim.scene.domain, x))
        inside, depth, through = obstacle_faults(sim.obstacles, x, plate)
        worst("inside", inside)
        worst("through", through)
        out["penetration"] = max(out["penetration"], depth / h)
    out["class"] = (BLOWN_UP if blown else LOST if (out["lost"] or out["outside"])
                    else PENETRATED if (out["inside"] or out["through"]) else STABLE)
    if not math.isfinite(out["nearest"]):
        out["nearest"] = -1.0  # JSON has no inf: never measured
    return out


# --------------------------------------------------------------------------------------------------
# Water in a closed box: the (dt, alpha), (dt, beta), (dt, R) and (dt, iterations) maps


def form_preset(pressure: str, spacing: float, gravity: float) -> dict:
    """Rule (a)'s `pressure` form for the box, each at the calibration of docs/accuracy.md's Validation:
    alpha = 30 g h^2 for the paper's and the contact form (the contact form's reach rho = 1.28 h),
    0.12 m^3/s^2 for the density form (the dam break's, at h = 2.5 mm)."""
    presets: dict[str, dict] = {
        "paper": {"alpha": 30 * gravity * spacing**2},
        "contact": {"alpha": 30 * gravity * spacing**2, "pressure_radius": 1.28 * spacing},
        "density": {"alpha": 0.12, "pressure": "density"},
    }
    if pressure not in presets:
        raise ValueError(f"pressure must be one of {', '.join(presets)}, got {pressure!r}")
    return presets[pressure]


def box_scene(dt: float, alpha_scale: float = 1.0, beta: float | None = None, radius: float | None = None,
              pressure: str | None = None, method: str | None = None, iterations: float | None = None) -> Scene:
    """The water maps' box (BOX_*) with the step dt (s); rule (a)'s form `pressure` ("paper",
    "contact", "density": form_preset; None: the dam break's own form and alpha), its alpha times
    `alpha_scale`; beta; the perception radius R = `radius` spacings (the reach too, but in the
    contact form); the water `method` ("paper", "pbf") and PBF's constraint `iterations`."""
    raw = copy.deepcopy(load_scene(BOX_SCENE).raw)
    water = raw["water"]
    raw["domain"] = {"lower": [0.0, 0.0], "upper": list(BOX_UPPER)}
    water["block"] = [{"lower": [0.0, 0.0], "upper": list(BOX_BLOCK)}]
    for key in ("settle_time", "settle_upper"):  # released from the lattice at once
        water.pop(key, None)
    water["reference_dt"] = water.get("reference_dt", water["dt"])  # beta stays per the scene's clock
    water["dt"] = float(dt)
    if pressure is not None:
        for key in ("pressure", "pressure_radius"):  # a form without `pressure` reads as before it existed
            water.pop(key, None)
        water.update(form_preset(pressure, water["spacing"], float(np.linalg.norm(water["gravity"]))))
    water["alpha"] = water["alpha"] * float(alpha_scale)
    if beta is not None:
        water["beta"] = float(beta)
    if radius is not None:
        water["radius"] = float(radius) * water["spacing"]
    if method is not None:
        water["method"] = method
    if iterations is not None:
        water["pbf_iterations"] = int(iterations)
    return scene_from_tables(raw)


def available(**kw) -> bool:
    """Whether box_scene(**kw) loads (a form or method another change is adding may not be there)."""
    try:
        box_scene(1e-4, **kw)
    except Exception:  # noqa: BLE001 - any refusal: not there yet
        return False
    return True


def water_box(dt: float, alpha_scale: float = 1.0, beta: float | None = None, radius: float | None = None,
              pressure: str | None = None, method: str | None = None, iterations: float | None = None,
              duration: float = BOX_DURATION) -> dict:
    """One run of the box (box_scene's arguments) for `duration` seconds, at least MIN_STEPS steps."""
    scene = box_scene(dt, alpha_scale, beta, radius, pressure, method, iterations)
    steps = max(int(math.ceil(duration / dt - 1e-9)), MIN_STEPS)
    return watch(Simulation(scene), steps)


# --------------------------------------------------------------------------------------------------
# Obstacles: particles at speed v against a thin plate


def plate_thickness(plate: Obstacle) -> float:
    """World thickness of a plate made by `plate_obstacle` (its local x extent)."""
    lo, hi = plate.mesh.bounds
    return float(hi[0] - lo[0]) * plate.scale


def plate_obstacle(thickness: float, spacing: float, centre=(0.06, 0.025), angle_deg: float = 20.0,
                   length: float = 0.3) -> Obstacle:
    """A 2D plate `thickness` m thick and `length` long (wall to wall in the impact box), a box
    mesh made with trimesh in memory, its normal (local x) turned `angle_deg` from the x axis, so
    that it lies across the obstacle grid's axes."""
    mesh = trimesh.creation.box(extents=[thickness, length, 1.0])
    return Obstacle.from_mesh(mesh, 2, spacing, translate=centre, rotate_deg=(0.0, 0.0, angle_deg), name="<plate>")


# The impact box: 0.1 m x 0.05 m, closed; the plate crosses it at x = 0.06. A block of particles
# at the dam break's spacing (216 of them, free: no rule (a), (c) nor gravity, so that only the
# collision is tested) starts left of it at `speed` in random directions within 45 degrees of +x
# (the block's velocity, +x at that speed, is what the guard reads as the scene's speed), and
# bounces between the left wall and the plate.
PLATE_BOX = (0.1, 0.05)
PLATE_BLOCK = ((0.004, 0.002), (0.036, 0.048))
PLATE_TRAVEL = 0.5  # m each particle travels in a run (at most PLATE_MAX_STEPS): 5 round trips to the plate
PLATE_MAX_STEPS = 2000


def plate_impact(speed: float, thickness: float, seed: int = 0) -> dict:
    """Particles at `speed` (m/s) against a plate `thickness` spacings thick, at the dam break's
    spacing h and dt (so speed * dt / h spacings a step) for PLATE_TRAVEL m, at least MIN_STEPS."""
    base = water_of(load_scene(BOX_SCENE))
    h, dt = base.spacing, base.dt
    lower, upper = PLATE_BLOCK
    raw = {
        "scene": {"name": "plate-impact", "dimension": 2, "models": ["water"]},
        "domain": {"lower": [0.0, 0.0], "upper": list(PLATE_BOX)},
        "water": {"spacing": h, "radius": base.radius, "alpha": 0.0, "beta": 0.0, "dt": dt,
                  "block": [{"lower": list(lower), "upper": list(upper), "velocity": [float(speed), 0.0]}]},
    }
    sim = Simulation(scene_from_tables(raw))
    plate = plate_obstacle(thickness * h, h)
    sim.obstacles.add(plate)
    angle = np.random.default_rng(seed).uniform(-math.pi / 4, math.pi / 4, sim.water.count)
    sim.water.velocities[:] = speed * np.column_stack([np.cos(angle), np.sin(angle)])
    steps = min(max(int(math.ceil(PLATE_TRAVEL / (speed * dt))), MIN_STEPS), PLATE_MAX_STEPS)
    out = watch(sim, steps, plate=plate)
    out["step_spacings"] = speed * dt / h
    return out


# --------------------------------------------------------------------------------------------------
# Smoke: a tracer round an eddy's core


def smoke_orbit(integrator: str, omega: float, dt: float) -> dict:
    """One turn of a tracer at half the core radius of a fixed Rankine eddy (smoke.core_orbit_drift)."""
    with serial_if_small(0):
        drift = core_orbit_drift(integrator, omega, dt)
    finite = math.isfinite(drift)
    cls = BLOWN_UP if not finite else DRIFTED if drift > TURN_DRIFT else STABLE
    return {"class": cls, "drift": drift if finite else -1.0, "omega_dt": omega * dt}


# --------------------------------------------------------------------------------------------------
# 3D: a vortex ring's nodes, and a smoke tracer round a ring's core

# vortex-ring's ring: R = 10 cm, R / delta = 10, Gamma = 0.05 m^2/s (it travels at 0.1346 m/s)
RING_RADIUS = 0.1
RING_CIRCULATION = 0.05
RING_CORE = 0.1  # delta / R
RING_DURATION = 1.0  # s: the ring travels 1.35 radii
RING_MIN_STEPS = 20
RING_BAND = 0.10  # stable: every node stays within 10 % of the starting radius from the ring's centre
RING_BLOWN = 1.0  # blown up: a node at twice the radius (or at none: non-finite)
RING_NOISE = 0.01  # delta: each node is displaced by this much (normal, seeded), so that unstable modes can grow
RING_BOX = 1.0  # m: the closed box's half-width (the ring meets no wall in RING_DURATION)


def _ring_domain(half: float):
    from .domain import Domain

    return Domain((-half, -half, -half), (half, half, half))


def ring_stability(spacing: float, dt: float, seed: int = 0, duration: float = RING_DURATION,
                   radius: float = RING_RADIUS, circulation: float = RING_CIRCULATION, core: float = RING_CORE,
                   integrator: str = "midpoint") -> dict:
    """One free ring (vortex-ring's by default) whose nodes lie `spacing` core radii apart (the chord
    of M = round(2 pi R / (spacing delta)) nodes), stepped by rings.step_rings (its nodes by
    `integrator`, eddies.integrator) at dt for `duration` s with resampling OFF (split_above 1000
    delta, merge_below 0: the raw polygon, not the code's remedy) and no decay. Class: stable while
    every node stays within RING_BAND of the starting radius from the ring's centre; drifted past
    it; blown up past RING_BLOWN, on a non-finite node or a step that raised. Also the ring's speed
    against the thin-ring formula over the run."""
    from .ring_params import MIN_NODES, GivenRing, RingParams
    from .rings import init_rings, ring_axes, ring_centres, step_rings, thin_ring_speed

    delta = core * radius
    m = max(MIN_NODES, int(round(2.0 * math.pi * radius / (spacing * delta))))
    ring = GivenRing((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), radius, circulation, core, m, free=True)
    params = RingParams(growth_time=0.0, decay=1.0, remove_below=0.0, split_above=1000.0, merge_below=0.0,
                        max_rings=1, max_nodes=max(m, MIN_NODES), fixed=(ring,), integrator=integrator).checked()
    domain = _ring_domain(RING_BOX)
    rng = np.random.default_rng(seed)
    state = init_rings(params, domain, rng)
    state.nodes += rng.normal(0.0, RING_NOISE * delta, state.nodes.shape)
    c0, axis = ring_centres(state)[0].copy(), ring_axes(state)[0].copy()
    steps = max(int(math.ceil(duration / dt - 1e-9)), RING_MIN_STEPS)
    start = time.perf_counter()
    blown, error, steps_run, deviation, speed_error = False, "", 0, 0.0, -1.0
    with serial_if_small(0):
        for k in range(1, steps + 1):
            try:
                step_rings(state, params, dt, rng, domain)
            except Exception as exc:  # noqa: BLE001 - a step that raises has blown up
                error = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
                blown = True
                break
            steps_run = k
            if not np.isfinite(state.nodes).all():
                blown = True
                break
            far = np.linalg.norm(state.nodes - ring_centres(state)[0], axis=1) / radius - 1.0
            deviation = max(deviation, float(np.max(np.abs(far))))
            if deviation > RING_BLOWN:
                blown = True
                break
    if not blown and state.count == 1:
        speed = float(np.dot(ring_centres(state)[0] - c0, axis)) / (steps_run * dt)
        speed_error = abs(speed / thin_ring_speed(circulation, radius, delta) - 1.0)
    return {"class": BLOWN_UP if blown else DRIFTED if deviation > RING_BAND else STABLE, "nodes": m,
            "spacing_over_delta": 2.0 * radius * math.sin(math.pi / m) / delta, "steps": steps, "steps_run": steps_run,
            "deviation": deviation, "speed_error": speed_error, "error": error,
            "wall_s": round(time.perf_counter() - start, 3)}


def shortest_wave_dt(spacing: float, circulation: float = RING_CIRCULATION, delta: float = RING_RADIUS * RING_CORE) -> float:
    """An estimate of the largest dt the polygon's shortest wave allows (the ring map's bound, to be
    measured against, not derived): the core turns at omega_0 = |Gamma| / (4 pi delta^2), and a
    polygon whose nodes lie s apart carries waves that turn faster as s shrinks below the core,
    taken as omega = omega_0 delta / s; dt = 1 / omega = 4 pi delta s / |Gamma| (s in m)."""
    return 4.0 * math.pi * delta * (spacing * delta) / abs(circulation)


def ring_core_omega(circulation: float = RING_CIRCULATION, delta: float = RING_RADIUS * RING_CORE,
                    r_over_delta: float = 0.5) -> float:
    """rad/s: a tracer's angular speed at r from a straight Rosenhead-Moore filament,
    u = Gamma r / (2 pi (r^2 + delta^2)), so omega = Gamma / (2 pi (r^2 + delta^2)): the ring's
    core seen from close by (its curvature and own motion are small beside it)."""
    r = r_over_delta * delta
    return abs(circulation) / (2.0 * math.pi * (r * r + delta * delta))


def ring_core_orbit(integrator: str, dt: float, circulation: float = RING_CIRCULATION, radius: float = RING_RADIUS,
                    core: float = RING_CORE, r_over_delta: float = 0.5, nodes: int = 64) -> dict:
    """A smoke tracer round the core of a fixed ring (smoke.step_smoke through the rings' field, no
    repulsion, no dissipation): it starts r = r_over_delta delta outside the core in the mirror plane
    through a node and the axis (it stays in that plane by symmetry) and goes once round the core.
    The ring is fixed and its field steady and axisymmetric but for the polygon, so the exact path
    is a closed loop (a streamline): the drift is |r_turn - r0| / r0, r_turn its distance from the
    core where it crosses its starting ray again (interpolated in angle). Class: stable up to
    stability.TURN_DRIFT, drifted past it or when it never comes round (in 3 estimated turns),
    blown up when non-finite."""
    from .domain import Domain
    from .smoke import SmokeParams, add_smoke, init_smoke, step_smoke

    delta = core * radius
    raw = {"dissipation": 0.0, "repulsion": 0.0, "integrator": integrator, "max_particles": 10,
           "eddies": {"growth_time": 0.0, "decay": 1.0, "fixed": [
               {"centre": [0.0, 0.0, 0.0], "normal": [0.0, 1.0, 0.0], "radius": radius,
                "circulation": circulation, "core": core, "nodes": nodes}]}}
    params = SmokeParams.from_table(raw, dimension=3)
    half = 3.0 * radius
    domain = Domain((-half, -half, -half), (half, half, half))
    rng = np.random.default_rng(0)
    state = init_smoke(params, domain, rng)
    r0 = r_over_delta * delta
    add_smoke(state, params, np.array([[radius + r0, 0.0, 0.0]]), np.ones(1))  # node 0 lies at (R, 0, 0)
    omega = ring_core_omega(circulation, delta, r_over_delta)
    max_steps = max(int(math.ceil(3.0 * 2.0 * math.pi / (omega * dt))), 10)

    def polar(p):  # (distance from the core, angle round it) in the meridional plane
        rho, y = math.hypot(p[0], p[2]) - radius, p[1]
        return math.hypot(rho, y), math.atan2(y, rho)

    d_prev, a_prev = polar(state.positions[0])
    turned, steps, r_turn, finite = 0.0, 0, math.nan, True
    with serial_if_small(0):
        while steps < max_steps:
            step_smoke(state, params, dt, rng, domain)
            steps += 1
            if state.count != 1 or not np.isfinite(state.positions).all():  # a closed box: only NaN loses it
                finite = False
                break
            d, a = polar(state.positions[0])
            step = (a - a_prev + math.pi) % (2.0 * math.pi) - math.pi
            if abs(turned + step) >= 2.0 * math.pi:
                w = (2.0 * math.pi - abs(turned)) / max(abs(step), 1e-300)
                r_turn = (1.0 - w) * d_prev + w * d
                break
            turned += step
            d_prev, a_prev = d, a
    drift = abs(r_turn - r0) / r0 if math.isfinite(r_turn) else math.inf
    cls = BLOWN_UP if not finite else DRIFTED if not drift <= TURN_DRIFT else STABLE
    return {"class": cls, "drift": drift if math.isfinite(drift) else -1.0, "omega": omega, "omega_dt": omega * dt,
            "turn_steps": steps}
