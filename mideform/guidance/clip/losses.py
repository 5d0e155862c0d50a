"""CLIP's three TextDeformer terms as pure torch functions (the fourth, the identity regulariser,
is the parameterisation's: ``optimize.losses``).

    w_clip·clip + w_delta·delta_clip + β·view_consistency

Embeddings are L2-normalised here (encoders return raw ones), as in the reference.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["clip_loss", "delta_clip_loss", "DELTA_EPS", "nearest_tokens", "view_consistency_loss"]


def clip_loss(image_emb: torch.Tensor, text_emb: torch.Tensor) -> torch.Tensor:
    """−mean cosine(image, prompt). image_emb : (b,d), text_emb : (d,) or (1,d) -> scalar."""
    return -F.cosine_similarity(image_emb, text_emb.reshape(1, -1), dim=-1).mean()


DELTA_EPS = 0.1  # softening of the image direction's norm in delta_clip_loss, relative to ‖E(source)‖


def delta_clip_loss(image_emb, source_emb, text_emb, base_text_emb, eps: float = DELTA_EPS) -> torch.Tensor:
    """Directional CLIP loss (StyleGAN-NADA / TextDeformer).

    −mean cos(E(render) − E(source render), E(prompt) − E(base prompt)), as in the reference:
    the raw embeddings are subtracted, then the differences normalised. The image direction d's
    norm is softened to sqrt(‖d‖² + (eps·‖E(source)‖)²). image_emb, source_emb : (b,d) (same
    cameras), text_emb, base_text_emb : (d,), or (b,d) per view (a picture target's direction
    from each view's source render) -> scalar.

    At the start (render == source) d is zero. The reference divides d by its raw norm, with no
    epsilon (``loop.py:322``; its cosine's 1e-8 is ``CosineSimilarity``'s, on unit vectors), and
    has a gradient of order 1/‖d‖: measured 3e5 at the first iteration against ~0.4 later, and Adam,
    whose second moment remembers ~1000 steps, all but stopped after it (every run moved by its
    first ~30 steps only). Softened, the gradient is at most 1/(eps·‖E(source)‖); for ‖d‖ much
    larger than that it is the cosine. The softening scales with ‖E(source)‖ so that it means the
    same for raw embeddings (norm ~12 for the bundled model) as for unit ones.
    """
    text, base = text_emb.reshape(-1, text_emb.shape[-1]), base_text_emb.reshape(-1, base_text_emb.shape[-1])
    d_img = image_emb - source_emb
    d_txt = F.normalize(text - base, dim=-1)
    soft = eps * source_emb.norm(dim=-1)
    # eps 0 is the reference's plain cosine; the floor of 1e-8 (the reference has none) keeps d = 0 finite
    cos = (d_img * d_txt).sum(-1) / torch.sqrt(d_img.square().sum(-1) + soft.square()).clamp_min(1e-8)
    return -cos.mean()


def nearest_tokens(uv: torch.Tensor, image_size: float, patch: int, stride: int, input_size: int,
                   grid: tuple[int, int], bins: str = "exact") -> torch.Tensor:
    """Each point's nearest patch centre on a token grid, as a flat row-major index.

    uv : (n,2) pixel coordinates (x right, y down) in an image of side ``image_size``; the image
    is resized to ``input_size`` for the encoder, whose token (r, c) sits on the patch of side
    ``patch`` starting at pixel (r·stride, c·stride), so its centre is at c·stride + patch/2.
    grid : (h, w) tokens. Returns (n,) int64 indices r·w + c, clamped to the grid.
    bins : "exact", the continuous position u (in the encoder's pixels) to the nearest centre,
    round((u − patch/2)/stride); or "reference", TextDeformer's: its ``get_vp_map`` truncates
    the position to a pixel index p = trunc(u − ½) (``.int()``), and ``loop.py`` then rounds
    ((p − 15.5)/8), i.e. round((p + ½ − patch/2)/stride). The two differ for points in the left
    half of a pixel, by up to one pixel (1/8 of a token at stride 8).

    The reference's index is row·25 + col after ``get_vp_map`` flips (x, y) to (row, col), so not
    transposed. Its clamp sends every pixel in (192, 224) to the last patch, so the 24th is never
    used; here each point gets its nearest patch (in either mode).
    """
    h, w = grid
    u = uv * (input_size / image_size)
    if bins == "reference":
        u = torch.trunc(u - 0.5) + 0.5
    elif bins != "exact":
        raise ValueError(f"bins={bins!r}: choose 'exact' or 'reference'")
    g = ((u - 0.5 * patch) / stride).round().long()
    col, row = g[:, 0].clamp(0, w - 1), g[:, 1].clamp(0, h - 1)
    return row * w + col


def view_consistency_loss(tokens: torch.Tensor, index: torch.Tensor, visible: torch.Tensor, pairs) -> torch.Tensor:
    """1 − the mean cosine of each vertex's tokens in two views where it is visible in both.

    tokens : (k,h,w,c) token grids of k views; index : (k,n) int64 each vertex's token in each
    view (``nearest_tokens``); visible : (k,n) bool; pairs : [(i, j), …] views to compare.
    The mean is the reference's: one mean over every (vertex, pair) entry, ``cos[cos != 0].mean()``
    (a pair that shares many vertices weighs more than one that shares few). 0 if no vertex is seen
    twice.

    Exact and small whatever the vertex count: the vertices of a pair are grouped by their token
    pair (a, b), and Σ_v cos = Σ_(a,b) count(a,b)·cos(T_i[a], T_j[b]); gathering a c-vector per vertex
    and pair instead (every vertex over 25 views) would keep several GB for the backward pass.
    """
    T = F.normalize(tokens.flatten(1, 2), dim=-1, eps=1e-6)  # (k, h·w, c), the reference's eps
    cells = T.shape[1]
    total = T.sum() * 0.0
    count = torch.zeros((), dtype=T.dtype, device=T.device)
    for i, j in pairs:
        both = visible[i] & visible[j]
        keys, counts = torch.unique((index[i] * cells + index[j])[both], return_counts=True)
        cos = (T[i, keys // cells] * T[j, keys % cells]).sum(-1)
        total = total + (counts * cos).sum()
        count = count + counts.sum()
    return (count - total) / count.clamp(min=1.0)  # 1 − mean cosine; 0 with no pair
