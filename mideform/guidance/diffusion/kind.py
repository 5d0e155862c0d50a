"""Score distillation as a run names it (``--guidance sds``): its settings and their checks, its loss
term, its errors, and how a run loads the diffusion models and builds ``SdsGuidance``."""
from __future__ import annotations

from dataclasses import dataclass

from ...options import ConfigError, option
from ..guidance import GuidanceKind, LossTerm, register_guidance
from .models import CFG_FORMS, OFFLOAD, DiffusionError, parse_spec
from ...options import schedule

__all__ = ["SdsSettings", "SDS"]


@dataclass(frozen=True)
class SdsSettings:
    """The settings of score distillation (fields of ``DeformConfig``)."""

    diffusion: str = option("if", "score distillation's model: if (DeepFloyd IF-I-XL), if:M, if:L, if:PATH, sd:PATH or "
                                  "sd:ORG/NAME (Stable Diffusion 1.x/2.x)")
    diffusion_stage2: str | None = option(None, "IF stage II for cascaded score distillation: if (IF-II-L), if:M or "
                                                "if:PATH (none: stage I alone)")
    diffusion_offload: str = option("none", "accelerate's CPU offload of the diffusion weights on CUDA: per model, or "
                                            "per layer (sequential)", choices=OFFLOAD)
    w_sds: float = option(1.0, "weight of the score-distillation loss", low=0)
    guidance_scale: float = option(100.0, "classifier-free guidance scale s", low=0)
    cfg_form: str = option("standard", "classifier-free guidance: ε∅ + s·(εy − ε∅) (standard), or εy + s·(εy − ε∅) "
                                       "(gis, Geometry in Style's)", choices=CFG_FORMS)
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


TERMS = (LossTerm("sds", "w_sds", "score distillation: ½‖x − sg(x − g)‖²/B over the prompts (and IF stage II)"),)


def check(cfg) -> None:
    """Score distillation's settings that only make sense together (ConfigError, one line)."""
    if cfg.image_prompt:
        raise ConfigError("--image-prompt: score distillation is guided by text; use --guidance clip for pictures")
    if cfg.t_min > cfg.t_max:
        raise ConfigError(f"t_min={cfg.t_min:g} > t_max={cfg.t_max:g}: give the smaller value first")
    try:
        first = parse_spec(cfg.diffusion, 1)
        if cfg.diffusion_stage2 is not None:
            parse_spec(cfg.diffusion_stage2, 2)
            if first.kind != "if1":
                raise ConfigError(f"--diffusion-stage2 cascades DeepFloyd IF; --diffusion {cfg.diffusion} is not IF stage I")
        schedule(cfg.stage2_weight)
    except (DiffusionError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


def prepare(cfg, device: str, given: dict):
    from .guidance import load_diffusion

    return load_diffusion(cfg, device)


def build(parts, cfg, n_verts: int, device: str, precision: str):
    from .guidance import SdsGuidance

    return SdsGuidance(cfg, parts.stage1, parts.stage2, parts.embeddings, parts.uncond, device, parts.report)


SDS = register_guidance(GuidanceKind(
    name="sds", help="score distillation from a diffusion model (docs/diffusion.md)", terms=TERMS, prepare=prepare,
    build=build, settings=SdsSettings, check=check, errors=lambda: (DiffusionError,)))
