"""examples/: each script is short, says what it shows, uses only the public names, and runs (for a
few steps, in a subprocess of its own, as a user would) to the output it promises."""

from __future__ import annotations

import ast
import csv
import json
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
NAMES = ["01_run_headless", "02_scene_in_python", "03_custom_obstacle", "04_parameter_sweep",
         "05_drive_the_viewer", "06_export_to_paraview"]
MAX_LINES = 80


def public_names(init: Path) -> set[str]:
    """The names a package's __init__ binds (`from .x import y as y`): its public face."""
    tree = ast.parse(init.read_text())
    return {a.asname or a.name for node in tree.body if isinstance(node, ast.ImportFrom) for a in node.names}


ALLOWED = {  # module: the names an example may import from it
    "flowsim_core": public_names(ROOT / "flowsim_core" / "__init__.py"),
    "flowsim_app.viewer": public_names(ROOT / "app" / "viewer" / "__init__.py"),
    "flowsim_app.export": {"export_run"},
}


def test_the_examples_are_numbered_short_documented_and_on_the_public_api():
    assert sorted(p.stem for p in EXAMPLES.glob("*.py")) == NAMES
    for name in NAMES:
        source = (EXAMPLES / f"{name}.py").read_text()
        assert len(source.splitlines()) <= MAX_LINES, name
        tree = ast.parse(source)
        assert ast.get_docstring(tree), f"{name}: no docstring saying what it shows"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    assert not alias.name.startswith(("flowsim_core.", "flowsim_app")), (name, alias.name)
            elif isinstance(node, ast.ImportFrom) and node.module.startswith(("flowsim_core", "flowsim_app")):
                assert node.module in ALLOWED, f"{name}: imports from {node.module}, past the public face"
                for alias in node.names:
                    assert alias.name in ALLOWED[node.module], f"{name}: {node.module}.{alias.name} is not public"


def run_example(name: str, cwd: Path, *args: str, timeout: float = 240) -> str:
    result = subprocess.run([sys.executable, str(EXAMPLES / f"{name}.py"), *args], cwd=cwd, capture_output=True,
                            text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    return result.stdout


def test_01_runs_headless_and_plots_the_surge_front(tmp_path):
    out = run_example("01_run_headless", tmp_path, "--steps", "5", "--out", "surge.png")
    assert (tmp_path / "surge.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    z = float(out.split("Z = ")[1].split(":")[0])
    # the front starts at the gate, Z = 1 (less the part of a spacing by which the 99.5 % quantile of
    # the settled particles falls short of it), and has barely moved in 5 steps
    assert 0.95 <= z < 2.0


def test_02_builds_a_scene_from_tables(tmp_path):
    run_example("02_scene_in_python", tmp_path, "--steps", "20", "--out", "pool.json")
    log = json.loads((tmp_path / "pool.json").read_text())
    assert log["scene"] == "jet-into-a-pool" and log["dt"] == 0.0035
    frames = log["frames"]
    assert [f["t"] for f in frames] == pytest.approx([0.035, 0.07])  # a row every 10 steps of 3.5 ms
    assert frames[0]["particles"] >= 640 and frames[1]["particles"] > frames[0]["particles"]  # the pool, then the jet
    for f in frames:  # inside the tank, and no faster than a fall from its top adds to the jet's 1.04 m/s
        assert 0.0 < f["mean_height"] < 0.3
        assert math.isfinite(f["top_speed"]) and f["top_speed"] < 1.05 + math.sqrt(2 * 9.81 * 0.3)


def test_03_sets_a_mesh_of_its_own_as_the_obstacle(tmp_path):
    out = run_example("03_custom_obstacle", tmp_path, "--steps", "10", "--out", "wedge.png")
    assert "8 faces, watertight: True" in out
    assert " 0 inside the wedge" in out  # rule (d): no particle ends a step inside an obstacle
    assert (tmp_path / "wedge.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_04_sweeps_a_parameter_in_a_process_pool(tmp_path):
    run_example("04_parameter_sweep", tmp_path, "--steps", "3", "--values", "0.1,0.5", "--workers", "2",
                "--out", "sweep.csv")
    with open(tmp_path / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["pbf_xsph"]) for r in rows] == [0.1, 0.5]  # in the order asked, whichever finished first
    for r in rows:
        assert float(r["t"]) == pytest.approx(3 * 0.0035)  # the draft's dt
        assert 0.95 <= float(r["Z"]) < 1.5  # near the gate, Z = 1, after 3 steps (see test_01)


def test_05_drives_the_viewer(tmp_path):
    run_example("05_drive_the_viewer", tmp_path, "--seconds", "1", "--port", "0", "--out", "viewer.json")
    log = json.loads((tmp_path / "viewer.json").read_text())
    assert log["alpha_before"] != 0.05 and log["alpha_after"] == 0.05  # the slider's value took effect
    assert log["channel_steps"] > 0
    assert log["scene"] == "cigarette" and log["dissipation"] == 0.02
    assert log["smoke_particles"] > 0 and log["frames_shown"] > 0 and math.isfinite(log["sim_time"])


def test_06_exports_a_run_for_paraview(tmp_path):
    out = run_example("06_export_to_paraview", tmp_path, "--scene", "dam-break-2d", "--steps", "2", "--every", "1",
                      "--out", "vtu")
    frames = [d.get("file") for d in ET.parse(tmp_path / "vtu" / "water.pvd").getroot().iter("DataSet")]
    assert frames == ["water_0000.vtu", "water_0001.vtu", "water_0002.vtu"]  # steps 0, 1 and 2
    assert all((tmp_path / "vtu" / f).stat().st_size > 0 for f in frames)
    assert "water.pvd: 3 frames" in out
