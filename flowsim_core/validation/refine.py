"""A scene at another spacing, perception radius, step or method, keeping what it models (MODEL.md §4).

The chart's points and the self-convergence runs change a scene's resolution; these are the rules
that keep the rest of its physics where the scene put it, as `--set` overrides (so a point is a
plain config that any worker can load):

- spacing h -> f h: the lattice and so the count (N ~ f^-D); R, pressure_radius (rule (a)'s reach)
  and the collision skin keep their ratios to h; alpha scales as f, which holds the sound speed
  and so the fraction a column is compressed by its own weight. alpha is in m^3/s^2: with every
  length of the sum in proportion to h, each form's sound speed is sqrt(alpha / h) times a number
  (the contact form's stiffness per neighbour is 2 alpha / h^3, a wave's speed h sqrt(2 n alpha /
  h^3); the density form's, sqrt(alpha pi R / 2 h^2) in 2D, water.py), so a finer spacing
  converges to the same weakly compressible water instead of a softer one. The budget grows
  with the count.
- perception radius R = q h (pressure_radius is kept, as long as it stays within R).
- dt: water.reference_dt is held at the scene's own clock, so that the paper's per-clock beta keeps
  its meaning (MODEL.md §1, "Time step"); the settling damping, a fraction per step, becomes the
  same fraction per second. Smoke and fire have their own reference_dt in the scene already.
- method: water.method, where the scene's parameters know it.
- smoke count: each new particle carries c times the smoke (c < 1: more particles), and the removal
  threshold moves with it, so a particle fades for as long before it is dropped.
"""

from __future__ import annotations

import math

from ..scenes import Scene, load_scene
from ..stability import scene_bounds

WATER_METHODS = ("paper", "pbf")


def water_method(scene: Scene) -> str:
    return getattr(scene.water, "method", "paper")


def water_methods(scene_name: str) -> list[str]:
    """The water methods this build knows, the scene's own first: those a scene loads with
    (`water.method = "pbf"` appears here as soon as the parameter exists)."""
    scene = load_scene(scene_name)
    own = water_method(scene)
    found = [own]
    for method in WATER_METHODS:
        if method != own:
            try:
                load_scene(scene_name, [f"water.method={method}"])
            except Exception:  # noqa: BLE001 - any refusal means: not available in this build
                continue
            found.append(method)
    return found


def _num(x: float) -> str:
    return repr(float(x))


def refined_overrides(scene: Scene, spacing: float = 1.0, radius_over_h: float | None = None, dt: float | None = None,
                      method: str | None = None, integrator: str | None = None, count: float = 1.0) -> list[str]:
    """`--set` overrides that put `scene` at spacing factor f, R = q h, step dt, a water method or a
    smoke integrator, and c times the smoke per particle (module docstring). Only what differs
    from the scene is set: the scene's own point has no overrides."""
    out: list[str] = []
    water = scene.water
    if water is not None:
        h0 = water.spacing
        h = h0 * spacing
        if spacing != 1.0:
            out += [f"water.spacing={_num(h)}", f"water.alpha={_num(water.alpha * spacing)}",
                    f"water.budget={int(math.ceil(water.budget / spacing**scene.dimension))}"]
            if water.pressure_radius is not None:
                out.append(f"water.pressure_radius={_num(water.pressure_radius * spacing)}")
        q = water.radius / h0 if radius_over_h is None else radius_over_h
        if spacing != 1.0 or radius_over_h is not None:
            out.append(f"water.radius={_num(q * h)}")
        if dt is not None and dt != water.dt:
            out += [f"water.dt={_num(dt)}", f"water.reference_dt={_num(water.reference_dt)}"]
            if water.settle_time > 0:
                keep = (1.0 - water.settle_damping) ** (dt / water.dt)
                out.append(f"water.settle_damping={_num(1.0 - keep)}")
        if method is not None and method != water_method(scene):
            out.append(f"water.method={method}")
    elif dt is not None and dt != scene.dt:
        out.append(f"scene.dt={_num(dt)}")
    smoke = scene.models_params.get("smoke")
    if smoke is not None:
        if integrator is not None and integrator != smoke.integrator:
            out.append(f"smoke.integrator={integrator}")
        if count != 1.0:
            out += [f"smoke.particle_density={_num(smoke.particle_density * count)}",
                    f"smoke.remove_below={_num(smoke.remove_below * count)}"]
    return out


def step_bound(scene_name: str, overrides) -> float:
    """The largest safe dt of the scene with these overrides (flowsim_core.stability)."""
    return scene_bounds(load_scene(scene_name, list(overrides))).dt_bound
