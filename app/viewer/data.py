"""Plain data passed between the viewer's threads: immutable, or copies. No viser, no threads.

Every other module of the viewer may import this one; it imports none of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class View:
    """A camera that suits a scene. `up` is the scene's up direction for viser ("+y", "+z", ...)."""

    up: str
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up_vector: tuple[float, float, float]
    fov: float  # radians, vertical


@dataclass(frozen=True)
class SceneInfo:
    """What the GUI and the display need to know about a session's scene."""

    gen: int  # counts sessions: a frame of an older session is not shown
    name: str
    source: str  # what load_scene was given: a scene name or a path to a .toml
    overrides: tuple[str, ...]  # and its `key=value` overrides (the first scene's --set)
    quality: str  # and its quality level (scenes.QUALITY_LEVELS)
    scene: object  # the Scene as loaded (slider ranges come from it)
    seed: int
    dimension: int
    models: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    open_faces: tuple[str, ...]
    spacing: float
    speed_scale: float  # m/s at the top of the speed colour map
    view: View
    has_eddies: bool

    @property
    def min_extent(self) -> float:
        return float(min(h - lo for lo, h in zip(self.lower, self.upper)))


@dataclass(frozen=True)
class Requester:
    """Who asked for something: the panel it came from (`panel`, a Controls: a refused setting is
    shown back on it, the other panels are synced) and the browser that sent it (`client`, a
    viser ClientHandle: told of a refusal or a failure; None: the code, or nobody known); and
    `gen`, the session (SceneInfo.gen) a setting was made for (None: not known), so that a
    setting made for a scene that has since been swapped out is not applied to the next one."""

    panel: object
    client: object = None
    gen: int | None = None


@dataclass(frozen=True)
class ObstacleView:
    """An obstacle as the viewer shows it: its uid and label (the viewer's own names for it, see
    obstacle_map.py) and its pose in viser's terms."""

    uid: int
    label: str
    mesh: object  # trimesh.Trimesh, local frame (never mutated)
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    scale: float


@dataclass
class Frame:
    """A copy of what is shown at one moment."""

    gen: int
    serial: int  # counts resets and rollbacks: trails restart when it changes
    step: int
    time: float
    water_pos: np.ndarray | None = None  # (N, D) float32
    water_speed: np.ndarray | None = None  # (N,) float32
    water_ids: np.ndarray | None = None  # (N,) int64, 2D only (trails)
    eddies: tuple | None = None  # (centres (K, 2), radius (K,), omega (K,), fixed (K,) bool, strength (K,))
    smoke_image: np.ndarray | None = None  # (ny, nx, 3) uint8, row 0 at the top (2D)
    density_slice: tuple | None = None  # 3D smoke: (cell centres (K, 3) float32, opacities (K,), side m, cells)
    fire_pos: np.ndarray | None = None  # (M, D) float32
    fire_colours: np.ndarray | None = None  # (M, 3) uint8, the core's palette (flowsim_core.fire)
    # 3D: the smoke and the fire as splats within the budget (splats.Splats: centres (K, 3), amount (K,),
    # size (K,) float32, and the fire's colours (K, 3) uint8), and the eddies as rings: (nodes (SM, 3)
    # float32, ring_start (R + 1,) int64, gamma (R,), fixed (R,) bool, strength (R,), the scene's ring axis), loops
    smoke_splats: object = None
    fire_splats: object = None
    rings: tuple | None = None
    obstacles: tuple = ()  # ObstacleView, ...
    stats: dict = field(default_factory=dict)
    measures: dict | None = None


# frames; × the particle spacing; splats a frame (3D smoke and fire, splats.py)
DISPLAY_RANGES = {"trail_length": (1.0, 120.0), "point_scale": (0.2, 3.0), "splat_budget": (1000.0, 100_000.0)}
# 3D water as its particles, as a surface (surface.py) or both; 2D water is always its points
WATER_DISPLAYS = ("points", "surface", "both")
DISPLAY_CHOICES = {"water_display": WATER_DISPLAYS}


@dataclass
class DisplaySettings:
    """What is drawn, as every browser sees it. A setting out of its range (DISPLAY_RANGES), not among
    its choices (DISPLAY_CHOICES) or of the wrong type is refused (ValueError) and the setting kept, so the panels built later for
    any scene can show every setting."""

    particles: bool = True
    trails: bool = True
    trail_length: float = 30.0  # frames
    point_scale: float = 1.0  # x the particle spacing
    eddies: bool = True
    smoke: bool = True
    fire: bool = True
    obstacles: bool = True
    gizmos: bool = True  # the obstacles' transform controls
    walls: bool = True
    water_display: str = "surface"  # 3D: WATER_DISPLAYS
    splat_budget: float = 20_000.0  # 3D: most splats a frame for the smoke and the fire together
    density_slice: bool = False  # 3D smoke: its density grid's middle layer in z, as an image

    def __setattr__(self, attr: str, value) -> None:
        object.__setattr__(self, attr, display_value(attr, value))


def display_value(attr: str, value):
    """`value` checked for the display setting `attr` (a bool, a number within its range, or
    one of its choices)."""
    if attr in DISPLAY_CHOICES:
        if not isinstance(value, str) or value not in DISPLAY_CHOICES[attr]:
            raise ValueError(f"{attr}: {str(value)[:40]!r} is not one of {', '.join(DISPLAY_CHOICES[attr])}")
        return value
    if attr in DISPLAY_RANGES:
        lo, hi = DISPLAY_RANGES[attr]
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{attr}: {value!r} is not a number")
        if not lo <= float(value) <= hi:  # NaN fails too
            raise ValueError(f"{attr}: {float(value):g} is outside [{lo:g}, {hi:g}]")
        return float(value)
    if attr not in DisplaySettings.__dataclass_fields__:
        raise ValueError(f"no display setting {attr!r}")
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{attr}: {value!r} is not true or false")
    return bool(value)
