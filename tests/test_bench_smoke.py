"""`flowsim bench smoke`: the 3D workload holds its rings, and its rows carry the fields the
benchmark tables read; --dimension picks the workload (2D by default). Tiny sizes: no timing is
asserted (speed is measured by the benchmark command, not by a test)."""

import functools
import json

import pytest

from flowsim_app.bench import smoke as bench
from flowsim_app.cli import main
from flowsim_core import SmokeParams

TINY_3D = dict(n_particles=1500, n_rings=4, nodes=16, grid_px=8, clocks=3, repeats=1)
TINY_2D = dict(n_particles=1500, n_eddies=5, image_px=16, clocks=3, repeats=1)


def test_the_3d_workload_holds_its_rings_and_nodes_at_every_timed_clock():
    row = bench.bench_smoke_3d(**TINY_3D)
    # held: no births, decay nor removal, resampling off, a closed box: the counts are means over
    # the timed clocks, so any change in any clock would move them off the whole numbers
    assert row["rings"] == 4 and row["nodes"] == 4 * 16
    # topped up to n before each clock; the source's refill may add up to its 150 particles beyond
    assert 1500 <= row["particles"] <= 1650
    assert row["dimension"] == 3 and row["grid_px"] == 8
    assert row["clocks_per_s"] == pytest.approx(1e3 / row["ms_per_clock"], rel=1e-12)
    assert row["ms_step"] + row["ms_grid"] == pytest.approx(row["ms_per_clock"], rel=1e-9)
    for phase in ("field", "bin", "move", "collide", "refill", "eddies"):
        assert row[f"ms_{phase}"] > 0.0, phase
    # the tracer round the workload's fastest core at 1/30 s: omega dt ~ 1.1, far past 1 % a turn
    assert row["ring_core_drift"] > 0.01


def test_the_3d_workload_is_chimney_3ds_rings_held():
    params = SmokeParams.from_table(bench.smoke_3d_table(1000, 50, 32, "midpoint"), dimension=3)
    rings = params.eddies
    assert (rings.initial, rings.nodes, rings.max_rings, rings.spawn_rate, rings.decay) == (50, 32, 50, 0.0, 1.0)
    assert rings.merge_below == 0.0 and rings.split_above == 1000.0  # resampling off: the node count holds


def test_dimension_3_benches_the_rings_and_the_default_stays_2d(monkeypatch, capsys):
    monkeypatch.setattr(bench, "bench_smoke_3d", functools.partial(bench.bench_smoke_3d, **TINY_3D))
    monkeypatch.setattr(bench, "bench_smoke", functools.partial(bench.bench_smoke, **TINY_2D))
    assert main(["bench", "smoke", "--dimension", "3", "--json", "--repeats", "1"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert {r["integrator"] for r in rows} == {"midpoint", "extrapolated"}
    for row in rows:
        assert row["model"] == "smoke" and row["dimension"] == 3 and row["rings"] == 4
        assert 1500 <= row["particles"] <= 1650 and row["clocks_per_s"] > 0
    assert main(["bench", "smoke", "--json", "--repeats", "1"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert all("eddies" in r and "rings" not in r and "dimension" not in r for r in rows)  # the 2D rows as they were
