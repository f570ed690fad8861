"""flowsim's simulator: Chiba, Muraoka and Nakagawa's behavioural models of water, smoke and fire.

This package never imports `flowsim_app` or viser: it is the model, usable headless and from tests.
Its public API is named here, one name a line; the modules hold the rest (their underscore names
are internal). A scene is loaded, run and measured like this:

    from flowsim_core import Simulation, load_scene
    sim = Simulation(load_scene("dam-break-2d", ["water.beta=0.3"]))
    for _ in range(100):
        sim.step()
"""

# Scenes and their parameters
from .jit import JIT as JIT  # first: it sets where the kernels are cached (jit.py)
from .params import ParamError as ParamError
from .scenes import Scene as Scene
from .scenes import assets_root as assets_root
from .scenes import list_scenes as list_scenes
from .scenes import load_scene as load_scene
from .scenes import scene_names as scene_names
from .scenes import scene_from_tables as scene_from_tables
from .params import brief as brief
from .params import short as short
from .scenes import QUALITY_LEVELS as QUALITY_LEVELS
from .scenes import SCENE_SPECS as SCENE_SPECS
from .scenes import quality_overrides as quality_overrides
from .scenes import speed_limit as speed_limit
from .water import WATER_SPECS as WATER_SPECS
from .smoke import SMOKE_SPECS as SMOKE_SPECS
from .smoke import INTEGRATORS as INTEGRATORS

# The models' registry: each model's table, init and step, state arrays and sliders
from .models import MODELS as MODELS
from .models import STEP_SLIDERS as STEP_SLIDERS
from .models import ModelEntry as ModelEntry
from .slider_specs import Slider as Slider
from .slider_specs import nice_step as nice_step

# Running a scene
from .simulation import Simulation as Simulation
from .simulation import obstacle_spacing as obstacle_spacing
from .guard import Guard as Guard
from .guard import GuardEvent as GuardEvent
from .guard import characteristic_speed as characteristic_speed
from .guard import lookup_param as lookup_param
from .simulation import DT_RANGE as DT_RANGE
from .guard import check_state as check_state
from .guard import lost_paths as lost_paths
from .water import SettleBlowup as SettleBlowup
from .relay import RelayRefused as RelayRefused
from .relay import relay_water as relay_water

# The models' parameters and states
from .domain import Domain as Domain
from .water import WaterParams as WaterParams
from .water import WaterState as WaterState
from .eddies import EddyParams as EddyParams
from .eddies import EddyState as EddyState
from .smoke import SmokeParams as SmokeParams
from .smoke import SmokeState as SmokeState
from .fire import FireParams as FireParams
from .fire import FireState as FireState
from .fire import fire_colours as fire_colours
from .ring_params import RingParams as RingParams
from .ring_params import RingState as RingState
from .rings import isolated_ring_speed as isolated_ring_speed
from .rings import split_note as split_note

# Obstacles
from .obstacles import MeshError as MeshError
from .obstacles import Obstacle as Obstacle
from .obstacles import ObstacleSet as ObstacleSet
from .obstacles import load_mesh as load_mesh
from .obstacles import load_mesh_bytes as load_mesh_bytes
from .obstacles import MAX_BYTES as MAX_MESH_BYTES  # noqa: F401  (the face: a mesh file's largest size, B)

# Speed against accuracy
from .stability import Bounds as Bounds
from .stability import safe_bounds as safe_bounds
from .stability import scene_bounds as scene_bounds
from .stability import CFL as CFL
from .stability import ENERGY_FACTOR as ENERGY_FACTOR
from .stability import FORMS as FORMS
from .stability import TURN_DRIFT as TURN_DRIFT
from .stability import cfl_dt_bound as cfl_dt_bound
from .stability import pressure_form as pressure_form
from .stability import pressure_omega_estimate as pressure_omega_estimate
from .stability import rotation_dt_bound as rotation_dt_bound
from .metrics import martin_moyce as martin_moyce
from .metrics import surge_front as surge_front

# The models' steps and kernels, run one by one (the benchmarks, the viewer's drawing)
from .jit import serial_if_small as serial_if_small
from .boundaries import collide as collide
from .neighbours import CellGrid as CellGrid
from .neighbours import count_neighbours as count_neighbours
from .water import init_water as init_water
from .water import step_water as step_water
from .water import lattice_count as lattice_count
from .water import lattice_points as lattice_points
from .pbf import DensityConstraint as DensityConstraint
from .eddies import FixedEddy as FixedEddy
from .eddies import SpawnBox as SpawnBox
from .smoke import Source as Source
from .smoke import add_smoke as add_smoke
from .smoke import core_orbit_drift as core_orbit_drift
from .smoke import init_smoke as init_smoke
from .smoke import step_smoke as step_smoke
from .fire import RED as RED
from .fire import WHITE as WHITE
from .fire import init_fire as init_fire
from .fire import step_fire as step_fire
from .density import colormap as colormap
from .density import splat as splat
from .density import grid_3d as grid_3d
