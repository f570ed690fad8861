"""3D smoke's measures: a vortex ring's speed against the thin-ring formula, the divergence of the
field it makes, and a 3D smoke scene's ledger and density grid (for the comparison with a fine-dt run).

- ring speed: one free ring of the scene (vortex-ring's: R, Gamma) at R / delta, M nodes and dt,
  stepped by rings.step_rings alone (no smoke) with resampling off (split_above 1000 delta,
  merge_below 0: the node count is the one charted) for `duration` s; its centre's travel along
  its axis over the time, against U = Gamma / (4 pi R) (ln(8 R / delta) - 1), the Rosenhead-Moore
  thin-ring speed (no free parameter; the formula itself is within 0.17 % of the quadrature at
  R / delta = 10, 0.04 % at 20). Error |U / U_formula - 1|.
- field divergence: the same run's ring at its end, its field (tapered, as build_field makes it)
  differentiated by complex steps of the dense reference (ring_field.ring_velocity_reference: every
  operation analytic, so d u_i / d x_j = Im u_i(x + i h e_j) / h to round-off, no cancellation) at
  points spread through its reach (the exact inner ball, the taper's shell, the core). The field
  is the curl of a tapered vector potential, so its divergence is 0: the error is the largest
  |div u| / |grad u| (Frobenius), round-off's size (1e-16 .. 1e-13) where the code is right.
  Beside it, `kernel_error`: the binned kernel the smoke reads (RingField.velocity) against the
  dense sum at the same points, max |u - u_dense| / max |u_dense|.
- smoke_flow_3d: a 3D smoke scene's ledger (the largest |emitted - (present + dissipated +
  removed + left_domain)| / emitted over every clock) and its density grid (Simulation.density_grid's
  cloud-in-cell grid, `grid_px` cells along the longest side) at `snapshots` times, read between
  clocks, with the rings' births drawn independently of dt (runs.BirthSchedule), as the 2D smoke's
  images are (validation.smoke).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..density import grid_3d
from ..domain import Domain
from ..jit import serial_if_small
from ..ring_field import ring_velocity_reference, thin_ring_speed
from ..ring_params import MIN_NODES, GivenRing, RingParams
from ..rings import build_field, init_rings, ring_axes, ring_centres, ring_sizes, step_rings
from ..scenes import load_scene
from ..simulation import Simulation
from .runs import TimedRun, scheduled_scene
from .smoke import ledger_error

DIVERGENCE_POINTS = 96  # where the field's divergence is sampled
COMPLEX_STEP = 1e-30  # m: far below round-off of any coordinate, as a complex step may be


def scene_ring(scene_name: str) -> GivenRing:
    """The scene's first free given ring ([[smoke.eddies.fixed]] with free = true)."""
    scene = load_scene(scene_name)
    rings = [r for r in scene.models_params["smoke"].eddies.fixed if r.free]
    if not rings:
        raise ValueError(f"{scene_name}: no free ring in [[smoke.eddies.fixed]]")
    return rings[0]


def ring_speed(scene_name: str = "vortex-ring", r_over_delta: float | None = None, nodes: int | None = None,
               dt: float | None = None, duration: float = 1.0, seed: int = 0) -> dict:
    """The scene's free ring at R / delta, M nodes and dt (the scene's where None) for `duration`
    s: its speed against the thin-ring formula and its field's divergence (module docstring)."""
    given = scene_ring(scene_name)
    scene = load_scene(scene_name)
    dt = float(dt) if dt is not None else scene.time_step
    core = given.core if r_over_delta is None else 1.0 / float(r_over_delta)
    m = int(nodes if nodes is not None else given.nodes)
    ring = GivenRing((0.0, 0.0, 0.0), given.normal, given.radius, given.circulation, core, m, free=True)
    params = RingParams(growth_time=0.0, decay=1.0, remove_below=0.0, split_above=1000.0, merge_below=0.0,
                        max_rings=1, max_nodes=max(m, MIN_NODES), cutoff=scene.models_params["smoke"].eddies.cutoff,
                        fixed=(ring,)).checked()
    half = 2.0 * given.radius + 2.0 * abs(thin_ring_speed(given.circulation, given.radius, core * given.radius)) * duration
    domain = Domain((-half,) * 3, (half,) * 3)  # closed, and never reached
    rng = np.random.default_rng(seed)
    state = init_rings(params, domain, rng)
    c0, axis = ring_centres(state)[0].copy(), ring_axes(state)[0].copy()
    steps = max(int(round(duration / dt)), 1)
    cpu = wall = 0.0
    with serial_if_small(0):
        for k in range(steps):
            t0, c_0 = time.perf_counter(), time.thread_time()
            step_rings(state, params, dt, rng, domain)
            if k:  # the first step loads the kernels
                wall += time.perf_counter() - t0
                cpu += time.thread_time() - c_0
    elapsed = steps * dt
    measured = float(np.dot(ring_centres(state)[0] - c0, axis)) / elapsed
    delta = core * given.radius
    formula = thin_ring_speed(given.circulation, given.radius, delta)
    timed = max(steps - 1, 1) * dt
    return {"cost": cpu / timed, "wall_cost": wall / timed, "particles": 0.0, "timed_steps": steps - 1, "dt": dt,
            "nodes": m, "R_over_delta": given.radius / delta, "spacing_over_delta": 2 * math.sin(math.pi / m) / core,
            "speed": measured, "speed_formula": formula, "speed_error": abs(measured / formula - 1.0),
            **field_divergence(state, params, seed)}


def field_divergence(state, params: RingParams, seed: int = 0, points: int = DIVERGENCE_POINTS) -> dict:
    """{divergence_error, divergence_max, gradient_max}: the largest |div u| / |grad u| of the
    rings' field (module docstring) at `points` points: a third in the ball within reach / 2 (the
    field exact), a third in the taper's shell, a third within 2 delta of the nodes (the core)."""
    reach = params.cutoff * ring_sizes(state)
    centre = ring_centres(state)
    rng = np.random.default_rng([seed, 7])
    n = points // 3

    def ball(lo, hi, count):  # uniform in the shell lo < |x - c| < hi about ring 0's centre
        d = rng.normal(size=(count, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        r = np.cbrt(rng.uniform(lo**3, hi**3, count))
        return centre[0] + r[:, None] * d

    near = state.nodes[rng.integers(0, state.node_count, points - 2 * n)]
    near = near + rng.normal(0.0, 2.0 * float(state.delta[0]) / math.sqrt(3.0), near.shape)
    x = np.concatenate([ball(0.0, 0.5 * reach[0], n), ball(0.5 * reach[0], reach[0], n), near])
    gamma = state.gamma * state.strength
    jac = np.empty((len(x), 3, 3))
    for j in range(3):
        z = x.astype(np.complex128)
        z[:, j] += 1j * COMPLEX_STEP
        u = ring_velocity_reference(z, state.nodes, state.ring_start, gamma, state.delta, reach,
                                    np.array(params.wind, dtype=np.float64))
        jac[:, :, j] = u.imag / COMPLEX_STEP
    div = np.abs(np.trace(jac, axis1=1, axis2=2))
    grad = np.linalg.norm(jac, axis=(1, 2))
    ratio = div / np.maximum(grad, 1e-300)
    # the kernel the smoke reads (RingField.velocity) at the same points, against the dense sum
    dense = ring_velocity_reference(x, state.nodes, state.ring_start, gamma, state.delta, reach,
                                    np.array(params.wind, dtype=np.float64))
    kernel = build_field(state, params).velocity(x)
    return {"divergence_error": float(ratio.max()), "divergence_max": float(div.max()),
            "gradient_max": float(grad.max()),
            "kernel_error": float(np.abs(kernel - dense).max() / max(float(np.abs(dense).max()), 1e-300))}


def density_grid_at(sim: Simulation, grid_px: int) -> np.ndarray:
    """Simulation.density_grid's grid (density.grid_3d) at `grid_px` cells along the longest side."""
    d = sim.scene.domain
    return grid_3d(sim.smoke.positions, sim.smoke.density, d.lower, d.upper, grid_px)


def smoke_flow_3d(scene_name: str, overrides=(), seed: int = 0, duration: float = 4.0, snapshots: int = 2,
                  grid_px: int = 24, birth_seed: int = 0) -> dict:
    """Run a 3D smoke scene for `duration` s: its ledger and density grids (module docstring)."""
    scene, schedules = scheduled_scene(scene_name, overrides, duration, birth_seed)
    sim = Simulation(scene, seed)
    run = TimedRun(sim, schedules)
    times = [duration * (k + 1) / snapshots for k in range(snapshots)]
    grids: list[np.ndarray] = []
    worst = ledger_error(sim.smoke.ledger)
    while len(grids) < len(times):
        grid = run.step_reading(times[len(grids)], lambda: density_grid_at(sim, grid_px))
        if grid is not None:
            grids.append(grid)
        worst = max(worst, ledger_error(sim.smoke.ledger))
    ledger = sim.smoke.ledger
    return {
        **run.cost(), "dt": sim.dt, "ledger_error": worst, "emitted": ledger.emitted, "present": ledger.present,
        "dissipated": ledger.dissipated, "removed": ledger.removed, "left_domain": ledger.left_domain,
        "rings": sim.smoke.eddies.count,
        "field": np.stack(grids).ravel().tolist(), "field_shape": [len(grids), *grids[0].shape],
    }
