"""Train mideform's bundled text–image ViT on renders of procedural shapes.

    python training/train_bundled.py [--steps 4000] [--shapes 6000] [--out mideform/weights]

The shipped weights come from two runs (``bundled.md`` lists both commands): 4,000 steps on shapes
with sharp edges only (``--rounded 0``), then 600 steps from those weights (``--init``) on shapes of
which two thirds of the flat-faced ones have rounded edges. The first model alone scored rounded
boxes *below* the sphere for "a cube", so "a cube" could not pull a sphere towards one gradually.
``--rounded-captions``, ``--plain-shapes``, ``--elev-beta`` and ``--mild`` (off by default) were
tried as a third stage (``--mild`` also as a single run from scratch) and not shipped: sphere →
"a cube" got worse with each (``benchmarks/results/cube_tuning.md``).

Data: shapes from ``training.families.attributed_shape`` (7 families × size × deformation/surface
attributes), rendered by mideform's own renderer with the random cameras (``--camera framed``: as
``mideform deform --cameras framed`` and the demo preset), lights and backgrounds that deformation
uses, captioned from their parameters ("a tall twisted box"). Some size + modifier combinations
are held out entirely (their captions are never trained on) and new shape instances are drawn for
evaluation. Model: an open_clip CLIP (ViT image tower with a convolutional stem, small text
transformer) built from a config, so it runs through the same ``ClipEncoder`` code as CLIP.
Loss: image→caption cross-entropy over all training captions (captions repeat across images,
so in-batch CLIP negatives would contain positives), caption→image cross-entropy within the
batch with the images of the same caption as soft targets, and linear attribute heads (family,
size, modifier) on both embeddings, used in training only.

Seeded and reproducible; writes ``bundled.safetensors`` (float16), ``bundled.json`` (config,
data, settings, training curve, held-out scores), ``bundled.md`` and ``training_curve.png`` to
``--out``; ``--report-only`` scores the weights already there again.
"""
from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from tqdm import tqdm

# the repository root, so that training.families imports when this file is run as a script
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mideform.render.cameras import REFERENCE_ELEV_BETA, sample_cameras
from mideform.guidance.encoders.clip import ClipEncoder
from mideform.render.colour import to_uint8
from mideform.render.renderer import Renderer
from mideform.geometry.shapes import icosphere
from mideform.geometry.normalization import normalize
from training.families import (DEFORMS, FAMILIES, FLAT_FACED, MILD, MILD_SURFACE, ROUNDED, ROUNDNESS, SIZES, SURFACES,
                               CHANGE_FAMILIES, NOISE_AMOUNT, _roundness, attributed_shape, caption, part_warp,
                               smooth_displacement, sphere_to, torus)
from training.directions import (direction_logits, direction_loss, direction_retrieval, growth_loss, hand_loss,
                                 hold_off_loss, opposite_loss, contrast_loss, contrast_image_loss,
                                 pair_batch, plain_combos, plain_index, text_directions)
from training.objects import OBJECTS, SPOT, attribute_mesh, attributed_object, object_mesh
from training.run_negatives import read_negatives

OBJECT_FAMILIES = OBJECTS + (SPOT,)  # written here (objects.py) and spot the cow (CC0)
GENERIC = "object"  # the noun of the generic captions: "a tall object"
GROWTH = (0.8, 1.5)  # --growth-pairs: the factor a shape grows by (log-uniform; below 1 it shrinks)
CONTRAST_THIRDS = ("size", "warp", "noise", "run")  # --contrast: what the triplets' third object has
ALL_FAMILIES = FAMILIES + OBJECT_FAMILIES + (GENERIC,)  # the attribute heads' family vocabulary

MODEL_CONFIG = {
    "embed_dim": 128,
    "quick_gelu": False,
    # stride-2 3×3 convolutions in place of the 16×16 patchify layer (mideform/guidance/encoders/stem.py):
    # with the plain patchify stem this ViT stayed at chance on this data within the budget
    "conv_stem": {"channels": [24, 48, 96, 192]},
    "vision_cfg": {"image_size": 128, "patch_size": 16, "width": 192, "layers": 4, "head_width": 64, "pool_type": "avg"},
    "text_cfg": {"context_length": 16, "vocab_size": 49408, "width": 96, "heads": 2, "layers": 2},
}


def combos(rounded_captions: float = 0.0, objects: bool = False):
    """Every (family, size, modifier) with its caption; with ``rounded_captions`` also the plain
    flat-faced shapes with rounded edges ("a rounded cube"), then with ``objects`` the object
    families' (``OBJECT_FAMILIES``), last, so the others keep their order."""
    attrs = list(itertools.product((None,) + SIZES, (None,) + DEFORMS + SURFACES))
    out = [(fam, size, mod, caption(fam, size, mod)) for fam in FAMILIES for size, mod in attrs]
    if rounded_captions:
        out += [(fam, None, None, caption(fam, rounded=True)) for fam in FLAT_FACED]
    if objects:
        out += [(fam, size, mod, caption(fam, size, mod)) for fam in OBJECT_FAMILIES for size, mod in attrs]
    return out


def generic_caption(size: str | None, modifier: str | None) -> str:
    """The generic form of a caption: 'a tall object', 'a twisted object', 'an object'."""
    return caption(GENERIC, size, modifier)


def split_combos(n_held_out: int, seed: int, rounded_captions: float = 0.0, held_out_objects: int = 0,
                 objects: bool = False):
    """(train combos, held-out combos): held-out ones have both a size and a modifier, so each of
    their words is trained on in other combinations but the combination itself never is.
    ``n_held_out`` primitive combinations (drawn as before objects existed), then ``held_out_objects``
    of the object families' (from their own stream)."""
    all_c = combos(rounded_captions, objects)

    def both(fams):
        return [c for c in all_c if c[0] in fams and c[1] is not None and c[2] is not None
                and c[3].split()[-1] != "disc"]

    prim = both(FAMILIES)
    rng = np.random.default_rng(seed)
    held = [prim[i] for i in sorted(rng.choice(len(prim), n_held_out, replace=False))]
    if objects and held_out_objects:
        obj = both(OBJECT_FAMILIES)
        rng = np.random.default_rng(seed + 1000)
        held += [obj[i] for i in sorted(rng.choice(len(obj), held_out_objects, replace=False))]
    held_caps = {c[3] for c in held}
    return [c for c in all_c if c[3] not in held_caps], held


class ShapeRenderer:
    """Renders attributed shapes: one scene per topology (icosphere-mapped families, torus)."""

    def __init__(self, res: int, spp: int, camera: str = "framed", rounded: float = ROUNDED,
                 rounded_captions: float = 0.0, elev_beta: float = REFERENCE_ELEV_BETA, mild: float = 0.0,
                 band: str = "train", mild_objects: bool = False, faint: bool = False, low_twists: float = 0.0):
        self.res, self.spp = res, spp
        self.sphere = Renderer(*icosphere(4), res=res, spp=spp)
        self.torus = Renderer(*torus(), res=res, spp=spp)
        self.objects = {}  # one scene per object family (its topology never changes)
        self.band = band  # objects' parameter ranges: "train" or "held" (objects.BANDS)
        self.camera = camera
        self.rounded = rounded
        self.rounded_captions = rounded_captions
        self.elev_beta = elev_beta
        self.mild = mild
        self.mild_objects = mild_objects  # pairs only: objects' sizes and deformations mild too, at the same rate
        self.faint = faint  # pairs only: the mild ones at families.FAINT's strengths instead of MILD's
        self.low_twists = low_twists  # share of the objects' "a twisted X" images twisted 9–92° (FAINT, MILD)

    def edges(self, combo, rng) -> float | None:
        """Edge exponent of a plain flat-faced shape when rounded captions are on: "a rounded …"
        below ``rounded_captions`` (down to 4), the plain caption sharp or above it; None (the
        shape draws its own) for every other shape."""
        fam, size, mod, cap = combo
        thr = self.rounded_captions
        if not thr or fam not in FLAT_FACED or size is not None or mod is not None:
            return None
        lo, hi = ROUNDNESS
        if cap == caption(fam, rounded=True):
            return float(np.exp(rng.uniform(np.log(lo), np.log(thr))))
        if rng.random() < self.rounded:
            return float(np.exp(rng.uniform(np.log(thr), np.log(hi))))
        return np.inf

    def cameras(self, rng, n_views: int):
        """The deformation's random cameras (``sample_cameras``): 'framed' as ``--cameras framed``
        (the demo preset), 'reference' at the reference's distances, 'mixed' one or the other per view."""
        if self.camera == "mixed":
            return [sample_cameras(rng, 1, framed=bool(rng.random() < 0.5), elev_beta=self.elev_beta)[0]
                    for _ in range(n_views)]
        return sample_cameras(rng, n_views, framed=self.camera == "framed", elev_beta=self.elev_beta)

    def object_shape(self, combo, rng):
        """(V (n,3), F (m,3)) of an object ``combo``'s image: ``attributed_object``, or with
        ``low_twists`` that share of the "a twisted X" ones twisted 9–92° instead."""
        fam, size, mod, _ = combo
        if self.low_twists and size is None and mod == "twisted" and rng.random() < self.low_twists:
            V0, F = object_mesh(fam, rng, self.band)  # half at FAINT's 9–34°, half at MILD's 34–92°
            return attribute_mesh(V0, F, None, mod, rng, weak=True, faint=bool(rng.random() < 0.5)), F
        return attributed_object(fam, size, mod, rng, band=self.band)

    def render(self, combo, rng, n_views: int) -> list[np.ndarray]:
        fam, size, mod, _ = combo
        if fam in OBJECT_FAMILIES:
            V, F = self.object_shape(combo, rng)
            r = self._object_renderer(fam, V, F)
        else:
            V, _ = attributed_shape(fam, size, mod, rng, rounded=self.rounded, edges=self.edges(combo, rng),
                                    mild=self.mild)
            r = self.torus if fam == "torus" else self.sphere
        Vt = torch.tensor(V, dtype=torch.float32)
        imgs = []
        with torch.no_grad():
            for cam in self.cameras(rng, n_views):
                imgs.append(to_uint8(r.render(Vt, cam, r.random_background(rng), seed=int(rng.integers(2**31 - 2)))))
        return imgs

    def _object_renderer(self, fam, V, F) -> Renderer:
        if fam not in self.objects:
            self.objects[fam] = Renderer(V, F, res=self.res, spp=self.spp)
        return self.objects[fam]

    def pair_meshes(self, combo, rng):
        """(plain V (n,3), attributed V (n,3), their renderer): one shape drawn once, plain and with
        ``combo``'s size and modifier, turned the same way about y."""
        fam, size, mod, _ = combo
        turn = float(rng.uniform(0, 2 * np.pi))
        if fam in OBJECT_FAMILIES:
            V0, F = object_mesh(fam, rng, self.band)
            weak = self.mild_objects and mod not in SURFACES and rng.random() < self.mild
            Va = attribute_mesh(V0, F, size, mod, rng, turn=turn, weak=weak, faint=self.faint)
            Vp = attribute_mesh(V0, F, None, None, rng, turn=turn)
            return Vp, Va, self._object_renderer(fam, Va, F)
        edges = _roundness(rng, self.rounded) if fam in FLAT_FACED else None  # one base shape for both
        Va, _ = attributed_shape(fam, size, mod, rng, edges=edges, mild=self.mild, turn=turn, faint=self.faint)
        Vp, _ = attributed_shape(fam, None, None, rng, edges=edges, turn=turn)
        return Vp, Va, self.torus if fam == "torus" else self.sphere

    def render_pair(self, combo, rng, n_views: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """``pair_meshes`` seen from the same cameras, backgrounds and noise seeds, as a deformation's
        directional loss compares a render with the source's. Returns (plain views, attributed views)."""
        return self._render_both(*self.pair_meshes(combo, rng), rng, n_views)

    def render_growth(self, combo, rng, n_views: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """``combo``'s attributed shape (``pair_meshes``) at 1/g of its size and at full size, g drawn
        log-uniformly from ``GROWTH``, seen as ``render_pair`` sees a pair: framed views of a mesh that
        a run has grown by g show it as before, and its source smaller. Returns (smaller views, full)."""
        _, Va, r = self.pair_meshes(combo, rng)
        g = float(np.exp(rng.uniform(*np.log(GROWTH))))
        return self._render_both(Va / g, Va, r, rng, n_views)

    def render_change(self, family, rng, n_views: int, mild: float = 0.0) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The sphere and ``families.sphere_to(family)``, turned alike, seen as ``render_pair`` sees a pair.
        Returns (sphere views, changed views)."""
        turn = float(rng.uniform(0, 2 * np.pi))
        Vp, _ = attributed_shape("sphere", None, None, rng, turn=turn)
        Va, _ = sphere_to(family, rng, mild=mild, turn=turn, rounded=self.rounded)
        return self._render_both(Vp, Va, self.sphere, rng, n_views)

    def contrast_meshes(self, family, size, rng, third: str = "size"):
        """(plain V (n,3), twisted V (n,3), sized V (n,3), their renderer): one object of ``family``
        plain, twisted and with ``size`` (each at a mild or, half of the time, a faint strength:
        ``families.MILD``, ``FAINT``), turned alike. ``third`` (``CONTRAST_THIRDS``): "warp", the third
        with a part warped instead (``families.part_warp``: legs spread or bowed, no attribute); "noise",
        moved by a random smooth displacement (``families.smooth_displacement``, up to ``NOISE_AMOUNT`` of
        its size)."""
        if third not in CONTRAST_THIRDS:
            raise ValueError(f"unknown contrast third {third!r}; choose from {', '.join(CONTRAST_THIRDS)}")
        turn = float(rng.uniform(0, 2 * np.pi))
        V0, F = object_mesh(family, rng, self.band)
        Vp = attribute_mesh(V0, F, None, None, rng, turn=turn)
        Vt = attribute_mesh(V0, F, None, "twisted", rng, turn=turn, weak=True, faint=bool(rng.random() < 0.5))
        if third == "warp":
            Vs = normalize(part_warp(Vp, rng))[0]
        elif third == "noise":
            Vs = normalize(Vp + rng.uniform(*NOISE_AMOUNT) * smooth_displacement(Vp, rng))[0]
        else:
            Vs = attribute_mesh(V0, F, size, None, rng, turn=turn, weak=True, faint=bool(rng.random() < 0.5))
        return Vp, Vt, Vs, self._object_renderer(family, Vp, F)

    def run_contrast_meshes(self, negative: dict, rng):
        """(plain V (n,3), twisted V (n,3), run V (n,3), their renderer): a mined object
        (``run_negatives.read_negatives``) plain and turned as its run's source was, twisted at a mild
        strength (``families.MILD``, 34–92°: a kept snapshot may twist up to ``run_negatives.MAX_TWIST``,
        and a faint twist, from 9°, would not be more of a twist than that), and one of its run's
        snapshots, drawn at random."""
        V0, F, turn = negative["V0"], negative["F"], negative["turn"]
        Vp = attribute_mesh(V0, F, None, None, rng, turn=turn)
        Vt = attribute_mesh(V0, F, None, "twisted", rng, turn=turn, weak=True)
        Vr = negative["runs"][rng.integers(len(negative["runs"]))]
        return Vp, Vt, Vr, self._object_renderer(negative["family"], Vp, F)

    def render_run_contrast(self, negative: dict, rng, n_views: int) -> tuple[list[np.ndarray], ...]:
        """``run_contrast_meshes`` seen as ``render_contrast`` sees its three. Returns (plain views,
        twisted views, the run's views)."""
        *shapes, r = self.run_contrast_meshes(negative, rng)
        return self._render_all(shapes, r, rng, n_views)

    def render_contrast(self, family, size, rng, n_views: int, third: str = "size") -> tuple[list[np.ndarray], ...]:
        """``contrast_meshes`` seen from the same cameras, backgrounds and noise, as a run compares its
        mesh's render with its source's. Returns (plain views, twisted views, sized, warped or noised views)."""
        *shapes, r = self.contrast_meshes(family, size, rng, third)
        return self._render_all(shapes, r, rng, n_views)

    def render_warp(self, family, rng, n_views: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """One object of ``family`` plain and with a part warped (``families.part_warp``: legs spread
        or bowed, no attribute), turned alike, seen as ``render_pair`` sees a pair. Returns (plain
        views, warped views)."""
        V0, F = object_mesh(family, rng, self.band)
        Vp = attribute_mesh(V0, F, None, None, rng)
        Vw = normalize(part_warp(Vp, rng))[0]
        return self._render_both(Vp, Vw, self._object_renderer(family, Vp, F), rng, n_views)

    def _render_both(self, Vp, Va, r: Renderer, rng, n_views: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Two shapes of one topology, Vp (n,3) and Va (n,3), each seen from the same ``n_views``
        cameras with the same background and noise seed per view, by ``r``. Returns (Vp's views, Va's)."""
        return self._render_all((Vp, Va), r, rng, n_views)

    def _render_all(self, shapes, r: Renderer, rng, n_views: int) -> tuple[list[np.ndarray], ...]:
        """Shapes of one topology (each V (n,3)), each seen from the same ``n_views`` cameras with the
        same background and noise seed per view, by ``r``. Returns one list of views per shape."""
        out = tuple([] for _ in shapes)
        with torch.no_grad():
            for cam in self.cameras(rng, n_views):
                bg, seed = r.random_background(rng), int(rng.integers(2**31 - 2))
                for V, views in zip(shapes, out):
                    views.append(to_uint8(r.render(torch.tensor(V, dtype=torch.float32), cam, bg, seed=seed)))
        return out


def make_images(combo_list, n_shapes, n_views, res, spp, seed, desc, camera="framed", rounded=ROUNDED,
                rounded_captions=0.0, plain_shapes=0, elev_beta=REFERENCE_ELEV_BETA, mild=0.0, band="train",
                low_twists=0.0):
    """(images (N,res,res,3) uint8, caption index (N,)) for n_shapes shapes drawn from combo_list
    (each combo once when n_shapes is not larger), then ``plain_shapes`` more drawn from its combos
    without size or modifier ("a cube", "a rounded cube", "a sphere", …). ``band``: the objects'
    parameter ranges (``training.objects.BANDS``)."""
    rng = np.random.default_rng(seed)
    sr = ShapeRenderer(res, spp, camera, rounded, rounded_captions, elev_beta, mild, band, low_twists=low_twists)
    imgs, labels = [], []
    picks = rng.integers(len(combo_list), size=n_shapes) if n_shapes > len(combo_list) else np.arange(len(combo_list))
    if plain_shapes:
        plain = np.array([k for k, c in enumerate(combo_list) if c[1] is None and c[2] is None])
        picks = np.concatenate([picks, plain[rng.integers(len(plain), size=plain_shapes)]])
    for k in tqdm(picks, desc=desc, unit="shape"):
        for img in sr.render(combo_list[k], rng, n_views):
            imgs.append(img)
            labels.append(int(k))
    return np.stack(imgs), np.array(labels)


def make_pairs(combo_list, n_pairs, n_views, res, spp, seed, desc, camera="framed", band="train", mild=0.0,
               mild_objects=False, faint=False, only=None, growth=False):
    """(plain images (N,res,res,3) uint8, attributed images (N,res,res,3), caption index (N,)) for
    n_pairs shapes (each combo once when n_pairs is not larger) drawn from the combos of
    ``combo_list`` that have a size or modifier and whose family's plain combo is in the list
    (``ShapeRenderer.render_pair``; the plain caption is ``directions.plain_index``). ``mild``: the
    share of primitives whose attribute is at a mild strength (``families.MILD``): a deformation's
    first steps are small changes, and their direction is what the directional loss follows;
    ``mild_objects``: the objects' sizes and deformations too (surface detail stays at full strength);
    ``faint``: every pair, primitive or object, at ``families.FAINT``'s strengths, just off the plain
    shape, and only combos without surface detail (which has no faint band); ``only``: the
    modifiers (e.g. ``("twisted",)``) whose combos alone are drawn (None: all); ``growth``: each
    pair is one attributed shape smaller and at full size instead (``ShapeRenderer.render_growth``),
    labelled with its combo."""
    rng = np.random.default_rng(seed)
    sr = ShapeRenderer(res, spp, camera, band=band, mild=1.0 if faint else mild,
                       mild_objects=mild_objects or faint, faint=faint)
    ok = np.flatnonzero((plain_index(combo_list) >= 0) & ~np.array([faint and c[2] in SURFACES for c in combo_list])
                        & np.array([only is None or c[2] in only for c in combo_list]))
    if not len(ok):
        raise SystemExit(f"no training caption has a modifier among {', '.join(only)} to make pairs of")
    picks = ok[rng.integers(len(ok), size=n_pairs)] if n_pairs > len(ok) else ok
    plain, attributed, labels = [], [], []
    for k in tqdm(picks, desc=desc, unit="pair"):
        p, a = (sr.render_growth if growth else sr.render_pair)(combo_list[k], rng, n_views)
        plain += p
        attributed += a
        labels += [int(k)] * len(p)
    return np.stack(plain), np.stack(attributed), np.array(labels)


def contrast_choices(combos) -> list[tuple[int, int]]:
    """[(twisted combo, sized combo)]: indices into ``combos`` of "a twisted X" and of "a S X" for
    every object family X and size S whose two captions and plain "an X" are all in ``combos``
    (``--contrast``'s triplets are drawn from these), in the order of the sized combos: the
    objects' rows of ``stretch_twist_rows`` over every combo."""
    sized, twist = stretch_twist_rows(combos, np.arange(len(combos)))
    return [(int(t), int(k)) for k, t in zip(sized, twist) if combos[k][0] in OBJECT_FAMILIES]


def make_contrasts(combo_list, n, n_views, res, spp, seed, camera="framed", third="size", negatives=None):
    """(plain, twisted, sized images (N,res,res,3) uint8 each, labels (N,2): the twisted and the sized
    combo's index in ``combo_list``) for ``n`` objects drawn from ``contrast_choices``
    (``ShapeRenderer.render_contrast``; ``third`` "warp" or "noise": the third image warped or moved by
    a smooth random displacement instead of sized, and its label, the sized combo's, unused; "run":
    the objects drawn from ``negatives`` (``run_negatives.read_negatives``) whose family is among the
    choices, the third image one of their runs' snapshots, ``ShapeRenderer.run_contrast_meshes``)."""
    choices = contrast_choices(combo_list)
    if not choices:
        raise SystemExit("--contrast needs an object family whose 'a twisted X', a size's 'a tall X' and 'an X' "
                         "are all trained on: none is")
    if (third == "run") != (negatives is not None):
        raise ValueError("the contrast third 'run' needs negatives, and only it does")
    rng = np.random.default_rng(seed)
    sr = ShapeRenderer(res, spp, camera)
    if third == "run":
        first = {}  # family: its first (twisted, sized) choice
        for kt, ks in choices:
            first.setdefault(combo_list[kt][0], (kt, ks))
        negatives = [o for o in negatives if o["family"] in first]
        if not negatives:
            raise SystemExit("--contrast-runs: none of the mined objects' families has 'a twisted X' trained on")
    plain, twisted, sized, labels = [], [], [], []
    for c in tqdm(rng.integers(len(negatives) if third == "run" else len(choices), size=n), desc="render contrasts",
                  unit="object"):
        if third == "run":
            kt, ks = first[negatives[c]["family"]]
            p, t, s = sr.render_run_contrast(negatives[c], rng, n_views)
        else:
            kt, ks = choices[c]
            p, t, s = sr.render_contrast(combo_list[kt][0], combo_list[ks][1], rng, n_views, third)
        plain, twisted, sized = plain + p, twisted + t, sized + s
        labels += [(kt, ks)] * len(p)
    return np.stack(plain), np.stack(twisted), np.stack(sized), np.array(labels, dtype=np.int64)


def warp_rows(combos) -> dict[int, list[int]]:
    """{plain combo: [its deformations' combos]}: for every object family whose "an X" and at least
    one of "a twisted X", "a bent X", "a tapered X" are in ``combos`` (indices into it); a warp of
    an X (``--warp-pairs``) is held off those captions' text changes."""
    plain = plain_combos(combos)
    rows = {}
    for k, (fam, size, mod, _) in enumerate(combos):
        if fam in OBJECT_FAMILIES and fam in plain and size is None and mod in DEFORMS:
            rows.setdefault(plain[fam], []).append(k)
    return rows


def make_warps(combo_list, n, n_views, res, spp, seed, camera="framed"):
    """(plain, warped images (N,res,res,3) uint8 each, plain combo index (N,)) for ``n`` objects of the
    families of ``warp_rows``, in turn (``ShapeRenderer.render_warp``)."""
    fams = sorted(warp_rows(combo_list))
    if not fams:
        raise SystemExit("--warp-pairs needs an object family whose 'an X' and 'a twisted X' (or bent, tapered) "
                         "are trained on: none is")
    rng = np.random.default_rng(seed)
    sr = ShapeRenderer(res, spp, camera)
    plain, warped, labels = [], [], []
    for i in tqdm(range(n), desc="render warps", unit="object"):
        k = fams[i % len(fams)]
        p, w = sr.render_warp(combo_list[k][0], rng, n_views)
        plain, warped, labels = plain + p, warped + w, labels + [k] * len(p)
    return np.stack(plain), np.stack(warped), np.array(labels, dtype=np.int64)


def make_changes(n, n_views, res, spp, seed, camera="framed", mild=0.0, rounded=ROUNDED):
    """(sphere images (N,res,res,3) uint8, changed images (N,res,res,3), family index into
    ``CHANGE_FAMILIES`` (N,)) for n family changes from the sphere (``ShapeRenderer.render_change``),
    the families in turn; ``mild``: the share blended only part of the way (``families.CHANGE_MILD``);
    ``rounded``: the share of flat-faced targets with rounded edges."""
    rng = np.random.default_rng(seed)
    sr = ShapeRenderer(res, spp, camera, rounded)
    plain, changed, labels = [], [], []
    for k in tqdm(np.arange(n) % len(CHANGE_FAMILIES), desc="render family changes", unit="pair"):
        p, a = sr.render_change(CHANGE_FAMILIES[k], rng, n_views, mild)
        plain += p
        changed += a
        labels += [int(k)] * len(p)
    return np.stack(plain), np.stack(changed), np.array(labels)


def to_batch(imgs: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(imgs).permute(0, 3, 1, 2).float() / 255.0


ATTRIBUTE_SIZES = (len(ALL_FAMILIES), 1 + len(SIZES), 1 + len(DEFORMS) + len(SURFACES))


def _attribute_labels(combo_list) -> torch.Tensor:
    """(len(combo_list), 3) long: family, size (0 = none) and modifier (0 = none) of each combo."""
    mods = DEFORMS + SURFACES
    return torch.tensor([[ALL_FAMILIES.index(f), 0 if sz is None else 1 + SIZES.index(sz), 0 if m is None else 1 + mods.index(m)]
                         for f, sz, m, _ in combo_list])


def with_generic(train_c):
    """(captions, generic index (len(train_c),), generic combos): the training captions followed by
    the generic ones ('a tall object'); each combo's generic caption, by index into the captions."""
    gen = list(dict.fromkeys(generic_caption(c[1], c[2]) for c in train_c if c[0] in OBJECT_FAMILIES + FAMILIES))
    caps = [c[3] for c in train_c] + [g for g in gen if g not in {c[3] for c in train_c}]
    index = {c: i for i, c in enumerate(caps)}
    gen_combos = [(GENERIC, sz, m, generic_caption(sz, m)) for sz, m in
                  dict.fromkeys((c[1], c[2]) for c in train_c if generic_caption(c[1], c[2]) in gen)]
    return caps, torch.tensor([index[generic_caption(c[1], c[2])] for c in train_c]), gen_combos


def augment(x: torch.Tensor, rng: np.random.Generator, keep_hand=None) -> torch.Tensor:
    """Per image: a random square crop of 85–100 % of the side (resized back) and a mirror flip.

    Square, so the aspect ratios that "tall", "flat", "long" describe are kept. No caption names a
    handedness, but every training twist turns one way, and its mirror image is the other hand's
    twist: ``keep_hand`` (b,) bool marks images that are never flipped (``--chiral-twists``), so
    that "twisted" may prefer one hand (a score even in the twist has no slope at 0°, where a run
    starts; a 200-step trial did not make it prefer one: objects_directions.md, stage 8). The
    flip is drawn for every image either way (the same random stream). x (b,3,S,S) in [0,1] -> same shape.
    """
    b, _, S, _ = x.shape
    out = torch.empty_like(x)
    for i in range(b):
        c = int(S * rng.uniform(0.85, 1.0))
        y0, x0 = rng.integers(0, S - c + 1, size=2)
        crop = x[i:i + 1, :, y0:y0 + c, x0:x0 + c]
        crop = F.interpolate(crop, size=(S, S), mode="bilinear", align_corners=False) if c != S else crop
        flip = rng.random() < 0.5 and not (keep_hand is not None and keep_hand[i])
        out[i] = crop[0].flip(-1) if flip else crop[0]
    return out


def retrieval(enc: ClipEncoder, imgs, labels, captions) -> dict:
    """R@1/R@5 image→text (rank all captions) and text→image (rank all images), mean over queries."""
    with torch.no_grad():
        img = F.normalize(torch.cat([enc.encode_image(to_batch(imgs[i:i + 256])) for i in range(0, len(imgs), 256)]), dim=-1)
        txt = F.normalize(enc.encode_text(captions), dim=-1)
    sim = img @ txt.T  # (images, captions)
    labels = torch.as_tensor(labels)
    rank_i2t = (sim > sim[torch.arange(len(labels)), labels][:, None]).sum(1)  # 0 = best
    out = {"image_to_text_R@1": float((rank_i2t < 1).float().mean()), "image_to_text_R@5": float((rank_i2t < 5).float().mean())}
    r1 = r5 = 0.0
    for c in range(len(captions)):
        order = torch.argsort(sim[:, c], descending=True)
        hits = (labels[order] == c).nonzero()
        if len(hits) == 0:
            continue
        first = int(hits[0])
        r1, r5 = r1 + (first < 1), r5 + (first < 5)
    n = len(set(labels.tolist()))
    out.update({"text_to_image_R@1": r1 / n, "text_to_image_R@5": r5 / n,
                "n_images": int(len(labels)), "n_captions": len(captions)})
    return out


def _cached_renders(cache: Path | None, key: dict, render) -> tuple[dict, bool]:
    """(arrays, whether they were read from ``cache``): the npz file's arrays when it was made with
    the same settings ``key``, else ``render()``'s (a dict of arrays), saved there when a cache is given."""
    if cache is not None and cache.is_file():
        with np.load(cache, allow_pickle=False) as z:
            if json.loads(str(z["key"])) == key:
                return {k: z[k] for k in z.files if k != "key"}, True
    data = render()
    if cache is not None:
        np.savez(cache, key=json.dumps(key), **data)
    return data, False


def _cache_twin(args, suffix: str) -> Path | None:
    """``--cache``'s file for one more render set (``data_pairs.npz`` beside ``data.npz``)."""
    return Path(args.cache).with_name(Path(args.cache).stem + f"_{suffix}.npz") if args.cache else None


def _load_or_render(args, train_c) -> tuple[dict, bool]:
    """The rendered data set, and whether it came from ``--cache`` (made with the same settings)."""
    key = {k: getattr(args, k) for k in ("shapes", "views", "res", "spp", "held_out", "held_out_instances", "seed",
                                         "camera", "rounded", "rounded_captions", "plain_shapes", "elev_beta", "mild",
                                         "objects", "held_out_objects")}
    if args.low_twists:  # a key without it stays that of the caches made before the flag
        key["low_twists"] = args.low_twists

    def render():
        prim = [k for k, c in enumerate(train_c) if c[0] not in OBJECT_FAMILIES]
        imgs, labels = make_images([train_c[k] for k in prim], args.shapes, args.views, args.res, args.spp, args.seed,
                                   "render train", args.camera, args.rounded, args.rounded_captions, args.plain_shapes,
                                   args.elev_beta, args.mild)
        labels = np.asarray(prim)[labels]
        if args.objects:
            obj = [k for k, c in enumerate(train_c) if c[0] in OBJECT_FAMILIES]
            oi, ol = make_images([train_c[k] for k in obj], args.objects, args.views, args.res, args.spp,
                                 args.seed + 500, "render train objects", args.camera, low_twists=args.low_twists)
            imgs, labels = np.concatenate([imgs, oi]), np.concatenate([labels, np.asarray(obj)[ol]])
        data = dict(imgs=imgs, labels=labels)
        for name, (ev, lab, _) in _eval_sets(vars(args)).items():
            data[f"ev_{name}"], data[f"lab_{name}"] = ev, lab
        return data

    return _cached_renders(Path(args.cache) if args.cache else None, key, render)


def _load_or_render_pairs(args, train_c) -> tuple[dict, bool]:
    """The paired renders (``--pairs``), and whether they came from ``--cache``'s ``_pairs`` twin."""
    key = {k: getattr(args, k) for k in ("pairs", "pair_mild", "pair_mild_objects", "views", "res", "spp", "held_out",
                                         "seed", "camera", "rounded", "rounded_captions", "objects", "held_out_objects")}

    def render():
        plain, attributed, labels = make_pairs(train_c, args.pairs, args.views, args.res, args.spp, args.seed + 700,
                                               "render pairs", args.camera, mild=args.pair_mild,
                                               mild_objects=args.pair_mild_objects)
        return dict(plain=plain, attributed=attributed, labels=labels)

    return _cached_renders(_cache_twin(args, "pairs"), key, render)


def _load_or_render_faint(args, train_c) -> tuple[dict, bool]:
    """The faint pairs (``--faint-pairs``), and whether they came from ``--cache``'s ``_faint`` twin."""
    key = {k: getattr(args, k) for k in ("faint_pairs", "views", "res", "spp", "held_out", "seed", "camera",
                                         "rounded_captions", "objects", "held_out_objects")}
    if args.faint_only:  # a key without it stays that of the caches made before the flag
        key["faint_only"] = sorted(args.faint_only)

    def render():
        plain, attributed, labels = make_pairs(train_c, args.faint_pairs, args.views, args.res, args.spp,
                                               args.seed + 900, "render faint pairs", args.camera, faint=True,
                                               only=args.faint_only)
        return dict(plain=plain, attributed=attributed, labels=labels)

    return _cached_renders(_cache_twin(args, "faint"), key, render)


def _load_or_render_growth(args, train_c) -> tuple[dict, bool]:
    """The growth pairs (``--growth-pairs``), and whether they came from ``--cache``'s ``_growth`` twin."""
    key = {k: getattr(args, k) for k in ("growth_pairs", "views", "res", "spp", "held_out", "seed", "camera",
                                         "rounded_captions", "objects", "held_out_objects")}

    def render():
        plain, grown, labels = make_pairs(train_c, args.growth_pairs, args.views, args.res, args.spp,
                                          args.seed + 1100, "render growth pairs", args.camera, growth=True)
        return dict(plain=plain, attributed=grown, labels=labels)

    return _cached_renders(_cache_twin(args, "growth"), key, render)


def _contrast_third(args) -> str:
    """The contrast triplets' third object (``CONTRAST_THIRDS``) that ``--contrast-warps``,
    ``--contrast-noise`` or ``--contrast-runs`` chose; "size" without any."""
    return ("warp" if args.contrast_warps else "noise" if args.contrast_noise
            else "run" if args.contrast_runs else "size")


def _load_or_render_contrasts(args, train_c) -> tuple[dict, bool]:
    """The contrast triplets (``--contrast``), and whether they came from ``--cache``'s ``_contrast`` twin."""
    key = {k: getattr(args, k) for k in ("contrast", "views", "res", "spp", "held_out", "seed", "camera",
                                         "rounded_captions", "objects", "held_out_objects")}
    if args.contrast_warps:  # a key without it stays that of the caches made before the flag
        key["contrast_warps"] = True
    if args.contrast_noise:
        key["contrast_noise"] = True
    negatives = None
    if args.contrast_runs:  # the files' content, not their names: a re-mined file renders anew
        key["contrast_runs"] = [hashlib.sha256(Path(f).read_bytes()).hexdigest() for f in args.contrast_runs]
        negatives = [o for f in args.contrast_runs for o in read_negatives(f)]

    def render():
        plain, twisted, sized, labels = make_contrasts(train_c, args.contrast, args.views, args.res, args.spp,
                                                       args.seed + 1300, args.camera, _contrast_third(args),
                                                       negatives)
        return dict(plain=plain, twisted=twisted, sized=sized, labels=labels)

    return _cached_renders(_cache_twin(args, "contrast"), key, render)


def _load_or_render_warps(args, train_c) -> tuple[dict, bool]:
    """The warp pairs (``--warp-pairs``), and whether they came from ``--cache``'s ``_warp`` twin."""
    key = {k: getattr(args, k) for k in ("warp_pairs", "views", "res", "spp", "held_out", "seed", "camera",
                                         "rounded_captions", "objects", "held_out_objects")}

    def render():
        plain, warped, labels = make_warps(train_c, args.warp_pairs, args.views, args.res, args.spp,
                                           args.seed + 1500, args.camera)
        return dict(plain=plain, warped=warped, labels=labels)

    return _cached_renders(_cache_twin(args, "warp"), key, render)


def _load_or_render_changes(args) -> tuple[dict, bool]:
    """The family changes (``--family-changes``), and whether they came from ``--cache``'s ``_changes`` twin."""
    key = {k: getattr(args, k) for k in ("family_changes", "change_mild", "views", "res", "spp", "seed", "camera",
                                         "rounded")}

    def render():
        plain, changed, labels = make_changes(args.family_changes, args.views, args.res, args.spp, args.seed + 800,
                                              args.camera, args.change_mild, args.rounded)
        return dict(plain=plain, attributed=changed, labels=labels)

    return _cached_renders(_cache_twin(args, "changes"), key, render)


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
        emb = lambda imgs: torch.cat([enc.encode_image(to_batch(imgs[i:i + 256]))  # noqa: E731
                                      for i in range(0, len(imgs), 256)])
        change = emb(attributed) - emb(plain)
        ids, dirs = text_directions(enc.encode_text([c[3] for c in combos]), plain_index(combos))
    pos = {int(k): i for i, k in enumerate(ids)}
    return direction_retrieval(change, dirs, torch.tensor([pos[int(k)] for k in labels]))


def hand_pair_indices(combos, labels: np.ndarray, unsized: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(hand, other): indices of the pairs (``labels`` (N,), rows of ``combos``) that the hand loss
    mirrors, those whose caption is twisted, and of the others (``--hand-keep``'s), whose caption is not.
    ``unsized``: the hand pairs are the twists without a size only ("a twisted vase", not "a tall
    twisted vase"). A mirror reverses a twist but not a stretch, so a sized twist's text change, which
    holds the stretch's too, is the wrong way for its mirrored change: pointed against it, the mirrored
    stretch is taught to point against "tall"."""
    twisted = np.array([c[2] == "twisted" and (c[1] is None or not unsized) for c in combos])
    plain_or_other = np.array([c[2] != "twisted" for c in combos])
    return np.flatnonzero(twisted[labels]), np.flatnonzero(plain_or_other[labels])


def stretch_twist_rows(combos, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pairs, rows): indices of the pairs (``labels`` (N,), rows of ``combos``) whose caption is a
    size without a modifier ("a tall vase"), and for each the index in ``combos`` of its family's
    twist without a size ("a twisted vase"); pairs of a family without that combo (or without the
    plain combo its text change starts from) are left out."""
    has_plain = plain_index(combos) >= 0  # a twist without its plain caption has no text change
    twist_of = {c[0]: k for k, c in enumerate(combos) if c[1] is None and c[2] == "twisted" and has_plain[k]}
    combo_row = np.array([twist_of.get(c[0], -1) if c[1] is not None and c[2] is None else -1 for c in combos])
    keep = np.flatnonzero(combo_row[labels] >= 0)
    return keep, combo_row[labels[keep]]


OPPOSITE_SIZES = (("tall", "flat"), ("tall", "wide"))  # framed, a flat or a wide shape is a short one


def opposite_rows(captions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(attributed (A,), plain (A,), pairs (Q,2)): for every noun (the families and the generic
    "object") whose captions of both sizes of an ``OPPOSITE_SIZES`` pair and whose plain caption
    are all in ``captions``, the indices in ``captions`` of "a tall X", "a flat X"… (each once), of
    their plain caption "an X", and each opposite pair as two rows of those (a flat cylinder is
    "a disc", so it has no "flat" row)."""
    index = {c: i for i, c in enumerate(captions)}
    rows, pairs = {}, []
    for noun in ALL_FAMILIES:
        plain = index.get(caption(noun))
        for a, b in OPPOSITE_SIZES:
            ia, ib = index.get(caption(noun, a)), index.get(caption(noun, b))
            if plain is None or ia is None or ib is None or caption(noun, b).split()[-1] != noun:
                continue
            for i in (ia, ib):
                rows.setdefault(i, (len(rows), plain))
            pairs.append((rows[ia][0], rows[ib][0]))
    return (np.array(list(rows), dtype=np.int64), np.array([p for _, p in rows.values()], dtype=np.int64),
            np.array(pairs, dtype=np.int64).reshape(-1, 2))  # rows: in the order their positions were given


def distinct_rows(captions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(attributed (A,), plain (A,), pairs (Q,2)): for every noun (the families and the generic
    "object") whose plain caption "an X" is in ``captions``, the indices in ``captions`` of its
    one-word attributes' captions ("a twisted X", "a bumpy X", "a tall X"…, each once), of their plain
    caption, and every pair of those rows of which at least one is a deformation (``DEFORMS``:
    tapered, bent, twisted). Surfaces among themselves and sizes among themselves are not paired:
    a bumpy and a spiky shape, a flat and a wide one, share what they look like."""
    index = {c: i for i, c in enumerate(captions)}
    rows, pairs = {}, []
    for noun in ALL_FAMILIES:
        plain = index.get(caption(noun))
        if plain is None:
            continue
        words = []  # (attribute, caption index) of the noun's one-word attributes that are trained on
        for w in SIZES + DEFORMS + SURFACES:
            i = index.get(caption(noun, w) if w in SIZES else caption(noun, None, w))
            if i is not None and captions[i].split()[-1] == noun:  # a flat cylinder is "a disc"
                words.append((w, i))
                rows.setdefault(i, (len(rows), plain))
        pairs += [(rows[i][0], rows[j][0]) for k, (a, i) in enumerate(words) for b, j in words[k + 1:]
                  if a in DEFORMS or b in DEFORMS]
    return (np.array(list(rows), dtype=np.int64), np.array([p for _, p in rows.values()], dtype=np.int64),
            np.array(pairs, dtype=np.int64).reshape(-1, 2))


def train(args):
    torch.manual_seed(args.seed)
    if args.pair_generic and not (args.generic and args.pairs):
        raise SystemExit("--pair-generic needs --generic G > 0 and --pairs N > 0")
    if (args.family_changes or args.faint_pairs or args.hand_weight or args.growth_pairs) and not args.pairs:
        raise SystemExit("--family-changes, --faint-pairs, --hand-weight and --growth-pairs need --pairs N > 0 "
                         "(they join the direction loss's pairs)")
    if args.opposite_sizes and not args.pairs:
        raise SystemExit("--opposite-sizes needs --pairs N > 0 (it shapes the direction loss's text changes)")
    if args.low_twists and not args.objects:
        raise SystemExit("--low-twists needs --objects N > 0 (it changes the objects' twisted images)")
    if args.warp_pairs and not args.pairs:
        raise SystemExit("--warp-pairs needs --pairs N > 0 (it scores changes on the direction loss's text changes)")
    if args.distinct_deforms and not args.pairs:
        raise SystemExit("--distinct-deforms needs --pairs N > 0 (it shapes the direction loss's text changes)")
    if args.stretch_off and not args.pairs:
        raise SystemExit("--stretch-off needs --pairs N > 0 (its stretches are pairs)")
    if args.contrast and not args.pairs:
        raise SystemExit("--contrast needs --pairs N > 0 (it scores changes on the direction loss's text changes)")
    if args.contrast_images and not args.contrast:
        raise SystemExit("--contrast-images needs --contrast N > 0 (it scores the contrast triplets' images)")
    if args.contrast_warps and not args.contrast:
        raise SystemExit("--contrast-warps needs --contrast N > 0 (it changes the contrast triplets' third image)")
    if args.contrast_noise and not args.contrast:
        raise SystemExit("--contrast-noise needs --contrast N > 0 (it changes the contrast triplets' third image)")
    if args.contrast_runs and not args.contrast:
        raise SystemExit("--contrast-runs needs --contrast N > 0 (it changes the contrast triplets' third image)")
    if args.contrast_runs and (args.contrast_noise or args.contrast_warps):
        raise SystemExit("--contrast-runs, --contrast-noise and --contrast-warps each choose the contrast's third "
                         "image: give one")
    if args.contrast_runs and args.contrast_images:
        raise SystemExit("--contrast-images needs a caption for each image: a run's snapshot has none "
                         "(leave out --contrast-runs)")
    for f in args.contrast_runs or ():
        if not Path(f).is_file():
            raise SystemExit(f"--contrast-runs: no file {f} (make one with training/run_negatives.py)")
    if args.contrast_noise and args.contrast_warps:
        raise SystemExit("--contrast-noise and --contrast-warps each choose the contrast's third image: give one")
    if args.contrast_noise and args.contrast_images:
        raise SystemExit("--contrast-images needs a caption for each image: a randomly moved object has none "
                         "(leave out --contrast-noise)")
    if args.contrast_warps and args.contrast_images:
        raise SystemExit("--contrast-images needs a caption for each image: a warped object has none "
                         "(leave out --contrast-warps)")
    if (args.hand_keep or args.hand_text != "both" or args.hand_unsized or args.hand_own) and not args.hand_weight:
        raise SystemExit("--hand-keep, --hand-text, --hand-unsized and --hand-own need --hand-weight W > 0 "
                         "(they change the hand loss)")
    torch.set_num_threads(args.threads)
    t0 = time.time()
    train_c, held_c = split_combos(args.held_out, args.seed, args.rounded_captions, args.held_out_objects,
                                   bool(args.objects))
    train_caps, generic_of, generic_c = with_generic(train_c) if args.generic else ([c[3] for c in train_c], None, [])
    held_caps = [c[3] for c in held_c]
    data, cached = _load_or_render(args, train_c)
    reused = ["shapes"] if cached else []  # the render sets read from --cache (bundled.md says so)
    imgs, labels = data["imgs"], data["labels"]
    twisted = np.array([c[2] == "twisted" for c in train_c])  # (combos,): --chiral-twists' (the hand loss's: hand_pair_indices)
    pairs = growth = None
    if args.pairs:
        pairs, cached = _load_or_render_pairs(args, train_c)
        reused += ["pairs"] if cached else []
        if args.faint_pairs:  # more pairs, just off the plain shape, labelled as the pairs are
            faint, cached = _load_or_render_faint(args, train_c)
            reused += ["faint pairs"] if cached else []
            pairs = {k: np.concatenate([pairs[k], faint[k]]) for k in ("plain", "attributed", "labels")}
        pair_family = np.array([train_c[k][0] for k in pairs["labels"]])
        hand_pairs, other_pairs = hand_pair_indices(train_c, pairs["labels"], args.hand_unsized)
        if args.hand_weight and not len(hand_pairs):
            raise SystemExit("--hand-weight needs twisted pairs: none of the pairs has a twisted caption"
                             + (" without a size (--hand-unsized)" if args.hand_unsized else ""))
        stretch_pairs, stretch_twist = stretch_twist_rows(train_c, pairs["labels"])
        if args.stretch_off and not len(stretch_pairs):
            raise SystemExit("--stretch-off needs stretched pairs of a family whose 'a twisted X' is trained on: "
                             "none of the pairs is one")
        if args.growth_pairs:  # one shape at two sizes in its framed views: a change of no attribute
            growth, cached = _load_or_render_growth(args, train_c)
            reused += ["growth pairs"] if cached else []
    if args.pair_generic:  # the generic text changes, "an object" → "a tall object", and each pair's among them
        gen_plain = train_caps.index(generic_caption(None, None))
        gen_rows = sorted(set(generic_of.tolist()) - {gen_plain})
        gen_target = torch.tensor([gen_rows.index(int(generic_of[k])) for k in pairs["labels"]])
    plain_of = plain_index(train_c)
    contrast = None
    if args.contrast:  # one object plain, twisted and sized (directions.contrast_loss)
        contrast, cached = _load_or_render_contrasts(args, train_c)
        reused += ["contrasts"] if cached else []
    if args.opposite_sizes:
        opp_rows, opp_plain, opp_pairs = opposite_rows(train_caps)
    if args.opposite_sizes and not len(opp_pairs):
        raise SystemExit("--opposite-sizes needs a noun whose 'a tall X', 'a flat X' (or 'a wide X') and 'an X' "
                         "are all trained on: none is")
    warps = None
    if args.warp_pairs:  # an object plain and with a part warped (families.part_warp)
        warps, cached = _load_or_render_warps(args, train_c)
        reused += ["warps"] if cached else []
        warp_of = warp_rows(train_c)
    if args.distinct_deforms:
        dis_rows, dis_plain, dis_pairs = distinct_rows(train_caps)
        if not len(dis_pairs):
            raise SystemExit("--distinct-deforms needs a noun with 'a twisted X' (or bent, tapered), another "
                             "one-word attribute and 'an X' all trained on: none has")
    dir_pos = torch.full((len(train_c),), -1, dtype=torch.long)  # combo → its row among the text changes
    dir_pos[torch.as_tensor(np.flatnonzero(plain_of >= 0))] = torch.arange(int((plain_of >= 0).sum()))
    if pairs is not None:
        pair_target = dir_pos[torch.as_tensor(pairs["labels"])]  # each pair's row among the text changes
    if args.family_changes:  # sphere → cube etc.: their text changes ("a sphere" → "a cube") follow the attributes'
        first = plain_combos(train_c)
        change_rows = torch.tensor([first[f] for f in CHANGE_FAMILIES])
        changes, cached = _load_or_render_changes(args)
        reused += ["family changes"] if cached else []
        n_dirs = int((plain_of >= 0).sum())
        pairs = {"plain": np.concatenate([pairs["plain"], changes["plain"]]),  # pair_target labels them from here
                 "attributed": np.concatenate([pairs["attributed"], changes["attributed"]])}
        pair_target = torch.cat([pair_target, n_dirs + torch.as_tensor(changes["labels"])])
        pair_family = np.concatenate([pair_family, np.full(len(changes["labels"]), "sphere")])
        if args.pair_generic:  # a family change has no generic text change
            gen_target = torch.cat([gen_target, torch.full((len(changes["labels"]),), -100)])
    captions = _eval_captions(vars(args))
    eval_sets = {name: (data[f"ev_{name}"], data[f"lab_{name}"], captions[name]) for name in captions}
    t_data = time.time() - t0

    init = _init_record(args.init) if args.init else None  # read before --out's files are replaced
    enc = ClipEncoder("bundled", args.init, config=MODEL_CONFIG, seed=args.seed)
    model = enc.model
    model.requires_grad_(True)
    model.train()  # BatchNorm of the stem uses batch statistics while training
    tokens = enc.tokenizer(train_caps)
    # Attribute heads (training only, not shipped): both embeddings must say the family, size and
    # modifier linearly, which is what lets an unseen combination of seen words match its images.
    attr = _attribute_labels(train_c + [c for c in generic_c if c[3] not in {t[3] for t in train_c}])
    # (captions, 3) indices into the three vocabularies
    heads = torch.nn.ModuleList(torch.nn.Linear(MODEL_CONFIG["embed_dim"], n) for n in ATTRIBUTE_SIZES)
    dir_scale = torch.nn.Parameter(torch.tensor(float(np.log(10.0))))  # the direction loss's temperature (not shipped)
    params = list(model.parameters()) + list(heads.parameters()) + ([dir_scale] if pairs else [])
    opt = torch.optim.AdamW(params, lr=args.lr, weight_decay=0.05)
    warm = max(1, min(args.warmup, args.steps // 2))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda t: min(1.0, (t + 1) / warm) * 0.5 * (1 + np.cos(np.pi * min(1.0, t / args.steps))))
    rng = np.random.default_rng(args.seed)
    curve = []
    bar = tqdm(range(args.steps), desc="train", unit="step")
    t1 = time.time()
    for step in bar:
        idx = rng.integers(len(imgs), size=args.batch)
        x = augment(to_batch(imgs[idx]), rng, twisted[labels[idx]] if args.chiral_twists else None)
        y = torch.as_tensor(labels[idx])
        if pairs is not None:  # one forward pass, so that the stem's batch statistics see all of it
            pi = (pair_batch(pair_family, args.pair_batch, rng) if args.direction_both
                  else rng.integers(len(pair_target), size=args.pair_batch))
            x = torch.cat([x, to_batch(pairs["plain"][pi]), to_batch(pairs["attributed"][pi])])
            if args.hand_weight:  # twisted pairs mirrored: the other hand's twist (directions.hand_loss)
                hi = hand_pairs[rng.integers(len(hand_pairs), size=max(1, args.pair_batch // 2))]
                if args.hand_keep:  # as many other pairs, whose mirrored change keeps its direction
                    hi = np.concatenate([hi, other_pairs[rng.integers(len(other_pairs), size=len(hi))]])
                x = torch.cat([x, to_batch(pairs["plain"][hi]).flip(-1), to_batch(pairs["attributed"][hi]).flip(-1)])
                if args.hand_own:  # the same pairs unmirrored, after the mirrored ones
                    x = torch.cat([x, to_batch(pairs["plain"][hi]), to_batch(pairs["attributed"][hi])])
            if args.stretch_off:  # stretches, whose change is held off their family's twist direction
                si = rng.integers(len(stretch_pairs), size=max(1, args.pair_batch // 2))
                x = torch.cat([x, to_batch(pairs["plain"][stretch_pairs[si]]),
                               to_batch(pairs["attributed"][stretch_pairs[si]])])
            if contrast is not None:  # plain, twisted and sized views of the same objects
                ci = rng.integers(len(contrast["labels"]), size=max(1, args.pair_batch // 2))
                c0 = len(x)
                x = torch.cat([x] + [to_batch(contrast[k][ci]) for k in ("plain", "twisted", "sized")])
            if warps is not None:  # plain and warped views of the same objects
                wi = rng.integers(len(warps["labels"]), size=max(1, args.pair_batch // 2))
                w0 = len(x)
                x = torch.cat([x, to_batch(warps["plain"][wi]), to_batch(warps["warped"][wi])])
            if growth is not None:  # last in the batch, after the hand loss's mirrored pairs
                gi = rng.integers(len(growth["labels"]), size=max(1, args.pair_batch // 2))
                x = torch.cat([x, to_batch(growth["plain"][gi]), to_batch(growth["attributed"][gi])])
        img_raw = model.encode_image(enc.preprocess(x))
        img = F.normalize(img_raw[:len(y)], dim=-1)
        txt_raw = model.encode_text(tokens)
        txt = F.normalize(txt_raw, dim=-1)
        logits = model.logit_scale.exp().clamp(max=100) * img @ txt.T  # (batch, captions)
        if generic_of is None:
            loss_i2t = F.cross_entropy(logits, y)
        else:  # an image has two right captions, its own and the generic one ("a tall object")
            target = torch.zeros_like(logits)
            target[torch.arange(len(y)), y] = 1 - args.generic
            target[torch.arange(len(y)), generic_of[y]] += args.generic
            loss_i2t = -(target * F.log_softmax(logits, dim=1)).sum(1).mean()
        loss_t2i = 0.0
        for lab in ((y,) if generic_of is None else (y, generic_of[y])):
            cols = logits[:, lab].T  # (batch captions, batch images)
            same = (lab[:, None] == lab[None, :]).float()
            loss_t2i = loss_t2i - (same / same.sum(1, keepdim=True) * F.log_softmax(cols, dim=1)).sum(1).mean()
        loss_t2i = loss_t2i / (1 if generic_of is None else 2)
        loss_attr = sum(F.cross_entropy(h(img), attr[y, k]) + F.cross_entropy(h(txt), attr[:len(txt), k])
                        for k, h in enumerate(heads)) / len(heads)
        loss = 0.5 * (loss_i2t + loss_t2i) + args.attr_weight * loss_attr
        if pairs is not None:  # the image change of each pair retrieves its text change (directions.py)
            n0, P = len(y), args.pair_batch
            change = img_raw[n0 + P:n0 + 2 * P] - img_raw[n0:n0 + P]
            _, dirs = text_directions(txt_raw[:len(train_c)], plain_of)
            if args.family_changes:
                dirs = torch.cat([dirs, F.normalize(txt_raw[change_rows] - txt_raw[first["sphere"]], dim=-1)])
            loss_dir = direction_loss(change, dirs, pair_target[pi], dir_scale.exp(), both=args.direction_both)
            loss = loss + args.direction_weight * loss_dir
            if args.stretch_off:  # after the hand loss's images (2 or, with --hand-own, 4 per hand pair)
                S, s0 = len(si), n0 + 2 * P + (len(hi) * (4 if args.hand_own else 2) if args.hand_weight else 0)
                stretch_change = img_raw[s0 + S:s0 + 2 * S] - img_raw[s0:s0 + S]
                loss_off = hold_off_loss(stretch_change, dirs, dir_pos[torch.as_tensor(stretch_twist[si])])
                loss = loss + args.stretch_off * loss_off
            if args.opposite_sizes:  # opposite sizes' text changes pointed apart (directions.opposite_loss)
                opp_dirs = F.normalize(txt_raw[torch.as_tensor(opp_rows)] - txt_raw[torch.as_tensor(opp_plain)], dim=-1)
                loss_opp = opposite_loss(opp_dirs, torch.as_tensor(opp_pairs[:, 0]), torch.as_tensor(opp_pairs[:, 1]),
                                         args.opposite_margin)
                loss = loss + args.opposite_sizes * loss_opp
            if args.distinct_deforms:  # a deformation's text change apart from the noun's other attributes'
                dis_dirs = F.normalize(txt_raw[torch.as_tensor(dis_rows)] - txt_raw[torch.as_tensor(dis_plain)], dim=-1)
                # opposite_loss's hinge max(0, cos + M) with M = −margin: each pair's cosine held at most margin
                loss_dis = opposite_loss(dis_dirs, torch.as_tensor(dis_pairs[:, 0]), torch.as_tensor(dis_pairs[:, 1]),
                                         -args.distinct_margin)
                loss = loss + args.distinct_deforms * loss_dis
            if warps is not None:  # each warp's change held off its family's deformations' text changes
                Wn = len(wi)
                warp_change = img_raw[w0 + Wn:w0 + 2 * Wn] - img_raw[w0:w0 + Wn]
                each = [(j, r) for j, k in enumerate(warps["labels"][wi]) for r in warp_of[int(k)]]
                js, rs = (torch.tensor(v) for v in zip(*each))
                loss_warp = hold_off_loss(warp_change[js], dirs, dir_pos[rs])
                loss = loss + args.warp_off * loss_warp
            if contrast is not None:
                C = len(ci)
                pl, tw, sz = (img_raw[c0 + j * C:c0 + (j + 1) * C] for j in range(3))
                rows = dir_pos[torch.as_tensor(contrast["labels"][ci])]  # (C, 2): twisted, sized
                one_sided = _contrast_third(args) != "size"  # a warp or noise has no caption
                loss_con = contrast_loss(tw - pl, sz - pl, dirs[rows[:, 0]],
                                         None if one_sided else dirs[rows[:, 1]], dir_scale.exp())
                loss = loss + args.contrast_weight * loss_con
                if args.contrast_images:  # the captions' own cosines too: each picks its image of the three
                    caps = txt[torch.as_tensor(contrast["labels"][ci])]  # (C, 2, d): twisted, sized
                    loss_con_img = contrast_image_loss(*(F.normalize(e, dim=-1) for e in (pl, tw, sz)), caps[:, 0],
                                                       caps[:, 1], model.logit_scale.exp().clamp(max=100))
                    loss = loss + args.contrast_images * loss_con_img
            if growth is not None:
                G = len(gi)
                loss_growth = growth_loss(img_raw[len(img_raw) - G:] - img_raw[len(img_raw) - 2 * G:len(img_raw) - G], change)
                loss = loss + args.growth_weight * loss_growth
            if args.hand_weight:
                H = len(hi)
                mirrored = img_raw[n0 + 2 * P + H:n0 + 2 * P + 2 * H] - img_raw[n0 + 2 * P:n0 + 2 * P + H]
                keep = torch.arange(H) >= H // 2 if args.hand_keep else None  # the other pairs come second
                # "attributed": the plain captions detached ("none" detaches all of dirs in hand_loss); the
                # hand pairs' targets are rows of the caption changes, which come before the family changes
                hand_dirs = (text_directions(txt_raw[:len(train_c)], plain_of, fixed_plain=True)[1]
                             if args.hand_text == "attributed" else dirs)
                own = (img_raw[n0 + 2 * P + 3 * H:n0 + 2 * P + 4 * H] - img_raw[n0 + 2 * P + 2 * H:n0 + 2 * P + 3 * H]
                       if args.hand_own else None)
                loss_hand = hand_loss(mirrored, hand_dirs, pair_target[hi], keep, fixed_text=args.hand_text == "none",
                                      own_change=own)
                loss = loss + args.hand_weight * loss_hand
            if args.pair_generic and bool((gen_target[pi] >= 0).any()):  # the same change retrieves its generic one too
                gdirs = F.normalize(txt_raw[gen_rows] - txt_raw[gen_plain], dim=-1)
                loss_gen = F.cross_entropy(dir_scale.exp() * direction_logits(change, gdirs), gen_target[pi])
                loss = loss + args.pair_generic * loss_gen
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 5.0)
        opt.step()
        sched.step()
        acc = float((logits.argmax(1) == y).float().mean())
        if step % 10 == 0 or step == args.steps - 1:
            curve.append({"step": step, "loss": round(float(loss.detach()), 4), "train_acc": round(acc, 3),
                          "lr": sched.get_last_lr()[0], "time_s": round(time.time() - t1, 1)})
            if pairs is not None:
                curve[-1]["direction_loss"] = round(float(loss_dir.detach()), 4)
            if args.hand_weight:
                curve[-1]["hand_loss"] = round(float(loss_hand.detach()), 4)
            if args.opposite_sizes:
                curve[-1]["opposite_loss"] = round(float(loss_opp.detach()), 4)
            if args.distinct_deforms:
                curve[-1]["distinct_loss"] = round(float(loss_dis.detach()), 4)
            if warps is not None:
                curve[-1]["warp_loss"] = round(float(loss_warp.detach()), 4)
            if args.stretch_off:
                curve[-1]["stretch_off_loss"] = round(float(loss_off.detach()), 4)
            if contrast is not None:
                curve[-1]["contrast_loss"] = round(float(loss_con.detach()), 4)
                if args.contrast_images:
                    curve[-1]["contrast_image_loss"] = round(float(loss_con_img.detach()), 4)
            if growth is not None:
                curve[-1]["growth_loss"] = round(float(loss_growth.detach()), 4)
            bar.set_postfix(loss=f"{float(loss.detach()):.3f}", acc=f"{acc:.2f}")
        if args.eval_every and (step + 1) % args.eval_every == 0:
            model.eval()
            scores = retrieval(enc, *eval_sets["held_out_captions"])
            tqdm.write(f"step {step + 1}: held-out {json.dumps(scores)}")
            curve[-1]["held_out_image_to_text_R@1"] = scores["image_to_text_R@1"]
            curve[-1]["held_out_text_to_image_R@1"] = scores["text_to_image_R@1"]
            model.train()
    t_train = time.time() - t1
    model.eval()
    model.requires_grad_(False)
    scores = {name: retrieval(enc, *sets) for name, sets in eval_sets.items()}
    print(json.dumps(scores, indent=2))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to(torch.float16).contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(out / "bundled.safetensors"))
    meta = {
        "model_config": MODEL_CONFIG,
        "data": {"families": FAMILIES, "objects": OBJECT_FAMILIES if args.objects else (),
                 "sizes": SIZES, "deforms": DEFORMS, "surfaces": SURFACES,
                 "generic": GENERIC if args.generic else None,
                 "train_captions": train_caps, "held_out_captions": held_caps, "train_images": int(len(imgs)),
                 "shapes": args.shapes, "object_shapes": args.objects, "views_per_shape": args.views,
                 "render_res": args.res, "spp": args.spp,
                 "eval_images": {name: int(len(sets[0])) for name, sets in eval_sets.items()}},
        "settings": {k: v for k, v in vars(args).items() if k != "out"},
        "curve": curve,
        "scores": scores,
        "time_s": {"data": round(t_data, 1), "train": round(t_train, 1)}
        | ({"renders_reused": reused} if reused else {}),
        "torch": torch.__version__,
    }
    if init is not None:
        meta["init"] = init
    (out / "bundled.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {out / 'bundled.safetensors'} ({(out / 'bundled.safetensors').stat().st_size / 1e6:.1f} MB) "
          f"and {out / 'bundled.json'}; data {t_data:.0f} s, training {t_train:.0f} s")
    return report(out, eval_sets, args.reference_meshes)


def _init_record(path: str) -> dict:
    """What a run started from (``--init``): the weights' hash and their own run's settings, scores
    and times (from the bundled.json beside them), so that the chain of runs can be repeated."""
    import hashlib

    path = Path(path)
    if not path.is_file():
        raise SystemExit(f"--init {path}: no such weights file")
    rec = {"weights": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    meta_path = path.with_suffix(".json")
    if meta_path.is_file():
        prev = json.loads(meta_path.read_text())
        rec.update({k: prev[k] for k in ("settings", "scores_shipped", "time_s", "init") if k in prev})
        if "settings" in rec:
            rec["settings"].setdefault("rounded", 0.0)  # trained before edges could be rounded
    return rec


def _edges_note(settings: dict) -> str:
    """The data paragraph's sentence on rounded edges ('' for a run with sharp edges only)."""
    if not settings.get("rounded"):
        return ""
    note = (f"{settings['rounded']:.0%} of the boxes, cylinders, cones and pyramids have rounded edges "
            f"(superellipsoid exponent {ROUNDNESS[0]:g}–{ROUNDNESS[1]:g}, log-uniform).")
    if settings.get("rounded_captions"):
        note += (f" Plain ones (no size or modifier) with an exponent below {settings['rounded_captions']:g} are "
                 "captioned \"a rounded cube\" (cylinder, cone, pyramid); the plain captions keep the sharp and "
                 "nearly sharp ones.")
    if settings.get("plain_shapes"):
        note += f" {settings['plain_shapes']} more shapes are drawn from the captions without size or modifier."
    return note + "\n"


def _mild_note(settings: dict) -> str:
    """The data paragraph's sentence on mild attribute strengths ('' for a run without them)."""
    if not settings.get("mild"):
        return ""
    bands = ", ".join(f"{k} {lo:g}–{hi:g}" for k, (lo, hi) in MILD.items())
    return (f"{settings['mild']:.0%} of the shapes with a size or modifier have it at a mild strength, below "
            f"the usual range ({bands}; bumps, spikes and ridges at {MILD_SURFACE[0]:g}–{MILD_SURFACE[1]:g} of "
            "their height), captioned as the others: a plain caption's score falls off gradually as a shape "
            "departs from the plain shape.\n")


def _command(settings: dict) -> str:
    """The command line of a run's settings."""
    flags = []
    for k, v in settings.items():
        if k in ("cache", "threads", "out", "report_only", "reference_meshes") or v is None or v is False \
                or (k in ("objects", "held_out_objects", "generic", "pairs", "pair_mild", "pair_generic",
                          "family_changes", "faint_pairs", "hand_weight", "growth_pairs", "stretch_off", "opposite_sizes",
                          "distinct_deforms", "warp_pairs", "low_twists", "contrast", "contrast_images")
                    and not v) \
                or (k in ("contrast_weight", "contrast_images", "contrast_warps", "contrast_runs")
                    and not settings.get("contrast")) \
                or (k == "growth_weight" and not settings.get("growth_pairs")) \
                or (k == "opposite_margin" and not settings.get("opposite_sizes")) \
                or (k == "distinct_margin" and not settings.get("distinct_deforms")) \
                or (k == "warp_off" and not settings.get("warp_pairs")) \
                or (k == "change_mild" and not settings.get("family_changes")) \
                or (k == "hand_text" and (v == "both" or not settings.get("hand_weight"))) \
                or (k in ("pair_batch", "direction_weight", "direction_both") and not settings.get("pairs")):
            continue
        value = (" " + " ".join(map(str, v)) if isinstance(v, (list, tuple)) else "" if v is True
                 else f" {v!r}" if isinstance(v, float) else f" {v}")
        flags.append(f"--{k.replace('_', '-')}" + value)
    return "python training/train_bundled.py " + " ".join(flags)


def _times(time_s: dict) -> str:
    """'712 s of rendering, 1018 s of training' for a run's ``time_s``, naming the renders it read from
    ``--cache`` (made, and timed, by an earlier run)."""
    reused = time_s.get("renders_reused")
    names = reused and (reused[0] if len(reused) == 1 else ", ".join(reused[:-1]) + " and " + reused[-1])
    return (f"{time_s['data']:.0f} s of rendering"
            + (f", the {names} read from the `--cache` of an earlier run" if reused else "")
            + f", {time_s['train']:.0f} s of training")


def _splits(settings: dict) -> dict:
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


def _eval_captions(settings: dict) -> dict:
    """{split name: its captions}, without rendering."""
    out, splits = {}, _splits(settings)
    for name, split in splits.items():
        if split is None:
            out[name] = _generic_labels(splits["seen_object_captions_new_shapes"][0])[1]
        else:
            out[name] = [c[3] for c in split[0]]
    return out


def _eval_sets(settings: dict) -> dict:
    """{split: (images, labels, captions)}: the evaluation renders of a run with these settings (fixed
    seeds; ``_load_or_render`` caches them). Captions held out, seen captions on new shapes, and with
    objects the same two for the object families, the held-out parameter ranges (``objects.BANDS``)
    and the generic captions ('a tall object') of the seen objects' images."""
    rc = settings.get("rounded_captions", 0.0)
    eb = settings.get("elev_beta", REFERENCE_ELEV_BETA)  # weights trained before the elevations could change
    mild = settings.get("mild", 0.0)  # weights trained before attributes could be mild
    rounded = settings.get("rounded", 0.0)  # weights trained before edges could be rounded
    args = (settings["res"], settings["spp"])
    out, splits = {}, _splits(settings)
    for name, split in splits.items():
        if split is None:
            imgs, lab, _ = out["seen_object_captions_new_shapes"]
            gl, caps = _generic_labels(splits["seen_object_captions_new_shapes"][0])
            out[name] = (imgs, gl[lab], caps)
            continue
        cs, renders = split
        parts = [make_images(cs, 0, 1, *args, sd, f"render eval ({name.replace('_', ' ')}) {i + 1}", settings["camera"],
                             rounded, rc, elev_beta=eb, mild=mild, band=band) for i, (sd, band) in enumerate(renders)]
        out[name] = (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]), [c[3] for c in cs])
    return out


def report(out: Path, eval_sets: dict | None = None, reference_meshes: str | None = None) -> dict:
    """Score the *shipped* (float16) weights in ``out`` and write ``bundled.md`` and ``training_curve.png``.

    eval_sets : {name: (images, labels, captions)}; rendered again from bundled.json's settings when None.
    reference_meshes : folder of the reference meshes (``training/reference_meshes.py``), scored when it
        exists (they are never trained on).
    Adds "scores_shipped" to bundled.json; returns it.
    """
    from training.reference_meshes import reference_sets

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    meta = json.loads((out / "bundled.json").read_text())
    settings = meta["settings"]
    eval_sets = eval_sets or _eval_sets(settings)
    enc = ClipEncoder("bundled", str(out / "bundled.safetensors"), config=meta["model_config"])
    if reference_meshes:
        eval_sets = {**eval_sets, **reference_sets(reference_meshes, settings["res"], settings["spp"], settings["seed"])}
    shipped = {name: retrieval(enc, *sets) for name, sets in eval_sets.items()}
    meta["scores_shipped"] = shipped
    if settings.get("pairs"):
        meta["direction_scores_shipped"] = direction_scores(enc, *direction_eval(settings))
    (out / "bundled.json").write_text(json.dumps(meta, indent=1) + "\n")

    curve = meta["curve"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot([c["step"] for c in curve], [c["loss"] for c in curve])
    ax[0].set(xlabel="step", ylabel="training loss", title="loss")
    evals = [c for c in curve if "held_out_image_to_text_R@1" in c]
    ax[1].plot([c["step"] for c in curve], [c["train_acc"] for c in curve], label="train batch caption accuracy", alpha=0.6)
    for key, label in (("held_out_image_to_text_R@1", "held-out image→text R@1"),
                       ("held_out_text_to_image_R@1", "held-out text→image R@1")):
        pts = [c for c in evals if key in c]
        if pts:
            ax[1].plot([c["step"] for c in pts], [c[key] for c in pts], "o-", label=label)
    ax[1].set(xlabel="step", ylim=(0, 1), title="accuracy / recall")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "training_curve.png", dpi=90)
    plt.close(fig)

    d = meta["data"]
    rows = "\n".join(f"| {name.replace('_', ' ')} | {sc['n_captions']} | {sc['n_images']} | "
                     f"{sc['image_to_text_R@1']:.3f} | {sc['image_to_text_R@5']:.3f} | "
                     f"{sc['text_to_image_R@1']:.3f} | {sc['text_to_image_R@5']:.3f} |" for name, sc in shipped.items())
    directions_note = ""
    if "direction_scores_shipped" in meta:
        ds = meta["direction_scores_shipped"]
        directions_note = (
            f"\n**Directions** (the directional loss's: `training/directions.py`). {settings['pairs']} shapes were also "
            f"rendered plain and with an attribute from the same {settings['views']} views, and each step "
            f"{settings['pair_batch']} such pairs' image change E(attributed) − E(plain) was asked to retrieve its "
            f"caption's text change (weight {settings['direction_weight']:g}"
            + (f"; {settings['pair_mild']:.0%} of the " + ("" if settings.get("pair_mild_objects") else "primitives' ")
               + "pairs at a mild strength" if settings.get("pair_mild") else "")
            + ("; both ways, text change to image change too, in batches with two pairs of each family"
               if settings.get("direction_both") else "")
            + (f"; and, with weight {settings['pair_generic']:g}, its generic text change ('an object' → 'a tall "
               "object') among the generic ones" if settings.get("pair_generic") else "")
            + (f"; {settings['family_changes']} more pairs were a sphere and the sphere blended towards a cube, "
               f"cylinder, cone, pyramid or capsule ({settings['change_mild']:.0%} of them part of the way), whose "
               "text change is 'a sphere' → 'a cube' etc., the demo's own edit" if settings.get("family_changes")
               else "")
            + (f"; {settings['faint_pairs']} more pairs had their size or deformation at a faint strength, just off "
               "the plain shape (a 9–34° twist, a 10–35 % stretch: `families.FAINT`), where a run starts"
               + (f" (only {', '.join(settings['faint_only'])})" if settings.get("faint_only") else "")
               if settings.get("faint_pairs") else "")
            + (f"; each step's twisted pairs were also seen mirrored, the other hand's twist, whose image change "
               f"was pointed against the twist's text change (`directions.hand_loss`, weight "
               f"{settings['hand_weight']:g}), so that a twist has a slope at 0°"
               + ("; as many mirrored pairs of other attributes were held on their own text change"
                  if settings.get("hand_keep") else "")
               + ("; only twists without a size were mirrored (a mirror does not reverse a stretch)"
                  if settings.get("hand_unsized") else "")
               + ("; the same pairs unmirrored were pointed along their text change as much (the loss is half "
                  "the difference of the two hands' cosines)" if settings.get("hand_own") else "")
               + ({"attributed": "; the hand loss moved the attributed captions' embeddings, not the plain ones",
                   "none": "; the hand loss moved the image tower only (its text changes held fixed)"}
                  .get(settings.get("hand_text", "both"), ""))
               if settings.get("hand_weight") else "")
            + (f"; each step's stretched pairs were held at a zero cosine to their family's twist text change "
               f"(`directions.hold_off_loss`, weight {settings['stretch_off']:g}), so that a stretch buys no twist"
               if settings.get("stretch_off") else "")
            + (f"; the text changes of opposite sizes of each noun (\"a tall X\" against \"a flat X\" and \"a wide X\", "
               f"from \"an X\") were held at a cosine of at most −{settings.get('opposite_margin', 0.5):g} "
               f"(`directions.opposite_loss`, weight {settings['opposite_sizes']:g}), so that a stretch scores "
               "against \"flat\"" if settings.get("opposite_sizes") else "")
            + (f"; each noun's text changes of a deformation (\"an X\" → \"a twisted X\", bent, tapered) were held at "
               f"a cosine of at most {settings.get('distinct_margin', 0.2):g} to those of its other one-word attributes "
               f"(`train_bundled.distinct_rows`, `directions.opposite_loss`, weight {settings['distinct_deforms']:g}), "
               "so that a change a run makes for any attribute scores nothing on the twist"
               if settings.get("distinct_deforms") else "")
            + (f"; {settings['warp_pairs']} objects were rendered plain and with a part warped (`families.part_warp`: "
               "legs spread or bowed) from the same views, and each warp's image change was held at a zero cosine "
               "to its family's twisted, bent and tapered text changes (`directions.hold_off_loss`, weight "
               f"{settings.get('warp_off', 1.0):g}), so that a run buys no twist by spreading a chair's legs"
               if settings.get("warp_pairs") else "")
            + (f"; {settings['low_twists']:.0%} of the objects' \"a twisted X\" images were twisted 9–92° "
               "(`families.FAINT` and `MILD`, half each) instead of 92–149°, the angles a run passes through"
               if settings.get("low_twists") else "")
            + (f"; {settings['growth_pairs']} more pairs were one shape smaller and at full size in its framed "
               "views (a mesh a run grows, its source smaller), whose image change was held small against the "
               f"attribute pairs' (`directions.growth_loss`, weight {settings['growth_weight']:g}), so that growing "
               "the whole mesh buys no attribute" if settings.get("growth_pairs") else "")
            + ((f"; {settings['contrast']} objects were rendered plain, twisted and with a part warped (legs "
                "spread or bowed, `families.part_warp`) from the same views, and the twist's text change had "
                "to score the twist's change above the warp's (`directions.contrast_loss`, one-sided, weight "
                f"{settings.get('contrast_weight', 1.0):g}), so that a run asked for a twist gains less by "
                "spreading legs" if settings.get("contrast_warps") else
                f"; {settings['contrast']} objects were rendered plain, twisted and moved by a random smooth "
                "displacement (`families.smooth_displacement`) from the same views, and the twist's text change "
                "had to score the twist's change above the random one's (`directions.contrast_loss`, one-sided, "
                f"weight {settings.get('contrast_weight', 1.0):g}), so that a run asked for a twist gains less by "
                "any other change" if settings.get("contrast_noise") else
                f"; {settings['contrast']} objects were rendered plain, twisted (34–92°) and as a short run of "
                "the model asked for their twist had left them (its snapshots twisted less than `--max-twist`, "
                f"on procedural training objects: `training/run_negatives.py`, "
                f"{', '.join(f'`{Path(f).name}`' for f in settings['contrast_runs'])}) from the same views, and "
                "the twist's text change had to score the twist's change above the run's "
                f"(`directions.contrast_loss`, one-sided, weight {settings.get('contrast_weight', 1.0):g}), so that "
                "what the model's own runs make instead of a twist scores less" if settings.get("contrast_runs") else
                f"; {settings['contrast']} objects were rendered plain, twisted and with a size from the same "
                "views, and each text change had to score its own object's change above the other one "
                f"(`directions.contrast_loss`, weight {settings.get('contrast_weight', 1.0):g}), so that a run "
                "asked for a twist gains less by resizing")
               + (f", and each of the two changed captions had to pick its own image of the three (weight "
                  f"{settings['contrast_images']:g}, `directions.contrast_image_loss`)" if settings.get("contrast_images")
                  else "") if settings.get("contrast") else "")
            + f"). On {ds['n_pairs']} new pairs, one per "
            f"training caption with a size or modifier, among {ds['n_directions']} text changes: R@1 "
            f"{ds['change_to_text_change_R@1']:.3f}, R@5 {ds['change_to_text_change_R@5']:.3f}, mean cosine to "
            f"the own change {ds['mean_cosine_to_own_change']:.3f}.\n")
    objects_note = ""
    if d.get("objects"):
        objects_note = (f"\n{d['object_shapes']} more shapes (with the same views) are objects: {', '.join(d['objects'][:-1])} "
                        "(procedural families with their parts' sizes drawn from ranges, `training/objects.py`) and "
                        "spot the cow, with the same sizes and modifiers (surface detail along the vertex normals); "
                        "their parameters come from the first 80 % of each range, the last 20 % is held out.")
    if d.get("generic"):
        objects_note += (f" Every image also answers to its generic caption (\"a tall {d['generic']}\"), with "
                         f"weight {settings['generic']:g} in the image→text target.")
    if objects_note:
        objects_note += ("\n\n**Training meshes and their licences.** The primitives and the object families are "
                         "generated by this repository's code (`training/families.py`, `training/objects.py`; MIT, "
                         "as the package). Spot (`training/data/spot.obj`) is Keenan Crane's, from his 3D model "
                         "repository, released under CC0 1.0 (public domain). No other mesh is trained on; the "
                         "reference meshes of `../shared/meshes` (licences not all known) are used only for the "
                         "held-out rows below.\n")
    runs = [meta]  # this run, then the ones it went on from (--init), newest first
    while "init" in runs[-1]:
        runs.append(runs[-1]["init"])
    runs = [r for r in reversed(runs) if "settings" in r]
    # each stage's --init was the stage before's output (a path of that day); training/reproduce.py chains them
    stages = [f"`{_command({k: v for k, v in r['settings'].items() if k != 'init'})}` ({_times(r['time_s'])})"
              for r in runs]
    if len(stages) > 1:
        trained = ("Trained in stages, each starting from the weights of the one before:\n\n"
                   + "\n".join(f"{i + 1}. {st}" for i, st in enumerate(stages)) + "\n\n"
                   f"on 2 CPU cores (torch {meta['torch']}): {sum(r['time_s']['train'] for r in runs) / 3600:.1f} h "
                   f"of training in all.")
    else:
        trained = (f"Trained by `{_command(settings)}` ({_times(meta['time_s'])}) on 2 CPU cores "
                   f"(torch {meta['torch']}).")
    md = f"""# The bundled encoder

{trained} Weights: `bundled.safetensors` (float16); config, data, settings, the whole training curve
(of the last stage) and the scores: `bundled.json`.

**Model.** An open_clip CLIP: ViT image tower ({meta['model_config']['vision_cfg']}) with a convolutional
stem ({meta['model_config'].get('conv_stem')}, `mideform/guidance/encoders/stem.py`) in place of the patchify layer;
text transformer {meta['model_config']['text_cfg']}; embedding {meta['model_config']['embed_dim']}.

**Data.** {d['shapes']} procedural shapes ({', '.join(d['families'])}; sizes {', '.join(d['sizes'])};
modifiers {', '.join(d['deforms'] + d['surfaces'])}), {d['views_per_shape']} views each
({d['train_images']} images in all, {d['render_res']}² at {d['spp']} spp, `{settings['camera']}` cameras of
`mideform.render.cameras.sample_cameras`, its lights and random backgrounds), captioned from their parameters:
{len(d['train_captions'])} training captions. Held out: {len(d['held_out_captions'])} size + modifier
combinations whose captions are never trained on ({', '.join(d['held_out_captions'])}), rendered
{settings['held_out_instances']} times each from new shape instances.{objects_note}
{_edges_note(settings)}{_mild_note(settings)}
**Scores of the shipped float16 weights** (R@k: the right caption among the k best of that set's
captions, image→text per image; text→image: an image of that caption among the k best images):

| evaluation set | captions | images | image→text R@1 | R@5 | text→image R@1 | R@5 |
|---|---|---|---|---|---|---|
{rows}
{directions_note}
Reference rows (never trained on; only where `../shared/meshes` exists, `training/reference_meshes.py`):
"reference category" ranks the plain captions of all families for chair1–2, vase1–3 and donkey
(an animal); "reference attributes" ranks "a tall chair", "a twisted vase", … for the same meshes with
each size or modifier applied; "reference generic" ranks "a tall object", … for meshes of categories
the model never saw (shoes, guitar, fish, bird, hand, alien, bust).

![training curve](training_curve.png)
"""
    (out / "bundled.md").write_text(md)
    print(json.dumps(shipped, indent=2))
    return shipped


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--batch", type=int, default=96)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--warmup", type=int, default=150, help="steps of linear learning-rate warm-up (then cosine)")
    p.add_argument("--attr-weight", type=float, default=0.5, help="weight of the attribute heads' loss")
    p.add_argument("--shapes", type=int, default=6000)
    p.add_argument("--views", type=int, default=2)
    p.add_argument("--res", type=int, default=128)
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--held-out", type=int, default=24)
    p.add_argument("--held-out-instances", type=int, default=4)
    p.add_argument("--eval-every", type=int, default=500)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--camera", choices=("reference", "framed", "mixed"), default="framed",
                   help="camera distances: the deformation's, framed to the shape, or half and half")
    p.add_argument("--rounded", type=float, default=ROUNDED,
                   help="share of boxes, cylinders, cones and pyramids drawn with rounded edges (0: all sharp)")
    p.add_argument("--rounded-captions", type=float, default=0.0, metavar="P",
                   help="caption plain boxes, cylinders, cones and pyramids whose edge exponent is below P "
                        "'a rounded …' (0: off; the exponent runs from 4, well rounded, to 40, nearly sharp)")
    p.add_argument("--plain-shapes", type=int, default=0,
                   help="extra shapes drawn from the captions without size or modifier ('a cube', 'a sphere', …)")
    p.add_argument("--elev-beta", type=float, default=REFERENCE_ELEV_BETA,
                   help="camera elevations Beta(1, B)·60° (5: the reference's, 10° on average; 2: 20°)")
    p.add_argument("--mild", type=float, default=0.0, metavar="M",
                   help="share of shapes with a size or modifier drawn at a mild strength, below the usual "
                        "range (families.MILD; 0: off)")
    p.add_argument("--objects", type=int, default=0,
                   help="object shapes to render besides the primitives (training/objects.py and spot; 0: none)")
    p.add_argument("--held-out-objects", type=int, default=0,
                   help="object size + modifier combinations whose captions are held out")
    p.add_argument("--generic", type=float, default=0.0, metavar="G",
                   help="weight of each image's generic caption ('a tall object') in the image→text target (0: off)")
    p.add_argument("--pairs", type=int, default=0,
                   help="shapes rendered plain and with an attribute from the same cameras, for the direction "
                        "loss (training/directions.py; 0: off)")
    p.add_argument("--pair-mild", type=float, default=0.0, metavar="M",
                   help="share of the primitives' pairs with the attribute at a mild strength (families.MILD)")
    p.add_argument("--pair-mild-objects", action="store_true",
                   help="the objects' pairs at a mild strength too, at the --pair-mild rate (sizes and deformations)")
    p.add_argument("--pair-generic", type=float, default=0.0, metavar="W",
                   help="weight of a second direction loss: each pair's image change retrieves its generic text "
                        "change ('an object' → 'a tall object') among the generic ones (needs --generic)")
    p.add_argument("--family-changes", type=int, default=0, metavar="N",
                   help="also N family changes from the sphere (a sphere rendered plain and blended towards a cube, "
                        "cylinder, cone, pyramid or capsule: families.sphere_to) among the pairs, whose text change is "
                        "'a sphere' → 'a cube' etc. (needs --pairs; 0: off)")
    p.add_argument("--change-mild", type=float, default=0.5, metavar="M",
                   help="share of the family changes blended only part of the way (families.CHANGE_MILD)")
    p.add_argument("--faint-pairs", type=int, default=0, metavar="N",
                   help="N more pairs at families.FAINT's strengths (a 9–34° twist, a 10–35%% stretch: a run's "
                        "first steps), primitives and objects, sizes and deformations; they join --pairs")
    p.add_argument("--chiral-twists", action="store_true",
                   help="never mirror a twisted shape's image (its mirror is the other hand's twist), so that "
                        "'twisted' can prefer the hand every training twist has")
    p.add_argument("--faint-only", nargs="+", choices=SIZES + DEFORMS, metavar="MODIFIER",
                   help="the faint pairs only of these sizes or deformations (e.g. twisted; default: all)")
    p.add_argument("--hand-weight", type=float, default=0.0, metavar="W",
                   help="weight of a loss that points each mirrored twisted pair's image change against its text "
                        "change (directions.hand_loss: 'twisted' gets a hand, so that a run's twist has a slope "
                        "at 0°; needs --pairs; 0: off)")
    p.add_argument("--hand-keep", action="store_true",
                   help="with --hand-weight, as many mirrored pairs of other sizes and deformations, whose image "
                        "change is held on its own text change (a mirror changes no proportion)")
    p.add_argument("--hand-unsized", action="store_true",
                   help="with --hand-weight, mirror only the twisted pairs without a size ('a twisted vase', not "
                        "'a tall twisted vase'): a mirror reverses the twist but not the stretch, whose text "
                        "change a sized twist's holds too")
    p.add_argument("--hand-own", action="store_true",
                   help="with --hand-weight, the same twisted pairs unmirrored too, whose image change the loss "
                        "points along their text change as much as it points the mirrored one against it "
                        "(directions.hand_loss's own_change)")
    p.add_argument("--stretch-off", type=float, default=0.0, metavar="W",
                   help="weight of a loss that holds each stretched pair's image change ('a tall vase') at a zero "
                        "cosine to its family's twist text change ('a twisted vase'), so that a run asked for a "
                        "twist cannot buy it by stretching (directions.hold_off_loss; needs --pairs; 0: off)")
    p.add_argument("--opposite-sizes", type=float, default=0.0, metavar="W",
                   help="weight of a loss pointing the text changes of opposite sizes of a noun apart, 'a tall X' "
                        "against 'a flat X' and 'a wide X' (directions.opposite_loss); needs --pairs; 0: off")
    p.add_argument("--opposite-margin", type=float, default=0.5, metavar="M",
                   help="--opposite-sizes holds each pair's cosine at most -M")
    p.add_argument("--low-twists", type=float, default=0.0, metavar="S",
                   help="share of the training objects' 'a twisted X' images twisted 9-92 degrees (families.FAINT and "
                        "MILD, half each) instead of 92-149: the angles a run passes through; needs --objects")
    p.add_argument("--warp-pairs", type=int, default=0, metavar="N",
                   help="render N objects plain and with a part warped (families.part_warp: legs spread or bowed), "
                        "whose image change is held off their family's twisted, bent and tapered text changes; "
                        "needs --pairs; 0: off")
    p.add_argument("--warp-off", type=float, default=1.0, metavar="W", help="weight of --warp-pairs' loss")
    p.add_argument("--distinct-deforms", type=float, default=0.0, metavar="W",
                   help="weight of a loss holding each noun's text change of a deformation ('a twisted X' from "
                        "'an X'; bent, tapered) apart from its other one-word attributes' (train_bundled.distinct_rows); "
                        "needs --pairs; 0: off")
    p.add_argument("--distinct-margin", type=float, default=0.2, metavar="M",
                   help="--distinct-deforms holds each pair's cosine at most M")
    p.add_argument("--contrast", type=int, default=0, metavar="N",
                   help="N objects rendered plain, twisted and with a size from the same cameras: each twist's text "
                        "change must score the twist's image change above the same object's size change, and the "
                        "size's the other way (directions.contrast_loss; trial J, not used by the shipped weights)")
    p.add_argument("--contrast-weight", type=float, default=1.0, metavar="W", help="weight of --contrast's loss")
    p.add_argument("--contrast-warps", action="store_true",
                   help="with --contrast: the third image has a part warped (families.part_warp) instead of a size, "
                        "and the twist's text change must score the twist's change above the warp's (trial R)")
    p.add_argument("--contrast-noise", action="store_true",
                   help="with --contrast: the third image is the object moved by a random smooth displacement "
                        "(families.smooth_displacement), and the twist's text change must score the twist's change "
                        "above it (trial U)")
    p.add_argument("--contrast-runs", nargs="+", default=None, metavar="FILE",
                   help="with --contrast: the third image is a snapshot of a model's own run asked for a twist "
                        "(training/run_negatives.py's FILEs, procedural training objects: one per round of "
                        "mining), and the twist's text change must score the twist's change above the run's "
                        "(trials V–Y)")
    p.add_argument("--contrast-images", type=float, default=0.0, metavar="W",
                   help="with --contrast: each of the two changed captions must also pick its own image among the "
                        "object's three, with weight W (directions.contrast_image_loss)")
    p.add_argument("--growth-pairs", type=int, default=0, metavar="N",
                   help="N pairs of one shape smaller and at full size in its framed views (a run that grows its "
                        "mesh sees its source smaller), whose image change is held small against the attribute "
                        "pairs' (directions.growth_loss); needs --pairs; 0: off")
    p.add_argument("--growth-weight", type=float, default=1.0, metavar="W", help="weight of --growth-pairs' loss")
    p.add_argument("--hand-text", choices=("both", "attributed", "none"), default="both",
                   help="with --hand-weight, which captions' embeddings the hand loss may move: both of each "
                        "text change's, the attributed one only ('a twisted vase', not the 'a vase' that the "
                        "noun's other changes share), or none (the image tower only)")
    p.add_argument("--pair-batch", type=int, default=16, help="pairs per step")
    p.add_argument("--direction-weight", type=float, default=1.0, help="weight of the direction loss")
    p.add_argument("--direction-both", action="store_true",
                   help="the direction loss both ways (text change → image change too), with batches holding two "
                        "pairs of each family (directions.direction_loss, pair_batch)")
    p.add_argument("--reference-meshes", default=str(Path(__file__).resolve().parents[2] / "shared" / "meshes"),
                   help="folder of the reference meshes to score on (held out; skipped when absent)")
    p.add_argument("--init", help="weights (.safetensors) to start from instead of a random initialisation; "
                                  "the bundled.json beside them is recorded as the previous stage")
    p.add_argument("--out", default="mideform/weights")
    p.add_argument("--cache", help="npz file to keep the rendered data set in (reused when settings match)")
    p.add_argument("--report-only", action="store_true",
                   help="only score the weights already in --out and write bundled.md / training_curve.png")
    args = p.parse_args()
    if args.report_only:
        report(Path(args.out), reference_meshes=args.reference_meshes)
    else:
        train(args)


if __name__ == "__main__":
    main()
