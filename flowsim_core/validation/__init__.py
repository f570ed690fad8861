"""Accuracy measured against things outside the model (MODEL.md §4, "Measures"), as pure functions
of a scene name, `--set` overrides, a seed and a duration that return plain numbers (so that any
worker of a sweep can run them; `flowsim chart` does).

- dam_break: the surge front against Martin & Moyce (1952)
- water: a scene's flow (cost, front, count, the self-convergence observable); the hydrostatic column
- smoke: the ledger, the density images, the drift on a Rankine orbit
- rings: 3D smoke: a vortex ring's speed against the thin-ring formula, its field's divergence, a
  3D scene's ledger and density grids
- fire: the flame's height and colour fractions
- fit: the relative L2 distance of two runs' fields; the order of convergence
- refine: a scene at another spacing, R, dt or method, keeping the rest of its physics
- runs: the timed, guarded stepping loop (cost) and eddy births independent of dt
"""

from .dam_break import T_MAX, dam_break_errors, dam_break_front, front_summary
from .fire import flame
from .fit import fit_order, relative_l2
from .refine import WATER_METHODS, refined_overrides, step_bound, water_method, water_methods
from .rings import ring_speed, scene_ring, smoke_flow_3d
from .runs import WARMUP_STEPS, BirthSchedule, Blowup, TimedRun, scheduled_scene
from .smoke import smoke_flow
from .water import hydrostatic_column, lattice_column_height, water_flow

__all__ = [
    "T_MAX",
    "WARMUP_STEPS",
    "WATER_METHODS",
    "BirthSchedule",
    "Blowup",
    "TimedRun",
    "dam_break_errors",
    "dam_break_front",
    "fit_order",
    "flame",
    "front_summary",
    "hydrostatic_column",
    "lattice_column_height",
    "refined_overrides",
    "relative_l2",
    "ring_speed",
    "scheduled_scene",
    "scene_ring",
    "smoke_flow",
    "smoke_flow_3d",
    "step_bound",
    "water_flow",
    "water_method",
    "water_methods",
]
