"""The models' registry: each model registers here once, and the scenes (its TOML table), the
simulation (init, step, snapshot, restore), the guard (its state arrays), the viewer's bounds (its
speed arrays) and its sliders read it from here, never naming a model themselves.

A model is added by one `ModelEntry` in MODELS (and its test file): its name, which is its
`scene.models` entry and its TOML table; its checked parameters (a frozen class with `SPECS`,
`from_table` and `replaced`, in a `*_params` module); how its state is made and stepped; the arrays
of its state that must stay finite and those that are velocities; and its sliders (slider_specs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from .density import DensityParams
from .fire import init_fire, step_fire, take_extinguished
from .fire_params import FireParams
from .jit import serial_if_small
from .pbf_params import PBF_SPECS
from .ring_params import RingParams
from .settle_cache import settled_water
from .slider_specs import Count, Fixed, Perception, Scaled, Slider, Whole, eddy_sliders, ring_sliders
from .smoke import add_smoke, init_smoke, step_smoke
from .smoke_params import SmokeParams
from .water import step_water
from .water_params import WaterParams


@dataclass(frozen=True)
class Method:
    """One way of stepping a model's state, chosen by a key of its table (`water.method`), with the
    sliders of its own parameters."""

    name: str
    sliders: tuple[Slider, ...] = ()


@dataclass(frozen=True)
class ModelEntry:
    """One model (module docstring).

    `parse(raw table, dimension)` checks its table; `init(sim, params, progress)` makes its state at
    t = 0 and `step(sim, state, params)` advances it one step of `sim.dt` (sim: the Simulation, for
    its domain, obstacles, random stream and the other models' states); `state_arrays` must stay
    finite, `speed_arrays` are its velocities (the guard's runaway check, the viewer's fastest
    speed); `sliders` are the model's whatever its method, `methods` (if any) its methods, chosen by
    `<name>.method`, each adding its own sliders; `tables` are the other tables the model reads
    (name -> parser). `scene_field` names the Scene attribute that holds its checked parameters
    (None: `scene.models_params[name]`); `step_order` is its place in a step (lowest first)."""

    name: str
    params: type
    parse: Callable
    init: Callable
    step: Callable
    state_arrays: tuple[str, ...]
    speed_arrays: tuple[str, ...]
    sliders: tuple[Slider, ...] = ()
    methods: tuple[Method, ...] = ()
    tables: dict[str, Callable] = field(default_factory=dict)
    scene_field: str | None = None
    step_order: int = 0
    field_sliders: Callable | None = None  # params -> the sliders of its eddy field, as it is in this scene

    def params_of(self, scene):
        """The scene's checked parameters of this model (None: the scene does not run it)."""
        if self.scene_field is not None:
            return getattr(scene, self.scene_field)
        return scene.models_params.get(self.name)

    def method(self, params) -> Method | None:
        """The method these parameters choose (None: the model has one way of stepping)."""
        chosen = getattr(params, "method", None)
        return next((m for m in self.methods if m.name == chosen), None)

    def sliders_for(self, params) -> tuple[Slider, ...]:
        """The sliders of the running method, then those of its eddy field, then the model's own."""
        method = self.method(params)
        own = self.field_sliders(params) if self.field_sliders is not None else ()
        return (method.sliders if method is not None else ()) + own + self.sliders


# -- water: the paper's fluid particles and PBF --------------------------------------------------
# Paper water and PBF are two methods of one model, not two models: they share the [water] table
# (spacing, radius, blocks, emitters, sinks, gravity, dt and budget mean the same to both, and a
# scene's quality levels switch between them with one key, water.method), one state (WaterState:
# the particles carry over), one init (the blocks on the lattice, settled behind the gate) and one
# step (water.step_water dispatches on the method, around the emitters and sinks both use). So the
# water registers once, and each method only adds the sliders of its own parameters.


def _init_water(sim, params: WaterParams, progress):
    return settled_water(params, sim.scene.domain, sim.obstacles, progress=progress)


def _step_water(sim, state, params: WaterParams) -> None:
    step_water(state, params, sim.scene.domain, sim.obstacles)


PAPER_SLIDERS = (
    Slider("water.alpha", "α pressure (m³/s²)", Scaled(0.0, 4.0), hint="rule (a): repulsion strength"),
    Slider("water.beta", "β viscosity (per clock)", Fixed(0.0, 1.0, 0.01),
           hint="rule (c): pull toward the neighbours' velocity"),
    Slider("water.radius", "R perception (m)", Perception(), hint="radius of the neighbourhood C"),
    Slider("water.gamma", "γ weight decay (1)", Fixed(0.0, 10.0, 0.1), hint="w(r) = exp(-γ r / R)"),
)

PBF_SLIDERS = (
    Slider("water.pbf_iterations", "K iterations (per step)", Whole(1, 20, cap=PBF_SPECS["pbf_iterations"].hi), part="int",
           hint="constraint iterations a step: more hold the density closer to rest"),
    Slider("water.pbf_xsph", "XSPH c (per clock)", Fixed(0.0, 1.0, 0.005),
           hint="viscosity: the share of the way to the neighbours' mean velocity, per reference clock"),
    Slider("water.pbf_relaxation", "ε relaxation (× D_rest)", Scaled(0.1, 10.0),
           hint="softens the constraint's denominator: larger is softer"),
    Slider("water.radius", "h_k/h kernel support (× spacing)", Perception(per_spacing=True), part="per_spacing",
           hint="the kernels' support h_k over the particle spacing h"),
)

WATER_SLIDERS = (  # both methods'
    Slider("water.gravity", "|g| gravity (m/s²)", Scaled(0.0, 2.0, 20.0), part="magnitude"),
    Slider("water.gravity", "g direction (° from −y)", Fixed(-180.0, 180.0, 1.0), part="direction"),
    Slider("water.dt", "dt time step (s)", Scaled(0.25, 2.0),
           hint="beyond about 2x the scene's dt the flow can blow up (the guard rolls it back)"),
    Slider("water.budget", "water budget (particles)", Count(), part="int", hint="emitters pause at it"),
)

WATER = ModelEntry(
    name="water", params=WaterParams, parse=WaterParams.from_table, init=_init_water, step=_step_water,
    state_arrays=("positions", "velocities"), speed_arrays=("velocities",),
    sliders=WATER_SLIDERS,
    methods=(Method("paper", PAPER_SLIDERS), Method("pbf", PBF_SLIDERS)),
    scene_field="water", step_order=0,
)


# -- smoke and fire --------------------------------------------------------------------------------


def _init_smoke(sim, params: SmokeParams, progress):
    return init_smoke(params, sim.scene.domain, sim.rng, sim.obstacles)


def _step_smoke(sim, state, params: SmokeParams) -> None:
    step_smoke(state, params, sim.dt, sim.rng, sim.scene.domain, sim.obstacles)


def _init_fire(sim, params: FireParams, progress):
    return init_fire(params, sim.scene.domain, sim.rng, sim.obstacles)


def _step_fire(sim, state, params: FireParams) -> None:
    with serial_if_small(len(state.positions)):
        step_fire(state, params, sim.dt, sim.rng, sim.scene.domain, sim.obstacles)
    positions, densities = take_extinguished(state)
    smoke = getattr(sim, SMOKE.name, None)
    if smoke is not None and len(positions):  # a flame that goes out leaves smoke
        add_smoke(smoke, SMOKE.params_of(sim.scene), positions, densities)


def _parse_image(raw: dict, dimension: int) -> DensityParams:
    return DensityParams.from_table(raw)


IMAGE_TABLES = {"image": _parse_image}  # the smoke's image (density.py), read by both


def _field_sliders(prefix: str) -> Callable:
    """The eddy field's sliders: the plane's eddies, or in 3D the vortex rings."""
    return lambda params: ring_sliders(prefix) if isinstance(params.eddies, RingParams) else eddy_sliders(prefix)


SMOKE = ModelEntry(
    name="smoke", params=SmokeParams, parse=lambda raw, dimension: SmokeParams.from_table(raw, dimension=dimension),
    init=_init_smoke, step=_step_smoke,
    # velocity is NaN by design for a particle that has not moved yet: not a state array (the
    # positions catch a blow-up); the runaway check reads it, leaving NaN out
    state_arrays=("positions", "density"), speed_arrays=("velocity",),
    field_sliders=_field_sliders("smoke.eddies"),
    sliders=(
        Slider("smoke.dissipation", "smoke dissipation λ (per clock)", Fixed(0.0, 0.2, 0.001)),
        Slider("smoke.max_particles", "smoke budget (particles)", Count(), part="int"),
    ),
    tables=IMAGE_TABLES, step_order=2,
)

FIRE = ModelEntry(
    name="fire", params=FireParams, parse=lambda raw, dimension: FireParams.from_table(raw, dimension=dimension),
    init=_init_fire, step=_step_fire,
    state_arrays=("positions", "velocities", "pressure"), speed_arrays=("velocities",),
    field_sliders=_field_sliders("fire.eddies"),
    sliders=(
        Slider("fire.buoyancy", "fire buoyancy (m/s² per pressure)", Scaled(0.0, 4.0, 1.0)),
        Slider("fire.max_particles", "fire budget (particles)", Count(), part="int"),
    ),
    # the fire steps before the smoke: a particle that goes out joins the smoke in the same step
    tables=IMAGE_TABLES, step_order=1,
)

STEP_SLIDERS = (  # the scene's own time step, scene.dt, in a scene whose models keep none (no water)
    Slider("scene.dt", "dt time step (s)", Scaled(0.25, 2.0)),
)

# In the order the models are built (each draws from the scene's random stream in turn: the order
# is part of a run's reproducible outcome).
MODELS: tuple[ModelEntry, ...] = (WATER, SMOKE, FIRE)
MODEL_NAMES = tuple(entry.name for entry in MODELS)
STEP_ORDER: tuple[ModelEntry, ...] = tuple(sorted(MODELS, key=lambda entry: entry.step_order))


def tables() -> dict[str, Callable]:
    """Every table a model reads, its own and the others it names: name -> parser(raw, dimension)."""
    out: dict[str, Callable] = {entry.name: entry.parse for entry in MODELS}
    for entry in MODELS:
        for name, parse in entry.tables.items():
            out.setdefault(name, parse)
    return out


def table_needed(table: str, models: tuple[str, ...]) -> bool:
    """Whether a scene running `models` reads `table`."""
    return any(entry.name in models and (entry.name == table or table in entry.tables) for entry in MODELS)
