"""The viewer benchmark at the protocol level: `flowsim-viewer` in its own process, websocket clients
speaking viser's protocol count the frames (a short run: that frames arrive, not how fast)."""

from flowsim_app.bench.viewer import bench_stream


def test_bench_stream_receives_frames_on_every_client():
    result = bench_stream("channel-circle", seconds=1.5, clients=2, warmup=0.5)
    assert result["errors"] == []
    assert len(result["frames_per_s"]) == 2 and min(result["frames_per_s"]) > 0
    assert result["steps_per_s"] > 0 and result["particles"] > 1000
    assert 0 < result["launch_to_first_frame_s"] < 120


def test_ctrl_c_stops_the_viewer_cleanly():
    from flowsim_app.bench.viewer import ViewerProcess

    viewer = ViewerProcess("narrows")
    with viewer:
        assert viewer.url.startswith("http://127.0.0.1:")  # this machine only, unless told otherwise
    assert viewer.proc.returncode == 0
    assert any("stopping" in line for line in viewer.output)
