"""Prompt embeddings for score distillation: encoded once, kept on disk, the text encoder freed.

IF's text encoder is T5-v1.1-XXL, 4.76 B parameters (19 GB in fp32), so it is loaded on the CPU
in bfloat16, used for every prompt a run needs, and freed before the UNet runs; Stable Diffusion's
CLIP text encoder is small and runs in fp32. The embeddings are kept in a safetensors file per
prompt under ``$MIDEFORM_CACHE`` (default ``~/.cache/mideform``)``/prompts/``, keyed by the text
encoder (the model's id or folder), its revision (the Hub snapshot, or the size and time of the
folder's weights), the dtype and the prompt as given (the pipeline's ``encode_prompt`` lowercases and
strips it; the key does not, so a changed spelling is encoded again rather than guessed at).

The encoding is the pipelines' own ``encode_prompt`` (``IFPipeline`` with ``clean_caption=False``,
``StableDiffusionPipeline``), on a pipeline loaded with only its tokenizer and text encoder.
"""
from __future__ import annotations

import gc
import hashlib
import json
import os
from pathlib import Path

import torch

from .models import DiffusionError, ModelSpec
from ..hub import first_line

__all__ = ["prompt_embeddings", "cache_key", "cache_folder"]

TEXT_DTYPE = {"if1": torch.bfloat16, "sd": torch.float32}


def cache_folder() -> Path:
    return Path(os.environ.get("MIDEFORM_CACHE") or Path.home() / ".cache" / "mideform") / "prompts"


def _revision(folder: Path) -> str:
    """The Hub snapshot's hash for a cached model, else the text encoder's weights' sizes and times."""
    if folder.parent.name == "snapshots":
        return folder.name
    files = sorted((folder / "text_encoder").glob("*")) if (folder / "text_encoder").is_dir() else []
    return hashlib.sha256(json.dumps([(f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in files]).encode()).hexdigest()[:16]


def cache_key(encoder: str, revision: str, dtype: torch.dtype, prompt: str) -> str:
    return hashlib.sha256(json.dumps([encoder, revision, str(dtype), prompt]).encode()).hexdigest()


def prompt_embeddings(spec: ModelSpec, folder: Path, prompts: list[str], negative: str | None = None,
                      cache: Path | None = None) -> tuple[dict[str, torch.Tensor], torch.Tensor, dict]:
    """({prompt: (1,L,D) float32}, the negative prompt's (or the empty prompt's) (1,L,D), a report
    {"hits", "misses", "encoder", "dtype"}) for ``spec``'s text encoder in ``folder``."""
    from safetensors.torch import load_file, save_file

    cache = cache or cache_folder()
    dtype = TEXT_DTYPE["sd" if spec.kind == "sd" else "if1"]
    revision = _revision(folder)
    wanted = list(dict.fromkeys([*prompts, negative or ""]))
    path = {p: cache / f"{cache_key(spec.source, revision, dtype, p)}.safetensors" for p in wanted}
    found, missing = {}, []
    for p in wanted:
        if path[p].is_file():
            found[p] = load_file(path[p])["embedding"]
        else:
            missing.append(p)
    if missing:
        pipe = _text_pipeline(spec, folder, dtype)
        try:
            with torch.no_grad():
                for p in missing:
                    found[p] = _encode(pipe, spec, p).float().contiguous()
        finally:
            del pipe
            gc.collect()
        cache.mkdir(parents=True, exist_ok=True)
        for p in missing:
            tmp = path[p].with_suffix(f".{os.getpid()}.tmp")  # one writer's own file, then one rename
            save_file({"embedding": found[p]}, str(tmp), metadata={"prompt": p, "encoder": spec.source,
                                                                  "revision": revision, "dtype": str(dtype)})
            os.replace(tmp, path[p])
    report = {"hits": len(wanted) - len(missing), "misses": len(missing), "encoder": spec.source, "dtype": str(dtype)}
    return {p: found[p] for p in prompts}, found[negative or ""], report


def _text_pipeline(spec: ModelSpec, folder: Path, dtype):
    """The pipeline with only its tokenizer and text encoder, on the CPU."""
    from diffusers import IFPipeline, StableDiffusionPipeline

    from .score_model import quiet_diffusers, weights_variant

    quiet_diffusers()
    common = dict(safety_checker=None, feature_extractor=None, requires_safety_checker=False, unet=None,
                  dtype=dtype, variant=weights_variant(folder / "text_encoder", dtype))
    try:
        if spec.kind == "sd":
            return StableDiffusionPipeline.from_pretrained(folder, vae=None, **common)
        return IFPipeline.from_pretrained(folder, watermarker=None, **common)
    except ImportError as exc:  # T5's sentencepiece tokenizer without sentencepiece
        raise DiffusionError(f"{folder}: its tokenizer needs a package that is missing ({first_line(exc)}); "
                             "pip install 'mideform[diffusion]'") from None
    except (OSError, ValueError) as exc:
        raise DiffusionError(f"{folder}: its text encoder does not load: {first_line(exc)}") from None


def _encode(pipe, spec: ModelSpec, prompt: str) -> torch.Tensor:
    """One prompt's (1,L,D) embedding as the pipeline encodes it ("" is the unconditional one)."""
    if spec.kind == "sd":
        return pipe.encode_prompt(prompt, "cpu", 1, False)[0]
    return pipe.encode_prompt(prompt, do_classifier_free_guidance=False, device="cpu", clean_caption=False)[0]
