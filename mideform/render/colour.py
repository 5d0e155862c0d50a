"""Colour: Mitsuba renders linear radiance; encoders and eyes expect sRGB."""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["linear_to_srgb", "to_uint8"]


def linear_to_srgb(x: torch.Tensor) -> torch.Tensor:
    """Linear radiance -> sRGB in [0,1], elementwise (any shape; the sRGB transfer curve)."""
    x = x.clamp(0.0, 1.0)
    return torch.where(x <= 0.0031308, 12.92 * x, 1.055 * x.clamp_min(0.0031308) ** (1 / 2.4) - 0.055)


def to_uint8(img) -> np.ndarray:
    """(H,W,3) linear float image (tensor or array) -> sRGB uint8."""
    x = linear_to_srgb(torch.as_tensor(img).detach().float())
    return (x * 255 + 0.5).to(torch.uint8).cpu().numpy()
