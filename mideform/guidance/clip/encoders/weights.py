"""Finding a CLIP pretrained tag's weights on this machine, and the message when they are missing.

Weights for a tag are taken from the local cache only (the Hugging Face hub cache, or open_clip's
``~/.cache/clip`` for url-only tags). A missing file is an ``EncoderError`` naming it and where it was
looked for, unless ``MIDEFORM_ALLOW_DOWNLOAD=1`` is set, in which case open_clip downloads it.
"""
from __future__ import annotations

import os

import open_clip
from open_clip.constants import HF_SAFE_WEIGHTS_NAME, HF_WEIGHTS_NAME

from ...hub import ALLOW_DOWNLOAD_ENV, downloads_allowed, first_line, hub_cache_dir
from .base import EncoderError

__all__ = ["ALLOW_DOWNLOAD_ENV"]


def _pretrained_weights(arch: str, tag: str, tag_cfg: dict) -> str:
    """Local path of a tag's weights: from the caches, or downloaded if MIDEFORM_ALLOW_DOWNLOAD=1."""
    path = _cached_weights(tag_cfg)
    if path is not None:
        return path
    if downloads_allowed():
        try:
            path = open_clip.download_pretrained(tag_cfg)
        except Exception as exc:
            raise EncoderError(f"downloading the weights for {arch}:{tag} failed: {first_line(exc)}") from exc
        if path:
            return path
    raise EncoderError(_missing_weights_message(arch, tag, tag_cfg))


def _hf_candidates(tag_cfg: dict) -> tuple[str, list[str]] | None:
    """(repo id, file names) a tag's weights have on the Hugging Face hub, or None."""
    hub = tag_cfg.get("hf_hub", "")
    if not hub:
        return None
    repo_id, filename = os.path.split(hub)  # 'org/repo/' -> ('org/repo', ''): open_clip's default file
    filename = filename or HF_WEIGHTS_NAME
    # The order open_clip.pretrained.download_pretrained_from_hf tries: safetensors first.
    if filename == HF_WEIGHTS_NAME:
        names = [HF_SAFE_WEIGHTS_NAME, filename]
    elif filename.endswith((".bin", ".pth")):
        names = [filename[:-4] + ".safetensors", filename]
    else:
        names = [filename]
    return repo_id, names


def _url_cache_path(tag_cfg: dict) -> str | None:
    """Where open_clip.pretrained.download_pretrained_from_url keeps a url tag's file (default cache_dir)."""
    url = tag_cfg.get("url", "")
    return os.path.join(os.path.expanduser("~/.cache/clip"), os.path.basename(url)) if url else None


def _cached_weights(tag_cfg: dict) -> str | None:
    """A tag's weights file if it is already on this machine; never touches the network."""
    if tag_cfg.get("file") and os.path.isfile(tag_cfg["file"]):
        return tag_cfg["file"]
    hf = _hf_candidates(tag_cfg)
    if hf is not None:
        try:
            from huggingface_hub import try_to_load_from_cache
        except ImportError:
            try_to_load_from_cache = None
        if try_to_load_from_cache is not None:
            repo_id, names = hf
            for name in names:
                hit = try_to_load_from_cache(repo_id, name)
                if isinstance(hit, str) and os.path.isfile(hit):
                    return hit
    url_path = _url_cache_path(tag_cfg)
    if url_path is not None and os.path.isfile(url_path):
        # open_clip would also check the sha256 embedded in the url; not repeated here.
        return url_path
    return None


def _missing_weights_message(arch: str, tag: str, tag_cfg: dict) -> str:
    places = []
    hf = _hf_candidates(tag_cfg)
    if hf is not None:
        repo_id, names = hf
        places.append(
            f"{repo_id}/{' or '.join(names)} in the Hugging Face hub cache {hub_cache_dir()} "
            "(set by HF_HOME or HF_HUB_CACHE)"
        )
    url_path = _url_cache_path(tag_cfg)
    if url_path is not None:
        places.append(f"{url_path} (open_clip's cache)")
    looked = " and ".join(places) or "no known location"
    return (
        f"weights for {arch}:{tag} are not on this machine (looked for {looked}); "
        f"set {ALLOW_DOWNLOAD_ENV}=1 to let open_clip download them once, or pass a local file: "
        f"--encoder {arch}:/path/file.safetensors"
    )
