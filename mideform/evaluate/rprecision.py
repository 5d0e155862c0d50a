"""CLIP R-precision (CLIP-Mesh / Dream Fields): can an encoder tell which prompt a result was made for?

For each result, render a fixed set of views; for each view, rank the set's prompts by cosine
similarity with the view's image embedding; top-k precision is the fraction of (result, view)
pairs whose own prompt is among the k best. The evaluation encoder is chosen separately from the
one that optimised (the paper evaluates with ViT-L/14).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as tF

from ..render.cameras import Camera, with_key_light
from ..render.colour import linear_to_srgb
from ..render.renderer import BACKGROUND_SIZE, Renderer

__all__ = ["EVAL_VIEWS", "eval_embeddings", "r_precision"]

EVAL_VIEWS = tuple(with_key_light(Camera(15.0, az, 3.2, 45.0)) for az in (0.0, 90.0, 180.0, 270.0))
_BACKGROUND = np.full(BACKGROUND_SIZE + (3,), 0.5, np.float32)


def eval_embeddings(V, F, encoder, views=EVAL_VIEWS, spp: int = 16) -> torch.Tensor:
    """Normalised image embeddings (k,d) of a mesh (unit frame) from fixed views, grey background."""
    r = Renderer(V, F, res=encoder.input_size, spp=spp)
    Vt = torch.as_tensor(np.asarray(V), dtype=torch.float32)
    with torch.no_grad():
        imgs = torch.stack([r.render(Vt, c, _BACKGROUND, seed=i) for i, c in enumerate(views)])
        emb = encoder.encode_image(linear_to_srgb(imgs.permute(0, 3, 1, 2)))
    return tF.normalize(emb, dim=-1)


def r_precision(embeddings: list[torch.Tensor], prompt_of: list[str], prompts: list[str], encoder, k=(1, 5)) -> dict:
    """Top-k retrieval precision of each result's prompt among ``prompts``.

    embeddings : per result, (views, d) normalised image embeddings; prompt_of : each result's prompt.
    Returns {"top1": float, "top5": float, "per_result_top1": [float, …]} (k capped at len(prompts)).
    """
    with torch.no_grad():
        txt = tF.normalize(encoder.encode_text(list(prompts)), dim=-1)
    index = {p: i for i, p in enumerate(prompts)}
    out, per = {}, []
    ranks_all = []
    for emb, p in zip(embeddings, prompt_of):
        sim = emb @ txt.T  # (views, prompts)
        rank = (sim > sim[:, index[p]][:, None]).sum(1)  # 0 = best
        ranks_all.append(rank)
        per.append(float((rank < 1).float().mean()))
    ranks = torch.cat(ranks_all) if ranks_all else torch.zeros(0)
    for kk in k:
        out[f"top{kk}"] = float((ranks < min(kk, len(prompts))).float().mean()) if len(ranks) else float("nan")
    out["per_result_top1"] = per
    return out
