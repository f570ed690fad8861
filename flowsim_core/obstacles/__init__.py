"""Obstacles: triangle meshes as signed-distance grids, and particle collisions against them.

MODEL.md §1 rule (d), "Collisions" and "2D". An obstacle is a triangle mesh (loaded with trimesh),
turned ONCE into a signed-distance grid in the mesh's own (local) frame and reused under rigid
motion (translate, rotate, uniform scale) without a rebuild. The same code serves 3D (a 3D grid)
and 2D (the z = 0 cross-section of the mesh: a 2D grid whose distance is measured in the plane).
Positions are float64 (N, D), D = 2 or 3; 2D is the plane z = 0; signed distance is negative inside.

One module per step, each stating its own rules:
  face_count.py  the triangles a mesh file declares, read from its bytes before anything is built;
  mesh.py      loading and checking a mesh file (MeshError, the MAX_FACES / MAX_BYTES limits);
  geometry.py  exact triangle geometry: solid angle, point-triangle distance, winding number;
  bvh.py       the bounding-volume hierarchy: nearest distance, fast winding number, and the
               check that the winding number separates an inside from an outside;
  grid.py      the signed-distance grid of a mesh (DistanceGrid) and its numpy interpolation;
  field.py     the packed field of a set (its array layout, the named pose columns) and the
               numba kernels for signed distance and collision;
  obstacle.py  Obstacle (a mesh, its grid and a pose) and ObstacleSet (a scene's obstacles),
               with the grid spacing rule.
Each imports only numpy, numba, trimesh, `..jit` and the modules above it in this list.

The limits (MAX_FACES, MAX_BYTES, MAX_GRID_NODES) are read from their own modules: change them
there (`obstacles.mesh.MAX_BYTES`), not on this package.
"""

from .bvh import LEAF_SIZE as LEAF_SIZE
from .bvh import WINDING_BETA as WINDING_BETA
from .bvh import winding_fast as winding_fast
from .field import MAX_BOUNCES as MAX_BOUNCES
from .field import collide_kernel as collide_kernel
from .field import signed_distance_kernel as signed_distance_kernel
from .geometry import winding_exact as winding_exact
from .geometry import winding_reference as winding_reference
from .grid import MAX_GRID_NODES as MAX_GRID_NODES
from .grid import DistanceGrid as DistanceGrid
from .grid import interpolate_reference as interpolate_reference
from .mesh import MAX_BYTES as MAX_BYTES
from .mesh import MAX_FACES as MAX_FACES
from .mesh import MeshError as MeshError
from .mesh import load_mesh as load_mesh
from .mesh import load_mesh_bytes as load_mesh_bytes
from .obstacle import CELLS_PER_SPACING as CELLS_PER_SPACING
from .obstacle import MARGIN_SPACINGS as MARGIN_SPACINGS
from .obstacle import Obstacle as Obstacle
from .obstacle import ObstacleSet as ObstacleSet

# Not public: tests/test_viewer.py imports it from here to check the viewer's Euler angles against
# the obstacles' convention. Kept until that test moves to a public name.
from .obstacle import _rotation as _rotation
