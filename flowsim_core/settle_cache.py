"""The settled water, kept on disk: a scene that settles its water behind a gate (water.settle_time)
runs thousands of steps before t = 0 at every load; the same scene, on the same code, settles to
the same bytes, so the second load reads them instead.

The file is an uncompressed .npz in `cache_dir()`, named by its key and holding it: a SHA-256 of
everything the settle's outcome depends on,
  * the checked water parameters and the domain (the gate's box is built from both),
  * the obstacles as the settle sees them: each one's distance grid, pose and mesh, in order,
  * the code: the bytes of the flowsim_core modules the settle runs through (the import closure
    of water.py and of the obstacles package, found by reading their import lines), the numpy, numba
    and Python versions and the machine's architecture.
The random stream is not in it: neither init_water nor the settle draws from it. The arrays are
stored as they are (float64, int64), so a state read back steps to the same bytes as a fresh one.

A file that cannot be read, or reads as anything but this key's state (another key, another
format, arrays of the wrong kind or shape, non-finite values), is a miss: the water is settled
again and the file rewritten. A folder that cannot be written is not an error either: the run
goes on without the cache. Writes go to a temporary file in the same folder, then os.replace, so
a reader (another process) sees the old file or the new one, never half of one.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import re
import tempfile
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numba
import numpy as np

from . import water as water_model
from .domain import Domain
from .water import WaterParams, WaterState

FORMAT = "flowsim-settled-water/1"  # changes when the file's layout does
MAX_FILES = 64  # settled states kept; the least recently used go first (a 3D dam break's is 0.5 MB)
PREFIX = "settled-water-"
ARRAYS = (*WaterState.ROWS, "emit_phase")
# the state's other fields, each with the type it is stored and read back as (that of its default;
# a None default: an optional float); not the obstacles' key its clearance was taken for, so that a
# state read back starts with its clearance not known
SCALARS = {f.name: (type(f.default),) if f.default is not None else (float, type(None))
           for f in fields(WaterState) if f.name not in ARRAYS and f.name != "clearance_for"}
PACKAGE = Path(__file__).resolve().parent
CLOSURE_ROOTS = ("water.py", "obstacles/__init__.py", "settle_cache.py")  # relative to PACKAGE


def cache_dir() -> Path | None:
    """$FLOWSIM_CACHE_DIR, else $XDG_CACHE_HOME/flowsim, else ~/.cache/flowsim (None: no home)."""
    own = os.environ.get("FLOWSIM_CACHE_DIR")
    if own:
        return Path(own)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg and os.path.isabs(xdg):  # the XDG spec: a relative value is to be ignored
        return Path(xdg) / "flowsim"
    try:
        return Path.home() / ".cache" / "flowsim"
    except RuntimeError:  # no home directory to be found
        return None


def settled_water(params: WaterParams, domain: Domain, obstacles=None, progress=None) -> WaterState:
    """init_water then settle_water (water.py), or the state a previous settle of the same key left.
    `progress(fraction)` as settle_water's; it is not called on a hit."""
    state = water_model.init_water(params, obstacles)
    if params.settle_time <= 0 or not state.count:
        return state  # nothing to settle, nothing to keep
    folder = cache_dir() if code_digest() else None
    key = settle_key(params, domain, obstacles)
    path = None if folder is None else folder / f"{PREFIX}{key}.npz"
    if path is not None:
        hit = read_state(path, key, params)
        if hit is not None:
            cached, lost = hit
            if obstacles is not None:
                obstacles.lost += lost  # the paths the settle could not trace, as a fresh settle counts them
            _touch(path)
            return cached
    lost_before = getattr(obstacles, "lost", 0)
    water_model.settle_water(state, params, domain, obstacles, progress=progress)
    if path is not None:
        write_state(path, key, state, getattr(obstacles, "lost", 0) - lost_before)
    return state


# -- the key ---------------------------------------------------------------------------------------


def settle_key(params: WaterParams, domain: Domain, obstacles=None) -> str:
    h = hashlib.sha256()
    h.update(FORMAT.encode())
    h.update(code_digest().encode())
    tables = {"water": asdict(params), "domain": asdict(domain)}
    # json writes a float by repr, which reads back to the same double: equal keys, equal values
    h.update(json.dumps(tables, sort_keys=True).encode())
    for ob in obstacles or ():
        h.update(f"obstacle {ob.dimension}".encode())
        for a in (ob.grid.values, ob.grid.origin, np.float64(ob.grid.spacing), ob.matrix,
                  ob.mesh.vertices, ob.mesh.faces):
            _hash_array(h, a)
    return h.hexdigest()


def _hash_array(h, a) -> None:
    a = np.ascontiguousarray(a)
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """The code the settle runs: read once, as this module is imported, right after the modules it
    hashes (a source edited while the process runs is not the code that process runs). "" when
    the sources cannot be read (an install without them): then nothing is cached."""
    h = hashlib.sha256()
    try:
        sources = settle_sources()
        if PACKAGE / "water.py" not in sources:
            return ""
        for path in sources:
            h.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0")
            h.update(path.read_bytes())
    except (OSError, UnicodeDecodeError):
        return ""
    versions = (np.__version__, numba.__version__, platform.python_version(), platform.machine())
    h.update(repr(versions).encode())
    return h.hexdigest()


def settle_sources() -> list[Path]:
    """The flowsim_core source files reachable by import from CLOSURE_ROOTS, sorted."""
    seen: set[Path] = set()
    todo = [PACKAGE / root for root in CLOSURE_ROOTS]
    while todo:
        path = todo.pop()
        if path in seen or not path.is_file():
            continue
        seen.add(path)
        todo.extend(_imported_files(path))
    return sorted(seen)


# `from .x import a, b`, `from . import (a, b)`, `from flowsim_core.x import a`; `import flowsim_core.x`.
# Read as text, not parsed: parsing the modules took most of a second on a busy machine. A match in
# a docstring or a line under `if TYPE_CHECKING` only adds a file, and a superset costs no more than
# a miss when that file changes.
FROM_IMPORT = re.compile(r"^[ \t]*from[ \t]+(\.*)([\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)", re.M)
PLAIN_IMPORT = re.compile(r"^[ \t]*import[ \t]+([\w.]+)", re.M)


def _imported_files(path: Path) -> list[Path]:
    """The package's files that `path` imports, by relative or flowsim_core.* names."""
    text = path.read_text(encoding="utf-8")
    out = []
    for dots, module, names in FROM_IMPORT.findall(text):
        parts = module.split(".") if module else []
        if dots:
            base = path.parent
            for _ in range(len(dots) - 1):
                base = base.parent
        elif parts and parts[0] == PACKAGE.name:
            base, parts = PACKAGE, parts[1:]
        else:
            continue
        target = base.joinpath(*parts)
        if parts:  # `from .x import y`: the module x, or the package x
            out += [target.with_suffix(".py"), target / "__init__.py"]
        for name in re.sub(r"#[^\n]*", "", names).strip("()").split(","):
            name = name.split()[0] if name.split() else ""
            if name.isidentifier():  # y may be a module: `from . import water`, `from .obstacles import mesh`
                out += [target / f"{name}.py", target / name / "__init__.py"]
    for module in PLAIN_IMPORT.findall(text):
        parts = module.split(".")
        if parts[0] == PACKAGE.name and len(parts) > 1:
            target = PACKAGE.joinpath(*parts[1:])
            out += [target.with_suffix(".py"), target / "__init__.py"]
    return [p for p in out if p.is_relative_to(PACKAGE)]  # built from the resolved PACKAGE: no ".." in them


# -- the file --------------------------------------------------------------------------------------


def read_state(path: Path, key: str, params: WaterParams) -> tuple[WaterState, int] | None:
    """(the state, the obstacles' lost paths during its settle) stored under `key`, or None."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"][()]))
            if meta.get("format") != FORMAT or meta.get("key") != key:
                return None
            arrays = {name: z[name] for name in ARRAYS}
    except Exception:  # noqa: BLE001 - a broken file can make the zip and npy readers raise anything: a miss
        return None
    return _checked(meta, arrays, params)


def _checked(meta: dict, arrays: dict, params: WaterParams) -> tuple[WaterState, int] | None:
    scalars, lost = meta.get("scalars"), meta.get("lost")
    if not isinstance(scalars, dict) or set(scalars) != set(SCALARS) or type(lost) is not int or lost < 0:
        return None
    positions = arrays["positions"]
    n = positions.shape[0] if positions.ndim else -1
    shapes = {"positions": ((n, params.dimension), "f8"), "velocities": ((n, params.dimension), "f8"),
              "ids": ((n,), "i8"), "fill": ((n,), "f8"), "emit_phase": ((len(params.emitters),), "f8")}
    for name, (shape, kind) in shapes.items():
        a = arrays[name]
        if a.shape != shape or a.dtype != np.dtype(kind) or (a.dtype.kind == "f" and not np.isfinite(a).all()):
            return None
    if n > params.budget:
        return None
    for name, types in SCALARS.items():
        if type(scalars[name]) not in types:
            return None
    rows: dict[str, Any] = {name: np.ascontiguousarray(arrays[name]) for name in ARRAYS}
    return WaterState(**rows, **scalars), lost


def write_state(path: Path, key: str, state: WaterState, lost: int) -> bool:
    """Write atomically; False (and nothing left behind) when the folder cannot take it."""
    meta = {"format": FORMAT, "key": key, "lost": int(lost),
            "scalars": {name: _plain(getattr(state, name), types) for name, types in SCALARS.items()}}
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{PREFIX}", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **{name: getattr(state, name) for name in ARRAYS})
        os.replace(tmp, path)
    except OSError:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        return False
    _prune(path.parent)
    return True


def _plain(value, types):
    """A counter or a time as the Python int or float json writes (a numpy scalar it would refuse)."""
    return None if value is None else types[0](value)


def _touch(path: Path) -> None:
    try:
        os.utime(path)  # the least recently used go first (_prune)
    except OSError:
        pass


def _prune(folder: Path) -> None:
    try:
        files = sorted(folder.glob(f"{PREFIX}*.npz"), key=lambda p: p.stat().st_mtime)
        for old in files[:-MAX_FILES]:
            old.unlink()
    except OSError:  # another process pruned it first, or the folder is not ours to prune
        pass


code_digest()
