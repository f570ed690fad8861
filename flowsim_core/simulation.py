"""A running scene: the models it names, their state, and one `step()` that advances them all.

Only what the scene uses is built and stepped (a smoke scene builds no water, and so on). The
viewer and the command line drive this class; it holds no threads and does no I/O beyond loading
the scene's meshes.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np

from .obstacles import Obstacle, ObstacleSet
from .params import ParamError
from .scenes import Scene
from .water import WaterState, init_water, settle_water, step_water


class Simulation:
    def __init__(self, scene: Scene, seed: int | None = None):
        self.scene = scene
        self.seed = scene.seed if seed is None else seed
        self.obstacles = build_obstacles(scene)
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.step_count = 0
        self.time = 0.0
        self.water: WaterState | None = None
        if self.scene.water is not None:
            self.water = init_water(self.scene.water, self.obstacles)
            settle_water(self.water, self.scene.water, self.scene.domain, self.obstacles)

    @property
    def dt(self) -> float:
        if self.scene.water is not None:
            return self.scene.water.dt
        raise ParamError("the scene has no model with a time step")

    def step(self) -> None:
        if self.water is not None:
            step_water(self.water, self.scene.water, self.scene.domain, self.obstacles)
        self.step_count += 1
        self.time += self.dt

    def set_param(self, key: str, value) -> None:
        """Change one scene parameter live (`water.alpha`, `water.gravity`, ...), keeping the state.

        The value is checked by the same rules as the scene file; on a ParamError nothing changes.
        Parameters that shape the initial state (blocks) take effect at the next reset.
        """
        text = value if isinstance(value, str) else _toml_literal(value)
        self.scene = self.scene.with_overrides([f"{key}={text}"])

    def snapshot(self) -> dict:
        """Everything `restore` needs to go back to this moment (the guard's last good state)."""
        return {
            "water": None if self.water is None else self.water.copy(),
            "rng": self.rng.bit_generator.state,
            "step_count": self.step_count,
            "time": self.time,
        }

    def restore(self, snap: dict) -> None:
        self.water = None if snap["water"] is None else snap["water"].copy()
        self.rng.bit_generator.state = snap["rng"]
        self.step_count = snap["step_count"]
        self.time = snap["time"]

    def resolved_params(self) -> dict:
        """The scene's checked parameters, as plain JSON-able data (written into output files)."""
        out = {
            "scene": self.scene.name,
            "dimension": self.scene.dimension,
            "models": list(self.scene.models),
            "seed": self.seed,
            "domain": asdict(self.scene.domain),
        }
        if self.scene.water is not None:
            water = asdict(self.scene.water)
            water["lattice_weight"] = self.scene.water.lattice_weight
            out["water"] = water
            out["gravity"] = list(self.scene.water.gravity)
            out["spacing"] = self.scene.water.spacing
        return json.loads(json.dumps(out))

    def obstacle_records(self) -> list[dict]:
        """Each obstacle's mesh (relative to assets/) and its 4x4 world transform."""
        return [{"mesh": ob.mesh_path, "matrix": np.asarray(ob.matrix).tolist()} for ob in self.obstacles]


def _toml_literal(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_literal(v) for v in value) + "]"
    if isinstance(value, (int, float, np.floating, np.integer)):
        return repr(float(value)) if isinstance(value, (float, np.floating)) else str(int(value))
    return json.dumps(str(value))


def build_obstacles(scene: Scene) -> ObstacleSet:
    spacing = scene.water.spacing if scene.water is not None else _smallest_length(scene)
    obstacles = []
    for spec in scene.obstacles:
        rotate = spec.rotate if scene.dimension == 3 else (0.0, 0.0, spec.rotate[2])
        obstacle = Obstacle.from_file(
            spec.path(), scene.dimension, spacing, translate=spec.translate, rotate_deg=rotate, scale=spec.scale
        )
        obstacle.mesh_path = spec.mesh  # as the scene names it: relative to assets/
        obstacles.append(obstacle)
    return ObstacleSet(obstacles, dimension=scene.dimension)


def _smallest_length(scene: Scene) -> float:
    """The length that sets an obstacle grid's resolution in a scene without water."""
    for params in scene.models_params.values():
        length = getattr(params, "resolution_length", None)
        if length:
            return float(length)
    extent = min(hi - lo for lo, hi in zip(scene.domain.lower, scene.domain.upper))
    return extent / 200.0
