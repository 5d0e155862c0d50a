"""Targets of a run: text prompts and pictures, each with its weight.

``read_image_targets(config)`` reads ``--image-prompt`` and ``--base-image`` files (PNG or JPEG)
into (3,H,W) float tensors in [0, 1] (sRGB, as the encoder takes renders); a file that is not a
readable image raises ``TargetError`` with one line.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

__all__ = ["TargetError", "ImageTargets", "read_image", "read_image_targets"]


class TargetError(ValueError):
    """A target picture that cannot be used: one line saying which file and why."""


@dataclass(frozen=True)
class ImageTargets:
    """images : [(3,H,W) float tensors], one per ``--image-prompt``; base : (3,H,W) or None."""

    images: tuple = ()
    base: torch.Tensor | None = None


def read_image(path, flag: str = "--image-prompt") -> torch.Tensor:
    """A PNG or JPEG file as a (3,H,W) float32 tensor in [0, 1]; transparency over white."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise TargetError(f"{flag} {path}: no such file")
    try:
        with Image.open(path) as im:
            if im.format not in ("PNG", "JPEG"):
                raise TargetError(f"{flag} {path}: a {im.format} image; give a PNG or JPEG file")
            rgba = np.asarray(im.convert("RGBA"), dtype=np.float32) / 255.0
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as exc:
        if isinstance(exc, TargetError):
            raise
        raise TargetError(f"{flag} {path}: not a readable PNG or JPEG image") from None
    rgb = rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:])
    return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)))


def read_image_targets(cfg) -> ImageTargets:
    """The pictures ``cfg.image_prompt`` and ``cfg.base_image`` name, read and checked."""
    images = tuple(read_image(p) for p in cfg.image_prompt)
    base = read_image(cfg.base_image, "--base-image") if cfg.base_image else None
    return ImageTargets(images, base)

