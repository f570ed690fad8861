"""The viewer's names for a simulation's obstacles, kept beside the core's ObstacleSet.

The GUI names an obstacle by a uid (its gizmo, the obstacle dropdown) and shows a label; the core's
Obstacle knows neither, and the viewer writes nothing onto it. `ObstacleMap` holds uid -> (the
Obstacle, its label, its scale when added), and reads the set itself from the Simulation each time,
so that an ObstacleSet rebuilt by a reset (a changed `obstacle.*` parameter) gets new uids rather
than stale ones. Also here: placing a new mesh in the domain, and poses between viser's terms
(position, wxyz) and the obstacles' (translate, rotate_deg).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser.transforms as vtf

from flowsim_core import MeshError, Obstacle, assets_root

from .data import ObstacleView, SceneInfo
from .drawing import rotation_to_euler_xyz

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".glb")
OBSTACLE_FIT = 0.25  # an added mesh is scaled to this fraction of the domain's smallest extent


def mesh_choices() -> list[str]:
    """The meshes in assets/meshes/ that can be added."""
    folder = assets_root() / "meshes"
    return sorted(p.name for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)


@dataclass(frozen=True)
class _Entry:
    obstacle: Obstacle
    label: str
    base_scale: float  # its scale when added: the Scale slider is relative to it


class ObstacleMap:
    """uid -> obstacle of one simulation (owned by the simulation thread). `next_uid` hands out
    uids that are unique across sessions (a gizmo of an old scene never moves a new obstacle)."""

    def __init__(self, sim, next_uid: Callable[[], int]):
        self._sim = sim
        self._next_uid = next_uid
        self._entries: dict[int, _Entry] = {}
        self.views()  # the scene's own obstacles get their uids, labelled by their mesh file

    def add(self, obstacle: Obstacle, uid: int, label: str) -> None:
        self._entries[uid] = _Entry(obstacle, label, float(obstacle.scale))
        self._sim.obstacles.add(obstacle)

    def find(self, uid: int) -> Obstacle | None:
        entry = self._entries.get(uid)
        if entry is None or not any(ob is entry.obstacle for ob in self._sim.obstacles):
            return None
        return entry.obstacle

    def base_scale(self, uid: int) -> float:
        entry = self._entries.get(uid)
        return 1.0 if entry is None else entry.base_scale

    def remove(self, uid: int) -> None:
        entry = self._entries.pop(uid, None)
        if entry is None:
            return
        obstacles = self._sim.obstacles
        for k, ob in enumerate(obstacles):
            if ob is entry.obstacle:
                obstacles.remove(k)
                break

    def views(self) -> tuple[ObstacleView, ...]:
        """Every obstacle of the simulation, in its order, as the viewer shows it."""
        uid_of = {id(e.obstacle): uid for uid, e in self._entries.items()}
        views, seen = [], set()
        for ob in self._sim.obstacles:
            uid = uid_of.get(id(ob))
            if uid is None:  # one the viewer has not named yet (the scene's, or rebuilt by a reset)
                uid = self._next_uid()
                self._entries[uid] = _Entry(ob, Path(ob.mesh_path).name, float(ob.scale))
            seen.add(uid)
            views.append(obstacle_view(uid, self._entries[uid].label, ob))
        for uid in [u for u in self._entries if u not in seen]:  # gone with a rebuilt set
            del self._entries[uid]
        return tuple(views)


def obstacle_view(uid: int, label: str, ob: Obstacle) -> ObstacleView:
    m = ob.matrix
    s = float(ob.scale)
    wxyz = vtf.SO3.from_matrix(m[:3, :3] / s).wxyz
    return ObstacleView(uid, label, ob.mesh, tuple(m[:3, 3]), tuple(wxyz), s)


def set_pose(ob: Obstacle, position, wxyz) -> None:
    """Move `ob` to a gizmo's pose (viser's position and unit quaternion wxyz); no rebuild."""
    R = vtf.SO3(wxyz / np.linalg.norm(wxyz)).as_matrix()
    if ob.dimension == 2:
        angle = math.degrees(math.atan2(R[1, 0], R[0, 0]))
        ob.set_pose(translate=(float(position[0]), float(position[1])), rotate_deg=angle)
    else:
        ob.set_pose(translate=tuple(float(p) for p in position), rotate_deg=rotation_to_euler_xyz(R))


def place_mesh(mesh, label: str, info: SceneInfo) -> Obstacle:
    """An Obstacle for a new mesh: centred, scaled to OBSTACLE_FIT of the domain's smallest extent,
    at the domain's centre (3D: standing on the floor, the side gravity points to)."""
    m = mesh.copy()
    lo, hi = m.bounds
    extent = hi - lo
    size = float(extent[:2].max() if info.dimension == 2 else extent.max())
    if not size > 0:
        raise MeshError(f"{label}: the mesh is flat (no extent in the plane)")
    m.apply_translation(-(lo + hi) / 2)
    m.apply_scale(OBSTACLE_FIT * info.min_extent / size)
    centre = (np.asarray(info.lower) + np.asarray(info.upper)) / 2
    if info.dimension == 3:
        up_axis = "xyz".index(info.view.up[1])
        sign = 1.0 if info.view.up[0] == "+" else -1.0
        floor = info.lower[up_axis] if sign > 0 else info.upper[up_axis]
        centre[up_axis] = floor + sign * (m.bounds[1][up_axis] - m.bounds[0][up_axis]) / 2
    return Obstacle.from_mesh(m, info.dimension, info.spacing, translate=tuple(centre), name=label)
