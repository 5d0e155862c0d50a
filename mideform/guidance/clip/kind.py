"""TextDeformer's CLIP guidance as a run names it (``--guidance clip``): its settings, its three loss
terms, its errors, and how a run loads its encoder and builds ``ClipGuidance``."""
from __future__ import annotations

import sys
from dataclasses import dataclass

from ...options import option
from ..guidance import GuidanceKind, LossTerm, register_guidance

__all__ = ["ClipSettings", "CLIP", "ClipParts"]


@dataclass(frozen=True)
class ClipSettings:
    """The settings of CLIP's guidance (fields of ``DeformConfig``)."""

    encoder: str = option("auto", "encoder spec: auto (CLIP ViT-B/32 if on this machine, else bundled), ViT-B-32, "
                                  "ViT-B-16:laion2b_s34b_b79k, ViT-B-32:/path.safetensors, bundled, "
                                  "bundled:/path.safetensors, tiny")
    w_clip: float = option(1.0, "weight of the CLIP loss", low=0)
    w_delta: float = option(1.0, "weight of the directional (ΔCLIP) loss", low=0)
    delta_softening: float = option(0.1, "directional loss: the image change's norm softened to "
                                         "sqrt(|d|² + (s·|E(source)|)²), so that its gradient stays bounded where the "
                                         "render still equals the source (0: the reference's plain cosine)", low=0)
    beta: float = option(0.5, "weight of the view-consistency loss", low=0)
    vc: bool = option(True, "the view-consistency loss (--no-vc: the paper's ablation)")
    vc_stride: int = option(16, "ViT patch stride of the view-consistency tokens (paper: 8 with B/32)", low=1)
    vc_views: int = option(2, "views per iteration that get tokens (0: all), chosen as close pairs", low=0,
                           not_values=((1, "view consistency compares views, use 0 (all) or >= 2"),))
    vc_every: int = option(2, "view consistency every N iterations (the token pass is the costliest stage)", low=1)
    token_grid: str = option("exact", "view consistency's token grid: the position embedding resized to the grid "
                             "and each vertex's continuous position (exact), or the reference's (its embedding "
                             "resampled by the scale factor 25.1/7, vertices binned by their pixel index)",
                             choices=("exact", "reference"))
    vc_max_vertices: int = option(5000, "view consistency compares at most this many vertices, a fixed random subset "
                                        "(0: all; the reference uses all)", low=0)


TERMS = (
    LossTerm("clip", "w_clip", "CLIP: −cosine of the views to the prompt"),
    LossTerm("delta_clip", "w_delta", "directional CLIP: −cosine of the image change to the text change"),
    LossTerm("view_consistency", "beta", "view consistency of patch features across close views"),
)


@dataclass
class ClipParts:
    """What ``prepare`` loaded: the encoder (moved to the device by ``build``) and the picture targets."""

    encoder: object
    targets: object


def prepare(cfg, device: str, given: dict) -> ClipParts:
    """The encoder and the pictures a run of ``cfg`` needs, every prompt checked against the encoder
    (EncoderError or TargetError, one line). given : "encoder" (a loaded Encoder, or None) and
    "explicit" (the settings the caller named: ``--preset paper`` means real CLIP unless
    ``--encoder`` was given)."""
    from .encoders import auto_encoder, load_encoder
    from .encoders.specs import BUNDLED, unknown_words
    from .targets import read_image_targets

    targets = read_image_targets(cfg)
    encoder = given.get("encoder")
    if encoder is None and cfg.encoder == "auto" and cfg.preset == "paper" and "encoder" not in given.get("explicit", ()):
        encoder = _paper_encoder()
    elif encoder is None and cfg.encoder == "auto":
        encoder, note = auto_encoder()
        if note:
            print(f"mideform: {note}", file=sys.stderr)
    elif encoder is None:
        encoder = load_encoder(cfg.encoder)
    for p in (*cfg.prompt, *filter(None, [cfg.base_prompt])):
        encoder.check_prompt(p)
    vocabulary_note = (unknown_words([*cfg.prompt, cfg.base_prompt], encoder.pretrained)
                       if getattr(encoder, "name", None) == BUNDLED else None)
    if cfg.vc:
        encoder.check_stride(cfg.vc_stride)  # before any output, not at the first view-consistency step
    if vocabulary_note:  # the run goes on: the words still tokenize
        print(f"mideform: {vocabulary_note}", file=sys.stderr)
    return ClipParts(encoder, targets)


def _paper_encoder():
    """CLIP ViT-B/32 for ``--preset paper``: the paper means real CLIP, so no quiet fallback."""
    from .encoders import EncoderError, load_encoder

    try:
        return load_encoder("ViT-B-32:openai")
    except EncoderError as exc:
        raise EncoderError(f"--preset paper runs with CLIP ViT-B/32 and {exc}; or choose another model with "
                           "--encoder (e.g. --encoder bundled)") from None


def build(parts: ClipParts, cfg, n_verts: int, device: str, precision: str):
    from .guidance import ClipGuidance

    return ClipGuidance(parts.encoder, cfg, n_verts, parts.targets, precision, device)


def _errors() -> tuple:
    from .encoders import EncoderError
    from .targets import TargetError

    return (EncoderError, TargetError)


CLIP = register_guidance(GuidanceKind(
    name="clip", help="TextDeformer's: an image/text encoder's similarity to the prompt, ΔCLIP and view consistency",
    terms=TERMS, prepare=prepare, build=build, settings=ClipSettings, errors=_errors, keep_best=("clip",), joins=True))
