import numpy as np
import pytest

from flowsim_core.neighbours import (
    CellGrid,
    brute_force_neighbour_sets,
    count_neighbours,
    inverse_square_sums,
    neighbour_sets,
)


def _cloud(dim, n, seed, radius):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, (n, dim))
    # particles exactly on cell faces (multiples of the radius, the grid's cell side) and far outside
    # any domain one might draw round the rest
    x[: n // 10] = np.round(x[: n // 10] / radius) * radius
    x[n // 10 : n // 10 + 5] *= 40.0
    return x


@pytest.mark.parametrize("dim", [2, 3])
def test_grid_neighbours_equal_brute_force(dim):
    radius = 0.15
    x = _cloud(dim, 800, seed=dim, radius=radius)
    assert neighbour_sets(x, radius) == brute_force_neighbour_sets(x, radius)


@pytest.mark.parametrize("dim", [2, 3])
def test_count_kernel_equals_brute_force(dim):
    radius = 0.2
    x = _cloud(dim, 600, seed=10 + dim, radius=radius)
    grid = CellGrid.build(x, radius)
    xs = np.ascontiguousarray(x[grid.order])
    out = np.empty(len(x), dtype=np.int64)
    count_neighbours(xs, grid.cell_start, grid.origin, grid.dims, 1.0 / grid.cell_size, radius, out)
    expected = np.array([len(s) for s in brute_force_neighbour_sets(xs, radius)])
    np.testing.assert_array_equal(out, expected)


def test_grid_grows_cells_instead_of_dropping_particles():
    # two clusters 1e4 radii apart: a grid of radius-sized cells would need 1e8 cells
    x = np.concatenate([np.random.default_rng(0).uniform(0, 1, (50, 3)), [[1e3, 1e3, 1e3]]])
    grid = CellGrid.build(x, 0.1, max_cells=10_000)
    assert grid.cell_size > 0.1 and np.prod(grid.dims) <= 10_000
    assert sorted(grid.order.tolist()) == list(range(len(x)))
    assert neighbour_sets(x, 0.1) == brute_force_neighbour_sets(x, 0.1)


def test_nan_positions_are_refused():
    x = np.zeros((4, 2))
    x[2, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        CellGrid.build(x, 0.1)


def test_inverse_square_sums_match_formula():
    # a triple on a line: the middle particle is pushed equally both ways, the ends outward by 1/r^2
    x = np.array([[0.0, 0.0], [0.1, 0.0], [0.3, 0.0]])
    grid = CellGrid.build(x, 1.0)
    xs = np.ascontiguousarray(x[grid.order])
    ids = grid.order.copy()
    vec = np.zeros_like(xs)
    mag = np.zeros(len(xs))
    inverse_square_sums(xs, ids, grid, 1.0, 1e-6, vec, mag)
    back = np.empty_like(vec)
    back[grid.order] = vec
    expected = [-(1 / 0.1**2 + 1 / 0.3**2), 1 / 0.1**2 - 1 / 0.2**2, 1 / 0.2**2 + 1 / 0.3**2]
    np.testing.assert_allclose(back[:, 0], expected, rtol=1e-12)
    np.testing.assert_allclose(back[:, 1], 0.0, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_max_block_count_is_the_fullest_block(dim):
    """The gather buffers' capacity, against summing the 3^D shifted copies of the count array."""
    radius = 0.15
    x = _cloud(dim, 600, seed=10 + dim, radius=radius) ** 2  # squared: crowded near the origin
    grid = CellGrid.build(x, radius)
    counts = np.diff(grid.cell_start).reshape(grid.dims[::-1])[0 if dim == 2 else slice(None)]
    padded = np.pad(counts, 1)
    blocks = sum(padded[tuple(slice(o, o + n) for o, n in zip(offset, counts.shape))]
                 for offset in np.ndindex(*(3,) * dim))
    assert grid.max_block_count() == blocks.max() > 10


def test_positions_too_far_apart_to_bin_are_refused_by_name():
    # finite positions whose extent overflows (or whose extent / R does): the old growth loop cast
    # inf to int64 and built a grid of negative size; now it refuses, and every other span bins
    for pts, radius in ((np.array([[-1e308, 0.0], [1e308, 0.0]]), 0.05), (np.array([[0.0, 0.0], [1e300, 0.0]]), 1e-300)):
        with pytest.raises(ValueError, match="too far to bin"):
            CellGrid.build(pts, radius)
    grid = CellGrid.build(np.array([[0.0, 0.0], [1e300, 0.0]]), 0.05)  # wide, but binnable: cells grow
    assert int(np.prod(grid.dims)) <= 4096 and grid.cell_size >= 0.05
