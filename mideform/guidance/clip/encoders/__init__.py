"""Frozen image/text encoders behind one interface: ``Encoder`` (base), open_clip's CLIP ViTs (clip),
built from a spec (specs), with CLIP weights found in the local caches (weights).

    enc = load_encoder("ViT-B-32")            # or "tiny", "random:ViT-B-32", "ViT-B-32:/path.safetensors"
    text = enc.encode_text(["a cactus"])      # (k, d), precompute once
    image = enc.encode_image(renders)         # (b, d), renders (b, 3, H, W) in [0, 1], differentiable
    tokens = enc.patch_tokens(renders, stride=8)  # (b, h, w, c)
"""
from typing import TYPE_CHECKING

from .base import Encoder, EncoderError

if TYPE_CHECKING:
    from .clip import ClipEncoder, interpolate_pos_embed
    from .specs import (
        DEFAULT_SPEC,
        load_encoder,
        tiny_config,
        tiny_encoder,
        bundled_encoder,
        auto_encoder,
    )
    from .weights import ALLOW_DOWNLOAD_ENV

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

# Which submodule owns each lazily imported name.
_LAZY = {
    "ClipEncoder": "clip",
    "interpolate_pos_embed": "clip",
    "load_encoder": "specs",
    "tiny_encoder": "specs",
    "tiny_config": "specs",
    "DEFAULT_SPEC": "specs",
    "bundled_encoder": "specs",
    "auto_encoder": "specs",
    "ALLOW_DOWNLOAD_ENV": "weights",
}


def __getattr__(name: str):
    # open_clip takes seconds to import: code that only needs the Encoder interface (losses) should
    # not pay for it, so the submodule owning a name is imported on first use of it (PEP 562).
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
