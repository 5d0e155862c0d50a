"""Random backgrounds (blurred noise, checkerboard, solid colour), seeded, as (h,w,3) float32 in [0,1].

They fill the scene's ``background`` environment map, so that the renderer sees the background
behind each silhouette and its edge gradients are right (compositing in torch afterwards would
give edge gradients against black).
"""
from __future__ import annotations

import numpy as np

KINDS = ("noise", "checker", "solid")

__all__ = ["random_background", "KINDS"]


def _upsample(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Bilinear upsampling of (a,b,3) to (h,w,3), wrapping in x (the envmap's azimuth)."""
    a, b = img.shape[:2]
    y = np.linspace(0, a - 1, h)
    x = np.linspace(0, b, w, endpoint=False)
    y0 = np.floor(y).astype(int); y1 = np.minimum(y0 + 1, a - 1); ty = (y - y0)[:, None, None]
    x0 = np.floor(x).astype(int) % b; x1 = (x0 + 1) % b; tx = (x - np.floor(x))[None, :, None]
    top = img[y0][:, x0] * (1 - tx) + img[y0][:, x1] * tx
    bot = img[y1][:, x0] * (1 - tx) + img[y1][:, x1] * tx
    return top * (1 - ty) + bot * ty


def random_background(rng: np.random.Generator, kind: str | None = None, size=(64, 128)) -> np.ndarray:
    """A random background image.

    kind : one of ``KINDS`` or None (chosen uniformly). size : (h, w) of the lat-long image.
    Returns (h, w, 3) float32 in [0, 1].
    """
    if kind is None:
        kind = KINDS[int(rng.integers(len(KINDS)))]
    h, w = size
    if kind == "noise":
        cells = int(rng.integers(3, 9))
        img = _upsample(rng.uniform(0, 1, size=(cells, 2 * cells, 3)), h, w)
    elif kind == "checker":
        n = int(rng.integers(4, 16))
        c0, c1 = rng.uniform(0, 1, size=(2, 3))
        yy, xx = np.mgrid[0:h, 0:w]
        mask = ((yy * n // h + xx * 2 * n // w) % 2).astype(bool)[..., None]
        img = np.where(mask, c0, c1)
    elif kind == "solid":
        img = np.broadcast_to(rng.uniform(0, 1, size=3), (h, w, 3))
    else:
        raise ValueError(f"unknown background kind {kind!r}; choose from {', '.join(KINDS)}")
    return np.ascontiguousarray(img, dtype=np.float32)
