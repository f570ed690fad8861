"""Showing smoke as density (MODEL.md §2): splat the particles onto an image, then a colormap.

Image convention: an (ny, nx) float64 array over the domain box, row 0 at the TOP (y = upper) and
column 0 at the left (x = lower), as an image is shown; a pixel holds smoke per m^2, so
sum(image) * pixel_area is the smoke on the image.

Kernel: the separable cubic B-spline w(d) = B3(2 d / h) (d in pixels from the particle, support
radius h = `kernel_px` pixels, C^2 smooth, compact). Each particle's weights are normalised by their
sum over its whole footprint, so a particle whose footprint lies on the image deposits exactly its
amount (mass conservation to round-off whatever h and the sub-pixel position are); a particle near
the edge loses only the part of its footprint that falls outside.

Parallel and deterministic: the particles are cut into a fixed number of chunks (so the result does
not depend on the thread count); each chunk splats into its own buffer spanning only the image rows
its footprints touch (particles in cell order give narrow bands), and the buffers are added row by
row in chunk order.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import ClassVar

import numba
import numpy as np

from .jit import JIT
from .params import ParamError, Spec, check_section

RAMPS = ("sky", "grey")

DENSITY_SPECS = {
    "resolution": Spec("int", "px", "image pixels along the domain's longer side", default=256, lo=8, hi=8192),
    "kernel_px": Spec("float", "px", "splat kernel support radius h", default=2.0, lo=1.0, hi=32.0),
    "vmax": Spec("float", "smoke/m^2", "density shown as fully opaque (0: the image's maximum)", default=0.0, lo=0.0),
    "ramp": Spec("str", "", "colormap: sky (white smoke over a sky) or grey (black to white, uniform in L*)",
                 default="sky", choices=RAMPS),
}


@dataclass(frozen=True)
class DensityParams:
    SPECS: ClassVar[dict[str, Spec]] = DENSITY_SPECS

    resolution: int = 256
    kernel_px: float = 2.0
    vmax: float = 0.0
    ramp: str = "sky"

    @staticmethod
    def from_table(raw: dict, section: str = "image") -> DensityParams:
        return DensityParams(**check_section(section, raw, DENSITY_SPECS, 2))

    def replaced(self, raw: dict, section: str = "image", **changes) -> DensityParams:
        """A copy with `changes` (values each checked by its Spec already; no rule ties two of them)."""
        return replace(self, **changes)

    def shape(self, lower, upper) -> tuple[int, int]:
        """(ny, nx) with square pixels, `resolution` along the longer side."""
        w, h = float(upper[0] - lower[0]), float(upper[1] - lower[1])
        if w >= h:
            return max(int(round(self.resolution * h / w)), 1), self.resolution
        return self.resolution, max(int(round(self.resolution * w / h)), 1)


def render(positions, amounts, lower, upper, params: DensityParams) -> tuple[np.ndarray, np.ndarray]:
    """Splat and colour: -> (image (ny, nx) smoke/m^2, rgb (ny, nx, 3) uint8)."""
    image = splat(positions, amounts, lower, upper, params.shape(lower, upper), params.kernel_px)
    vmax = params.vmax if params.vmax > 0 else float(image.max())
    return image, colormap(image, vmax if vmax > 0 else 1.0, params.ramp)


def grid_shape(lower, upper, resolution: int) -> tuple[int, ...]:
    """(nz, ny, nx): cubic cells, `resolution` along the box's longest side."""
    extent = np.subtract(upper, lower).astype(np.float64)
    cell = float(extent.max()) / resolution
    return tuple(max(int(round(e / cell)), 1) for e in extent[::-1])


def grid_3d(positions, amounts, lower, upper, resolution: int) -> np.ndarray:
    """3D smoke's density, smoke/m^3, on a grid of cubic cells over the box (`grid_shape`): each
    particle inside the box spreads its amount over the 8 cell centres around it by trilinear
    weights (cloud in cell), those past the outer centres folded back onto the edge cells, so the
    grid holds exactly the smoke inside the box: sum(grid) * cell volume = sum of the amounts.
    Serial (one pass, a fixed order of sums); `grid_3d_reference` is its numpy twin."""
    x = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    a = np.ascontiguousarray(amounts, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    shape = grid_shape(lo, hi, resolution)
    dims = np.array(shape[::-1], dtype=np.int64)  # nx, ny, nz
    out = np.zeros(shape)
    _cloud_in_cell(x, a, lo, hi, dims, out.reshape(-1))
    return out / float(np.prod((hi - lo) / dims))


@numba.njit(**JIT)
def _cloud_in_cell(x, a, lo, hi, dims, out):
    """Scalars only: two small arrays allocated per particle were most of the pass's time."""
    sx, sy, sz = dims[0] / (hi[0] - lo[0]), dims[1] / (hi[1] - lo[1]), dims[2] / (hi[2] - lo[2])
    for i in range(x.shape[0]):
        if not (lo[0] <= x[i, 0] <= hi[0] and lo[1] <= x[i, 1] <= hi[1] and lo[2] <= x[i, 2] <= hi[2]):
            continue
        fx = (x[i, 0] - lo[0]) * sx - 0.5  # in cells, 0 at the first centre
        fy = (x[i, 1] - lo[1]) * sy - 0.5
        fz = (x[i, 2] - lo[2]) * sz - 0.5
        ix, iy, iz = int(np.floor(fx)), int(np.floor(fy)), int(np.floor(fz))
        tx, ty, tz = fx - ix, fy - iy, fz - iz
        for corner in range(8):
            bz, by, bx = (corner >> 2) & 1, (corner >> 1) & 1, corner & 1
            w = a[i] * (tz if bz else 1.0 - tz) * (ty if by else 1.0 - ty) * (tx if bx else 1.0 - tx)
            cz = min(max(iz + bz, 0), dims[2] - 1)
            cy = min(max(iy + by, 0), dims[1] - 1)
            cx = min(max(ix + bx, 0), dims[0] - 1)
            out[(cz * dims[1] + cy) * dims[0] + cx] += w


def grid_3d_reference(positions, amounts, lower, upper, resolution: int) -> np.ndarray:
    """Numpy twin of grid_3d."""
    x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(amounts, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    shape = grid_shape(lo, hi, resolution)
    dims = np.array(shape[::-1])
    inside = np.all((x >= lo) & (x <= hi), axis=1)
    x, a = x[inside], a[inside]
    f = (x - lo) / (hi - lo) * dims - 0.5
    i0 = np.floor(f).astype(np.int64)
    t = f - i0
    size = int(np.prod(dims))
    out = np.zeros(size)
    for corner in range(8):
        bits = np.array([(corner >> k) & 1 for k in range(3)])
        idx = np.clip(i0 + bits, 0, dims - 1)
        w = np.prod(np.where(bits, t, 1.0 - t), axis=1)
        out += np.bincount((idx[:, 2] * dims[1] + idx[:, 1]) * dims[0] + idx[:, 0], weights=a * w, minlength=size)
    return out.reshape(shape) / float(np.prod((hi - lo) / dims))


# --------------------------------------------------------------------------------------------------
# Splat

SPLAT_BANDS = 16  # bands of image rows, one work unit each for the threads


def splat(positions, amounts, lower, upper, shape, kernel_px: float = 2.0, out: np.ndarray | None = None) -> np.ndarray:
    """Density image (ny, nx) of particles (N, 2) carrying `amounts` (N,), over the box lower..upper."""
    ny, nx = int(shape[0]), int(shape[1])
    if kernel_px < 1.0:
        raise ParamError(f"kernel_px: {kernel_px} px is below 1 (a particle could miss every pixel centre)")
    x = np.ascontiguousarray(positions, dtype=np.float64)
    a = np.ascontiguousarray(amounts, dtype=np.float64)
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    geom = np.array([lo[0], hi[1], nx / (hi[0] - lo[0]), ny / (hi[1] - lo[1])])
    if out is None:
        out = np.empty((ny, nx))
    n = len(a)
    bounds = (np.arange(SPLAT_BANDS + 1) * n) // SPLAT_BANDS
    rows = np.empty((SPLAT_BANDS, 2), dtype=np.int64)
    _chunk_rows(x, bounds, geom, ny, kernel_px, rows)
    heights = np.maximum(rows[:, 1] - rows[:, 0], 0)
    offsets = np.zeros(SPLAT_BANDS + 1, dtype=np.int64)
    np.cumsum(heights * nx, out=offsets[1:])
    buf = np.empty(int(offsets[-1]))
    _splat_chunks(x, a, bounds, geom, ny, nx, kernel_px, rows, offsets, buf)
    _sum_chunks(buf, rows, offsets, out)
    return out


@numba.njit(inline="always", **JIT)
def _b3(q):
    """Cubic B-spline, support |q| < 2, integral 1, C^2: ((2-|q|)_+^3 - 4 (1-|q|)_+^3) / 6, branch-free."""
    q = abs(q)
    s = max(2.0 - q, 0.0)
    t = max(1.0 - q, 0.0)
    return (s * s * s - 4.0 * t * t * t) * (1.0 / 6.0)


@numba.njit(inline="always", **JIT)
def _footprint_weights(d0, count, inv_h2, w):
    """w[k] = B3((d0 + k) * 2 / h) for the k < count pixels of a footprint along one axis (d0: the
    first pixel's offset from the particle, in pixels); returns their sum, to normalise by over the
    whole footprint, on the image or not."""
    total = 0.0
    for k in range(count):
        wk = _b3((d0 + k) * inv_h2)
        w[k] = wk
        total += wk
    return total


@numba.njit(parallel=True, **JIT)
def _chunk_rows(x, bounds, geom, ny, h, rows):
    """rows[c] = [first, last + 1) image rows the footprints of chunk c touch (clipped to the image)."""
    for c in numba.prange(bounds.shape[0] - 1):
        r0 = ny
        r1 = 0
        for p in range(bounds[c], bounds[c + 1]):
            fy = (geom[1] - x[p, 1]) * geom[3] - 0.5
            j0 = max(int(np.ceil(fy - h)), 0)
            j1 = min(int(np.floor(fy + h)), ny - 1)
            if j0 <= j1:
                r0 = min(r0, j0)
                r1 = max(r1, j1 + 1)
        rows[c, 0] = r0
        rows[c, 1] = max(r1, r0)


@numba.njit(parallel=True, **JIT)
def _splat_chunks(x, a, bounds, geom, ny, nx, h, rows, offsets, buf):
    inv_h2 = 2.0 / h
    width = 2 * int(np.ceil(h)) + 2  # the most pixels a footprint spans along an axis
    two_px = h == 2.0  # the default kernel: a fixed 4 x 4 footprint, weights in closed form
    for c in numba.prange(bounds.shape[0] - 1):
        wx = np.empty(width)
        wy = np.empty(width)
        base = offsets[c]
        r0 = rows[c, 0]
        for k in range(offsets[c], offsets[c + 1]):
            buf[k] = 0.0
        for p in range(bounds[c], bounds[c + 1]):
            fx = (x[p, 0] - geom[0]) * geom[2] - 0.5  # continuous pixel coordinates (centres at integers)
            fy = (geom[1] - x[p, 1]) * geom[3] - 0.5
            i0 = int(np.ceil(fx - h))
            i1 = int(np.floor(fx + h))
            j0 = int(np.ceil(fy - h))
            j1 = int(np.floor(fy + h))
            if i1 < 0 or j1 < 0 or i0 >= nx or j0 >= ny:
                continue
            if two_px and i0 >= 0 and j0 >= 0 and i1 < nx and j1 < ny:
                _splat_4x4(fx, fy, a[p] * geom[2] * geom[3], buf, base + (int(np.floor(fy)) - 1 - r0) * nx,
                           int(np.floor(fx)) - 1, nx, wx, wy)
                continue
            sx = _footprint_weights(i0 - fx, np.uint64(i1 - i0 + 1), inv_h2, wx)
            sy = _footprint_weights(j0 - fy, np.uint64(j1 - j0 + 1), inv_h2, wy)
            scale = a[p] * geom[2] * geom[3] / (sx * sy)  # amount / (pixel area * weight sums)
            ia = max(i0, 0)
            # unsigned offsets spare numba's negative-index wraparound in the innermost loop
            width_on = np.uint64(min(i1, nx - 1) - ia + 1)
            w0 = np.uint64(ia - i0)
            for j in range(max(j0, 0), min(j1, ny - 1) + 1):
                s = wy[j - j0] * scale
                row = np.uint64(base + (j - r0) * nx + ia)
                for k in range(width_on):
                    buf[row + k] += s * wx[w0 + k]


@numba.njit(inline="always", **JIT)
def _cubic_weights(t, w):
    """The 4 weights B3(1 + t), B3(t), B3(1 - t), B3(2 - t) of the pixels at -1 - t, -t, 1 - t, 2 - t
    from a particle (t in [0, 1) its offset past a pixel centre; h = 2 px): the uniform cubic
    B-spline basis, which sums to 1."""
    t2 = t * t
    t3 = t2 * t
    w[0] = (1.0 - t) ** 3 * (1.0 / 6.0)
    w[1] = (3.0 * t3 - 6.0 * t2 + 4.0) * (1.0 / 6.0)
    w[2] = (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) * (1.0 / 6.0)
    w[3] = t3 * (1.0 / 6.0)
    return w[0] + w[1] + w[2] + w[3]


@numba.njit(inline="always", **JIT)
def _splat_4x4(fx, fy, amount_per_area, buf, row0, col0, nx, wx, wy):
    """A footprint of h = 2 px wholly on the image: 4 x 4 pixels from (row0, col0), with the same
    weights as the general path (B3(d) at h = 2; its fifth pixel, at exactly 2 px, weighs 0)."""
    sx = _cubic_weights(fx - np.floor(fx), wx)
    sy = _cubic_weights(fy - np.floor(fy), wy)
    scale = amount_per_area / (sx * sy)
    for r in range(4):
        s = wy[r] * scale
        row = np.uint64(row0 + r * nx + col0)
        for k in range(4):
            buf[row + np.uint64(k)] += s * wx[k]


@numba.njit(parallel=True, **JIT)
def _sum_chunks(buf, rows, offsets, out):
    ny, nx = out.shape
    for j in numba.prange(ny):
        for i in range(nx):
            out[j, i] = 0.0
        for c in range(rows.shape[0]):  # chunk order: the same sum whatever the thread count
            if rows[c, 0] <= j < rows[c, 1]:
                row = offsets[c] + (j - rows[c, 0]) * nx
                for i in range(nx):
                    out[j, i] += buf[row + i]


def splat_reference(positions, amounts, lower, upper, shape, kernel_px: float = 2.0) -> np.ndarray:
    """Numpy reference of splat: dense particles x pixels weights."""
    ny, nx = shape
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    sx, sy = nx / (hi[0] - lo[0]), ny / (hi[1] - lo[1])
    fx = (positions[:, 0] - lo[0]) * sx - 0.5
    fy = (hi[1] - positions[:, 1]) * sy - 0.5
    b3 = np.vectorize(lambda q: _b3.py_func(q))
    img = np.zeros((ny, nx))
    for p in range(len(amounts)):
        ii = np.arange(int(np.ceil(fx[p] - kernel_px)), int(np.floor(fx[p] + kernel_px)) + 1)
        jj = np.arange(int(np.ceil(fy[p] - kernel_px)), int(np.floor(fy[p] + kernel_px)) + 1)
        wx = b3((ii - fx[p]) * 2.0 / kernel_px)
        wy = b3((jj - fy[p]) * 2.0 / kernel_px)
        w = np.outer(wy, wx) / (wx.sum() * wy.sum()) * amounts[p] * sx * sy
        mi = (ii >= 0) & (ii < nx)
        mj = (jj >= 0) & (jj < ny)
        img[np.ix_(jj[mj], ii[mi])] += w[np.ix_(mj, mi)]
    return img


# --------------------------------------------------------------------------------------------------
# Colormap

SKY = (135, 184, 230)  # sRGB of the clear-sky background
SMOKE = (246, 246, 246)  # sRGB of fully opaque smoke
LUT_SIZE = 1024
OPACITY_K = 3.0  # opacity 1 - exp(-k t), rescaled to reach 1 at t = 1: thin smoke stays visible


def _to_linear(c):
    c = np.asarray(c, dtype=np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _to_srgb8(lin):
    lin = np.clip(lin, 0.0, 1.0)
    c = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    return np.round(255.0 * c).astype(np.uint8)


@functools.lru_cache(maxsize=8)
def _ramp_table_cached(ramp: str, size: int) -> np.ndarray:
    return ramp_table(ramp, size)


def ramp_table(ramp: str = "sky", size: int = LUT_SIZE) -> np.ndarray:
    """(size, 3) uint8 colours for t = density / vmax in [0, 1].

    sky:  smoke over a sky: the sky colour composited with light-grey smoke of opacity
          alpha(t) = (1 - exp(-3 t)) / (1 - exp(-3)), in linear light (so luminance rises
          monotonically from the sky's to the smoke's), then sRGB-encoded.
    grey: black to white with CIE L* = 100 t, uniform in perceived lightness.
    """
    t = np.linspace(0.0, 1.0, size)
    if ramp == "sky":
        alpha = (1.0 - np.exp(-OPACITY_K * t)) / (1.0 - np.exp(-OPACITY_K))
        lin = (1.0 - alpha)[:, None] * _to_linear(SKY)[None, :] + alpha[:, None] * _to_linear(SMOKE)[None, :]
        return _to_srgb8(lin)
    if ramp == "grey":
        L = 100.0 * t
        fy = (L + 16.0) / 116.0
        Y = np.where(L > 8.0, fy**3, L / 903.3)
        return np.repeat(_to_srgb8(Y)[:, None], 3, axis=1)
    raise ParamError(f"ramp: {ramp!r} is not one of {', '.join(RAMPS)}")


def colormap(image: np.ndarray, vmax: float, ramp: str = "sky") -> np.ndarray:
    """(ny, nx) density -> (ny, nx, 3) uint8: t = clip(image / vmax, 0, 1) through `ramp_table`."""
    if not vmax > 0 or not np.isfinite(vmax):
        raise ParamError(f"vmax: must be positive and finite, got {vmax!r}")
    lut = _ramp_table_cached(ramp, LUT_SIZE)  # a pure function of its arguments, so memoised
    out = np.empty(image.shape + (3,), dtype=np.uint8)
    _apply_lut(np.ascontiguousarray(image, dtype=np.float64), (len(lut) - 1) / vmax, lut, out)
    return out


@numba.njit(parallel=True, **JIT)
def _apply_lut(image, scale, lut, out):
    ny, nx = image.shape
    top = lut.shape[0] - 1
    for j in numba.prange(ny):
        for i in range(nx):
            t = image[j, i] * scale + 0.5
            k = 0
            if t >= top:
                k = top
            elif t > 0.0:
                k = int(t)
            for q in range(3):
                out[j, i, q] = lut[k, q]
