"""A running scene: the models it names, their state, and one `step()` that advances them all.

Only what the scene uses is built and stepped (a smoke scene builds no water, and so on). The
viewer and the command line drive this class; it holds no threads and does no I/O beyond loading
the scene's meshes and reading and writing the cache of settled water (settle_cache).
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from .density import colormap, grid_3d, render
from .fire import fire_colours
from .models import MODELS, STEP_ORDER
from .obstacles import Obstacle, ObstacleSet
from .params import ParamError, brief
from .ring_params import RingState
from .scenes import Scene
from .water_params import WATER_SPECS

DT_SPEC = WATER_SPECS["dt"]  # water.dt's bounds, the same as scene.dt's (scenes.SCENE_SPECS)
DT_RANGE = (DT_SPEC.lo, DT_SPEC.hi)  # s: the shortest and longest time step set_dt takes


class Simulation:
    """A scene's models, each state an attribute named as the model (`sim.water`, `sim.smoke`,
    `sim.fire`: None where the scene does not run it), made, stepped, saved and restored as the
    registry (flowsim_core.models) says."""

    if TYPE_CHECKING:  # those states are set by name from the registry (reset): a type checker reads them as Any
        def __getattr__(self, name: str) -> Any: ...

    def __init__(self, scene: Scene, seed: int | None = None, *, progress=None):
        """`progress(fraction done)`: called while the water settles (water.settle_water), when it
        is not read from the cache of settled states (settle_cache)."""
        self.scene = scene
        self.seed = scene.seed if seed is None else seed
        self._obstacles_of: tuple | None = None  # the scene's obstacle specs that self.obstacles was built from
        self.reset(progress=progress)

    def reset(self, progress=None) -> None:
        """Back to t = 0 with the scene's current parameters, as a new Simulation(scene, seed).
        `progress`: as Simulation's.

        The obstacles are rebuilt only when the scene's [[obstacle]] tables have changed (a
        set_param("obstacle.*")): otherwise the ObstacleSet is kept as it is, with any poses set
        on it and obstacles added or removed since (the viewer's live edits).
        """
        if self.scene.obstacles != self._obstacles_of:
            self.obstacles = build_obstacles(self.scene)
            self._obstacles_of = self.scene.obstacles
        self.rng = np.random.default_rng(self.seed)
        self.step_count = 0
        self.time = 0.0
        for entry in MODELS:
            setattr(self, entry.name, None)
        for entry in MODELS:  # in the registry's order: each draws from the random stream in turn
            params = entry.params_of(self.scene)
            if params is not None:
                setattr(self, entry.name, entry.init(self, params, progress))

    def states(self) -> dict:
        """Each model's state (None: a model the scene does not run), by the model's name."""
        return {entry.name: getattr(self, entry.name, None) for entry in MODELS}

    @property
    def dt(self) -> float:
        return self.scene.time_step

    @property
    def eddies(self):
        """The eddy field on show: that of the first model in step order that has one (the flame's,
        Fig. 3.9, before its smoke's); None in a water scene."""
        for entry in STEP_ORDER:
            eddies = getattr(getattr(self, entry.name, None), "eddies", None)
            if eddies is not None:
                return eddies
        return None

    def ring_states(self) -> dict:
        """The vortex-ring fields (flowsim_core.ring_params.RingState: 3D smoke's and fire's eddies),
        by model name, in the registry's order."""
        out = {}
        for entry in MODELS:
            eddies = getattr(getattr(self, entry.name, None), "eddies", None)
            if isinstance(eddies, RingState):
                out[entry.name] = eddies
        return out

    def step(self) -> None:
        dt = self.dt
        for entry in STEP_ORDER:
            state = getattr(self, entry.name, None)
            if state is not None:
                entry.step(self, state, entry.params_of(self.scene))
        self.step_count += 1
        self.time += dt

    def density_image(self) -> tuple[np.ndarray, np.ndarray]:
        """The smoke's density splatted over the domain: (image (ny, nx) smoke/m^2, top row first;
        rgb (ny, nx, 3) uint8). Zeros in a scene without smoke."""
        params = self.scene.models_params.get("image")
        if self.smoke is None or params is None:
            return np.zeros((1, 1)), np.zeros((1, 1, 3), np.uint8)
        d = self.scene.domain
        if d.dimension == 3:  # the slice through the middle of the depth (z), top row first
            grid = self.density_grid()
            image = grid[grid.shape[0] // 2][::-1]
            vmax = params.vmax if params.vmax > 0 else float(image.max())
            return image, colormap(image, vmax if vmax > 0 else 1.0, params.ramp)
        return render(self.smoke.positions, self.smoke.density, d.lower, d.upper, params)

    def density_grid(self) -> np.ndarray:
        """3D smoke's density over the domain, (nz, ny, nx) smoke/m^3 on cubic cells, `image.resolution`
        along the longest side (density.grid_3d)."""
        d = self.scene.domain
        return grid_3d(self.smoke.positions, self.smoke.density, d.lower, d.upper,
                       self.scene.models_params["image"].resolution)

    def fire_colours(self) -> np.ndarray:
        if self.fire is None:
            return np.zeros((0, 3), np.uint8)
        return fire_colours(self.fire.pressure, self.scene.models_params["fire"])

    def set_param(self, key: str, value) -> None:
        """Change one scene parameter live (`water.alpha`, `water.gravity`, ...), keeping the state.

        The value is checked by the same rules as the scene file (Scene.with_value: a setting of a
        model's table is checked once, by its Spec, and replaces that model's parameters alone); on a
        ParamError nothing changes. Parameters that shape the initial state (blocks) and the
        obstacles (`obstacle.0.translate`) take effect at the next reset.
        """
        self.scene = self.scene.with_value(key, value)

    def set_dt(self, dt: float) -> None:
        """Change the time step alone, cheaply enough for every step (the viewer's auto dt): no
        table is checked again. The clocks that per-clock rates count in keep their values (the
        water's reference_dt, pinned in the scene's tables; the smoke's and the fire's never
        follow dt), so beta, the dissipation and the decays keep their meaning per the scene's own
        clock. A dt that the scene's tables would refuse (not a number, not finite, outside
        DT_RANGE) raises ParamError, naming the key, and changes nothing."""
        key = "water.dt" if self.scene.water is not None else "scene.dt"
        if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, (int, float, np.integer, np.floating)):
            raise ParamError(f"{key}: expected a number (s), got {brief(dt)}")
        dt = DT_SPEC.coerce(key, dt if isinstance(dt, (int, float)) else float(dt))
        scene, raw = self.scene, dict(self.scene.raw)
        if scene.water is not None:
            raw["water"] = {"reference_dt": scene.water.reference_dt, **raw.get("water", {}), "dt": dt}
            self.scene = replace(scene, water=replace(scene.water, dt=dt), raw=raw)
        else:
            raw["scene"] = {**raw.get("scene", {}), "dt": dt}
            self.scene = replace(scene, dt=dt, raw=raw)

    def snapshot(self) -> dict:
        """Everything `restore` needs to go back to this moment (the guard's last good state)."""
        return {
            **{name: _copy(state) for name, state in self.states().items()},
            "rng": self.rng.bit_generator.state,
            "step_count": self.step_count,
            "time": self.time,
        }

    def restore(self, snap: dict) -> None:
        for entry in MODELS:
            setattr(self, entry.name, _copy(snap[entry.name]))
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
        for name, params in self.scene.models_params.items():
            out[name] = asdict(params)
        out["dt"] = self.dt
        return json.loads(json.dumps(out))

    def obstacle_records(self) -> list[dict]:
        """Each obstacle's mesh (relative to assets/) and its 4x4 world transform."""
        return [{"mesh": ob.mesh_path, "matrix": np.asarray(ob.matrix).tolist()} for ob in self.obstacles]


def _copy(state):
    return None if state is None else state.copy()


def build_obstacles(scene: Scene) -> ObstacleSet:
    spacing = obstacle_spacing(scene)
    obstacles = []
    for spec in scene.obstacles:
        rotate = spec.rotate if scene.dimension == 3 else (0.0, 0.0, spec.rotate[2])
        obstacle = Obstacle.from_file(
            spec.path(), scene.dimension, spacing, translate=spec.translate, rotate_deg=rotate, scale=spec.scale
        )
        obstacle.mesh_path = spec.mesh  # as the scene names it: relative to assets/
        obstacles.append(obstacle)
    return ObstacleSet(obstacles, dimension=scene.dimension)


def obstacle_spacing(scene: Scene) -> float:
    """The length that sets an obstacle grid's resolution: the water's spacing h, or in a scene
    without water the smoke's repulsion radius or the fire's perception radius (the scale on which
    particles meet a wall)."""
    if scene.water is not None:
        return float(scene.water.spacing)
    lengths = []
    if "smoke" in scene.models_params:
        lengths.append(scene.models_params["smoke"].repulsion_radius)
    if "fire" in scene.models_params:
        lengths.append(scene.models_params["fire"].radius)
    if lengths:
        return float(min(lengths))
    return min(hi - lo for lo, hi in zip(scene.domain.lower, scene.domain.upper)) / 200.0
