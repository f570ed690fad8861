"""The frame: what is shown at one moment, copied out of the simulation, and handed to the stream.

  * `make_frame` (simulation thread) copies the particles, the smoke image, the eddies and the
    fire's colours (the core's palette: `Simulation.fire_colours`, the scene's FireParams
    thresholds) into a Frame, with the live panel's statistics (the loop adds its own: the
    margin to the stability bound, the dt in use) and, every MEASURE_EVERY seconds, the charts'
    measures.
  * `FrameStream` is the slot between the threads (the latest frame only: a slow browser skips
    frames, it never queues them) and the stream thread's loop, which shows each new frame and
    refreshes the live panel. Each frame goes to every browser, so the loop spaces them by what
    the last one sent (`BytePace`): all browsers together get at most STREAM_BYTE_RATE.
"""

from __future__ import annotations

import math
import threading
import time
import traceback
from collections.abc import Callable

import numpy as np

from flowsim_core import split_note

from .data import DisplaySettings, Frame, ObstacleView
from .drawing import speeds
from .splats import merge_to_budget, ring_axis, splat_sizes, split_budget

PANEL_EVERY = 0.25  # s between refreshes of the live panel
MEASURE_EVERY = 0.5  # s between samples of the charts' measures
RATE_EVERY = 1.0  # s over which steps per second and the real-time factor are counted
LEDGER = ("emitted", "present", "dissipated", "removed", "left_domain")  # the smoke ledger's entries
# Bytes a second the frames send to all browsers together (the surfaces have their own cap,
# surface.BYTE_RATE). flame-3d's frames are 0.65-0.77 MB (its 20,000 splats, 0.64 MB, the density
# slice and the rings): one browser still gets 30 frames/s, thirty get 14-16 each (#18 asks 10).
# Uncapped, thirty took 0.52 GB/s on loopback and a third of flame-3d's speed; a splat budget at
# its top (100,000) would be five times that.
STREAM_BYTE_RATE = 320e6


class BytePace:
    """When the stream may show its next frame: a frame of `nbytes` sent to `streams` websockets
    at `now` holds the next one back until nbytes x streams / `rate` seconds later. Frames
    published meanwhile supersede one another, so a held stream drops stale frames and never
    blocks the simulation."""

    def __init__(self, rate: float = STREAM_BYTE_RATE):
        self.rate = float(rate)
        self.next_at = -math.inf

    def shown(self, now: float, nbytes: int, streams: int) -> None:
        self.next_at = now + max(int(nbytes), 0) * max(int(streams), 1) / self.rate

    def wait(self, now: float) -> float:
        """Seconds until the next frame may be shown (0: now)."""
        return max(0.0, self.next_at - now)


class StepClock:
    """How fast the simulation goes: the step time (ms, smoothed), steps per second, and the
    real-time factor (simulated seconds per wall second, MODEL.md §4: the wall time counts all the
    simulation thread does, frames and the GIL it shares with the stream included). Kept by the
    simulation thread."""

    def __init__(self):
        self.step_ms = 0.0
        self.steps_per_s = 0.0
        self.rtf = 0.0
        self._mark = (time.perf_counter(), 0, 0.0)
        self._last_measure = 0.0

    def stepped(self, seconds: float) -> None:
        ms = 1e3 * seconds
        self.step_ms = ms if self.step_ms == 0 else 0.9 * self.step_ms + 0.1 * ms

    def count(self, step_count: int, sim_time: float, now: float) -> None:
        t0, n0, s0 = self._mark
        if now - t0 >= RATE_EVERY:
            back = step_count < n0 or sim_time < s0  # a reset, a rollback or a new scene
            self.steps_per_s = 0.0 if back else (step_count - n0) / (now - t0)
            self.rtf = 0.0 if back else (sim_time - s0) / (now - t0)
            self._mark = (now, step_count, sim_time)

    def measure_due(self, now: float) -> bool:
        if now - self._last_measure >= MEASURE_EVERY:
            self._last_measure = now
            return True
        return False


SLICE_FLOOR = 0.02  # cells thinner than this share of the slice's scale are left out (clear)
SLICE_OPACITY = 0.9  # a cell's at the slice's scale and above


def density_slice_of(sim) -> tuple[np.ndarray, np.ndarray, float, int]:
    """A 3D smoke's density grid through the middle of its depth (z), as the cells that hold smoke:
    (centres (K, 3) float32 in the plane z = middle, opacities (K,) float32, the cell's side m, the
    slice's cells nx ny: the most there can be). The opacity grows as the square root of the
    density's share of the 90th percentile of the cells that hold some (a source's box, far denser
    than the plume, would leave the rest faint); cells below SLICE_FLOOR of it are left out, so the
    scene behind stays in sight."""
    image = sim.density_image()[0]  # (ny, nx), top row first
    d = sim.scene.domain
    lo, hi = np.asarray(d.lower, dtype=np.float64), np.asarray(d.upper, dtype=np.float64)
    ny, nx = image.shape
    held = image[image > 0]
    top = float(np.percentile(held, 90)) if held.size else 0.0
    share = np.clip(image / top, 0.0, 1.0) if top > 0 else np.zeros(image.shape)
    rows, cols = np.nonzero(share >= SLICE_FLOOR)
    cell = (hi[0] - lo[0]) / nx
    centres = np.column_stack([lo[0] + (cols + 0.5) * cell, hi[1] - (rows + 0.5) * (hi[1] - lo[1]) / ny,
                               np.full(len(rows), 0.5 * (lo[2] + hi[2]))])
    opacity = (SLICE_OPACITY * np.sqrt(share[rows, cols])).astype(np.float32)
    return centres.astype(np.float32), opacity, float(cell), nx * ny


def make_frame(sim, gen: int, serial: int, obstacles: tuple[ObstacleView, ...], clock: StepClock, now: float,
               live: dict | None = None, smoke_image: bool = True,
               splat_budget: int = int(DisplaySettings.splat_budget), density_slice: bool = False) -> Frame:
    """A copy of what `sim` shows now (simulation thread), with its statistics (`live` added to
    them) and, when due, the charts' measures (the real-time factor among them). The smoke's
    density image (2D) or splats (3D), the costliest copy, only with `smoke_image` (the smoke
    layer is shown); 3D smoke and fire as at most `splat_budget` splats together (splats.py), and
    with `density_slice` the 3D smoke's density grid's middle layer in z as an image."""
    f = Frame(gen=gen, serial=serial, step=sim.step_count, time=sim.time, obstacles=obstacles)
    water, eddies, smoke, fire = sim.water, sim.eddies, sim.smoke, sim.fire
    three_d = sim.scene.dimension == 3
    if water is not None and water.count:
        f.water_pos = water.positions.astype(np.float32)
        f.water_speed = speeds(water.velocities)
        if sim.scene.dimension == 2:
            f.water_ids = water.ids.copy()
    if eddies is not None and hasattr(eddies, "ring_start"):  # 3D: vortex rings (flowsim_core.ring_params)
        f.rings = (np.asarray(eddies.nodes, dtype=np.float32), np.array(eddies.ring_start), np.array(eddies.gamma),
                   np.array(eddies.fixed, dtype=bool), np.array(eddies.strength), ring_axis(sim))
    elif eddies is not None:
        f.eddies = (np.array(eddies.centres), np.array(eddies.radius), np.array(eddies.omega),
                    np.array(eddies.fixed, dtype=bool), np.array(eddies.strength))
    smoke_budget, fire_budget = split_budget(splat_budget, smoke is not None, fire is not None)
    smoke_size, fire_size = splat_sizes(sim.scene)
    if smoke is not None and three_d and density_slice:  # shown with the splats or without them
        f.density_slice = density_slice_of(sim)
    if smoke is not None and smoke_image and three_d:
        f.smoke_splats = merge_to_budget(smoke.positions, smoke.density, smoke_budget, smoke_size)
    elif smoke is not None and smoke_image:
        _, rgb = sim.density_image()
        f.smoke_image = np.ascontiguousarray(rgb, dtype=np.uint8)
    if fire is not None and len(fire.positions) and three_d:
        f.fire_splats = merge_to_budget(fire.positions, np.ones(len(fire.positions)), fire_budget, fire_size,
                                        colours=sim.fire_colours())
    elif fire is not None and len(fire.positions):
        f.fire_pos = np.asarray(fire.positions, dtype=np.float32)
        f.fire_colours = np.asarray(sim.fire_colours(), dtype=np.uint8).copy()
    clock.count(sim.step_count, sim.time, now)
    f.stats = {
        "step": sim.step_count, "time": sim.time, "dt": sim.dt, "step_ms": clock.step_ms,
        "steps_per_s": clock.steps_per_s, "rtf": clock.rtf, "water": 0 if water is None else water.count,
        **(live or {}),
    }
    if eddies is not None:
        f.stats["eddies"] = int(len(eddies.radius))
        f.stats["fixed"] = int(np.count_nonzero(eddies.fixed))
    if smoke is not None:
        f.stats["smoke"] = int(len(smoke.positions))
    if fire is not None:
        f.stats["fire"] = int(len(fire.positions))
    notes = [note for name, rings in sim.ring_states().items() if (note := split_note(name, rings))]
    if notes:
        f.stats["ring_notes"] = notes
    if clock.measure_due(now):
        f.measures = measures(sim)
        f.measures["rtf"] = clock.rtf
    return f


def measures(sim) -> dict:
    """The charts' samples of `sim` now (keys as the charts name them, see live_panel.py)."""
    m = {"t": float(sim.time)}
    water, eddies, smoke, fire = sim.water, sim.eddies, sim.smoke, sim.fire
    if water is not None:
        m["ke"] = mean_kinetic_energy(water.velocities)
        m["penetration_mm"] = 1e3 * sim.obstacles.deepest_penetration(water.positions) if len(sim.obstacles) else 0.0
    if smoke is not None:
        for name in LEDGER:
            m[f"ledger_{name}"] = float(getattr(smoke.ledger, name))
        m["spread"] = density_spread(np.asarray(smoke.positions), np.asarray(smoke.density))
    if eddies is not None:
        m["eddies"] = float(len(eddies.radius))
    if fire is not None:
        m["fire"] = float(len(fire.positions))
    return m


def mean_kinetic_energy(velocities: np.ndarray) -> float:
    """Mean 1/2 |v|^2 over the particles, J/kg (m^2/s^2): a chart that does not grow with N."""
    if velocities is None or len(velocities) == 0:
        return 0.0
    return 0.5 * float(np.mean(np.einsum("ij,ij->i", velocities, velocities)))


def density_spread(positions: np.ndarray, weights: np.ndarray) -> float:
    """The density-weighted RMS distance of smoke from its centre of mass, m."""
    if positions is None or len(positions) == 0:
        return 0.0
    w = np.asarray(weights, dtype=np.float64)
    total = float(w.sum())
    if total <= 0:
        return 0.0
    centre = (positions * w[:, None]).sum(axis=0) / total
    d = positions - centre
    return math.sqrt(float((np.einsum("ij,ij->i", d, d) * w).sum() / total))


class FrameStream:
    """The latest frame, from the simulation thread to the stream thread, and the stream thread's
    loop (`run`). `ready` is set when the first frame was shown."""

    def __init__(self, stop: threading.Event, ready: threading.Event, log: Callable[[str], None]):
        self._stop = stop
        self._ready = ready
        self._log = log
        self._frame: Frame | None = None
        self._new = threading.Event()
        self._times: list[float] = []
        self.frames_shown = 0
        self.first_frame_at: float | None = None

    def publish(self, frame: Frame) -> None:
        """Simulation thread: this frame supersedes any not shown yet."""
        self._frame = frame
        self._new.set()

    def wake(self) -> None:
        self._new.set()

    def latest(self) -> Frame | None:
        """The last frame published (shown or not yet)."""
        return self._frame

    def run(self, show: Callable[[Frame, float], bool], panel: Callable[[dict, float], None],
            sent: Callable[[], tuple[int, int]] = lambda: (0, 1), pace: BytePace | None = None) -> None:
        """The stream thread: `show(frame, now)` each new frame (False: not shown, an older
        session's), and `panel(stats, frames per second)` every PANEL_EVERY seconds. `sent()`:
        (bytes the frame just shown sent, websockets it went to), which `pace` spaces the frames by."""
        pace = pace or BytePace()
        last_panel = 0.0
        while not self._stop.is_set():
            got = self._new.wait(PANEL_EVERY)
            hold = pace.wait(time.perf_counter()) if got else 0.0
            if hold > 0.0:
                self._stop.wait(min(hold, PANEL_EVERY))  # the frames published meanwhile supersede this one
                continue  # _new stays set: the latest frame is shown once the pace allows
            if self._stop.is_set():
                break
            try:
                if got:
                    self._new.clear()
                    frame = self._frame
                    start = time.perf_counter()
                    if frame is not None and self._show(frame, show):
                        pace.shown(start, *sent())
                now = time.perf_counter()
                if now - last_panel >= PANEL_EVERY and self._frame is not None:
                    last_panel = now
                    panel(self._frame.stats, self.rate())
            except Exception:
                self._log("stream thread error:\n" + traceback.format_exc())
                time.sleep(0.2)

    def _show(self, frame: Frame, show: Callable[[Frame, float], bool]) -> bool:
        now = time.perf_counter()
        if not show(frame, now):
            return False
        self.frames_shown += 1
        self._times.append(now)
        if len(self._times) > 120:
            del self._times[:60]
        if self.first_frame_at is None:
            self.first_frame_at = now
            self._ready.set()
        return True

    def rate(self) -> float:
        """Frames shown per second over the last second."""
        now = time.perf_counter()
        return float(sum(1 for t in self._times if now - t <= 1.0))
