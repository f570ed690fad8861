"""The filament field of vortex rings: closed-form segments against quadrature, the numba kernels against
the numpy reference, exact divergence-freedom with the per-ring taper, the thin-ring speed and the
centre speed, the binning, and bad input."""

import math

import numba
import numpy as np
import pytest

from flowsim_core import ring_field
from flowsim_core.params import ParamError
from flowsim_core.ring_field import (
    FAR_BLEND,
    FAR_FROM,
    build_ring_field,
    field_velocity,
    field_velocity_serial,
    ring_nodes,
    ring_velocity_reference,
    segment_terms_reference,
    thin_ring_speed,
)

WIND = np.array([0.3, -0.1, 0.05])


def wobbly_rings(seed=0, n_rings=4, cutoff=3.0):
    """Rings of different sizes, node counts, orientations and signs, their nodes jittered off the
    circle (a polygon that is not regular), each with reach = `cutoff` radii (3: short of the far
    model, which begins FAR_FROM sizes out; 6: with it)."""
    rng = np.random.default_rng(seed)
    nodes, start, gamma, delta, reach = [], [0], [], [], []
    for _ in range(n_rings):
        radius = rng.uniform(0.1, 0.3)
        m = int(rng.integers(12, 40))
        y = ring_nodes(rng.uniform(-0.3, 0.3, 3), rng.normal(size=3), radius, m)
        y += rng.normal(scale=0.1 * radius, size=y.shape)
        nodes.append(y)
        start.append(start[-1] + m)
        gamma.append(rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.3))
        delta.append(radius * rng.uniform(0.05, 0.2))
        reach.append(cutoff * radius)
    return np.concatenate(nodes), np.array(start), np.array(gamma), np.array(delta), np.array(reach)


def shell_points(nodes, start, reach, rng, per_ring=60):
    """Points of every kind for each ring: near its filament (within a few core radii), in its taper
    shell (reach/2 .. reach from its centroid), just beyond its reach, and across the far model's
    blend (FAR_BLEND .. FAR_FROM sizes and a little either side)."""
    pts = []
    for r in range(len(start) - 1):
        y = nodes[start[r]:start[r + 1]]
        c = y.mean(axis=0)
        size = np.max(np.linalg.norm(y - c, axis=1))
        k = rng.integers(0, len(y), per_ring)
        pts.append(y[k] + rng.normal(scale=0.01, size=(per_ring, 3)))
        d = rng.normal(size=(3 * per_ring, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        rad = np.concatenate([reach[r] * rng.uniform(0.5, 1.0, per_ring), reach[r] * rng.uniform(1.0, 1.3, per_ring),
                              size * rng.uniform(FAR_BLEND - 0.3, FAR_FROM + 0.3, per_ring)])
        pts.append(c + rad[:, None] * d)
    return np.concatenate(pts)


def speed_scale(gamma, delta, n_nodes):
    """An upper bound of any sum of segment terms: each segment adds at most |Gamma| / (4 pi delta) x 2
    (an infinite straight RM line peaks at Gamma / (4 pi delta)), times the node count."""
    return n_nodes * float(np.max(np.abs(gamma) / (2.0 * math.pi * delta)))


@pytest.mark.parametrize("cutoff", [3.0, 6.0])
def test_kernel_equals_numpy_reference(cutoff):
    nodes, start, gamma, delta, reach = wobbly_rings(cutoff=cutoff)
    rng = np.random.default_rng(3)
    pts = np.concatenate([shell_points(nodes, start, reach, rng), rng.uniform(-2.0, 2.0, (200, 3))])
    field = build_ring_field(nodes, start, gamma, delta, reach, WIND)
    got = field.velocity(pts)
    want = ring_velocity_reference(pts, nodes, start, gamma, delta, reach, WIND)
    # the two sum the same terms in a different order: round-off of a few ulps of the largest term,
    # times the number of terms
    assert np.max(np.abs(got - want)) <= 1e-15 * speed_scale(gamma, delta, len(nodes))
    assert np.max(np.linalg.norm(want - WIND, axis=1)) > 0.1  # the points do see the rings
    # the parallel kernel and the calling thread's twin give the same bytes
    many = np.repeat(pts, 10, axis=0)
    out_par = np.empty_like(many)
    out_ser = np.empty_like(many)
    field_velocity(many, *field.kernel_args(), out_par)
    field_velocity_serial(many, *field.kernel_args(), out_ser)
    assert np.array_equal(out_par, out_ser)


def test_segment_table_is_the_rings_segments():
    nodes, start, gamma, delta, reach = wobbly_rings(seed=2, n_rings=3)
    field = build_ring_field(nodes, start, gamma, delta, reach, WIND)
    seg = field.segments
    ends = np.concatenate([np.roll(nodes[start[r]:start[r + 1]], -1, axis=0) for r in range(len(gamma))])
    r0 = ends - nodes
    length = np.linalg.norm(r0, axis=1)
    assert seg.shape == (12, len(nodes)) and seg.flags.c_contiguous
    # the ends and r0 are the nodes' own values and their difference (bytes); the derived rows are
    # one rounding from their formula
    assert np.array_equal(seg[0:3], nodes.T) and np.array_equal(seg[3:6], ends.T) and np.array_equal(seg[6:9], r0.T)
    per_node_delta2 = np.repeat(delta**2, np.diff(start))
    assert np.allclose(seg[9], per_node_delta2 * length**2, rtol=1e-15, atol=0.0)
    assert np.allclose(seg[10], length, rtol=1e-15, atol=0.0)
    assert np.allclose(seg[11], 1.0 / length, rtol=1e-15, atol=0.0)


def test_a_zero_length_segment_adds_nothing():
    nodes, start, gamma, delta, reach = one_ring(m=24)
    doubled = np.insert(nodes, 5, nodes[5], axis=0)  # node 5 twice: segment 5 -> 5 has length 0
    rng = np.random.default_rng(9)
    pts = shell_points(nodes, start, reach, rng, per_ring=100)
    plain = build_ring_field(nodes, start, gamma, delta, reach, WIND)
    twice = build_ring_field(doubled, [0, 25], gamma, delta, reach, WIND)
    assert twice.segments[9, 5] == 1.0 and twice.segments[11, 5] == 0.0  # its terms vanish by the table
    u = twice.velocity(pts)
    assert np.all(np.isfinite(u))
    # the same segments but one of length 0 (and the centroid moved by the repeated node, which the
    # reference takes the same way): round-off of the sum, as the kernel test
    want = ring_velocity_reference(pts, doubled, [0, 25], gamma, delta, reach, WIND)
    assert np.max(np.abs(u - want)) <= 1e-15 * speed_scale(gamma, delta, 25)
    # where neither centroid's taper reaches, the ring with the doubled node is the plain ring
    near = np.all([np.linalg.norm(pts - y.mean(axis=0), axis=1) < 0.5 * reach[0] for y in (nodes, doubled)], axis=0)
    assert near.sum() > 50
    assert np.max(np.abs(u[near] - plain.velocity(pts[near]))) <= 1e-15 * speed_scale(gamma, delta, 25)


def test_shell_on_the_filament_of_a_coarse_ring():
    # a pentagon whose taper shell (reach/2 = 0.8 R) holds its own filament: there some segments'
    # asinh sums reach ln 2 (log1p of 1 or more, which the shell's SIMD log1p takes by halvings),
    # and points close to its segments of 11.8 delta reach CLOSE_W (summed again on one lane)
    radius, m = 0.2, 5
    nodes, start, gamma, delta, reach = one_ring(m=m, radius=radius, delta=0.02, reach=1.6 * radius)
    rng = np.random.default_rng(13)
    b = np.roll(nodes, -1, axis=0)
    pts = np.concatenate([nodes[rng.integers(0, m, 300)] + rng.normal(scale=0.05, size=(300, 3)),
                          shell_points(nodes, start, reach, rng, per_ring=300),
                          (0.5 * (nodes + b))[rng.integers(0, m, 50)] + rng.normal(scale=0.1 * delta[0], size=(50, 3))])
    _, pot = segment_terms_reference(pts, nodes, b, delta[0] ** 2)
    asinh_sum = np.linalg.norm(pot, axis=2)  # |r0 / L| asinh sum
    centre_d = np.linalg.norm(pts - nodes.mean(axis=0), axis=1)
    in_shell = (centre_d > 0.5 * reach[0]) & (centre_d < reach[0])
    assert np.sum(in_shell & np.any(asinh_sum >= math.log(2.0), axis=1)) > 50  # both cases are exercised
    assert np.sum(in_shell & np.any(asinh_sum >= math.log1p(ring_field.CLOSE_W), axis=1)) > 5
    field = build_ring_field(nodes, start, gamma, delta, reach, WIND)
    want = ring_velocity_reference(pts, nodes, start, gamma, delta, reach, WIND)
    assert np.max(np.abs(field.velocity(pts) - want)) <= 1e-15 * speed_scale(gamma, delta, m)  # as the kernel test


@numba.njit
def _log1p_lanes_many(w, out):
    for i in range(w.shape[0]):
        out[i] = ring_field.log1p_lanes(w[i])


def test_simd_log1p_is_libms_to_one_ulp():
    rng = np.random.default_rng(14)
    # where its reductions switch: each halving (1 + w = 2^k) and fdlibm's step at sqrt(2) 2^k
    edges = np.concatenate([2.0 ** np.arange(1, ring_field.LOG1P_HALVINGS + 2),
                            math.sqrt(2.0) * 2.0 ** np.arange(0, ring_field.LOG1P_HALVINGS + 1)]) - 1.0
    w = np.concatenate([rng.random(200_000), rng.uniform(1.0, ring_field.LOG1P_BELOW, 200_000),
                        10.0 ** rng.uniform(-300.0, 0.0, 20_000),
                        (edges[:, None] + np.linspace(-1e-12, 1e-12, 2001)).ravel(),
                        [0.0, 1e-17, np.nextafter(1.0, 0.0), 1.0, np.nextafter(ring_field.LOG1P_BELOW, 0.0)]])
    w = w[w < ring_field.LOG1P_BELOW]
    got = np.empty_like(w)
    _log1p_lanes_many(w, got)
    want = np.log1p(w)
    # fdlibm's algorithm is within 1 ulp of the true value, as libm's log1p: they differ by at most 1 ulp
    assert np.max(np.abs(got - want) / np.spacing(want)) <= 1.0
    tiny = w < 1e-17  # log1p(w) rounds to w itself
    assert np.all(got[tiny] == w[tiny]) and tiny.sum() > 1000


@numba.njit
def _atanh_series_many(x, out):
    for i in range(x.shape[0]):
        out[i] = ring_field.atanh_series(x[i])


@numba.njit
def _atanh_series_short_many(x, out):
    for i in range(x.shape[0]):
        out[i] = ring_field.atanh_series_short(x[i])


# the full series' truncation is under 2^-53 of the sum on [0, 0.5], the short one's (12 terms) under
# 0.2^24 / 25 on [0, 0.2], far below an ulp; Estrin's tree of positive terms and numpy's atanh and
# division round by a few ulps between them (measured: 3)
@pytest.mark.parametrize("series, below, samples", [(_atanh_series_many, ring_field.ATANH_BELOW, 200_001),
                                                    (_atanh_series_short_many, ring_field.ATANH_SHORT_BELOW, 100_001)],
                         ids=["full", "short"])
def test_atanh_series_is_atanh_over_its_range(series, below, samples):
    z = np.concatenate([np.linspace(0.0, below, samples), 10.0 ** np.linspace(-150, -1, 1000)])
    got = np.empty_like(z)
    series(z * z, got)
    want = np.arctanh(z) / np.where(z > 0.0, z, 1.0)
    want[z == 0.0] = 1.0
    assert np.max(np.abs(got - want) / np.spacing(want)) <= 4.0


def test_the_short_series_is_taken_only_where_every_segment_is_within_its_bound():
    # the bench's ring (32 nodes, delta = 0.2 R, cutoff 4 sizes): its whole shell is past the short
    # series' radius; chimney-3d's (12 nodes, delta = R / 2, cutoff 2: the shell begins on its nodes)
    # has none of its shell there
    radius = 0.2
    for m, core, cutoff, whole in ((32, 0.2, 4.0, True), (12, 0.5, 2.0, False)):
        nodes, start, gamma, delta, reach = one_ring(m=m, radius=radius, delta=core * radius, reach=cutoff * radius)
        field = build_ring_field(nodes, start, gamma, delta, reach, WIND)
        pts = shell_points(nodes, start, reach, np.random.default_rng(17), per_ring=400)
        centre_d2 = np.sum((pts - field.ring_data[0, :3]) ** 2, axis=1)
        short = centre_d2 >= field.ring_data[0, 14]
        in_shell = (centre_d2 > 0.25 * reach[0] ** 2) & (centre_d2 < reach[0] ** 2)
        assert np.all(short[in_shell]) if whole else not np.any(short[in_shell])
        sums = (np.linalg.norm(pts[:, None] - nodes[None], axis=2) ** 2 + delta[0] ** 2) ** 0.5
        lengths = np.linalg.norm(np.roll(nodes, -1, axis=0) - nodes, axis=1)
        z = (lengths[None] / (sums + np.roll(sums, -1, axis=1))).max(axis=1)
        # the radius is a bound from the ring's size: wherever it says short, every z is within it
        assert np.all(z[short] <= ring_field.ATANH_SHORT_BELOW)
        if whole:
            _, pot = segment_terms_reference(pts[short], nodes, np.roll(nodes, -1, axis=0), delta[0] ** 2)
            got = np.array([ring_field.ring_velocity_potential_short(*p, field.segments, 0, m, delta[0] ** 2)[3:]
                            for p in pts[short]])
            # as the kernel test below: each term to a few ulps, relative to the terms' sizes
            assert np.max(np.abs(got - pot.sum(axis=1)) / np.abs(pot).sum(axis=1)) <= 1e-15


def test_shell_kernel_potential_equals_the_reference_terms():
    # the potential the taper uses (the kernel's log1p in SIMD lanes, compiled inside the kernel's
    # reassociating loop) against the reference's one asinh per segment
    nodes, start, gamma, delta, reach = wobbly_rings(seed=5, n_rings=1)
    rng = np.random.default_rng(15)
    pts = shell_points(nodes, start, reach, rng, per_ring=200)
    table = build_ring_field(nodes, start, gamma, delta, reach, WIND).segments
    _, pot = segment_terms_reference(pts, nodes, np.roll(nodes, -1, axis=0), delta[0] ** 2)
    want = pot.sum(axis=1)
    got = np.array([ring_field.ring_velocity_potential(*p, table, 0, len(nodes), delta[0] ** 2)[3:] for p in pts])
    # each term to a few ulps; the sum's round-off is relative to the terms' sizes, not to the sum
    # (they cancel to the ring's dipole)
    assert np.max(np.abs(got - want) / np.abs(pot).sum(axis=1)) <= 1e-15


def test_shell_potential_by_series_and_past_it():
    # a 12-node ring (the 3D scenes' count) at cutoff 2, as chimney-3d's: its shell begins a size out,
    # where some segments' z = L / (R1 + R2) lie just under the series' bound (summed by the series) and
    # some past it (by log1p: a thinner core than the scenes', 2 delta apart); both against the
    # reference's one asinh per segment
    radius, m = 0.2, 12
    nodes, start, gamma, delta, reach = one_ring(m=m, radius=radius, delta=0.05, reach=2.0 * radius)
    rng = np.random.default_rng(16)
    pts = shell_points(nodes, start, reach, rng, per_ring=400)
    b = np.roll(nodes, -1, axis=0)
    lengths = np.linalg.norm(b - nodes, axis=1)
    sums = (np.linalg.norm(pts[:, None] - nodes[None], axis=2) ** 2 + delta[0] ** 2) ** 0.5
    z = (lengths[None] / (sums + np.roll(sums, -1, axis=1))).max(axis=1)
    centre_d = np.linalg.norm(pts - nodes.mean(axis=0), axis=1)
    in_shell = (centre_d > 0.5 * reach[0]) & (centre_d < reach[0])
    pts = pts[in_shell]
    z = z[in_shell]
    assert np.sum((z > 0.8 * ring_field.ATANH_BELOW) & (z <= ring_field.ATANH_BELOW)) > 20
    assert np.sum(z > ring_field.ATANH_BELOW) > 20
    table = build_ring_field(nodes, start, gamma, delta, reach, WIND).segments
    _, pot = segment_terms_reference(pts, nodes, b, delta[0] ** 2)
    got = np.array([ring_field.ring_velocity_potential(*p, table, 0, m, delta[0] ** 2)[3:] for p in pts])
    # as the kernel test: each term to a few ulps, relative to the terms' sizes
    assert np.max(np.abs(got - pot.sum(axis=1)) / np.abs(pot).sum(axis=1)) <= 1e-15


def gauss_legendre_segment(points, a, b, delta, panels=400, order=16):
    """u and A of the RM integral along a -> b per unit Gamma/(4 pi), by composite Gauss-Legendre."""
    s, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, 1.0, panels + 1)
    t = (0.5 * (edges[:-1, None] + edges[1:, None]) + 0.5 * (edges[1:, None] - edges[:-1, None]) * s[None, :]).ravel()
    wt = (0.5 * (edges[1:, None] - edges[:-1, None]) * w[None, :]).ravel()
    dl = b - a
    y = a[None, :] + t[:, None] * dl[None, :]  # (Q, 3)
    diff = points[:, None, :] - y[None, :, :]
    den = np.sum(diff * diff, axis=2) + delta**2
    u = np.einsum("q,pqk->pk", wt, np.cross(dl[None, None, :], diff) / den[..., None] ** 1.5)
    pot = np.einsum("q,pq->p", wt, 1.0 / np.sqrt(den))[:, None] * dl[None, :]
    return u, pot


def test_closed_form_segment_against_quadrature():
    a = np.array([0.1, -0.2, 0.05])
    b = np.array([0.5, 0.1, -0.15])
    delta = 0.02
    rng = np.random.default_rng(5)
    mid = 0.5 * (a + b)
    pts = np.concatenate([
        mid + rng.normal(scale=0.03, size=(20, 3)),  # near the segment, some inside its core
        a + 0.3 * (a - b) + rng.normal(scale=0.05, size=(10, 3)),  # beyond the end a
        b + 0.3 * (b - a) + rng.normal(scale=0.05, size=(10, 3)),  # beyond the end b
        mid + rng.normal(scale=3.0, size=(10, 3)),  # far away
        (a + 0.3 * (b - a))[None, :],  # on the segment itself: u = 0
    ])
    u, pot = segment_terms_reference(pts, a[None, :], b[None, :], delta**2)
    uq, potq = gauss_legendre_segment(pts, a, b, delta)
    # 400 panels of 16 points over a peak of width delta = 1/25 of the segment: the quadrature is
    # exact to round-off; the tolerance is round-off relative to each point's value
    assert np.allclose(u[:, 0], uq, rtol=1e-10, atol=1e-12 * np.max(np.abs(uq)))
    assert np.allclose(pot[:, 0], potq, rtol=1e-12, atol=0.0)
    assert np.all(u[-1] == 0.0)  # a point on the segment's line gets nothing from it


def complex_step_gradient(points, args, h=1e-30):
    """(N, 3, 3) du_i/dx_j of the numpy reference by complex steps (exact to round-off)."""
    grad = np.empty((len(points), 3, 3))
    for j in range(3):
        z = points.astype(np.complex128)
        z[:, j] += 1j * h
        grad[:, :, j] = ring_velocity_reference(z, *args).imag / h
    return grad


@pytest.mark.parametrize("cutoff", [3.0, 6.0])
def test_divergence_is_zero_to_round_off(cutoff):
    nodes, start, gamma, delta, reach = wobbly_rings(seed=7, cutoff=cutoff)
    args = (nodes, start, gamma, delta, reach, WIND)
    rng = np.random.default_rng(8)
    pts = shell_points(nodes, start, reach, rng, per_ring=40)
    grad = complex_step_gradient(pts, args)
    div = np.trace(grad, axis1=1, axis2=2)
    scale = np.linalg.norm(grad, axis=(1, 2))
    seen = scale > 0.0
    # the points beyond every reach see nothing: no gradient at all
    assert np.all(div[~seen] == 0.0)
    # each partial derivative is exact to round-off of its terms; the sum over segments cancels to a
    # ring's dipole by a factor of ~reach/size = 3 in the shell
    assert np.max(np.abs(div[seen]) / scale[seen]) <= 1e-12
    # the taper is where it should be: many points inside shells, and their gradients are not small
    d = pts[:, None, :] - np.stack([nodes[start[r]:start[r + 1]].mean(axis=0) for r in range(len(gamma))])[None]
    in_shell = np.any((np.linalg.norm(d, axis=2) > 0.5 * reach) & (np.linalg.norm(d, axis=2) < reach), axis=1)
    assert in_shell.sum() > 100 and np.median(scale[in_shell]) > 1e-3


def test_the_far_model_is_the_rings_dipole_within_its_next_term():
    """Beyond FAR_FROM sizes (and inside reach/2, where the taper is 1) a ring's field is its
    polygon's dipole, curl(a x d / |d|^3): against the closed form, for a circular ring, off by the
    next term of the loop's multipole series, 3/2 (R/d)^2 of the field on the axis (17 % at 3 R, 9 %
    at 4 R) and less off it; 1 % of the ring's own speed at most. Where the far model holds alone,
    a point reads no segment."""
    radius, gamma, delta, m = 0.2, 0.3, 0.02, 96
    nodes = ring_nodes((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), radius, m)
    args = (nodes, [0, m], [gamma], [delta], [8.0 * radius], np.zeros(3))
    rng = np.random.default_rng(11)
    dirs = rng.normal(size=(500, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    field = build_ring_field(*args)
    for k in (3.0, 4.0):
        pts = k * radius * dirs
        exact = ring_velocity_reference(pts, *args, taper=False)
        model = ring_velocity_reference(pts, *args)
        rel = np.linalg.norm(model - exact, axis=1) / np.linalg.norm(exact, axis=1)
        # the series' later terms, the polygon and delta move it by a few % of itself (measured 3.5 % at
        # 3 R, 2.3 % at 4 R)
        assert rel.max() == pytest.approx(1.5 / k**2, rel=0.05)
        speed = thin_ring_speed(gamma, radius, delta)
        assert np.max(np.linalg.norm(model - exact, axis=1)) <= 0.011 * speed
        assert np.max(np.abs(field.velocity(pts) - model)) <= 1e-15 * speed_scale(np.array([gamma]), np.array([delta]), m)
    assert np.all(field.reads(1.01 * FAR_FROM * radius * dirs) == 0)
    assert np.all(field.reads(0.99 * FAR_FROM * radius * dirs) == m)
    # across the blend the field is continuous: steps of 1e-4 R change it by 1e-4 of its size at most
    line = np.linspace(FAR_BLEND - 0.1, FAR_FROM + 0.1, 4001)[:, None] * radius * dirs[0]
    u = field.velocity(line)
    assert np.max(np.linalg.norm(np.diff(u, axis=0), axis=1)) <= 1e-3 * np.max(np.linalg.norm(u, axis=1))


def one_ring(m=64, radius=0.2, gamma=0.3, delta=0.02, reach=0.8, centre=(0.1, -0.2, 0.3), normal=(1.0, 2.0, 2.0)):
    nodes = ring_nodes(centre, normal, radius, m)
    return nodes, np.array([0, m]), np.array([gamma]), np.array([delta]), np.array([reach])


def test_taper_is_continuous_and_zero_beyond_reach():
    nodes, start, gamma, delta, reach = one_ring()
    field = build_ring_field(nodes, start, gamma, delta, reach, WIND)
    c = nodes.mean(axis=0)
    rng = np.random.default_rng(2)
    dirs = rng.normal(size=(50, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    args = (nodes, start, gamma, delta, reach, WIND)
    r_join = 0.5 * reach[0]
    eps = 1e-7 * r_join
    u_in = field.velocity(c + (r_join - eps) * dirs)
    u_out = field.velocity(c + (r_join + eps) * dirs)
    grad = complex_step_gradient(c + r_join * dirs, args)
    # continuity where the taper begins: a jump would be of the order of the field; a continuous field
    # changes by at most |grad u| times the step across (2 eps), here with a margin of 2
    assert np.all(np.linalg.norm(u_out - u_in, axis=1) <= 2.0 * np.linalg.norm(grad, axis=(1, 2)) * 2 * eps)
    assert np.min(np.linalg.norm(u_in - WIND, axis=1)) > 1e4 * np.max(np.linalg.norm(u_out - u_in, axis=1))
    # the tapered field vanishes at reach as (reach - r)^2 (T ~ (1 - q)^3, grad T ~ (1 - q)^2): halving the
    # distance to reach quarters the field, to O(eta) relative
    u1 = field.velocity(c + reach[0] * (1 - 2e-4) * dirs) - WIND
    u2 = field.velocity(c + reach[0] * (1 - 1e-4) * dirs) - WIND
    ratio = np.linalg.norm(u1, axis=1) / np.linalg.norm(u2, axis=1)
    assert np.allclose(ratio, 4.0, rtol=1e-3)
    # beyond reach: the wind, exactly
    far = c + reach[0] * (1.0 + rng.uniform(1e-9, 2.0, 50))[:, None] * dirs
    assert np.all(field.velocity(far) == WIND)


def test_cutoff_error_below_the_dipole_at_half_reach():
    """The cut-off's change to the ring's field over its taper shell (with the far model where it
    reaches, cutoffs 4 and 8) is below the ring's far (dipole) field at reach/2 along its axis,
    Gamma R^2 / (2 (reach/2)^3): measured 0.34-0.37 of it for cutoffs 3 .. 8."""
    radius, gamma, delta, m = 0.2, 0.3, 0.02, 96
    nodes = ring_nodes((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), radius, m)
    rng = np.random.default_rng(4)
    dirs = rng.normal(size=(400, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    for cutoff in (3.0, 4.0, 8.0):
        reach = cutoff * radius
        pts = (np.linspace(0.5, 1.0, 12)[:, None, None] * reach * dirs[None]).reshape(-1, 3)
        args = (nodes, [0, m], [gamma], [delta], [reach], np.zeros(3))
        err = np.linalg.norm(ring_velocity_reference(pts, *args) - ring_velocity_reference(pts, *args, taper=False), axis=1)
        dipole = gamma * radius**2 / (2.0 * (0.5 * reach) ** 3)
        assert 0.2 * dipole < err.max() <= 0.5 * dipole  # measured 0.34-0.37 (docs/MODEL.md, the filament field)


# The node count a circular ring needs for its self-induced speed (mean axial velocity of its nodes)
# to be within 2 % and 0.5 % of thin_ring_speed, measured by bisection over M (docs/MODEL.md's table):
# the polygon misses the curved arc near each node, so it is slow by about the local arc's share.
NODES_FOR = {(10, 0.02): 103, (20, 0.02): 182, (10, 0.005): 243, (20, 0.005): 376}
# the recommendation: spacing 2 pi R / M <= 0.6 delta for 2 %, <= 0.25 delta for 0.5 %
SPACING_FOR = {0.02: 0.6, 0.005: 0.25}


def ring_speed_error(ratio, m, radius=0.2, gamma=0.3):
    delta = radius / ratio
    normal = np.array([1.0, 2.0, 2.0]) / 3.0
    nodes = ring_nodes((0.1, -0.2, 0.3), normal, radius, m)
    field = build_ring_field(nodes, [0, m], [gamma], [delta], [4.0 * radius], np.zeros(3))
    u = field.velocity(nodes)
    axial = u @ normal
    # by symmetry every node moves the same, along the normal only
    assert np.allclose(axial, axial.mean(), rtol=1e-9)
    assert np.max(np.linalg.norm(u - axial[:, None] * normal, axis=1)) <= 1e-9 * abs(axial.mean())
    return axial.mean() / thin_ring_speed(gamma, radius, delta) - 1.0


@pytest.mark.parametrize("ratio", [10, 20])
def test_ring_speed_against_thin_ring_formula(ratio):
    for tol, spacing in SPACING_FOR.items():
        m = math.ceil(2 * math.pi * ratio / spacing)
        assert m >= NODES_FOR[(ratio, tol)]
        assert abs(ring_speed_error(ratio, m)) <= tol
        # the table's counts are the least that meet the tolerance
        least = NODES_FOR[(ratio, tol)]
        assert abs(ring_speed_error(ratio, least)) <= tol < abs(ring_speed_error(ratio, least - 1))
    # at the spacing delta the ring is slow by 4 - 5 % (the table)
    assert -0.06 < ring_speed_error(ratio, round(2 * math.pi * ratio)) < -0.035


def polygon_axis_speed(m, radius, gamma, delta, z):
    """u_z on the axis of a regular m-gon inscribed in a circle of radius R, at height z: each segment
    adds Gamma/(4 pi) (R cos(pi/m)) L / ((d^2 + delta^2) sqrt(R^2 + z^2 + delta^2)),
    L = 2 R sin(pi/m), d^2 = R^2 cos^2(pi/m) + z^2 (the point faces the segment's midpoint)."""
    half = math.pi / m
    d2 = (radius * math.cos(half)) ** 2 + z * z
    length = 2 * radius * math.sin(half)
    far = math.sqrt(radius**2 + z * z + delta**2)
    return m * gamma / (4 * math.pi) * radius * math.cos(half) * length / ((d2 + delta**2) * far)


def test_axis_speed():
    radius, gamma, delta, m = 0.2, 0.3, 0.03, 200
    normal = np.array([1.0, 2.0, 2.0]) / 3.0
    centre = np.array([0.1, -0.2, 0.3])
    nodes = ring_nodes(centre, normal, radius, m)
    field = build_ring_field(nodes, [0, m], [gamma], [delta], [8.0 * radius], np.zeros(3))
    for z in (0.0, 0.1, 0.2, 0.4):
        u = field.velocity((centre + z * normal)[None, :])[0]
        poly = polygon_axis_speed(m, radius, gamma, delta, z)
        assert abs(u @ normal - poly) <= 1e-13 * poly  # the polygon's closed form: round-off
        assert np.linalg.norm(u - (u @ normal) * normal) <= 1e-13 * poly
        # the circle's RM axis speed Gamma R^2 / (2 (R^2 + z^2 + delta^2)^{3/2}) (oint |dl x (x - y)| =
        # 2 pi R * R on the axis): the inscribed polygon differs by O((pi/m)^2)
        circle = gamma * radius**2 / (2.0 * (radius**2 + z * z + delta**2) ** 1.5)
        assert abs(poly / circle - 1.0) <= (math.pi / m) ** 2


def many_rings(seed=11, n_rings=30):
    rng = np.random.default_rng(seed)
    nodes, start, gamma, delta, reach = [], [0], [], [], []
    for _ in range(n_rings):
        radius = rng.uniform(0.03, 0.1)
        m = int(rng.integers(8, 20))
        nodes.append(ring_nodes(rng.uniform(0.0, 2.0, 3), rng.normal(size=3), radius, m))
        start.append(start[-1] + m)
        gamma.append(rng.uniform(-0.1, 0.1))
        delta.append(0.1 * radius)
        reach.append(3.0 * radius)
    return np.concatenate(nodes), np.array(start), np.array(gamma), np.array(delta), np.array(reach)


def dense_reads(pts, nodes, start, reach):
    """Segments of the rings whose cut-off sphere holds each point (what an exact lookup must read)."""
    centres = np.stack([nodes[start[r]:start[r + 1]].mean(axis=0) for r in range(len(reach))])
    inside = np.linalg.norm(pts[:, None, :] - centres[None], axis=2) < reach[None]
    return inside @ np.diff(start)


def test_binning_equals_dense_sum(monkeypatch):
    nodes, start, gamma, delta, reach = many_rings()
    rng = np.random.default_rng(12)
    pts = np.concatenate([shell_points(nodes, start, reach, rng, per_ring=10), rng.uniform(-0.2, 2.2, (2000, 3))])
    field = build_ring_field(nodes, start, gamma, delta, reach, WIND)
    assert field.dims.min() > 4  # a real grid, not one cell
    want = ring_velocity_reference(pts, nodes, start, gamma, delta, reach, WIND)
    tol = 1e-15 * speed_scale(gamma, delta, len(nodes))  # summation order only (as the kernel test)
    assert np.max(np.abs(field.velocity(pts) - want)) <= tol
    reads = field.reads(pts)
    assert np.array_equal(reads, dense_reads(pts, nodes, start, reach))
    beyond = reads == 0
    assert beyond.sum() > 100 and np.all(field.velocity(pts[beyond]) == WIND)
    assert reads.max() < len(nodes) / 3  # a point reads its neighbours, not every ring
    # past MAX_REGISTRATIONS the grid coarsens; the field and the reads stay the same
    monkeypatch.setattr(ring_field, "MAX_REGISTRATIONS", field.registrations // 20)
    coarse = build_ring_field(nodes, start, gamma, delta, reach, WIND)
    assert coarse.registrations <= field.registrations // 20 and coarse.dims.max() < field.dims.max()
    assert np.max(np.abs(coarse.velocity(pts) - want)) <= tol
    assert np.array_equal(coarse.reads(pts), reads)


def test_no_rings_is_the_wind():
    field = build_ring_field(np.zeros((0, 3)), [0], [], [], [], WIND)
    pts = np.random.default_rng(0).uniform(-5, 5, (10, 3))
    assert np.all(field.velocity(pts) == WIND)
    assert np.all(field.reads(pts) == 0)
    assert np.all(ring_velocity_reference(pts, np.zeros((0, 3)), [0], [], [], [], WIND) == WIND)


def test_ring_nodes_are_right_handed():
    # with Gamma > 0 the flow through the ring's centre is along +normal (Biot-Savart's right-hand rule)
    normal = np.array([0.0, -0.6, 0.8])
    nodes = ring_nodes((0.0, 0.0, 0.0), normal, 0.5, 12)
    assert np.allclose(np.linalg.norm(nodes, axis=1), 0.5) and np.allclose(nodes @ normal, 0.0, atol=1e-15)
    turn = np.cross(nodes, np.roll(nodes, -1, axis=0))
    assert np.all(turn @ normal > 0)


@pytest.mark.parametrize("change, words", [
    ({"delta": [0.0]}, "core radius delta of ring 0 must be > 0"),
    ({"delta": [-0.01]}, "core radius delta of ring 0 must be > 0"),
    ({"nan_node": 5}, "ring node 5 is not finite"),
    ({"start": [0, 2, 10]}, "ring 0 has 2 nodes"),
    ({"start": [0, 6, 4, 10]}, "ring 1 has -2 nodes"),
    ({"start": [0, 10, 12]}, "ring_start must run from 0 to the node count 10"),
    ({"reach": [0.0]}, "reach of ring 0 must be > 0"),
    ({"gamma": [np.inf]}, "gamma of ring 0 is not finite"),
    ({"gamma": [0.1, 0.2]}, "gamma must have one value per ring (1)"),
    ({"wind": [0.0, 1.0]}, "wind must be 3 finite numbers"),
])
def test_bad_input_is_refused_in_one_line(change, words):
    nodes = ring_nodes((0, 0, 0), (0, 0, 1), 0.1, 10)
    args = dict(nodes=nodes, start=[0, 10], gamma=[0.1], delta=[0.01], reach=[0.4], wind=[0.0, 0.0, 0.0])
    if "nan_node" in change:
        nodes[change.pop("nan_node"), 1] = np.nan
    args.update(change)
    n = len(args["start"]) - 1
    for key in ("gamma", "delta", "reach"):  # one value per ring unless the case is about that
        if key not in change and len(args[key]) != n:
            args[key] = args[key] * n
    with pytest.raises(ParamError) as err:
        build_ring_field(args["nodes"], args["start"], args["gamma"], args["delta"], args["reach"], args["wind"])
    message = str(err.value)
    assert words in message and "\n" not in message
    assert isinstance(err.value, ValueError)
