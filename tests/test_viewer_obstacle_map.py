"""The viewer's names for the core's obstacles (app/viewer/obstacle_map.py): uids and labels kept
beside the ObstacleSet, never written onto an Obstacle, and fresh ones for a rebuilt set."""

from itertools import count
from types import SimpleNamespace

import numpy as np
import trimesh

from flowsim_app.viewer.obstacle_map import ObstacleMap, obstacle_view, set_pose
from flowsim_core import Obstacle, ObstacleSet


def box(name: str) -> Obstacle:
    return Obstacle.from_mesh(trimesh.creation.box(), 2, 0.5, name=name)


def test_uids_and_labels_live_beside_the_obstacles():
    scene_box = box("meshes/rock.stl")
    before = set(vars(scene_box))
    sim = SimpleNamespace(obstacles=ObstacleSet([scene_box], dimension=2))
    uids = count(1)
    obstacles = ObstacleMap(sim, lambda: next(uids))
    assert [(v.uid, v.label) for v in obstacles.views()] == [(1, "rock.stl")]  # the scene's own, by its file
    added = box("upload")
    added.set_pose(scale=2.0)
    obstacles.add(added, 7, "cube.stl")
    assert len(sim.obstacles) == 2 and obstacles.find(7) is added and obstacles.base_scale(7) == 2.0
    assert [(v.uid, v.label) for v in obstacles.views()] == [(1, "rock.stl"), (7, "cube.stl")]
    assert set(vars(scene_box)) == before  # nothing written onto the core's Obstacle
    obstacles.remove(1)
    assert list(sim.obstacles) == [added] and obstacles.find(1) is None
    sim.obstacles = ObstacleSet([box("meshes/rock.stl")], dimension=2)  # a reset that rebuilt the set
    assert [(v.uid, v.label) for v in obstacles.views()] == [(2, "rock.stl")] and obstacles.find(7) is None


def test_a_gizmo_pose_round_trips():
    ob = box("b")
    set_pose(ob, (0.3, -0.2, 0.0), (np.cos(0.4), 0.0, 0.0, np.sin(0.4)))  # 0.8 rad about z
    np.testing.assert_allclose(ob.translate, (0.3, -0.2))
    np.testing.assert_allclose(ob.rotate_deg[2], np.degrees(0.8))
    view = obstacle_view(5, "b", ob)
    np.testing.assert_allclose(view.position[:2], (0.3, -0.2))
    np.testing.assert_allclose(view.wxyz, (np.cos(0.4), 0.0, 0.0, np.sin(0.4)), atol=1e-12)
