"""Soak: one browser watching a running viewer; the server's resident memory sampled every
SAMPLE_S, its trend fitted, and the simulation's energy finite at every sample.

Its length: 60 s by default (6 samples), so that it runs in every test run; FLOWSIM_SOAK=1 makes it
5 minutes (30 samples), FLOWSIM_SOAK=<seconds> any length (3600: the nightly hour).

The bound on the trend: the leaks it watches for, uncapped, grow the server by 50-150 MB a minute (a recording
2.6 MB/s, departed browsers' uploads ~100 MB a cycle); a frame kept each time would be ~30 MB a
minute at this scene and rate. What grows legitimately is small and stops: the charts keep their
last panel.HISTORY samples (5 minutes), and the allocator's noise from one sample to the next is a
MB or two (numpy arrays and websocket buffers freed and reused). Measured: +1 to +2.5 MB a minute
over the first 5 minutes, flat after. A fitted slope of at most MAX_SLOPE_MB_PER_MIN lies above
that and far below each of those leaks. The viewer runs in this process, with its client: what is
measured is all of it. Sampling starts after WARM_UP_S of watching: run after tests that start no
viewer in this process (the headless ones), the first 30 s grew 6 MB (numba's compilations, the
first frames' buffers) and then stayed flat, which a 60-second fit read as 6.7 MB a minute.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from flowsim_app.viewer import Viewer
from tests.hostile.viser_client import HostileClient

SAMPLE_S = 10.0
WARM_UP_S = 20.0  # watched before the first sample: the first viewer of a process compiles and fills its caches
MAX_SLOPE_MB_PER_MIN = 6.0  # 0.1 MB/s: see the docstring


def soak_seconds() -> float:
    flag = os.environ.get("FLOWSIM_SOAK", "")
    if not flag:
        return 60.0
    return 300.0 if flag == "1" else float(flag)


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def mean_energy(viewer: Viewer) -> float:
    """½|v|² averaged over the water, J/kg, read from a copy (the simulation thread steps on)."""
    velocities = np.array(viewer.sim.water.velocities, dtype=np.float64, copy=True)
    with np.errstate(all="ignore"):
        return 0.5 * float(np.mean(np.einsum("ij,ij->i", velocities, velocities)))


def test_one_watcher_keeps_memory_flat_and_energy_finite(tmp_path):
    seconds = soak_seconds()
    samples = max(3, int(round(seconds / SAMPLE_S)))
    v = Viewer("channel-circle", port=0, out_dir=tmp_path, sim_threads=1, log=lambda line: None)
    v.start()
    try:
        v.wait_ready(120)
        with HostileClient(v.port) as watcher:
            watcher.wait_frames(1)
            time.sleep(WARM_UP_S)
            start = time.monotonic()
            times, rss, energy, frames = [], [], [], []
            for i in range(1, samples + 1):
                time.sleep(max(0.0, start + i * SAMPLE_S - time.monotonic()))
                times.append(time.monotonic() - start)
                rss.append(rss_mb())
                energy.append(mean_energy(v))
                frames.append(watcher.frames)
                assert v.fatal is None and not watcher.closed and watcher.error is None
            slope = np.polyfit(np.array(times) / 60.0, np.array(rss), 1)[0]  # MB a minute
        report = ", ".join(f"{t:.0f} s: {m:.0f} MB, {e:.3g} J/kg" for t, m, e in zip(times, rss, energy))
        print(f"resident memory {slope:+.2f} MB a minute over {times[-1]:.0f} s: {report}")
        assert all(math.isfinite(e) for e in energy), report
        assert all(b > a for a, b in zip(frames, frames[1:])), f"frames stopped: {frames}"
        assert slope <= MAX_SLOPE_MB_PER_MIN, f"memory grows {slope:.1f} MB a minute: {report}"
    finally:
        v.stop()
