"""The viewer's drawing helpers (app/viewer/drawing.py): colours, trails, eddy circles, cameras,
walls, angles and float16, as plain numpy."""

import numpy as np
import trimesh

from flowsim_app.viewer import drawing as dr
from flowsim_core import Obstacle


def test_speed_colours_span_the_map_and_saturate():
    c = dr.speed_colours(np.array([0.0, 1.0, 2.0, 5.0]), 2.0)
    assert c.dtype == np.uint8 and c.shape == (4, 3)
    np.testing.assert_array_equal(c[0], dr.SPEED_COLOURS[0])
    np.testing.assert_array_equal(c[2], dr.SPEED_COLOURS[-1])
    np.testing.assert_array_equal(c[3], c[2])


def test_eddies_are_one_segment_array_with_sense_by_colour_and_fixed_hatched():
    centres = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    segs, cols = dr.eddy_segments(centres, [0.1, 0.2, 0.3], [2.0, -1.0, 3.0], [False, False, True], z=0.5)
    m = dr.EDDY_SEGMENTS
    assert segs.shape == (3 * m + dr.HATCH_LINES, 2, 3) and cols.shape == segs.shape
    assert np.all(segs[..., 2] == np.float32(0.5))
    np.testing.assert_allclose(np.linalg.norm(segs[:m, :, :2], axis=-1), 0.1, rtol=1e-6)
    assert np.all(cols[:m] == dr.EDDY_CCW) and np.all(cols[m:2 * m] == dr.EDDY_CW)
    assert np.all(cols[2 * m:] == dr.EDDY_FIXED)
    hatch = segs[3 * m:, :, :2] - (2.0, 0.0)
    assert np.all(np.linalg.norm(hatch, axis=-1) <= 0.3 + 1e-6)  # chords inside the fixed eddy
    _, faint = dr.eddy_segments(centres, [0.1, 0.2, 0.3], [2.0, -1.0, 3.0], [False, False, True], strength=[0.0, 1.0, 0.0])
    assert np.all(faint[:m] > dr.EDDY_CCW) and np.all(faint[2 * m:] == dr.EDDY_FIXED)  # weak: paler; fixed: as is
    empty, _ = dr.eddy_segments(np.zeros((0, 2)), [], [], [])
    assert empty.shape == (0, 2, 3)


def test_trail_kernel_matches_its_numpy_reference():
    rng = np.random.default_rng(3)
    rgb = rng.uniform(0, 255, (20, 30, 3)).astype(np.float32)
    bg = np.array([255, 255, 255], np.float32)
    a = rng.uniform(-3, 33, (40, 2))
    b = a + rng.uniform(-6, 6, (40, 2))
    colours = rng.integers(0, 255, (40, 3)).astype(np.uint8)
    for line_px in (1, 2):
        ref_rgb, ref_out = dr.trail_reference(rgb.copy(), bg, 0.8, a, b, colours, line_px)
        out = np.empty((20, 30, 3), np.uint8)
        got = rgb.copy()
        dr.trail_kernel(got, bg, 0.8, a, b, colours, line_px, out)
        np.testing.assert_allclose(got, ref_rgb, atol=1e-3)
        np.testing.assert_array_equal(out, ref_out)


def test_trails_follow_particles_by_id_and_fade():
    canvas = dr.TrailCanvas((0.0, 0.0), (1.0, 0.5), max_pixels=100, line_px=1)
    assert (canvas.width, canvas.height) == (100, 50)
    red = np.array([[200, 0, 0], [0, 0, 200]], np.uint8)
    canvas.draw([7, 3], [[0.105, 0.255], [0.505, 0.105]], red, length=10)
    # the particles come back reordered (the simulation sorts them by cell): matched by id
    canvas.draw([3, 7], [[0.505, 0.105], [0.185, 0.255]], red[::-1], length=10)
    img = canvas.image()
    row = img[50 - 1 - 25]  # y = 0.255
    assert np.all(row[10:19, 0] == 200) and np.all(row[10:19, 2] == 0)  # a red line from x 0.1 to 0.18
    assert np.all(img[50 - 1 - 10, 50] == (0, 0, 200))
    for _ in range(10):
        canvas.draw([3, 7], [[0.905, 0.405], [0.905, 0.455]], red[::-1], length=10)
    faded = canvas.image()[50 - 1 - 25, 20]
    assert np.all(faded >= 240)  # 5 % of the ink left after `length` frames


def test_2d_camera_looks_down_on_the_plane_and_3d_up_is_against_gravity():
    v = dr.scene_view(2, (0.0, -0.5), (3.0, 0.5))
    assert v.up == "+y" and v.look_at == (1.5, 0.0, 0.0) and v.position[:2] == (1.5, 0.0) and v.position[2] > 0
    w = dr.scene_view(3, (0, 0, -0.3), (2, 0.5, 0.3), gravity=(1.365, -9.714, 0.0))
    assert w.up == "+y" and w.position[1] > w.look_at[1]


def test_box_outline_and_walls_leave_the_open_faces_out():
    assert dr.box_segments((0, 0), (1, 1)).shape == (4, 2, 3)
    assert dr.box_segments((0, 0, 0), (1, 2, 3)).shape == (12, 2, 3)
    walls = dr.wall_segments((0.0, 0.0), (2.0, 1.0), ("x-", "x+"))  # a channel: the flow crosses x
    assert walls.shape == (2, 2, 3) and np.all(walls[..., 0].min(axis=1) == 0.0)
    assert set(np.round(walls[:, 0, 1], 6)) == {0.0, 1.0}  # the floor and the ceiling
    assert dr.wall_segments((0, 0, 0), (1, 2, 3), ("x-",)).shape == (12, 2, 3)  # 3D: the whole box


def test_euler_angles_round_trip_through_the_obstacles_own_rotation():
    ob = Obstacle.from_mesh(trimesh.creation.box(), 3, 0.5)
    for angles in ((10.0, -20.0, 30.0), (0.0, 0.0, 135.0), (-70.0, 45.0, 5.0)):
        ob.set_pose(rotate_deg=angles)
        np.testing.assert_allclose(dr.rotation_to_euler_xyz(ob.matrix[:3, :3] / ob.scale), angles, atol=1e-9)


def test_float16_conversion_is_numpys_bit_for_bit():
    rng = np.random.default_rng(4)
    x = (rng.normal(size=20000) * 10.0 ** rng.uniform(-9, 6, 20000)).astype(np.float32)
    # the edges: signed zeros, inf, NaN, the largest half, halfway cases, subnormals and underflow
    edges = [0.0, -0.0, np.inf, -np.inf, np.nan, 65504, 65519.99, 65520, 1.0009766, 1.00048828125,
             6.1e-5, 5.96e-8, 2.98e-8, 2.99e-8, 1e-8]
    x = np.concatenate([x, np.array(edges, np.float32)])
    with np.errstate(over="ignore", under="ignore"):
        ref = x.astype(np.float16)
    got = dr.to_float16(x)
    same = (got.view(np.uint16) == ref.view(np.uint16)) | (np.isnan(got) & np.isnan(ref))
    assert same.all()
    assert dr.to_float16(np.ones((5, 3), np.float32)).shape == (5, 3)
