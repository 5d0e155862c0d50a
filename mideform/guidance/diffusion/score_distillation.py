"""Score distillation's gradient, as pure functions of given inputs (DreamFusion; Geometry in Style's cascade).

For an image (or latent) x₀ (B,C,H,W), a timestep t (B,) and noise ε (B,C,H,W):

    x_t = √ᾱ_t x₀ + √(1 − ᾱ_t) ε                       (the scheduler's ``add_noise``)
    ε̂   = CFG(ε_θ(x_t, t, y), ε_θ(x_t, t, ∅), s)
    g   = w(t)·(ε̂ − ε),   w(t) = 1 − ᾱ_t              (``nan_to_num``, optionally clipped)
    L   = ½ ‖x₀ − sg(x₀ − g)‖² / B                     (so ∂L/∂x₀ = g / B; no gradient through ε_θ)

CFG has two forms (``CFG_FORMS``):
- "standard": ε̂ = ε_∅ + s·(ε_y − ε_∅), classifier-free guidance as diffusers' pipelines and
  DreamFusion apply it;
- "gis": ε̂ = ε_y + s·(ε_y − ε_∅), as Geometry in Style's ``csd.py`` writes it (s + 1 in the usual
  form's terms: scale 100 there is 101 here).

Cascaded score distillation (Geometry in Style, stage II of DeepFloyd IF): the 256² image x₀ is
noised at t, and the 64² image z₀, upsampled bilinearly to 256², at a second timestep s; the UNet
takes the two stacked on the channels, with s as its class labels, and the gradient is taken
against the noise of x₀ only (the upsampled image is a condition, not optimised through).

The UNet's output may carry more channels than x₀ (IF predicts the variance too): the first C are
the noise. Everything here runs under ``torch.no_grad`` except the loss.
"""
from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F

from .models import CFG_FORMS

__all__ = ["CFG_FORMS", "guided_noise", "timestep_bounds", "sds_gradient", "cascaded_condition", "sds_loss"]



def guided_noise(eps_text: torch.Tensor, eps_uncond: torch.Tensor, scale: float, form: str = "standard") -> torch.Tensor:
    """Classifier-free guidance of the two predictions (each (B,C,H,W)) in ``form`` (module docstring)."""
    if form == "standard":
        return eps_uncond + scale * (eps_text - eps_uncond)
    if form == "gis":
        return eps_text + scale * (eps_text - eps_uncond)
    raise ValueError(f"cfg form {form!r}: choose one of {', '.join(CFG_FORMS)}")


def timestep_bounds(num_train_timesteps: int, t_min: float, t_max: float) -> tuple[int, int]:
    """The timesteps drawn from, inclusive: (int(N·t_min), int(N·t_max)), as Geometry in Style's
    ``set_min_max_steps`` (fractions of the scheduler's training steps)."""
    if not 0.0 <= t_min <= t_max <= 1.0:
        raise ValueError(f"t_min={t_min}, t_max={t_max}: need 0 <= t_min <= t_max <= 1")
    hi = min(int(num_train_timesteps * t_max), num_train_timesteps - 1)
    return min(int(num_train_timesteps * t_min), hi), hi


@torch.no_grad()
def cascaded_condition(z0: torch.Tensor, s: torch.Tensor, noise_s: torch.Tensor, add_noise: Callable,
                       size: int) -> torch.Tensor:
    """Stage II's condition: the low-resolution image z₀ (B,3,h,w) upsampled bilinearly to ``size``²
    and noised at s (B,) with ``noise_s`` (B,3,size,size)."""
    up = F.interpolate(z0, (size, size), mode="bilinear", align_corners=False)
    return add_noise(up, noise_s, s)


@torch.no_grad()
def sds_gradient(predict: Callable, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor, alphas_cumprod: torch.Tensor,
                 add_noise: Callable, text: torch.Tensor, uncond: torch.Tensor, scale: float, form: str = "standard",
                 condition: torch.Tensor | None = None, class_labels: torch.Tensor | None = None,
                 clip: float | None = None) -> torch.Tensor:
    """g = w(t)·(ε̂ − ε) for x₀ (B,C,H,W) at timesteps t (B,) int64 with noise ε (B,C,H,W).

    predict : (model_input (2B,C',H,W), t (2B,), embeddings (2B,L,D), class_labels (2B,) or None)
        -> (2B,≥C,H,W), the UNet's noise prediction.
    alphas_cumprod : (N,) the scheduler's ᾱ; add_noise : the scheduler's ``add_noise``.
    text, uncond : (B,L,D) the prompt's and the negative (or empty) prompt's embeddings.
    condition : (B,C₂,H,W) channels stacked after x_t (the cascade's noised low-resolution image).
    class_labels : (B,) the cascade's s.  clip : clamp g to ±clip (None: no clamp).
    Returns g (B,C,H,W), finite (``nan_to_num``).
    """
    x_t = add_noise(x0, noise, t)
    if condition is not None:
        x_t = torch.cat([x_t, condition.to(x_t.dtype)], dim=1)
    labels = None if class_labels is None else torch.cat([class_labels] * 2)
    eps = predict(torch.cat([x_t] * 2), torch.cat([t] * 2), torch.cat([text, uncond]), labels)
    C = x0.shape[1]
    eps_text, eps_uncond = eps.float()[:, :C].chunk(2)
    eps_hat = guided_noise(eps_text, eps_uncond, scale, form)
    w = (1.0 - alphas_cumprod.to(x0.device)[t]).view(-1, 1, 1, 1).float()
    g = torch.nan_to_num(w * (eps_hat - noise.float()))
    if clip is not None:
        g = g.clamp(-clip, clip)
    return g.to(x0.dtype)


def sds_loss(x0: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
    """½‖x₀ − sg(x₀ − g)‖² / B, whose gradient in x₀ (B,…) is g / B."""
    target = (x0 - grad).detach()
    return 0.5 * F.mse_loss(x0, target, reduction="sum") / x0.shape[0]
