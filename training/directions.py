"""Directions: what a deformation's directional (ΔCLIP) loss needs from the bundled encoder.

The directional loss compares E(render) − E(source render), both from one camera, with
E(prompt) − E(base prompt), raw embeddings subtracted and then normalised
(``mideform.guidance.clip.losses.delta_clip_loss``). Contrastive training on single images teaches where
each caption's images lie, not that the change between two images points along the change between
their captions: ``benchmarks/direction_probe.py`` finds the shipped model's "a tall sphere"
direction higher for a sphere flattened to ×0.6 than for one stretched to ×1.1.

The cure is paired renders (``datasets.ShapeRenderer.render_pair``): one shape plain and with
a size or modifier, the same turn, cameras, backgrounds and noise, as a deformation compares its
render with the source's, and a loss that asks the image change to retrieve its own text change
among all the training captions' changes. Pure functions of embeddings here.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["plain_combos", "plain_index", "text_directions", "direction_logits", "direction_loss", "pair_batch",
           "direction_retrieval"]


def plain_combos(combos) -> dict:
    """{family: index in ``combos`` of its plain (family, size, modifier, caption) combo, no size and
    no modifier}: the first one, "a cube", not a later "a rounded cube"."""
    plain = {}
    for k, c in enumerate(combos):
        if c[1] is None and c[2] is None:
            plain.setdefault(c[0], k)
    return plain


def plain_index(combos) -> np.ndarray:
    """(len(combos),) int: for each (family, size, modifier, caption) combo with a size or modifier,
    the index of its family's plain combo (``plain_combos``) in ``combos``; −1 for the plain combos
    themselves and for families whose plain combo is not in the list."""
    plain = plain_combos(combos)
    return np.array([-1 if (c[1] is None and c[2] is None) else plain.get(c[0], -1) for c in combos])


def text_directions(text_emb: torch.Tensor, plain: np.ndarray):
    """(ids (k,), directions (k,d)): the unit text changes E(caption) − E(its plain caption) of the
    k combos that have a plain one, from raw text embeddings (C,d) and ``plain_index`` (C,)."""
    ids = np.flatnonzero(plain >= 0)
    d = text_emb[torch.as_tensor(ids)] - text_emb[torch.as_tensor(plain[ids])]
    return ids, F.normalize(d, dim=-1)


def direction_logits(image_change: torch.Tensor, directions: torch.Tensor) -> torch.Tensor:
    """Cosines (P,k) of raw image changes (P,d) E(attributed) − E(plain) to unit text changes (k,d)."""
    return F.normalize(image_change, dim=-1) @ directions.T


def direction_loss(image_change: torch.Tensor, directions: torch.Tensor, targets: torch.Tensor,
                   scale: torch.Tensor, both: bool = False) -> torch.Tensor:
    """At logit scale ``scale`` (a scalar): each image change (P,d) retrieves its own text change
    ``targets`` (P,) among all of ``directions`` (k,d); with ``both``, the mean of that and each
    pair's text change retrieving its own image change among the batch's (those of the same
    caption are right answers too).

    The second half is what a deformation needs: ΔCLIP follows one text change and must score the
    image change of its attribute above every other change of the shape. Image→text alone (the
    shipped model's training) still lets a flattened sphere's change score about as high on
    "a tall sphere"'s direction as a stretched one's (both move away from the plain sphere);
    batches with pairs of one family (``pair_batch``) make those the negatives."""
    logits = scale * direction_logits(image_change, directions)  # (P, k)
    i2t = F.cross_entropy(logits, targets)
    if not both:
        return i2t
    cols = logits[:, targets].T  # (P text changes, P image changes)
    same = (targets[:, None] == targets[None, :]).float()
    t2i = -(same / same.sum(1, keepdim=True) * F.log_softmax(cols, dim=1)).sum(1).mean()
    return 0.5 * (i2t + t2i)


def pair_batch(families: np.ndarray, size: int, rng: np.random.Generator) -> np.ndarray:
    """(size,) indices of pairs: half drawn at random, and for each a second pair of the same family
    (``families`` (N,): each pair's family), so that every batch holds changes of one shape that its
    text changes must tell apart."""
    half = rng.integers(len(families), size=size - size // 2)
    members = {f: np.flatnonzero(families == f) for f in np.unique(families[half])}
    mates = np.array([rng.choice(members[f]) for f in families[half[:size // 2]]], dtype=np.int64)
    return np.concatenate([half, mates])


def direction_retrieval(image_change: torch.Tensor, directions: torch.Tensor, targets: torch.Tensor) -> dict:
    """R@1 and R@5 of image changes (P,d) retrieving their text changes (positions ``targets`` (P,)
    in ``directions`` (k,d)), and the cosine to the own direction, mean over the pairs."""
    cos = direction_logits(image_change, directions)
    own = cos[torch.arange(len(targets)), targets]
    rank = (cos > own[:, None]).sum(1)
    return {"change_to_text_change_R@1": float((rank < 1).float().mean()),
            "change_to_text_change_R@5": float((rank < 5).float().mean()),
            "mean_cosine_to_own_change": float(own.mean()), "n_pairs": int(len(targets)),
            "n_directions": int(len(directions))}
