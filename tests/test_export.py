"""`flowsim export` (app/export.py): every file it writes, read back with meshio, numpy and an XML
parser, against the .npz a real run wrote; and its bad input, each refused with exit 2 and one line.

The npz stores positions, velocities and particle values as float32 and the VTU and PLY files keep
float32, so those compare exactly; times, the ledger and the eddies are float64 in both."""

from __future__ import annotations

import base64
import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

from flowsim_app.cli import main

SERIES = {  # name: (counts, positions, {point data: (array, column)}) as app/runfile.py saves them
    "water": ("counts", "positions", {"velocity": ("velocities", None), "id": ("ids", None)}),
    "smoke": ("smoke_counts", "smoke_positions", {"density": ("smoke_density", None)}),
    "fire": ("fire_counts", "fire_positions", {"pressure": ("fire_pressure", None)}),
    "eddies": ("eddy_counts", "eddies", {"radius": ("eddies", 2), "omega": ("eddies", 3), "fixed": ("eddies", 4)}),
    "fire_eddies": ("fire_eddy_counts", "fire_eddies",
                    {"radius": ("fire_eddies", 2), "omega": ("fire_eddies", 3), "fixed": ("fire_eddies", 4)}),
}
RUNS = {  # few steps of fast scenes: 2D water round an obstacle, 3D water, smoke with fire
    "water2d": ["channel-circle", "--steps", "4", "--every", "2"],
    "water3d": ["dam-break-3d", "--quality", "draft", "--steps", "2", "--every", "1"],
    "flame": ["flame", "--steps", "6", "--every", "3", "--set", "smoke.eddies.initial=3"],  # eddies of both fields
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("runs")
    out = {}
    for name, args in RUNS.items():
        out[name] = folder / f"{name}.npz"
        assert main(["run", *args, "--out", str(out[name]), "--quiet"]) == 0
    return out


def export(run: Path, fmt: str, out: Path, *extra: str) -> Path:
    assert main(["export", str(run), "--format", fmt, "--out", str(out), *extra]) == 0
    return out


def frames(z, series: str) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:
    """The npz's frames of one series: positions padded to 3 columns with z = 0, and point data."""
    counts, positions, values = SERIES[series]
    cuts = np.cumsum(z[counts])[:-1]
    x = z[positions][:, :2] if series.endswith("eddies") else z[positions]
    x = np.column_stack([x, np.zeros((len(x), 3 - x.shape[1]), x.dtype)])
    data = {}
    for name, (key, column) in values.items():
        a = z[key] if column is None else z[key][:, column]
        data[name] = np.column_stack([a, np.zeros((len(a), 3 - a.shape[1]), a.dtype)]) if a.ndim == 2 else a
    split = {name: np.split(a, cuts) for name, a in data.items()}
    return [(p, {name: split[name][k] for name in data}) for k, p in enumerate(np.split(x, cuts))]


def pvd(path: Path) -> list[tuple[float, str]]:
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


def read_vtu(path: Path):
    """meshio's reading of a VTU; an empty frame (meshio's reader fails on one) by its XML."""
    root = ET.parse(path).getroot()
    piece = root.find("UnstructuredGrid/Piece")
    if piece.get("NumberOfPoints") == "0":
        names = {a.get("Name") for a in piece.find("PointData")}
        return np.zeros((0, 3), np.float32), {n: np.zeros(0) for n in names}, 0
    mesh = meshio.read(path)
    assert [c.type for c in mesh.cells] == ["vertex"]
    assert np.array_equal(mesh.cells[0].data[:, 0], np.arange(len(mesh.points)))  # one vertex cell per particle
    return mesh.points, mesh.point_data, len(mesh.cells[0].data)


@pytest.mark.parametrize("run, present, absent", [
    ("water2d", ["water"], ["smoke", "fire", "eddies"]),
    ("water3d", ["water"], ["smoke", "fire", "eddies"]),
    ("flame", ["smoke", "fire", "eddies", "fire_eddies"], ["water"]),
])
def test_vtu_point_clouds_and_their_time_series_hold_the_npz(runs, tmp_path, run, present, absent):
    out = export(runs[run], "vtu", tmp_path / "vtu")
    z = np.load(runs[run])
    for series in absent:
        assert not (out / f"{series}.pvd").exists()
    for series in present:
        listed = pvd(out / f"{series}.pvd")
        assert [t for t, _ in listed] == list(z["t"])  # each frame's simulated time, exactly (repr of a float64)
        expected = frames(z, series)
        assert len(listed) == len(expected)
        assert any(len(x) for x, _ in expected), f"{series}: the run should have particles to compare"
        for (_, name), (x, values) in zip(listed, expected):
            points, data, cells = read_vtu(out / name)
            assert points.dtype == x.dtype or len(x) == 0  # float32 particles, float64 eddy centres, as saved
            assert np.array_equal(points, x) and cells == len(x)
            assert set(data) == set(values)
            for key, a in values.items():
                assert np.array_equal(data[key], a), (series, name, key)


def test_the_water_keeps_its_ids_and_velocities_in_3d(runs, tmp_path):
    """A 3D run's third coordinate is its own (not the 2D runs' z = 0), and a particle is followed
    across frames by its id."""
    out = export(runs["water3d"], "vtu", tmp_path / "vtu")
    z = np.load(runs["water3d"])
    first, last = (meshio.read(out / name) for _, name in (pvd(out / "water.pvd")[0], pvd(out / "water.pvd")[-1]))
    assert np.ptp(first.points[:, 2]) > 0 and z["positions"].shape[1] == 3
    common, i, j = np.intersect1d(first.point_data["id"], last.point_data["id"], return_indices=True)
    assert len(common) > 0
    n = z["counts"]
    start = np.cumsum(n)[-2]
    ids_last = z["ids"][start:]
    k = np.searchsorted(ids_last, common)  # the npz saves each frame in order of id
    assert np.array_equal(last.points[j], z["positions"][start:][k])
    assert np.array_equal(last.point_data["velocity"][j], z["velocities"][start:][k])


def test_density_images_are_vtk_image_data_over_the_domain(runs, tmp_path):
    out = export(runs["flame"], "vtu", tmp_path / "vtu")
    z = np.load(runs["flame"])
    domain = json.loads(str(z["params"]))["domain"]
    listed = pvd(out / "density.pvd")
    assert [t for t, _ in listed] == list(z["t"])
    assert np.any(z["density"] > 0)
    for (_, name), image in zip(listed, z["density"]):
        root = ET.parse(out / name).getroot()
        assert root.get("type") == "ImageData" and root.get("header_type") == "UInt64"
        grid = root.find("ImageData")
        ny, nx = image.shape
        assert grid.get("WholeExtent").split() == ["0", str(nx), "0", str(ny), "0", "0"]  # one cell per pixel
        origin = [float(v) for v in grid.get("Origin").split()]
        spacing = [float(v) for v in grid.get("Spacing").split()]
        assert origin[:2] == domain["lower"] and origin[2] == 0.0
        # the cells cover the domain box: nx dx = its width (to the round-off of one division)
        assert np.allclose([nx * spacing[0], ny * spacing[1]],
                           np.subtract(domain["upper"], domain["lower"]), rtol=1e-15, atol=0)
        array = grid.find("Piece/CellData/DataArray")
        assert array.get("Name") == "density" and array.get("type") == "Float32" and array.get("format") == "binary"
        text = array.text.strip()
        header = base64.b64decode(text[:12])  # the UInt64 byte count, encoded on its own (VTK's inline binary)
        assert np.frombuffer(header, "<u8")[0] == image.size * 4
        cells = np.frombuffer(base64.b64decode(text[12:]), "<f4").reshape(ny, nx)
        assert np.array_equal(cells, image[::-1])  # VTK's rows run upwards from y = lower; the npz's downwards


@pytest.mark.parametrize("run, series", [("water2d", "water"), ("water3d", "water"), ("flame", "fire")])
def test_ply_point_clouds_hold_the_npz(runs, tmp_path, run, series):
    out = export(runs[run], "ply", tmp_path / "ply")
    z = np.load(runs[run])
    expected = frames(z, series)
    files = sorted(out.glob(f"{series}_[0-9]*.ply"))
    assert len(files) == len(z["t"]) == len(expected)
    for path, (x, values) in zip(files, expected):
        mesh = meshio.read(path)
        assert np.array_equal(mesh.points, x)
        for key, a in values.items():
            if a.ndim == 2:  # a vector as three vertex properties
                for i, axis in enumerate("xyz"):
                    assert np.array_equal(mesh.point_data[f"{key}_{axis}"], a[:, i])
            else:
                assert np.array_equal(mesh.point_data[key], a)  # the ids as int32: equal as numbers


def read_csv(path: Path) -> tuple[list[str], dict[str, np.ndarray]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    columns = {h.split(" (")[0]: np.array([float(r[k]) for r in rows[1:]]) for k, h in enumerate(header)}
    return header, columns


def test_csv_holds_one_row_per_frame_with_units(runs, tmp_path):
    z = np.load(runs["flame"])
    header, c = read_csv(export(runs["flame"], "csv", tmp_path / "csv") / "measures.csv")
    assert "t (s)" in header and "smoke_present (smoke)" in header and "smoke_spread (m)" in header
    assert all(h.endswith(")") for h in header)  # every column names its unit
    assert np.array_equal(c["t"], z["t"])  # repr round trip: exact
    for k, name in enumerate(("emitted", "present", "dissipated", "removed", "left_domain")):
        assert np.array_equal(c[f"smoke_{name}"], z["ledger"][:, k])
    # the ledger's balance, emitted = present + dissipated + removed + left_domain (smoke.py), to round-off
    assert np.allclose(c["smoke_emitted"], c["smoke_present"] + c["smoke_dissipated"] + c["smoke_removed"]
                       + c["smoke_left_domain"], rtol=1e-12, atol=1e-12)
    for series, counts in (("smoke", "smoke_counts"), ("fire", "fire_counts"), ("eddies", "eddy_counts"),
                           ("fire_eddies", "fire_eddy_counts")):
        assert np.array_equal(c[f"{series}_count"], z[counts])
    assert "water_count" not in c  # the flame runs no water
    spread = []
    for x, values in frames(z, "smoke"):  # the density-weighted RMS distance from the centre of mass
        w = values["density"].astype(np.float64)
        p = x[:, :2].astype(np.float64)
        centre = (w @ p) / w.sum() if len(w) else 0.0
        spread.append(np.sqrt(w @ np.sum((p - centre) ** 2, axis=1) / w.sum()) if len(w) else 0.0)
    assert np.allclose(c["smoke_spread"], spread, rtol=1e-12, atol=0)  # the same sums in another order


def test_csv_of_a_water_run_has_its_count_and_kinetic_energy(runs, tmp_path):
    z = np.load(runs["water2d"])
    header, c = read_csv(export(runs["water2d"], "csv", tmp_path / "csv") / "measures.csv")
    assert header[:3] == ["t (s)", "water_count (1)", "water_mean_kinetic_energy (J/kg)"]
    assert np.array_equal(c["water_count"], z["counts"])
    ke = [0.5 * np.mean(np.einsum("ij,ij->i", v["velocity"], v["velocity"], dtype=np.float64))
          for _, v in frames(z, "water")]
    assert min(ke) > 0  # the channel starts full and moving
    assert np.allclose(c["water_mean_kinetic_energy"], ke, rtol=1e-12, atol=0)  # the same sums in another order


def test_what_the_export_does_not_know_is_left_out(runs, tmp_path):
    """A 3D run with eddies and a density volume (no model saves them yet) and an array of its own:
    the water is exported as ever, the rest left out without an error."""
    z = dict(np.load(runs["water3d"]))
    n = len(z["t"])
    z.update(eddy_counts=np.ones(n, np.int64), eddies=np.zeros((n, 7)),
             density=np.zeros((n, 4, 4, 4), np.float32), rings=np.zeros((3, 2)))
    run = tmp_path / "later.npz"
    np.savez(run, **z)
    out = export(run, "vtu", tmp_path / "vtu")
    assert sorted(p.name for p in out.iterdir()) == ["water.pvd"] + [f"water_{k:04d}.vtu" for k in range(n)]
    header, _ = read_csv(export(run, "csv", tmp_path / "csv") / "measures.csv")
    assert header == ["t (s)", "water_count (1)", "water_mean_kinetic_energy (J/kg)"]


# -- bad input --------------------------------------------------------------------------------------


def refused(capsys, *argv: str) -> str:
    capsys.readouterr()
    assert main(["export", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flowsim: error: "), err
    return err


def test_bad_runs_are_refused_in_one_line(runs, tmp_path, capsys):
    out = str(tmp_path / "out")
    assert "no such file" in refused(capsys, str(tmp_path / "missing.npz"), "--format", "vtu", "--out", out)
    assert "is a folder" in refused(capsys, str(tmp_path), "--format", "vtu", "--out", out)
    text = tmp_path / "notes.npz"
    text.write_text("not a zip\n")
    assert "is not an .npz" in refused(capsys, str(text), "--format", "vtu", "--out", out)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.arange(3))
    assert "is not a flowsim run (no t, counts" in refused(capsys, str(other), "--format", "csv", "--out", out)
    z = dict(np.load(runs["water2d"]))
    z["counts"] = z["counts"] + 1  # the counts no longer split the positions
    broken = tmp_path / "broken.npz"
    np.savez(broken, **z)
    assert "is not a flowsim run (positions is not" in refused(capsys, str(broken), "--format", "ply", "--out", out)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, **{**z, "counts": np.array([{"a": 1}], dtype=object)})
    assert "numpy can read" in refused(capsys, str(pickled), "--format", "vtu", "--out", out)
    assert not Path(out).exists()  # nothing was made for any of them


def test_bad_formats_and_outputs_are_refused_in_one_line(runs, tmp_path, capsys):
    run = str(runs["water2d"])
    assert "unknown format 'obj' (known: vtu, ply, csv)" in refused(capsys, run, "--format", "obj", "--out", str(tmp_path))
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    assert "exists and is not a folder" in refused(capsys, run, "--format", "csv", "--out", str(a_file))
    out = export(runs["water2d"], "vtu", tmp_path / "vtu")
    kept = (out / "water_0001.vtu").read_bytes()
    (out / "water_0002.vtu").unlink()
    err = refused(capsys, run, "--format", "vtu", "--out", str(out))
    assert "water_0000.vtu exists (and 2 more); add --force" in err
    assert not (out / "water_0002.vtu").exists()  # refused before anything was written
    export(runs["water2d"], "vtu", out, "--force")
    assert (out / "water_0002.vtu").exists() and (out / "water_0001.vtu").read_bytes() == kept  # the same run, the same bytes
    assert not list(out.glob("*.part"))  # no temporary file left
