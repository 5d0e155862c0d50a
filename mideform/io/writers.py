"""Writing triangle meshes: ``write_obj``, ``write_ply`` and the ``correspondence_colors`` to paint.

Every write is atomic (``mideform.io.atomic.atomic_write``) and refuses a broken mesh (NaN/Inf
positions, face indices out of range) with a ``MeshError``. OBJ is written by libigl, with its C
output captured for the error message; PLY is written here as binary little-endian because
libigl's writer has no per-vertex colours.
"""
from __future__ import annotations

import igl
import numpy as np

from .atomic import atomic_write
from .errors import MeshError, as_faces, as_vertices
from .obj_off import _captured_output

__all__ = ["write_obj", "write_ply", "write_ply_like", "correspondence_colors"]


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
    V = as_vertices(V_source, "V_source")
    if len(V) == 0:
        return np.zeros((0, 3))
    if not np.isfinite(V).all():
        raise MeshError("V_source has NaN/Inf positions: cannot colour by position")
    lo, hi = V.min(axis=0), V.max(axis=0)
    extent = hi - lo
    safe = np.where(extent > 0, extent, 1.0)
    colors = np.where(extent > 0, (V - lo) / safe, 0.5)
    return np.clip(colors, 0.0, 1.0)


def _checked_for_writing(V, F) -> tuple[np.ndarray, np.ndarray]:
    V = np.ascontiguousarray(as_vertices(V))
    if not np.isfinite(V).all():
        raise MeshError("V has NaN/Inf positions: refusing to write a broken mesh")
    F = np.ascontiguousarray(as_faces(F, len(V)))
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


def write_ply_like(path, V, F, properties: dict) -> None:
    """Write a triangle mesh as binary little-endian PLY with extra per-vertex properties, atomically.

    V : (n,3) float array (written as double x, y, z); F : (m,3) int array; properties :
    {name: (n,) array} written after x, y, z with their own types (``ply.ply_vertex_properties``
    of an input file: colours, UVs, …). Normals named nx, ny, nz are recomputed for V.
    """
    V, F = _checked_for_writing(V, F)
    properties = dict(properties)
    if {"nx", "ny", "nz"} <= set(properties):
        N = igl.per_vertex_normals(V, F) if len(F) else np.zeros_like(V)
        for axis, name in enumerate(("nx", "ny", "nz")):
            properties[name] = N[:, axis].astype(properties[name].dtype)
    names = {"f4": "float", "f8": "double", "u1": "uchar", "i1": "char", "u2": "ushort", "i2": "short",
             "u4": "uint", "i4": "int"}
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    for name, values in properties.items():
        values = np.asarray(values)
        if values.shape != (len(V),):
            raise MeshError(f"vertex property {name!r} has {values.shape}, expected ({len(V)},)")
        fields.append((name, "<" + values.dtype.str[1:]))
    vertices = np.empty(len(V), dtype=fields)
    for axis, name in enumerate("xyz"):
        vertices[name] = V[:, axis]
    for name, values in properties.items():
        vertices[name] = values
    faces = np.empty(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"], faces["i"] = 3, F
    header = ["ply", "format binary_little_endian 1.0", "comment mideform", f"element vertex {len(V)}"]
    header += [f"property {names[t[1:]]} {name}" for name, t in fields]
    header += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header", ""]

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write("\n".join(header).encode("ascii"))
            f.write(vertices.tobytes())
            f.write(faces.tobytes())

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
    if len(V) >= 2**31:
        raise MeshError(f"{len(V)} vertices do not fit PLY's int indices")
    # libigl's writePLY has no per-vertex colours, so the PLY is written here (write_ply_like)
    properties = {}
    if colors is not None:
        colors = _colors_uint8(colors, len(V))
        properties = {name: colors[:, channel] for channel, name in enumerate(("red", "green", "blue"))}
    write_ply_like(path, V, F, properties)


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
