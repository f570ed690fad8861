"""3D water drawn as a surface: a triangle mesh reconstructed from the particles (splashsurf's
Python bindings, pysplashsurf), on a thread of its own, never the simulation's.

  * `reconstruct(points, spacing, cube)` is the mesh of one frame's particles, or None where no
    surface can be built (too few particles, spray alone): the points show instead.
  * `SurfaceGovernor` sets how often a surface is built and how fine: at most MAX_RATE a second,
    its compute time within BUDGET of one core's wall time, and BYTE_RATE bytes a second to all
    browsers together (viser sends every scene node to every browser). Short of either, or of CPU
    (a reconstruction that waits for a core takes longer than its compute time), it first lowers
    its rate, down to MIN_RATE, then its resolution (a coarser marching-cubes grid), before it
    would take time from the simulation. While the simulation runs behind real time, it builds
    at MIN_RATE at most: the cores it would spend above that are the simulation's.
  * `SurfaceWorker` is the thread: it takes the latest frame's particles (an older frame not
    begun is dropped), builds its surface and keeps the latest one for the stream thread.

pysplashsurf holds the GIL for a whole reconstruction (tens of ms), which would stall the
simulation thread between its kernels; so the worker does not call it in this process but in a
child process running this file (`python -I surface.py`: no other module of the package is
imported there), at a lower priority, on one thread, over pipes. Hence this module imports no
other module of the viewer.
"""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

# splashsurf's reconstruction (Löschner et al. 2023). pysplashsurf 0.14's reconstruct_surface
# takes the smoothing length and the cube size in multiples of the particle radius (its
# docstring says absolute; a lattice block's volume, tests/test_viewer_surface.py, says
# otherwise). The particle radius is half the lattice spacing h, so that a block of water on its
# lattice reads as the block: each particle's share of it is a cube of side h.
RADIUS_PER_SPACING = 0.5
SMOOTHING_LENGTH = 2.0  # × the particle radius: the kernel reaches 2 h, the lattice's second neighbours
ISO_THRESHOLD = 0.6  # of the normalised colour field
CUBE_SIZES = (1.5, 2.0, 2.5, 3.0)  # × the particle radius: the marching-cubes grid, finest first
# cubes along each side of splashsurf's dense subdomains (its default 64): a sheet of water a few
# cells deep fills little of a 64-cube block. `python -m tools.surface_cost` at the finest grid:
# stream-3d's cheapest rung (13.4k particles, chosen on it) 51.6 against 62.6 ms; dam-break-3d's
# draft (10.4k, not chosen on it) 38.0 against 49.0 ms (docs/benchmarks.md)
SUBDOMAIN_CUBES = 32
MIN_PARTICLES = 8  # fewer: no surface
# A particle is of a body of water when its SPH density is at least this fraction of the rest
# density; an isolated particle reads 1/pi of it (0.32), a pair 0.40, a row 0.48, inside a
# block 1.0 and on its corners 0.6.
BODY_DENSITY = 0.5
MIN_BODY = 8  # particles of a body of water: fewer, and the water is spray alone (points show)
REST_DENSITY = 1000.0  # what splashsurf's densities are in: only their ratio to it is read

# the governor's defaults
MAX_RATE = 20.0  # surfaces per second at most (the stream's frames come at 30)
MIN_RATE = 10.0  # below this the resolution goes down before the rate does
# of one core's wall time, the reconstructions' share at most: stream-3d's draft (13.4k particles,
# about 42 ms a surface) gets 11.5-12.7 surfaces a second for 18-25 % of its real-time factor with
# points alone (a quarter of a core: 5.7-5.9 a second for 8-11 %; docs/benchmarks.md)
BUDGET = 0.5
# bytes per second of surfaces, to every websocket together: 30 browsers get over 5 a second of
# stream-3d's cheapest rung at its coarser grids (0.22 MB a surface: 6.4 a second, docs/benchmarks.md)
BYTE_RATE = 32e6
HOLD = 2.0  # s between two changes of resolution
REFINE_MARGIN = 1.25  # a finer grid is taken back when its rate would be this × MIN_RATE
MEMORY = 30.0  # s a finer grid's measured cost is trusted for
SMOOTHING = 0.3  # weight of the newest cost in the running mean

# what the stream thread shows: blue, lit, translucent; both sides drawn, so that where the
# water is deep the eye looks through two layers (0.55 each: 0.8 in all) and sees it darker,
# while an obstacle in it, behind one layer only, shows through
SURFACE_COLOUR = (25, 105, 205)
SURFACE_OPACITY = 0.55


def particle_radius(spacing: float) -> float:
    return RADIUS_PER_SPACING * float(spacing)


def splashsurf_options(spacing: float, cube: float) -> dict:
    """pysplashsurf.reconstruct_surface's settings for particles on a lattice of `spacing` h (m),
    on a grid of `cube` particle radii."""
    return dict(particle_radius=particle_radius(spacing), rest_density=REST_DENSITY,
                smoothing_length=SMOOTHING_LENGTH, cube_size=float(cube), iso_surface_threshold=ISO_THRESHOLD,
                subdomain_num_cubes_per_dim=SUBDOMAIN_CUBES, multi_threading=False)  # one thread: the simulation has the cores


def reconstruct(points: np.ndarray, spacing: float, cube: float = CUBE_SIZES[0]):
    """The surface of the water whose particles are `points` ((N, 3), m) on a lattice of
    `spacing` h (m), on a grid of `cube` particle radii: (vertices (V, 3) float32, faces (F, 3)
    uint32, outward), or None where there is no body of water to draw (fewer than MIN_BODY
    particles of one, an empty mesh). Rows that are not finite are left out. What pysplashsurf
    raises is raised."""
    import pysplashsurf  # here: the viewer runs on (points only) without it

    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    pts = np.ascontiguousarray(pts[np.isfinite(pts).all(axis=1)])
    if len(pts) < MIN_PARTICLES:
        return None
    result = pysplashsurf.reconstruct_surface(pts, **splashsurf_options(spacing, cube))
    densities = np.asarray(result.particle_densities)
    if np.count_nonzero(densities >= BODY_DENSITY * REST_DENSITY) < MIN_BODY:
        return None
    vertices = np.ascontiguousarray(result.mesh.vertices, dtype=np.float32)
    faces = np.ascontiguousarray(result.mesh.triangles, dtype=np.uint32)
    if len(faces) == 0 or len(vertices) == 0:
        return None
    return vertices, faces


@dataclass
class Built:
    """One reconstruction: its mesh (None: no surface), its wall time and its compute time (s),
    and what it raised."""

    mesh: tuple | None
    seconds: float
    cpu: float = 0.0
    error: str | None = None

    @property
    def nbytes(self) -> int:
        """What it costs to send (viser sends float32 vertices and uint32 faces)."""
        return 0 if self.mesh is None else int(self.mesh[0].nbytes + self.mesh[1].nbytes)


def build(points: np.ndarray, spacing: float, cube: float) -> Built:
    """`reconstruct`, timed, with what it raised as a line instead of raising. Its compute time
    is the process's CPU time (pysplashsurf runs it on a thread of its own, one at a time): in the
    child, which does nothing else, the reconstruction's."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        mesh, error = reconstruct(points, spacing, cube), None
    except Exception as exc:  # noqa: BLE001 - whatever stops a surface, the points show instead
        mesh, error = None, f"{type(exc).__name__}: {exc}"
    return Built(mesh, time.perf_counter() - t0, time.process_time() - c0, error)


# ------------------------------------------------------------------------------------------------
# the child process: this file run as a script, speaking over its stdin and stdout

_ASK = struct.Struct("<qdd")  # particles N, spacing, cube; then N × 3 float32
_ANSWER = struct.Struct("<qqqdd")  # kind (0 mesh, 1 none, 2 error), V (or the error's bytes), F, wall, cpu
_READY = b"surface ready\n"


def _read_exact(stream, n: int) -> bytes | None:
    data = bytearray()
    while len(data) < n:
        chunk = stream.read(n - len(data))
        if not chunk:
            return None
        data += chunk
    return bytes(data)


def serve(inp, out) -> None:
    """The child's loop: a request of particles in, its Built out, until its input ends."""
    try:
        os.nice(10)  # the simulation goes first when the cores are short
    except (AttributeError, OSError):
        pass
    try:
        import pysplashsurf  # noqa: F401 - said once here, rather than raised with every surface
    except ImportError as exc:
        out.write(f"surface unavailable: {exc}\n".encode())
        out.flush()
        return
    out.write(_READY)
    out.flush()
    while True:
        head = _read_exact(inp, _ASK.size)
        if head is None:
            return
        n, spacing, cube = _ASK.unpack(head)
        body = _read_exact(inp, 12 * n)
        if body is None:
            return
        built = build(np.frombuffer(body, np.float32).reshape(n, 3), spacing, cube)
        if built.mesh is not None:
            v, f = built.mesh
            out.write(_ANSWER.pack(0, len(v), len(f), built.seconds, built.cpu))
            out.write(v.tobytes())
            out.write(f.tobytes())
        elif built.error is None:
            out.write(_ANSWER.pack(1, 0, 0, built.seconds, built.cpu))
        else:
            message = built.error.encode()[:2000]
            out.write(_ANSWER.pack(2, len(message), 0, built.seconds, built.cpu))
            out.write(message)
        out.flush()


class ChildBuilder:
    """`build` in the child process, called like it; started at the first call, started again
    after it died (then this surface is None, and the error says why)."""

    def __init__(self):
        self._proc: subprocess.Popen | None = None
        self.unavailable: str | None = None  # why the child cannot build surfaces at all

    def __call__(self, points: np.ndarray, spacing: float, cube: float) -> Built:
        if self.unavailable is not None:
            return Built(None, 0.0, error=self.unavailable)
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        try:
            proc = self._started()
            if proc is None:
                return Built(None, 0.0, error=self.unavailable)
            proc.stdin.write(_ASK.pack(len(pts), float(spacing), float(cube)))
            proc.stdin.write(memoryview(pts).cast("B"))
            proc.stdin.flush()
            head = _read_exact(proc.stdout, _ANSWER.size)
            if head is None:
                raise EOFError("the surface process ended")
            kind, a, b, seconds, cpu = _ANSWER.unpack(head)
            if kind == 0:
                v = np.frombuffer(_read_exact(proc.stdout, 12 * a), np.float32).reshape(a, 3)
                f = np.frombuffer(_read_exact(proc.stdout, 12 * b), np.uint32).reshape(b, 3)
                return Built((v, f), seconds, cpu)
            if kind == 1:
                return Built(None, seconds, cpu)
            return Built(None, seconds, cpu, _read_exact(proc.stdout, a).decode(errors="replace"))
        except (OSError, EOFError, ValueError, TypeError) as exc:
            self.close()
            return Built(None, 0.0, error=f"the surface process failed ({type(exc).__name__}: {exc}); it restarts")

    def _started(self) -> subprocess.Popen | None:
        if self._proc is not None and self._proc.poll() is None:
            return self._proc
        # -I: the child's path is the environment's, not this file's folder (whose modules would
        # shadow others by their names), and it reads no PYTHON* variable
        # one thread in all: splashsurf's pool (rayon) and numpy's BLAS would otherwise start one per
        # core even with multi_threading off (a reconstruction then reads up to twice its wall time in CPU)
        one_thread = {name: "1" for name in ("RAYON_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        proc = subprocess.Popen([sys.executable, "-I", os.path.abspath(__file__)], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env={**os.environ, **one_thread})
        line = proc.stdout.readline()
        if line != _READY:
            proc.kill()
            proc.wait()
            self.unavailable = line.decode(errors="replace").strip() or "the surface process did not start"
            return None
        self._proc = proc
        return proc

    @property
    def started(self) -> bool:
        """Whether the child process is running (it starts at the first build, ends at close)."""
        return self._proc is not None and self._proc.poll() is None

    def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            proc.stdin.close()  # its loop ends at the end of its input
            proc.wait(timeout=2.0)
        except Exception:  # noqa: BLE001 - a stuck or broken child is killed
            proc.kill()
            proc.wait()


# ------------------------------------------------------------------------------------------------
# how often and how fine


@dataclass
class SurfaceGovernor:
    """The surfaces' rate and resolution. Every reconstruction reports its compute time, its wall
    time and its bytes (`record`); `wait(now, clients)` says how long until the next may start.
    The rate allowed is the least of MAX_RATE, the budget's (BUDGET / a reconstruction's compute
    time) and the bytes' (BYTE_RATE / (a surface's bytes × browsers)), each a running mean; one
    reconstruction at a time, the rate reached is at most 1 / its wall time too. Where that is
    below `min_rate` the grid coarsens a step (each level is held at least `hold` seconds); it
    refines again when the finer grid's rate, as last measured there (scaled by the particle
    count) or else as this grid's scaled by the cubes' area (an overestimate of the cost: part of
    the work is per particle), would be REFINE_MARGIN × `min_rate`."""

    budget: float = BUDGET
    max_rate: float = MAX_RATE
    min_rate: float = MIN_RATE
    byte_rate: float = BYTE_RATE
    cubes: tuple[float, ...] = CUBE_SIZES
    hold: float = HOLD
    level: int = 0
    cpu: float | None = None  # s of compute a reconstruction, the running mean at this level
    wall: float = 0.0  # s of wall time a reconstruction, the running mean at this level
    nbytes: float = 0.0  # bytes a surface, the running mean at this level
    count: int = 0  # particles in the last reconstruction
    last_start: float = -math.inf
    changed_at: float = -math.inf
    measured: dict = field(default_factory=dict)  # level -> ((cpu, wall, bytes), count, when)

    @property
    def cube(self) -> float:
        return self.cubes[self.level]

    def rate(self, clients: int, cpu: float | None = None, nbytes: float | None = None) -> float:
        """Surfaces per second allowed at `cpu` s of compute and `nbytes` each (default: this level's)."""
        cpu = self.cpu if cpu is None else cpu
        nbytes = self.nbytes if nbytes is None else nbytes
        rate = self.max_rate
        if cpu is not None and cpu > 0:
            rate = min(rate, self.budget / cpu)
        if nbytes > 0:
            rate = min(rate, self.byte_rate / (nbytes * max(1, int(clients))))
        return rate

    def reached(self, clients: int, cpu: float | None = None, wall: float | None = None,
                nbytes: float | None = None) -> float:
        """Surfaces per second reached: the rate allowed, and one at a time."""
        wall = self.wall if wall is None else wall
        rate = self.rate(clients, cpu, nbytes)
        return min(rate, 1.0 / wall) if wall > 0 else rate

    def wait(self, now: float, clients: int, behind: bool = False) -> float:
        """Seconds until the next reconstruction may start (0: now); `behind`: the simulation runs
        behind real time, and the surfaces go at `min_rate` at most."""
        rate = self.rate(clients)
        return max(0.0, self.last_start + 1.0 / (min(rate, self.min_rate) if behind else rate) - now)

    def started(self, now: float) -> None:
        self.last_start = now

    def record(self, now: float, cpu: float, wall: float, nbytes: int, count: int, clients: int) -> None:
        """A reconstruction at this level took `cpu` s of compute and `wall` s in all, and made
        `nbytes` from `count` particles."""
        if self.changed_at == -math.inf:
            self.changed_at = now  # the first level too is held `hold` seconds, on more than one sample
        if self.cpu is None:
            self.cpu, self.wall, self.nbytes = float(cpu), float(wall), float(nbytes)
        else:
            self.cpu += SMOOTHING * (float(cpu) - self.cpu)
            self.wall += SMOOTHING * (float(wall) - self.wall)
            self.nbytes += SMOOTHING * (float(nbytes) - self.nbytes)
        self.count = int(count)
        self.measured[self.level] = ((self.cpu, self.wall, self.nbytes), self.count, now)
        if now - self.changed_at < self.hold:
            return
        if self.reached(clients) < self.min_rate and self.level < len(self.cubes) - 1:
            self._change(self.level + 1, now)
        elif self.level > 0 and self.reached(clients, *self._finer(now)) >= REFINE_MARGIN * self.min_rate:
            self._change(self.level - 1, now)

    def _finer(self, now: float) -> tuple[float, float, float]:
        """(cpu, wall, bytes) of a reconstruction one level finer, as predicted."""
        past = self.measured.get(self.level - 1)
        if past is not None and now - past[2] <= MEMORY and past[1] > 0:
            scale = self.count / past[1]
            return tuple(x * scale for x in past[0])
        area = (self.cube / self.cubes[self.level - 1]) ** 2
        return self.cpu * area, self.wall * area, self.nbytes * area

    def _change(self, level: int, now: float) -> None:
        self.level, self.changed_at = level, now
        self.cpu, self.wall, self.nbytes = None, 0.0, 0.0


# ------------------------------------------------------------------------------------------------
# the thread


@dataclass(frozen=True)
class Surface:
    """A surface built from frame (`gen`, `serial`, `step`)'s particles: `mesh` (vertices, faces),
    or None where none could be built (then the points show). `number` counts the surfaces."""

    gen: int
    serial: int
    step: int
    mesh: tuple | None
    number: int
    cube: float


class SurfaceWorker:
    """The thread that builds the surfaces (`run`). The stream thread `submit`s each frame's
    particles and shows `latest()`. `on_ready()` is called after each new surface; `clients()`
    counts the browsers; `behind()` says whether the simulation runs behind real time;
    `build(points, spacing, cube) -> Built`, what it builds each surface by, is the child
    process's (ChildBuilder) unless given."""

    def __init__(self, *, log: Callable[[str], None] = print, clients: Callable[[], int] = lambda: 1,
                 on_ready: Callable[[], None] = lambda: None, build: Callable | None = None,
                 governor: SurfaceGovernor | None = None, clock: Callable[[], float] = time.perf_counter,
                 behind: Callable[[], bool] = lambda: False):
        self._log = log
        self._clients = clients
        self._behind = behind
        self._on_ready = on_ready
        self.build = build if build is not None else ChildBuilder()
        self.governor = governor or SurfaceGovernor()
        self._clock = clock
        self._cv = threading.Condition()
        self._job: tuple | None = None  # ((gen, serial, step), positions, spacing): the latest
        self._done: tuple | None = None  # the key of the latest one built
        self._latest: Surface | None = None
        self._number = 0
        self._told: set[str] = set()  # errors logged already (once each)

    def submit(self, gen: int, serial: int, step: int, positions: np.ndarray, spacing: float) -> None:
        """Stream thread: build a surface of these particles (not mutated after), superseding any
        not begun yet."""
        with self._cv:
            self._job = ((gen, serial, step), positions, float(spacing))
            self._cv.notify()

    def latest(self) -> Surface | None:
        return self._latest

    def wake(self) -> None:
        """The thread looks at its stop event now (rather than within a quarter of a second)."""
        with self._cv:
            self._cv.notify()

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            with self._cv:
                job = self._job
                if job is None or job[0] == self._done:
                    self._cv.wait(0.25)
                    continue
                wait = self.governor.wait(self._clock(), self._clients(), self._behind())
                if wait > 0:
                    self._cv.wait(wait)  # a newer frame may come meanwhile: the newest is built
                    continue
            self.step(job)
        self.close()

    def step(self, job: tuple) -> Surface:
        """Build `job`'s surface now (the thread, or a test on its own clock)."""
        (gen, serial, step), positions, spacing = job
        g = self.governor
        g.started(self._clock())
        cube = g.cube
        try:
            built = self.build(positions, spacing, cube)
        except Exception as exc:  # noqa: BLE001 - a builder that raises: the points show
            built = Built(None, 0.0, error=f"{type(exc).__name__}: {exc}")
        if built.error is not None and built.error not in self._told and len(self._told) < 20:
            self._told.add(built.error)
            self._log(f"no water surface, the points show instead: {built.error}")
        g.record(self._clock(), built.cpu, built.seconds, built.nbytes, len(positions), self._clients())
        self._number += 1
        surface = Surface(gen, serial, step, built.mesh, self._number, cube)
        self._latest = surface
        self._done = job[0]
        try:
            self._on_ready()
        except Exception as exc:  # noqa: BLE001
            self._log(f"surface: on_ready: {exc}")
        return surface

    def close(self) -> None:
        close = getattr(self.build, "close", None)
        if close is not None:
            close()


if __name__ == "__main__":
    # the answers go out on a copy of stdout; stdout itself becomes stderr (discarded by the
    # parent), so that nothing a library prints can get in among them
    answers = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    serve(sys.stdin.buffer, answers)
