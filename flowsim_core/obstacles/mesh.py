"""Loading a triangle mesh (STL, OBJ, PLY or GLB, read by trimesh) and the checks that make it usable.

Every failure is a MeshError whose message is one line naming the file, so that the command
line and the viewer can show it as it is. The faces are counted from the file's bytes
(face_count.py) and a mesh past MAX_FACES is refused before trimesh builds it; what a refused
load did build is handed back to the system, so that refusals do not add up in a server's memory.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import io
import os

import numpy as np
import trimesh

from .face_count import COUNTED_TYPES, FaceCountError, count_faces

MAX_FACES = 200_000  # a bigger mesh makes the grid build and exact_inside slow; decimate it first
MAX_BYTES = 64 * 2**20  # uploads through the viewer
MAX_FILE_BYTES = 64 * 2**20  # mesh files (200,000 faces take under 60 MB even as ASCII STL)


class MeshError(ValueError):
    """A mesh that cannot be used as an obstacle; the message is one line naming the file."""


def _err(name: str, msg: str) -> MeshError:
    return MeshError(f"{name}: {' '.join(str(msg).split())}")


def _validate(mesh, name: str) -> trimesh.Trimesh:
    if not isinstance(mesh, trimesh.Trimesh):
        raise _err(name, f"not a triangle mesh (loaded a {type(mesh).__name__})")
    faces = np.asarray(mesh.faces)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    if len(faces) == 0:
        raise _err(name, "empty mesh (no faces)")
    if len(faces) > MAX_FACES:
        raise _err(name, f"{len(faces)} faces, more than MAX_FACES = {MAX_FACES}; decimate it")
    if not np.all(np.isfinite(verts)):
        raise _err(name, "non-finite vertex coordinates (nan or inf)")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise _err(name, "face indices out of range")
    # Loaded with process=False so that trimesh cannot silently drop non-finite vertices; merge
    # duplicates now (STL stores each triangle's corners separately) so edges are shared.
    with np.errstate(all="ignore"):
        return trimesh.Trimesh(vertices=verts, faces=faces, process=True)


def _libc_trim():
    """glibc's malloc_trim, or None elsewhere: freed numpy and Python memory stays in the
    allocator's arenas (one per thread that loaded) until trimmed."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc.malloc_trim
    except (OSError, AttributeError):
        return None


_MALLOC_TRIM = _libc_trim()


def release_memory() -> None:
    """Collect what a refused load left (trimesh's caches hold cycles) and give the freed pages back."""
    gc.collect()
    if _MALLOC_TRIM is not None:
        _MALLOC_TRIM(0)


def _load(data: bytes, file_type: str, name: str) -> trimesh.Trimesh:
    if file_type not in COUNTED_TYPES:
        raise _err(name, f"not a mesh (type {file_type or 'unknown'!r}; one of {', '.join(COUNTED_TYPES)} is read)")
    try:
        return _build(data, file_type, name)
    except MeshError as exc:
        message = str(exc)
    # out of the except block: the traceback (and the frames holding trimesh's arrays) is gone
    release_memory()
    raise MeshError(message)


def _build(data: bytes, file_type: str, name: str) -> trimesh.Trimesh:
    try:
        faces = count_faces(data, file_type, stop_at=MAX_FACES)
    except FaceCountError as exc:
        raise _err(name, f"not a mesh ({exc})"[:300]) from None
    if faces > MAX_FACES:  # before trimesh builds it: a 2-million-face GLB costs ~300 MB to build
        raise _err(name, f"{faces} faces, more than MAX_FACES = {MAX_FACES}; decimate it")
    try:
        # trimesh computes normals on whatever it read; nan there is checked below, not raised
        with np.errstate(all="ignore"):
            mesh = trimesh.load(io.BytesIO(data), file_type=file_type, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for malformed files
        raise _err(name, f"not a mesh ({type(exc).__name__}: {exc})"[:300]) from None
    return _validate(mesh, name)


def load_mesh(path) -> trimesh.Trimesh:
    """Load a triangle mesh file (STL, OBJ, PLY, GLB by its name's suffix), checked. Raises MeshError."""
    name = str(path)
    if not os.path.exists(name):
        raise _err(name, "no such file")
    if not os.path.isfile(name):
        raise _err(name, "not a regular file")
    if not os.access(name, os.R_OK):
        raise _err(name, "cannot read (permission denied)")
    size = os.path.getsize(name)
    if size == 0:
        raise _err(name, "empty file")
    if size > MAX_FILE_BYTES:  # a bigger file would be read whole before MAX_FACES is checked
        raise _err(name, f"{size} bytes, more than MAX_FILE_BYTES = {MAX_FILE_BYTES}")
    try:
        with open(name, "rb") as f:  # read once: what is counted is what is loaded
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise _err(name, f"cannot read ({exc.strerror or type(exc).__name__})") from None
    if len(data) > MAX_FILE_BYTES:
        raise _err(name, f"more than MAX_FILE_BYTES = {MAX_FILE_BYTES}")
    return _load(data, os.path.splitext(name)[1].lower().lstrip("."), name)


def load_mesh_bytes(data: bytes, file_type: str, name: str) -> trimesh.Trimesh:
    """Load an uploaded mesh from its bytes; `file_type` is an extension ("stl", ".obj")."""
    if len(data) == 0:
        raise _err(name, "empty file")
    if len(data) > MAX_BYTES:
        raise _err(name, f"{len(data)} bytes, more than MAX_BYTES = {MAX_BYTES}")
    return _load(bytes(data), str(file_type).lower().lstrip("."), name)
