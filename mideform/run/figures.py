"""Pictures of a run: turntable GIF, source/result side by side in correspondence colours, the
snapshots over iterations (the paper's dense-matching strip), loss curves.

Renders use ``scenes/vertex_colors.xml`` (colour from each vertex's source position) so that
corresponding points have the same colour in every picture.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ..io.atomic import atomic_write_bytes
from ..io import correspondence_colors
from ..optimize.losses import loss_names
from ..render.cameras import Camera, framing_distance, with_key_light
from ..render.colour import to_uint8
from ..render.previews import save_png
from ..render.renderer import Renderer
from ..render.scenes import SCENES_DIR

__all__ = ["color_renderer", "turntable_gif", "side_by_side", "snapshot_strip", "loss_curves", "write_figures"]

COLOR_SCENE = SCENES_DIR / "vertex_colors.xml"


def _camera(V, azimuth: float, elevation: float = 20.0, fov: float = 40.0) -> Camera:
    extent = float(np.ptp(np.asarray(V), axis=0).max()) / 2.0
    return with_key_light(Camera(elevation, azimuth, framing_distance(extent, fov, margin=1.2), fov))


def color_renderer(V_source, F, res: int = 256, spp: int = 16) -> Renderer:
    """A renderer of the mesh coloured by source position (V_source (n,3), unit frame)."""
    return Renderer(V_source, F, scene=COLOR_SCENE, res=res, spp=spp, vertex_colors=correspondence_colors(V_source))


def _render(r: Renderer, V, cam) -> np.ndarray:
    with torch.no_grad():
        return to_uint8(r.render(torch.as_tensor(np.asarray(V), dtype=torch.float32), cam, seed=0))


def turntable_gif(r: Renderer, V, path, frames: int = 24, elevation: float = 20.0, fps: int = 12) -> None:
    """An animated GIF of V turning once around y."""
    imgs = [Image.fromarray(_render(r, V, _camera(V, a, elevation))) for a in np.linspace(0, 360, frames, endpoint=False)]
    buf = io.BytesIO()
    imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    atomic_write_bytes(path, buf.getvalue())


def side_by_side(r: Renderer, V_source, V_result, azimuths=(30.0, 210.0), same_frame: bool = False,
                 r_result: Renderer | None = None) -> np.ndarray:
    """(H, W, 3) uint8: source | result from each azimuth, in correspondence colours.

    same_frame : one camera for both, framing the larger (shows what stayed in place, e.g. anchors);
    else each mesh fills its own tile. r_result : the result's renderer when its triangles are not
    the source's (a remeshed run).
    """
    r_result = r_result or r
    both = np.vstack([np.asarray(V_source), np.asarray(V_result)])
    tiles = []
    for a in azimuths:
        cams = [_camera(both, a)] * 2 if same_frame else [_camera(V_source, a), _camera(V_result, a)]
        tiles += [_render(r, V_source, cams[0]), _render(r_result, V_result, cams[1])]
    return np.concatenate(tiles, axis=1)


def snapshot_strip(r: Renderer, snapshots: list, azimuth: float = 30.0) -> np.ndarray:
    """(H, W, 3) uint8: each snapshot's vertices (unit frame) left to right, same colours; a snapshot
    may be a (renderer, V) pair, for one on other triangles."""
    return np.concatenate([_render(*(snap if isinstance(snap, tuple) else (r, snap)), _camera(
        snap[1] if isinstance(snap, tuple) else snap, azimuth)) for snap in snapshots], axis=1)


def loss_curves(log_rows: list[dict], path) -> None:
    """PNG of each loss over iterations (and the weighted total)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key in (*loss_names(), "total"):
        pts = [(row["iter"], row[key]) for row in log_rows if isinstance(row.get(key), (int, float))]
        if pts:
            ax.plot(*zip(*pts), label=key, lw=1.2)
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def write_figures(out, V_source, V_result, F, snapshots: list, log_rows: list[dict], res: int = 256,
                  result: tuple | None = None) -> dict:
    """All pictures of a run into ``out/figures``; returns {name: path}.

    V_source (n,3), F: the source; snapshots : [V (n,3)] on its triangles, or [(V, F', colours (n',3))]
    on others; result : (F', colours) when the result's triangles are not the source's (else F)."""
    out = Path(out) / "figures"
    r = color_renderer(V_source, F, res=res)

    def on_own(V, F_own, colours):
        return Renderer(V, F_own, scene=COLOR_SCENE, res=res, spp=16, vertex_colors=colours)

    r_result = r if result is None else on_own(V_result, *result)
    strip = [snap if not isinstance(snap, tuple) else (on_own(*snap), snap[0]) for snap in snapshots]
    paths = {"turntable": out / "turntable.gif", "side_by_side": out / "side_by_side.png",
             "snapshots": out / "snapshots.png", "losses": out / "losses.png"}
    turntable_gif(r_result, V_result, paths["turntable"])
    save_png(paths["side_by_side"], side_by_side(r, V_source, V_result, r_result=r_result))
    save_png(paths["snapshots"], snapshot_strip(r, [V_source] + strip))
    loss_curves(log_rows, paths["losses"])
    return paths
