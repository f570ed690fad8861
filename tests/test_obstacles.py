"""Obstacles: distance grids, rigid motion, 2D sections, mesh checks and collisions (rule (d)).

One file for the package flowsim_core.obstacles: most tests cross its modules (a grid is built
through the mesh checks and the BVH, a collision through a posed obstacle), so the sections name
the modules they hold to, rather than one test file per module.
"""

import io
import json
import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh

from flowsim_core import obstacles as ob

# internal on purpose: the fast winding number is checked on the hierarchy itself, before any grid
from flowsim_core.obstacles.bvh import _BVH
from flowsim_core.obstacles.face_count import count_faces
from flowsim_core.obstacles.grid import DistanceGrid

MESHES = Path(__file__).resolve().parents[1] / "assets" / "meshes"


def sphere_mesh(radius=0.5, subdivisions=3):
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)


def box_sdf(p, half):
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


# ------------------------------------------------------------------------------------------------
# grids (grid.py)


def test_sphere_grid_matches_exact_distance():
    h = 0.12  # particle spacing; cell = h / 3
    mesh = sphere_mesh(0.5, 3)
    o = ob.Obstacle.from_mesh(mesh, 3, h, name="sphere")
    c = o.cell
    # the icosphere lies between the sphere and its faces' planes
    chord = 0.5 - np.abs(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0])).min()
    rng = np.random.default_rng(1)
    u = rng.normal(size=(3000, 3))
    r = rng.uniform(0.2, 0.75, len(u))  # the grid reaches 0.5 + 2h + 2c = 0.82
    p = u / np.linalg.norm(u, axis=1, keepdims=True) * r[:, None]
    err = np.abs(o.signed_distance(p) - (r - 0.5))
    # trilinear error of |p| - R: D c^2 / 8 x curvature (1/|p| <= 1/0.2), plus the chord error
    assert err.max() <= 3 * c**2 / (8 * 0.2) + chord


def test_box_grid_matches_exact_distance():
    half = np.array([0.5, 0.3, 0.4])
    o = ob.Obstacle.from_mesh(trimesh.creation.box(extents=2 * half), 3, 0.1, name="box")
    c = o.cell
    rng = np.random.default_rng(2)
    p = rng.uniform(-half - 0.25, half + 0.25, size=(4000, 3))  # inside the grid (margin 0.27)
    err = np.abs(o.signed_distance(p) - box_sdf(p, half))
    # the box's SDF is linear away from its medial ridges and edges (interpolation exact there);
    # across a ridge (a kink of slopes +-1) linear interpolation is off by at most c / 2
    assert err.max() <= 0.5 * c
    assert np.median(err) <= 1e-9


def test_build_rejects_huge_grid(monkeypatch):
    # the limit is read from its own module (the package only re-exports it)
    monkeypatch.setattr("flowsim_core.obstacles.grid.MAX_GRID_NODES", 1000)
    with pytest.raises(ob.MeshError, match="box.stl"):
        ob.Obstacle.from_mesh(trimesh.creation.box(), 3, 0.1, name="box.stl")


# ------------------------------------------------------------------------------------------------
# numba kernels against their numpy references (geometry.py, bvh.py, field.py)


def test_winding_kernel_equals_reference():
    mesh = trimesh.creation.box(extents=[1.0, 0.7, 0.5])
    tri = np.ascontiguousarray(mesh.triangles.reshape(-1, 9))
    p = np.random.default_rng(3).uniform(-1, 1, size=(200, 3))
    out = np.empty(len(p))
    ob.winding_exact(tri, p, out)
    ref = ob.winding_reference(tri, p)
    np.testing.assert_allclose(out, ref, atol=1e-12)
    inside = np.all(np.abs(p) < [0.5, 0.35, 0.25], axis=1)
    np.testing.assert_allclose(ref, inside.astype(float), atol=1e-9)  # closed mesh: w is 0 or 1


def test_fast_winding_close_to_exact():
    mesh = ob.load_mesh(MESHES / "rock.obj")
    bvh = _BVH(mesh)
    p = np.random.default_rng(4).uniform(-0.7, 0.9, size=(2000, 3))
    exact = np.empty(len(p))
    ob.winding_exact(bvh.tri, p, exact)
    # first-order dipoles beyond 3 cluster radii: relative error ~ (1/3)^2 of a far cluster's share
    assert np.abs(bvh.winding(p) - exact).max() < 0.02


@pytest.mark.parametrize("dimension", [2, 3])
def test_interpolation_kernel_equals_reference(dimension):
    o = ob.Obstacle.from_mesh(trimesh.creation.box(extents=[0.6, 0.4, 0.5]), dimension, 0.15, name="box")
    lo = o.grid.origin - 0.3  # includes points outside the grid box (the continuation)
    hi = o.grid.origin + np.array(o.grid.values.shape) * o.grid.spacing + 0.3
    p = np.random.default_rng(5).uniform(lo, hi, size=(500, dimension))
    np.testing.assert_allclose(o.signed_distance(p), ob.interpolate_reference(o.grid, p), atol=1e-12)


# ------------------------------------------------------------------------------------------------
# rigid motion (obstacle.py)


def test_pose_is_exact_on_the_same_grid():
    o = ob.Obstacle.from_file(MESHES / "rock.obj", 3, 0.1)
    grid = o.grid
    p = np.random.default_rng(6).uniform(-0.8, 1.0, size=(500, 3))
    d0 = o.signed_distance(p)
    o.set_pose(translate=(1.0, -2.0, 0.5), rotate_deg=(0, 0, 90), scale=2.0)
    rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    world = 2.0 * p @ rz.T + [1.0, -2.0, 0.5]
    # same grid, so only round-off: d_world(R s p + t) = s d_local(p)
    np.testing.assert_allclose(o.signed_distance(world), 2.0 * d0, atol=1e-12)
    assert o.grid is grid
    np.testing.assert_allclose(o.matrix[:3, :3], 2.0 * rz, atol=1e-15)
    np.testing.assert_allclose(o.matrix[:3, 3], [1.0, -2.0, 0.5])


def test_moved_obstacle_matches_fresh_build():
    h = 0.15
    mesh = ob.load_mesh(MESHES / "rock.obj")
    pose = dict(translate=(0.3, 0.2, -0.4), rotate_deg=(20.0, -35.0, 50.0), scale=1.5)
    moved = ob.Obstacle.from_mesh(mesh, 3, h, name="rock")
    grid, values = moved.grid, moved.grid.values.copy()
    moved.set_pose(**pose)
    fresh = ob.Obstacle.from_mesh(mesh, 3, h, name="rock", **pose)
    assert moved.grid is grid and np.array_equal(moved.grid.values, values)  # no rebuild
    np.testing.assert_allclose(moved.matrix, fresh.matrix, atol=1e-15)
    rng = np.random.default_rng(7)
    local = rng.uniform(mesh.bounds[0] - 0.2, mesh.bounds[1] + 0.2, size=(3000, 3))  # in both grids
    p = local @ fresh.matrix[:3, :3].T + fresh.matrix[:3, 3]
    diff = np.abs(moved.signed_distance(p) - fresh.signed_distance(p))
    # both interpolate the same exact SDF on cells c1 = 1.5 h/3 and c2 = h/3: each is within
    # half a cell of it across a kink, and far closer where the field is smooth
    assert diff.max() <= 0.5 * (moved.cell + fresh.cell)
    assert np.median(diff) <= 0.05 * moved.cell


# ------------------------------------------------------------------------------------------------
# 2D sections (grid.py, obstacle.py)


def test_cylinder_section_is_a_circle():
    o = ob.Obstacle.from_file(MESHES / "cylinder.stl", 2, 0.03, translate=(2.0, 1.0), rotate_deg=30.0)
    rng = np.random.default_rng(8)
    ang = rng.uniform(0, 2 * np.pi, 2000)
    r = rng.uniform(0.1, 0.55, 2000)  # the grid reaches 0.5 + 2h + 2 cells = 0.58
    p = np.c_[2.0 + r * np.cos(ang), 1.0 + r * np.sin(ang)]
    err = np.abs(o.signed_distance(p) - (r - 0.5))
    # 64-gon chord error R (1 - cos(pi / 64)) = 6e-4; bilinear error 2 c^2 / (8 |p|) = 1e-4
    assert err.max() <= 6e-4 + 2 * o.cell**2 / (8 * 0.1) + 1e-6
    np.testing.assert_allclose(o.matrix[2], [0, 0, 1, 0])
    segs = o.world_segments()
    # the cut crosses each side quad's diagonal mid-chord: within the 64-gon chord error
    np.testing.assert_allclose(np.linalg.norm(segs - [2.0, 1.0], axis=-1), 0.5, atol=6.1e-4)


def test_2d_pose_rules():
    o = ob.Obstacle.from_file(MESHES / "cylinder.stl", 2, 0.1)
    o.set_pose(rotate_deg=(0, 0, 45))
    with pytest.raises(ValueError):
        o.set_pose(rotate_deg=(10, 0, 0))
    with pytest.raises(ValueError):
        o.set_pose(translate=(0, 0, 1))


def test_mesh_off_the_plane_has_no_section():
    box = trimesh.creation.box(bounds=[[0, 0, 1], [1, 1, 2]])
    with pytest.raises(ob.MeshError, match="high.stl.*z = 0"):
        ob.Obstacle.from_mesh(box, 2, 0.1, name="high.stl")


# ------------------------------------------------------------------------------------------------
# broken meshes (mesh.py, bvh.py's winding check)


@pytest.mark.parametrize("maker", [lambda: sphere_mesh(0.5, 2), lambda: trimesh.creation.box()])
def test_missing_face_still_has_inside(maker):
    m = maker()
    holed = trimesh.Trimesh(m.vertices, m.faces[1:], process=False)
    assert not holed.is_watertight
    o = ob.Obstacle.from_mesh(holed, 3, 0.1, name="holed.stl")
    d = o.signed_distance(np.array([[0.0, 0, 0], [3.0, 0, 0], [0, -0.9, 0.2]]))
    assert d[0] < -0.4 and d[1] > 2.0 and d[2] > 0.3
    np.testing.assert_array_equal(o.exact_inside(np.array([[0.0, 0, 0], [3.0, 0, 0]])), [True, False])


def test_inside_out_mesh_is_flipped():
    m = sphere_mesh(0.5, 2)
    m.invert()
    o = ob.Obstacle.from_mesh(m, 3, 0.1, name="inverted.stl")
    assert o.signed_distance(np.zeros((1, 3)))[0] < -0.4
    assert o.exact_inside(np.zeros((1, 3)))[0]


def test_open_sheet_is_rejected():
    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]], [[0, 1, 2]], process=False)
    with pytest.raises(ob.MeshError, match="sheet.stl: winding number is ambiguous"):
        ob.DistanceGrid.from_mesh(sheet, 3, 0.05, 0.1, name="sheet.stl")


def test_file_errors_name_the_file(tmp_path, monkeypatch):
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(bytes(np.random.default_rng(9).integers(0, 256, 500, dtype=np.uint8)))
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    for path in (empty, garbage, nan, tmp_path / "missing.stl", tmp_path):
        with pytest.raises(ob.MeshError) as exc:
            ob.load_mesh(path)
        assert str(exc.value).startswith(f"{path}: ") and "\n" not in str(exc.value)
    with pytest.raises(ob.MeshError, match="garbage.stl: "):
        ob.Obstacle.from_file(garbage, 3, 0.1)
    with pytest.raises(ob.MeshError, match="up.bin: "):
        ob.load_mesh_bytes(b"\x00\x01 not a mesh", "stl", "up.bin")
    with pytest.raises(ob.MeshError, match="up.xyz: not a mesh"):
        ob.load_mesh_bytes(b"hello", "xyz", "up.xyz")
    data = (MESHES / "plate.stl").read_bytes()
    assert len(ob.load_mesh_bytes(data, ".STL", "plate.stl").faces) == 12
    # the limits are read from their own module (the package only re-exports them)
    monkeypatch.setattr("flowsim_core.obstacles.mesh.MAX_BYTES", 100)
    with pytest.raises(ob.MeshError, match="plate.stl: .*MAX_BYTES"):
        ob.load_mesh_bytes(data, "stl", "plate.stl")
    monkeypatch.setattr("flowsim_core.obstacles.mesh.MAX_FACES", 10)
    with pytest.raises(ob.MeshError, match="plate.stl: 12 faces"):
        ob.load_mesh(MESHES / "plate.stl")


@pytest.mark.parametrize("name", ["cylinder.stl", "u_block.obj", "narrows.stl", "rock.obj",
                                  "rock2.ply", "boulder.glb", "plate.stl"])
def test_assets_load_watertight(name):
    m = ob.load_mesh(MESHES / name)
    assert m.is_watertight and m.volume > 0


# ------------------------------------------------------------------------------------------------
# faces counted from the file's bytes, before trimesh builds anything (face_count.py, mesh.py)


@pytest.mark.parametrize("name", ["cylinder.stl", "u_block.obj", "narrows.stl", "rock.obj",
                                  "rock2.ply", "boulder.glb", "plate.stl", "chimney.stl"])
def test_the_counted_faces_are_the_faces_trimesh_builds(name):
    path = MESHES / name
    built = trimesh.load(path, force="mesh", process=False)
    assert count_faces(path.read_bytes(), path.suffix[1:]) == len(built.faces)


def exported(mesh, file_type: str) -> bytes:
    data = mesh.export(file_type=file_type)
    return data.encode() if isinstance(data, str) else data


def ascii_stl(mesh) -> bytes:
    """An ASCII STL with short numbers (trimesh's own takes ~300 bytes a triangle)."""
    corners = np.round(mesh.vertices[mesh.faces], 3).reshape(-1, 3, 3)
    facets = "".join("facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {x:g} {y:g} {z:g}\n" for x, y, z in tri)
                     + "endloop\nendfacet\n" for tri in corners)
    return f"solid s\n{facets}endsolid s\n".encode()


def test_the_counters_count_polygons_strips_and_instances():
    box = trimesh.creation.box()
    # OBJ and PLY polygons: k corners make k - 2 triangles, as trimesh triangulates them
    obj = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\r\nf 1 2 3 4\nf 1 2 5\n  # f 1 2 3\nf 1 2 3 4 5\n"
    assert count_faces(obj, "obj") == 2 + 1 + 3
    quads = (b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
             b"element face 2\nproperty list uchar int vertex_indices\nend_header\n"
             b"0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n3 0 1 2\n")
    assert count_faces(quads, "ply") == len(trimesh.load(io.BytesIO(quads), file_type="ply", force="mesh").faces) == 3
    binary_quads = trimesh.Trimesh(box.vertices, [[0, 1, 3, 2], [4, 6, 7, 5]], process=False)
    data = exported(binary_quads, "ply")
    assert count_faces(data, "ply") == len(trimesh.load(io.BytesIO(data), file_type="ply", force="mesh").faces)
    # a GLB mesh shown by two nodes is built twice by force="mesh"
    def second_node(gltf):
        mesh_node = next(i for i, n in enumerate(gltf["nodes"]) if "mesh" in n)
        gltf["nodes"].append({"mesh": gltf["nodes"][mesh_node]["mesh"], "translation": [3.0, 0.0, 0.0]})
        gltf["scenes"][0]["nodes"].append(len(gltf["nodes"]) - 1)

    data = glb_with(exported(box, "glb"), second_node)
    assert len(json.loads(glb_json(data))["meshes"]) == 1  # one mesh, two nodes
    assert count_faces(data, "glb") == len(trimesh.load(io.BytesIO(data), file_type="glb", force="mesh").faces) == 24
    # a triangle strip of n indices makes n - 2 triangles
    strip = glb_with(exported(box, "glb"), lambda g: g["meshes"][0]["primitives"][0].update(mode=5))
    assert count_faces(strip, "glb") == len(trimesh.load(io.BytesIO(strip), file_type="glb", force="mesh").faces)


def glb_json(data: bytes) -> bytes:
    (length,) = struct.unpack_from("<I", data, 12)
    return data[20:20 + length]


def glb_with(data: bytes, edit) -> bytes:
    """The GLB with its JSON chunk edited by `edit(gltf)` (padded to 4 bytes, as the format asks)."""
    gltf = json.loads(glb_json(data))
    edit(gltf)
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    rest = data[20 + len(glb_json(data)):]
    body = struct.pack("<2I", len(text), 0x4E4F534A) + text + rest
    return struct.pack("<3I", 0x46546C67, 2, 12 + len(body)) + body


@pytest.fixture(scope="module")
def big_sphere():
    return trimesh.creation.icosphere(subdivisions=7)  # 327,680 faces, 1.6 x MAX_FACES


@pytest.mark.parametrize("file_type", ["stl", "obj", "ply", "glb"])
def test_a_mesh_past_max_faces_is_refused_before_trimesh_builds_it(big_sphere, file_type, tmp_path, monkeypatch):
    calls = []

    def no_load(*args, **kwargs):
        calls.append(args)
        raise AssertionError("trimesh.load called")

    data = exported(big_sphere, file_type)
    path = tmp_path / f"big.{file_type}"
    path.write_bytes(data)
    assert len(data) <= ob.MAX_BYTES  # so that it is the faces that refuse it, not the size
    monkeypatch.setattr(trimesh, "load", no_load)
    with pytest.raises(ob.MeshError, match=f"big.{file_type}: 327680 faces, more than MAX_FACES = 200000"):
        ob.load_mesh(path)
    with pytest.raises(ob.MeshError, match=f"up.{file_type}: 327680 faces, more than MAX_FACES"):
        ob.load_mesh_bytes(data, file_type, f"up.{file_type}")
    assert calls == []


def test_an_ascii_stl_past_max_faces_is_refused_before_trimesh_builds_it(monkeypatch):
    sphere = trimesh.creation.icosphere(subdivisions=4)  # 5,120 faces
    data = ascii_stl(sphere)
    assert count_faces(data, "stl") == len(trimesh.load(io.BytesIO(data), file_type="stl", force="mesh").faces) == 5120
    monkeypatch.setattr("flowsim_core.obstacles.mesh.MAX_FACES", 5000)  # a full-size one is 60 MB
    monkeypatch.setattr(trimesh, "load", lambda *a, **k: pytest.fail("trimesh.load called"))
    with pytest.raises(ob.MeshError, match="up.stl: 5120 faces, more than MAX_FACES = 5000"):
        ob.load_mesh_bytes(data, "stl", "up.stl")


def lying_glb() -> bytes:
    """boulder.glb whose index accessor says ten times the triangles its buffer view holds."""
    def lie(gltf):
        gltf["accessors"][gltf["meshes"][0]["primitives"][0]["indices"]]["count"] *= 10

    return glb_with((MESHES / "boulder.glb").read_bytes(), lie)


@pytest.mark.parametrize("name, data, says", [
    ("lying.glb", lying_glb(), "accessor .* says 38400 items .* more than its buffer view"),
    ("short.stl", (MESHES / "cylinder.stl").read_bytes()[:5000], "neither a binary STL of 256 triangles .*truncated"),
    ("short.glb", (MESHES / "boulder.glb").read_bytes()[:4000], "GLB chunk of .* runs past the file"),
    ("nohead.ply", b"ply\nformat ascii 1.0\nelement face many\n", "not a PLY file"),
    ("bad.ply", b"ply\nformat ascii 1.0\nelement face many\nend_header\n", "PLY element count 'many'"),
    ("mesh.3mf", b"PK\x03\x04", r"type '3mf'; one of stl, obj, ply, glb"),
])
def test_a_header_that_cannot_be_true_is_one_line(name, data, says, monkeypatch):
    monkeypatch.setattr(trimesh, "load", lambda *a, **k: pytest.fail("trimesh.load called"))
    with pytest.raises(ob.MeshError) as exc:
        ob.load_mesh_bytes(data, name.rsplit(".", 1)[1], name)
    assert re.match(f"{re.escape(name)}: not a mesh \\(.*{says}", str(exc.value)) and "\n" not in str(exc.value)


def test_a_mesh_refused_after_its_build_is_freed_while_its_error_is_held(monkeypatch):
    """A mesh refused after trimesh built it (its count under MAX_FACES, a later check failing)
    is freed while its refusal is still held (a caller keeps it to log and show): the error's
    traceback does not reach the frames that held the built mesh."""
    import gc
    import weakref

    built = []
    real = trimesh.load

    def load(*args, **kwargs):
        mesh = real(*args, **kwargs)
        built.append(weakref.ref(mesh))
        mesh.vertices[0, 0] = np.nan  # refused by _validate: non-finite vertex coordinates
        return mesh

    monkeypatch.setattr(trimesh, "load", load)
    with pytest.raises(ob.MeshError, match="rock.obj: non-finite") as refusal:
        ob.load_mesh(MESHES / "rock.obj")
    gc.collect()
    assert refusal.value is not None and built and built[0]() is None


# ------------------------------------------------------------------------------------------------
# collisions, rule (d) (field.py, obstacle.py)


def box_set(h=0.1):
    return ob.ObstacleSet([ob.Obstacle.from_mesh(trimesh.creation.box(extents=[1.0, 1.0, 1.0]), 3, h, name="box")])


@pytest.mark.parametrize("e", [1.0, 0.5])
def test_reflection_at_a_face(e):
    s = box_set()
    skin = 0.05
    x_old = np.array([[-0.5 - skin - 0.1, 0.1, -0.05]])
    v = np.array([[0.3, 0.2, 0.1]])  # one step of dt = 1 s
    x_new = x_old + v
    assert s.collide(x_old, x_new, v, skin, restitution=e) == 1
    # the face is a plane, where the grid's field is linear: the normal is exact to round-off and
    # the bisected hit point to 1e-9 of a step
    np.testing.assert_allclose(v, [[-e * 0.3, 0.2, 0.1]], atol=1e-9)
    # hit at x = -0.5 - skin after 0.1 of the 0.3 normal travel; the other 0.2 comes back x e
    np.testing.assert_allclose(x_new, [[-0.5 - skin - e * 0.2, 0.3, 0.05]], atol=1e-8)
    if e == 1.0:
        np.testing.assert_allclose(np.linalg.norm(v), np.linalg.norm([0.3, 0.2, 0.1]), rtol=1e-12)


@pytest.mark.parametrize(
    "dimension, h, pose",
    [
        (3, 0.04, {}),
        (3, 0.08, dict(translate=(0.2, 0.1, -0.3), rotate_deg=(30.0, 40.0, 10.0))),  # cell > plate
        (2, 0.04, dict(translate=(0.2, 0.1), rotate_deg=25.0)),
    ],
)
def test_thin_plate_is_never_crossed(dimension, h, pose):
    skin = h / 2
    plate = ob.Obstacle.from_file(MESHES / "plate.stl", dimension, h, **pose)
    s = ob.ObstacleSet([plate])
    assert skin >= s.min_skin
    rng = np.random.default_rng(10)
    n = 4000
    m = plate.matrix[:dimension, :dimension]
    t = plate.matrix[:dimension, 3]
    # in the plate's frame, starts and aim points inside its y (, z) extent: every straight path
    # crosses the 0.02 thick plate
    x0 = np.c_[rng.uniform(-1.0, -0.01 - skin, n), rng.uniform(-0.45, 0.45, (n, dimension - 1))]
    aim = np.c_[np.zeros(n), rng.uniform(-0.45, 0.45, (n, dimension - 1))]
    reach = np.linalg.norm(aim - x0, axis=1)  # path length to the plate's mid-plane
    speed = np.maximum(rng.uniform(0.0, 100 * 0.02, n), 1.01 * reach)  # up to 100 thicknesses
    x0w = x0 @ m.T + t
    vw = (aim - x0) / reach[:, None] * speed[:, None] @ m.T
    ok = s.signed_distance(x0w) >= skin
    x0w, vw, speed = x0w[ok], vw[ok], speed[ok]
    x1w = x0w + vw
    assert s.collide(x0w, x1w, vw, skin) == len(x0w)
    assert np.all(plate.to_local(x1w)[:, 0] < -0.01)  # all on the near side
    assert not s.exact_inside(x1w).any()
    assert s.signed_distance(x1w).min() >= skin - 1e-12
    np.testing.assert_allclose(np.linalg.norm(vw, axis=1), speed, rtol=1e-12)  # e = 1 keeps speed


def test_2d_u_block_random_particles_end_outside():
    h = 0.05
    skin = h / 2
    s = ob.ObstacleSet([ob.Obstacle.from_file(MESHES / "u_block.obj", 2, h, rotate_deg=15.0)])
    rng = np.random.default_rng(11)
    x0 = rng.uniform(-1.0, 1.0, size=(6000, 2))
    x0 = x0[s.signed_distance(x0) >= skin]
    v = rng.normal(size=x0.shape) * rng.uniform(0.0, 1.0, (len(x0), 1))
    x1 = x0 + v
    hits = s.collide(x0, x1, v, skin, restitution=0.8)
    assert hits > 100
    assert s.signed_distance(x1).min() >= skin - 1e-12
    assert not s.exact_inside(x1).any()


def test_invalid_start_is_pushed_out():
    s = box_set()
    skin = 0.05
    x_old = np.array([[-0.45, 0.0, 0.0], [-0.52, 0.0, 0.0]])  # inside, and inside the skin
    v = np.array([[0.1, 0.0, 0.0], [0.1, 0.0, 0.0]])
    x_new = x_old + v
    assert s.collide(x_old, x_new, v, skin) == 2
    assert s.signed_distance(x_new).min() >= skin - 1e-12
    assert np.all(v[:, 0] < 0)


def test_set_queries_and_guards():
    empty = ob.ObstacleSet()
    assert np.isinf(empty.signed_distance(np.zeros((3, 3)))).all()
    assert empty.deepest_penetration(np.zeros((3, 3))) == 0.0
    s = box_set()
    p = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [2.0, 0.0, 0.0]])
    assert s.deepest_penetration(p) == pytest.approx(0.5, abs=1e-9)
    assert s.deepest_penetration(p[2:]) == 0.0
    np.testing.assert_array_equal(s.exact_inside(p), [True, True, False])
    v0 = s.version
    s[0].set_pose(translate=(5.0, 0.0, 0.0))
    assert s.signed_distance(p[:1])[0] == pytest.approx(4.5, abs=1e-9) and s.version > v0
    s[0].set_pose(translate=(0.0, 0.0, 0.0))
    x_old = np.array([[-0.5 - 0.002, 0.0, 0.0]])  # valid for the asked skin, inside min_skin
    v = np.array([[0.1, 0.0, 0.0]])
    x_new = x_old + v
    assert s.collide(x_old, x_new, v, skin=0.001) == 1
    assert s.signed_distance(x_new)[0] >= s.min_skin - 1e-12 and v[0, 0] < 0
    with pytest.raises(ValueError, match="skin"):
        s.collide(x_old, x_new, v, skin=-1.0)


def three_rocks(h=0.05):
    """Three obstacles whose grid boxes overlap pairwise: a sphere, a rotated box and a moved plate."""
    return ob.ObstacleSet([
        ob.Obstacle.from_mesh(trimesh.creation.icosphere(subdivisions=3, radius=0.3), 3, h, name="sphere"),
        ob.Obstacle.from_mesh(trimesh.creation.box(extents=[0.4, 0.3, 0.5]), 3, h, translate=(0.45, 0.1, 0.0),
                              rotate_deg=(10.0, 35.0, 0.0), name="box"),
        ob.Obstacle.from_file(MESHES / "plate.stl", 3, h, translate=(-0.4, 0.0, 0.2), scale=0.5),
    ])


def test_a_set_of_obstacles_reads_the_nearest_of_their_fields():
    # the set's field reads only the grids that can be nearest (field._sdf_min); it must equal the
    # minimum over the obstacles' own fields, each read alone, exactly (the same arithmetic)
    s = three_rocks()
    points = np.random.default_rng(3).uniform(-1.0, 1.0, (20000, 3))
    alone = [ob.ObstacleSet([o]).signed_distance(points) for o in s]
    np.testing.assert_array_equal(s.signed_distance(points), np.min(alone, axis=0))


def test_a_carried_clearance_changes_no_collision_and_bounds_the_distance():
    # the water carries each particle's clearance from one collision pass to the next
    # (ObstacleSet.collide_flags): a particle whose clearance covers its move skips the field. The
    # outcome must be the one without it, bit for bit, and the clearance a distance the particle
    # may really move: the field there at least skin + clearance, and at least skin at points that
    # far away in six directions, over a chain of moves large (1/4 of a grid box's margin) and small
    s, skin = three_rocks(), 0.02
    rng = np.random.default_rng(4)
    x = rng.uniform(-1.0, 1.0, (20000, 3))
    x = x[s.signed_distance(x) >= skin]
    carried = np.full(len(x), -1.0)
    x_fresh, x_carried = x.copy(), x.copy()
    v_fresh, v_carried = np.zeros_like(x), np.zeros_like(x)
    for size in (0.05, 0.01, 0.003, 0.003, 0.001, 0.05):
        move = rng.normal(size=x.shape) * size
        old_fresh, old_carried = x_fresh.copy(), x_carried.copy()
        x_fresh += move
        x_carried += move
        hits_fresh = s.collide_flags(old_fresh, x_fresh, v_fresh, skin, 0.5)
        hits_carried = s.collide_flags(old_carried, x_carried, v_carried, skin, 0.5, carried)
        np.testing.assert_array_equal(hits_carried, hits_fresh)
        np.testing.assert_array_equal(x_carried, x_fresh)
        np.testing.assert_array_equal(v_carried, v_fresh)
        assert np.all(carried >= 0.0)
        assert np.all(s.signed_distance(x_carried) - skin >= carried - 1e-12)
        for axis in range(3):
            for sign in (-1.0, 1.0):
                reach = x_carried.copy()
                reach[:, axis] += sign * carried
                assert np.all(s.signed_distance(reach) >= skin - 1e-12)
    assert np.count_nonzero(hits_fresh) > 50  # the chain reached the surfaces


def test_the_calling_threads_collision_kernel_is_the_parallel_one():
    # ObstacleSet.collide_flags runs a few particles on the calling thread (collide_kernel_serial):
    # the same per-particle work as collide_kernel, so the same bits
    from flowsim_core.obstacles.field import collide_kernel, collide_kernel_serial

    # and so with the box's walls in the same pass (boundaries.collide): a closed box round the
    # rocks, open at x+, whose floor cuts through the sphere, so that some (5) bounce off a rock into a
    # wall and take the strays' passes
    s, skin = three_rocks(), 0.02
    rng = np.random.default_rng(5)
    x0 = rng.uniform(-1.0, 1.0, (3000, 3))
    x0 = x0[s.signed_distance(x0) >= skin]
    v = rng.normal(size=x0.shape) * 0.3
    lower, upper = np.array([-1.0, -0.2, -1.0]), np.array([1.0, 1.0, 1.0])
    open_mask = np.array([[False, True], [False, False], [False, False]])
    x0 = x0[(x0 > lower + skin).all(axis=1)]
    v = v[: len(x0)]
    for walls in (False, True):
        runs = []
        for kernel in (collide_kernel, collide_kernel_serial):
            x1, vk, hit, clearance = x0 + v, v.copy(), np.zeros(len(x0), np.int8), np.full(len(x0), -1.0)
            left, lost = np.zeros(len(x0), np.bool_), np.zeros(len(x0), np.int32)
            kernel(*s.kernel_args(), x0, x1, vk, skin, 0.5, skin / 8, 3, hit, clearance, s.lipschitz,
                   walls, lower, upper, open_mask, skin, 4, left, lost)
            runs.append((x1, vk, hit, clearance, left, lost))
        for a, b in zip(*runs):
            np.testing.assert_array_equal(a, b)
        assert np.count_nonzero(runs[0][2]) > 50  # paths that hit
        assert runs[0][4].any() == walls  # beyond x+ (only where the walls are met)


# ------------------------------------------------------------------------------------------------
# paths that cannot be traced: run in a child process, so that a kernel that
# loops for ever fails by its timeout instead of hanging the suite

UNTRACEABLE = """
import numpy as np, trimesh
from flowsim_core import obstacles as ob
from flowsim_core.obstacles.field import TRACE_LOST, collide_kernel
s = ob.ObstacleSet([ob.Obstacle.from_mesh(trimesh.creation.box(extents=[1.0, 1.0, 1.0]), 3, 0.1, name="box")])
skin = 0.05
x_old = np.array([[-0.7, 0.1, 0.0]] * 4)
v = np.array([[np.inf, 0.0, 0.0], [1e300, 1e300, 0.0], [np.nan, 0.0, 0.0], [1e200, 0.0, 0.0]])
x_new = x_old + v  # inf, a length past float64 (overflows to inf), nan, and 1e200 m: finite
hits = s.collide(x_old, x_new, v, skin)
assert hits == 4 and s.lost == 4, (hits, s.lost)
np.testing.assert_array_equal(x_new, x_old)  # each back where its path began, outside, at rest
np.testing.assert_array_equal(v, 0.0)
assert s.signed_distance(x_new).min() >= skin
# the step cap: min_step 0 on a path along a face just outside the skin, where sphere tracing
# steps (d - skin) / L = 1e-13 m at a time: 1e12 steps, for ever in effect, until MAX_TRACE_STEPS
x_old = np.array([[-0.5 - skin - 1e-12, -0.3, 0.0]])
x_new = x_old + [[0.0, 0.6, 0.0]]
v = np.array([[0.0, 0.6, 0.0]])
hit = np.zeros(1, np.int8)
collide_kernel(*s.kernel_args(), x_old, x_new, v, s.min_skin if s.min_skin > skin else skin, 1.0, 0.0, 3, hit,
               np.full(1, -1.0), s.lipschitz, False, np.zeros(3), np.zeros(3), np.zeros((3, 2), np.bool_), 0.0, 0,
               np.zeros(1, np.bool_), np.zeros(1, np.int32))
assert hit[0] == TRACE_LOST and (x_new == x_old).all() and (v == 0).all(), (hit, x_new, v)
print("ok")
"""


def test_an_untraceable_path_ends_at_its_start_at_rest_in_bounded_time():
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-c", UNTRACEABLE], capture_output=True, text=True, timeout=180)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-2000:]


def test_the_fields_lipschitz_bound_holds_between_any_two_points_and_is_tight_on_a_linear_grid():
    """The sphere tracing steps (d - skin) / L and a particle skips the field while its move is
    within (d - skin) / L (field.py): L must bound |d(p) - d(q)| / |p - q| everywhere, in the grid
    boxes and beyond them."""
    s = three_rocks()
    lip = s.lipschitz
    assert 1.0 < lip < math.sqrt(3) + 1.0  # tighter than the bound any grid obeys
    rng = np.random.default_rng(11)
    p = rng.uniform(-1.2, 1.2, (200_000, 3))
    q = p + rng.normal(size=p.shape) * rng.uniform(1e-4, 0.05, (len(p), 1))
    ratio = np.abs(s.signed_distance(p) - s.signed_distance(q)) / np.linalg.norm(p - q, axis=1)
    assert ratio.max() <= lip * (1 + 1e-9) and ratio.max() > 0.9  # near 1: a distance field's own slope
    # a grid of x + y + z (cell units) has |grad| = sqrt(3) in every cell and beyond every face
    # (sqrt(2 + 1)): the bound is that, and a step along the diagonal reaches it
    n = np.arange(6.0)
    grid = DistanceGrid(values=0.1 * (n[:, None, None] + n[None, :, None] + n[None, None, :]), origin=np.zeros(3),
                        spacing=0.1)
    assert grid.lipschitz() == pytest.approx(math.sqrt(3), rel=1e-12)
    linear = ob.ObstacleSet([ob.Obstacle(None, grid, 3)])
    a, b = np.array([[0.1, 0.1, 0.1]]), np.array([[0.3, 0.3, 0.3]])
    slope = abs(linear.signed_distance(b)[0] - linear.signed_distance(a)[0]) / np.linalg.norm(b - a)
    assert slope == pytest.approx(grid.lipschitz(), rel=1e-9)
