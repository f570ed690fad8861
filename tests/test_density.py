"""Density image: mass-conserving splat, its numpy reference, determinism, colormaps."""

import numba
import numpy as np
import pytest

from flowsim_core.density import DensityParams, colormap, ramp_table, render, splat, splat_reference
from flowsim_core.params import ParamError

LO, HI = (0.0, 0.0), (2.0, 1.0)
SHAPE = (64, 128)  # square pixels of 1/64 m
PIXEL_AREA = (2.0 / 128) * (1.0 / 64)


def particles(n, seed=0, margin=0.1):
    rng = np.random.default_rng(seed)
    x = np.stack([rng.uniform(margin, 2.0 - margin, n), rng.uniform(margin, 1.0 - margin, n)], axis=1)
    return x, rng.uniform(0.1, 2.0, n)


@pytest.mark.parametrize("h", [1.0, 1.7, 2.0, 4.5])
def test_splat_conserves_mass_for_particles_away_from_the_edges(h):
    x, a = particles(5000, margin=0.1)  # 0.1 m = 6.4 px from the edges, more than any footprint here
    img = splat(x, a, LO, HI, SHAPE, h)
    # tolerance: each particle's weights are normalised over its footprint, so only the float sums
    # of ~5000 * 100 terms differ: 1e-12 relative
    assert img.sum() * PIXEL_AREA == pytest.approx(a.sum(), rel=1e-12)
    assert img.min() >= 0.0


@pytest.mark.parametrize("h", [1.5, 2.0])  # 2.0 has its own 4 x 4 path inside the image
def test_splat_equals_its_numpy_reference_even_at_the_edges(h):
    x, a = particles(300, seed=1, margin=-0.02)  # some footprints, and some particles, off the image
    px_per_m = SHAPE[1] / (HI[0] - LO[0])
    x[:20] = (np.round(x[:20] * px_per_m - 0.5) + 0.5) / px_per_m  # exactly on pixel centres
    got = splat(x, a, LO, HI, SHAPE, h)
    ref = splat_reference(x, a, LO, HI, SHAPE, h)
    # tolerance: the kernel adds chunk buffers in another order than the reference: round-off only
    assert np.allclose(got, ref, rtol=0, atol=1e-12 * ref.max())
    assert got.sum() * PIXEL_AREA < a.sum()  # what falls off the image is lost, not folded back


def test_a_particle_is_a_smooth_centred_blob():
    img = splat(np.array([[1.0, 0.5]]), np.array([1.0]), LO, HI, SHAPE, 3.0)
    # the point (1.0, 0.5) is a pixel corner: the four pixels around it hold the same, the maximum
    j, i = 32, 64  # rows counted from the top
    corner = img[j - 1:j + 1, i - 1:i + 1]
    assert np.allclose(corner, corner[0, 0], rtol=1e-12) and corner[0, 0] == img.max()
    assert np.count_nonzero(img) == 36  # support radius 3 px: 6 x 6 pixel centres inside it
    assert np.allclose(img, img[::-1, ::-1], rtol=1e-12)  # symmetric


def test_splat_is_the_same_whatever_the_thread_count_and_particle_order():
    x, a = particles(20000, seed=2)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = splat(x, a, LO, HI, SHAPE, 2.0)
        numba.set_num_threads(old)
        many = splat(x, a, LO, HI, SHAPE, 2.0)
    finally:
        numba.set_num_threads(old)
    assert np.array_equal(one, many)  # fixed chunks, summed in chunk order
    order = np.lexsort((x[:, 0], x[:, 1]))
    sorted_ = splat(x[order], a[order], LO, HI, SHAPE, 2.0)
    assert np.allclose(sorted_, many, rtol=0, atol=1e-12 * many.max())  # another order: round-off only


def test_image_rows_run_from_the_top():
    img = splat(np.array([[0.5, 0.9]]), np.array([1.0]), LO, HI, SHAPE, 1.5)
    rows = np.nonzero(img.sum(axis=1))[0]
    assert rows.max() < 16  # y = 0.9 m is near the top: the first rows


def test_colormap_sky_runs_from_the_sky_to_opaque_smoke_monotonically():
    lut = ramp_table("sky")
    assert tuple(lut[0]) == (135, 184, 230) and tuple(lut[-1]) == (246, 246, 246)
    lum = lut.astype(float) @ [0.2126, 0.7152, 0.0722]
    assert np.all(np.diff(lum) >= -0.8)  # monotone up to the uint8 rounding of each channel
    img = np.array([[0.0, 0.5, 1.0, 7.0, -1.0]])
    rgb = colormap(img, vmax=1.0)
    assert rgb.shape == (1, 5, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0, 0]) == tuple(lut[0]) and tuple(rgb[0, 3]) == tuple(lut[-1]) and tuple(rgb[0, 4]) == tuple(lut[0])


def test_colormap_grey_is_uniform_in_lightness():
    lut = ramp_table("grey")
    assert tuple(lut[0]) == (0, 0, 0) and tuple(lut[-1]) == (255, 255, 255)
    mid = lut[len(lut) // 2, 0]
    assert abs(int(mid) - 119) <= 1  # L* = 50 is sRGB 119 (not 128: sRGB is not uniform in L*)


def test_render_uses_square_pixels_and_params():
    p = DensityParams.from_table({"resolution": 100, "kernel_px": 1.5, "ramp": "grey"})
    assert p.shape(LO, HI) == (50, 100)
    x, a = particles(100)
    image, rgb = render(x, a, LO, HI, p)
    assert image.shape == (50, 100) and rgb.shape == (50, 100, 3)
    with pytest.raises(ParamError):
        DensityParams.from_table({"ramp": "rainbow"})
    with pytest.raises(ParamError):
        colormap(image, 0.0)


def test_the_3d_grid_keeps_the_smoke_inside_the_box_and_equals_its_numpy_twin():
    from flowsim_core.density import grid_3d, grid_3d_reference, grid_shape

    rng = np.random.default_rng(3)
    lo, hi = np.array([0.0, 0.0, -1.0]), np.array([4.0, 3.0, 1.0])
    x = lo - 0.2 + rng.random((5000, 3)) * (hi - lo + 0.4)  # some outside the box
    a = rng.random(5000)
    grid = grid_3d(x, a, lo, hi, 32)
    assert grid.shape == grid_shape(lo, hi, 32) == (16, 24, 32)
    inside = np.all((x >= lo) & (x <= hi), axis=1)
    cell_volume = float(np.prod((hi - lo) / np.array(grid.shape[::-1])))
    # conservation: the trilinear weights of a particle sum to 1 (edge weights folded in), so the
    # grid holds the smoke inside the box to summation round-off
    assert grid.sum() * cell_volume == pytest.approx(a[inside].sum(), rel=1e-12)
    assert np.allclose(grid, grid_3d_reference(x, a, lo, hi, 32), rtol=0, atol=1e-12 * grid.max())
    # a particle at a cell's centre lies wholly in that cell
    centre = lo + (np.array([5, 7, 3]) + 0.5) * (hi - lo) / np.array(grid.shape[::-1])
    one = grid_3d(centre[None], np.ones(1), lo, hi, 32)
    assert one[3, 7, 5] * cell_volume == pytest.approx(1.0) and np.count_nonzero(one) == 1
