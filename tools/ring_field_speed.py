"""The vortex-ring field kernel (flowsim_core.ring_field) against the kernel it replaced: new/old time
ratios, both on the calling thread, interleaved, medians of alternated runs.

    python -m tools.ring_field_speed            # under a minute (the first run compiles both)

Cases: the 3D smoke bench's layout (`flowsim bench smoke --dimension 3`: 50 rings of 32 nodes at
random in its 4 m x 3 m x 2 m box, reach 4 sizes, 100k points spread over the box, in cell order
as the smoke sorts them), and one ring of 32 nodes with points inside reach/2 (the closed form
alone) and in its taper shell (reach/2 .. reach: the potential too). It also prints the largest
difference between the two kernels' fields, relative to the largest speed: at the points no ring's
far model reaches (round-off), and at the others (the far model's own change: the old kernel has
none, it sums every segment out to reach). The
headline is the median over the alternations of new/old within each: ratios are worth what the
machine's load lets them be (ns per segment, printed beside them, are not a claim at all).

Then the shell's short series alone: the same kernel with each ring's short-series radius as built
against beyond every point (so every shell point sums the full series), alternated, on the bench's
layout, the one ring's shell, and a fat ring as flame-3d's (12 nodes, core R/2, reach 3 R).
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from flowsim_app.bench.smoke import BOX_3D, smoke_3d_table
from flowsim_core.domain import Domain
from flowsim_core.jit import JIT
from flowsim_core.ring_field import build_ring_field, field_velocity_serial, ring_nodes
from flowsim_core.rings import build_field
from flowsim_core.smoke import init_smoke
from flowsim_core.smoke_params import SMOKE_SPECS, SmokeParams

# ---- the kernel ring_field.py had before its segment table (kept here only, to time against) ----


@numba.njit(**JIT)
def _old_ring_sum(x, y, z, nodes, s, e, delta2, with_potential):
    """The untapered field of one ring per unit Gamma/(4 pi), and (with_potential) its potential.

    Segment by segment in closed form (module docstring); each node's offset and regularised
    distance is computed once and shared by its two segments. The potential's asinh sum is
    asinh(arg) with arg = L (r0.r1 R2 - r0.r2 R1) / D where the foot of x lies on the segment, and
    arg = L (r0.r1 + r0.r2) / (r0.r2 R1 + r0.r1 R2) beyond its ends (the same value, rationalised:
    no cancellation between the two asinh terms far away). A zero-length segment adds nothing.
    """
    vx = 0.0
    vy = 0.0
    vz = 0.0
    ax = 0.0
    ay = 0.0
    az = 0.0
    r1x = x - nodes[s, 0]
    r1y = y - nodes[s, 1]
    r1z = z - nodes[s, 2]
    big_r1 = np.sqrt(r1x * r1x + r1y * r1y + r1z * r1z + delta2)
    for k in range(s, e):
        b = k + 1 if k + 1 < e else s
        r0x = nodes[b, 0] - nodes[k, 0]
        r0y = nodes[b, 1] - nodes[k, 1]
        r0z = nodes[b, 2] - nodes[k, 2]
        r2x = x - nodes[b, 0]
        r2y = y - nodes[b, 1]
        r2z = z - nodes[b, 2]
        big_r2 = np.sqrt(r2x * r2x + r2y * r2y + r2z * r2z + delta2)
        cx = r0y * r1z - r0z * r1y
        cy = r0z * r1x - r0x * r1z
        cz = r0x * r1y - r0y * r1x
        l2 = r0x * r0x + r0y * r0y + r0z * r0z
        d = cx * cx + cy * cy + cz * cz + delta2 * l2
        if d > 0.0:
            e1 = r0x * r1x + r0y * r1y + r0z * r1z
            e2 = r0x * r2x + r0y * r2y + r0z * r2z
            f = (e1 / big_r1 - e2 / big_r2) / d
            vx += f * cx
            vy += f * cy
            vz += f * cz
            if with_potential:
                ln = np.sqrt(l2)
                if e1 >= 0.0 and e2 <= 0.0:
                    arg = ln * (e1 * big_r2 - e2 * big_r1) / d
                else:
                    arg = ln * (e1 + e2) / (e2 * big_r1 + e1 * big_r2)
                h = np.arcsinh(arg) / ln
                ax += h * r0x
                ay += h * r0y
                az += h * r0z
        r1x = r2x
        r1y = r2y
        r1z = r2z
        big_r1 = big_r2
    return vx, vy, vz, ax, ay, az


@numba.njit(inline="always", **JIT)
def _old_field_at(x, y, z, wind, origin, inv_cell, dims, cell_start, cell_rings, nodes, ring_start, ring_data):
    """u(x, y, z): the wind plus every ring whose cut-off sphere holds the point (its cell's list)."""
    ux = wind[0]
    uy = wind[1]
    uz = wind[2]
    ci = int(np.floor((x - origin[0]) * inv_cell))
    cj = int(np.floor((y - origin[1]) * inv_cell))
    ck = int(np.floor((z - origin[2]) * inv_cell))
    if ci < 0 or cj < 0 or ck < 0 or ci >= dims[0] or cj >= dims[1] or ck >= dims[2]:
        return ux, uy, uz  # outside every ring's sphere
    c = (ck * dims[1] + cj) * dims[0] + ci
    for m in range(cell_start[c], cell_start[c + 1]):
        r = cell_rings[m]
        dx = x - ring_data[r, 0]
        dy = y - ring_data[r, 1]
        dz = z - ring_data[r, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= ring_data[r, 6]:
            continue  # beyond reach: T = 0
        coef = ring_data[r, 3]
        rt2 = ring_data[r, 5]
        shell = d2 > rt2
        vx, vy, vz, ax, ay, az = _old_ring_sum(x, y, z, nodes, ring_start[r], ring_start[r + 1], ring_data[r, 4], shell)
        if shell:
            # u_c = T u + grad T x A, T = 1 - q^3 (10 - 15 q + 6 q^2), q = (d2 - rt2) / (rc2 - rt2):
            # grad T = -30 q^2 (1 - q)^2 * 2 d / (rc2 - rt2)
            inv = ring_data[r, 7]
            q = (d2 - rt2) * inv
            t = 1.0 - q * q * q * (10.0 - q * (15.0 - 6.0 * q))
            g = -60.0 * q * q * (1.0 - q) * (1.0 - q) * inv
            vx = t * vx + g * (dy * az - dz * ay)
            vy = t * vy + g * (dz * ax - dx * az)
            vz = t * vz + g * (dx * ay - dy * ax)
        ux += coef * vx
        uy += coef * vy
        uz += coef * vz
    return ux, uy, uz


@numba.njit(**JIT)
def old_field_velocity_serial(points, wind, origin, inv_cell, dims, cell_start, cell_rings, nodes, ring_start,
                              ring_data, out):
    for i in range(points.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _old_field_at(points[i, 0], points[i, 1], points[i, 2], wind, origin,
                                                        inv_cell, dims, cell_start, cell_rings, nodes, ring_start,
                                                        ring_data)


def old_args(field) -> tuple:
    """The old kernel's arguments: RingField.kernel_args() with the nodes where the segment table is."""
    return (field.wind, field.origin, field.inv_cell, field.dims, field.cell_start, field.cell_rings,
            field.nodes, field.ring_start, field.ring_data)


# ---- the cases ----


def bench_case(n_points: int, seed: int = 0):
    """The bench's rings at birth (smoke_3d_table, 50 x 32) and points spread over its box, cell-sorted."""
    params = SmokeParams.from_table(smoke_3d_table(n_points, 50, 32, SMOKE_SPECS["integrator"].default), dimension=3)
    rng = np.random.default_rng(seed)
    state = init_smoke(params, Domain(*BOX_3D), rng)
    field = build_field(state.eddies, params.eddies)
    lo, hi = np.array(BOX_3D[0]), np.array(BOX_3D[1])
    pts = lo + rng.random((n_points, 3)) * (hi - lo)
    return field, cell_sorted(pts, field)


def cell_sorted(pts, field):
    cell = np.floor((pts - field.origin) * field.inv_cell).astype(np.int64)
    key = (cell[:, 2] * field.dims[1] + cell[:, 1]) * field.dims[0] + cell[:, 0]
    return np.ascontiguousarray(pts[np.argsort(key, kind="stable")])


def one_ring_case(n_points: int, r_lo: float, r_hi: float, seed: int = 1):
    """One ring of 32 nodes (radius 0.2 m, core 0.2 R, reach 4 R), points at r_lo .. r_hi reaches
    from its centre, uniform in volume."""
    radius, m = 0.2, 32
    nodes = ring_nodes((0.0, 0.0, 0.0), (0.3, -0.4, 0.87), radius, m)
    reach = 4.0 * radius
    field = build_ring_field(nodes, [0, m], [0.1], [0.2 * radius], [reach], np.zeros(3))
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n_points, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    rad = reach * (r_lo**3 + rng.random(n_points) * (r_hi**3 - r_lo**3)) ** (1.0 / 3.0)
    return field, cell_sorted(rad[:, None] * d, field)


def timed(kernel, pts, args, out) -> float:
    t0 = time.perf_counter()
    kernel(pts, *args, out)
    return time.perf_counter() - t0


def compare(name: str, field, pts, runs: int) -> None:
    new_args, old = field.kernel_args(), old_args(field)
    out_new, out_old = np.empty_like(pts), np.empty_like(pts)
    field_velocity_serial(pts[:10], *new_args, out_new[:10])  # compile / warm both
    old_field_velocity_serial(pts[:10], *old, out_old[:10])
    t_new, t_old = [], []
    for k in range(runs):  # alternated, the order swapped every run
        pair = [(t_new, field_velocity_serial, new_args, out_new), (t_old, old_field_velocity_serial, old, out_old)]
        for times, kernel, args, out in (pair if k % 2 == 0 else pair[::-1]):
            times.append(timed(kernel, pts, args, out))
    reads = field.reads(pts)
    segs = max(int(reads.sum()), 1)
    scale = max(float(np.max(np.linalg.norm(out_old - field.wind, axis=1))), 1e-300)
    far, old_segs = far_model_reaches(field, pts)
    diff = [float(np.max(np.abs(out_new[m] - out_old[m]), initial=0.0)) / scale for m in (~far, far)]
    tn, to = float(np.median(t_new)), float(np.median(t_old))
    # the median of each alternation's own ratio: a load that drifts between runs moves both halves
    ratio = float(np.median(np.array(t_new) / np.array(t_old)))
    print(f"{name:6s} points {len(pts):7d}  segments/point {segs / len(pts):6.1f}  new/old {ratio:5.3f}"
          f" (x{1.0 / ratio:4.1f} faster; ratio of medians {tn / to:5.3f})  ns/segment new {1e9 * tn / segs:5.1f}"
          f" old {1e9 * to / old_segs:5.1f} ({old_segs / len(pts):.1f} a point)"
          f"  max |new - old| / max|u| {diff[0]:.1e} ({far.sum()} points in a far"
          f" model's reach: {diff[1]:.1e})")


def compare_short(name: str, field, pts, runs: int) -> None:
    """The kernel with the short series where each ring's radius allows it, against the full series
    at every shell point (ring_data's short radius set past every point), alternated."""
    full = dict(zip(("wind", "origin", "inv_cell", "dims", "cell_start", "cell_rings", "segments", "ring_start",
                     "ring_data"), field.kernel_args()))
    full["ring_data"] = full["ring_data"].copy()
    full["ring_data"][:, 14] = np.inf
    short_args, full_args = field.kernel_args(), tuple(full.values())
    out_short, out_full = np.empty_like(pts), np.empty_like(pts)
    t_short, t_full = [], []
    for k in range(runs):
        pair = [(t_short, short_args, out_short), (t_full, full_args, out_full)]
        for times, args, out in (pair if k % 2 == 0 else pair[::-1]):
            times.append(timed(field_velocity_serial, pts, args, out))
    data = field.ring_data
    d2 = np.sum((pts[:, None, :] - data[None, :, :3]) ** 2, axis=2)
    taken = np.any((d2 >= data[None, :, 14]) & (d2 > data[None, :, 5]) & (d2 < data[None, :, 6]), axis=1)
    scale = max(float(np.max(np.linalg.norm(out_full - field.wind, axis=1))), 1e-300)
    ratio = float(np.median(np.array(t_short) / np.array(t_full)))
    print(f"{name:6s} short/full series {ratio:5.3f} ({taken.mean():.0%} of the points take the short series"
          f" of some ring)  max |short - full| / max|u| {float(np.max(np.abs(out_short - out_full))) / scale:.1e}")


def fat_ring_case(n_points: int, seed: int = 2):
    """A ring as flame-3d's (12 nodes, core R/2, reach 3 R), points in its taper shell, uniform in volume."""
    radius, m = 0.08, 12
    nodes = ring_nodes((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), radius, m)
    reach = 3.0 * radius
    field = build_ring_field(nodes, [0, m], [0.02], [0.5 * radius], [reach], np.zeros(3))
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n_points, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    rad = reach * (0.5**3 + rng.random(n_points) * (1.0 - 0.5**3)) ** (1.0 / 3.0)
    return field, cell_sorted(rad[:, None] * d, field)


def far_model_reaches(field, pts) -> tuple[np.ndarray, int]:
    """((N,) bool: a ring's far model (beyond FAR_BLEND sizes, within its reach) touches the point;
    the segments the old kernel reads: every segment of every ring within reach)."""
    data = field.ring_data
    d2 = np.sum((pts[:, None, :] - data[None, :, :3]) ** 2, axis=2)
    within = d2 < data[None, :, 6]
    return np.any(within & (d2 > data[None, :, 11]), axis=1), max(int(np.sum(within @ np.diff(field.ring_start))), 1)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100_000, help="points of the bench case")
    ap.add_argument("--runs", type=int, default=7, help="alternated runs per kernel (the median is kept)")
    args = ap.parse_args(argv)
    compare("bench", *bench_case(args.points), args.runs)
    compare("inner", *one_ring_case(20_000, 0.0, 0.5), args.runs)
    compare("shell", *one_ring_case(20_000, 0.5, 1.0), args.runs)
    compare_short("bench", *bench_case(args.points), args.runs)
    compare_short("shell", *one_ring_case(20_000, 0.5, 1.0), args.runs)
    compare_short("fat", *fat_ring_case(20_000), args.runs)


if __name__ == "__main__":
    main()
