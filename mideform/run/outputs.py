"""What a run writes: meshes in the input's frame and vertex order, colour PLYs, JSON.

The result is written in the input's format where mideform can write it back into the input's own
file (an OBJ's text, a glTF's document and buffers: ``result_name``), else as OBJ; best_*.obj and
snapshots are OBJ (for a glTF input, of the welded triangles: ``LoadedMesh.V_file``).

All writes go through ``mideform.io.atomic``, so a killed run never leaves a broken file.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_write_bytes
from ..geometry.backoff import back_off
from ..geometry.strength_domain import PER_VERTEX
from ..geometry.intersections import intersecting_pairs, obj_written
from ..io import correspondence_colors, write_obj, write_ply
from ..io.gltf import GLTF_EXTENSIONS, gltf_written, write_gltf_like
from ..io.obj_template import material_files, write_obj_like
from ..io.ply import ply_vertex_properties
from ..io.writers import write_ply_like

__all__ = ["untangled", "backoff_note", "written_source_pairs", "written_positions", "write_json", "write_mesh_outputs", "write_result_mesh", "result_name", "copy_materials"]


def write_json(path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, default=_jsonable) + "\n").encode())


def _jsonable(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.ndarray,)):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def written_positions(loaded, V_file) -> np.ndarray:
    """(n_file_verts,3) positions as the result file will hold them: float32 in each node's frame
    for a glTF input, else OBJ's 17 digits (every float64 exactly)."""
    return gltf_written(loaded.gltf, V_file) if loaded.gltf is not None else obj_written(V_file)


def written_source_pairs(loaded, transform, V_source, obj: bool = False) -> np.ndarray:
    """(j,2) the source's own crossing face pairs, on its coordinates as a result file holds them
    (obj: as an OBJ of the file's vertices holds them, as best_*.obj for a glTF input)."""
    return intersecting_pairs(_as_written(loaded, transform, V_source, obj), loaded.F_file)


def _as_written(loaded, transform, V, obj: bool = False) -> np.ndarray:
    V_file = loaded.to_file_order(transform.invert(np.asarray(V, dtype=np.float64)))
    return obj_written(V_file) if obj else written_positions(loaded, V_file)


def untangled(loaded, transform, V_source, vertices_at, s_max: float = 1.0, allow: bool = False,
              domain=PER_VERTEX, mirror=None, source_pairs=None, obj: bool = False):
    """The result moved back where, as written, it adds a self-intersection the source does not have.

    loaded : LoadedMesh; transform : NormalizeTransform; V_source : (n,3) unit-frame source;
    vertices_at : strength -> (n,3) unit-frame mesh, for one strength (s_max: the result) or one
    per element of ``domain`` (the parameterisation's ``StrengthDomain``; per vertex for a straight line);
    mirror : (n,) each vertex's mirror image under --symmetry, or None. The check runs on the mesh
    as written (input frame, file order, the file's rounding); only new intersections count, and
    they are moved back locally, with one strength for the whole mesh as the fallback
    (``geometry.backoff``). allow : keep the result and only report. source_pairs : the source's
    own crossing pairs as written, when the caller has them (else found here). obj : the mesh is
    written as an OBJ of the file's vertices (best_*.obj), not as the input's own format.
    Returns (V, record): the (n,3) unit-frame mesh to write and ``Backoff.summary()`` for
    ``summary.json``.
    """
    def as_written(V):
        return _as_written(loaded, transform, V, obj)

    found = back_off(vertices_at, loaded.F, V_source, domain, s_max=s_max, as_written=as_written,
                     F_check=loaded.F_file, mirror=mirror, source_pairs=source_pairs, allow=allow)
    return found.V, found.summary()


def backoff_note(record: dict, what: str) -> str | None:
    """One line for the user about what the intersection check did to ``what``, or None if nothing:
    new intersections moved back or kept, the source's own crossings moved (clean), faces flipped."""
    text = _backoff_text(record, what)
    flipped = record.get("flipped_faces", 0)
    if flipped:
        faces = f"{flipped} face{'s' if flipped != 1 else ''} turned over against the source's"
        text = f"{text}; {faces}" if text else f"{what}: {faces}"
    return text


def _backoff_text(record: dict, what: str) -> str | None:
    new = record.get("new_intersections", {})
    n = new.get("count", 0)
    things = f"{n} new self-intersection{'s' if n != 1 else ''}"
    if record["mode"] == "allowed":
        return None if not n else f"{what} has {things} ({new['pairs']} face pairs) the source does not (kept: --allow-intersections)"
    if record["mode"] == "clean":
        source, result = record.get("source_pairs", 0), record.get("result_pairs", 0)
        if source == 0 or (result == source and record.get("new_pairs_after", 0) == 0):
            return None
        return (f"{what}: no new self-intersection; the source's own crossings moved with the edit: "
                f"{source} crossing face pairs in the source, {result} in the result")
    kept = f"the edit kept to {record['kept']:.2f} of its size"
    if record["mode"] == "local":
        return (f"{what}: {things} moved back locally: {100 * record['full_strength_share']:.0f} % of the faces at "
                f"full strength, {kept}, lowest strength {record['s']:.4g} (--allow-intersections keeps it as made)")
    if record["s"] == 0.0:
        at = "; ".join(f"{w['pairs']} pairs at ({', '.join(f'{x:.3g}' for x in w['at'])})" for w in new.get("where", [])[:3])
        return (f"warning: {what} is written as the source: {things} ({at}) could not be moved back locally or along the line "
                "from the source; --allow-intersections keeps it as made")
    return (f"{what}: {things} could not be moved back locally; written at strength {record['s']:.4g} everywhere, "
            f"{kept} (--allow-intersections keeps it as made)")


def result_name(loaded) -> str:
    """The result's file name: ``result.glb`` / ``result.gltf`` for a glTF input, else ``result.obj``."""
    ext = loaded.path.suffix.lower()
    return f"result{ext}" if loaded.gltf is not None and ext in GLTF_EXTENSIONS else "result.obj"


def write_mesh_outputs(out_dir, loaded, transform, V_unit_source, V_unit_result) -> dict:
    """The result (``result_name``: input frame, input vertex order), source/result PLYs with
    correspondence colours.

    loaded : LoadedMesh; transform : NormalizeTransform; V_unit_* : (n,3) in the unit frame.
    Returns {name: path}.
    """
    out_dir = Path(out_dir)
    V_src = loaded.to_file_order(transform.invert(np.asarray(V_unit_source, dtype=np.float64)))
    V_res = loaded.to_file_order(transform.invert(np.asarray(V_unit_result, dtype=np.float64)))
    colors = correspondence_colors(V_src)
    paths = {"result": out_dir / result_name(loaded), "source_ply": out_dir / "source_colors.ply",
             "result_ply": out_dir / "result_colors.ply"}
    write_result_mesh(paths["result"], loaded, V_res)
    copy_materials(out_dir, loaded)
    write_ply(paths["source_ply"], V_src, loaded.F_file, colors)
    write_ply(paths["result_ply"], V_res, loaded.F_file, colors)
    return paths


def copy_materials(out_dir, loaded) -> None:
    """The material and texture files an OBJ input names, copied into ``out_dir`` at the same
    relative paths (once), so that a result written there is textured too."""
    if not _is_obj(loaded):
        return
    for f in material_files(loaded.path):
        try:
            target = Path(out_dir) / f.resolve().relative_to(loaded.path.resolve().parent)
        except ValueError:  # outside the input's folder: keep its name only
            target = Path(out_dir) / f.name
        if not target.exists():
            atomic_write_bytes(target, f.read_bytes())


def _is_obj(loaded) -> bool:
    return loaded.path.suffix.lower() == ".obj" and loaded.path.is_file()


def write_result_mesh(path, loaded, V_file) -> None:
    """A deformed mesh as the input was: an OBJ input's own text with the new positions and normals
    (UVs, materials, groups and face indices kept); for a glTF input and a ``.glb``/``.gltf`` path,
    the input's own document and buffers with new positions and normals (``io.gltf``); else a plain
    OBJ of the triangles; for a PLY input, also ``<name>.ply`` beside it with the input's per-vertex
    properties (colours, UVs; normals recomputed).

    loaded : LoadedMesh; V_file : (n_file_verts,3) positions in the input's frame and vertex order.
    """
    if loaded.gltf is not None and Path(path).suffix.lower() in GLTF_EXTENSIONS:
        write_gltf_like(path, loaded.gltf, V_file)
        return
    if _is_obj(loaded):
        write_obj_like(path, loaded.path, V_file, loaded.F_file)
        return
    write_obj(path, V_file, loaded.F_file)
    if loaded.path.suffix.lower() == ".ply" and loaded.path.is_file():
        extra = ply_vertex_properties(loaded.path)
        if extra:
            write_ply_like(Path(path).with_suffix(".ply"), V_file, loaded.F_file, extra)
