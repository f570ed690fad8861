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
    "rings3d": ["leapfrog", "--steps", "4", "--every", "2"],  # two smoke rings and a puff of smoke each
    "flame3d": ["flame-3d", "--steps", "20", "--every", "10"],  # 3D fire and smoke, the flame's rings, none of the smoke's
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


@pytest.mark.parametrize("run, series", [("water2d", "water"), ("water3d", "water"), ("flame", "fire"),
                                         ("rings3d", "smoke"), ("flame3d", "smoke"), ("flame3d", "fire")])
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
    """A 3D run with eddies in rows of another layout than the 2D one and an array of its own:
    the water is exported as ever, the rest left out without an error."""
    z = dict(np.load(runs["water3d"]))
    n = len(z["t"])
    z.update(eddy_counts=np.ones(n, np.int64), eddies=np.zeros((n, 7)), rings=np.zeros((3, 2)))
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


# -- 3D runs: the vortex rings and the density grid ------------------------------------------------

RING_KEYS = {"rings": "ring_", "fire_rings": "fire_ring_"}  # the series' stem: the npz's prefix


def ring_frames(z, series: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The npz's rings of each frame: the nodes, each ring's node count, each ring's (gamma, delta, fixed)."""
    key = RING_KEYS[series]
    ring_cuts = np.cumsum(z[key + "counts"])[:-1]
    sizes = np.split(z[key + "sizes"], ring_cuts)
    nodes = np.split(z[key + "nodes"], np.cumsum([s.sum() for s in sizes])[:-1])
    return list(zip(nodes, sizes, np.split(z[key + "params"], ring_cuts)))


def read_rings(path: Path):
    """A rings VTU's nodes, line cells and point data (an empty frame by its XML, as read_vtu)."""
    root = ET.parse(path).getroot()
    if root.find("UnstructuredGrid/Piece").get("NumberOfPoints") == "0":
        names = {a.get("Name") for a in root.find("UnstructuredGrid/Piece/PointData")}
        return np.zeros((0, 3)), np.zeros((0, 2), np.int64), {n: np.zeros(0) for n in names}
    mesh = meshio.read(path)
    assert [c.type for c in mesh.cells] == ["line"]
    return mesh.points, mesh.cells[0].data, mesh.point_data


@pytest.mark.parametrize("run, series", [("rings3d", "rings"), ("flame3d", "fire_rings"), ("flame3d", "rings")])
def test_rings_are_closed_polylines_holding_the_npz(runs, tmp_path, run, series):
    out = export(runs[run], "vtu", tmp_path / "vtu")
    z = np.load(runs[run])
    listed = pvd(out / f"{series}.pvd")
    assert [t for t, _ in listed] == list(z["t"])  # each frame's simulated time, exactly
    expected = ring_frames(z, series)
    assert len(listed) == len(expected)
    for (_, name), (nodes, sizes, params) in zip(listed, expected):
        points, lines, data = read_rings(out / name)
        assert np.array_equal(points, nodes) and (points.dtype == nodes.dtype or len(nodes) == 0)  # float64, as saved
        # one segment a node, from it to the next round its ring, the last back to the ring's first
        starts = np.cumsum(sizes) - sizes
        loops = [np.column_stack([s + np.arange(m), s + (np.arange(m) + 1) % m]) for s, m in zip(starts, sizes)]
        assert np.array_equal(lines, np.concatenate(loops) if loops else np.zeros((0, 2), np.int64))
        assert set(data) == {"gamma", "delta", "fixed", "ring"}
        for k, key in enumerate(("gamma", "delta", "fixed")):
            assert np.array_equal(data[key], np.repeat(params[:, k], sizes)), (name, key)
        assert np.array_equal(data["ring"], np.repeat(np.arange(len(sizes)), sizes))
    if series != "rings" or run != "flame3d":  # the flame's smoke may have no ring: its frames are empty VTUs
        assert all(len(sizes) for _, sizes, _ in expected), f"{series}: the run should have rings to compare"


def test_the_exported_loops_keep_the_rings_sense_and_size(runs, tmp_path):
    """At t = 0 leapfrog's rings are the scene's (its `fixed` table, in order): each a regular
    m-gon of radius R round its centre, normal n, circulation G. By the right-hand rule each loop's
    vector area 1/2 sum x_i x x_(i+1), summed over the VTU's segments, is sign(G) n times the
    m-gon's area m/2 R^2 sin(2 pi / m); its nodes' mean is the centre; it carries G and delta = core R."""
    out = export(runs["rings3d"], "vtu", tmp_path / "vtu")
    given = json.loads(str(np.load(runs["rings3d"])["params"]))["smoke"]["eddies"]["fixed"]
    points, lines, data = read_rings(out / pvd(out / "rings.pvd")[0][1])
    assert len(given) == 2 and np.array_equal(np.unique(data["ring"]), [0, 1])
    for ring, r in enumerate(given):
        m, radius = r["nodes"], r["radius"]
        mine = lines[data["ring"][lines[:, 0]] == ring]
        assert len(mine) == m and np.all(data["ring"][mine[:, 1]] == ring)  # a loop never jumps to the other ring
        area = 0.5 * np.cross(points[mine[:, 0]], points[mine[:, 1]]).sum(axis=0)
        polygon = m / 2 * radius**2 * np.sin(2 * np.pi / m)
        # the nodes are placed by cos and sin on the circle: the area and centre to their round-off
        assert np.allclose(area, np.sign(r["circulation"]) * polygon * np.array(r["normal"]), rtol=0, atol=1e-15)
        assert np.allclose(points[mine[:, 0]].mean(axis=0), r["centre"], rtol=0, atol=1e-15)
        nodes = mine[:, 0]
        assert np.all(data["gamma"][nodes] == r["circulation"]) and np.all(data["fixed"][nodes] == (not r["free"]))
        assert np.allclose(data["delta"][nodes], r["core"] * radius, rtol=1e-15, atol=0)  # one product's round-off


def vti_cells(path: Path):
    """A .vti's extent, origin, spacing and its cell data, decoded from VTK's inline binary."""
    root = ET.parse(path).getroot()
    assert root.get("type") == "ImageData" and root.get("header_type") == "UInt64"
    grid = root.find("ImageData")
    assert grid.find("Piece").get("Extent") == grid.get("WholeExtent")
    extent = [int(v) for v in grid.get("WholeExtent").split()]
    origin, spacing = ([float(v) for v in grid.get(k).split()] for k in ("Origin", "Spacing"))
    array = grid.find("Piece/CellData/DataArray")
    assert array.get("Name") == "density" and array.get("type") == "Float32" and array.get("format") == "binary"
    text = array.text.strip()
    size = np.frombuffer(base64.b64decode(text[:12]), "<u8")[0]
    cells = np.frombuffer(base64.b64decode(text[12:]), "<f4")
    assert size == cells.nbytes
    return extent, origin, spacing, cells


@pytest.mark.parametrize("run", ["rings3d", "flame3d"])
def test_a_3d_density_grid_is_image_data_over_the_domain_box(runs, tmp_path, run):
    out = export(runs[run], "vtu", tmp_path / "vtu")
    z = np.load(runs[run])
    domain = json.loads(str(z["params"]))["domain"]
    lower, upper = np.array(domain["lower"]), np.array(domain["upper"])
    listed = pvd(out / "density.pvd")
    assert [t for t, _ in listed] == list(z["t"])
    assert z["density"].ndim == 4 and np.any(z["density"] > 0)
    smoke = frames(z, "smoke")
    for (_, name), grid, (x, values) in zip(listed, z["density"], smoke):
        extent, origin, spacing, cells = vti_cells(out / name)
        nz, ny, nx = grid.shape
        assert extent == [0, nx, 0, ny, 0, nz] and origin == domain["lower"]  # one VTK cell per grid cell
        # the cells cover the box: n times the spacing is its side, to the round-off of one division
        assert np.allclose(np.multiply([nx, ny, nz], spacing), upper - lower, rtol=1e-15, atol=0)
        assert np.array_equal(cells, grid.ravel())  # VTK's order, x fastest then y then z: the grid's [z, y, x]
        volume = float(np.prod(spacing))
        total = cells.astype(np.float64).sum() * volume
        assert total == grid.astype(np.float64).sum() * float(np.prod((upper - lower) / [nx, ny, nz]))
        # grid_3d keeps the smoke inside the box: sum * cell volume = the particles' smoke there
        # (float32 cells and float32 amounts: their round-off, 6e-8 of each, well under 1e-6)
        inside = np.all((x >= lower) & (x <= upper), axis=1)
        assert np.isclose(total, values["density"][inside].astype(np.float64).sum(), rtol=1e-6, atol=1e-9)
        if run != "rings3d":
            continue
        # cloud in cell keeps the smoke's centre of mass (trilinear weights, none of leapfrog's smoke
        # near a face): the cells' centres in VTK's geometry give the particles' own, which a wrong
        # axis order or origin would move by a cell or more (cells of 1/32 m; float32 round-off 1e-7 m)
        k, j, i = np.indices(grid.shape).reshape(3, -1)
        centres = np.asarray(origin) + (np.column_stack([i, j, k]) + 0.5) * spacing
        w = values["density"][inside].astype(np.float64)
        assert np.allclose(cells @ centres / cells.sum(), w @ x[inside] / w.sum(), rtol=0, atol=1e-5)


def test_csv_of_a_3d_run_counts_its_rings_and_keeps_the_ledger(runs, tmp_path):
    for run in ("rings3d", "flame3d"):
        z = np.load(runs[run])
        header, c = read_csv(export(runs[run], "csv", tmp_path / run) / "measures.csv")
        assert "rings_count (1)" in header and "eddies_count (1)" not in header
        assert np.array_equal(c["rings_count"], z["ring_counts"])
        for k, name in enumerate(("emitted", "present", "dissipated", "removed", "left_domain")):
            assert np.array_equal(c[f"smoke_{name}"], z["ledger"][:, k])
        assert np.array_equal(c["smoke_count"], z["smoke_counts"])
    assert np.array_equal(c["fire_rings_count"], z["fire_ring_counts"]) and c["fire_rings_count"].min() > 0
    assert list(np.load(runs["rings3d"])["ring_counts"]) == [2, 2, 2]  # leapfrog's two rings, none born or lost


def test_a_2d_run_leaves_rings_out(runs, tmp_path):
    """Rings are 3D: a 2D run carrying ring arrays is exported as ever."""
    z = dict(np.load(runs["flame"]))
    n = len(z["t"])
    z.update(ring_counts=np.ones(n, np.int64), ring_sizes=np.full(n, 2), ring_nodes=np.zeros((1, 2)))
    run = tmp_path / "flat.npz"
    np.savez(run, **z)
    out = export(run, "vtu", tmp_path / "vtu")
    assert not list(out.glob("rings*")) and (out / "eddies.pvd").exists()


@pytest.mark.parametrize("change, message", [
    (lambda z: z.update(ring_sizes=z["ring_sizes"][:-1]), "ring_sizes is not one size of at least 3 nodes per ring"),
    (lambda z: z.update(ring_sizes=z["ring_sizes"].astype(np.float64)), "ring_sizes is not one size"),
    (lambda z: z.update(ring_sizes=np.where(np.arange(len(z["ring_sizes"])) == 0, 2, z["ring_sizes"])),
     "ring_sizes is not one size of at least 3"),
    (lambda z: z.update(ring_nodes=z["ring_nodes"][:-1]), "ring_nodes is not {nodes} rows of 3 floats"),
    (lambda z: z.update(ring_nodes=z["ring_nodes"][:, :2]), "ring_nodes is not {nodes} rows of 3 floats"),
    (lambda z: z.update(ring_nodes=z["ring_nodes"].astype(np.int64)), "ring_nodes is not {nodes} rows of 3 floats"),
    (lambda z: z.update(ring_params=z["ring_params"][:-1]), "ring_params is not {rings} rows of 3 floats"),
    (lambda z: z.update(ring_counts=z["ring_counts"][:-1]), "ring_counts is not one count per frame"),
    (lambda z: z.update(ring_counts=-z["ring_counts"]), "ring_counts is not one count per frame"),
    (lambda z: z.pop("ring_params"), "ring_params is not {rings} rows"),
    (lambda z: z.update(density=z["density"][:, 0]), "density is not one grid per frame"),
])
def test_broken_rings_and_grids_are_refused_in_one_line(runs, tmp_path, capsys, change, message):
    z = dict(np.load(runs["rings3d"]))
    message = message.format(nodes=z["ring_sizes"].sum(), rings=z["ring_counts"].sum())  # the run's, before the change
    change(z)
    broken = tmp_path / "broken.npz"
    np.savez(broken, **z)
    out = tmp_path / "out"
    for fmt in ("vtu", "csv"):
        assert f"is not a flowsim run ({message}" in refused(capsys, str(broken), "--format", fmt, "--out", str(out))
    assert not out.exists()  # refused before anything was written
