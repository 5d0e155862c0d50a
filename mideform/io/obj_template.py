"""A result written in its input's own OBJ: the input's text with new positions and normals.

A user's OBJ carries more than positions and triangles: UVs (``vt``), per-corner normal and UV
indices (``f v/vt/vn``, negative ones included), materials (``mtllib``, ``usemtl``), groups,
objects and smoothing groups. Deformation keeps the connectivity, so all of that still applies:
``write_obj_like`` copies every line of the input except ``v`` (positions replaced, anything after
x y z kept) and ``vn`` (recomputed for the new shape), so a textured mesh comes out textured.
``material_files`` lists the ``.mtl`` files and the images they name, to copy next to the result.
libigl's OBJ writer cannot do this (it writes positions and triangles only), hence this module.
``obj_index`` reads an index token of ``f`` lines (``remeshed_writers`` reads faces with it too).
"""
from __future__ import annotations

from pathlib import Path

import igl
import numpy as np

from .atomic import atomic_write_bytes
from .errors import MeshError

__all__ = ["write_obj_like", "material_files", "obj_index"]


def obj_index(token: str, count: int) -> int | None:
    """A 0-based index from an OBJ index token (1-based, or negative: relative to ``count`` so far)."""
    if not token:
        return None
    i = int(token)
    return count + i if i < 0 else i - 1


def write_obj_like(path, source_obj, V, F) -> None:
    """Write ``source_obj``'s text to ``path`` with positions V and normals recomputed for them.

    source_obj : the input OBJ file; V : (n,3) float array, one row per ``v`` line of it, in file
    order; F : (m,3) int array, its triangles (for the normals). Atomic, like every write.
    """
    V = np.asarray(V, dtype=np.float64)
    lines = Path(source_obj).read_text(errors="replace").splitlines(keepends=True)
    normals = _corner_normals(lines, V, np.asarray(F, dtype=np.int64))
    out, n_v, n_vn = [], 0, 0
    for line in lines:
        parts = line.split()
        if parts and parts[0] == "v":
            if n_v >= len(V):
                raise MeshError(f"{source_obj}: more v lines than the {len(V)} positions given")
            extra = " ".join(parts[4:])  # vertex colours or w, kept
            out.append("v " + " ".join(f"{x:.17g}" for x in V[n_v]) + (" " + extra if extra else "") + "\n")
            n_v += 1
        elif parts and parts[0] == "vn":
            n = normals.get(n_vn)
            out.append(line if n is None else "vn " + " ".join(f"{x:.9g}" for x in n) + "\n")
            n_vn += 1
        else:
            out.append(line if line.endswith("\n") else line + "\n")
    if n_v != len(V):
        raise MeshError(f"{source_obj}: {n_v} v lines but {len(V)} positions given")
    atomic_write_bytes(path, "".join(out).encode())


def _corner_normals(lines, V, F) -> dict[int, np.ndarray]:
    """{vn index: the mean of the new vertex normals of the corners that use it, unit length}."""
    vertex_normals = igl.per_vertex_normals(V, F) if len(F) else np.zeros_like(V)
    sums: dict[int, np.ndarray] = {}
    n_v = n_vn = 0
    for line in lines:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            n_v += 1
        elif parts[0] == "vn":
            n_vn += 1
        elif parts[0] == "f":
            for corner in parts[1:]:
                fields = corner.split("/")
                if len(fields) < 3 or not fields[2]:
                    continue
                v, vn = obj_index(fields[0], n_v), obj_index(fields[2], n_vn)
                if v is not None and vn is not None and 0 <= v < len(V):
                    sums[vn] = sums.get(vn, 0.0) + vertex_normals[v]
    out = {}
    for vn, s in sums.items():
        norm = float(np.linalg.norm(s))
        if norm > 0 and np.isfinite(norm):
            out[vn] = s / norm
    return out


def material_files(source_obj) -> list[Path]:
    """The ``.mtl`` files an OBJ names (``mtllib``) and the images they name (``map_*``, ``bump``,
    ``disp``, ``norm``), relative paths resolved against their file's folder; only those that exist."""
    source_obj = Path(source_obj)
    found: list[Path] = []
    for line in source_obj.read_text(errors="replace").splitlines():
        parts = line.split(maxsplit=1)
        if len(parts) == 2 and parts[0] == "mtllib":
            mtl = source_obj.parent / parts[1].strip()
            if mtl.is_file():
                found.append(mtl)
                for mline in mtl.read_text(errors="replace").splitlines():
                    words = mline.split()
                    if words and (words[0].startswith("map_") or words[0] in ("bump", "disp", "norm", "decal")):
                        image = mtl.parent / words[-1]  # options such as -bm 1 come before the file name
                        if image.is_file():
                            found.append(image)
    return found
