"""The number of triangles a mesh file will make, read from its bytes before anything is built.

trimesh builds the whole mesh (and, for a GLB, every accessor) before its faces can be counted:
a 36 MB GLB of 2 million triangles costs several hundred MB to find out it is too big. These
counters read only what the formats declare (a header, a JSON chunk, the face lines) and match
what trimesh builds from the same bytes, so that a mesh past MAX_FACES is refused before it is
built. A declaration the file cannot hold (a count past the bytes there) is refused too: that is
where a small file makes a reader allocate a large array.

Each counter takes the file's bytes and returns the triangle count, or raises FaceCountError with
a one-line reason.
"""

from __future__ import annotations

import json
import re
import struct

import numpy as np

COUNTED_TYPES = ("stl", "obj", "ply", "glb")


class FaceCountError(ValueError):
    """The file's declarations are unreadable or do not fit in its bytes (one line)."""


# -- STL ----------------------------------------------------------------------------------------

STL_HEADER = 84  # 80 bytes of anything, then the triangle count (uint32, little-endian)
STL_TRIANGLE = 50  # normal, three corners (12 float32) and 2 attribute bytes


def stl_faces(data: bytes, stop_at: int = 2**63) -> int:
    """A binary STL's header count, if the file's size is exactly that many triangles (trimesh's
    test too: a binary STL may begin with "solid"); otherwise an ASCII STL, whose triangles are
    its `vertex` lines taken three at a time (trimesh reads every `vertex` word, whatever the
    facet lines around them say)."""
    if len(data) >= STL_HEADER:
        (count,) = struct.unpack_from("<I", data, 80)
        if len(data) == STL_HEADER + STL_TRIANGLE * count:
            return count
    else:
        count = None
    lower = data.lower()
    if b"endsolid" not in lower:
        said = "" if count is None else f" of {count} triangles ({STL_HEADER + STL_TRIANGLE * count} bytes)"
        raise FaceCountError(f"neither a binary STL{said} in its {len(data)} bytes nor an ASCII STL "
                             "(no solid ... endsolid); truncated?")
    return lower.count(b"vertex") // 3


# -- OBJ ----------------------------------------------------------------------------------------

_OBJ_FACE_LINE = re.compile(rb"\nf ([^\n]*)")


def obj_faces(data: bytes, stop_at: int = 2**63) -> int:
    """The `f` lines: a polygon of k corners makes k - 2 triangles (trimesh's fan). The text is
    normalised as trimesh does it (a leading newline, CRLF, backslash line continuations)."""
    text = b"\n" + data.strip().replace(b"\r\n", b"\n").replace(b"\\\n", b"") + b"\n"
    lines = text.count(b"\nf ")
    if lines > stop_at:
        return lines  # each makes a triangle at least: too many already, not worth reading
    return sum(max(len(m.group(1).split()) - 2, 0) for m in _OBJ_FACE_LINE.finditer(text))


# -- PLY ----------------------------------------------------------------------------------------

_PLY_TYPES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
              "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
              "double": 8, "float64": 8}
_PLY_FORMATS = {"binary_little_endian": "<", "binary_big_endian": ">"}


def _ply_header(data: bytes):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise FaceCountError("not a PLY file (no 'ply' ... 'end_header')")
    newline = data.find(b"\n", end)
    body = newline + 1 if newline >= 0 else len(data)
    fmt: str | None = None
    elements: list[list] = []  # [name, count, [(type, list count type or None)]]
    for raw in data[:end].decode("latin-1").splitlines()[1:]:
        words = raw.split()
        if not words:
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                elements.append([words[1], int(words[2]), []])
            except ValueError:
                raise FaceCountError(f"PLY element count {words[2]!r} is not a number") from None
            if elements[-1][1] < 0:
                raise FaceCountError(f"PLY element {words[1]} has a negative count")
        elif words[0] == "property" and elements:
            if len(words) == 5 and words[1] == "list":
                elements[-1][2].append((words[3], words[2]))
            elif len(words) == 3:
                elements[-1][2].append((words[1], None))
    return fmt, elements, body


def _ply_row_bytes(props) -> int:
    try:
        return sum(_PLY_TYPES[p[0]] for p in props)
    except KeyError as exc:
        raise FaceCountError(f"PLY property type {exc.args[0]!r} is unknown") from None


def ply_faces(data: bytes, stop_at: int = 2**63) -> int:
    """`element face N` of the header: N polygons. A polygon of k corners makes k - 2 triangles;
    binary PLY rows are read by trimesh with the first row's k, ASCII rows each with its own."""
    fmt, elements, body = _ply_header(data)
    faces = [e for e in elements if e[0] == "face"]
    if not faces or faces[0][1] == 0:
        return 0
    name, n, props = faces[0]
    if n > stop_at:
        return n  # each makes a triangle at least: too many already, not worth reading
    before = elements[:elements.index(faces[0])]
    if fmt == "ascii":
        skip = sum(e[1] for e in before)
        # the face rows' ends, found without splitting the vertex rows into millions of objects
        ends = np.flatnonzero(np.frombuffer(data, np.uint8, offset=body) == ord("\n")) + body
        starts = np.concatenate(([body], ends + 1))[skip:skip + n]
        ends = np.append(ends, len(data))[skip:skip + n]
        rows = [data[a:b] for a, b in zip(starts.tolist(), ends.tolist())]
        try:
            return sum(max(int(float(r.split()[0])) - 2, 0) for r in rows if r.strip())
        except (ValueError, IndexError):
            raise FaceCountError("a PLY face row does not start with its corner count") from None
    if fmt not in _PLY_FORMATS:
        raise FaceCountError(f"PLY format {fmt!r} is not ascii or binary")
    lists = [j for j, p in enumerate(props) if p[1] is not None]
    if not lists:
        return n  # fixed rows: one triangle a row at most
    offset = body + _ply_row_bytes(props[:lists[0]])
    for e in before:  # fixed-size rows only before the faces (with a list, trimesh's own reading is a guess)
        if any(p[1] is not None for p in e[2]):
            raise FaceCountError(f"PLY element {e[0]} before the faces has a list property")
        offset += e[1] * _ply_row_bytes(e[2])
    size = _PLY_TYPES.get(props[lists[0]][1])
    if size is None or offset + size > len(data):
        raise FaceCountError(f"PLY file ends before its first face ({len(data)} bytes)")
    code = {1: "B", 2: "H", 4: "I", 8: "Q"}[size]
    (k,) = struct.unpack_from(_PLY_FORMATS[fmt] + code, data, offset)
    return n * max(k - 2, 1)


# -- GLB ----------------------------------------------------------------------------------------

_GLB_MAGIC, _JSON, _BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
TRIANGLES, TRIANGLE_STRIP = 4, 5  # the primitive modes trimesh makes faces of


def _glb_chunks(data: bytes):
    if len(data) < 20:
        raise FaceCountError(f"GLB shorter than its header ({len(data)} bytes)")
    magic, version, _length = struct.unpack_from("<3I", data, 0)
    if magic != _GLB_MAGIC or version != 2:
        raise FaceCountError("not a glTF 2 binary (GLB) file")
    chunks, at = [], 12
    while at + 8 <= len(data):
        length, kind = struct.unpack_from("<2I", data, at)
        if at + 8 + length > len(data):
            raise FaceCountError(f"GLB chunk of {length} bytes at byte {at} runs past the file's {len(data)}")
        chunks.append((kind, data[at + 8:at + 8 + length]))
        at += 8 + length
    if not chunks or chunks[0][0] != _JSON:
        raise FaceCountError("GLB has no JSON chunk first")
    return chunks


def _buffer_sizes(gltf: dict, bins: list[bytes]) -> list[int]:
    """The bytes each buffer really holds: a BIN chunk (taken in order, as trimesh does) or a
    base64 data URI; a buffer in another file is refused (it could be any size)."""
    sizes, bins = [], list(bins)
    for i, buf in enumerate(gltf.get("buffers", [])):
        uri = buf.get("uri")
        if uri is None:
            sizes.append(len(bins.pop(0)) if bins else 0)
        elif isinstance(uri, str) and uri.startswith("data:") and "," in uri:
            sizes.append(len(uri.split(",", 1)[1].rstrip("=")) * 3 // 4)  # base64: 4 characters, 3 bytes
        else:
            raise FaceCountError(f"GLB buffer {i} is in another file ({str(uri)[:40]!r})")
    return sizes


def _check_accessors(gltf: dict, sizes: list[int], file_bytes: int) -> None:
    """trimesh reads every accessor: each must fit in its buffer view, each view in its buffer;
    accessors with no view are zeros of their count, which the file's own size bounds."""
    views = gltf.get("bufferViews", [])
    for i, view in enumerate(views):
        b, start, length = view.get("buffer", 0), view.get("byteOffset", 0), view["byteLength"]
        if not (0 <= b < len(sizes)) or start < 0 or length < 0 or start + length > sizes[b]:
            raise FaceCountError(f"GLB buffer view {i} ({length} bytes at {start}) is not inside its buffer")
    zeros = 0
    for i, acc in enumerate(gltf.get("accessors", [])):
        count, per = acc["count"], _TYPE_COMPONENTS[acc["type"]]
        item = _COMPONENT_BYTES[acc["componentType"]] * per
        if count < 0:
            raise FaceCountError(f"GLB accessor {i} has a negative count")
        if "bufferView" not in acc:
            zeros += count * item
            continue
        view = views[acc["bufferView"]]
        stride = view.get("byteStride", item)
        need = acc.get("byteOffset", 0) + (stride * (count - 1) + item if count else 0)
        if need > view["byteLength"]:
            raise FaceCountError(f"GLB accessor {i} says {count} items ({need} bytes), more than its "
                                 f"buffer view's {view['byteLength']}")
    if zeros > file_bytes:
        raise FaceCountError(f"GLB accessors without data would fill {zeros} bytes, more than the file's {file_bytes}")


def _primitive_faces(gltf: dict, prim: dict) -> int:
    accessors = gltf.get("accessors", [])
    mode = prim.get("mode", TRIANGLES)
    if mode not in (TRIANGLES, TRIANGLE_STRIP):
        return 0  # points and lines: trimesh makes no faces of them
    source = prim["indices"] if "indices" in prim else prim["attributes"]["POSITION"]
    count = accessors[source]["count"]
    return count // 3 if mode == TRIANGLES else max(count - 2, 0)


def _instances(gltf: dict) -> dict[int, int]:
    """How many times the scene trimesh loads (`scene`, else the first) shows each mesh:
    force="mesh" concatenates one copy per node. trimesh walks the (parent, child) edges from the
    scene's roots, each edge once; a node reached by two edges is counted twice (an upper bound:
    trimesh keeps one of them, except for a mesh of several primitives)."""
    nodes, scenes = gltf.get("nodes", []), gltf.get("scenes", [])
    if not scenes:
        return {}
    queue = [(None, root) for root in scenes[gltf.get("scene", 0)].get("nodes", [])]
    seen: set = set()
    uses: dict[int, int] = {}
    while queue:
        edge = queue.pop()
        if edge in seen:
            continue
        seen.add(edge)
        node = nodes[edge[1]]
        queue.extend((edge[1], child) for child in node.get("children", []))
        if "mesh" in node:
            uses[node["mesh"]] = uses.get(node["mesh"], 0) + 1
    return uses


def glb_faces(data: bytes, stop_at: int = 2**63) -> int:
    """The triangles of each mesh primitive (indices count / 3, or POSITION count / 3 when
    unindexed; a strip's count - 2), once per node that shows the mesh. Every mesh is built once
    whether shown or not, so the larger of the two totals is what is allocated."""
    chunks = _glb_chunks(data)
    try:
        gltf = json.loads(chunks[0][1].decode("utf-8"))
        _check_accessors(gltf, _buffer_sizes(gltf, [c for kind, c in chunks[1:] if kind == _BIN]), len(data))
        per_mesh = [sum(_primitive_faces(gltf, p) for p in m.get("primitives", [])) for m in gltf.get("meshes", [])]
        shown = sum(per_mesh[m] * k for m, k in _instances(gltf).items())
    except FaceCountError:
        raise
    except (ValueError, KeyError, IndexError, TypeError, AttributeError) as exc:
        raise FaceCountError(f"GLB JSON malformed ({type(exc).__name__}: {str(exc)[:80]})") from None
    return max(sum(per_mesh), shown)


# -----------------------------------------------------------------------------------------------

_COUNTERS = {"stl": stl_faces, "obj": obj_faces, "ply": ply_faces, "glb": glb_faces}


def count_faces(data: bytes, file_type: str, stop_at: int = 2**63) -> int:
    """The triangles trimesh would build from `data` of type `file_type` ("stl", "obj", "ply",
    "glb"); a count past `stop_at` may be returned without reading every face. Raises
    FaceCountError for another type or a file that cannot hold what it declares."""
    counter = _COUNTERS.get(file_type)
    if counter is None:
        raise FaceCountError(f"type {file_type!r} is not one of {', '.join(COUNTED_TYPES)}")
    return counter(data, stop_at)
