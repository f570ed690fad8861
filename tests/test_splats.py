"""3D smoke and fire as splats, rings as loops (app/viewer/splats.py): the merge keeps the smoke and
the budget, the buffer is viser's layout at a fixed size, the loops are closed and coloured by sense."""

import math

import numpy as np
import pytest
from viser._scene_handles import GaussianSplatHandle

from flowsim_app.viewer.drawing import EDDY_CCW, EDDY_CW, EDDY_FIXED
from flowsim_app.viewer.splats import SPOKES, SplatBuffer, merge_to_budget, opacity, ring_loops

F32 = 2.0**-24  # float32's unit round-off: the splats' amounts are float32


def clouds(rng):
    """Particle sets of awkward shapes: a blob, a line, a sheet, one point, two far clusters."""
    n = 5000
    blob = rng.normal(size=(n, 3)) * [0.3, 1.0, 0.2]
    line = np.outer(rng.uniform(0, 2, n), [1.0, 0.5, 0.0])
    sheet = np.c_[rng.uniform(0, 1, n), rng.uniform(0, 3, n), np.zeros(n)]
    point = np.tile([[0.2, 0.4, 0.6]], (n, 1))
    clusters = np.r_[rng.normal(size=(n // 2, 3)) * 1e-3, 50.0 + rng.normal(size=(n - n // 2, 3)) * 1e-3]
    return {"blob": blob, "line": line, "sheet": sheet, "point": point, "clusters": clusters}


@pytest.mark.parametrize("budget", [1, 7, 100, 1999, 4999])
def test_the_merge_keeps_the_total_and_the_budget(budget):
    rng = np.random.default_rng(1)
    for name, x in clouds(rng).items():
        m = rng.uniform(0.05, 3.0, len(x))
        s = merge_to_budget(x, m, budget, base_size=0.01)
        assert 1 <= len(s.amount) <= budget, name
        assert s.centres.shape == (len(s.amount), 3) and s.size.shape == s.amount.shape
        # the sum over cells is exact in float64; each amount is then rounded once to float32
        assert abs(s.amount.sum(dtype=np.float64) - m.sum()) <= 2 * F32 * m.sum(), name
        assert np.all(s.size >= 0.01 * (1 - F32)), name  # never smaller than a particle
        # every splat lies within the particles' box (a centroid is a convex combination)
        lo, hi = x.min(axis=0), x.max(axis=0)
        slack = 1e-6 * max(float((hi - lo).max()), 1.0)
        assert np.all(s.centres >= lo - slack) and np.all(s.centres <= hi + slack), name


def test_particles_that_fit_are_one_splat_each():
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 1, (300, 3))
    m = rng.uniform(0.1, 1, 300)
    colours = rng.integers(0, 256, (300, 3), dtype=np.uint8)
    s = merge_to_budget(x, m, 300, base_size=0.02, colours=colours)
    np.testing.assert_array_equal(s.centres, x.astype(np.float32))
    np.testing.assert_array_equal(s.amount, m.astype(np.float32))
    np.testing.assert_array_equal(s.colours, colours)
    assert np.all(s.size == np.float32(0.02))


def test_a_merged_splat_sits_at_its_cells_centroid_with_its_spread():
    # two tight pairs 10 m apart and a budget of 2: each pair is one cell
    x = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [10.0, 10.0, 10.0], [10.0, 10.02, 10.0]])
    m = np.array([1.0, 3.0, 2.0, 2.0])
    colours = np.array([[255, 0, 0], [0, 0, 255], [10, 20, 30], [30, 40, 50]], np.uint8)
    s = merge_to_budget(x, m, 2, base_size=0.0, colours=colours)
    order = np.argsort(s.centres[:, 0])
    c, a, size, rgb = s.centres[order], s.amount[order], s.size[order], s.colours[order]
    np.testing.assert_allclose(c, [[0.0075, 0, 0], [10.0, 10.01, 10.0]], atol=1e-6)  # float32 of 10 m: 1e-6
    np.testing.assert_array_equal(a, [4.0, 4.0])
    # the colour weighted by density: (1 x 255, 0, 3 x 255) / 4, rounded
    np.testing.assert_array_equal(rgb, [[64, 0, 191], [20, 30, 40]])
    # a splat's variance covers its particles' spread: mean square distance from the centroid / 3
    spread = (1 * 0.0075**2 + 3 * 0.0025**2) / 4 / 3
    assert size[0] ** 2 >= spread * (1 - 1e-5)


def test_no_density_and_non_finite_particles_draw_nothing():
    x = np.array([[0.0, 0, 0], [1, 1, 1], [np.nan, 0, 0], [2, 2, np.inf]])
    s = merge_to_budget(x, np.array([0.0, 2.0, 5.0, 5.0]), 10)
    np.testing.assert_array_equal(s.centres, [[1, 1, 1]])
    np.testing.assert_array_equal(s.amount, [2.0])


def test_the_buffer_is_vipers_layout_at_a_fixed_size():
    rng = np.random.default_rng(3)
    buf = SplatBuffer(64)
    for k in (40, 64, 3, 0):
        centres = rng.uniform(-2, 2, (k, 3))
        size = rng.uniform(0.01, 0.2, k)
        rgb = rng.integers(0, 256, (k, 3), dtype=np.uint8)
        alpha = rng.uniform(0, 1, k)
        out = buf.fill(centres, size, rgb, alpha)
        assert out.shape == (64, 8) and out.dtype == np.uint32 and out is buf.buffer
        # byte for byte what viser packs for the same K splats (its handle's own packing)
        ref = np.zeros((k, 8), np.uint32)
        cov = np.zeros((k, 3, 3))
        cov[:, [0, 1, 2], [0, 1, 2]] = (size.astype(np.float32) ** 2)[:, None]
        GaussianSplatHandle._pack_centers(ref, centres)
        GaussianSplatHandle._pack_covariances(ref, cov)
        GaussianSplatHandle._pack_rgba(ref, rgbs=rgb, opacities=np.rint(255 * alpha.astype(np.float32))[:, None]
                                       .astype(np.uint8))
        np.testing.assert_array_equal(out[:k], ref)
        # the rest: opacity 0, the browser's shader drops them
        assert np.all(out[k:] == 0)
    with pytest.raises(ValueError, match="exceed"):
        buf.fill(np.zeros((65, 3)), np.zeros(65), np.zeros((65, 3), np.uint8), np.zeros(65))


def test_opacity_grows_with_the_amount_and_composites_as_the_particles_would():
    amount = np.linspace(0, 50, 200)
    a = opacity(amount, np.full(200, 0.03), reference_amount=1.0, reference_size=0.03, reference_opacity=0.2)
    assert a[0] == 0 and np.all(np.diff(a) > 0) and np.all(a < 1)
    # n reference particles in one splat of their size: 1 - (1 - 0.2)^n, as n splats stacked
    for n in (1, 2, 5):
        assert opacity([n], [0.03], 1.0, 0.03, 0.2)[0] == pytest.approx(1 - 0.8**n, rel=1e-6)  # float32
    # the same smoke spread over twice the width: a quarter of the optical depth
    assert opacity([1.0], [0.06], 1.0, 0.03, 0.2)[0] == pytest.approx(1 - 0.8**0.25, rel=1e-6)


def ring(centre, radius, m, clockwise=False):
    theta = 2 * math.pi * np.arange(m) / m * (-1 if clockwise else 1)
    return np.c_[centre[0] + radius * np.cos(theta), centre[1] + radius * np.sin(theta), np.full(m, centre[2])]


def test_ring_loops_are_closed_and_coloured_by_sense():
    # in the plane z = 1 seen with z up: anticlockwise with gamma > 0 travels up (red); the same
    # ring listed clockwise with gamma > 0 travels down (blue); clockwise with gamma < 0, up (red)
    rings = [ring((0, 0, 1), 0.5, 12), ring((2, 0, 1), 0.3, 8, clockwise=True), ring((4, 0, 1), 0.3, 9, clockwise=True),
             ring((6, 0, 1), 0.4, 10)]
    nodes = np.concatenate(rings)
    start = np.cumsum([0] + [len(r) for r in rings])
    gamma = np.array([0.1, 0.1, -0.1, 0.2])
    fixed = np.array([False, False, False, True])
    segs, cols = ring_loops(nodes, start, gamma, fixed)
    loops = sum(len(r) for r in rings)
    assert segs.shape == (loops + SPOKES, 2, 3) and cols.shape == segs.shape and cols.dtype == np.uint8
    for r, first in zip(rings, start[:-1]):
        loop = segs[first:first + len(r)]
        np.testing.assert_array_equal(loop[:, 0], r.astype(np.float32))  # each node starts a segment ...
        np.testing.assert_array_equal(loop[:, 1], np.roll(r, -1, axis=0).astype(np.float32))  # ... ends at the next
    expected = [EDDY_CCW, EDDY_CW, EDDY_CCW, EDDY_FIXED]
    for r, first, colour in zip(rings, start[:-1], expected):
        assert np.all(cols[first:first + len(r)] == colour)
    # the fixed ring's spokes: diameters through its centre (6, 0, 1), black
    spokes = segs[loops:]
    np.testing.assert_allclose(spokes.mean(axis=1), np.tile([6.0, 0.0, 1.0], (SPOKES, 1)), atol=1e-6)
    assert np.all(cols[loops:] == EDDY_FIXED)
    # a ring turned over (up = -z) swaps red and blue
    _, flipped = ring_loops(nodes, start, gamma, fixed, up=(0, 0, -1))
    assert np.all(flipped[:12] == EDDY_CW) and np.all(flipped[12:20] == EDDY_CCW)


def test_a_weak_ring_is_paler_and_no_rings_draw_nothing():
    r = ring((0, 0, 0), 1.0, 16)
    _, strong = ring_loops(r, [0, 16], [1.0], [False], strength=[1.0])
    _, weak = ring_loops(r, [0, 16], [1.0], [False], strength=[0.2])
    assert np.all(weak[0, 0].astype(int) >= strong[0, 0]) and np.any(weak[0, 0] > strong[0, 0])
    segs, cols = ring_loops(np.zeros((0, 3)), [0], [], [])
    assert segs.shape == (0, 2, 3) and cols.shape == (0, 2, 3)
