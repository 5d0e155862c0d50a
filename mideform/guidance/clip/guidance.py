"""TextDeformer's guidance: an image/text encoder's similarity, ΔCLIP and view consistency.

``ClipGuidance`` holds what does not change per step (the encoder, the targets' embeddings, the
view-consistency vertices) and turns one iteration's views into the three encoder terms
(``guidance.Guidance``):

    clip             Σₖ wₖ·(−mean cosine(E(view), targetₖ))
    delta_clip       Σₖ wₖ·ΔCLIPₖ / Σₖ wₖ over the targets with a direction
    view_consistency 1 − mean cosine of each vertex's nearest patch tokens in close views

Targets are the text prompts then the pictures, weighted by ``config.target_weights``.
"""
from __future__ import annotations

import contextlib

import numpy as np
import torch

from ..guidance import Clock, RenderedViews
from .losses import clip_loss, delta_clip_loss, nearest_tokens, view_consistency_loss
from .targets import ImageTargets

__all__ = ["ClipGuidance", "picture_batch"]


def picture_batch(images, size: int) -> torch.Tensor:
    """Pictures [(3,H,W)] resized to the encoder's input as renders are, (k,3,size,size)."""
    return torch.cat([torch.nn.functional.interpolate(im[None], size=(size, size), mode="bicubic",
                                                      antialias=True, align_corners=False) for im in images])


class ClipGuidance:
    """The encoder terms of a run.

    Parameters
    ----------
    encoder : a loaded ``Encoder`` (``mideform.guidance.clip.encoders``), moved to ``device``.
    config : DeformConfig (prompt, base_prompt, target_weights, w_delta, vc_stride, vc_max_vertices,
        delta_softening, token_grid, res, seed).
    n_verts : int, the mesh's vertex count (the view-consistency subset is drawn from it).
    picture_targets : ``ImageTargets`` (--image-prompt / --base-image) or None.
    precision : "fp32", "bf16" or "fp16", the encoder's arithmetic (autocast).
    device : torch device of every tensor.
    """

    passes = 1  # one loss and backward pass an iteration
    uses_visibility = True  # view consistency: which vertices each of its views sees

    def __init__(self, encoder, config, n_verts: int, picture_targets: ImageTargets | None = None,
                 precision: str = "fp32", device=None):
        self.cfg = cfg = config
        self.device = dev = torch.device(device or "cpu")
        self.precision = precision
        self.encoder = encoder.to(dev)
        pictures = picture_targets or ImageTargets()
        with torch.no_grad():
            texts = encoder.encode_text(list(cfg.prompt)) if cfg.prompt else None
            pics = (encoder.encode_image(picture_batch([im.to(dev) for im in pictures.images], encoder.input_size))
                    if pictures.images else None)
            self.target_embs = torch.cat([e for e in (texts, pics) if e is not None]).float()  # (k, d)
            self.base_emb = encoder.encode_text([cfg.base_prompt])[0].float() if cfg.base_prompt else None
            self.base_image_emb = (encoder.encode_image(picture_batch([pictures.base.to(dev)], encoder.input_size))[0]
                                   .float() if pictures.base is not None else None)
        self.n_text = len(cfg.prompt)
        self.weights = torch.tensor(cfg.target_weights, dtype=torch.float32, device=dev)
        # which targets have a direction for ΔCLIP: text ones with a base prompt, and every picture
        has_dir = [self.base_emb is not None] * self.n_text + [True] * (len(self.target_embs) - self.n_text)
        self._directional = [k for k, d in enumerate(has_dir) if d and cfg.target_weights[k] > 0]
        # view consistency on a fixed random subset of at most vc_max_vertices vertices
        cap = cfg.vc_max_vertices
        keep = (np.arange(n_verts) if cap == 0 or n_verts <= cap
                else np.sort(np.random.default_rng(cfg.seed).choice(n_verts, cap, replace=False)))
        self.vc_vertices = torch.from_numpy(keep).to(dev)
        self.similarities = torch.zeros(0)  # (k,) per target, the last step's mean cosine of the views to it

    @property
    def uses_source(self) -> bool:
        """Whether the terms compare with the source's views (ΔCLIP on)."""
        return bool(self._directional) and self.cfg.w_delta > 0

    def describe(self) -> dict:
        return self.encoder.describe()

    def terms(self, rendered: RenderedViews, clock: Clock) -> dict[str, torch.Tensor]:
        """{"clip", "delta_clip" (with a direction), "view_consistency" (on its iterations)}."""
        cfg, enc, views, xin, srcs = self.cfg, self.encoder, rendered.views, rendered.renders, rendered.source_renders
        use_delta = self.uses_source
        terms = {}
        sel, tokens, emb = list(views.vc_views), None, None
        with clock("guidance_fwd"):
            with self._autocast():
                if sel and cfg.vc_stride == enc.patch_size and len(sel) == len(views):
                    emb, tokens = enc.encode_image_and_tokens(xin, cfg.vc_stride, grid=cfg.token_grid)  # one pass
                if emb is None:
                    emb = enc.encode_image(xin)
                if use_delta:
                    with torch.no_grad():
                        src_emb = enc.encode_image(srcs).float()
            emb = emb.float()
            per_target = torch.stack([clip_loss(emb, t) for t in self.target_embs])  # (k,)
            self.similarities = -per_target.detach()
            terms["clip"] = (self.weights * per_target).sum()
            if use_delta:
                terms["delta_clip"] = self.directional(emb, src_emb)
        if sel:
            with clock("guidance_fwd"):  # the token pass, then each vertex's tokens and the loss
                with self._autocast():
                    tokens = (enc.patch_tokens(xin[sel], cfg.vc_stride, grid=cfg.token_grid) if tokens is None
                              else tokens[sel])
                tokens = tokens.float()
                keep = self.vc_vertices
                index, vis = [], []
                for seen_all, uv_all in rendered.visibility:
                    visible, uv = seen_all[keep], uv_all[keep]
                    index.append(nearest_tokens(uv, cfg.res, enc.patch_size, cfg.vc_stride, enc.input_size,
                                                tuple(tokens.shape[1:3]), bins=cfg.token_grid))
                    vis.append(visible)
                terms["view_consistency"] = view_consistency_loss(tokens, torch.stack(index), torch.stack(vis),
                                                                  list(views.vc_pairs))
        return terms

    def _autocast(self):
        """The encoder's arithmetic (``precision``): autocast to bf16 / fp16, or nothing for fp32."""
        if self.precision == "fp32":
            return contextlib.nullcontext()
        dtype = torch.bfloat16 if self.precision == "bf16" else torch.float16
        return torch.autocast(self.device.type, dtype=dtype)

    def directional(self, emb: torch.Tensor, src_emb: torch.Tensor) -> torch.Tensor:
        """Σ wₖ·ΔCLIPₖ / Σ wₖ over the targets with a direction. Text targets run text to text
        (from the base prompt); pictures run image to image, from ``--base-image`` or from the
        source's render in each view (a text base would measure CLIP's image-text gap instead)."""
        terms, w = [], []
        for k in self._directional:
            if k < self.n_text:
                start = self.base_emb
            else:
                start = self.base_image_emb if self.base_image_emb is not None else src_emb
            terms.append(delta_clip_loss(emb, src_emb, self.target_embs[k], start, eps=self.cfg.delta_softening))
            w.append(self.weights[k])
        w = torch.stack(w)
        return (w * torch.stack(terms)).sum() / w.sum()
