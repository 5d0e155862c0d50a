"""Which way do the demo's two CLIP terms pull a sphere for "a tall sphere"? A static probe.

    python benchmarks/direction_probe.py [--weights A.safetensors B.safetensors …] [--views 12]

The unit sphere stretched along y by s (s < 1 flatter, s > 1 taller) is rendered from the demo
preset's cameras (framed to the stretched shape, half of them from below and upside down), and for
each prompt the two CLIP terms of ``guidance.losses`` are scored as a run scores them: the cosine of
the views to the prompt, and the directional cosine of the image change (against the plain sphere
seen from the same cameras) to the text change from "a sphere". A run driven by "a tall sphere"
grows only if both columns rise with s on both sides of 1; a model whose directional column is
higher below 1 than above it pulls the sphere flat. One table per weights file (default: the shipped).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mideform.geometry.shapes import icosphere
from mideform.guidance.losses import clip_loss, delta_clip_loss
from mideform.render.cameras import sample_cameras
from mideform.render.colour import linear_to_srgb
from mideform.render.renderer import Renderer

PROMPTS = ("a tall sphere", "a flat sphere")
BASE = "a sphere"
STRETCH = (0.6, 0.8, 0.9, 1.1, 1.25, 1.6)


def embed(enc, renderer, V: np.ndarray, cams, seed: int) -> torch.Tensor:
    """Raw image embeddings (k,d) of V (n,3) from cameras ``cams``."""
    rng = np.random.default_rng(seed)
    Vt = torch.tensor(V, dtype=torch.float32)
    with torch.no_grad():
        imgs = [renderer.render(Vt, c, renderer.random_background(rng), seed=i) for i, c in enumerate(cams)]
        return enc.encode_image(linear_to_srgb(torch.stack(imgs).permute(0, 3, 1, 2)))


def probe(enc, views: int, res: int, seed: int = 1) -> list[dict]:
    P, F0 = icosphere(3)
    renderer = Renderer(P, F0, res=res, spp=4)
    text = {p: enc.encode_text([p])[0] for p in PROMPTS + (BASE,)}
    rows = []
    for s in STRETCH:
        V = P * [1.0, s, 1.0]
        extent = float(np.abs(V).max())
        cams = sample_cameras(np.random.default_rng(seed), views, extent=extent, framed=True, flip=0.5)
        img, src = embed(enc, renderer, V, cams, seed), embed(enc, renderer, P, cams, seed)
        row = {"stretch": s}
        for p in PROMPTS:
            row[f"cos '{p}'"] = float(-clip_loss(F.normalize(img, dim=-1), F.normalize(text[p], dim=-1)))
            row[f"dir '{p}'"] = float(-delta_clip_loss(img, src, text[p], text[BASE]))
        rows.append(row)
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", nargs="+", default=[None], help="bundled-architecture weights (default: the shipped)")
    p.add_argument("--views", type=int, default=12)
    p.add_argument("--res", type=int, default=128)
    a = p.parse_args()
    import mideform.guidance.encoders.specs as specs
    from mideform.guidance.encoders import load_encoder

    shipped = specs.BUNDLED_WEIGHTS
    for w in a.weights:
        specs.BUNDLED_WEIGHTS = w or shipped  # bundled_encoder() reads the config beside the weights
        rows = probe(load_encoder("bundled"), a.views, a.res)
        print(f"\n{Path(w).resolve() if w else 'shipped weights'}\n")
        print("| " + " | ".join(rows[0]) + " |\n|" + "---|" * len(rows[0]))
        for r in rows:
            print("| " + " | ".join(f"{v:.3f}" if k != "stretch" else f"×{v:g}" for k, v in r.items()) + " |")


if __name__ == "__main__":
    main()
