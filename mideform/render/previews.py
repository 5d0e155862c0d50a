"""Previews: PNG renders of a mesh from fixed views on a plain background, for looking at.

``render_previews`` is ``mideform render``; ``preview_images`` gives the renders a run writes.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ..io.atomic import atomic_write, atomic_write_bytes
from ..io import load_mesh
from ..geometry import normalize
from .cameras import Camera, fixed_cameras, with_key_light
from .colour import to_uint8
from .renderer import BACKGROUND_SIZE, Renderer

__all__ = ["save_png", "save_exr", "preview_cameras", "preview_images", "preview_layers", "render_previews",
           "PREVIEW_BACKGROUND"]

PREVIEW_BACKGROUND = 0.8  # light grey, uniform: previews are for looking, not for the encoder


def save_png(path, img: np.ndarray) -> None:
    """Save an (H,W,3) uint8 image as PNG, atomically."""
    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, dtype=np.uint8)).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


def save_exr(path, layers: dict) -> None:
    """Save ``Renderer.render_layers`` output as an OpenEXR file (float32 R, G, B, A and Z for
    depth), atomically."""
    import OpenEXR

    rgb = layers["rgb"]
    channels = {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2], "A": layers["alpha"], "Z": layers["depth"]}
    channels = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}

    def write(tmp: str) -> None:
        with OpenEXR.File(header, channels) as f:
            f.write(tmp)

    atomic_write(path, write)


def preview_cameras(V, names=("front", "side", "back", "top")) -> dict:
    """{name: Camera}: the fixed views ``names`` framing V (n,3, unit frame)."""
    V = np.asarray(V, dtype=np.float64)
    extent = float(np.ptp(V, axis=0).max()) / 2.0
    return dict(zip(names, fixed_cameras(names, extent=max(extent, 1e-3))))


def preview_layers(renderer, V, seed: int = 0, cameras=None) -> dict:
    """Linear layers (``Renderer.render_layers``) of V (n,3, unit frame) from the preview views on
    the uniform preview background: {name: layers}."""
    cameras = cameras or preview_cameras(V)
    bg = np.full(BACKGROUND_SIZE + (3,), PREVIEW_BACKGROUND, np.float32)
    return {name: renderer.render_layers(V, cam, bg, seed=seed) for name, cam in cameras.items()}


def preview_images(renderer, V, names=("front", "side", "back", "top"), seed: int = 0, cameras=None) -> dict:
    """Renders of V (n,3, unit frame) on a uniform background: {name: (res,res,3) uint8}.

    cameras : optional {name: Camera}; by default the fixed views ``names`` framing V.
    """
    V = torch.as_tensor(np.asarray(V), dtype=torch.float32)
    if cameras is None:
        cameras = preview_cameras(V.numpy(), names)
    bg = np.full(BACKGROUND_SIZE + (3,), PREVIEW_BACKGROUND, np.float32)
    with torch.no_grad():
        return {name: to_uint8(renderer.render(V, cam, bg, seed=seed)) for name, cam in cameras.items()}


def render_previews(mesh, out, scene=None, views=None, res=256, spp=16, up: str = "+y") -> list[Path]:
    """PNG previews of a mesh (file path or (V, F)) from fixed views; returns the written paths.

    views : None for front, side, back, top; or a number N of views evenly spaced in azimuth.
    up : the mesh's up axis ("+y", "+z", …), shown up in the previews.
    """
    if isinstance(mesh, (tuple, list)):
        V, F = mesh
    else:
        m = load_mesh(mesh)
        V, F = m.V, m.F
    V, _ = normalize(V, up=up)
    if views is not None and views < 1:
        raise ValueError(f"--views {views}: must be >= 1")
    r = Renderer(V, F, scene=scene, res=res, spp=spp)
    cameras = None
    if views is not None:
        base = fixed_cameras(("three_quarter",))[0]
        cameras = {f"azimuth_{int(round(a)):03d}": with_key_light(Camera(base.elevation, float(a), base.distance, base.fov))
                   for a in np.linspace(0, 360, views, endpoint=False)}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    imgs = preview_images(r, V, cameras=cameras)
    paths = []
    for name, img in imgs.items():
        save_png(out / f"{name}.png", img)
        paths.append(out / f"{name}.png")
    save_png(out / "preview.png", np.concatenate(list(imgs.values()), axis=1))
    return paths + [out / "preview.png"]
