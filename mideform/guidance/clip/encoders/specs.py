"""Encoder specs: ``load_encoder(spec)`` turns a command-line spec into a frozen ``ClipEncoder``:

    ViT-B-32                      ViT-B-32 with its 'openai' weights (the default)
    ARCH:TAG                      an open_clip pretrained tag, e.g. ViT-B-16:laion2b_s34b_b79k
    ARCH:/path/file.safetensors   a local checkpoint (.safetensors preferred; .pt/.pth/.bin loaded weights-only)
    random:ARCH                   random weights (seeded), for timing
    tiny | tiny:/path.safetensors a tiny random ViT built by the same open_clip code (tests, CI)
    bundled                       mideform's own small text–image ViT, shipped in the package
                                  (trained on renders of procedural shapes; see training/)
    bundled:/path.safetensors     other weights of the bundled architecture (a training/ run's output,
                                  its .json beside it)
    auto                          ViT-B-32:openai if its weights are on this machine, else bundled

Weights for a tag are looked up by ``weights`` (local caches only, unless MIDEFORM_ALLOW_DOWNLOAD=1).
"""
from __future__ import annotations

import os
import re

import open_clip
import torch

from .base import EncoderError
from .clip import _SPEC_EXAMPLES, DEFAULT_ARCH, DEFAULT_PRETRAINED, ClipEncoder, _check_arch, _short_list
from .weights import ALLOW_DOWNLOAD_ENV

__all__ = [
    "load_encoder",
    "tiny_encoder",
    "tiny_config",
    "DEFAULT_SPEC",
    "bundled_encoder",
    "auto_encoder",
    "BUNDLED_WEIGHTS",
]

DEFAULT_SPEC = f"{DEFAULT_ARCH}:{DEFAULT_PRETRAINED}"
TINY = "tiny"
BUNDLED = "bundled"
BUNDLED_WEIGHTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "weights", "bundled.safetensors")
BUNDLED_WEIGHTS = os.path.normpath(BUNDLED_WEIGHTS)

_TINY_OPTIONS = frozenset({"layers", "patch_size", "image_size", "width", "heads", "embed_dim", "seed"})


def tiny_config(
    *,
    layers: int = 2,
    patch_size: int = 16,
    image_size: int = 64,
    width: int = 64,
    heads: int = 2,
    embed_dim: int = 32,
) -> dict:
    """open_clip model config of a tiny CLIP: ViT image tower, 1-block text tower, standard tokenizer (77)."""
    for key, value in dict(layers=layers, patch_size=patch_size, image_size=image_size, width=width,
                           heads=heads, embed_dim=embed_dim).items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise EncoderError(f"tiny encoder option {key} must be a positive int, got {value!r}")
    if patch_size > image_size:
        raise EncoderError(f"tiny encoder patch_size {patch_size} is larger than image_size {image_size}")
    if width % heads:
        raise EncoderError(f"tiny encoder width {width} is not divisible by heads {heads}")
    return {
        "embed_dim": embed_dim,
        "quick_gelu": False,
        "vision_cfg": {
            "image_size": image_size,
            "patch_size": patch_size,
            "width": width,
            "layers": layers,
            "head_width": width // heads,
        },
        "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": width, "heads": heads, "layers": 1},
    }


def tiny_encoder(
    *,
    layers: int = 2,
    patch_size: int = 16,
    image_size: int = 64,
    width: int = 64,
    heads: int = 2,
    embed_dim: int = 32,
    seed: int = 0,
    checkpoint: str | None = None,
    device: torch.device | str | None = None,
) -> ClipEncoder:
    """A tiny CLIP ViT (see ``tiny_config``) through open_clip's own model code, seeded by ``seed``.

    checkpoint : optional .safetensors/.pt/.pth/.bin state dict of the same tiny configuration.
    """
    config = tiny_config(layers=layers, patch_size=patch_size, image_size=image_size, width=width,
                         heads=heads, embed_dim=embed_dim)
    return ClipEncoder(TINY, checkpoint, device, config=config, seed=seed)


def _bundled_config_path(weights: str | None = None) -> str:
    """The .json beside bundled-architecture ``weights`` (None: the shipped ones): model config and training data."""
    return os.path.splitext(weights or BUNDLED_WEIGHTS)[0] + ".json"


def bundled_encoder(device: torch.device | str | None = None, weights: str | None = None) -> ClipEncoder:
    """mideform's bundled text–image ViT (weights and model config in ``mideform/weights``).

    weights : optional other .safetensors of the bundled architecture (a training run's), its .json
        (the model config) beside it; None: the shipped ones.
    """
    import json

    path = weights or BUNDLED_WEIGHTS
    meta_path = _bundled_config_path(path)
    if not (os.path.isfile(path) and os.path.isfile(meta_path)):
        if weights is None:
            raise EncoderError(
                f"the bundled encoder's files are missing ({BUNDLED_WEIGHTS}); reinstall mideform or train them "
                "with python training/train_bundled.py"
            )
        raise EncoderError(f"no bundled weights at {path} with {os.path.basename(meta_path)} beside them")
    with open(meta_path) as f:
        config = json.load(f)["model_config"]
    return ClipEncoder(BUNDLED, path, device, config=config)


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z]+", text.lower())


def bundled_vocabulary(weights: str | None = None) -> tuple[frozenset[str], dict]:
    """(every word of the bundled model's training captions, its ``data`` record: families, sizes, …).

    The bundled model tokenizes like CLIP, so any word gets tokens; only these were trained on.
    weights : the .safetensors whose .json to read; None: the shipped ones.
    """
    import json

    with open(_bundled_config_path(weights)) as f:
        data = json.load(f).get("data", {})
    return frozenset(w for c in data.get("train_captions", ()) for w in _words(c)), data


def unknown_words(prompts, weights: str | None = None) -> str | None:
    """One line naming the words of ``prompts`` the bundled model (``weights``; None: the shipped ones)
    never saw in training, and what it knows; None when it knows every word."""
    known, data = bundled_vocabulary(weights)
    unknown = list(dict.fromkeys(w for p in prompts if p for w in _words(p) if w not in known))
    if not unknown:
        return None
    groups = [", ".join(data[k]) for k in ("families", "objects", "sizes", "deforms", "surfaces") if data.get(k)]
    if data.get("generic"):
        groups.append(f"and \"{data['generic']}\" for anything")
    return (f"the bundled encoder never saw {', '.join(repr(w) for w in unknown)} in training, so "
            f"{'it means' if len(unknown) == 1 else 'they mean'} little to it; it knows {'; '.join(groups)}")


def auto_encoder(device: torch.device | str | None = None) -> tuple[ClipEncoder, str | None]:
    """(encoder, note): CLIP ViT-B/32 (openai) when its weights are on this machine, else the bundled
    model with a one-line note saying so and how to use CLIP instead."""
    try:
        return ClipEncoder(DEFAULT_ARCH, DEFAULT_PRETRAINED, device), None
    except EncoderError as exc:
        if "not on this machine" not in str(exc) or not os.path.isfile(BUNDLED_WEIGHTS):
            raise  # no CLIP and no bundled model: the CLIP message says how to provide weights
    note = (f"CLIP {DEFAULT_SPEC} weights are not on this machine: using the bundled encoder (trained on simple "
            f"shapes). For CLIP, pass --encoder {DEFAULT_ARCH}:/path/open_clip_model.safetensors or set "
            f"{ALLOW_DOWNLOAD_ENV}=1 to download it once")
    return bundled_encoder(device), note


def load_encoder(spec: str = DEFAULT_SPEC, device: torch.device | str | None = None, **tiny_options) -> ClipEncoder:
    """The frozen encoder a spec names (grammar in the module docstring).

    tiny_options (layers, patch_size, image_size, width, heads, embed_dim, seed) apply to 'tiny' only.
    Raises EncoderError, one line, for an unknown architecture or tag, missing weights or a bad file.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise EncoderError(f"empty encoder spec; valid examples: {_SPEC_EXAMPLES}")
    spec = spec.strip()
    if spec == "auto" and not tiny_options:
        return auto_encoder(device)[0]
    unknown = set(tiny_options) - _TINY_OPTIONS
    if unknown:
        raise EncoderError(f"unknown tiny encoder options {sorted(unknown)}; valid: {sorted(_TINY_OPTIONS)}")
    head, sep, tail = spec.partition(":")
    if head == BUNDLED and not tiny_options:
        if sep and not tail:
            raise EncoderError("'bundled:' needs a weights path, e.g. bundled:/path/bundled.safetensors")
        return bundled_encoder(device, tail or None)
    if head == "random":
        if not tail:
            raise EncoderError("'random:' needs an architecture, e.g. random:ViT-B-32")
        head, sep, tail = tail, "", ""
        if head == TINY:
            return tiny_encoder(device=device, **tiny_options)
        arch, pretrained = head, None
    elif head == TINY:
        if sep and not tail:
            raise EncoderError("'tiny:' needs a checkpoint path, e.g. tiny:/path/file.safetensors")
        return tiny_encoder(checkpoint=tail or None, device=device, **tiny_options)
    else:
        arch = head
        _check_arch(arch)
        if sep and not tail:
            raise EncoderError(f"'{arch}:' needs a pretrained tag or checkpoint path after the colon")
        pretrained = tail if sep else _default_tag(arch)
    if tiny_options:
        raise EncoderError(f"options {sorted(tiny_options)} apply only to the 'tiny' encoder, not {spec!r}")
    return ClipEncoder(arch, pretrained, device)


def _default_tag(arch: str) -> str:
    tags = open_clip.list_pretrained_tags_by_model(arch)
    if DEFAULT_PRETRAINED in tags:
        return DEFAULT_PRETRAINED
    raise EncoderError(
        f"{arch} has no '{DEFAULT_PRETRAINED}' weights: name them as {arch}:TAG with TAG one of "
        f"{_short_list(tags)}, or {arch}:/path/file.safetensors, or random:{arch}"
    )
