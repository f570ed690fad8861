"""`flowsim export`: a run's `.npz` (app/runfile.py) as files the tools users already have open.

  vtu  ParaView: each particle series (water, smoke, fire, the 2D eddies) as one VTU point cloud per
       saved frame (vertex cells, the series' per-particle values as point data), and a `.pvd`
       collection listing each file with its simulated time; a 3D run's vortex rings (the smoke's
       `rings`, the flame's `fire_rings`) as one VTU of closed polylines per frame (a line cell per
       segment, the last node joined to the first; each node carries its ring's gamma, delta,
       fixed and index as point data), with their `.pvd`; the smoke's density as VTK image data
       (`.vti`, one per frame, with its own `.pvd`): the 2D image in the plane z = 0, the 3D grid
       over the domain box, the density as cell data. 2D runs lie in the plane z = 0.
  ply  Blender: each particle series as one PLY point cloud per frame, per-particle values as
       vertex properties (a vector as its x, y, z components).
  csv  a spreadsheet: the run's measures, one row per saved frame, a header naming each unit.

Every output file is written under a temporary name in the output folder and renamed into place, so
an export that fails leaves no truncated file under a real name; an existing file is replaced only
with `force`. Bad input (no such file, a folder, not an .npz, an .npz that is not a flowsim run, an
existing output) raises ParamError with one line, before anything is written. What the npz holds
beyond the arrays named here is left out, as are arrays of the other dimension's layout (2D eddy
rows in a 3D run, rings in a 2D run): the export writes the rest.
"""

from __future__ import annotations

import base64
import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowsim_core import ParamError

FORMATS = ("vtu", "ply", "csv")
MIN_DIGITS = 4  # frame numbers in file names: water_0000.vtu, ...
INT32_MAX = 2**31 - 1  # PLY has no 64-bit integer type Blender reads


@dataclass(frozen=True)
class Series:
    """One kind of particle in the npz: its `*counts` array splits its rows into frames."""

    name: str  # the output files' stem: water_0000.vtu
    counts: str
    positions: str  # the (N, D) array of positions, or of packed rows whose first `columns` are them
    values: tuple[tuple[str, str, int | None], ...]  # (point data name, array, its column or None)
    columns: int | None = None  # the eddies' rows pack the centre (2 columns) with three values


SERIES = (
    Series("water", "counts", "positions", (("velocity", "velocities", None), ("id", "ids", None))),
    Series("smoke", "smoke_counts", "smoke_positions", (("density", "smoke_density", None),)),
    Series("fire", "fire_counts", "fire_positions", (("pressure", "fire_pressure", None),)),
    # eddies: rows of centre x, y, radius, omega now, fixed (app/runfile.py)
    Series("eddies", "eddy_counts", "eddies", (("radius", "eddies", 2), ("omega", "eddies", 3), ("fixed", "eddies", 4)),
           columns=2),
    Series("fire_eddies", "fire_eddy_counts", "fire_eddies",
           (("radius", "fire_eddies", 2), ("omega", "fire_eddies", 3), ("fixed", "fire_eddies", 4)), columns=2),
)
REQUIRED = ("t", "counts", "positions", "velocities", "ids", "params")


@dataclass(frozen=True)
class RingSeries:
    """One field of 3D vortex rings in the npz: `counts` splits `sizes` and `params` (a row per
    ring) into frames, `sizes` splits `nodes` into rings (app/runfile.py)."""

    name: str  # the output files' stem: rings_0000.vtu
    prefix: str  # the npz's: "" for the smoke's rings, "fire_" for the flame's

    @property
    def counts(self) -> str:
        return f"{self.prefix}ring_counts"

    @property
    def keys(self) -> tuple[str, str, str, str]:
        return tuple(f"{self.prefix}ring_{k}" for k in ("counts", "sizes", "nodes", "params"))  # type: ignore[return-value]


RING_SERIES = (RingSeries("rings", ""), RingSeries("fire_rings", "fire_"))
RING_VALUES = ("gamma", "delta", "fixed")  # ring_params' columns: circulation now m^2/s, core m, 1 fixed / 0 free
MIN_RING_NODES = 3  # a closed loop of line segments
LEDGER = ("emitted", "present", "dissipated", "removed", "left_domain")


def _shown(path) -> str:
    """A path in an error message, cut in its middle to keep the line short."""
    text = str(path)
    return text if len(text) <= 80 else text[:38] + "..." + text[-39:]


@dataclass(frozen=True)
class Run:
    """A flowsim run read from its npz: frame times, dimension, domain box and the arrays."""

    t: np.ndarray  # (F,) s
    dimension: int
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    arrays: dict[str, np.ndarray]

    models: tuple[str, ...]

    def frames(self, series: Series) -> list[tuple[np.ndarray, dict[str, np.ndarray]]] | None:
        """Per frame: positions (N, 3), z = 0 in 2D, and point data; None when the run has none
        (the water's arrays are there, empty, in a run without water)."""
        if series.counts not in self.arrays or (series.name == "water" and "water" not in self.models):
            return None
        cuts = np.cumsum(self.arrays[series.counts])[:-1]
        raw = self.arrays[series.positions]
        x = raw[:, : series.columns] if series.columns else raw
        x = np.column_stack([x, np.zeros((len(x), 3 - x.shape[1]), x.dtype)])
        values = {}
        for name, key, column in series.values:
            a = self.arrays[key] if column is None else self.arrays[key][:, column]
            if a.ndim == 2:  # a vector: 3 components, z = 0 in 2D (ParaView's glyphs want three)
                a = np.column_stack([a, np.zeros((len(a), 3 - a.shape[1]), a.dtype)])
            values[name] = a
        split = {name: np.split(a, cuts) for name, a in values.items()}
        return [(p, {name: split[name][k] for name in values}) for k, p in enumerate(np.split(x, cuts))]

    def rings(self, series: RingSeries) -> list[tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]] | None:
        """Per frame: the nodes (M, 3), the segments (M, 2) joining each node to the next round its
        ring (the last to the first), and per node its ring's values and index in the frame (in order
        of birth); None when the run has no such rings."""
        if series.counts not in self.arrays:
            return None
        counts, sizes, nodes, params = (self.arrays[k] for k in series.keys)
        ring_cuts = np.cumsum(counts)[:-1]
        frame_sizes = np.split(sizes.astype(np.int64), ring_cuts)
        frame_params = np.split(params, ring_cuts)
        frame_nodes = np.split(nodes, np.cumsum([int(s.sum()) for s in frame_sizes])[:-1])
        out = []
        for x, size, p in zip(frame_nodes, frame_sizes, frame_params):
            ring = np.repeat(np.arange(len(size), dtype=np.int64), size)
            start = np.cumsum(size) - size
            following = np.arange(1, len(x) + 1, dtype=np.int64)
            following[start + size - 1] = start  # the loop closes: the ring's last node to its first
            segments = np.column_stack([np.arange(len(x), dtype=np.int64), following])
            values = {name: p[ring, k] for k, name in enumerate(RING_VALUES)}
            values["ring"] = ring
            out.append((x, segments, values))
        return out


def read_run(path: str | Path) -> Run:
    """The run at `path`, its arrays checked against each other; ParamError in one line otherwise."""
    path = Path(path)
    where = _shown(path)
    if not path.exists():
        raise ParamError(f"RUN: {where}: no such file")
    if path.is_dir():
        raise ParamError(f"RUN: {where} is a folder; name the .npz a run wrote (flowsim run --out)")
    if not zipfile.is_zipfile(path):
        raise ParamError(f"RUN: {where} is not an .npz (numpy's zip of arrays)")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in REQUIRED if k not in z.files]
            if missing:
                raise ParamError(f"RUN: {where} is not a flowsim run (no {', '.join(missing)} array)")
            arrays = {k: z[k] for k in z.files}
    except ParamError:
        raise
    except Exception as exc:  # a member that is not an .npy, an object array, a truncated zip
        raise ParamError(f"RUN: {where} is not an .npz numpy can read ({' '.join(str(exc).split())[:100]})") from None
    try:
        run = _checked(arrays)
    except (ValueError, TypeError, KeyError) as exc:
        raise ParamError(f"RUN: {where} is not a flowsim run ({' '.join(str(exc).split())[:160]})") from None
    return run


def _checked(a: dict[str, np.ndarray]) -> Run:
    """The arrays as FrameRecorder wrote them, or ValueError naming the first that is not."""
    t = a["t"]
    if t.ndim != 1 or len(t) == 0 or t.dtype.kind != "f" or not np.all(np.isfinite(t)):
        raise ValueError("t is not a list of frame times")
    params = json.loads(str(a["params"]))
    if not isinstance(params, dict):
        raise ValueError("params is not a JSON table")
    dim = params.get("dimension")
    box = params.get("domain", {})
    if dim not in (2, 3) or len(box.get("lower", ())) != dim or len(box.get("upper", ())) != dim:
        raise ValueError("params has no dimension and domain box")
    frames = len(t)
    a = dict(a)
    if dim != 2:  # the eddies' rows have a 2D layout: a 3D run's are left out
        for key in (s.counts for s in SERIES if s.columns):
            a.pop(key, None)
    else:  # rings are 3D
        for key in (r.counts for r in RING_SERIES):
            a.pop(key, None)
    for s in SERIES:
        if s.counts not in a:
            continue
        counts = a[s.counts]
        if counts.shape != (frames,) or counts.dtype.kind not in "iu" or np.any(counts < 0):
            raise ValueError(f"{s.counts} is not one count per frame")
        rows = int(counts.sum())
        width = (s.columns + 3) if s.columns else dim
        x = a.get(s.positions)
        if x is None or x.ndim != 2 or x.shape != (rows, width):
            raise ValueError(f"{s.positions} is not {rows} rows of {width} columns")
        for _, key, column in s.values:
            v = a.get(key)
            if v is None or len(v) != rows or (column is None and v.ndim == 2 and v.shape[1] != dim):
                raise ValueError(f"{key} does not match {s.counts}")
    for r in RING_SERIES:
        if r.counts in a:
            _check_rings(a, r, frames)
    if "density" in a and (a["density"].ndim != dim + 1 or len(a["density"]) != frames
                           or 0 in a["density"].shape[1:]):
        raise ValueError(f"density is not one {'image' if dim == 2 else 'grid'} per frame")
    if "ledger" in a and a["ledger"].shape != (frames, len(LEDGER)):
        raise ValueError("ledger is not one row of five per frame")
    models = params.get("models")
    if not (isinstance(models, list) and all(isinstance(m, str) for m in models)):
        raise ValueError("params names no models")
    return Run(t, dim, tuple(map(float, box["lower"])), tuple(map(float, box["upper"])), a, tuple(models))


def _check_rings(a: dict[str, np.ndarray], r: RingSeries, frames: int) -> None:
    counts_key, sizes_key, nodes_key, params_key = r.keys
    counts = a[counts_key]
    if counts.shape != (frames,) or counts.dtype.kind not in "iu" or np.any(counts < 0):
        raise ValueError(f"{counts_key} is not one count per frame")
    rings = int(counts.sum())
    sizes = a.get(sizes_key)
    if sizes is None or sizes.shape != (rings,) or sizes.dtype.kind not in "iu" or np.any(sizes < MIN_RING_NODES):
        raise ValueError(f"{sizes_key} is not one size of at least {MIN_RING_NODES} nodes per ring of {counts_key}")
    for key, rows in ((nodes_key, int(sizes.sum())), (params_key, rings)):
        x = a.get(key)
        if x is None or x.shape != (rows, 3) or x.dtype.kind != "f":
            raise ValueError(f"{key} is not {rows} rows of 3 floats")


# -- writers ------------------------------------------------------------------------------------------

Writer = Callable[[Path], None]  # writes one file at the (temporary) path it is given


def write_atomic(path: Path, write: Writer) -> None:
    """`write` into a new file of its own beside `path` (created here, never one left there nor a
    link), then rename it over `path`."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def frame_name(stem: str, k: int, frames: int, ext: str) -> str:
    return f"{stem}_{k:0{max(MIN_DIGITS, len(str(frames - 1)))}d}.{ext}"


def vtu_writer(points: np.ndarray, values: dict[str, np.ndarray], lines: np.ndarray | None = None) -> Writer:
    """A VTU of `points` with `values` as point data: one vertex cell per point, or the `lines`
    (K, 2) as line cells (point indices)."""
    import meshio

    if len(points) == 0:
        return text_writer(empty_vtu_text(points, values))
    cells = [("vertex", np.arange(len(points)).reshape(-1, 1))] if lines is None else [("line", lines)]
    mesh = meshio.Mesh(points, cells, point_data=values)
    return lambda tmp: meshio.write(tmp, mesh, file_format="vtu", binary=True, compression="zlib")


VTK_TYPES = {"f4": "Float32", "f8": "Float64", "i4": "Int32", "i8": "Int64"}


def empty_vtu_text(points: np.ndarray, values: dict[str, np.ndarray]) -> str:
    """A frame with no particle (a water scene before its emitters start): VTK reads an empty VTU
    of compressed arrays, meshio does not, so the empty frame's few lines are written here, with
    the arrays its other frames have (ParaView keeps a series' arrays across its time steps)."""
    def array(name: str, a: np.ndarray) -> str:
        kind = VTK_TYPES[a.dtype.str[1:]]
        parts = f' NumberOfComponents="{a.shape[1]}"' if a.ndim == 2 else ""
        return f'        <DataArray type="{kind}" Name="{name}"{parts} format="ascii"></DataArray>\n'

    point_data = "".join(array(name, a) for name, a in values.items())
    return ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="0.1" byte_order="LittleEndian">\n'
            '  <UnstructuredGrid>\n    <Piece NumberOfPoints="0" NumberOfCells="0">\n'
            f"      <Points>\n{array('Points', points)}      </Points>\n"
            '      <Cells>\n        <DataArray type="Int64" Name="connectivity" format="ascii"></DataArray>\n'
            '        <DataArray type="Int64" Name="offsets" format="ascii"></DataArray>\n'
            '        <DataArray type="UInt8" Name="types" format="ascii"></DataArray>\n      </Cells>\n'
            f"      <PointData>\n{point_data}      </PointData>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n")


def ply_writer(points: np.ndarray, values: dict[str, np.ndarray]) -> Writer:
    import meshio

    data = {}
    for name, a in values.items():
        if a.ndim == 2:  # meshio's PLY writer keeps only 1-D vertex properties
            data.update({f"{name}_{axis}": a[:, i] for i, axis in enumerate("xyz")})
        elif a.dtype.kind in "iu":
            if len(a) and int(a.max()) > INT32_MAX:
                raise ParamError(f"{name}: values over {INT32_MAX} do not fit PLY's 32-bit integers")
            data[name] = a.astype(np.int32)
        else:
            data[name] = a
    mesh = meshio.Mesh(points, [], point_data=data)
    return lambda tmp: meshio.write(tmp, mesh, file_format="ply", binary=True)


def pvd_text(files: list[str], times: np.ndarray) -> str:
    """ParaView's collection of a time series: each file with its simulated time (repr: exact)."""
    rows = "".join(f'    <DataSet timestep="{float(t)!r}" group="" part="0" file="{name}"/>\n'
                   for name, t in zip(files, times))
    return ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
            f"  <Collection>\n{rows}  </Collection>\n</VTKFile>\n")


def _base64_block(data: np.ndarray) -> str:
    """VTK's inline binary: the byte count (UInt64) and the data, each base64-encoded on its own."""
    raw = np.ascontiguousarray(data).tobytes()
    return (base64.b64encode(np.array([len(raw)], "<u8").tobytes()) + base64.b64encode(raw)).decode("ascii")


def vti_text(image: np.ndarray, lower, upper) -> str:
    """VTK ImageData of the smoke's density over the domain box, the density as cell data: a 2D
    image (ny, nx), top row first, one cell per pixel in the plane z = 0; or a 3D grid (nz, ny, nx)
    indexed [z, y, x] from the box's lower corner, one cell per grid cell (flowsim_core.density)."""
    if image.ndim == 2:
        ny, nx = image.shape
        dx, dy = (upper[0] - lower[0]) / nx, (upper[1] - lower[1]) / ny
        cells = np.asarray(image[::-1], dtype="<f4")  # VTK's rows run from y = lower upwards
        origin = f"{float(lower[0])!r} {float(lower[1])!r} 0.0"
        spacing = f"{dx!r} {dy!r} {dx!r}"
        extent = f"0 {nx} 0 {ny} 0 0"
    else:  # VTK's cell order runs x fastest, then y, then z: the grid's own C order
        dims = image.shape[::-1]
        cells = np.asarray(image, dtype="<f4")
        origin = " ".join(repr(float(v)) for v in lower)
        spacing = " ".join(repr((hi - lo) / n) for lo, hi, n in zip(lower, upper, dims))
        extent = " ".join(f"0 {n}" for n in dims)
    return ('<?xml version="1.0"?>\n'
            '<VTKFile type="ImageData" version="0.1" byte_order="LittleEndian" header_type="UInt64">\n'
            f'  <ImageData WholeExtent="{extent}" Origin="{origin}" Spacing="{spacing}">\n'
            f'    <Piece Extent="{extent}">\n      <CellData Scalars="density">\n'
            '        <DataArray type="Float32" Name="density" NumberOfComponents="1" format="binary">\n'
            f"          {_base64_block(cells)}\n        </DataArray>\n      </CellData>\n"
            "    </Piece>\n  </ImageData>\n</VTKFile>\n")


def text_writer(text: str) -> Writer:
    return lambda tmp: tmp.write_text(text, encoding="utf-8")


# -- the measures ---------------------------------------------------------------------------------------


def measures(run: Run) -> list[tuple[str, str, np.ndarray]]:
    """(name, unit, one value per frame): what the npz holds per frame, and the viewer's chart
    measures that follow from it (mean kinetic energy, the smoke's spread)."""
    a, out = run.arrays, [("t", "s", run.t)]
    for s in SERIES:
        frames = run.frames(s)
        if frames is None:
            continue
        out.append((f"{s.name}_count", "1", a[s.counts]))
        if s.name == "water":  # mean 1/2 |v|^2 over the particles, J/kg, in float64 of the stored float32
            out.append(("water_mean_kinetic_energy", "J/kg", np.array(
                [0.5 * float(np.mean(np.sum(v["velocity"].astype(np.float64) ** 2, axis=1))) if len(x) else 0.0
                 for x, v in frames])))
        if s.name == "smoke":
            out.append(("smoke_spread", "m", np.array([_spread(x[:, :run.dimension], v["density"]) for x, v in frames])))
    out += [(f"{r.name}_count", "1", a[r.counts]) for r in RING_SERIES if r.counts in a]
    if "ledger" in a:
        out += [(f"smoke_{name}", "smoke", a["ledger"][:, k]) for k, name in enumerate(LEDGER)]
    return out


def _spread(x: np.ndarray, w: np.ndarray) -> float:
    """The density-weighted RMS distance of the smoke from its centre of mass, m."""
    x, w = x.astype(np.float64), w.astype(np.float64)
    total = float(w.sum())
    if total <= 0:
        return 0.0
    d = x - (x * w[:, None]).sum(axis=0) / total
    return float(np.sqrt((np.sum(d * d, axis=1) * w).sum() / total))


def csv_text(run: Run) -> str:
    columns = measures(run)
    lines = [",".join(f"{name} ({unit})" for name, unit, _ in columns)]
    for k in range(len(run.t)):
        lines.append(",".join(repr(int(v[k])) if v.dtype.kind in "iu" else repr(float(v[k])) for _, _, v in columns))
    return "\n".join(lines) + "\n"


# -- the plan of files, and the export --------------------------------------------------------------


def plan(run: Run, fmt: str) -> dict[str, Writer]:
    """Every file the export writes, by name, with its writer (nothing is written yet)."""
    files: dict[str, Writer] = {}
    n = len(run.t)
    if fmt == "csv":
        files["measures.csv"] = text_writer(csv_text(run))
        return files
    for s in SERIES:
        frames = run.frames(s)
        if frames is None:
            continue
        names = [frame_name(s.name, k, n, fmt) for k in range(n)]
        for name, (points, values) in zip(names, frames):
            files[name] = (vtu_writer if fmt == "vtu" else ply_writer)(points, values)
        if fmt == "vtu":
            files[f"{s.name}.pvd"] = text_writer(pvd_text(names, run.t))
    for r in RING_SERIES if fmt == "vtu" else ():
        rings = run.rings(r)
        if rings is None:
            continue
        names = [frame_name(r.name, k, n, "vtu") for k in range(n)]
        for name, (nodes, segments, values) in zip(names, rings):
            files[name] = vtu_writer(nodes, values, lines=segments)
        files[f"{r.name}.pvd"] = text_writer(pvd_text(names, run.t))
    if fmt == "vtu" and "density" in run.arrays:
        names = [frame_name("density", k, n, "vti") for k in range(n)]
        for name, image in zip(names, run.arrays["density"]):
            files[name] = text_writer(vti_text(image, run.lower, run.upper))
        files["density.pvd"] = text_writer(pvd_text(names, run.t))
    return files


def export_run(run_path: str | Path, fmt: str, out_dir: str | Path, force: bool = False) -> list[Path]:
    """Write the run at `run_path` as `fmt` (FORMATS) into the folder `out_dir` (made if missing);
    returns the files written. An output file that exists already is refused unless `force`."""
    if fmt not in FORMATS:
        raise ParamError(f"--format: unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    run = read_run(run_path)
    out = Path(out_dir)
    files = plan(run, fmt)
    taken = [name for name in files if os.path.lexists(out / name)]
    if taken and not force:
        more = f" (and {len(taken) - 1} more)" if len(taken) > 1 else ""
        raise ParamError(f"--out: {_shown(out / taken[0])} exists{more}; add --force to replace")
    for name in taken:
        if (out / name).is_dir():
            raise ParamError(f"--out: {_shown(out / name)} is a folder; it cannot be replaced by a file")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, write in files.items():
        write_atomic(out / name, write)
        written.append(out / name)
    return written
