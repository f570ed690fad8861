"""`flowsim bench scenes`: every shipped scene headless for a fixed simulated time, with its real-time
factor (simulated seconds per wall second: the speed a user feels, MODEL.md §4)."""

from __future__ import annotations

import statistics
import time

from flowsim_core import Simulation, load_scene, scene_names

WARMUP_STEPS = 3  # numba's cache loaded and the first allocations made before timing


def particle_count(sim: Simulation) -> int:
    return sum(len(m.positions) for m in (sim.water, sim.smoke, sim.fire) if m is not None)


def bench_scene(name: str, sim_seconds: float = 0.5, windows: int = 5, overrides=(), quality: str = "balanced") -> dict:
    """Run `name` for `sim_seconds` of simulated time after a warm-up, in `windows` equal stretches;
    the real-time factor is the median over the stretches (the host's speed moves within a run)."""
    t0 = time.perf_counter()
    sim = Simulation(load_scene(name, list(overrides), quality=quality))
    setup_s = time.perf_counter() - t0
    for _ in range(WARMUP_STEPS):
        sim.step()
    steps = max(windows, round(sim_seconds / sim.dt))
    per_window = max(1, steps // windows)
    rtfs, rates, counts = [], [], []
    for _ in range(windows):
        t_sim, t_wall = sim.time, time.perf_counter()
        for _ in range(per_window):
            sim.step()
            counts.append(particle_count(sim))
        wall = time.perf_counter() - t_wall
        rtfs.append((sim.time - t_sim) / wall)
        rates.append(per_window / wall)
    rtf = statistics.median(rtfs)
    return {
        "scene": name, "quality": quality, "dimension": sim.scene.dimension, "models": "+".join(sim.scene.models),
        "particles": round(statistics.mean(counts)), "dt": sim.dt, "steps": per_window * windows,
        "steps_per_s": round(statistics.median(rates), 1), "real_time_factor": round(rtf, 4),
        "wall_s_per_sim_s": round(1.0 / rtf, 2), "setup_s": round(setup_s, 2),
    }


def headless_stretch(name: str, start: float, end: float, overrides=(), quality: str = "balanced",
                     window_s: float = 1.0) -> dict:
    """Run `name` headless from its start to simulated time `start`, then time it to `end`: the real-time
    factor is the median over stretches of about `window_s` wall seconds (as the viewer's live panel
    counts it), with the mean particle count over the timed steps."""
    sim = Simulation(load_scene(name, list(overrides), quality=quality))
    while sim.time < start:
        sim.step()
    rtfs, counts = [], []
    t_sim, t_wall = sim.time, time.perf_counter()
    while sim.time < end:
        sim.step()
        counts.append(particle_count(sim))
        now = time.perf_counter()
        if now - t_wall >= window_s:
            rtfs.append((sim.time - t_sim) / (now - t_wall))
            t_sim, t_wall = sim.time, now
    if not rtfs:  # the whole stretch took less than one window
        rtfs.append((sim.time - t_sim) / max(time.perf_counter() - t_wall, 1e-9))
    return {"scene": name, "quality": quality, "real_time_factor": statistics.median(rtfs),
            "particles": round(statistics.mean(counts)) if counts else particle_count(sim)}


def bench_scenes(names=None, sim_seconds: float = 0.5, windows: int = 5, quality: str = "balanced") -> list[dict]:
    return [bench_scene(n, sim_seconds, windows, quality=quality) for n in (names or scene_names())]
