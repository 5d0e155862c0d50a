"""Run settings: one typed dataclass whose fields declare their own help, range and choices.

Each ``DeformConfig`` field is declared once, with ``options.option(...)``. The run's own settings
are declared here (``RunSettings``); each guidance and each parameterisation declares its own
beside its code (``GuidanceKind.settings``, ``ParameterizationKind.settings``) and is entered in
its registry, and ``DeformConfig`` is their fields together, under the same flat names. From the
declarations come validation (``DeformConfig.validate``, with each chosen kind's own ``check``),
the sweep manifest's text-to-value coercion (``parse_setting``), every command's flags and help
text (``mideform.flags``) and the docs' option table. The presets are ``mideform.presets``.

Precedence, lowest first: the preset, a config file, explicit arguments. A guidance that can join
another's run (CLIP's, beside score distillation) has its terms' weights at 0 there unless the
user gives them.
"""
from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import types
import typing
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from . import guidance as _guidance_package  # noqa: F401  (enters the shipped guidances in GUIDANCES)
from . import parameterization as _parameterization_package  # noqa: F401  (and the parameterisations)
from .guidance.guidance import GUIDANCES
from .options import ConfigError, allowed_text, option, schedule, value_ok
from .parameterization.parameterization import PARAMETERIZATIONS
from .presets import PRESET_USES, PRESETS

__all__ = ["DeformConfig", "RunSettings", "PRESETS", "PRESET_USES", "resolve_config", "ConfigError", "option",
           "parse_setting", "allowed_text", "value_ok"]


@dataclass(frozen=True)
class RunSettings:
    """The settings of every run, whatever guides it and whatever it moves."""

    prompt: tuple[str, ...] = option((), "text describing the target shape (give it again for several targets)")
    base_prompt: str | None = option(None, "text describing the source mesh; turns on the directional (ΔCLIP) loss")
    image_prompt: tuple[str, ...] = option((), "a picture (PNG or JPEG) of the target, encoded by the image tower "
                                               "(give it again for several)")
    base_image: str | None = option(None, "a picture of the source for the image targets' directional loss (none: "
                                          "the source mesh's render in the same view)")
    prompt_weights: tuple[float, ...] = option((), "weights of the targets, the text prompts then the images, "
                                                   "comma-separated (none: equal)", low=0)
    region: str | None = option(None, "only this part deforms: a vertex index file (.txt or .npy, 0-based, the "
                                      "input's order), a .npy boolean mask of the file's vertices, or "
                                      "box:xmin,ymin,zmin,xmax,ymax,zmax in the input's coordinates")
    anchors: str | None = option(None, "vertices held in place (hard constraints): an index file or box:…, the formats of region")
    symmetry: str | None = option(None, "keep the deformation mirror-symmetric about the bounding-box centre plane "
                                        "normal to this axis of the input", choices=("x", "y", "z"))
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
    alpha: float = option(4.5, "weight of the identity regulariser, the mean over all 9·m entries of (J − I)² "
                                "(the reference's definition; its value 0.5 is the paper preset's)", low=0)
    cameras: str = option("reference", "random views at the reference's distances, or framed to the mesh",
                          choices=("reference", "framed"))
    dist_max: float = option(3.5, "reference cameras: distance U(2.5, D)·half size (Geometry in Style: 3)", low=2.5)
    fov_min: float = option(30.0, "the smallest field of view drawn, degrees", low=1, high=170)
    fov_max: float = option(90.0, "the largest field of view drawn, degrees", low=1, high=170)
    elev_beta: float = option(5.0, "view elevations Beta(1, B)·60°: 5 as the reference (10° on average), "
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
                                     "ARAP solve (Geometry in Style's)", choices=PARAMETERIZATIONS)
    guidance: str = option("clip", "what guides the deformation: CLIP's terms, or score distillation from a diffusion "
                                   "model (sds, docs/diffusion.md: the CLIP terms are then off unless weighted)",
                           choices=GUIDANCES)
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
    remesh: int = option(0, "remesh the deformed mesh every N iterations and once after the last (Botsch–Kobbelt "
                            "isotropic remeshing, as RADmesh does; only inside the region, with one), the remeshed mesh becoming "
                            "the new rest shape (0: never)", low=0)
    remesh_length: str = option("1.7>1.3:10; 1.3>1:5", "target edge length of each remesh, as factors of the "
                                "source's mean edge length: RADmesh's schedule from>to:remeshes; … (a ramp per "
                                "piece, the last value held), or one factor")
    remesh_iters: int = option(2, "remeshing passes of each remesh (RADmesh's n_iters)", low=1)
    preset: str = option("cpu", "named settings under the others (the presets table of docs/options.md)", choices=tuple(PRESETS))


class _Methods:
    """What every ``DeformConfig`` does (its fields are collected below)."""

    def __post_init__(self):
        # list settings accept one value or a list (config files, the API): stored as tuples
        for f in fields(self):
            v = getattr(self, f.name)
            if _kind(f) is tuple and not isinstance(v, tuple):
                object.__setattr__(self, f.name, (v,) if isinstance(v, (str, int, float)) else tuple(v))

    def validate(self):
        """Raise ConfigError for a value of the wrong type or out of range, or settings of the chosen
        guidance and parameterisation that do not go together; return self."""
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
        if self.fov_min > self.fov_max:
            raise ConfigError(f"fov_min={self.fov_min:g} > fov_max={self.fov_max:g}: give the smaller value first")
        try:
            lengths = schedule(self.remesh_length)
        except ValueError as exc:
            raise ConfigError(f"--remesh-length {self.remesh_length}: {exc}") from None
        if min(lengths.values) <= 0:
            raise ConfigError(f"--remesh-length {self.remesh_length}: lengths are factors of the source's mean edge "
                              "length; give factors > 0")
        if self.remesh and self.symmetry:
            raise ConfigError(f"--symmetry {self.symmetry} with --remesh {self.remesh}: a remeshed mesh has no mirror "
                              "pairs to keep; drop one of them")
        for kind in (PARAMETERIZATIONS[self.param], GUIDANCES[self.guidance]):
            if kind.check is not None:
                kind.check(self)
        return self

    @property
    def target_weights(self) -> tuple[float, ...]:
        """One weight per target (text prompts, then images), summing to 1."""
        n = len(self.prompt) + len(self.image_prompt)
        w = self.prompt_weights or (1.0,) * n
        return tuple(float(x) / sum(w) for x in w)

    def to_dict(self) -> dict:
        return asdict(self)


def _collect() -> type:
    """``DeformConfig``: the run's settings, then each parameterisation's and each guidance's (in
    their registries' order), then ``preset``; a name declared twice is an error."""
    sections = [RunSettings] + [k.settings for k in (*PARAMETERIZATIONS.entries(), *GUIDANCES.entries())
                                if k.settings is not None]
    collected, owner = [], {}
    for section in sections:
        hints = typing.get_type_hints(section)
        for f in fields(section):
            if f.name in owner and _inherited(section, f.name, owner[f.name]):
                continue  # a kind whose settings extend another's shares them
            if f.name in owner:
                raise TypeError(f"setting {f.name!r} is declared by both {owner[f.name].__name__} and {section.__name__}")
            owner[f.name] = section
            collected.append((f.name, hints[f.name], dataclasses.field(default=f.default, metadata=f.metadata)))
    collected.sort(key=lambda item: item[0] == "preset")  # stable: preset last
    PARAMETERIZATIONS.settings_read = GUIDANCES.settings_read = True
    cls = dataclasses.make_dataclass("DeformConfig", collected, bases=(_Methods,), frozen=True)
    cls.__module__, cls.__doc__ = __name__, ("Everything a deformation run depends on (written to ``config.json`` "
                                             "next to the result): ``RunSettings`` and the settings of each "
                                             "registered guidance and parameterisation.")
    return cls


def _inherited(section: type, name: str, first: type) -> bool:
    """Whether ``section`` has setting ``name`` from ``first``, a class it extends."""
    return issubclass(section, first) and name in {f.name for f in fields(first)}


DeformConfig = _collect()
_FIELDS = {f.name: f for f in fields(DeformConfig)}
_HINTS = typing.get_type_hints(DeformConfig)


# --- one field: its type, range and text form ---------------------------------------------------
def _hint(f):
    hint = _HINTS[f.name]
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
    own = values.get("guidance", _FIELDS["guidance"].default)
    chosen = set(given) | (set(data) if config_file is not None else set())
    for kind in GUIDANCES.entries():  # a guidance that joins another's run does so only where the user weights it
        if kind.joins and kind.name != own:
            values.update({t.weight: 0.0 for t in kind.terms if isinstance(t.weight, str) and t.weight not in chosen})
    unknown = sorted(set(values) - set(_FIELDS))
    if unknown:
        raise ConfigError(f"unknown setting(s) {', '.join(unknown)}; known: {', '.join(sorted(_FIELDS))}")
    return DeformConfig(**values).validate()
