"""What a run writes: meshes in the input's frame and vertex order, colour PLYs, PNG previews, JSON.

All writes go through ``mideform.atomic``, so a killed run never leaves a broken file.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from .atomic import atomic_write_bytes
from .render.cameras import fixed_cameras
from .render.colour import to_uint8
from .geometry.mesh import correspondence_colors, write_obj, write_ply
from .render.renderer import BACKGROUND_SIZE

__all__ = ["write_json", "save_png", "preview_images", "write_mesh_outputs"]

PREVIEW_BACKGROUND = 0.8  # light grey, uniform: previews are for looking, not for the encoder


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


def save_png(path, img: np.ndarray) -> None:
    """Save an (H,W,3) uint8 image as PNG, atomically."""
    import io

    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, dtype=np.uint8)).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


def preview_images(renderer, V, names=("front", "side", "back", "top"), seed: int = 0, cameras=None) -> dict:
    """Renders of V (n,3, unit frame) on a uniform background: {name: (res,res,3) uint8}.

    cameras : optional {name: Camera}; by default the fixed views ``names`` framing V.
    """
    V = torch.as_tensor(np.asarray(V), dtype=torch.float32)
    if cameras is None:
        extent = float((V.max(0).values - V.min(0).values).max()) / 2.0
        cameras = dict(zip(names, fixed_cameras(names, extent=max(extent, 1e-3))))
    bg = np.full(BACKGROUND_SIZE + (3,), PREVIEW_BACKGROUND, np.float32)
    with torch.no_grad():
        return {name: to_uint8(renderer.render(V, cam, bg, seed=seed)) for name, cam in cameras.items()}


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
