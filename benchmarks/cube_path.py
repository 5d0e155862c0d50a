"""How an encoder scores the way from a sphere to a cube: can "a cube" pull a sphere there step by step?

    python benchmarks/cube_path.py [--encoder bundled] [--weights FILE.safetensors] [--views 24]

Shapes: the unit sphere blended towards its projection onto the cube (t = 0 … 1), superellipsoids
|x|^p + |y|^p + |z|^p = 1, and stretched spheres. Each is rendered from ``--views`` framed random
views (as the demo preset renders) and scored by its mean cosine to each prompt. A deformation
driven by "a cube" can only climb if the "a cube" column rises along the blend. ``--weights``
scores another file of the bundled model's architecture (e.g. a training run's output).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

# the repository root, so that training.families imports when this file is run as a script
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mideform.render.cameras import sample_cameras
from mideform.evaluate.metrics import chamfer_to_cube
from mideform.render.colour import linear_to_srgb
from mideform.render.renderer import Renderer
from mideform.geometry.shapes import icosphere
from training.families import family_surface

PROMPTS = ["a cube", "a sphere", "a tall sphere", "a box", "a tall box", "a cone", "a capsule", "a bumpy sphere"]


def shapes(subdivisions: int = 3) -> dict:
    """{name: V (n,3)} on one icosphere's connectivity."""
    P, _ = icosphere(subdivisions)
    P = P / np.linalg.norm(P, axis=1, keepdims=True)
    on_cube = family_surface("box", P)  # sharp: each point pushed out onto the cube
    out = {f"sphere → cube, t={t:g}": (1 - t) * P + t * on_cube for t in (0, 0.25, 0.5, 0.75, 1.0)}
    out.update({f"superellipsoid p={p}": family_surface("box", P, p) for p in (3, 4, 6, 10)})
    out.update({f"sphere, height ×{h}": P * [1, h, 1] for h in (1.3, 1.8)})
    return out


def score(enc, renderer, V: np.ndarray, text: torch.Tensor, views: int, seed: int = 1) -> np.ndarray:
    """Mean cosine (k,) of V's renders to the k unit text embeddings ``text`` (k,d)."""
    rng = np.random.default_rng(seed)
    Vt = torch.tensor(V, dtype=torch.float32)
    extent = float((Vt.max(0).values - Vt.min(0).values).max()) / 2
    cams = sample_cameras(rng, views, extent=extent, framed=True)
    with torch.no_grad():
        imgs = [renderer.render(Vt, c, renderer.random_background(rng), seed=i) for i, c in enumerate(cams)]
        x = linear_to_srgb(torch.stack(imgs).permute(0, 3, 1, 2))
        emb = F.normalize(enc.encode_image(x), dim=-1)
    return (emb @ text.T).mean(0).numpy()


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--encoder", default="bundled")
    p.add_argument("--weights", help="bundled-architecture weights to score instead of the shipped ones")
    p.add_argument("--views", type=int, default=24)
    p.add_argument("--res", type=int, default=128)
    a = p.parse_args()
    from mideform.guidance.clip.encoders import load_encoder
    from mideform.guidance.clip.encoders.specs import bundled_encoder

    if a.weights and a.encoder != "bundled":
        raise SystemExit(f"--weights are bundled-architecture weights: they go with --encoder bundled, not {a.encoder}")
    enc = bundled_encoder(weights=a.weights) if a.weights else load_encoder(a.encoder)
    text = F.normalize(enc.encode_text(PROMPTS), dim=-1)
    table = shapes()
    F0 = icosphere(3)[1]
    renderer = Renderer(next(iter(table.values())), F0, res=a.res, spp=4)
    print("| shape | " + " | ".join(PROMPTS) + " | Chamfer to a unit cube |")
    print("|---|" + "---|" * (len(PROMPTS) + 1))
    for name, V in table.items():
        s = score(enc, renderer, V, text, a.views)
        print(f"| {name} | " + " | ".join(f"{v:.3f}" for v in s) + f" | {chamfer_to_cube(V, F0):.4f} |")


if __name__ == "__main__":
    main()
