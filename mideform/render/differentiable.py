"""``render_views``: a batch of views of a deforming mesh as one differentiable torch op.

    images = render_views(renderer, V, cameras, backgrounds, seeds)      # (b,H,W,3)
    loss(images).backward()                                              # V.grad: Σ_views adjoint

Forward puts V in the scene once and renders every view without gradients. Backward runs
Mitsuba's adjoint once per view, with the same seeds, summing the vertex gradients in Dr.Jit
(``Renderer.backward_current``), and reads them once.
Rendering is deferred this way because Mitsuba's backward pass re-renders the *current* scene:
a view's gradient must be taken with that view's camera and background set, after the losses,
which need all views at once, have given the image gradients.
"""
from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch

from .cameras import Camera

__all__ = ["render_views"]


def render_views(renderer, V: torch.Tensor, cameras: Sequence[Camera], backgrounds: Sequence[np.ndarray | None],
                 seeds: Sequence[int], times: dict | None = None, silhouette_weights=None) -> torch.Tensor:
    """Render V from each camera; differentiable in V through Mitsuba's adjoint.

    renderer : a ``Renderer`` of this mesh; V : (n,3) float tensor; cameras, backgrounds, seeds :
    one per view (background (h,w,3) or None to keep the scene's). Returns (b,res,res,3) float32
    linear RGB on V's device. times : optional dict; the forward and backward seconds are added
    to ``times["render_fwd"]`` and ``times["render_bwd"]``. silhouette_weights : None, or per view
    the weight of its silhouette derivative (``Renderer.backward_current``).
    """
    if not (len(cameras) == len(backgrounds) == len(seeds)):
        raise ValueError(f"{len(cameras)} cameras, {len(backgrounds)} backgrounds, {len(seeds)} seeds: need one each per view")
    return _RenderViews.apply(V, renderer, tuple(cameras), tuple(backgrounds), tuple(int(s) for s in seeds), times,
                              silhouette_weights)


class _RenderViews(torch.autograd.Function):
    @staticmethod
    def forward(ctx, V, renderer, cameras, backgrounds, seeds, times, silhouette_weights):
        t0 = time.perf_counter()
        Vd = V.detach()
        renderer.set_positions(Vd)  # once for every view, and for the adjoint below
        images = torch.stack([renderer.render_current(c, bg, seed=s) for c, bg, s in zip(cameras, backgrounds, seeds)])
        ctx.renderer, ctx.views, ctx.times = renderer, list(zip(cameras, backgrounds, seeds)), times
        ctx.silhouette_weights = silhouette_weights
        ctx.save_for_backward(Vd)
        _add(times, "render_fwd", t0)
        return images.to(V.device)

    @staticmethod
    def backward(ctx, grad_images):
        t0 = time.perf_counter()
        (Vd,) = ctx.saved_tensors
        ctx.renderer.set_positions(Vd)  # a no-op unless other positions were rendered in between
        grad_V = ctx.renderer.backward_current(ctx.views, grad_images, ctx.silhouette_weights)
        _add(ctx.times, "render_bwd", t0)
        return grad_V.to(dtype=Vd.dtype, device=Vd.device), None, None, None, None, None, None


def _add(times: dict | None, stage: str, since: float) -> None:
    if times is not None:
        times[stage] = times.get(stage, 0.0) + time.perf_counter() - since
