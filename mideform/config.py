"""Run settings: one typed dataclass, named presets, and loading from JSON/TOML files.

Precedence, lowest first: the preset, a config file, explicit arguments.
"""
from __future__ import annotations

import json
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from .render.cameras import REFERENCE_ELEV_BETA

__all__ = ["DeformConfig", "PRESETS", "resolve_config", "ConfigError"]


class ConfigError(ValueError):
    """A setting out of range or unknown; one line naming it and what is allowed."""


@dataclass(frozen=True)
class DeformConfig:
    """Everything a deformation run depends on (written to ``config.json`` next to the result)."""

    prompt: str = ""
    base_prompt: str | None = None  # None: the directional (Δclip) loss is off
    encoder: str = "auto"  # CLIP ViT-B/32 (openai) if on this machine, else the bundled model
    iters: int = 400
    views: int = 8
    res: int = 224  # render resolution; renders are resized to the encoder's input size
    spp: int = 4  # samples per pixel (image); the silhouette term (sppp) dominates backward cost
    sppp: int = 1  # samples per pixel for silhouette (primary visibility) gradients
    lr: float = 0.0025
    lr_decay: float = 0.0  # fraction of the run, at its end, over which the step size falls to 0 (cosine)
    w_clip: float = 1.0
    w_delta: float = 1.0
    alpha: float = 0.5  # identity regulariser ‖J − J₀‖²
    beta: float = 0.5  # view-consistency loss
    cameras: str = "reference"  # random views at the reference's distances, or "framed" to the mesh
    elev_beta: float = REFERENCE_ELEV_BETA  # view elevations Beta(1, elev_beta)·60°: 5 as the reference (10° mean), 2: 20°
    flip_views: float = 0.0  # share of views from below, upside down (0: the reference's views, all from above)
    param: str = "jacobians"  # or "vertices" (ablation: per-vertex offsets)
    vc: bool = True
    vc_stride: int = 16  # ViT patch stride for the view-consistency tokens (paper: 8 with B/32)
    vc_views: int = 2  # views per iteration that get tokens (0: all); chosen as close pairs
    vc_every: int = 2  # view consistency every N iterations (the token pass is the costliest stage)
    seed: int = 0
    scene: str | None = None  # scene XML (default scenes/default.xml)
    snapshot_every: int = 50
    checkpoint_every: int = 25
    preset: str = "cpu"

    def validate(self) -> "DeformConfig":
        """Raise ConfigError for a value out of range; return self."""
        positive = ("iters", "views", "res", "spp", "vc_stride", "vc_every", "snapshot_every", "checkpoint_every")
        for name in positive:
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)!r}: must be an integer >= 1")
        for name in ("sppp", "vc_views"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ConfigError(f"{name}={getattr(self, name)!r}: must be an integer >= 0")
        if self.vc_views == 1:
            raise ConfigError("vc_views=1: view consistency compares views, use 0 (all) or >= 2")
        for name in ("lr", "w_clip", "w_delta", "alpha", "beta"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not v >= 0 or v == float("inf"):
                raise ConfigError(f"{name}={v!r}: must be a finite number >= 0")
        if not isinstance(self.elev_beta, (int, float)) or not 0 < self.elev_beta < float("inf"):
            raise ConfigError(f"elev_beta={self.elev_beta!r}: must be a finite number > 0 (5: the reference's views)")
        if not isinstance(self.flip_views, (int, float)) or not 0.0 <= self.flip_views <= 1.0:
            raise ConfigError(f"flip_views={self.flip_views!r}: must be a share of the views in [0, 1]")
        if not self.lr > 0:
            raise ConfigError(f"lr={self.lr!r}: must be > 0")
        if not isinstance(self.lr_decay, (int, float)) or not 0.0 <= self.lr_decay <= 1.0:
            raise ConfigError(f"lr_decay={self.lr_decay!r}: must be a fraction of the run in [0, 1]")
        if self.cameras not in ("reference", "framed"):
            raise ConfigError(f"cameras={self.cameras!r}: choose 'reference' or 'framed'")
        if self.param not in ("jacobians", "vertices"):
            raise ConfigError(f"param={self.param!r}: choose 'jacobians' or 'vertices'")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, dict] = {
    # CPU default: cheap enough for a laptop (see README for the per-iteration cost)
    "cpu": {},
    # the paper's reference settings (hours on a CPU)
    "paper": dict(iters=2500, views=25, res=512, spp=8, vc_stride=8, vc_views=0, vc_every=1, snapshot_every=250,
                  checkpoint_every=50),
    # demo: the bundled encoder on a ~1k-face mesh in a few minutes on 2 cores (README's main job)
    "demo": dict(encoder="bundled", cameras="framed", iters=200, views=6, res=128, spp=4, lr=0.02, lr_decay=0.5, vc_stride=8,
                 vc_views=2, vc_every=2, beta=0.25, flip_views=0.5, snapshot_every=25, checkpoint_every=25),
    # tiny: end-to-end checks and notebooks in CI (seconds)
    "tiny": dict(iters=4, views=2, res=32, spp=2, vc_stride=8, vc_every=1, snapshot_every=2, checkpoint_every=2,
                 encoder="tiny"),
}


def _read_file(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        if path.suffix.lower() == ".toml":
            data = tomllib.loads(path.read_text())
        else:
            data = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot parse ({str(exc).splitlines()[0]}); use JSON or TOML") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table/object of settings at the top level")
    return data


def resolve_config(preset: str = "cpu", config_file=None, **overrides) -> DeformConfig:
    """Preset, then config file, then explicit overrides (None values are ignored)."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of: {', '.join(PRESETS)}")
    values = dict(PRESETS[preset], preset=preset)
    if config_file is not None:
        data = _read_file(Path(config_file))
        if "preset" in data and data["preset"] != preset:
            if data["preset"] not in PRESETS:
                raise ConfigError(f"{config_file}: unknown preset {data['preset']!r}")
            values = dict(PRESETS[data["preset"]], preset=data["preset"])
        values.update(data)
    values.update({k: v for k, v in overrides.items() if v is not None})
    known = {f.name for f in fields(DeformConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    return DeformConfig(**values).validate()
