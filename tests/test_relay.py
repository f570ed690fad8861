"""relay_water: the water re-laid at a new spacing keeps its volume and momentum (flowsim_core/relay.py)."""

import numpy as np
import pytest

from flowsim_core.domain import Domain
from flowsim_core.relay import MIN_PARTICLES, RelayRefused, relaid_count, relay_water
from flowsim_core.water import WaterParams, WaterState, init_water

H0 = 0.02
STEP = 2 ** 0.25  # the auto quality's ladder moves the spacing by this factor a rung


def water(dim, velocity=None, spacing=H0):
    """A block of water 0.3 m (x) by 0.2 m (y) (by 0.1 m in z) in a 1 m box, on its rest lattice."""
    upper = [0.4, 0.3, 0.15][:dim]
    table = {"spacing": spacing, "radius": 1.65 * spacing, "alpha": 1.0, "dt": 1e-3, "budget": 1_000_000,
             "block": [{"lower": [0.1, 0.1, 0.05][:dim], "upper": upper}]}
    params = WaterParams.from_table(table, dim)
    state = init_water(params)
    if velocity is not None:
        state.velocities = np.ascontiguousarray(velocity(state.positions))
    domain = Domain.from_table({"lower": [0.0] * dim, "upper": [1.0] * dim}, dim)
    return state, params, domain


def swirl(x):
    """A velocity field that varies everywhere: a shear, a rotation and a ripple."""
    v = np.zeros_like(x)
    v[:, 0] = 0.5 + 2.0 * (x[:, 1] - 0.2)
    v[:, 1] = -1.5 * (x[:, 0] - 0.25) + 0.1 * np.sin(40 * x[:, 0])
    if x.shape[1] == 3:
        v[:, 2] = 0.3 * np.cos(30 * x[:, 1])
    return v


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("factor", [STEP, 1 / STEP, 1.5, 1 / 1.5])
def test_volume_and_momentum_are_kept(dim, factor):
    state, params, domain = water(dim, swirl)
    h1 = H0 * factor
    out = relay_water(state, params, h1, domain)
    volume_old, volume_new = state.count * H0**dim, out.count * h1**dim
    # the count is an integer: the volume is kept to the rounding of one particle's volume
    assert abs(volume_new - volume_old) <= 0.5 * h1**dim * (1 + 1e-9)
    p_old = state.velocities.sum(axis=0) * H0**dim
    p_new = out.velocities.sum(axis=0) * h1**dim
    scale = np.abs(state.velocities).sum() * H0**dim
    # the uniform shift makes the momentum exact; what is left is the sums' round-off (N eps)
    np.testing.assert_allclose(p_new, p_old, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("factor", [STEP, 1 / STEP])
def test_count_scales_and_the_water_stays_where_it_was(dim, factor):
    state, params, domain = water(dim)
    h1 = H0 * factor
    out = relay_water(state, params, h1, domain)
    assert out.count == round(state.count * factor ** -dim) == relaid_count(state.count, H0, h1, dim)
    # the new lattice fills the balls of radius max(h0, h1) round the old particles, and the trim
    # keeps those nearest the water: no new particle lies farther than that from the old body
    reach = max(H0, h1)
    assert np.all(out.positions.min(axis=0) >= state.positions.min(axis=0) - reach)
    assert np.all(out.positions.max(axis=0) <= state.positions.max(axis=0) + reach)
    # and the body's centre stays put to within a new spacing (the lattice's offset and the trim)
    np.testing.assert_allclose(out.positions.mean(axis=0), state.positions.mean(axis=0), atol=h1)
    # ids: unique, new, after the old ones; the ledger says the old ones left and the new ones came
    assert len(np.unique(out.ids)) == out.count and out.ids.min() >= state.next_id
    assert out.emitted - out.removed == out.count
    assert np.all(out.fill == 1.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_water_at_rest_stays_at_rest(dim):
    state, params, domain = water(dim)
    out = relay_water(state, params, H0 / STEP, domain)
    assert np.all(out.velocities == 0.0)  # every mean is of zeros and the momentum to keep is zero


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("factor", [STEP, 1 / STEP])
def test_a_uniform_flow_is_reproduced(dim, factor):
    u = np.array([0.7, -0.2, 0.4][:dim])
    state, params, domain = water(dim, lambda x: np.broadcast_to(u, x.shape).copy())
    h1 = H0 * factor
    out = relay_water(state, params, h1, domain)
    ratio = state.count * H0**dim / (out.count * h1**dim)
    # every weighted mean is u; the momentum's shift scales it by V_old / V_new, which the
    # count's rounding keeps within 1 / (2 N_new) of 1
    assert abs(ratio - 1) <= 0.5 / out.count * (1 + 1e-9)
    np.testing.assert_allclose(out.velocities, np.broadcast_to(u * ratio, out.velocities.shape), rtol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_shear_is_reproduced_inside_the_water(dim):
    slope = 2.0  # 1/s: v_x = slope * y
    state, params, domain = water(dim, lambda x: np.stack([slope * x[:, 1]] + [0 * x[:, 0]] * (x.shape[1] - 1), 1))
    out = relay_water(state, params, H0 / STEP, domain)
    reach = max(params.radius, H0)
    lo, hi = state.positions.min(axis=0) + reach, state.positions.max(axis=0) - reach
    inner = np.all((out.positions > lo) & (out.positions < hi), axis=1)
    assert inner.sum() > 50
    # inside, each mean is over a ball of old lattice points round the new one: its weighted centre
    # is off the new point by less than half an old spacing, so v_x by less than slope h0 / 2
    error = np.abs(out.velocities[inner, 0] - slope * out.positions[inner, 1])
    assert error.max() < slope * H0 / 2


def test_too_few_particles_is_refused():
    state, params, domain = water(2)
    few = WaterState(state.positions[: MIN_PARTICLES - 1].copy(), state.velocities[: MIN_PARTICLES - 1].copy(),
                     state.ids[: MIN_PARTICLES - 1].copy(), state.fill[: MIN_PARTICLES - 1].copy(), np.zeros(0))
    with pytest.raises(RelayRefused, match="too few"):
        relay_water(few, params, H0 / STEP, domain)


def test_water_compressed_past_its_lattice_is_refused():
    # a block laid at h0 / 2 but said to be at h0: it holds four times the area it covers, which
    # no lattice of h0 within twice the ball radius round it can hold
    _, params, domain = water(2)
    grid = np.stack(np.meshgrid(np.arange(20), np.arange(20), indexing="ij"), -1).reshape(-1, 2) * (H0 / 2) + 0.3
    squeezed = WaterState(grid.astype(float), np.zeros(grid.shape), np.arange(len(grid)), np.ones(len(grid)),
                          np.zeros(0))
    with pytest.raises(RelayRefused, match="compressed"):
        relay_water(squeezed, params, H0, domain)


def test_the_old_state_is_left_as_it_was():
    state, params, domain = water(3, swirl)
    before = state.copy()
    relay_water(state, params, H0 * STEP, domain)
    for name in WaterState.ROWS:
        np.testing.assert_array_equal(getattr(state, name), getattr(before, name))
