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
from .params import ParamError as ParamError
from .scenes import Scene as Scene
from .scenes import assets_root as assets_root
from .scenes import list_scenes as list_scenes
from .scenes import load_scene as load_scene
from .scenes import scene_names as scene_names
from .scenes import scene_from_tables as scene_from_tables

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

# Obstacles
from .obstacles import MeshError as MeshError
from .obstacles import Obstacle as Obstacle
from .obstacles import ObstacleSet as ObstacleSet
from .obstacles import load_mesh as load_mesh
from .obstacles import load_mesh_bytes as load_mesh_bytes

# Speed against accuracy
from .stability import Bounds as Bounds
from .stability import safe_bounds as safe_bounds
from .stability import scene_bounds as scene_bounds
from .metrics import martin_moyce as martin_moyce
from .metrics import surge_front as surge_front
