"""What the viewer draws, as plain numpy: colours, trails, eddy circles, cameras. No viser here.

Everything is in world coordinates (metres). 2D scenes lie in the plane z = 0 and are seen from +z
with +y up on the screen; 3D scenes are seen from their "up" side, up being against gravity.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flowsim_core import JIT

from .data import View

# Speed colour map, slow to fast: the ends of matplotlib's "turbo" without its darkest blue, so slow
# particles still show on a white background.
SPEED_STOPS = np.array([0.0, 0.2, 0.45, 0.65, 0.85, 1.0])
SPEED_COLOURS = np.array(
    [[48, 18, 59], [40, 120, 230], [30, 200, 160], [160, 230, 50], [250, 160, 40], [180, 20, 10]], dtype=np.float64
)
SPEED_SCALE = 2.0  # the colour map spans 0 .. SPEED_SCALE x the scene's characteristic speed

EDDY_CCW = np.array([215, 50, 40], np.uint8)  # anticlockwise (omega > 0): red
EDDY_CW = np.array([40, 90, 215], np.uint8)  # clockwise: blue
EDDY_FIXED = np.array([25, 25, 25], np.uint8)  # fixed in place: black and hatched, as in the paper
EDDY_SEGMENTS = 32  # segments per circle
HATCH_LINES = 5  # chords across a fixed eddy

OBSTACLE_2D = (20, 20, 20)  # the paper's figures: black walls and obstacles
OBSTACLE_3D = (150, 140, 125)
WALL_COLOUR = (30, 30, 30)


SPEED_LUT = np.stack([np.interp(np.linspace(0.0, 1.0, 1024), SPEED_STOPS, SPEED_COLOURS[:, c]) for c in range(3)],
                     axis=1).round().astype(np.uint8)  # the map at 1024 speeds, ends included


def speeds(velocities: np.ndarray) -> np.ndarray:
    """(N, D) m/s -> (N,) float32 |v|, without holding the GIL (the simulation thread needs it)."""
    out = np.empty(len(velocities), np.float32)
    _speeds(np.ascontiguousarray(velocities), out)
    return out


def speed_colours(speeds: np.ndarray, vmax: float) -> np.ndarray:
    """(N,) m/s -> (N, 3) uint8 along SPEED_COLOURS, saturating at vmax."""
    out = np.empty((len(speeds), 3), np.uint8)
    _lut_colours(np.ascontiguousarray(speeds), (len(SPEED_LUT) - 1) / max(float(vmax), 1e-12), SPEED_LUT, out)
    return out


def to_float16(x: np.ndarray) -> np.ndarray:
    """float32 -> float16, bit for bit as numpy's astype (round to nearest even, overflow to inf),
    in a kernel that releases the GIL (astype holds it, and the simulation thread waits): the
    stream thread converts 50k points a frame for viser's float16 point clouds."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    out = np.empty(x.shape, np.uint16)
    _float16_bits(x.reshape(-1).view(np.uint32), out.reshape(-1))
    return out.view(np.float16)


@numba.njit(**JIT)
def _speeds(v, out):
    for i in range(v.shape[0]):
        s = 0.0
        for d in range(v.shape[1]):
            s += v[i, d] * v[i, d]
        out[i] = math.sqrt(s)


@numba.njit(**JIT)
def _lut_colours(values, scale, lut, out):
    top = lut.shape[0] - 1
    for i in range(values.shape[0]):
        t = values[i] * scale + 0.5
        k = top if t >= top else (int(t) if t > 0.0 else 0)  # NaN reads as 0
        for c in range(3):
            out[i, c] = lut[k, c]


@numba.njit(**JIT)
def _float16_bits(bits, out):
    for i in range(bits.shape[0]):
        b = bits[i]
        sign = (b >> 16) & 0x8000
        e = np.int64((b >> 23) & 0xFF)
        mant = b & 0x7FFFFF
        if e == 0xFF:  # inf or NaN
            h = sign | 0x7C00 | (0x200 if mant else 0)
        elif e - 112 >= 31:  # beyond float16's range
            h = sign | 0x7C00
        elif e - 112 <= 0:  # float16 subnormal or zero
            if e < 102:
                h = sign
            else:
                m = mant | 0x800000
                shift = 126 - e  # the value m 2^(e - 150) is h 2^-24
                h = m >> shift
                rem = m & ((1 << shift) - 1)
                half = 1 << (shift - 1)
                if rem > half or (rem == half and (h & 1)):
                    h += 1
                h |= sign
        else:
            h = ((e - 112) << 10) | (mant >> 13)
            rem = mant & 0x1FFF
            if rem > 0x1000 or (rem == 0x1000 and (h & 1)):
                h += 1  # a carry into the exponent is still the right rounding (up to inf)
            h |= sign
        out[i] = h


def eddy_segments(centres, radius, omega, fixed, z: float = 0.0, strength=None) -> tuple[np.ndarray, np.ndarray]:
    """Every eddy as a circle of its core radius, all in one (S, 2, 3) float32 array of segments with
    (S, 2, 3) uint8 colours: red anticlockwise, blue clockwise, paler as its strength (0..1) is
    lower (growing or dying); fixed eddies black and hatched."""
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    r = np.asarray(radius, dtype=np.float64).reshape(-1)
    w = np.asarray(omega, dtype=np.float64).reshape(-1)
    f = np.asarray(fixed, dtype=bool).reshape(-1)
    s = np.ones(len(c)) if strength is None else np.clip(np.asarray(strength, dtype=np.float64).reshape(-1), 0, 1)
    k = len(c)
    if k == 0:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    theta = np.linspace(0.0, 2 * math.pi, EDDY_SEGMENTS + 1)
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1)  # (M+1, 2)
    pts = c[:, None, :] + r[:, None, None] * ring[None]  # (K, M+1, 2)
    segs = np.stack([pts[:, :-1], pts[:, 1:]], axis=2).reshape(-1, 2, 2)  # (K*M, 2, 2)
    colour = np.where(w[:, None] >= 0, EDDY_CCW, EDDY_CW).astype(np.float64)
    colour = (255.0 - (255.0 - colour) * (0.3 + 0.7 * s[:, None])).astype(np.uint8)  # toward white
    colour[f] = EDDY_FIXED
    cols = np.repeat(colour, EDDY_SEGMENTS, axis=0)
    nf = int(f.sum())
    if nf:
        # hatching: chords at 45 degrees, evenly across the circle
        s = (np.arange(HATCH_LINES) + 1) / (HATCH_LINES + 1) * 2 - 1  # offsets in (-1, 1) radii
        half = np.sqrt(1 - s**2)
        u = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])
        n = np.array([-u[1], u[0]])
        cf, rf = c[f], r[f]
        a = cf[:, None, :] + rf[:, None, None] * (s[None, :, None] * n + -half[None, :, None] * u)
        b = cf[:, None, :] + rf[:, None, None] * (s[None, :, None] * n + half[None, :, None] * u)
        hatch = np.stack([a, b], axis=2).reshape(-1, 2, 2)
        segs = np.concatenate([segs, hatch])
        cols = np.concatenate([cols, np.repeat(EDDY_FIXED[None], len(hatch), axis=0)])
    out = np.empty((len(segs), 2, 3), np.float32)
    out[..., :2] = segs
    out[..., 2] = z
    return out, np.repeat(cols[:, None, :], 2, axis=1)


def box_segments(lower, upper) -> np.ndarray:
    """The domain's outline: 4 segments (2D, in z = 0) or 12 edges (3D), (S, 2, 3) float32."""
    lo = np.zeros(3)
    hi = np.zeros(3)
    lo[: len(lower)] = lower
    hi[: len(upper)] = upper
    if len(lower) == 2:
        corners = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])
        return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1).astype(np.float32)
    segs = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for i in (0, 1):
            for j in (0, 1):
                p = np.empty(3)
                p[others[0]] = (lo, hi)[i][others[0]]
                p[others[1]] = (lo, hi)[j][others[1]]
                q = p.copy()
                p[axis], q[axis] = lo[axis], hi[axis]
                segs.append((p, q))
    return np.array(segs, np.float32)


def wall_segments(lower, upper, open_faces=()) -> np.ndarray:
    """The walls to draw, (S, 2, 3) float32: 3D, the box's 12 edges; 2D, its closed faces only
    (an open face, where flow enters or leaves, is not drawn)."""
    if len(lower) == 3:
        return box_segments(lower, upper)
    lo, hi = lower, upper
    faces = {"y-": ((lo[0], lo[1]), (hi[0], lo[1])), "x+": ((hi[0], lo[1]), (hi[0], hi[1])),
             "y+": ((hi[0], hi[1]), (lo[0], hi[1])), "x-": ((lo[0], hi[1]), (lo[0], lo[1]))}
    out = [[(a[0], a[1], 0.0), (b[0], b[1], 0.0)] for face, (a, b) in faces.items() if face not in open_faces]
    return np.array(out, np.float32).reshape(-1, 2, 3)


class TrailCanvas:
    """Particle trajectories as in the paper's 2D figures: each frame draws every particle's path
    since the previous frame into an image that fades, so a trail shows about `length` frames.

    The image covers the domain [lower, upper] (2D, metres); row 0 is the top (largest y).
    Particles are matched between frames by id (the simulation reorders them every step).
    """

    def __init__(self, lower, upper, max_pixels: int = 800, background=(255, 255, 255), line_px: int = 2):
        self.lower = np.asarray(lower, dtype=np.float64)[:2]
        self.upper = np.asarray(upper, dtype=np.float64)[:2]
        extent = self.upper - self.lower
        self.pixel = float(extent.max()) / max_pixels  # metres per pixel
        self.width = max(1, int(round(extent[0] / self.pixel)))
        self.height = max(1, int(round(extent[1] / self.pixel)))
        self.background = np.asarray(background, dtype=np.float32)
        self.line_px = int(line_px)  # lines are this many pixels wide (a texture shown smaller loses 1 px lines)
        self.clear()

    def clear(self) -> None:
        # The shown image itself, in float: fading a trail toward the background by f per frame is
        # the same as compositing ink whose opacity fades by f, with one array instead of two.
        self._rgb = np.empty((self.height, self.width, 3), np.float32)
        self._rgb[:] = self.background
        self._out = np.empty((self.height, self.width, 3), np.uint8)
        self._out[:] = np.asarray(self.background, np.uint8)
        self._ids = np.zeros(0, np.int64)
        self._pos = np.zeros((0, 2))

    def draw(self, ids: np.ndarray, positions: np.ndarray, colours: np.ndarray, length: float) -> None:
        """Fade the old trails (to 5 % after `length` frames), then draw each particle's segment
        from its position at the previous call to `positions` (N, >=2) in `colours` (N, 3) uint8."""
        fade = 0.05 ** (1.0 / max(float(length), 1e-3))
        ids = np.asarray(ids, dtype=np.int64)
        pos = np.asarray(positions, dtype=np.float64)[:, :2]
        order = np.argsort(ids, kind="stable")
        ids_s, pos_s = ids[order], pos[order]
        col_s = np.ascontiguousarray(np.asarray(colours, dtype=np.uint8)[order])
        if len(self._ids) and len(ids_s):
            k = np.clip(np.searchsorted(self._ids, ids_s), 0, len(self._ids) - 1)
            seen = self._ids[k] == ids_s
            a, b, c = self._pos[k[seen]], pos_s[seen], col_s[seen]
            # a particle that jumped (a reset, a rollback) starts a new trail
            keep = np.linalg.norm(b - a, axis=1) < 0.2 * float((self.upper - self.lower).max())
            a, b, c = a[keep], b[keep], c[keep]
        else:
            a, b, c = pos_s, pos_s, col_s  # the first frame: every particle marks where it is
        self._ids, self._pos = ids_s, pos_s
        trail_kernel(self._rgb, self.background, fade, self._pixels(a), self._pixels(b),
                     np.ascontiguousarray(c), self.line_px, self._out)

    def _pixels(self, p: np.ndarray) -> np.ndarray:
        """World (M, 2) -> image (column, row) as floats; row 0 is the top."""
        out = np.empty((len(p), 2))
        out[:, 0] = (p[:, 0] - self.lower[0]) / self.pixel
        out[:, 1] = self.height - (p[:, 1] - self.lower[1]) / self.pixel
        return out

    def image(self) -> np.ndarray:
        """(H, W, 3) uint8: the trails over the background (a view, valid until the next draw)."""
        return self._out


@numba.njit(**JIT)
def trail_kernel(rgb, background, fade, a, b, colours, line_px, out):
    """Fade rgb (H, W, 3) float32 toward background by `fade`, draw the segments a -> b ((M, 2)
    pixel coordinates, column then row) in colours (M, 3) uint8, and write out (H, W, 3) uint8.
    A segment is sampled every pixel along its longer axis, ends included; each sample stamps a
    line_px x line_px square (its top-left pixel the sample's)."""
    h, w, _ = rgb.shape
    for i in range(h):
        for j in range(w):
            for c in range(3):
                rgb[i, j, c] = background[c] + (rgb[i, j, c] - background[c]) * fade
    for m in range(a.shape[0]):
        dx = b[m, 0] - a[m, 0]
        dy = b[m, 1] - a[m, 1]
        n = int(math.ceil(max(abs(dx), abs(dy)))) + 1
        for s in range(n):
            t = s / (n - 1) if n > 1 else 0.0
            j0 = int(math.floor(a[m, 0] + dx * t))
            i0 = int(math.floor(a[m, 1] + dy * t))
            for i in range(max(i0, 0), min(i0 + line_px, h)):
                for j in range(max(j0, 0), min(j0 + line_px, w)):
                    for c in range(3):
                        rgb[i, j, c] = colours[m, c]
    for i in range(h):
        for j in range(w):
            for c in range(3):
                out[i, j, c] = np.uint8(min(max(rgb[i, j, c], 0.0), 255.0))


def trail_reference(rgb, background, fade, a, b, colours, line_px=1):
    """trail_kernel in numpy (the test's reference): returns (rgb, out) without touching inputs."""
    rgb = background + (rgb - background) * np.float32(fade)
    n = np.ceil(np.max(np.abs(b - a), axis=1)).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(a)), n)
    start = np.cumsum(n) - n
    t = (np.arange(len(seg)) - start[seg]) / np.maximum(n[seg] - 1, 1)
    p = a[seg] + (b[seg] - a[seg]) * t[:, None]
    j0 = np.floor(p[:, 0]).astype(np.int64)
    i0 = np.floor(p[:, 1]).astype(np.int64)
    h, w, _ = rgb.shape
    for k in range(len(seg)):  # in order, so a later segment overwrites an earlier one
        rgb[max(i0[k], 0):max(min(i0[k] + line_px, h), 0), max(j0[k], 0):max(min(j0[k] + line_px, w), 0)] = colours[seg[k]]
    return rgb, np.clip(rgb, 0, 255).astype(np.uint8)


def scene_view(dimension: int, lower, upper, gravity=None, fov_deg: float = 50.0) -> View:
    """2D: straight down on the plane z = 0, +y up on the screen, the whole domain in view.
    3D: from the front and above, up against gravity's main axis (no gravity given, a scene of
    smoke or fire: +y, their up, as flowsim_core.fire's buoyancy and the rings' default axis)."""
    lo = np.zeros(3)
    hi = np.zeros(3)
    lo[: len(lower)] = lower
    hi[: len(upper)] = upper
    centre = (lo + hi) / 2
    extent = hi - lo
    fov = math.radians(fov_deg)
    if dimension == 2:
        # fit the longer side: a browser window is wider than tall, so allow for an aspect of 1.6
        half = max(extent[1] / 2, extent[0] / 2 / 1.6) * 1.1
        dist = half / math.tan(fov / 2)
        return View("+y", (centre[0], centre[1], dist), (centre[0], centre[1], 0.0), (0.0, 1.0, 0.0), fov)
    g = np.array([0.0, -1.0, 0.0]) if gravity is None else np.asarray(gravity, dtype=np.float64)
    axis = int(np.argmax(np.abs(g))) if np.any(g) else 2
    sign = 1.0 if g[axis] <= 0 else -1.0  # up is against gravity
    up = np.zeros(3)
    up[axis] = sign
    # look from the side across the longest horizontal axis, a little from above
    horiz = [a for a in range(3) if a != axis]
    long_axis = max(horiz, key=lambda a: extent[a])
    side = [a for a in horiz if a != long_axis][0]
    radius = 0.5 * float(np.linalg.norm(extent))
    dist = radius / math.tan(fov / 2) * 0.9
    direction = np.zeros(3)
    direction[side] = 1.0
    direction[axis] = sign * 0.8
    direction[long_axis] = -0.35
    direction /= np.linalg.norm(direction)
    position = centre + dist * direction
    return View(f"{'+' if sign > 0 else '-'}{'xyz'[axis]}", tuple(position), tuple(centre), tuple(up), fov)


def plane_pose(lower, upper, z: float = 0.0) -> tuple[tuple[float, float, float], float, float]:
    """(centre, width, height) of an image covering the 2D domain in the plane z."""
    lo = np.asarray(lower, dtype=np.float64)[:2]
    hi = np.asarray(upper, dtype=np.float64)[:2]
    c = (lo + hi) / 2
    return (float(c[0]), float(c[1]), float(z)), float(hi[0] - lo[0]), float(hi[1] - lo[1])


def rotation_to_euler_xyz(R: np.ndarray) -> tuple[float, float, float]:
    """Degrees (rx, ry, rz) with R = Rz Ry Rx (obstacles' convention: extrinsic x, then y, then z)."""
    ry = -math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    if abs(math.cos(ry)) > 1e-9:
        rx = math.atan2(float(R[2, 1]), float(R[2, 2]))
        rz = math.atan2(float(R[1, 0]), float(R[0, 0]))
    else:  # gimbal lock: put it all in rx
        rx = math.atan2(-float(R[1, 2]), float(R[1, 1]))
        rz = 0.0
    return math.degrees(rx), math.degrees(ry), math.degrees(rz)
