"""The headless command line: listing, runs, the npz format, determinism and every bad input."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from flowsim_app.cli import main
from flowsim_core.scenes import assets_root, load_scene, scene_names
from flowsim_core.simulation import Simulation

TINY = ["--set", "water.budget=3000"]


def flowsim(*args):
    """Run the real console entry point in a subprocess, as a user would."""
    return subprocess.run([sys.executable, "-m", "flowsim_app.cli", *args], capture_output=True, text=True, timeout=600)


def test_scenes_lists_every_scene_one_line_each(capsys):
    assert main(["scenes"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == scene_names()
    for required in ["channel-circle", "channel-u", "narrows", "inflow-both-sides", "stream-3d", "dam-break-2d",
                     "dam-break-3d", "chimney", "cigarette", "smoke-obstacle", "flame"]:
        assert required in scene_names()


def test_run_writes_the_documented_npz(tmp_path):
    out = tmp_path / "run.npz"
    assert main(["run", "channel-circle", "--steps", "20", "--every", "5", "--out", str(out), "--quiet"]) == 0
    d = np.load(out)
    assert d["t"].shape == (5,) and d["counts"].shape == (5,)
    np.testing.assert_allclose(d["t"], np.arange(5) * 5 * load_scene("channel-circle").water.dt, rtol=1e-12)
    assert d["positions"].shape == (d["counts"].sum(), 2) == d["velocities"].shape
    params = json.loads(str(d["params"]))
    assert params["gravity"] == [0.0, 0.0] and params["spacing"] == load_scene("channel-circle").water.spacing
    obstacles = json.loads(str(d["obstacles"]))
    assert obstacles[0]["mesh"] == "meshes/cylinder.stl"
    m = np.array(obstacles[0]["matrix"])
    assert m.shape == (4, 4) and m[0, 3] == 1.0 and m[0, 0] == pytest.approx(0.3)
    # an outside tool can rebuild the obstacle from the record alone
    mesh = trimesh.load(assets_root() / obstacles[0]["mesh"], force="mesh").apply_transform(m)
    assert mesh.bounds[0, 0] == pytest.approx(0.85, abs=1e-6)


def test_same_seed_and_settings_give_identical_files(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    args = ["run", "narrows", "--steps", "30", "--seed", "3", "--set", "water.beta=0.2", "--quiet"]
    assert main([*args, "--out", str(a)]) == 0
    assert main([*args, "--out", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "no-such-scene"], "unknown scene 'no-such-scene'"),
        (["run", "narrows", "--set", "water.alfa=1"], "water.alfa: unknown parameter"),
        (["run", "narrows", "--set", "nosuch.alpha=1"], "unknown parameter 'nosuch'"),
        (["run", "narrows", "--set", "water.alpha=fast"], "water.alpha: expected a number"),
        (["run", "narrows", "--set", "water.alpha=nan"], "water.alpha: must be finite"),
        (["run", "narrows", "--set", "water.alpha=inf"], "water.alpha: must be finite"),
        (["run", "narrows", "--set", "water.beta=1.5"], "water.beta: 1.5 is out of range"),
        (["run", "narrows", "--set", "water.dt=-0.1"], "water.dt: -0.1 is out of range"),
        (["run", "narrows", "--set", "water.budget=2.5"], "water.budget: expected a whole number"),
        (["run", "narrows", "--set", "water.gravity=[0, 1, 2]"], "expected 2 components"),
        (["run", "narrows", "--set", "water.alpha"], "expected key=value"),
        (["run", "narrows", "--set", "obstacle.0.mesh=meshes/missing.stl"], "missing.stl"),
        (["run", "narrows", "--steps", "0"], "--steps: must be at least 1"),
        (["run", "narrows", "--steps", "many"], "invalid int value"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "x.npz"
    code = main([*args, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err
    assert not out.exists()


def test_a_headless_run_refuses_the_viewers_auto_quality_by_name(tmp_path, capsys):
    out = tmp_path / "x.npz"
    code = main(["run", "narrows", "--quality", "auto", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    # one line that says why, not argparse's generic "invalid choice"
    assert len(err.splitlines()) == 1 and "a headless run must be reproducible" in err and "invalid choice" not in err
    assert main(["run", "narrows", "--quality", "draft", "--steps", "2", "--out", str(out), "--quiet"]) == 0


@pytest.mark.parametrize("content", [b"", b"solid garbage\nthis is not an stl\n", bytes(range(256)) * 10])
def test_unreadable_mesh_exits_2_naming_the_file(tmp_path, content):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(content)
    result = flowsim("run", "narrows", "--set", f"obstacle.0.mesh={json.dumps(str(bad))}", "--out", str(tmp_path / "x.npz"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "broken.stl" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("name", scene_names())
def test_every_scene_runs_headless_for_a_few_steps(tmp_path, name):
    out = tmp_path / f"{name}.npz"
    shorten = ["--set", "water.settle_time=0.002"] if "water" in load_scene(name).models else []
    assert main(["run", name, "--steps", "3", "--every", "1", "--out", str(out), "--quiet", *shorten]) == 0
    d = np.load(out)
    assert len(d["t"]) == 4
    for key in d.files:
        if d[key].dtype.kind == "f":
            assert np.all(np.isfinite(d[key])), key


@pytest.mark.parametrize("name", scene_names())
def test_every_level_plans_the_scenes_simulated_time_and_frames(name):
    # with no --steps, a level runs the scene file's simulated time (steps x dt as written) at its
    # own dt, saving as many frames: the plan is off by at most half a step (rounding to whole steps)
    from flowsim_app.cli import steps_for_scene_time

    written = load_scene(name)
    duration, frames = written.steps * written.time_step, written.steps / written.save_every
    for level in ("draft", "balanced", "accurate"):
        scene = load_scene(name, quality=level)
        steps, every = steps_for_scene_time(written, scene)
        dt = scene.time_step
        assert abs(steps * dt - duration) <= 0.5 * dt + 1e-12, level
        if every > 1:  # a save every step cannot keep the count when a level's dt is coarser
            assert abs(steps / every - frames) <= 0.5 * frames / every + 1, level


def test_a_level_with_a_coarser_dt_runs_to_the_scenes_end(tmp_path):
    # cigarette's draft doubles dt: its run must end at the file's 3500 x 1/70 s, not halfway past it
    written = load_scene("cigarette")
    out = tmp_path / "c.npz"
    assert main(["run", "cigarette", "--quality", "draft", "--out", str(out), "--quiet"]) == 0
    d = np.load(out)
    dt = load_scene("cigarette", quality="draft").dt
    assert abs(d["t"][-1] - written.steps * written.dt) <= 0.5 * dt
    # about as many frames as balanced's: save_every rounds to a whole step (47 / 2 -> 24), and
    # a run saves its first and last frames besides
    frames = written.steps / written.save_every
    assert abs(len(d["t"]) - frames) <= frames * 0.5 / 24 + 2


def test_smoke_run_file_holds_images_eddies_particles_and_a_balanced_ledger(tmp_path):
    out = tmp_path / "chimney.npz"
    assert main(["run", "chimney", "--steps", "40", "--every", "10", "--out", str(out), "--quiet"]) == 0
    d = np.load(out)
    frames = len(d["t"])
    assert d["density"].shape[0] == frames and d["density"].ndim == 3
    assert d["eddies"].shape == (d["eddy_counts"].sum(), 5)
    fixed = d["eddies"][:, 4] == 1
    assert fixed.sum() == 2 * frames  # the scene's two fixed eddies, in every frame
    assert d["smoke_positions"].shape == (d["smoke_counts"].sum(), 2)
    assert d["smoke_density"].shape == (d["smoke_counts"].sum(),)
    ledger = d["ledger"]  # emitted, present, dissipated, removed, left_domain
    assert ledger.shape == (frames, 5)
    # the ledger balances to round-off in every saved frame (sums of a few thousand densities)
    np.testing.assert_allclose(ledger[:, 0], ledger[:, 1:].sum(axis=1), rtol=1e-12)
    # and "present" is what the file's particles carry
    per_frame = np.split(d["smoke_density"].astype(np.float64), np.cumsum(d["smoke_counts"])[:-1])
    np.testing.assert_allclose([f.sum() for f in per_frame], ledger[:, 1], rtol=1e-6)  # float32 storage


def test_flame_run_file_holds_both_eddy_fields(tmp_path):
    out = tmp_path / "flame.npz"
    extra = "smoke.eddies.initial=3"
    assert main(["run", "flame", "--steps", "4", "--every", "2", "--out", str(out), "--quiet", "--set", extra]) == 0
    d = np.load(out)
    frames = len(d["t"])
    # the smoke's field as `eddies` (as in every smoke scene), the flame's own as `fire_eddies`
    start = Simulation(load_scene("flame", [extra]))
    for prefix, eddies in (("", start.smoke.eddies), ("fire_", start.fire.eddies)):
        counts, saved = d[f"{prefix}eddy_counts"], d[f"{prefix}eddies"]
        assert counts.shape == (frames,) and saved.shape == (counts.sum(), 5)
        first = np.column_stack([eddies.centres, eddies.radius, eddies.omega * eddies.strength, eddies.fixed])
        np.testing.assert_array_equal(saved[: counts[0]], first)  # frame 0: the fields at t = 0
    assert d["eddy_counts"][0] == 3 and (d["eddies"][:, 4] == 0).all()  # smoke: 3 initial free eddies
    assert (d["fire_eddies"][:, 4] == 1).sum() == 4 * frames  # the flame's four fixed eddies


def test_a_run_whose_node_budget_refuses_ring_splits_says_so(tmp_path):
    # 12 nodes 5.2 cores apart: every segment is over split_above (3 cores) and asks to split, and a
    # budget of the ring's own 12 nodes refuses all 12 splits every step
    full = ("--set", "smoke.eddies.fixed.0.nodes=12", "--set", "smoke.eddies.max_nodes=12")
    result = flowsim("run", "vortex-ring", "--steps", "2", *full, "--out", str(tmp_path / "full.npz"))
    assert result.returncode == 0, result.stderr[-2000:]
    assert ("flowsim: note: smoke: the node budget (smoke.eddies.max_nodes) refused 24 ring splits with 12 nodes "
            "alive; raise it, or lower smoke.eddies.spawn_rate") in result.stderr.splitlines()
    roomy = flowsim("run", "vortex-ring", "--steps", "2", "--out", str(tmp_path / "roomy.npz"))
    assert roomy.returncode == 0 and "node budget" not in roomy.stderr


def test_run_vortex_ring_prints_its_speed_within_two_percent_of_the_thin_ring_formula(tmp_path):
    # the scene's own run (3 s, 31 frames): the ring travels 4 radii, and the line it prints puts its
    # speed against U = G/(4 pi R)(ln(8R/delta) - 1); 2 % is the model's promise from R/delta = 10
    out = tmp_path / "ring.npz"
    result = flowsim("run", "vortex-ring", "--out", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    line = next(s for s in result.stderr.splitlines() if "the ring travelled at" in s)
    measured, formula = (float(s.split(" m/s")[0].split()[-1]) for s in (line.split(";")[0], line.split(" is ")[1]))
    assert abs(measured / formula - 1) < 0.02 and formula == pytest.approx(0.05 / (4 * math.pi * 0.1) * (math.log(80) - 1),
                                                                            rel=1e-3)
    with np.load(out) as run:
        assert len(run["t"]) >= 20 and run["ring_counts"].tolist() == [1] * len(run["t"])
        start = run["ring_nodes"][:32].mean(axis=0)
        end = run["ring_nodes"][-32:].mean(axis=0)
        assert end[1] - start[1] >= 2 * 0.1  # at least two radii
