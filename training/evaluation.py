"""Scores of a bundled-architecture encoder: caption retrieval on the held-out sets, and direction retrieval.

The evaluation sets of a run follow from its settings alone (fixed seeds, new shape instances), so
that ``--report-only`` renders the same ones again from a ``bundled.json``: captions held out, seen
captions on new shapes, and with objects the same two for the object families, the held-out
parameter ranges (``objects.BANDS``) and the generic captions ('a tall object') of the seen objects'
images. Settings are the recorded dict, read with defaults for weights trained before a setting existed.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from mideform.guidance.clip.encoders.clip import ClipEncoder
from mideform.render.cameras import REFERENCE_ELEV_BETA
from training.batch import to_batch
from training.captions import OBJECT_FAMILIES, generic_caption, split_combos
from training.datasets import make_images, make_pairs
from training.directions import direction_retrieval, plain_index, text_directions

__all__ = ["rank_recall", "retrieval", "splits", "eval_captions", "eval_sets", "direction_eval", "direction_scores"]


def rank_recall(sim: torch.Tensor, labels: torch.Tensor, n_captions: int) -> dict:
    """R@1 and R@5 of a similarity matrix ``sim`` (images, captions) whose image i shows caption
    ``labels[i]`` (labels (images,) long), mean over the queries: image→text, whether an image's
    caption is among the k captions scored highest for it (a tie counts for it); text→image, for
    each caption that some image shows, whether one of its images is among the k images scored
    highest for it. Also the counts ``n_images`` and ``n_captions``."""
    rank_i2t = (sim > sim[torch.arange(len(labels)), labels][:, None]).sum(1)  # 0 = best
    out = {"image_to_text_R@1": float((rank_i2t < 1).float().mean()), "image_to_text_R@5": float((rank_i2t < 5).float().mean())}
    r1 = r5 = 0.0
    for c in range(n_captions):
        order = torch.argsort(sim[:, c], descending=True)
        hits = (labels[order] == c).nonzero()
        if len(hits) == 0:
            continue
        first = int(hits[0])
        r1, r5 = r1 + (first < 1), r5 + (first < 5)
    n = len(set(labels.tolist()))
    out.update({"text_to_image_R@1": r1 / n, "text_to_image_R@5": r5 / n,
                "n_images": int(len(labels)), "n_captions": n_captions})
    return out


def _embed_images(enc: ClipEncoder, imgs: np.ndarray) -> torch.Tensor:
    """Raw image embeddings (N,d) of images (N,S,S,3) uint8, 256 at a time."""
    return torch.cat([enc.encode_image(to_batch(imgs[i:i + 256])) for i in range(0, len(imgs), 256)])


def retrieval(enc: ClipEncoder, imgs, labels, captions) -> dict:
    """``rank_recall`` of images (N,S,S,3) uint8 showing ``captions[labels]`` (labels (N,)) against all ``captions``."""
    with torch.no_grad():
        img = F.normalize(_embed_images(enc, imgs), dim=-1)
        txt = F.normalize(enc.encode_text(captions), dim=-1)
    return rank_recall(img @ txt.T, torch.as_tensor(labels), len(captions))


def splits(settings: dict) -> dict:
    """{split name: (combos, [(seed, band), …] one per rendering of each combo)} of a run's evaluation
    sets, and "generic_captions" → None (it re-labels the seen objects' images)."""
    rc = settings.get("rounded_captions", 0.0)  # weights trained before "a rounded cube"
    objects = bool(settings.get("objects", 0))  # weights trained before objects
    train_c, held_c = split_combos(settings["held_out"], settings["seed"], rc, settings.get("held_out_objects", 0),
                                   objects)
    seed, reps = settings["seed"], settings["held_out_instances"]
    prim = lambda cs: [c for c in cs if c[0] not in OBJECT_FAMILIES]  # noqa: E731
    obj = lambda cs: [c for c in cs if c[0] in OBJECT_FAMILIES]  # noqa: E731
    out = {"held_out_captions": (prim(held_c), [(seed + 2 + r, "train") for r in range(reps)]),
           "seen_captions_new_shapes": (prim(train_c), [(seed + 1, "train")])}
    if objects:
        out.update({"held_out_object_captions": (obj(held_c), [(seed + 102 + r, "train") for r in range(reps)]),
                    "seen_object_captions_new_shapes": (obj(train_c), [(seed + 101, "train")]),
                    "held_out_parameter_ranges": (obj(train_c), [(seed + 201, "held")])})
        if settings.get("generic"):
            out["generic_captions"] = None
    return out


def _generic_labels(combos_):
    """(labels (len(combos_),), captions): each combo's generic caption, by index."""
    caps = list(dict.fromkeys(generic_caption(c[1], c[2]) for c in combos_))
    return np.array([caps.index(generic_caption(c[1], c[2])) for c in combos_]), caps


def eval_captions(settings: dict) -> dict:
    """{split name: its captions}, without rendering."""
    out, splits_ = {}, splits(settings)
    for name, split in splits_.items():
        if split is None:
            out[name] = _generic_labels(splits_["seen_object_captions_new_shapes"][0])[1]
        else:
            out[name] = [c[3] for c in split[0]]
    return out


def eval_sets(settings: dict) -> dict:
    """{split: (images (N,res,res,3) uint8, labels (N,), captions)}: the evaluation renders of a run
    with these settings, one view of each shape (``datasets.shape_set`` caches them)."""
    rc = settings.get("rounded_captions", 0.0)
    eb = settings.get("elev_beta", REFERENCE_ELEV_BETA)  # weights trained before the elevations could change
    mild = settings.get("mild", 0.0)  # weights trained before attributes could be mild
    rounded = settings.get("rounded", 0.0)  # weights trained before edges could be rounded
    args = (settings["res"], settings["spp"])
    out, splits_ = {}, splits(settings)
    for name, split in splits_.items():
        if split is None:
            imgs, lab, _ = out["seen_object_captions_new_shapes"]
            gl, caps = _generic_labels(splits_["seen_object_captions_new_shapes"][0])
            out[name] = (imgs, gl[lab], caps)
            continue
        cs, renders = split
        parts = [make_images(cs, 0, 1, *args, sd, f"render eval ({name.replace('_', ' ')}) {i + 1}", settings["camera"],
                             rounded, rc, elev_beta=eb, mild=mild, band=band) for i, (sd, band) in enumerate(renders)]
        out[name] = (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]), [c[3] for c in cs])
    return out


def direction_eval(settings: dict):
    """(plain images, attributed images, labels into the training combos, training combos): one pair
    per training combo that has a plain one, new instances (seed + 301), one view each."""
    train_c, _ = split_combos(settings["held_out"], settings["seed"], settings.get("rounded_captions", 0.0),
                              settings.get("held_out_objects", 0), bool(settings.get("objects", 0)))
    plain, attributed, labels = make_pairs(train_c, 0, 1, settings["res"], settings["spp"], settings["seed"] + 301,
                                           "render eval (direction pairs)", settings["camera"])
    return plain, attributed, labels, train_c


def direction_scores(enc: ClipEncoder, plain, attributed, labels, combos) -> dict:
    """``directions.direction_retrieval`` of the pairs' image changes among all the combos' text changes."""
    with torch.no_grad():
        change = _embed_images(enc, attributed) - _embed_images(enc, plain)
        ids, dirs = text_directions(enc.encode_text([c[3] for c in combos]), plain_index(combos))
    pos = {int(k): i for i, k in enumerate(ids)}
    return direction_retrieval(change, dirs, torch.tensor([pos[int(k)] for k in labels]))
