"""The sweep runner: results in order, cached by config and code version, through any executor."""

import json
from concurrent.futures import ThreadPoolExecutor

from flowsim_app.sweep import Point, executor_for, run_points

CALLS = []


def square(x: float, fail: bool = False) -> dict:
    """A measure: plain numbers in, plain numbers out."""
    CALLS.append(x)
    if fail:
        raise ValueError("this point fails\nsecond line")
    return {"square": x * x}


def points(xs):
    return [Point("test_sweep:square", {"x": x}, {"series": "s"}) for x in xs]


def test_results_come_in_order_and_the_cache_serves_a_rerun(tmp_path):
    with executor_for(None, workers=2) as pool:  # the local process pool flowsim chart uses
        rows = run_points(points([3.0, 1.0, 2.0]), pool, tmp_path)
    assert [r["square"] for r in rows] == [9.0, 1.0, 4.0]
    assert rows[0]["series"] == "s" and rows[0]["x"] == 3.0
    assert len(list(tmp_path.glob("*.json"))) == 3
    CALLS.clear()
    with ThreadPoolExecutor(1) as pool:  # threads: CALLS records what this process computes
        again = run_points(points([1.0, 2.0, 3.0, 5.0]), pool, tmp_path)
    assert CALLS == [5.0]  # only the new point ran
    assert [r["square"] for r in again] == [1.0, 4.0, 9.0, 25.0]


def test_a_failing_point_is_a_row_with_its_error_in_one_line(tmp_path):
    with ThreadPoolExecutor(1) as pool:
        rows = run_points([Point("test_sweep:square", {"x": 1.0, "fail": True})], pool, tmp_path)
    assert rows[0]["error"] == "ValueError: this point fails"
    assert json.loads(next(tmp_path.glob("*.json")).read_text())["error"].startswith("ValueError")


def test_a_dask_cluster_at_an_address_runs_the_same_points(tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        with executor_for(cluster.scheduler_address, workers=1) as executor:  # what --scheduler does
            rows = run_points(points([4.0]), executor, tmp_path)
    assert rows[0]["square"] == 16.0
