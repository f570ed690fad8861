"""`flowsim chart`: its plan, its rows (errors against references, orders, Pareto fronts) and a tiny
chart end to end through the command line, served from the cache the second time."""

import csv
import math

import pytest

from flowsim_app import sweep
from flowsim_app.chart import plan as planning
from flowsim_app.chart.table import COLUMNS, build_rows
from flowsim_app.cli import main
from flowsim_core.validation import water_methods


def test_the_plan_has_the_default_the_reference_its_twin_and_both_convergence_studies():
    points = planning.plan(["dam-break-2d"])
    flows = [p for p in points if p.args["fn"] == "water_flow"]
    default = [p for p in flows if p.labels["default"]]
    assert len(default) == 1 and default[0].args["overrides"] == []  # the scene as shipped
    h0, dt0 = default[0].labels["spacing_m"], default[0].labels["dt"]
    methods = water_methods("dam-break-2d")  # every method the scene loads with is swept ...
    assert {p.labels["method"] for p in flows} == set(methods)
    for method in methods[:1]:  # ... and the scene's own one converges (the others on channel-circle)
        mine = [p for p in flows if p.labels["method"] == method]
        (ref,) = [p for p in mine if p.labels["study"] == "reference"]
        assert ref.labels["spacing_m"] == pytest.approx(h0 / 2) and ref.labels["dt"] == pytest.approx(dt0 / 8)
        conv_dt = [p for p in mine if p.labels["study"] == "conv-dt"]
        conv_h = [p for p in mine if p.labels["study"] == "conv-h"]
        # each study differs from the reference in one thing only
        assert {p.labels["spacing_m"] for p in conv_dt} == {ref.labels["spacing_m"]} and len(conv_dt) == 3
        assert {p.labels["dt"] for p in conv_h} == {ref.labels["dt"]} and len(conv_h) == 3
        (twin,) = [p for p in mine if p.labels["study"] == "noise"]
        assert twin.labels["dt"] != ref.labels["dt"] and twin.labels["dt"] == pytest.approx(ref.labels["dt"], rel=1e-5)
    assert any(p.args["fn"] == "hydrostatic_column" for p in points)
    assert points[0].labels["study"] in ("reference", "noise")  # the longest first
    assert len(planning.plan(["dam-break-2d"], quick=True)) < len(points) / 2


@pytest.mark.parametrize("name", ["narrows", "channel-circle", "channel-u"])
def test_a_draft_that_is_one_of_the_charts_refinements_is_a_point_measured_as_the_viewer_runs_it(name):
    from flowsim_core.scenes import load_scene

    (draft,) = [p for p in planning.plan([name], quick=True) if p.labels["study"] == "draft"]
    charted = load_scene(name, draft.args["overrides"]).water
    shipped = load_scene(name, quality="draft").water  # what the viewer's Quality control loads
    assert charted.pressure_radius == shipped.pressure_radius  # None: these scenes' reach is R
    for key in ("spacing", "radius", "alpha", "dt", "reference_dt"):
        assert getattr(charted, key) == pytest.approx(getattr(shipped, key), rel=1e-9), key


def test_a_level_of_another_method_is_a_point_of_that_methods_series_as_the_viewer_runs_it():
    from flowsim_core.scenes import load_scene

    # dam-break-3d's draft and accurate levels are PBF (a kernel, a dt, a tank of their own): no
    # refinement of the paper's model reaches them, so each is charted with its own overrides
    levels = {p.labels["study"]: p for p in planning.plan(["dam-break-3d"], quick=True)
              if p.labels["study"] in ("draft", "accurate")}
    assert set(levels) == {"draft", "accurate"}
    for level, point in levels.items():
        shipped = load_scene("dam-break-3d", quality=level)  # what the viewer's Quality control loads
        charted = load_scene("dam-break-3d", point.args["overrides"])
        assert point.labels["method"] == "pbf" and charted.water == shipped.water and charted.domain == shipped.domain
        assert point.labels["dt"] == shipped.water.dt and not point.labels["default"]


def test_a_point_whose_water_blows_up_while_settling_is_a_failed_point_not_an_error():
    from flowsim_app.chart.worker import measure

    # the quick chart's dam-break-3d point at its rule (a) bound: it blows up behind the gate
    r = measure("water_flow", "dam-break-3d", overrides=["water.dt=0.000888"], front=True)
    assert "blew up while settling" in r["failed"] and "error" not in r and r["timed_steps"] == 0


def _result(study, dt, spacing, field, **extra):
    return {"scene": "s", "fn": "water_flow", "method": "paper", "integrator": "", "study": study, "default": study == "default",
            "dt": dt, "spacing_m": spacing, "dt_over_bound": 0.5, "R_over_h": 2.5, "cost": 1.0 / dt, "particles": 1.0 / spacing,
            "field": field, "count_start": 10, "count_end": 10, "closed": True, **extra}


def test_rows_compare_with_the_reference_fit_the_order_and_mark_the_front():
    # errors built as 0.05 dt on one cell: first order in dt, exactly
    ref = _result("reference", 1.0, 1.0, [1.0, 0.0])
    conv = [_result("conv-dt", dt, 1.0, [1.0 + 0.05 * dt, 0.0]) for dt in (8.0, 4.0, 2.0)]
    rows, orders = build_rows([ref, *conv, {**_result("dt", 3.0, 2.0, [1.0, 0.0]), "failed": "runaway"}])
    convergence = [r for r in rows if r["measure"] == "self-convergence"]
    assert [r["error"] for r in convergence if r["study"] == "conv-dt"] == pytest.approx([0.4, 0.2, 0.1])
    assert orders[("s", "paper")]["dt"] == pytest.approx(1.0, abs=0.005)
    assert all(r["order"] == pytest.approx(1.0, abs=0.005) for r in convergence if r["study"] == "conv-dt")
    assert not any(r["study"] == "reference" for r in convergence)  # no run is compared with itself
    (failed,) = [r for r in convergence if r["status"]]
    assert failed["status"].startswith("blew up") and math.isnan(failed["error"])
    counts = [r for r in rows if r["measure"] == "closed-box count"]
    assert counts and all(r["error"] == 0.0 for r in counts)
    # every conv-dt point is cheaper but worse than the next: all are on the front
    assert all(r["pareto"] for r in convergence if r["study"] == "conv-dt")


def tiny_plan(names=None, quick=False):
    """Three chimney points, half a second each: the default, dt at the bound, the fine reference."""
    axes = planning.Axes(dt=(1.0,))
    points = planning.scene_points("chimney", axes, planning.SmokeRun(duration=0.5, snapshots=2, image_px=16))
    return [p for p in points if p.labels["integrator"] == "extrapolated" and p.labels["study"] != "noise"]


def test_a_tiny_chart_runs_end_to_end_on_a_cluster_and_a_rerun_comes_from_the_cache(tmp_path, monkeypatch, capsys):
    from dask.distributed import LocalCluster

    monkeypatch.setattr(planning, "plan", tiny_plan)
    # the code version hashes every source file of the tree, which others may be editing while this
    # runs; held fixed here, so that the rerun meets the same version (test_sweep tests the version)
    monkeypatch.setattr(sweep, "code_version", lambda: "fixed")
    argv = ["chart", "--scene", "chimney", "--out", str(tmp_path)]
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        assert main([*argv, "--scheduler", cluster.scheduler_address]) == 0  # what --scheduler does
    first = capsys.readouterr().err
    assert "3 points computed, 0 from the cache" in first
    assert first.count("chimney smoke_flow") == 3  # one progress line per point
    with open(tmp_path / "chart.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[: len(COLUMNS)] == COLUMNS
    measures = {r["measure"] for r in rows}
    assert measures == {"orbit drift", "smoke ledger", "smoke image"}
    assert sum(r["default"] == "True" for r in rows) == 3  # the default point, in each panel
    assert (tmp_path / "chart.png").stat().st_size > 10_000
    assert main([*argv, "--workers", "0"]) == 0  # in this process, from the cache
    assert "0 points computed, 3 from the cache" in capsys.readouterr().err


def test_an_unknown_scene_is_bad_input(tmp_path, capsys):
    assert main(["chart", "--scene", "no-such-scene", "--out", str(tmp_path)]) == 2
    assert "unknown scene" in capsys.readouterr().err


def _row(study, dt, error, cost, default=False):
    return {"scene": "dam-break-2d", "measure": "dam-break front", "method": "paper", "integrator": "", "study": study,
            "default": default, "dt": dt, "error": error, "cost": cost, "status": "", "overrides": f"water.dt={dt}"}


def test_the_cheapest_point_meeting_a_target_must_lie_inside_the_safe_region():
    from flowsim_app.chart.targets import defaults_against_targets

    # dam-break-2d's density form is safe to 0.35 of rule (a)'s bound (stability.RULE_A_SAFE):
    # dt = 2.5e-4 (0.5 of it) meets the 10 % target more cheaply, but is no default
    rows = [_row("default", 1.25e-4, 0.058, 15.6, default=True), _row("dt", 2.5e-4, 0.057, 5.7),
            _row("spacing", 1.25e-4, 0.171, 1.8)]
    (t,) = defaults_against_targets(rows)
    assert t["tolerance"] == 0.10 and t["default_is_cheapest"] and t["cheapest_cost"] == 15.6
    # a safe point that meets it and costs less is the cheapest, and the default is not
    rows.append(_row("dt", 1.5e-4, 0.06, 11.0))
    (t,) = defaults_against_targets(rows)
    assert not t["default_is_cheapest"] and t["cheapest_meeting"] == "dt paper dt=0.00015"
    # another method is no candidate (the paper's model stays the default), nor is a point cheaper
    # only within the costs' noise
    rows[-1] = _row("dt", 1.5e-4, 0.06, 14.0)
    rows.append({**_row("dt", 5e-4, 0.08, 11.0), "method": "pbf"})
    (t,) = defaults_against_targets(rows)
    assert t["default_is_cheapest"]


def test_a_point_replaces_the_default_only_with_room_for_the_noise_floor():
    from flowsim_app.chart.targets import defaults_against_targets

    def flow(study, dt, error, cost, default=False):
        return {**_row(study, dt, error, cost, default), "scene": "channel-circle", "measure": "self-convergence",
                "overrides": f"water.dt={dt}"}

    # channel-circle's chart: its h = 0.04 point read 9.98 % against a twin of another seed 1.9 % away
    rows = [flow("default", 4.5e-3, 0.045, 0.78, default=True), flow("spacing", 4.5e-3, 0.0998, 0.11),
            flow("noise", 5.6e-4, 0.019, 21.0)]
    (t,) = defaults_against_targets(rows)
    assert t["tolerance"] == 0.10 and t["default_is_cheapest"]
    rows[1] = flow("spacing", 4.5e-3, 0.07, 0.11)  # 7 % + 1.9 % is within 10 %
    (t,) = defaults_against_targets(rows)
    assert not t["default_is_cheapest"] and t["cheapest_cost"] == 0.11
    # a default within the target meets it, however near the floor: inflow-both-sides' twin is 5.3 % away
    rows = [flow("default", 4.5e-3, 0.071, 0.5, default=True), flow("noise", 5.6e-4, 0.053, 17.0)]
    (t,) = defaults_against_targets(rows)
    assert t["default_is_cheapest"] and t["cheapest_error"] == 0.071


def test_chart_csv_reads_back_as_the_rows_it_was_written_from(tmp_path):
    from flowsim_app.chart.table import read_csv, write_csv

    rows = [_row("default", 1.25e-4, 0.058, 15.6, default=True), {**_row("dt", 5e-4, math.nan, 2.0), "status": "blew up: x"}]
    for row in rows:
        row.update(spacing=0.005, particles=3200.0, pareto=row["default"], order="")
    write_csv(rows, tmp_path / "chart.csv")
    back = read_csv(tmp_path / "chart.csv")
    assert [r["study"] for r in back] == ["default", "dt"] and back[0]["default"] is True and back[1]["default"] is False
    for key in ("dt", "spacing", "particles", "error", "cost"):  # written to 6 significant digits
        assert back[0][key] == pytest.approx(rows[0][key], rel=1e-6)
    assert math.isnan(back[1]["error"]) and back[1]["status"] == "blew up: x" and back[0]["overrides"] == "water.dt=0.000125"


def test_a_replot_draws_and_writes_the_auto_ladder_the_viewer_builds_from_the_same_chart(tmp_path, capsys):
    """The quick chart's dam-break-3d rows, replotted: ladder.csv holds the rungs the viewer's auto
    level builds from docs/chart (app/chart/ladder.build_ladder), and targets.csv says where it starts."""
    from flowsim_app.chart.ladder import build_ladder, docs_root, start_rung

    lines = (docs_root() / "chart" / "chart.csv").read_text().splitlines(keepends=True)
    mine = [line for k, line in enumerate(lines) if k == 0 or line.startswith("dam-break-3d,")]
    (tmp_path / "chart.csv").write_text("".join(mine))
    before = (tmp_path / "chart.csv").read_bytes()
    assert main(["chart", "--replot", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "chart.csv").read_bytes() == before  # nothing run, nothing rewritten
    assert (tmp_path / "chart.png").stat().st_size > 10_000
    viewer = build_ladder("dam-break-3d")
    with open(tmp_path / "ladder.csv", newline="") as f:
        rungs = list(csv.DictReader(f))
    assert len(viewer) >= 3 and [r["overrides"] for r in rungs] == [" ".join(r.overrides) for r in viewer]
    for written, rung in zip(rungs, viewer):
        assert float(written["cost"]) == pytest.approx(rung.cost, rel=1e-5)
        assert (written["error"] == "") == (rung.error is None)
        # the dam break's target: the front within 10 % of Martin & Moyce (targets.py)
        assert written["within_target"] == str(rung.error <= 0.10)
    assert [r["start"] for r in rungs].index("True") == start_rung(viewer)
    with open(tmp_path / "targets.csv", newline="") as f:
        (target,) = list(csv.DictReader(f))
    start = viewer[start_rung(viewer)]
    assert target["auto_rungs"] == str(len(viewer))
    assert target["auto_start"] == f"rung {start_rung(viewer)}: {start.label()}"
    assert float(target["auto_start_cost"]) == pytest.approx(start.cost, rel=1e-9)
    assert main(["chart", "--replot", "--out", str(tmp_path / "nothing")]) == 2  # no chart.csv there
    assert "cannot read the chart" in capsys.readouterr().err
    assert main(["chart", "--replot", "--scene", "dam-break-3d", "--out", str(tmp_path)]) == 2
    assert "--replot redraws" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------------
# 3D smoke: a vortex ring against the thin-ring formula, its field's divergence, a 3D scene's
# ledger and density grids


def test_every_shipped_scene_has_points_in_the_full_chart():
    from flowsim_core import scene_names

    assert {p.labels["scene"] for p in planning.plan()} == set(scene_names())  # the 3D scenes too


def test_the_vortex_rings_points_move_one_thing_at_a_time_from_the_scenes_ring():
    points = planning.plan(["vortex-ring"])
    (default,) = [p for p in points if p.labels["default"]]
    assert (default.args["r_over_delta"], default.args["nodes"], default.args["dt"]) == (10.0, 32, 0.0166667)
    by = {}
    for p in points:
        by.setdefault(p.labels["study"], set()).add((p.args["r_over_delta"], p.args["nodes"], p.args["dt"]))
    assert {q for q, _, _ in by["R/delta"]} == {5.0, 20.0} and {(m, dt) for _, m, dt in by["R/delta"]} == {(32, 0.0166667)}
    assert {m for _, m, _ in by["nodes"]} == {16, 24, 48, 64}
    assert sorted(dt / 0.0166667 for _, _, dt in by["dt"]) == pytest.approx([0.25, 0.5, 2.0])
    assert all(p.args["fn"] == "ring_speed" and p.labels["integrator"] == "rings" for p in points)


def test_a_ring_point_measures_the_speed_against_the_formula_and_the_divergence_to_round_off():
    from flowsim_app.chart.worker import measure

    r = measure("ring_speed", "vortex-ring", r_over_delta=10.0, nodes=64, dt=1 / 60, duration=0.5)
    R, gamma, delta = 0.1, 0.05, 0.01  # vortex-ring's ring
    formula = gamma / (4 * math.pi * R) * (math.log(8 * R / delta) - 1)
    assert r["speed_formula"] == pytest.approx(formula, rel=1e-12) and formula == pytest.approx(0.1346, abs=1e-4)
    # the 64-gon is 0.16 % fast; the formula itself is 0.17 % off the quadrature at R/delta = 10
    assert r["speed_error"] == pytest.approx(abs(r["speed"] / formula - 1), rel=1e-12) and r["speed_error"] < 0.005
    # u is the curl of a tapered potential: |div u| / |grad u| at round-off (complex steps are exact)
    assert r["divergence_error"] < 1e-12 and r["gradient_max"] > 10.0
    assert r["kernel_error"] < 1e-12  # the kernel the smoke reads is the dense sum, to round-off
    rows, _ = build_rows([{**r, "scene": "vortex-ring", "fn": "ring_speed", "study": "nodes", "method": "",
                           "integrator": "rings", "default": False}])
    assert {row["measure"]: row["error"] for row in rows} == {"ring speed": r["speed_error"],
                                                             "ring field divergence": r["divergence_error"]}


def test_a_3d_smoke_scene_balances_its_ledger_and_compares_its_density_grid_with_the_fine_run():
    from flowsim_app.chart.worker import measure

    kw = dict(duration=0.3, snapshots=2, grid_px=8)
    runs = []
    for study, dt in (("default", 1 / 30), ("reference", 1 / 240)):
        r = measure("smoke_flow_3d", "chimney-3d", overrides=[f"scene.dt={dt!r}"], **kw)
        runs.append({**r, "scene": "chimney-3d", "fn": "smoke_flow_3d", "study": study, "method": "",
                     "integrator": "extrapolated", "default": study == "default"})
    assert runs[0]["field_shape"] == [2, 4, 6, 8]  # 8 cells along x (4 m), cubic cells
    rows, _ = build_rows(runs)
    errors = {(row["measure"], row["study"]): row["error"] for row in rows}
    # the sums are compensated: emitted = present + dissipated + removed + left to round-off
    assert errors[("smoke ledger", "default")] < 1e-12 and errors[("smoke ledger", "reference")] < 1e-12
    assert 0.0 < errors[("smoke density grid (3D)", "default")] < 1.0
    assert ("smoke density grid (3D)", "reference") not in errors  # no run is compared with itself
