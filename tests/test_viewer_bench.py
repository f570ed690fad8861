"""The viewer benchmark at the protocol level: `flowsim-viewer` in its own process, websocket clients
speaking viser's protocol count the frames and read the live panel (a short run: that frames
arrive and the real-time factor is read, not how fast)."""

import pytest

from flowsim_app.bench.viewer import bench_stream


def test_bench_stream_receives_frames_on_every_client_and_reports_the_real_time_factor():
    result = bench_stream("channel-circle", seconds=1.5, clients=2, warmup=0.5, quality="draft")
    assert result["errors"] == []
    assert len(result["frames_per_s"]) == 2 and min(result["frames_per_s"]) > 0
    assert result["steps_per_s"] > 0 and result["particles"] > 100
    assert result["quality"] == "draft" and result["real_time_factor_median"] > 0
    assert 0 < result["launch_to_first_frame_s"] < 120
    # the window's factor is the panel's simulated time over wall time: at the draft's fixed dt, the
    # steps' rate times dt (the panel prints its time to the ms: 1 % of the 1.5 s window's advance)
    from flowsim_core.scenes import load_scene

    dt = load_scene("channel-circle", quality="draft").water.dt
    assert result["real_time_factor_window"] == pytest.approx(result["steps_per_s"] * dt, rel=0.01)


def test_a_smoke_scene_reports_its_smoke_particles_from_the_live_panel():
    # chimney has no water: its count is the smoke's (and the eddies are not particles)
    result = bench_stream("chimney", seconds=1.0, warmup=0.5)
    assert result["errors"] == [] and result["quality"] == "auto"
    assert result["particles"] > 50 and result["particles_timed_mean"] > 50


def test_ctrl_c_stops_the_viewer_cleanly():
    from flowsim_app.bench.viewer import ViewerProcess

    viewer = ViewerProcess("narrows")
    with viewer:
        assert viewer.url.startswith("http://127.0.0.1:")  # this machine only, unless told otherwise
    assert viewer.proc.returncode == 0
    assert any("stopping" in line for line in viewer.output)


def test_against_headless_reports_both_real_time_factors_at_the_viewers_particle_count():
    from flowsim_app.bench.viewer import bench_against_headless

    result = bench_against_headless("channel-circle", seconds=1.5, repeats=1, quality="draft")
    assert result["scene"] == "channel-circle" and result["quality"] == "draft"
    assert result["real_time_factor_median"] > 0 and result["headless_real_time_factor"] > 0
    assert result["ratio"] == result["real_time_factor_median"] / result["headless_real_time_factor"]
    # headless is timed over the simulated stretch the viewer was timed over, so it holds the same
    # water: channel-circle's inflow and outflow keep the count within a few per cent of steady
    assert abs(result["headless_particles"] - result["particles"]) <= 0.05 * result["particles"]
    start, end = result["runs"][0]["sim_time_window"]
    assert end > start >= 0


def test_against_headless_refuses_auto_which_has_no_one_level_to_run_headless(capsys):
    from flowsim_app.bench.viewer import main

    for argv in (["--against-headless"], ["--against-headless", "--quality", "auto"]):
        with pytest.raises(SystemExit) as stop:
            main(argv)
        assert stop.value.code == 2 and "give --quality draft, balanced or accurate" in capsys.readouterr().err
