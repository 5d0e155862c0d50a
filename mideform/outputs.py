"""What a run writes: meshes in the input's frame and vertex order, colour PLYs, JSON.

All writes go through ``mideform.atomic``, so a killed run never leaves a broken file.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .atomic import atomic_write_bytes
from .geometry import correspondence_colors, write_obj, write_ply

__all__ = ["write_json", "write_mesh_outputs"]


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


def write_mesh_outputs(out_dir, loaded, transform, V_unit_source, V_unit_result) -> dict:
    """result.obj (input frame, input vertex order), source/result PLYs with correspondence colours.

    loaded : LoadedMesh; transform : NormalizeTransform; V_unit_* : (n,3) in the unit frame.
    Returns {name: path}.
    """
    out_dir = Path(out_dir)
    V_src = loaded.to_file_order(transform.invert(np.asarray(V_unit_source, dtype=np.float64)))
    V_res = loaded.to_file_order(transform.invert(np.asarray(V_unit_result, dtype=np.float64)))
    colors = correspondence_colors(V_src)
    paths = {"result": out_dir / "result.obj", "source_ply": out_dir / "source_colors.ply",
             "result_ply": out_dir / "result_colors.ply"}
    write_obj(paths["result"], V_res, loaded.F_file)
    write_ply(paths["source_ply"], V_src, loaded.F_file, colors)
    write_ply(paths["result_ply"], V_res, loaded.F_file, colors)
    return paths
