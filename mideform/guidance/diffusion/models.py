"""Finding, checking and loading the diffusion models score distillation asks: DeepFloyd IF, Stable Diffusion.

Specs (``--diffusion``, ``--diffusion-stage2``):

    if              DeepFloyd/IF-I-XL-v1.0 (stage I, 64²); ``if:M`` / ``if:L`` / ``if:XL`` the other sizes
    if:PATH|ORG/ID  a folder, or a model in the Hugging Face cache
    sd:PATH|ORG/ID  Stable Diffusion 1.x / 2.x (latent, 512² through its VAE)

For ``--diffusion-stage2``, ``if`` is DeepFloyd/IF-II-L-v1.0 (256²), ``if:M`` IF-II-M-v1.0.

Weights come from a folder or the local Hugging Face cache only (``snapshot_download`` with
``local_files_only``, which resolves the id to its snapshot folder without the network), never
downloaded unless ``MIDEFORM_ALLOW_DOWNLOAD=1``. Before loading, the folder is checked as diffusers
itself does not: diffusers loads a Stable Diffusion folder as an ``IFPipeline`` with only a
warning, so ``model_index.json``'s ``_class_name`` and the UNet's ``in_channels`` (3 for IF stage
I, 6 for stage II, 4 for SD) and ``class_embed_type`` (stage II takes its noise level as a class)
are read here. Every refusal is a ``DiffusionError`` of one line.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..hub import ALLOW_DOWNLOAD_ENV, downloads_allowed, first_line, hub_cache_dir

OFFLOAD = ("none", "model", "sequential")  # accelerate's CPU offload of the weights: none, per model, per layer
CFG_FORMS = ("standard", "gis")  # classifier-free guidance's two forms (score_distillation.guided_noise)

__all__ = ["DiffusionError", "ModelSpec", "parse_spec", "resolve_folder", "check_folder", "KINDS", "OFFLOAD", "CFG_FORMS"]

# kind -> (pipeline class in model_index.json, the UNet's in_channels, what it is)
KINDS = {
    "if1": ("IFPipeline", 3, "DeepFloyd IF stage I"),
    "if2": ("IFSuperResolutionPipeline", 6, "DeepFloyd IF stage II"),
    "sd": ("StableDiffusionPipeline", 4, "Stable Diffusion"),
}
IF_STAGE1 = {"XL": "DeepFloyd/IF-I-XL-v1.0", "L": "DeepFloyd/IF-I-L-v1.0", "M": "DeepFloyd/IF-I-M-v1.0"}
IF_STAGE2 = {"L": "DeepFloyd/IF-II-L-v1.0", "M": "DeepFloyd/IF-II-M-v1.0"}


class DiffusionError(ValueError):
    """A diffusion model that cannot be used, in one line a user can act on."""


@dataclass(frozen=True)
class ModelSpec:
    """kind : "if1", "if2" or "sd"; source : a folder path or a Hub id; text : the spec as given."""

    kind: str
    source: str
    text: str

    @property
    def is_folder(self) -> bool:
        return Path(self.source).expanduser().is_dir() or self.source.startswith((".", "/", "~"))

    @property
    def gated(self) -> bool:
        return self.source.startswith("DeepFloyd/")


def parse_spec(text: str, stage: int = 1) -> ModelSpec:
    """``--diffusion`` (stage 1) or ``--diffusion-stage2`` (stage 2) -> ModelSpec; DiffusionError if unknown."""
    family, _, rest = text.partition(":")
    family = family.strip().lower()
    if family == "if":
        sizes = IF_STAGE1 if stage == 1 else IF_STAGE2
        key = (rest or ("XL" if stage == 1 else "L")).upper()
        if stage == 2 and key in IF_STAGE1 and key not in IF_STAGE2:
            raise DiffusionError(f"--diffusion-stage2 {text}: IF stage II comes as if (IF-II-L) or if:M")
        source = sizes.get(key, rest)  # a size, else a folder or id
        return ModelSpec("if1" if stage == 1 else "if2", source, text)
    if family == "sd" and stage == 1:
        if not rest:
            raise DiffusionError("--diffusion sd needs a model: sd:PATH or sd:ORG/NAME (e.g. sd:stable-diffusion-v1-5/"
                                 "stable-diffusion-v1-5)")
        return ModelSpec("sd", rest, text)
    choices = "if, if:M, if:L, if:PATH, sd:PATH or sd:ORG/NAME" if stage == 1 else "if, if:M or if:PATH (IF stage II)"
    flag = "--diffusion" if stage == 1 else "--diffusion-stage2"
    raise DiffusionError(f"{flag} {text}: choose {choices}")


def resolve_folder(spec: ModelSpec) -> Path:
    """The local folder of ``spec``: the folder given, or the id's snapshot in the Hugging Face
    cache (downloaded only with MIDEFORM_ALLOW_DOWNLOAD=1). DiffusionError when it is not there."""
    if spec.is_folder:
        folder = Path(spec.source).expanduser()
        if not folder.is_dir():
            raise DiffusionError(f"{spec.text}: no folder {folder}")
        return folder
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError

    cache = hub_cache_dir()
    try:
        return Path(snapshot_download(spec.source, cache_dir=cache, local_files_only=not downloads_allowed()))
    except LocalEntryNotFoundError:
        licence = (f"; accept its licence on https://huggingface.co/{spec.source} first, then "
                   f"`hf download {spec.source}`" if spec.gated else f"; `hf download {spec.source}`")
        raise DiffusionError(f"{KINDS[spec.kind][2]} {spec.source} is not in the Hugging Face cache {cache}"
                             f"{licence}, or give a folder ({ALLOW_DOWNLOAD_ENV}=1 lets mideform download it)") from None
    except Exception as exc:  # a download that was allowed and failed: its own first line
        raise DiffusionError(f"{spec.source}: {first_line(exc)}") from None


def check_folder(folder: Path, spec: ModelSpec) -> dict:
    """Refuse (DiffusionError) a folder that is not the pipeline ``spec.kind`` needs; returns the
    UNet's config."""
    want_class, want_channels, what = KINDS[spec.kind]
    index = folder / "model_index.json"
    if not index.is_file():
        raise DiffusionError(f"{folder}: not a diffusers pipeline (no model_index.json); give the folder of a {what} pipeline")
    try:
        cls = json.loads(index.read_text()).get("_class_name")
        unet = json.loads((folder / "unet" / "config.json").read_text())
    except FileNotFoundError:
        raise DiffusionError(f"{folder}: the pipeline has no unet/config.json; give a {what} pipeline") from None
    except ValueError:
        raise DiffusionError(f"{folder}: model_index.json or unet/config.json is not JSON") from None
    found = {v[0]: v[2] for v in KINDS.values()}.get(cls, cls)
    if cls != want_class:
        hint = {"sd": " (give it as sd:PATH)", "if1": " (give it as if:PATH)", "if2": " (give it as --diffusion-stage2 if:PATH)"}
        back = next((k for k, v in KINDS.items() if v[0] == cls), None)
        raise DiffusionError(f"{folder} is a {found} pipeline, not {what}{hint.get(back, '')}")
    channels = unet.get("in_channels")
    if channels != want_channels:
        raise DiffusionError(f"{folder}: its UNet takes {channels} channels; {what} takes {want_channels}")
    if spec.kind == "if2" and not unet.get("class_embed_type"):
        raise DiffusionError(f"{folder}: its UNet has no class embedding for the noise level; not {what}")
    return unet
