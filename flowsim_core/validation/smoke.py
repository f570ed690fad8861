"""Smoke measures of a scene at a step and integrator: its cost, the ledger's balance, its density
images (for the comparison with a fine-dt run) and the integrator's drift on a Rankine orbit.

- orbit drift: `smoke.core_orbit_drift`, a tracer one turn round the core of an eddy turning at
  the scene's fastest omega (omega_max of its free eddies, or a fixed eddy's), at the run's dt and
  integrator, against the exact orbit, a circle: |r - r0| / r0 per turn. Second-order steps drift
  by about (pi/4) (omega dt)^3 (midpoint) and (pi/2) (omega dt)^3 (extrapolated) per turn.
- ledger: the largest |emitted - (present + dissipated + removed + left_domain)| / emitted over
  every clock of the run (the sums are compensated: it should be round-off).
- images: the smoke's density splatted on a grid of `image_px` along the domain's longer side at
  `snapshots` times evenly spread to the end, read between clocks; with the eddies' births
  scheduled independently of dt (runs.BirthSchedule), so that a fine-dt run sees the same eddies.
  Their error against that run is the relative L2 norm of all the images together.
"""

from __future__ import annotations

import numpy as np

from ..density import splat
from ..simulation import Simulation
from ..smoke import core_orbit_drift
from .runs import TimedRun, scheduled_scene

IMAGE_KERNEL_PX = 2.0


def fastest_omega(eddies) -> float:
    """rad/s: the fastest core an eddy field can have (its free eddies' omega_max, its fixed ones')."""
    return max([abs(eddies.omega_max)] + [abs(e.omega) for e in eddies.fixed])


def smoke_image(sim: Simulation, image_px: int) -> np.ndarray:
    d = sim.scene.domain
    w, h = d.upper[0] - d.lower[0], d.upper[1] - d.lower[1]
    shape = (max(int(round(image_px * h / max(w, h))), 1), max(int(round(image_px * w / max(w, h))), 1))
    return splat(sim.smoke.positions, sim.smoke.density, d.lower, d.upper, shape, IMAGE_KERNEL_PX)


def ledger_error(ledger) -> float:
    return abs(ledger.imbalance) / ledger.emitted if ledger.emitted > 0 else 0.0


def smoke_flow(scene_name: str, overrides=(), seed: int = 0, duration: float = 8.0, snapshots: int = 4,
               image_px: int = 64, birth_seed: int = 0) -> dict:
    """Run a smoke scene for `duration` s and measure it (module docstring)."""
    scene, schedules = scheduled_scene(scene_name, overrides, duration, birth_seed)
    sim = Simulation(scene, seed)
    run = TimedRun(sim, schedules)
    params = scene.models_params["smoke"]
    times = [duration * (k + 1) / snapshots for k in range(snapshots)]
    images: list[np.ndarray] = []
    worst = ledger_error(sim.smoke.ledger)
    while len(images) < len(times):
        image = run.step_reading(times[len(images)], lambda: smoke_image(sim, image_px))
        if image is not None:
            images.append(image)
        worst = max(worst, ledger_error(sim.smoke.ledger))
    omega = fastest_omega(params.eddies)
    ledger = sim.smoke.ledger
    return {
        **run.cost(), "dt": sim.dt, "ledger_error": worst, "emitted": ledger.emitted, "present": ledger.present,
        "dissipated": ledger.dissipated, "removed": ledger.removed, "left_domain": ledger.left_domain,
        "omega_max": omega, "orbit_drift": core_orbit_drift(params.integrator, omega=omega, dt=sim.dt),
        "field": np.stack(images).ravel().tolist(), "field_shape": [len(images), *images[0].shape],
    }
