"""Where model weights come from: the local Hugging Face cache, and downloads only when allowed.

Shared by the CLIP encoders' weights (``clip.encoders.weights``) and the diffusion models
(``diffusion.models``): the switch that allows downloads, the cache folder a message names, and a
failure's first line for a one-line error.
"""
from __future__ import annotations

import os

__all__ = ["ALLOW_DOWNLOAD_ENV", "downloads_allowed", "hub_cache_dir", "first_line"]

ALLOW_DOWNLOAD_ENV = "MIDEFORM_ALLOW_DOWNLOAD"


def downloads_allowed() -> bool:
    """Whether ``MIDEFORM_ALLOW_DOWNLOAD=1`` lets mideform download weights."""
    return os.environ.get(ALLOW_DOWNLOAD_ENV) == "1"


def hub_cache_dir() -> str:
    """The Hugging Face hub cache folder: ``$HF_HUB_CACHE`` as it is now, else huggingface_hub's."""
    try:
        from huggingface_hub import constants
    except ImportError:
        return "(huggingface_hub not installed)"
    return os.environ.get("HF_HUB_CACHE") or constants.HF_HUB_CACHE


def first_line(exc: BaseException) -> str:
    """An exception's first line (its type's name when it has no text), at most 300 characters."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0][:300]
