"""The frame (app/viewer/frame.py): what is copied out of a simulation, its statistics and the
charts' measures."""

import threading
import time

import numpy as np
import pytest

from flowsim_app.viewer.frame import (
    STREAM_BYTE_RATE,
    BytePace,
    FrameStream,
    StepClock,
    density_spread,
    make_frame,
    mean_kinetic_energy,
)
from flowsim_core import Simulation, fire_colours, load_scene


def test_measures():
    assert mean_kinetic_energy(np.array([[3.0, 4.0], [0.0, 0.0]])) == pytest.approx(6.25)  # a mean, not a sum
    assert mean_kinetic_energy(np.zeros((0, 2))) == 0.0
    pts = np.array([[1.0, 0.0], [-1.0, 0.0], [5.0, 5.0]])
    assert density_spread(pts, np.array([1.0, 1.0, 0.0])) == pytest.approx(1.0)


def test_a_fire_frame_is_coloured_by_the_scenes_own_thresholds():
    # thresholds of the scene's own, neither the core's defaults (6 / 12) nor the viewer's old copy (4 / 10)
    scene = load_scene("flame", ("fire.yellow_above=5.0", "fire.white_above=9.0"))
    sim = Simulation(scene, seed=1)
    while len(sim.fire.positions) < 20:
        sim.step()
    n = len(sim.fire.positions)
    sim.fire.pressure[:] = np.linspace(0.0, 12.0, n)
    sim.fire.pressure[:6] = (0.0, 4.9, 5.0, 8.9, 9.0, 12.0)
    f = make_frame(sim, gen=1, serial=0, obstacles=(), clock=StepClock(), now=time.perf_counter())
    assert f.fire_pos.shape == (n, 2) and f.fire_colours.shape == (n, 3) and f.fire_colours.dtype == np.uint8
    np.testing.assert_array_equal(f.fire_colours, fire_colours(sim.fire.pressure, scene.models_params["fire"]))
    red, red2, yellow, yellow2, white, white2 = (tuple(c) for c in f.fire_colours[:6])
    assert red == red2 and yellow == yellow2 and white == white2 and len({red, yellow, white}) == 3
    # the rest of a flame's frame: its smoke image, its eddies, the counts and the first measures
    assert f.smoke_image.dtype == np.uint8 and f.smoke_image.ndim == 3
    assert len(f.eddies) == 5 and f.stats["fire"] == n and f.stats["eddies"] == len(f.eddies[1])
    assert f.measures["fire"] == n and "ledger_emitted" in f.measures and f.measures["t"] == pytest.approx(sim.time)


def test_measures_are_sampled_every_half_second():
    clock = StepClock()
    assert clock.measure_due(100.0) and not clock.measure_due(100.2) and clock.measure_due(100.6)


def test_the_density_image_is_made_only_while_the_smoke_layer_is_shown(monkeypatch):
    """Pay only for what is shown. Record and Snapshot save what the browser shows, so a
    hidden smoke layer is neither shown nor saved, and its splat is not computed."""
    sim = Simulation(load_scene("chimney"), seed=1)
    sim.step()
    calls = []
    real = Simulation.density_image
    monkeypatch.setattr(Simulation, "density_image", lambda self: calls.append(1) or real(self))
    hidden = make_frame(sim, gen=1, serial=0, obstacles=(), clock=StepClock(), now=time.perf_counter(), smoke_image=False)
    assert hidden.smoke_image is None and calls == []
    shown = make_frame(sim, gen=1, serial=1, obstacles=(), clock=StepClock(), now=time.perf_counter())
    assert shown.smoke_image is not None and calls == [1]


def test_a_3d_smoke_frame_carries_its_density_slice_only_when_asked():
    sim = Simulation(load_scene("vortex-ring"), seed=1)
    sim.step()
    plain = make_frame(sim, gen=1, serial=0, obstacles=(), clock=StepClock(), now=time.perf_counter())
    assert plain.smoke_splats is not None and plain.density_slice is None
    sliced = make_frame(sim, gen=1, serial=0, obstacles=(), clock=StepClock(), now=time.perf_counter(),
                        density_slice=True)
    image, _ = sim.density_image()  # the grid's middle layer in z, top row first
    grid = sim.density_grid()
    np.testing.assert_array_equal(image, grid[grid.shape[0] // 2][::-1])
    centres, alpha, side, cells = sliced.density_slice
    assert cells == grid.shape[1] * grid.shape[2]
    d = sim.scene.domain
    assert side == pytest.approx((d.upper[0] - d.lower[0]) / grid.shape[2])
    assert np.allclose(centres[:, 2], 0.5 * (d.lower[2] + d.upper[2]))  # in the middle plane
    assert len(centres) > 10  # the puff lies across the middle layer: the slice is not blank
    # each square is the cell whose density the grid holds: look the centres back up in the image
    col = np.floor((centres[:, 0] - d.lower[0]) / side).astype(int)
    row = np.floor((d.upper[1] - centres[:, 1]) / ((d.upper[1] - d.lower[1]) / image.shape[0])).astype(int)
    assert np.all(image[row, col] > 0)
    # opaque from the slice's scale up, and more so as the density grows
    order = np.argsort(image[row, col], kind="stable")
    assert np.all(np.diff(alpha[order]) >= 0) and alpha.max() == pytest.approx(0.9) and alpha.min() > 0


def test_the_stream_paces_its_frames_by_the_bytes_all_browsers_get():
    # 3D smoke's 20,000 splats, 32 bytes each: one browser is not held back at 30 frames/s, thirty
    # share STREAM_BYTE_RATE (320 MB/s) at 16 frames/s each, over the 10 a second #18 asks of them
    frame = 20_000 * 32
    pace = BytePace()
    pace.shown(100.0, frame, 1)
    assert pace.wait(100.0) == pytest.approx(frame / STREAM_BYTE_RATE) and pace.wait(100.0) < 1 / 30
    pace.shown(100.0, frame, 30)
    assert 1.0 / pace.wait(100.0) == pytest.approx(STREAM_BYTE_RATE / (30 * frame)) and 1.0 / pace.wait(100.0) > 10
    assert pace.wait(100.05) == pytest.approx(30 * frame / STREAM_BYTE_RATE - 0.05) and pace.wait(100.1) == 0.0
    pace.shown(200.0, 0, 0)  # a frame that sent nothing holds nothing back
    assert pace.wait(200.0) == 0.0


def test_a_held_stream_shows_the_latest_frame_once_the_pace_allows():
    stop, shown = threading.Event(), []
    stream = FrameStream(stop, threading.Event(), log=lambda m: None)
    hold = 2.0  # s after each frame (500 MB to one browser at 250 MB/s): longer than any stall of this thread
    pace = BytePace(rate=250e6)
    t = threading.Thread(target=stream.run, args=(lambda f, now: shown.append((f, now)) or True, lambda *a: None,
                                                   lambda: (int(hold * 250e6), 1), pace), daemon=True)
    t.start()
    try:
        stream.publish("first")
        deadline = time.monotonic() + 10
        while not shown and time.monotonic() < deadline:
            time.sleep(0.01)
        for name in ("stale", "staler", "latest"):  # published while the stream is held
            stream.publish(name)
        while len(shown) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        t.join(5)
    assert [f for f, _ in shown] == ["first", "latest"]  # the superseded frames were dropped, not queued
    assert shown[1][1] - shown[0][1] >= hold
