"""Triangle meshes in and out: load with checks and repair, report defects, normalise, write.

``V`` is an (n,3) float64 array of positions, ``F`` an (m,3) int64 array of vertex indices.
Bad user input raises ``MeshError`` with one line that says what is wrong and what to do;
input files are only ever read, outputs are written atomically.

Readers: OBJ and OFF are read by libigl after a cheap text pre-scan that finds what libigl lets
through (indices out of range, NaN coordinates, faces with fewer than 3 corners, junk files read as
empty meshes); PLY is read here (see ``_read_ply`` for why). Polygons are fan-triangulated and
counted in the report. Unreferenced vertices are dropped; ``LoadedMesh`` keeps the map back to the
file's vertex order.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple

import igl
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from ..atomic import atomic_write

__all__ = [
    "MeshError",
    "LoadedMesh",
    "NormalizeTransform",
    "load_mesh",
    "mesh_report",
    "face_components",
    "normalize",
    "write_obj",
    "write_ply",
    "correspondence_colors",
]

DEGENERATE_AREA = 1e-12
"""A face is degenerate when its area is <= DEGENERATE_AREA * (bounding-box diagonal)²."""


class MeshError(ValueError):
    """Bad mesh input: the message is one line saying what is wrong and what to do."""


# ---------------------------------------------------------------------------------------------
# Loading


@dataclass
class LoadedMesh:
    """A triangle mesh read from a file, with unreferenced vertices dropped.

    Attributes
    ----------
    path : Path
        The file it was read from.
    V : (n,3) float64 numpy array
        Positions of the kept (referenced) vertices.
    F : (m,3) int64 numpy array
        Triangles, indexing ``V``.
    V_file : (n_file_verts,3) float64 numpy array
        Positions as in the file, in the file's vertex order.
    F_file : (m,3) int64 numpy array
        The same triangles, indexing ``V_file`` (polygons of the file fan-triangulated).
    vertex_map : (n,) int64 numpy array
        For each kept vertex its index in the file: ``V == V_file[vertex_map]``.
    n_file_verts : int
        Number of vertices in the file.
    report : dict
        ``mesh_report(V, F)`` plus ``unreferenced_vertices`` (dropped) and
        ``triangulated_polygons`` (file faces with more than 3 corners).
    """

    path: Path
    V: np.ndarray
    F: np.ndarray
    V_file: np.ndarray
    F_file: np.ndarray
    vertex_map: np.ndarray
    n_file_verts: int
    report: dict

    def to_file_order(self, V_new) -> np.ndarray:
        """Positions in the file's vertex order, for writing a result back next to the input.

        Parameters
        ----------
        V_new : (n,3) float array
            New positions of the kept vertices (same order as ``self.V``).

        Returns
        -------
        (n_file_verts,3) float64 numpy array
            Kept vertices at ``V_new``; dropped vertices keep their positions from the file.
        """
        V_new = np.asarray(V_new, dtype=np.float64)
        if V_new.shape != self.V.shape:
            raise MeshError(
                f"V_new has shape {V_new.shape}, expected {self.V.shape} (one row per kept vertex)"
            )
        out = self.V_file.copy()
        out[self.vertex_map] = V_new
        return out


def load_mesh(path) -> LoadedMesh:
    """Read a triangle mesh from an OBJ, PLY or OFF file, check it and drop unreferenced vertices.

    Parameters
    ----------
    path : str or Path
        An ``.obj``, ``.ply`` or ``.off`` file (extension case-insensitive).

    Returns
    -------
    LoadedMesh
        ``V`` (n,3) float64, ``F`` (m,3) int64, the file's own order and a defect report.

    Raises
    ------
    MeshError
        Missing, empty or unreadable file, unsupported extension, not a mesh, NaN/Inf coordinates,
        faces with fewer than 3 corners, face indices out of range, no faces.

    Examples
    --------
    >>> m = load_mesh("spot.obj")
    >>> m.V.shape, m.F.shape, m.report["components"]
    ((2930, 3), (5856, 3), 1)
    """
    label = str(path)
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in _READERS:
        raise MeshError(
            f"{label}: unsupported extension {ext or '(none)'!r}: "
            "convert the mesh to .obj, .ply or .off"
        )
    data = _read_bytes(path, label)
    V_file, F_file, n_polygons = _READERS[ext](path, data, label)
    _check_mesh(V_file, F_file, label, ext[1:].upper())
    V, F, _, vertex_map = igl.remove_unreferenced(V_file, F_file)
    report = mesh_report(V, F)
    report["unreferenced_vertices"] = int(len(V_file) - len(V))
    report["triangulated_polygons"] = int(n_polygons)
    return LoadedMesh(
        path=path,
        V=V,
        F=F,
        V_file=V_file,
        F_file=F_file,
        vertex_map=vertex_map,
        n_file_verts=int(len(V_file)),
        report=report,
    )


def _read_bytes(path: Path, label: str) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MeshError(f"{label}: no such file: check the path") from None
    except IsADirectoryError:
        raise MeshError(
            f"{label}: is a folder: give the path of an .obj, .ply or .off file"
        ) from None
    except PermissionError:
        raise MeshError(f"{label}: permission denied: make the file readable") from None
    except OSError as e:
        raise MeshError(f"{label}: cannot read it ({e.strerror}): check the path") from None
    if not data.strip():
        raise MeshError(f"{label}: the file is empty: re-export the mesh")
    return data


def _check_mesh(V: np.ndarray, F: np.ndarray, label: str, fmt: str) -> None:
    """Checks every reader's output gets, whatever the reader already checked."""
    n = len(V)
    if n == 0:
        raise MeshError(f"{label}: no vertices found: is it really a mesh in {fmt} format?")
    bad = int((~np.isfinite(V)).any(axis=1).sum())
    if bad:
        what = _n(bad, "vertex has", "vertices have")
        raise MeshError(f"{label}: {what} NaN or Inf coordinates: fix or remove them")
    if F.size == 0:
        raise MeshError(
            f"{label}: {_n(n, 'vertex', 'vertices')} but no faces: "
            "mideform needs a triangle mesh, not a point cloud"
        )
    bad = int(((F < 0) | (F >= n)).any(axis=1).sum())
    if bad:
        raise MeshError(
            f"{label}: {_n(bad, 'face has', 'faces have')} an index out of range [0, {n}): "
            "fix the file's face indices"
        )


def _text(data: bytes, label: str, fmt: str) -> str:
    if b"\0" in data:
        raise MeshError(
            f"{label}: contains binary data, not a text {fmt} file: is it another format renamed?"
        )
    return data.decode("utf-8", errors="replace")


class _Scan(NamedTuple):
    n_verts: int
    n_triangles: int  # after fan-triangulating polygons
    n_polygons: int  # faces with more than 3 corners


def _n(count: int, singular: str, plural: str) -> str:
    """'1 face has' / '3 faces have', for messages."""
    return f"{count} {singular if count == 1 else plural}"


def _short(token: str) -> str:
    return repr(token[:20])


class _Tally:
    """How many rows of a text file have one problem, and the first line that has it."""

    def __init__(self):
        self.count = 0
        self.first_line = 0

    def add(self, lineno: int) -> None:
        self.count += 1
        self.first_line = self.first_line or lineno


def _raise_tallies(label: str, nonfinite: _Tally, short: _Tally, out_of_range: _Tally, valid: str):
    """One MeshError for the first kind of problem a text pre-scan found, if any."""
    if nonfinite.count:
        what = _n(nonfinite.count, "vertex has", "vertices have")
        raise MeshError(
            f"{label}: {what} NaN or Inf coordinates (first on line {nonfinite.first_line}): "
            "fix or remove them"
        )
    if short.count:
        what = _n(short.count, "face has", "faces have")
        raise MeshError(
            f"{label}: {what} fewer than 3 vertices (first on line {short.first_line}): "
            "remove or fix them"
        )
    if out_of_range.count:
        what = _n(out_of_range.count, "face has", "faces have")
        raise MeshError(
            f"{label}: {what} an index out of range ({valid}; first on line "
            f"{out_of_range.first_line}): fix the file's face indices"
        )


def _parse(convert, tokens, label: str, lineno: int, what: str) -> list:
    """``[convert(t) for t in tokens]``, or a MeshError naming the first token that fails."""
    try:
        return [convert(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _converts(convert, t))
        kind = "an integer" if convert is int else "a number"
        raise MeshError(
            f"{label}: line {lineno}: {what} {_short(bad)} is not {kind}: fix the line"
        ) from None


def _converts(convert, token: str) -> bool:
    try:
        convert(token)
    except ValueError:
        return False
    return True


def _scan_obj(text: str, label: str) -> _Scan:
    """Check an OBJ's ``v`` and ``f`` lines for what libigl lets through (see top)."""
    n_verts = n_triangles = n_polygons = 0
    nonfinite, short, out_of_range = _Tally(), _Tally(), _Tally()
    positive_max = []  # (line, largest positive index): checked once all vertices are known
    for lineno, line in enumerate(text.splitlines(), 1):
        tokens = line.split()
        if not tokens:
            continue
        if tokens[0] == "v":
            if len(tokens) < 4:
                raise MeshError(
                    f"{label}: line {lineno}: a vertex needs 3 coordinates: fix the line"
                )
            xyz = _parse(float, tokens[1:4], label, lineno, "vertex coordinate")
            if not np.isfinite(xyz).all():
                nonfinite.add(lineno)
            n_verts += 1
        elif tokens[0] == "f":
            if len(tokens) < 4:
                short.add(lineno)
                continue
            corners = [c.split("/", 1)[0] for c in tokens[1:]]
            idx = _parse(int, corners, label, lineno, "face index")
            # negative indices count back from the last vertex read so far; 0 is never valid
            if min(idx) < -n_verts or 0 in idx:
                out_of_range.add(lineno)
            elif max(idx) > 0:
                positive_max.append((lineno, max(idx)))
            n_triangles += len(idx) - 2
            n_polygons += len(idx) > 3
    for lineno, largest in positive_max:
        if largest > n_verts:
            out_of_range.count += 1
            out_of_range.first_line = min(out_of_range.first_line or lineno, lineno)
    valid = f"OBJ indices run 1..{n_verts} or -1..-{n_verts}"
    _raise_tallies(label, nonfinite, short, out_of_range, valid)
    return _Scan(n_verts, n_triangles, n_polygons)


def _scan_off(text: str, label: str) -> _Scan:
    """Check an OFF's header, vertex and face rows for what libigl lets through (see top)."""
    lines = text.splitlines()
    head = lines[0].split() if lines else []
    if not head or not head[0].endswith("OFF"):
        raise MeshError(
            f"{label}: not an OFF file (its first line must be 'OFF', 'COFF' or 'NOFF'): "
            "is it another format renamed to .off?"
        )
    rows = [(i, line.split()) for i, line in enumerate(lines[1:], 2)]
    rows = [(i, t) for i, t in rows if t and not t[0].startswith("#")]
    if len(head) > 1:  # counts on the header line: "OFF 8 12 0"
        rows.insert(0, (1, head[1:]))
    try:
        n_verts, n_faces = int(rows[0][1][0]), int(rows[0][1][1])
        if n_verts < 0 or n_faces < 0:
            raise ValueError
    except (IndexError, ValueError):
        raise MeshError(
            f"{label}: no 'n_vertices n_faces n_edges' line after 'OFF': fix the header"
        ) from None
    if len(rows) < 1 + n_verts + n_faces:
        promised = f"{_n(n_verts, 'vertex', 'vertices')} and {_n(n_faces, 'face', 'faces')}"
        raise MeshError(
            f"{label}: the file ends early (its header promises {promised}): "
            "the file is truncated; re-export it"
        )
    nonfinite, short, out_of_range = _Tally(), _Tally(), _Tally()
    for lineno, tokens in rows[1 : 1 + n_verts]:
        if len(tokens) < 3:
            raise MeshError(f"{label}: line {lineno}: a vertex needs 3 coordinates: fix the line")
        if not np.isfinite(_parse(float, tokens[:3], label, lineno, "vertex coordinate")).all():
            nonfinite.add(lineno)
    n_triangles = n_polygons = 0
    for lineno, tokens in rows[1 + n_verts : 1 + n_verts + n_faces]:
        (k,) = _parse(int, tokens[:1], label, lineno, "face size")
        if k < 3:
            short.add(lineno)
            continue
        if len(tokens) < 1 + k:
            raise MeshError(
                f"{label}: line {lineno}: the face says it has {k} vertices but lists "
                f"{len(tokens) - 1}: fix the line"
            )
        idx = _parse(int, tokens[1 : 1 + k], label, lineno, "face index")  # colours may follow
        if min(idx) < 0 or max(idx) >= n_verts:
            out_of_range.add(lineno)
        n_triangles += k - 2
        n_polygons += k > 3
    _raise_tallies(label, nonfinite, short, out_of_range, f"[0, {n_verts})")
    return _Scan(n_verts, n_triangles, n_polygons)


class _Captured:
    text = ""


def _flush_c_streams() -> None:
    try:
        ctypes.CDLL(None).fflush(None)  # C stdio buffers, e.g. libigl's printf, before fds move
    except (OSError, AttributeError, TypeError):  # no C library to call (Windows)
        pass


@contextlib.contextmanager
def _captured_output():
    """Capture what C++ code writes to file descriptors 1 and 2 while the block runs.

    libigl's readers print warnings and errors straight to the C streams (``readOBJ() ignored
    non-comment line 4: o spot`` for a valid file, ``Error: bad line`` for a comment in an OFF);
    capturing them keeps valid loads quiet and lets a failure become one MeshError line that
    quotes libigl's reason.
    """
    captured = _Captured()
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no fds 1 and 2 (some embedded interpreters): nothing to capture
        yield captured
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            yield captured
        finally:
            _flush_c_streams()
            for fd, copy in ((1, saved[0]), (2, saved[1])):
                os.dup2(copy, fd)
                os.close(copy)
            tmp.seek(0)
            captured.text = tmp.read().decode("utf-8", errors="replace")


def _igl_read(path: Path, label: str, scan: _Scan) -> tuple[np.ndarray, np.ndarray]:
    with _captured_output() as captured:
        try:
            V, F = igl.read_triangle_mesh(str(path))
        except RuntimeError:
            V = F = None
    if V is None:
        said = [line.strip() for line in captured.text.splitlines() if line.strip()]
        reason = said[0][:120] if said else "no reason given"
        raise MeshError(f"{label}: libigl cannot read it ({reason}): fix the file or re-export it")
    V = V.reshape(-1, 3) if V.size == 0 else V
    F = F.reshape(-1, 3) if F.size == 0 else F
    if len(V) != scan.n_verts or len(F) != scan.n_triangles:
        raise MeshError(
            f"{label}: libigl read {len(V)} vertices and {len(F)} triangles but the file lists "
            f"{scan.n_verts} and {scan.n_triangles}: re-export the file (and report this)"
        )
    return V, F


def _read_obj(path: Path, data: bytes, label: str):
    scan = _scan_obj(_text(data, label, "OBJ"), label)
    V, F = _igl_read(path, label, scan)
    return V, F, scan.n_polygons


def _read_off(path: Path, data: bytes, label: str):
    scan = _scan_off(_text(data, label, "OFF"), label)
    V, F = _igl_read(path, label, scan)
    return V, F, scan.n_polygons


# PLY type names -> numpy type codes (without byte order)
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")


class _PlyProperty(NamedTuple):
    name: str
    type: str  # numpy code of the value (of the items, for a list)
    count_type: str | None  # numpy code of a list's length; None for a scalar


class _PlyElement(NamedTuple):
    name: str
    count: int
    properties: list


def _read_ply(path: Path, data: bytes, label: str):
    """Read a PLY (ASCII or binary) here instead of with libigl.

    libigl 2.6.3's PLY reader (tinyply) aborts the whole Python process ("double free") on a file
    with mixed polygon sizes or a truncated ASCII body, and returns uninitialised memory for an
    ASCII NaN or non-numeric value, so it cannot be handed a user's file.
    """
    fmt, elements, body = _ply_header(data, label)
    body_reader = _PlyBody(fmt, body, label, elements)
    columns = {e.name: body_reader.element(e) for e in elements}
    vertex = columns.get("vertex")
    if vertex is None or any(c not in vertex for c in "xyz"):
        raise MeshError(f"{label}: the PLY has no vertex element with x, y, z: re-export the mesh")
    V = np.column_stack([np.asarray(vertex[c], dtype=np.float64) for c in "xyz"]).reshape(-1, 3)
    face = next((e for e in elements if e.name == "face"), None)
    if face is None:
        return V, np.zeros((0, 3), dtype=np.int64), 0
    lists = [p for p in face.properties if p.name in ("vertex_indices", "vertex_index")]
    if not lists or lists[0].count_type is None:
        raise MeshError(
            f"{label}: the PLY face element has no 'vertex_indices' list: re-export the mesh"
        )
    return (V, *_fan_triangulate(columns["face"][lists[0].name], label))


def _ply_header(data: bytes, label: str):
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise MeshError(
            f"{label}: not a PLY file (it does not start with 'ply'): "
            "is it another format renamed to .ply?"
        )
    end = data.find(b"end_header")
    if end < 0:
        raise MeshError(
            f"{label}: the PLY header has no 'end_header' line: the file is truncated or damaged"
        )
    newline = data.find(b"\n", end)
    body = data[newline + 1 :] if newline >= 0 else b""
    fmt, elements = None, []
    for lineno, line in enumerate(data[:end].decode("ascii", "replace").splitlines()[1:], 2):
        t = line.split()
        if not t or t[0] in ("comment", "obj_info"):
            continue
        if t[0] == "format" and len(t) == 3 and t[1] in _PLY_FORMATS:
            fmt = t[1]
        elif t[0] == "element" and len(t) == 3 and t[2].isdigit():
            elements.append(_PlyElement(t[1], int(t[2]), []))
        elif t[0] == "property" and elements and len(t) == 3 and t[1] in _PLY_TYPES:
            elements[-1].properties.append(_PlyProperty(t[2], _PLY_TYPES[t[1]], None))
        elif (
            t[0] == "property" and elements and len(t) == 5 and t[1] == "list"
            and t[2] in _PLY_TYPES and t[3] in _PLY_TYPES
        ):  # fmt: skip
            elements[-1].properties.append(_PlyProperty(t[4], _PLY_TYPES[t[3]], _PLY_TYPES[t[2]]))
        else:
            raise MeshError(
                f"{label}: PLY header line {lineno} ({line.strip()[:40]!r}) is not understood: "
                "fix the header or re-export the file"
            )
    if fmt is None:
        raise MeshError(f"{label}: the PLY header has no valid 'format' line: re-export the file")
    return fmt, elements, body


class _PlyBody:
    """Reads a PLY body element by element; a list column comes back as a (count,k) array when
    every row has the same length (one vectorised read) and as a list of 1-D rows otherwise."""

    def __init__(self, fmt: str, body: bytes, label: str, elements: list):
        self.label = label
        self.binary = fmt != "ascii"
        self.order = ">" if fmt == "binary_big_endian" else "<"
        self.promised = ", ".join(f"{e.count} '{e.name}'" for e in elements)
        self.offset = 0  # bytes into body (binary) or values into self.values (ASCII)
        if self.binary:
            self.body = body
            return
        tokens = body.split()
        try:
            self.values = np.array(tokens, dtype=np.float64)
        except ValueError:
            words = (t.decode("ascii", "replace") for t in tokens)
            bad = next(t for t in words if not _converts(float, t))
            raise MeshError(
                f"{label}: the PLY body has a non-numeric value {_short(bad)}: "
                "fix or re-export the file"
            ) from None

    def _truncated(self) -> MeshError:
        return MeshError(
            f"{self.label}: the file ends early (its header promises {self.promised}): "
            "the file is truncated; re-export it"
        )

    def _take(self, code: str, k: int) -> np.ndarray:
        """The next k values of numpy type ``code``, as a float64 array for ASCII."""
        if self.binary:
            dtype = np.dtype(self.order + code)
            end = self.offset + k * dtype.itemsize
            if end > len(self.body):
                raise self._truncated()
            out = np.frombuffer(self.body, dtype, k, self.offset)
        else:
            end = self.offset + k
            if end > len(self.values):
                raise self._truncated()
            out = self.values[self.offset : end]
        self.offset = end
        return out

    def _length(self, code: str) -> int:
        k = float(self._take(code, 1)[0])
        if not (0 <= k < 2**31 and k == int(k)):
            raise MeshError(
                f"{self.label}: the PLY body has a list of length {k}: fix or re-export the file"
            )
        return int(k)

    def element(self, element: _PlyElement) -> dict:
        """Columns {property name: values} of the next element."""
        start = self.offset
        fixed = self._fixed_layout(element)
        if fixed is not None:
            return fixed
        self.offset = start
        columns = {p.name: [] for p in element.properties}
        for _ in range(element.count):
            for p in element.properties:
                if p.count_type is None:
                    columns[p.name].append(self._take(p.type, 1)[0])
                else:
                    columns[p.name].append(self._take(p.type, self._length(p.count_type)))
        return {
            p.name: columns[p.name] if p.count_type else np.array(columns[p.name])
            for p in element.properties
        }

    def _fixed_layout(self, element: _PlyElement) -> dict | None:
        """Read the whole element at once assuming every row is laid out like the first one;
        None (offset unchanged) when that assumption fails."""
        start, props, count = self.offset, element.properties, element.count
        # the first row's list lengths give the layout
        lengths = {}
        if count:
            for p in props:
                if p.count_type is None:
                    self._take(p.type, 1)
                else:
                    lengths[p.name] = self._length(p.count_type)
                    self._take(p.type, lengths[p.name])
        self.offset = start
        if self.binary:
            fields = []
            for p in props:
                if p.count_type is None:
                    fields.append((p.name, self.order + p.type))
                else:
                    k = lengths.get(p.name, 0)
                    fields.append((p.name + "#n", self.order + p.count_type))
                    fields.append((p.name, self.order + p.type, (k,)))
            row = np.dtype(fields)
            end = start + count * row.itemsize
            if end > len(self.body):
                return None
            table = np.frombuffer(self.body, row, count, start)
            if any((table[n + "#n"] != k).any() for n, k in lengths.items()):
                return None
            self.offset = end
            return {p.name: table[p.name] for p in props}
        widths = [1 if p.count_type is None else 1 + lengths.get(p.name, 0) for p in props]
        end = start + count * sum(widths)
        if end > len(self.values):
            return None
        table = self.values[start:end].reshape(count, sum(widths))
        columns, w = {}, 0
        for p, width in zip(props, widths):
            if p.count_type is None:
                columns[p.name] = table[:, w]
            elif (table[:, w] != width - 1).any():
                return None
            else:
                columns[p.name] = table[:, w + 1 : w + width]
            w += width
        self.offset = end
        return columns


def _fan_triangulate(polygons, label: str) -> tuple[np.ndarray, int]:
    """Triangles (m,3) int64 from polygons, fanned from each one's first corner as libigl does.

    ``polygons`` is a (count,k) array (all the same size) or a list of 1-D index rows; also
    returns how many polygons had more than 3 corners.
    """
    same_size = isinstance(polygons, np.ndarray)
    if same_size:
        sizes = np.full(len(polygons), polygons.shape[1])
    else:
        sizes = np.array([len(r) for r in polygons])
    short = int((sizes < 3).sum())
    if short:
        what = _n(short, "face has", "faces have")
        raise MeshError(f"{label}: {what} fewer than 3 vertices: remove or fix them")
    if len(sizes) == 0:
        return np.zeros((0, 3), dtype=np.int64), 0
    flat = polygons.ravel() if same_size else np.concatenate(polygons)
    if flat.dtype.kind == "f" and not (np.isfinite(flat).all() and (flat == np.round(flat)).all()):
        raise MeshError(f"{label}: a face index is not an integer: fix the file's face indices")
    if same_size:
        P = polygons.astype(np.int64)
        fan = [P[:, [0, j, j + 1]] for j in range(1, P.shape[1] - 1)]
        F = np.stack(fan, axis=1).reshape(-1, 3)
    else:
        F = np.array(
            [(r[0], r[j], r[j + 1]) for r in polygons for j in range(1, len(r) - 1)], dtype=np.int64
        )
    return F, int((sizes > 3).sum())


_READERS: dict[str, Callable] = {".obj": _read_obj, ".off": _read_off, ".ply": _read_ply}


# ---------------------------------------------------------------------------------------------
# Reports and components


def _as_V(V, name: str = "V") -> np.ndarray:
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(f"{name} has shape {V.shape}, expected (n,3) vertex positions")
    return V


def _as_F(F, n_verts: int) -> np.ndarray:
    F = np.asarray(F)
    if F.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if F.ndim != 2 or F.shape[1] != 3 or F.dtype.kind not in "iu":
        raise MeshError(
            f"F has shape {F.shape} and dtype {F.dtype}, expected (m,3) integer triangles"
        )
    F = F.astype(np.int64)
    bad = int(((F < 0) | (F >= n_verts)).any(axis=1).sum())
    if bad:
        what = _n(bad, "face has", "faces have")
        raise MeshError(f"{what} an index out of range [0, {n_verts}): fix the face indices")
    return F


def face_components(F, n_verts: int) -> tuple[int, np.ndarray]:
    """Connected components of a mesh's vertices; vertices sharing a face are connected.

    Vertices that no face references are components of their own, so the labels cover all
    ``n_verts`` vertices (the Poisson solver pins one vertex per component).

    Parameters
    ----------
    F : (m,3) int array
        Triangles.
    n_verts : int
        Number of vertices (at least ``F.max() + 1``).

    Returns
    -------
    n_components : int
    labels : (n_verts,) int64 numpy array
        Component of each vertex, in 0..n_components-1.
    """
    F = _as_F(F, n_verts)
    # scipy rather than igl.vertex_components, which only labels vertices up to F.max()
    i, j = F.ravel(), F[:, [1, 2, 0]].ravel()
    A = scipy.sparse.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_verts, n_verts))
    n_components, labels = scipy.sparse.csgraph.connected_components(A, directed=False)
    return int(n_components), labels.astype(np.int64)


def _edge_face_counts(F: np.ndarray) -> np.ndarray:
    """Number of faces on each distinct undirected edge (self-loops of degenerate faces skipped)."""
    E = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    E = E[E[:, 0] != E[:, 1]]
    if len(E) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(E, axis=0, return_counts=True)[1]


def mesh_report(V, F) -> dict:
    """Counts of a mesh's defects, detected and reported, not repaired.

    Parameters
    ----------
    V : (n,3) float array
    F : (m,3) int array

    Returns
    -------
    dict of JSON-serialisable plain ints, floats and lists:
        ``vertices``, ``faces``;
        ``components``: connected components as ``face_components`` counts them (a vertex no
        face references is a component of its own);
        ``duplicate_vertices``: vertices at exactly the position of an earlier vertex;
        ``degenerate_faces``: faces with a repeated index or area <= 1e-12 * bbox diagonal²;
        ``non_manifold_edges``: edges shared by more than 2 faces;
        ``boundary_edges``: edges of exactly one face;
        ``bbox_min``, ``bbox_max``: [x, y, z] lists (empty when there are no vertices).
    """
    V = _as_V(V)
    F = _as_F(F, len(V))
    n_components = face_components(F, len(V))[0]
    lo, hi = (V.min(axis=0), V.max(axis=0)) if len(V) else (np.zeros(0), np.zeros(0))
    duplicates = len(V) - len(np.unique(V, axis=0)) if len(V) else 0
    degenerate = 0
    if len(F):
        # in bounding-box units, so huge coordinates cannot overflow the squares
        extent = float((hi - lo).max())
        V_box = (V - lo) / extent if extent > 0 else V - lo
        area = 0.5 * igl.doublearea(V_box, F)
        diagonal2 = float(np.sum(((hi - lo) / extent) ** 2)) if extent > 0 else 0.0
        repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
        degenerate = int((repeated | (area <= DEGENERATE_AREA * diagonal2)).sum())
    # own edge count rather than igl.is_edge_manifold, which also rejects inconsistently
    # oriented pairs and answers per edge, not how many edges
    per_edge = _edge_face_counts(F)
    return {
        "vertices": int(len(V)),
        "faces": int(len(F)),
        "components": n_components,
        "duplicate_vertices": int(duplicates),
        "degenerate_faces": degenerate,
        "non_manifold_edges": int((per_edge > 2).sum()),
        "boundary_edges": int((per_edge == 1).sum()),
        "bbox_min": [float(x) for x in lo],
        "bbox_max": [float(x) for x in hi],
    }


# ---------------------------------------------------------------------------------------------
# Normalisation and colours


@dataclass(frozen=True, eq=False)
class NormalizeTransform:
    """The similarity ``V_unit = (V - center) * scale`` that ``normalize`` applied.

    Attributes
    ----------
    center : (3,) float64 numpy array (read-only)
        Centre of the original bounding box.
    scale : float
        2 / longest side of the original bounding box.
    """

    center: np.ndarray
    scale: float

    def __post_init__(self):
        center = np.array(self.center, dtype=np.float64).reshape(3)
        center.setflags(write=False)
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "scale", float(self.scale))

    def apply(self, V) -> np.ndarray:
        """(n,3) positions in the original frame -> (n,3) positions in the unit frame."""
        return (_as_V(V) - self.center) * self.scale

    def invert(self, V) -> np.ndarray:
        """(n,3) positions in the unit frame -> (n,3) positions in the original frame."""
        return _as_V(V) / self.scale + self.center


def normalize(V) -> tuple[np.ndarray, NormalizeTransform]:
    """Move the bounding-box centre to the origin and scale the longest side to 2 (as TextDeformer).

    Parameters
    ----------
    V : (n,3) float array

    Returns
    -------
    V_unit : (n,3) float64 numpy array
        Inside [-1, 1]³, touching ±1 along the longest axis.
    transform : NormalizeTransform
        ``transform.invert(V_unit)`` gives ``V`` back.

    Raises
    ------
    MeshError
        No vertices, NaN/Inf positions, or all vertices at one point (zero-size bounding box).
    """
    V = _as_V(V)
    if len(V) == 0 or not np.isfinite(V).all():
        raise MeshError(
            "cannot normalise: V is empty or has NaN/Inf positions; load the mesh with load_mesh"
        )
    lo, hi = V.min(axis=0), V.max(axis=0)
    longest = float((hi - lo).max())
    if longest <= 0:
        raise MeshError("cannot normalise: all vertices are at the same position (zero-size mesh)")
    transform = NormalizeTransform(center=(lo + hi) / 2, scale=2.0 / longest)
    return transform.apply(V), transform


def correspondence_colors(V_source) -> np.ndarray:
    """Per-vertex colours from source positions: bounding-box coordinates (x, y, z) -> (r, g, b).

    Painting a deformed mesh with its source's colours shows where each point came from, as in
    the TextDeformer figures.

    Parameters
    ----------
    V_source : (n,3) float array
        Positions before deformation.

    Returns
    -------
    (n,3) float64 numpy array in [0, 1]
        0 at the bounding box's minimum, 1 at its maximum, 0.5 along an axis of zero extent.
    """
    V = _as_V(V_source, "V_source")
    if len(V) == 0:
        return np.zeros((0, 3))
    if not np.isfinite(V).all():
        raise MeshError("V_source has NaN/Inf positions: cannot colour by position")
    lo, hi = V.min(axis=0), V.max(axis=0)
    extent = hi - lo
    safe = np.where(extent > 0, extent, 1.0)
    colors = np.where(extent > 0, (V - lo) / safe, 0.5)
    return np.clip(colors, 0.0, 1.0)


# ---------------------------------------------------------------------------------------------
# Writing


def _checked_for_writing(V, F) -> tuple[np.ndarray, np.ndarray]:
    V = np.ascontiguousarray(_as_V(V))
    if not np.isfinite(V).all():
        raise MeshError("V has NaN/Inf positions: refusing to write a broken mesh")
    F = np.ascontiguousarray(_as_F(F, len(V)))
    return V, F


def write_obj(path, V, F) -> None:
    """Write a triangle mesh as OBJ, atomically; positions to 17 digits (exact round trip).

    Parameters
    ----------
    path : str or Path
    V : (n,3) float array
    F : (m,3) int array, indices into V (written 1-based)
    """
    V, F = _checked_for_writing(V, F)

    def write(tmp: str) -> None:
        with _captured_output() as captured:
            try:
                igl.writeOBJ(tmp, V, F)
                return
            except RuntimeError:
                pass
        reason = " ".join(captured.text.split())[:120] or "no reason given"
        raise MeshError(f"{path}: libigl could not write it ({reason}): check the disk")

    atomic_write(path, write)


def write_ply(path, V, F, colors=None) -> None:
    """Write a triangle mesh as binary little-endian PLY with optional vertex colours, atomically.

    Positions are doubles (exact round trip), faces ``list uchar int vertex_indices``, colours
    ``uchar red, green, blue``.

    Parameters
    ----------
    path : str or Path
    V : (n,3) float array
    F : (m,3) int array
    colors : (n,3) float array in [0, 1], or (n,3) uint8 array, optional
    """
    V, F = _checked_for_writing(V, F)
    n = len(V)
    if n >= 2**31:
        raise MeshError(f"{n} vertices do not fit PLY's int indices")
    # libigl's writePLY has no per-vertex colours, so the PLY is written here
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if colors is not None:
        colors = _colors_uint8(colors, n)
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(n, dtype=fields)
    for axis, name in enumerate("xyz"):
        vertices[name] = V[:, axis]
    if colors is not None:
        for channel, name in enumerate(("red", "green", "blue")):
            vertices[name] = colors[:, channel]
    faces = np.empty(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = F
    header = ["ply", "format binary_little_endian 1.0", "comment mideform", f"element vertex {n}"]
    header += [f"property {'double' if t == '<f8' else 'uchar'} {name}" for name, t in fields]
    header += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header", ""]

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write("\n".join(header).encode("ascii"))
            f.write(vertices.tobytes())
            f.write(faces.tobytes())

    atomic_write(path, write)


def _colors_uint8(colors, n: int) -> np.ndarray:
    colors = np.asarray(colors)
    if colors.shape != (n, 3):
        raise MeshError(
            f"colors has shape {colors.shape}, expected ({n}, 3): one RGB row per vertex"
        )
    if colors.dtype == np.uint8:
        return colors
    if colors.dtype.kind not in "fiu":
        raise MeshError(f"colors has dtype {colors.dtype}: give floats in [0, 1] or uint8")
    colors = colors.astype(np.float64)
    if not np.isfinite(colors).all() or colors.min() < 0 or colors.max() > 1:
        raise MeshError("colors must be floats in [0, 1] (or uint8 0..255): rescale them")
    return np.round(colors * 255).astype(np.uint8)
