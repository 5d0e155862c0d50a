"""Score distillation as a run's guidance: the views, resized to a diffusion model's input, pulled
towards what it would denoise them into (``guidance.Guidance``; the term is "sds").

Per iteration and pass (``passes``: Geometry in Style takes two per render), for the views
(b,3,H,W) in [0,1]:
- optionally resized to ``guidance_res`` (bicubic, antialiased; Geometry in Style's resize_right
  cubic to 224), then scaled to [−1, 1];
- **IF stage I:** bilinear (no antialiasing) to 64²; **stage II** (``--diffusion-stage2``): bilinear
  to 256², with the 64² image upsampled to 256² and noised at s as its condition (cascaded score
  distillation); **Stable Diffusion:** bilinear to 512², then the VAE's encoder (differentiable;
  each view's encoding is recomputed in the backward pass, ``torch.utils.checkpoint``, so that one
  view's activations, about 3.5 GB in fp32 at 512², are held at a time);
- t (and s) ~ U{⌊N·t_min⌋ … ⌊N·t_max⌋} per view, t_max narrowing linearly to ``t_max_end`` over the
  run when given; the noise and timesteps come from a generator seeded by (seed, iteration, pass),
  so a resumed run draws what an uninterrupted one would;
- the term: Σ_k w_k ½‖x − sg(x − g_k)‖²/B over the prompts k (weights ``target_weights``), stage
  II's added with its weight ``stage2_weight`` (a schedule string, skipped while 0).

``--view-prompts`` appends DreamFusion's view words per view: ", overhead view" above 60° of
elevation, else ", front view" within 45° of azimuth 0 (the camera on the mesh's +z side), ", back
view" within 45° of 180°, ", side view" otherwise.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.checkpoint import checkpoint

from dataclasses import dataclass

from ...options import schedule
from ..guidance import Clock, RenderedViews
from .score_distillation import cascaded_condition, sds_gradient, sds_loss, timestep_bounds

__all__ = ["SdsGuidance", "DiffusionParts", "load_diffusion", "view_suffix", "VIEW_SUFFIXES"]

VIEW_SUFFIXES = ("", ", front view", ", side view", ", back view", ", overhead view")


def view_suffix(elevation: float, azimuth: float) -> str:
    """DreamFusion's view-dependent words for a camera (degrees)."""
    if elevation > 60.0:
        return ", overhead view"
    a = abs((azimuth + 180.0) % 360.0 - 180.0)
    return ", front view" if a <= 45.0 else ", back view" if a >= 135.0 else ", side view"


@dataclass
class DiffusionParts:
    """What ``load_diffusion`` loaded: stage1, stage2 (``ScoreModel`` or None), embeddings {text:
    (1,L,D)}, uncond (1,L,D), report (for summary.json: the prompt cache's hits and misses)."""

    stage1: object
    stage2: object
    embeddings: dict
    uncond: torch.Tensor
    report: dict


def load_diffusion(config, device: str = "cpu") -> DiffusionParts:
    """The models and prompt embeddings ``config`` asks for, checked before anything is written:
    the prompts first (stage I's text encoder, on the CPU, then freed), then the UNets (and VAE).
    DiffusionError (one line) for a model that is missing or of the wrong kind."""
    from .models import check_folder, parse_spec, resolve_folder
    from .prompt_embeddings import prompt_embeddings
    from .score_model import check_offload, load_score_model

    check_offload(config.diffusion_offload, device)
    spec1 = parse_spec(config.diffusion, 1)
    spec2 = None if config.diffusion_stage2 is None else parse_spec(config.diffusion_stage2, 2)
    folder1 = resolve_folder(spec1)
    check_folder(folder1, spec1)
    folder2 = None
    if spec2 is not None:
        folder2 = resolve_folder(spec2)
        check_folder(folder2, spec2)
    texts = [p + s for p in config.prompt for s in (VIEW_SUFFIXES if config.view_prompts else ("",))]
    embeddings, uncond, report = prompt_embeddings(spec1, folder1, texts, config.negative_prompt)
    stage1 = load_score_model(spec1, device, config.diffusion_offload, folder1)
    stage2 = None if spec2 is None else load_score_model(spec2, device, config.diffusion_offload, folder2)
    return DiffusionParts(stage1, stage2, embeddings, uncond, {"prompt_cache": report})


class SdsGuidance:
    """The score-distillation term of a run.

    Parameters
    ----------
    config : DeformConfig (prompt, target_weights, guidance_scale, cfg_form, t_min, t_max, t_max_end,
        stage2_weight, sds_clip, guidance_res, view_prompts, sds_passes, iters, seed).
    stage1 : ``score_model.ScoreModel`` (IF stage I or Stable Diffusion); stage2 : IF stage II or None.
    embeddings : {prompt text (with its view suffix, if any): (1,L,D)}, and uncond (1,L,D): the
        negative (or empty) prompt's; from ``prompt_embeddings`` with stage I's text encoder.
    device : where the models run.  report : for summary.json (the prompt cache's hits and misses).
    """

    def __init__(self, config, stage1, stage2, embeddings: dict, uncond: torch.Tensor, device=None,
                 report: dict | None = None):
        self.cfg = config
        self.report = report or {}
        self.stage1, self.stage2 = stage1, stage2
        self.device = torch.device(device or "cpu")
        self.embeddings = {k: v.to(self.device) for k, v in embeddings.items()}
        self.uncond = uncond.to(self.device)
        self.weights = config.target_weights[: len(config.prompt)]
        self.stage2_weight = schedule(config.stage2_weight)
        self.passes = int(config.sds_passes)

    def describe(self) -> dict:
        def model(m):
            return None if m is None else {"kind": m.kind, "folder": m.folder, "dtype": str(m.dtype).replace("torch.", "")}

        c = self.cfg
        return {"kind": "sds", "stage1": model(self.stage1), "stage2": model(self.stage2),
                "guidance_scale": c.guidance_scale, "cfg_form": c.cfg_form, "t_min": c.t_min, "t_max": c.t_max,
                "t_max_end": c.t_max_end, "stage2_weight": c.stage2_weight, "passes": self.passes,
                "view_prompts": c.view_prompts, "negative_prompt": c.negative_prompt, **self.report}

    def _bounds(self, model, t: int) -> tuple[int, int]:
        c = self.cfg
        hi = c.t_max if c.t_max_end is None else c.t_max + (c.t_max_end - c.t_max) * t / max(1, c.iters - 1)
        return timestep_bounds(model.num_train_timesteps, c.t_min, max(c.t_min, hi))

    def terms(self, rendered: RenderedViews, clock: Clock) -> dict[str, torch.Tensor]:
        views = rendered.views
        t_iter, k = int(views.iteration), int(rendered.pass_index)
        gen = torch.Generator().manual_seed(int(np.random.SeedSequence([self.cfg.seed, t_iter, k]).generate_state(1)[0]))
        x = rendered.renders
        if self.cfg.guidance_res:
            x = F.interpolate(x, size=(self.cfg.guidance_res,) * 2, mode="bicubic", antialias=True, align_corners=False)
        x = (x * 2.0 - 1.0).to(self.device)
        B = x.shape[0]
        suffixes = [view_suffix(c.elevation, c.azimuth) if self.cfg.view_prompts else "" for c in views.cameras]
        with clock("guidance_fwd"):
            x1 = F.interpolate(x, size=(self.stage1.size,) * 2, mode="bilinear", align_corners=False)
            z0 = self._latents(x1, gen) if self.stage1.vae is not None else x1
            total = 0.0
            w2 = self.stage2_weight(t_iter) if self.stage2 is not None else 0.0
            for prompt, w in zip(self.cfg.prompt, self.weights):
                text = torch.cat([self.embeddings[prompt + s] for s in suffixes])
                uncond = self.uncond.expand(B, -1, -1)
                total = total + w * self._stage1(z0, text, uncond, gen, t_iter)
                if w2 > 0:
                    total = total + w * w2 * self._stage2(x, x1, text, uncond, gen, t_iter)
        return {"sds": total}

    def _noise(self, like: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        return torch.randn(like.shape, generator=gen).to(like.device, torch.float32)

    def _timesteps(self, model, B: int, t_iter: int, gen: torch.Generator) -> torch.Tensor:
        lo, hi = self._bounds(model, t_iter)
        return torch.randint(lo, hi + 1, (B,), generator=gen).to(self.device)

    def _stage1(self, z0, text, uncond, gen, t_iter: int) -> torch.Tensor:
        m = self.stage1
        t = self._timesteps(m, z0.shape[0], t_iter, gen)
        noise = self._noise(z0, gen)
        g = sds_gradient(m.predict, z0.detach(), t, noise, m.alphas_cumprod, m.add_noise, text, uncond,
                         self.cfg.guidance_scale, self.cfg.cfg_form, clip=self.cfg.sds_clip)
        return sds_loss(z0, g)

    def _stage2(self, x, x1, text, uncond, gen, t_iter: int) -> torch.Tensor:
        m = self.stage2
        x0 = F.interpolate(x, size=(m.size,) * 2, mode="bilinear", align_corners=False)
        B = x0.shape[0]
        ts = self._timesteps(m, 2 * B, t_iter, gen)
        t, s = ts[:B], ts[B:]
        noise = self._noise(torch.cat([x0, x0]), gen)
        noise_s, noise_t = noise[:B], noise[B:]
        cond = cascaded_condition(x1.detach(), s, noise_s, m.add_noise, m.size)
        g = sds_gradient(m.predict, x0.detach(), t, noise_t, m.alphas_cumprod, m.add_noise, text, uncond,
                         self.cfg.guidance_scale, self.cfg.cfg_form, condition=cond, class_labels=s, clip=self.cfg.sds_clip)
        return sds_loss(x0, g)

    def _latents(self, x1: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """SD's latents of the views (B,4,h,w), one view's encoder at a time in the backward pass."""
        vae = self.stage1.vae
        down = 2 ** (len(vae.config.block_out_channels) - 1)  # 8 for Stable Diffusion's
        shape = (x1.shape[0], vae.config.latent_channels, x1.shape[2] // down, x1.shape[3] // down)
        eps = torch.randn(shape, generator=gen).to(x1.device)

        def encode(view, e):
            posterior = vae.encode(view.to(vae.dtype)).latent_dist
            return ((posterior.mean + posterior.std * e.to(vae.dtype)) * vae.config.scaling_factor).float()

        z = torch.cat([checkpoint(encode, x1[i:i + 1], eps[i:i + 1], use_reentrant=False) for i in range(x1.shape[0])])
        self.stage1.release()  # with model offload: its weights back to the CPU (in again for the backward pass)
        return z
