"""Training settings: one frozen dataclass whose fields declare their own help, range and dependencies.

Each ``TrainConfig`` field is declared once, with ``setting(...)`` (``mideform.config.option`` and
two more entries: ``needs``, the settings it depends on, and ``quiet_off``). From that declaration
come ``train_bundled.py``'s flags (``add_flags``), the checks (``TrainConfig.validate``) and the
command line that ``bundled.md`` prints for a run (``command``).

Why not ``mideform.config``'s own flag and check helpers: they read ``DeformConfig``'s type hints
and fields by name, and their flags default to None so that a preset can fill in what was not
given; taking another dataclass would change ``mideform/config.py``. ``option`` and
``ConfigError`` are reused; the few lines below do the rest for this one dataclass.
"""
from __future__ import annotations

import argparse
import typing
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from mideform.config import ConfigError, allowed_text, option, value_ok
from mideform.render.cameras import REFERENCE_ELEV_BETA
from training.captions import OBJECT_FAMILIES, combos, held_out_pool
from training.families import FAMILIES, ROUNDED, ROUNDNESS

__all__ = ["TrainConfig", "ConfigError", "MODEL_CONFIG", "setting", "add_flags", "parse_config", "command"]

MODEL_CONFIG = {
    "embed_dim": 128,
    "quick_gelu": False,
    # stride-2 3×3 convolutions in place of the 16×16 patchify layer (mideform/guidance/clip/encoders/stem.py):
    # with the plain patchify stem this ViT stayed at chance on this data within the budget
    "conv_stem": {"channels": [24, 48, 96, 192]},
    "vision_cfg": {"image_size": 128, "patch_size": 16, "width": 192, "layers": 4, "head_width": 64, "pool_type": "avg"},
    "text_cfg": {"context_length": 16, "vocab_size": 49408, "width": 96, "heads": 2, "layers": 2},
}

_REFERENCE_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
_PRIMITIVE_POOL = len(held_out_pool(combos(), FAMILIES))
_OBJECT_POOL = len(held_out_pool(combos(objects=True), OBJECT_FAMILIES))


def setting(default, help: str, *, low=None, high=None, low_open: bool = False, choices=None, needs: tuple = (),
            quiet_off: bool = False, metavar: str | None = None):
    """A ``TrainConfig`` field: ``mideform.config.option`` (help; low / high: inclusive bounds, ``low_open``:
    low itself not allowed; choices: the allowed values) and

    needs : settings that must be on (> 0) for this one to mean anything: given (not its default)
        without them it is refused; the run's command line leaves it out while they are off;
    quiet_off : the command line leaves it out when it is off (0, False);
    metavar : the flag's value in help and messages ("N" in ``--pairs N``).
    """
    f = option(default, help, low=low, high=high, low_open=low_open, choices=choices)
    return field(default=default, metadata={**f.metadata, "needs": needs, "quiet_off": quiet_off, "metavar": metavar})


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run of the bundled encoder depends on (``settings`` in its bundled.json)."""

    steps: int = setting(4000, "optimiser steps", low=1)
    batch: int = setting(96, "images per step", low=1)
    lr: float = setting(1e-3, "AdamW's peak learning rate", low=0, low_open=True)
    warmup: int = setting(150, "steps of linear learning-rate warm-up (then cosine)", low=0)
    attr_weight: float = setting(0.5, "weight of the attribute heads' loss", low=0)
    shapes: int = setting(6000, "primitive shapes to render (each training caption once when fewer)", low=0)
    views: int = setting(2, "views of each shape", low=1)
    res: int = setting(128, "render resolution in pixels", low=1)
    spp: int = setting(4, "samples per pixel", low=1)
    held_out: int = setting(24, "primitive size + modifier combinations whose captions are held out",
                            low=1, high=_PRIMITIVE_POOL)
    held_out_instances: int = setting(4, "renders of each held-out combination, each a new shape instance", low=1)
    eval_every: int = setting(500, "score the held-out captions every N steps (0: at the end only)", low=0)
    threads: int = setting(2, "torch threads", low=1)
    seed: int = setting(0, "seed of every random draw (shapes, views, held-out split, batches, initialisation)", low=0)
    camera: str = setting("framed", "camera distances: the deformation's, framed to the shape, or half and half",
                          choices=("reference", "framed", "mixed"))
    rounded: float = setting(ROUNDED, "share of boxes, cylinders, cones and pyramids drawn with rounded edges "
                                      "(0: all sharp)", low=0, high=1)
    rounded_captions: float = setting(0.0, "caption plain boxes, cylinders, cones and pyramids whose edge exponent is "
                                           "below P 'a rounded …' (0: off; the exponent runs from 4, well rounded, "
                                           "to 40, nearly sharp)", low=0, high=ROUNDNESS[1], metavar="P")
    plain_shapes: int = setting(0, "extra shapes drawn from the captions without size or modifier ('a cube', "
                                   "'a sphere', …)", low=0)
    elev_beta: float = setting(REFERENCE_ELEV_BETA, "camera elevations Beta(1, B)·60° (5: the reference's, 10° on "
                                                    "average; 2: 20°)", low=0, low_open=True)
    mild: float = setting(0.0, "share of shapes with a size or modifier drawn at a mild strength, below the usual "
                               "range (families.MILD; 0: off)", low=0, high=1, metavar="M")
    objects: int = setting(0, "object shapes to render besides the primitives (training/objects.py and spot; 0: none)",
                           low=0, quiet_off=True, metavar="N")
    held_out_objects: int = setting(0, "object size + modifier combinations whose captions are held out",
                                    low=0, high=_OBJECT_POOL, needs=("objects",), quiet_off=True)
    generic: float = setting(0.0, "weight of each image's generic caption ('a tall object') in the image→text "
                                  "target (0: off)", low=0, high=1, quiet_off=True, metavar="G")
    pairs: int = setting(0, "shapes rendered plain and with an attribute from the same cameras, for the direction "
                            "loss (training/directions.py; 0: off)", low=0, quiet_off=True, metavar="N")
    pair_mild: float = setting(0.0, "share of the primitives' pairs with the attribute at a mild strength "
                                    "(families.MILD)", low=0, high=1, needs=("pairs",), quiet_off=True, metavar="M")
    pair_mild_objects: bool = setting(False, "the objects' pairs at a mild strength too, at the --pair-mild rate "
                                             "(sizes and deformations)", needs=("pairs",))
    pair_generic: float = setting(0.0, "weight of a second direction loss: each pair's image change retrieves its "
                                       "generic text change ('an object' → 'a tall object') among the generic ones",
                                  low=0, needs=("generic", "pairs"), quiet_off=True, metavar="W")
    family_changes: int = setting(0, "also N family changes from the sphere (a sphere rendered plain and blended "
                                     "towards a cube, cylinder, cone, pyramid or capsule: families.sphere_to) among "
                                     "the pairs, whose text change is 'a sphere' → 'a cube' etc. (0: off)",
                                  low=0, needs=("pairs",), quiet_off=True, metavar="N")
    change_mild: float = setting(0.5, "share of the family changes blended only part of the way (families.CHANGE_MILD)",
                                 low=0, high=1, needs=("family_changes",), metavar="M")
    pair_batch: int = setting(16, "pairs per step", low=1, needs=("pairs",))
    direction_weight: float = setting(1.0, "weight of the direction loss", low=0, needs=("pairs",))
    direction_both: bool = setting(False, "the direction loss both ways (text change → image change too), with "
                                          "batches holding two pairs of each family (directions.direction_loss, "
                                          "pair_batch)", needs=("pairs",))
    reference_meshes: str = setting(str(_REFERENCE_MESHES), "folder of the reference meshes to score on (held out; "
                                                            "skipped when absent)")
    init: str | None = setting(None, "weights (.safetensors) to start from instead of a random initialisation; the "
                                     "bundled.json beside them is recorded as the previous stage")
    out: str = setting("mideform/weights", "folder of the weights, bundled.json, bundled.md and training_curve.png")
    cache: str | None = setting(None, "npz file to keep the rendered data set in (reused when settings match)")
    report_only: bool = setting(False, "only score the weights already in --out and write bundled.md / "
                                       "training_curve.png")

    def validate(self) -> "TrainConfig":
        """Raise ConfigError, one line naming the flag, for a value out of range or a setting given
        without one it needs; return self."""
        for f in fields(self):
            _check(f, getattr(self, f.name))
        for f in fields(self):
            off = [n for n in f.metadata["needs"] if not getattr(self, n)]
            if off and getattr(self, f.name) != f.default:
                raise ConfigError(f"{_flag(f)} needs " + " and ".join(f"{_flag(_FIELDS[n])} {_metavar(_FIELDS[n])} > 0"
                                                                       for n in off))
        if self.init is not None and not Path(self.init).is_file() and not self.report_only:
            raise ConfigError(f"--init {self.init}: no such weights file")
        return self

    def settings(self) -> dict:
        """The settings a run records in its bundled.json (all but ``out``), in declaration order."""
        return {k: v for k, v in asdict(self).items() if k != "out"}


_FIELDS = {f.name: f for f in fields(TrainConfig)}
_KINDS = typing.get_type_hints(TrainConfig)


def _kind(f) -> type:
    """bool, int, float or str (``str | None`` is str)."""
    hint = _KINDS[f.name]
    return next(a for a in typing.get_args(hint) if a is not type(None)) if typing.get_args(hint) else hint


def _flag(f) -> str:
    return f.metadata["flag"] or "--" + f.name.replace("_", "-")


def _metavar(f) -> str:
    return f.metadata["metavar"] or f.name.upper()


def _allowed(f) -> str:
    return allowed_text(f.metadata, _kind(f), quote=str)


def _check(f, v) -> None:
    if v is None and f.default is None:
        return
    if not value_ok(f.metadata, _kind(f), v):
        raise ConfigError(f"{_flag(f)} {v}: must be {_allowed(f)}")


def add_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per ``TrainConfig`` field (a bool is a switch: its default is False), help from the declaration."""
    for f in fields(TrainConfig):
        m, kind = f.metadata, _kind(f)
        kw = dict(dest=f.name, default=f.default, help=f"{m['help']} (default: {f.default})".replace("%", "%%"))
        if kind is bool:
            parser.add_argument(_flag(f), action="store_true", **kw)
        else:
            parser.add_argument(_flag(f), type=kind, choices=m["choices"],
                                metavar=None if m["choices"] else _metavar(f), **kw)


def parse_config(argv=None, description: str | None = None) -> TrainConfig:
    """The validated ``TrainConfig`` of a command line (``sys.argv[1:]`` when None); a bad value
    exits with its one-line message."""
    parser = argparse.ArgumentParser(description=description)
    add_flags(parser)
    args = parser.parse_args(argv)
    try:
        return TrainConfig(**vars(args)).validate()
    except ConfigError as exc:
        parser.exit(2, f"{exc}\n")


# where and how a run ran, not what it trained on: left out of its command line
_WHERE = ("cache", "threads", "out", "report_only", "reference_meshes")


def command(settings: dict) -> str:
    """The ``train_bundled.py`` command line of a run's recorded ``settings`` (its bundled.json's):
    every setting it recorded, in its order, but those of ``_WHERE``, the switches that are off and
    those that ``setting``'s ``needs`` and ``quiet_off`` leave out. A setting this script no longer
    has (a trial's, in an older run's record) is left out too: the line is one that this script runs."""
    flags = []
    for k, v in settings.items():
        f = _FIELDS.get(k)
        if f is None or k in _WHERE or v is None or v is False or (f.metadata["quiet_off"] and not v) \
                or any(not settings.get(n) for n in f.metadata["needs"]):
            continue
        value = (" " + " ".join(map(str, v)) if isinstance(v, (list, tuple)) else "" if v is True
                 else f" {v!r}" if isinstance(v, float) else f" {v}")
        flags.append(_flag(f) + value)
    return "python training/train_bundled.py " + " ".join(flags)
