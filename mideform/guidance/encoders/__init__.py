"""Frozen image/text encoders behind one interface: ``Encoder`` (base), open_clip's CLIP ViTs (clip).

    enc = load_encoder("ViT-B-32")            # or "tiny", "random:ViT-B-32", "ViT-B-32:/path.safetensors"
    text = enc.encode_text(["a cactus"])      # (k, d), precompute once
    image = enc.encode_image(renders)         # (b, d), renders (b, 3, H, W) in [0, 1], differentiable
    tokens = enc.patch_tokens(renders, stride=8)  # (b, h, w, c)
"""
from typing import TYPE_CHECKING

from .base import Encoder, EncoderError

if TYPE_CHECKING:
    from .clip import (
        ALLOW_DOWNLOAD_ENV,
        DEFAULT_SPEC,
        ClipEncoder,
        interpolate_pos_embed,
        load_encoder,
        tiny_config,
        tiny_encoder,
        bundled_encoder,
        auto_encoder,
    )

__all__ = [
    "Encoder",
    "EncoderError",
    "ClipEncoder",
    "load_encoder",
    "tiny_encoder",
    "tiny_config",
    "interpolate_pos_embed",
    "DEFAULT_SPEC",
    "ALLOW_DOWNLOAD_ENV",
    "bundled_encoder",
    "auto_encoder",
]

_FROM_CLIP = frozenset(__all__) - {"Encoder", "EncoderError"}


def __getattr__(name: str):
    # open_clip takes seconds to import: code that only needs the Encoder interface (losses) should
    # not pay for it, so the clip module is imported on first use of one of its names (PEP 562).
    if name in _FROM_CLIP:
        from . import clip

        return getattr(clip, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
