"""Obstacles under rigid motion, and the set of a scene's obstacles packed for the kernels.

An `Obstacle` is a mesh with its distance grid (built once, in the mesh's local frame) and a world
pose x_world = R (s x_local) + t: translate, rotate, uniform scale, changed without a rebuild.
An `ObstacleSet` packs its obstacles into the flat arrays of `field.py` and collides particles
against them. Positions are float64 (N, D), D = 2 or 3; 2D is the plane z = 0.

Grid spacing rule (`Obstacle.from_file`). The grid cell is the scene's particle spacing h divided
by CELLS_PER_SPACING = 3 (in world units, at the pose given when it is built). Two facts set it,
for a skin (collision radius) of h/2:
  * A plate thinner than one cell may have no grid node inside it, but the nodes next to it hold
    small unsigned distances (at most one cell away from it), so the interpolated field across
    the plate is at most cell/2: the iso-surface d = skin exists around the plate whenever
    skin > cell/2. Particles are stopped at d = skin, never at d = 0, so a sheet is as solid as a
    block.
  * The interpolant is a weighted mean of exact node values of a 1-Lipschitz function, so where it
    reads >= skin the true distance is >= skin - (sqrt(D)/2)·cell (the mean distance to the cell
    corners, largest at the cell centre). skin >= (sqrt(D)/2)·cell (`min_skin`) therefore proves
    that a particle outside the field is outside the mesh: with cell = h/3 and skin = h/2 the
    true distance is >= 0.21 h, and the obstacle can still be scaled up 1.7x after the build.
    `collide` raises a smaller skin to min_skin (both bounds then hold), rather than failing.
A cell of h/2 would need 3.4x fewer nodes in 3D but leaves only 15% slack in the second bound.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import trimesh

from ..jit import SERIAL_BELOW, serial_if_small
from .field import (
    GRID_COLUMNS,
    GRID_OFFSET,
    GRID_SHAPE,
    MAX_BOUNCES,
    POSE_COLUMNS,
    POSE_ORIGIN,
    POSE_ROTATION,
    POSE_SCALE,
    POSE_SPACING,
    POSE_TRANSLATION,
    TRACE_LOST,
    collide_kernel,
    collide_kernel_serial,
    derive_grid_map,
    signed_distance_kernel,
)
from .geometry import winding_exact
from .grid import DistanceGrid, _build_grid
from .mesh import load_mesh

CELLS_PER_SPACING = 3.0  # grid cell = particle spacing / 3, see the module docstring
MARGIN_SPACINGS = 2.0  # grid margin around the mesh, in particle spacings (> skin + a cell)


def _rotation(dimension: int, rotate_deg) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), angles (3,) degrees). 3D: extrinsic x, then y, then z (R = Rz Ry Rx)."""
    given = np.atleast_1d(np.asarray(rotate_deg, dtype=np.float64)).ravel()
    r = given if given.size != 1 else (np.array([0.0, 0.0, given[0]]) if dimension == 2 else None)
    if r is None or r.size != 3 or not np.all(np.isfinite(r)):
        raise ValueError(f"rotate_deg must be 3 finite angles (degrees), got {rotate_deg!r}")
    if dimension == 2 and (r[0] != 0 or r[1] != 0):
        raise ValueError(f"a 2D obstacle turns about z only; got rotate_deg = {rotate_deg!r}")
    rx, ry, rz = np.radians(r)
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx, r


def _translation(dimension: int, translate) -> np.ndarray:
    t = np.asarray(translate, dtype=np.float64).ravel()
    if t.size == 2 and dimension == 2:
        t = np.array([t[0], t[1], 0.0])
    if t.size != 3 or not np.all(np.isfinite(t)):
        raise ValueError(f"translate must be {dimension} finite numbers, got {translate!r}")
    if dimension == 2 and t[2] != 0:
        raise ValueError(f"a 2D obstacle lies in z = 0; got translate = {translate!r}")
    return t


class Obstacle:
    """A mesh, its distance grid (local frame) and a world pose: x_world = R (s x_local) + t.

    mesh_path: the path as given; mesh: the loaded trimesh (local frame); grid: its DistanceGrid;
    dimension: 2 or 3. The pose changes with `set_pose`, never the grid.
    """

    def __init__(self, mesh, grid: DistanceGrid, dimension: int, mesh_path: str = "<mesh>",
                 translate=(0.0, 0.0, 0.0), rotate_deg=(0.0, 0.0, 0.0), scale: float = 1.0):
        if grid.dimension != dimension:
            raise ValueError(f"grid is {grid.dimension}D, obstacle {dimension}D")
        self.mesh = mesh
        self.grid = grid
        self.dimension = dimension
        self.mesh_path = str(mesh_path)
        self._values_flat = np.ascontiguousarray(grid.values).reshape(-1)
        self._ip = np.empty((1, GRID_COLUMNS), np.int64)
        self._fp = np.empty((1, POSE_COLUMNS))
        shape = grid.values.shape + (1,) * (3 - dimension)
        self._ip[0, GRID_OFFSET] = 0
        self._ip[0, GRID_SHAPE] = shape
        self._fp[0, POSE_ORIGIN] = np.concatenate([grid.origin, np.zeros(3 - dimension)])
        self._fp[0, POSE_SPACING] = grid.spacing
        self.lipschitz = grid.lipschitz()  # of its field, world per world (a pose rotates and scales both)
        self._tri_local: np.ndarray | None = None
        self.pose_version = 0
        self.set_pose(translate, rotate_deg, scale)

    @classmethod
    def from_mesh(cls, mesh, dimension: int, spacing: float, translate=(0.0, 0.0, 0.0),
                  rotate_deg=(0.0, 0.0, 0.0), scale: float = 1.0, name: str = "<mesh>",
                  cells_per_spacing: float = CELLS_PER_SPACING) -> Obstacle:
        """Build from a loaded mesh; `spacing` is the scene's particle spacing h (world metres)."""
        if not (spacing > 0 and math.isfinite(spacing)):
            raise ValueError(f"particle spacing must be positive and finite, got {spacing}")
        if not (scale > 0 and math.isfinite(scale)):
            raise ValueError(f"scale must be positive and finite, got {scale}")
        cell_local = spacing / cells_per_spacing / scale
        margin_local = MARGIN_SPACINGS * spacing / scale + 2 * cell_local
        grid, mesh = _build_grid(mesh, dimension, cell_local, margin_local, name)
        return cls(mesh, grid, dimension, name, translate, rotate_deg, scale)

    @classmethod
    def from_file(cls, path, dimension: int, spacing: float, translate=(0.0, 0.0, 0.0),
                  rotate_deg=(0.0, 0.0, 0.0), scale: float = 1.0,
                  cells_per_spacing: float = CELLS_PER_SPACING) -> Obstacle:
        """Load `path` and build its grid; `spacing` is the scene's particle spacing h (world
        metres): the grid cell is h / cells_per_spacing at the given scale."""
        mesh = load_mesh(path)
        return cls.from_mesh(mesh, dimension, spacing, translate, rotate_deg, scale, str(path),
                             cells_per_spacing)

    def set_pose(self, translate=None, rotate_deg=None, scale=None) -> None:
        """Move the obstacle (no rebuild). None keeps the current value. In 2D, translate is (x, y)
        and rotate_deg one angle about z (or (0, 0, angle))."""
        if translate is not None:
            self._t = _translation(self.dimension, translate)
        if rotate_deg is not None:
            self._R, self._angles = _rotation(self.dimension, rotate_deg)
        if scale is not None:
            if not (scale > 0 and math.isfinite(scale)):
                raise ValueError(f"scale must be positive and finite, got {scale}")
            self._s = float(scale)
        self._fp[0, POSE_ROTATION] = self._R.ravel()
        self._fp[0, POSE_TRANSLATION] = self._t
        self._fp[0, POSE_SCALE] = self._s
        derive_grid_map(self._fp)
        self.pose_version += 1

    @property
    def translate(self) -> np.ndarray:
        return self._t[: self.dimension].copy()

    @property
    def rotate_deg(self) -> np.ndarray:
        return self._angles.copy()

    @property
    def scale(self) -> float:
        return self._s

    @property
    def matrix(self) -> np.ndarray:
        """4x4 float64 world transform of the mesh's local frame: [[R s, t], [0, 1]]."""
        m = np.eye(4)
        m[:3, :3] = self._R * self._s
        m[:3, 3] = self._t
        return m

    @property
    def cell(self) -> float:
        """Grid cell in world units at the current scale."""
        return self.grid.spacing * self._s

    @property
    def min_skin(self) -> float:
        """Smallest skin for which 'interpolated d >= skin' proves 'outside the mesh' (module docstring)."""
        return 0.5 * math.sqrt(self.dimension) * self.cell

    def signed_distance(self, points) -> np.ndarray:
        """World-frame signed distance (N, D) -> (N,), interpolated from the grid."""
        pts = _points(points, self.dimension)
        out = np.empty(len(pts))
        signed_distance_kernel(self._values_flat, self._ip, self._fp, pts, out)
        return out

    def to_local(self, points) -> np.ndarray:
        """World points (N, D) -> local points (N, 3) (z = 0 in 2D)."""
        pts = _points(points, self.dimension)
        p3 = np.zeros((len(pts), 3))
        p3[:, : self.dimension] = pts
        return (p3 - self._t) @ self._R / self._s

    def exact_inside(self, points) -> np.ndarray:
        """Exact generalized winding number w > 0.5 against the mesh (not the grid), (N,) bool.

        Points outside the mesh's box are outside without summing (exact for a closed mesh; for
        one with holes w there is bounded by the holes' solid angle, far below 0.5)."""
        loc = self.to_local(points)
        if self._tri_local is None:
            self._tri_local = np.ascontiguousarray(self.mesh.triangles.reshape(-1, 9), dtype=np.float64)
        lo, hi = self.mesh.bounds
        pad = 1e-9 * float(np.linalg.norm(hi - lo))
        near = np.all((loc >= lo - pad) & (loc <= hi + pad), axis=1)
        inside = np.zeros(len(loc), bool)
        idx = np.flatnonzero(near)
        if len(idx):
            w = np.empty(len(idx))
            winding_exact(self._tri_local, np.ascontiguousarray(loc[idx]), w)
            inside[idx] = w > 0.5
        return inside

    def world_segments(self) -> np.ndarray:
        """2D: the z = 0 section in world coordinates, (M, 2, 2)."""
        if self.dimension != 2:
            raise ValueError("world_segments is for 2D obstacles")
        seg = trimesh.intersections.mesh_plane(self.mesh, plane_normal=[0, 0, 1], plane_origin=[0, 0, 0])
        w = (seg.reshape(-1, 3) * self._s) @ self._R.T + self._t
        return w[:, :2].reshape(-1, 2, 2)


def _points(points, dimension: int) -> np.ndarray:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != dimension:
        raise ValueError(f"points must be (N, {dimension}), got shape {pts.shape}")
    return pts


_SET_SERIALS = itertools.count()


class ObstacleSet:
    """Obstacles of one scene, packed into flat arrays for the kernels.

    The packed grid values are rebuilt when the list changes; the small pose table whenever an
    obstacle's pose changed (checked on every call, so `obstacle.set_pose` needs no notification).
    `version` counts those changes.
    """

    def __init__(self, obstacles=(), dimension: int | None = None):
        self._obstacles: list[Obstacle] = []
        self.dimension = dimension
        self.serial = next(_SET_SERIALS)  # this set among every one made in the process
        self.version = 0
        self._values = np.zeros(0)
        self._ip = np.zeros((0, GRID_COLUMNS), np.int64)
        self._fp = np.zeros((0, POSE_COLUMNS))
        self._poses: tuple = ()
        self.lost = 0  # particles whose path could not be traced (collide), put back at rest
        for ob in obstacles:
            self.add(ob)

    def add(self, obstacle: Obstacle) -> int:
        if self.dimension is None:
            self.dimension = obstacle.dimension
        if obstacle.dimension != self.dimension:
            raise ValueError(f"a {obstacle.dimension}D obstacle in a {self.dimension}D set")
        self._obstacles.append(obstacle)
        self._repack_values()
        return len(self._obstacles) - 1

    def remove(self, index: int) -> None:
        del self._obstacles[index]
        self._repack_values()

    def __len__(self) -> int:
        return len(self._obstacles)

    def __iter__(self):
        return iter(self._obstacles)

    def __getitem__(self, index: int) -> Obstacle:
        return self._obstacles[index]

    def _repack_values(self) -> None:
        obs = self._obstacles
        self._values = np.concatenate([o._values_flat for o in obs]) if obs else np.zeros(0)
        self._ip = np.zeros((len(obs), GRID_COLUMNS), np.int64)
        off = 0
        for k, o in enumerate(obs):
            self._ip[k] = o._ip[0]
            self._ip[k, GRID_OFFSET] = off
            off += o._values_flat.size
        self._poses = ()
        self.kernel_args()

    def key(self) -> tuple[int, int]:
        """(serial, version): changes whenever the set's obstacles or their poses do, and differs
        between two sets, so that what was computed against the set can be checked for still holding."""
        self.kernel_args()
        return self.serial, self.version

    def kernel_args(self) -> tuple:
        """The arrays the distance and collision kernels take first (values, int and float
        parameters of every obstacle), the poses brought up to date."""
        poses = tuple((id(o), o.pose_version) for o in self._obstacles)
        if poses != self._poses:
            self._fp = (np.concatenate([o._fp for o in self._obstacles]) if self._obstacles
                        else np.zeros((0, POSE_COLUMNS)))
            self._poses = poses
            self.version += 1
        return self._values, self._ip, self._fp

    @property
    def lipschitz(self) -> float:
        """A Lipschitz bound of the set's field: the min of fields is as Lipschitz as the worst."""
        return max(1.0, *(o.lipschitz for o in self._obstacles))

    @property
    def min_skin(self) -> float:
        return max((o.min_skin for o in self._obstacles), default=0.0)

    def _pts(self, points) -> np.ndarray:
        return _points(points, self.dimension or np.shape(points)[-1])

    def signed_distance(self, points) -> np.ndarray:
        """Min over obstacles of the world signed distance, (N, D) -> (N,); inf with none."""
        pts = self._pts(points)
        out = np.full(len(pts), np.inf)
        if self._obstacles:
            with serial_if_small(len(pts)):  # an emitter's layer, a few points: no thread to wake
                signed_distance_kernel(*self.kernel_args(), pts, out)
        return out

    def deepest_penetration(self, points) -> float:
        """max over points of -signed distance, 0 when none is inside."""
        if len(self._obstacles) == 0 or len(points) == 0:
            return 0.0
        return max(0.0, float(-self.signed_distance(points).min()))

    def exact_inside(self, points) -> np.ndarray:
        """(N,) bool: inside any mesh by the exact winding number (not the grid)."""
        pts = self._pts(points)
        inside = np.zeros(len(pts), bool)
        for o in self._obstacles:
            inside |= o.exact_inside(pts)
        return inside

    def collide(self, x_old, x_new, v, skin: float, restitution: float = 1.0) -> int:
        """Rule (d): after x_new = x_old + v dt, reflect particles at obstacles, IN PLACE on x_new
        and v (float64 (N, D)). On return every particle has interpolated d >= max(skin, min_skin)
        and none has crossed an obstacle. A particle whose x_old is closer than that is first
        pushed out along the gradient. Returns the number of particles that hit.

        A path that cannot be traced (its length is not finite: a velocity that overflowed) leaves
        its particle at x_old with v = 0, and counts in `lost`."""
        return int(np.count_nonzero(self.collide_flags(x_old, x_new, v, skin, restitution)))

    def collide_flags(self, x_old, x_new, v, skin: float, restitution: float = 1.0,
                      clearance: np.ndarray | None = None, walls: tuple | None = None) -> np.ndarray:
        """`collide`, returning per particle (N,) int8: 0 its path was clear, 1 it hit or was
        pushed out, TRACE_LOST its path could not be traced (it is back at x_old).

        clearance: None, or (N,) float64 carried from one call to the next while the obstacles do
        not move and each call's x_old is the last call's x_new: how far each particle may move and
        stay clear of the skin (field.collide_kernel), which lets a small move skip the field.
        Fill it with -1 (not known) before the first call.

        walls: None, or (lower, upper, open_mask, skin, stray_passes, left) (Domain.arrays, the
        walls' skin, boundaries.STRAY_PASSES, (N,) bool set where a particle lies beyond an open
        face): the walls first and the strays after, in the same pass (boundaries.collide, which
        runs the walls alone where there are no obstacles)."""
        if walls is not None and not self._obstacles:
            raise ValueError("walls are met in the obstacles' pass: with no obstacles, use domain.collide_walls")
        if not self._obstacles or len(x_new) == 0:
            return np.zeros(len(x_new), np.int8)
        for name, a in (("x_old", x_old), ("x_new", x_new), ("v", v)):
            if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 2
                    and a.shape == (len(x_new), self.dimension)):
                raise ValueError(f"{name} must be a float64 array of shape (N, {self.dimension})")
        if not (0.0 <= restitution <= 1.0):
            raise ValueError(f"restitution must be in [0, 1], got {restitution}")
        if not (skin >= 0.0 and math.isfinite(skin)):
            raise ValueError(f"skin must be >= 0 and finite, got {skin}")
        # Below min_skin a plate thinner than a cell may leak and "outside the field" stops
        # proving "outside the mesh" (module docstring), so the skin is raised to it: the contract
        # d >= skin still holds, particles just keep a little farther off than asked.
        skin = max(float(skin), self.min_skin)
        if clearance is None:
            clearance = np.full(len(x_new), -1.0)
        elif not (isinstance(clearance, np.ndarray) and clearance.dtype == np.float64
                  and clearance.shape == (len(x_new),)):
            raise ValueError(f"clearance must be a float64 array of shape ({len(x_new)},)")
        hit = np.zeros(len(x_new), np.int8)
        if walls is None:
            lower = upper = np.zeros(x_new.shape[1])
            open_mask, wall_skin, passes = np.zeros((x_new.shape[1], 2), np.bool_), 0.0, 0
            left, stray_lost = np.zeros(1, np.bool_), np.zeros(1, np.int32)  # not read
        else:
            lower, upper, open_mask, wall_skin, passes, left = walls
            stray_lost = np.zeros(len(x_new), np.int32)
        kernel = collide_kernel if len(x_new) >= SERIAL_BELOW else collide_kernel_serial  # a few: no thread to wake
        kernel(*self.kernel_args(), x_old, x_new, v, skin, float(restitution), 0.125 * skin, MAX_BOUNCES, hit, clearance,
               self.lipschitz, walls is not None, lower, upper, open_mask, float(wall_skin), int(passes), left, stray_lost)
        self.lost += int(np.count_nonzero(hit == TRACE_LOST)) + (int(stray_lost.sum()) if walls is not None else 0)
        return hit
