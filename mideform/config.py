"""Run settings: one typed dataclass whose fields declare their own help, range and choices.

Each ``DeformConfig`` field is declared once, with ``option(...)``. From that declaration come
validation (``DeformConfig.validate``), the sweep manifest's text-to-value coercion
(``parse_setting``), every command's flags and help text (``mideform.flags``) and the docs'
option table. Adding a setting is one ``option(...)`` line. The presets are ``mideform.presets``.

Precedence, lowest first: the preset, a config file, explicit arguments.
"""
from __future__ import annotations

import json
import math
import tomllib
import types
import typing
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from .presets import PRESET_USES, PRESETS
from .render.cameras import REFERENCE_ELEV_BETA

__all__ = ["DeformConfig", "PRESETS", "PRESET_USES", "resolve_config", "ConfigError", "option", "parse_setting",
           "allowed_text", "value_ok"]


class ConfigError(ValueError):
    """A setting out of range or unknown; one line naming it and what is allowed."""


def option(default, help: str, *, low=None, high=None, low_open: bool = False, choices=None, flag: str | None = None,
           not_values: tuple = ()):
    """A ``DeformConfig`` field with its documentation and allowed values.

    low / high : inclusive bounds (``low_open``: low itself is not allowed); choices : the allowed
    values; flag : the command-line flag when not ``--`` + the name with dashes; not_values :
    values refused with a reason, as ((value, reason), …).
    """
    meta = dict(help=help, low=low, high=high, low_open=low_open, choices=choices, flag=flag, not_values=not_values)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class DeformConfig:
    """Everything a deformation run depends on (written to ``config.json`` next to the result)."""

    prompt: tuple[str, ...] = option((), "text describing the target shape (give it again for several targets)")
    base_prompt: str | None = option(None, "text describing the source mesh; turns on the directional (ΔCLIP) loss")
    image_prompt: tuple[str, ...] = option((), "a picture (PNG or JPEG) of the target, encoded by the image tower "
                                               "(give it again for several)")
    base_image: str | None = option(None, "a picture of the source for the image targets' directional loss (none: "
                                          "the source mesh's render in the same view)")
    prompt_weights: tuple[float, ...] = option((), "weights of the targets, the text prompts then the images, "
                                                   "comma-separated (none: equal)", low=0)
    region: str | None = option(None, "only this part deforms: a vertex index file (.txt or .npy, 0-based, the "
                                      "input's order) or box:xmin,ymin,zmin,xmax,ymax,zmax in the input's coordinates")
    anchors: str | None = option(None, "vertices held in place (hard constraints): an index file or box:…, the formats of region")
    symmetry: str | None = option(None, "keep the deformation mirror-symmetric about the bounding-box centre plane "
                                        "normal to this axis of the input", choices=("x", "y", "z"))
    encoder: str = option("auto", "encoder spec: auto (CLIP ViT-B/32 if on this machine, else bundled), ViT-B-32, "
                                  "ViT-B-16:laion2b_s34b_b79k, ViT-B-32:/path.safetensors, bundled, "
                                  "bundled:/path.safetensors, tiny")
    up: str = option("+y", "the input's up axis; the result is written back in the input's own frame",
                     choices=("+y", "-y", "+z", "-z", "+x", "-x"))
    iters: int = option(400, "iterations", low=1)
    views: int = option(8, "random views rendered per iteration", low=1)
    res: int = option(224, "render resolution in pixels (renders are resized to the encoder's input)", low=1)
    spp: int = option(4, "samples per pixel of the image", low=1)
    sppp: int = option(1, "samples per pixel for the silhouette (primary visibility) gradients", low=0)
    silhouette_views: float = option(1.0, "share of each iteration's views, drawn at random, that get the silhouette "
                                          "gradient pass (the costliest part of the adjoint), weighted by views/chosen "
                                          "so that the gradient stays unbiased (1: every view)",
                                     low=0, high=1, low_open=True)
    lr: float = option(0.0025, "Adam step size", low=0, low_open=True)
    lr_decay: float = option(0.0, "fraction of the run, at its end, over which the step size falls to 0 (cosine)",
                             low=0, high=1)
    w_clip: float = option(1.0, "weight of the CLIP loss", low=0)
    w_delta: float = option(1.0, "weight of the directional (ΔCLIP) loss", low=0)
    delta_softening: float = option(0.1, "directional loss: the image change's norm softened to "
                                         "sqrt(|d|² + (s·|E(source)|)²), so that its gradient stays bounded where the "
                                         "render still equals the source (0: the reference's plain cosine)", low=0)
    alpha: float = option(4.5, "weight of the identity regulariser, the mean over all 9·m entries of (J − I)² "
                                "(the reference's definition; its value 0.5 is the paper preset's)", low=0)
    beta: float = option(0.5, "weight of the view-consistency loss", low=0)
    cameras: str = option("reference", "random views at the reference's distances, or framed to the mesh",
                          choices=("reference", "framed"))
    dist_max: float = option(3.5, "reference cameras: distance U(2.5, D)·half size (Geometry in Style: 3)", low=2.5)
    fov_min: float = option(30.0, "the smallest field of view drawn, degrees", low=1, high=170)
    fov_max: float = option(90.0, "the largest field of view drawn, degrees", low=1, high=170)
    elev_beta: float = option(REFERENCE_ELEV_BETA, "view elevations Beta(1, B)·60°: 5 as the reference (10° on average), "
                                                   "2: 20°", low=0, low_open=True)
    flip_views: float = option(0.0, "share of views from below, turned upside down so that the underside is seen as "
                                    "a top (0: the reference's, all from above)", low=0, high=1)
    aug_loc: bool = option(False, "the reference's location augmentation: each view moves the model by a random "
                                  "(x, y, 0) offset of up to floor(2.5·extent / 2), the extent being its half size")
    light: str = option("cap", "light directions: uniform within light_spread of the view (cap), or "
                               "cosine-weighted over the hemisphere around it (cosine, the reference's)",
                        choices=("cap", "cosine"))
    light_spread: float = option(30.0, "largest angle in degrees between a view's light and its view direction",
                                 low=0, high=90)
    param: str = option("jacobians", "what is optimised: per-face Jacobians, per-vertex offsets (the paper's "
                                     "ablation), or per-vertex target normals with a rotation per vertex and one "
                                     "ARAP solve (Geometry in Style's)", choices=("jacobians", "vertices", "normals"))
    normals_lambda: float = option(8.0, "target normals (param normals): the weight λ of the target normal against "
                                        "the one-ring's edges in the local step, in Geometry in Style's units (edge "
                                        "weights cot α + cot β: their configs' 8 is 8 here)", low=0)
    normals_local_step: str = option("gis", "target normals (param normals): the local step's rotations: Geometry in "
                                     "Style's published step (gis), or the true minimiser of its energy (minimiser; "
                                     "docs/method.md)", choices=("gis", "minimiser"))
    normals_centring: str = option("centroid", "target normals (param normals): each part kept on its source centroid, or the "
                                   "mesh re-centred on its vertex mean and scaled to the source's box diagonal "
                                   "(rescale, Geometry in Style's recenter_rescale)", choices=("centroid", "rescale"))
    guidance: str = option("clip", "what guides the deformation: CLIP's terms, or score distillation from a diffusion "
                                   "model (sds, docs/diffusion.md: the CLIP terms are then off unless weighted)",
                           choices=("clip", "sds"))
    diffusion: str = option("if", "score distillation's model: if (DeepFloyd IF-I-XL), if:M, if:L, if:PATH, sd:PATH or "
                                  "sd:ORG/NAME (Stable Diffusion 1.x/2.x)")
    diffusion_stage2: str | None = option(None, "IF stage II for cascaded score distillation: if (IF-II-L), if:M or "
                                                "if:PATH (none: stage I alone)")
    diffusion_offload: str = option("none", "accelerate's CPU offload of the diffusion weights on CUDA: per model, or "
                                            "per layer (sequential)", choices=("none", "model", "sequential"))
    w_sds: float = option(1.0, "weight of the score-distillation loss", low=0)
    guidance_scale: float = option(100.0, "classifier-free guidance scale s", low=0)
    cfg_form: str = option("standard", "classifier-free guidance: ε∅ + s·(εy − ε∅) (standard), or εy + s·(εy − ε∅) "
                                       "(gis, Geometry in Style's)", choices=("standard", "gis"))
    t_min: float = option(0.02, "score distillation's smallest timestep, a fraction of the training steps", low=0, high=1)
    t_max: float = option(0.98, "its largest timestep, a fraction of the training steps", low=0, high=1)
    t_max_end: float | None = option(None, "the largest timestep at the run's end, narrowed linearly to it (none: "
                                           "t_max throughout)", low=0, high=1)
    stage2_weight: str = option("0.0>0.2:1000; 0.2>0.3:750", "IF stage II's weight: a number, or a schedule "
                                "'A>B:N; …' over the iterations (Geometry in Style's)")
    sds_passes: int = option(1, "score-distillation passes per render, each with fresh noise and an Adam step "
                                "(Geometry in Style: 2)", low=1)
    sds_clip: float | None = option(None, "clamp the score-distillation gradient to ±this (none: not)", low=0,
                                    low_open=True)
    guidance_res: int = option(0, "resize the views to this size first, bicubic and antialiased (Geometry in "
                                  "Style: 224; 0: not)", low=0)
    negative_prompt: str | None = option(None, "score distillation's negative prompt (none: the empty prompt)")
    view_prompts: bool = option(False, "append DreamFusion's view words (front, side, back, overhead view) per view")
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
    seed: int = option(0, "seed of the random views")
    deterministic: bool = option(False, "the same command on the same machine writes the same result, byte for byte "
                                        "(Mitsuba on one thread: slower)")
    allow_intersections: bool = option(False, "keep a result that adds self-intersections the source does not have "
                                              "(else it is moved back around them)")
    device: str = option("auto", "where to render and run the encoder: cuda when torch and Mitsuba both have a CUDA "
                                 "device (auto), or cpu / cuda", choices=("auto", "cpu", "cuda"))
    precision: str = option("auto", "the encoder's arithmetic: bf16 on a CPU with native bfloat16, fp16 on CUDA (as the "
                                    "reference's CLIP), else fp32 (auto)", choices=("auto", "fp32", "bf16", "fp16"))
    scene: str | None = option(None, "Mitsuba scene XML to render with: a file, or the name of one in scenes/ "
                                     "(default, reference, white, colored; none: default)")
    tone: str = option("srgb", "what the encoder is shown: the renders converted to sRGB, or their linear values "
                               "(the reference's)", choices=("srgb", "linear"))
    background: str = option("environment", "backgrounds: a random environment around the mesh, which lights it too, "
                                            "or the reference's, composited in screen space at render resolution "
                                            "(solid, checker or blurred noise), lighting nothing, or white (Geometry in Style's)",
                             choices=("environment", "screen", "white"))
    recentre: bool = option(False, "re-centre the mesh on its vertex mean each iteration, the cameras looking at it "
                                   "(the reference's; else the source's bounding-box centre)")
    fov: str = option("uniform", "view fields of view: U(30°, 90°), or that draw rounded as the reference's integer "
                                 "projection matrix rounds it (36.9°, 53.1° or 90°)", choices=("uniform", "reference"))
    snapshot_every: int = option(50, "write a snapshot mesh every N iterations", low=1)
    checkpoint_every: int = option(25, "write a checkpoint every N iterations", low=1)
    preset: str = option("cpu", "named settings under the others (the presets table of docs/options.md)", choices=tuple(PRESETS))

    def __post_init__(self):
        # list settings accept one value or a list (config files, the API): stored as tuples
        for f in fields(self):
            v = getattr(self, f.name)
            if _kind(f) is tuple and not isinstance(v, tuple):
                object.__setattr__(self, f.name, (v,) if isinstance(v, (str, int, float)) else tuple(v))

    def validate(self) -> "DeformConfig":
        """Raise ConfigError for a value of the wrong type or out of range; return self."""
        for f in fields(self):
            _check(f, getattr(self, f.name))
        if any(not p.strip() for p in self.prompt):
            raise ConfigError("prompt: an empty prompt; give --prompt with a text description of the target shape")
        targets = len(self.prompt) + len(self.image_prompt)
        if self.prompt_weights:
            if len(self.prompt_weights) != targets:
                raise ConfigError(f"prompt_weights={','.join(f'{w:g}' for w in self.prompt_weights)}: "
                                  f"{len(self.prompt_weights)} weights for {targets} targets (the text prompts, then "
                                  "the images); give one each")
            if not any(w > 0 for w in self.prompt_weights):
                raise ConfigError("prompt_weights: all weights are 0; give at least one positive weight")
        if self.base_image is not None and not self.image_prompt:
            raise ConfigError("base_image: it describes the source for an image target; give --image-prompt too")
        if self.fov_min > self.fov_max or self.t_min > self.t_max:
            raise ConfigError(f"fov_min={self.fov_min:g} > fov_max={self.fov_max:g} or t_min={self.t_min:g} > "
                              f"t_max={self.t_max:g}: give the smaller value first")
        if self.guidance == "sds":
            _check_sds(self)
        if self.normals_centring == "rescale" and (self.region or self.anchors):
            raise ConfigError("--normals-centring rescale moves every vertex; it cannot hold --region's outside or --anchors")
        return self

    @property
    def target_weights(self) -> tuple[float, ...]:
        """One weight per target (text prompts, then images), summing to 1."""
        n = len(self.prompt) + len(self.image_prompt)
        w = self.prompt_weights or (1.0,) * n
        return tuple(float(x) / sum(w) for x in w)

    def to_dict(self) -> dict:
        return asdict(self)


_FIELDS = {f.name: f for f in fields(DeformConfig)}


# --- one field: its type, range and text form ---------------------------------------------------
def _hint(f):
    hint = typing.get_type_hints(DeformConfig)[f.name]
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    return hint


def _kind(f) -> type:
    """The value type of a field: bool, int, float, str (``str | None`` is str) or tuple (a list
    of ``_element(f)``)."""
    hint = _hint(f)
    return tuple if typing.get_origin(hint) is tuple else hint


def _element(f) -> type:
    """The type of a list setting's items (str or float)."""
    return typing.get_args(_hint(f))[0]


def _optional(f) -> bool:
    return f.default is None


def _allowed(f) -> str:
    """What a field accepts, in words ("an integer >= 1", "a number in [0, 1]", "one of 'a', 'b'")."""
    m, kind = f.metadata, _kind(f)
    if kind is tuple:
        if _element(f) is float:
            return "numbers" + (f" >= {m['low']:g}" if m["low"] is not None else "") + ", comma-separated"
        return "text, repeatable"
    return allowed_text(m, kind)


def allowed_text(m: dict, kind: type, quote=repr) -> str:
    """What a one-value setting declared with ``option(...)`` accepts, in words. m : the field's
    metadata; kind : bool, int, float or str; quote : how a choice is written. Shared with the
    bundled model's training settings (``training/settings.py``)."""
    if m["choices"]:
        return "one of " + ", ".join(quote(c) for c in m["choices"])
    if kind is bool:
        return "true or false"
    noun = "an integer" if kind is int else "a finite number" if kind is float else "text"
    lo, hi = m["low"], m["high"]
    if lo is not None and hi is not None:
        return f"{noun} in {'(' if m['low_open'] else '['}{lo:g}, {hi:g}]" if kind is float else f"{noun} in {lo}..{hi}"
    if lo is not None:
        return f"{noun} {'>' if m['low_open'] else '>='} {lo:g}"
    return noun


def value_ok(m: dict, kind: type, v) -> bool:
    """Whether v is of ``kind`` (bool, int, float — finite —, str), one of the declared choices and
    within the declared bounds (m : the field's metadata)."""
    if not (isinstance(v, bool) if kind is bool else
            isinstance(v, int) and not isinstance(v, bool) if kind is int else
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) if kind is float else
            isinstance(v, str)):
        return False
    if m["choices"] and v not in m["choices"]:
        return False
    if m["low"] is not None and (v <= m["low"] if m["low_open"] else v < m["low"]):
        return False
    return m["high"] is None or v <= m["high"]


def _check(f, v) -> None:
    m, kind = f.metadata, _kind(f)
    if v is None and _optional(f):
        return
    if kind is tuple:
        el = _element(f)
        ok = isinstance(v, tuple) and all(
            isinstance(x, str) if el is str else
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        if ok and m["low"] is not None:
            ok = all(x >= m["low"] for x in v)
        if not ok:
            raise ConfigError(f"{f.name}={v!r}: must be {_allowed(f)}")
        return
    if not value_ok(m, kind, v):
        raise ConfigError(f"{f.name}={v!r}: must be {_allowed(f)}")
    for value, reason in m["not_values"]:
        if v == value:
            raise ConfigError(f"{f.name}={v!r}: {reason}")


def parse_setting(name: str, text):
    """A setting's value from text, by the field's declared type ('10' -> 10, 'false' -> False).

    Non-text values are returned as they are (validation happens in ``resolve_config``).
    """
    if name not in _FIELDS:
        raise ConfigError(f"unknown setting {name!r}; known: {', '.join(sorted(_FIELDS))}")
    if not isinstance(text, str):
        return text
    f, v = _FIELDS[name], text.strip()
    kind = _kind(f)
    if kind is tuple:
        return _parse_list(f, text)
    if _optional(f) and v.lower() in ("none", "null", ""):
        return None
    try:
        if kind is bool:
            if v.lower() in ("true", "1", "yes"):
                return True
            if v.lower() in ("false", "0", "no"):
                return False
            raise ValueError
        if kind is int:
            return int(v)
        if kind is float:
            return float(v)
    except ValueError:
        raise ConfigError(f"{name}={text!r}: must be {_allowed(f)}") from None
    return v


def _parse_list(f, text: str) -> tuple:
    """A list setting from text: a JSON list, or for numbers "1,2.5" (text: one item)."""
    v = text.strip()
    if v.startswith("["):
        try:
            items = json.loads(v)
        except ValueError:
            raise ConfigError(f"{f.name}={text!r}: not a JSON list") from None
        return tuple(items)
    if _element(f) is str:
        return (text,)
    try:
        return tuple(float(t) for t in v.split(",") if t.strip())
    except ValueError:
        raise ConfigError(f"{f.name}={text!r}: must be {_allowed(f)}") from None


# --- presets and files ------------------------------------------------------------------------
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


def _check_sds(cfg) -> None:
    """Score distillation's settings that only make sense together (ConfigError, one line)."""
    from .guidance.diffusion_models import DiffusionError, parse_spec
    from .guidance.weight_schedule import ramp

    if cfg.image_prompt:
        raise ConfigError("--image-prompt: score distillation is guided by text; use --guidance clip for pictures")
    try:
        first = parse_spec(cfg.diffusion, 1)
        if cfg.diffusion_stage2 is not None:
            parse_spec(cfg.diffusion_stage2, 2)
            if first.kind != "if1":
                raise ConfigError(f"--diffusion-stage2 cascades DeepFloyd IF; --diffusion {cfg.diffusion} is not IF stage I")
        ramp(cfg.stage2_weight)
    except (DiffusionError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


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
    given = {k: v for k, v in overrides.items() if v is not None}
    values.update(given)
    if values.get("guidance") == "sds":  # the CLIP terms are off unless weighted by the user
        chosen = set(given) | (set(data) if config_file is not None else set())
        values.update({k: 0.0 for k in ("w_clip", "w_delta", "beta") if k not in chosen})
    unknown = sorted(set(values) - set(_FIELDS))
    if unknown:
        raise ConfigError(f"unknown setting(s) {', '.join(unknown)}; known: {', '.join(sorted(_FIELDS))}")
    return DeformConfig(**values).validate()
