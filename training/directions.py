"""Directions: what a deformation's directional (ΔCLIP) loss needs from the bundled encoder.

The directional loss compares E(render) − E(source render), both from one camera, with
E(prompt) − E(base prompt), raw embeddings subtracted and then normalised
(``mideform.guidance.losses.delta_clip_loss``). Contrastive training on single images teaches where
each caption's images lie, not that the change between two images points along the change between
their captions: ``benchmarks/direction_probe.py`` finds the shipped model's "a tall sphere"
direction higher for a sphere flattened to ×0.6 than for one stretched to ×1.1.

The cure is paired renders (``train_bundled.ShapeRenderer.render_pair``): one shape plain and with
a size or modifier, the same turn, cameras, backgrounds and noise, as a deformation compares its
render with the source's, and a loss that asks the image change to retrieve its own text change
among all the training captions' changes. Pure functions of embeddings here.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["plain_combos", "plain_index", "text_directions", "direction_logits", "direction_loss", "hand_loss", "hold_off_loss", "opposite_loss", "contrast_loss", "contrast_image_loss", "growth_loss", "pair_batch",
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


def text_directions(text_emb: torch.Tensor, plain: np.ndarray, fixed_plain: bool = False):
    """(ids (k,), directions (k,d)): the unit text changes E(caption) − E(its plain caption) of the
    k combos that have a plain one, from raw text embeddings (C,d) and ``plain_index`` (C,).
    ``fixed_plain``: the plain captions' embeddings detached, so that a loss on the directions moves
    the attributed captions only (a plain caption, "a vase", is shared by all of its noun's changes)."""
    ids = np.flatnonzero(plain >= 0)
    base = text_emb[torch.as_tensor(plain[ids])]
    d = text_emb[torch.as_tensor(ids)] - (base.detach() if fixed_plain else base)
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


def hand_loss(mirrored_change: torch.Tensor, directions: torch.Tensor, targets: torch.Tensor,
              keep: torch.Tensor | None = None, fixed_text: bool = False,
              own_change: torch.Tensor | None = None) -> torch.Tensor:
    """Mean cosine of mirrored image changes (P,d) to their own unit text changes (rows ``targets``
    (P,) of ``directions`` (k,d)); minimised, it points them against it. Where ``keep`` (P,) bool
    is set (a change a mirror does not reverse, a stretch), the cosine's sign is turned, so that
    that mirrored change is held on its own direction instead.

    A twist's mirror image is the other hand's twist. A model that scores both hands alike (its
    training mirrors half the images) has a cosine even in the twist angle, so at 0°, where every
    run starts, a twist has no slope and the directional loss no consistent pull. Asking the
    mirrored pair's change to point the other way makes the image change linear in the signed
    angle: "twisted" then means the hand every training twist has.

    ``fixed_text``: the text changes are detached, so that the loss moves the image tower only (left
    free, it also turns the text changes, and with them the captions that share their words; neither
    kept "a flat vase" in stage 10's trials: ``benchmarks/results/objects_directions.md``).

    ``own_change`` (P,d): the same pairs unmirrored; the loss is then half the difference of the two
    means, the mirrored cosine's minus the own one's, so that it raises the trained hand's cosine as
    much as it lowers the other hand's (alone, the mirrored term can be met by the other hand only:
    stage 11's probe scored −15° at −0.07 and +15° at +0.02)."""
    dirs = directions.detach() if fixed_text else directions
    rows = torch.arange(len(targets))
    cos = direction_logits(mirrored_change, dirs)[rows, targets]
    mirrored = (cos if keep is None else torch.where(keep, -cos, cos)).mean()
    if own_change is None:
        return mirrored
    return 0.5 * (mirrored - direction_logits(own_change, dirs)[rows, targets].mean())


def hold_off_loss(image_change: torch.Tensor, directions: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
    """Mean squared cosine of image changes (P,d) to directions they must not move along (rows ``rows``
    (P,) of ``directions`` (k,d)): 0 when each change is orthogonal to its row, whatever its sign.

    What it is for: a stretch's change scored higher on "a twisted chair"'s direction than a twist's
    did (stage 12 of ``benchmarks/results/objects_directions.md``: 0.125 against −0.015 on chair1), so
    a run asked for a twist bought the score by stretching. The direction loss only asks each change
    to score highest on its own direction; this asks a stretch to score nothing on the twist's, in
    either sign (a stretch pointed against "twisted" would make twisted runs flatten instead)."""
    cos = direction_logits(image_change, directions)[torch.arange(len(rows)), rows]
    return cos.pow(2).mean()


def opposite_loss(directions: torch.Tensor, first: torch.Tensor, second: torch.Tensor, margin: float) -> torch.Tensor:
    """Mean squared hinge max(0, cos + ``margin``) of the text changes (rows ``first`` and ``second``
    (Q,) of unit ``directions`` (k,d)) of opposite sizes of one noun, "a tall vase" and "a flat
    vase" from "a vase": 0 once each pair's cosine is at most −``margin``.

    What it is for: the shipped model's "a flat vase" text change has a cosine of +0.18 with "a tall
    vase"'s (+0.27 for the sphere), so a stretch scores on "flat" through its large score on
    "tall", and vase1 stretched ×1.1 scored +0.029 on "a flat vase"'s direction, as much as ×0.9
    (+0.030): a run asked to flatten starts by going either way. With that shared part taken out
    (the flat change made orthogonal to the tall one) the same renders score +0.082 and −0.022 (stage
    14 of ``benchmarks/results/objects_directions.md``). A text change depends on no mesh, so what
    this loss teaches carries over to meshes the model never saw, unlike a loss on training renders."""
    cos = (directions[first] * directions[second]).sum(-1)
    return F.relu(cos + margin).pow(2).mean()


def contrast_loss(first_change: torch.Tensor, second_change: torch.Tensor, first_dirs: torch.Tensor,
                  second_dirs: torch.Tensor | None, scale: torch.Tensor) -> torch.Tensor:
    """Two changes of one shape from the same cameras, E(first) − E(plain) and E(second) − E(plain)
    (P,d) each, and their unit text changes (P,d) each: each text change must score its own image
    change above the other one (a two-way cross-entropy at logit scale ``scale``, a scalar), mean
    over both text changes. 0 only in the limit; log 2 when the two changes score alike.
    ``second_dirs`` None: the second change has no text (a warp no caption names), and only the
    first text change is scored.

    What it is for: the direction loss compares a change with other shapes' changes, so a shape's
    own flattening may still score high on its twist's direction as long as the flattening scores
    higher on "flat". A run asked for a twist compares neither: it moves one mesh whichever way the
    twist's direction rewards most, and chair1 flattened ×0.8 scored +0.051 on "a twisted chair"
    against +0.042 for a 30° twist (stage 14b of ``benchmarks/results/objects_directions.md``).
    Here the alternative is the same instance, seen from the same cameras, changed the other way."""
    def cos(change, dirs):
        return (F.normalize(change, dim=-1) * dirs).sum(-1)

    own = torch.stack([cos(first_change, first_dirs), cos(second_change, first_dirs)], 1)
    zero = torch.zeros(len(own), dtype=torch.long)
    if second_dirs is None:
        return F.cross_entropy(scale * own, zero)
    other = torch.stack([cos(second_change, second_dirs), cos(first_change, second_dirs)], 1)
    return 0.5 * (F.cross_entropy(scale * own, zero) + F.cross_entropy(scale * other, zero))


def contrast_image_loss(plain: torch.Tensor, first: torch.Tensor, second: torch.Tensor, first_text: torch.Tensor,
                        second_text: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """``contrast_loss`` for the images themselves: unit image embeddings (P,d) of one object plain,
    changed one way (``first``) and the other (``second``), and the unit text embeddings (P,d) of
    the two changed captions; each caption must pick its own image among the three (a three-way
    cross-entropy at logit scale ``scale``), mean over both captions.

    What it is for: a run's cosine loss pays for the prompt's own score, not the change's, and the
    shipped model's "a twisted chair" scored chair1 flattened ×0.8 0.034 higher than the plain
    chair, a 30° twist 0.011 higher (stage 15 of ``benchmarks/results/objects_directions.md``)."""
    imgs = torch.stack([first, second, plain], 1)  # (P, 3, d)
    own = scale * torch.einsum("pkd,pd->pk", imgs, first_text)  # first caption: first, second, plain
    other = scale * torch.einsum("pkd,pd->pk", imgs[:, [1, 0, 2]], second_text)
    zero = torch.zeros(len(plain), dtype=torch.long)
    return 0.5 * (F.cross_entropy(own, zero) + F.cross_entropy(other, zero))


def growth_loss(growth_change: torch.Tensor, attribute_change: torch.Tensor) -> torch.Tensor:
    """Mean squared norm of the image changes (G,d) of shapes grown in their framed views (the same
    views show the grown shape as before and its source smaller), over that of attribute pairs'
    changes (P,d), which are held fixed (detached): 0 when growing changes no embedding.

    A run may grow its whole mesh instead of changing its proportions; where that change has a
    direction of its own, it takes a share of every attribute's directional score ("a flat vase"
    runs that grew taller, "a twisted chair" runs that grew instead of twisting: stage 10 of
    ``benchmarks/results/objects_directions.md``). The ratio keeps the loss free of the embedding's scale."""
    return growth_change.pow(2).sum(-1).mean() / attribute_change.detach().pow(2).sum(-1).mean().clamp_min(1e-12)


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
