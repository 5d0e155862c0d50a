"""Which way do the demo's two CLIP terms pull a shape for "a tall X"? A static probe.

    python benchmarks/direction_probe.py [--weights A.safetensors B.safetensors …] [--views 12]
        [--mesh PATH --noun vase] [--twists -15 0 15 --stretches] [--grows 1.2] [--splays 0.15 0.3]
        [--runs RUN/snapshots/iter_00025.obj RUN/result.obj] [--noise 0.02 0.05 --noise-draws 6]
        [--attributes twisted bent spiky] [--seeds 1 2 3]

The unit sphere (or ``--mesh``, normalised as a run normalises it, y up) stretched along y by s
(s < 1 flatter, s > 1 taller), twisted about y by a degrees from bottom to top, and grown by g in
every direction (framed views show a grown mesh as before, and its plain shape is framed to its own
size, so its directional column is about 0; before runs framed the source to its own size, the
plain shape looked smaller, and "a twisted chair" scored a grown chair1 0.116), is
rendered from the demo preset's cameras (framed to the deformed shape, half of them from below and
upside down; the plain shape framed to its own size, as a run frames its source),
and for the sphere also blended towards the cube (the demo's "a cube" from "a sphere"),
and for each prompt the two CLIP terms of ``guidance.clip.losses`` are scored as a run scores them: the
cosine of the views to the prompt, and the directional cosine of the image change (against the
plain shape seen from the same cameras) to the text change from "a/an X". A run driven by "a tall X"
grows only if both columns rise with s on both sides of 1; a model whose directional column is
higher below 1 than above it pulls the shape flat. ``--splays a``: the shape with the part below
0.45 of its height pushed out from the y axis, most at the bottom, by up to a of its half size
(``families.part_warp``; a chair's legs spread), a change that no caption names, so that its
directional columns should be about 0. ``--runs``: meshes a run wrote from ``--mesh`` (its snapshots,
its result: the same vertices), as a run sees them, so that what a run made is scored beside the
straight deformations. ``--noise c``: random smooth deformations (``smooth_noise``: ``families.smooth_displacement``'s
sums of low-frequency sines) each scaled to the identity cost c, one row the mean of ``--noise-draws`` of them
and one their highest score: a change that no caption names, so that a model whose directional
column is well above 0 here has a text change that any change satisfies, and its runs need not make
the attribute (trial T's "a twisted chair" scored random changes as much as a 45° twist, in the
bundled model's trial notes, in the repository history before 0.2.0). ``--attributes``: the prompts' attributes (default tall, flat, twisted).
The second column is what the run's identity regulariser charges for each mesh: α·(mean (J − I)² of
the deformed mesh's Jacobians G·V, less the source's), α the demo preset's, G the source's
gradient operator (the least a run's Jacobians can cost to make that mesh, near enough). A run buys the
score a deformation's directional column gives at the cost this column gives, so that the ratio of
the two says which change a run makes first (on chair2, legs spread by 0.15 cost 0.0038 and score
0.19 on "a twisted chair"; a 15° twist costs 0.0048 and scores 0.08).
One table per weights file (default: the shipped).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

# the repository root, so that training.families imports when this file is run as a script
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mideform.config import resolve_config
from mideform.io import load_mesh
from mideform.geometry import normalize
from mideform.geometry.jacobians import gradient_operator, jacobians
from mideform.geometry.shapes import icosphere
from mideform.guidance.clip.losses import clip_loss, delta_clip_loss
from mideform.optimize.losses import identity_loss
from mideform.render.cameras import sample_cameras, scaled
from mideform.render.colour import linear_to_srgb
from mideform.render.renderer import Renderer
from training.families import family_surface, part_warp, smooth_displacement, twist_about_y

STRETCH = (0.6, 0.8, 0.9, 1.1, 1.25, 1.6)
TWIST = (30, 60, 120)  # degrees from bottom to top
CUBE = (0.25, 0.5, 0.75)  # blend from the sphere to its projection onto the cube
ATTRIBUTES = ("tall", "flat", "twisted")
GROW = (1.2,)  # the whole shape scaled: no attribute changes, so its directional column should be about 0


def embed(enc, renderer, V: np.ndarray, cams, seed: int) -> torch.Tensor:
    """Raw image embeddings (k,d) of V (n,3) from cameras ``cams``."""
    rng = np.random.default_rng(seed)
    Vt = torch.tensor(V, dtype=torch.float32)
    with torch.no_grad():
        imgs = [renderer.render(Vt, c, renderer.random_background(rng), seed=i) for i, c in enumerate(cams)]
        return enc.encode_image(linear_to_srgb(torch.stack(imgs).permute(0, 3, 1, 2)))


def identity_cost(P: np.ndarray, F0: np.ndarray, alpha: float):
    """V (n,3) -> α·(identity_loss(G V) − identity_loss(G P)): what a run's identity regulariser
    charges for turning P (n,3), F0 (m,3) into V, through the Jacobians G V of V (G: the run's
    ``gradient_operator`` of P, igl.grad with degenerate faces' rows zeroed)."""
    G = gradient_operator(P, F0)

    def loss(V: np.ndarray) -> float:
        return float(identity_loss(torch.from_numpy(jacobians(G, V))))

    plain = loss(P)
    return lambda V: alpha * (loss(V) - plain)


def smooth_noise(P: np.ndarray, cost, target: float, rng) -> np.ndarray:
    """P (n,3) plus ``families.smooth_displacement`` scaled so that ``cost(V)`` (``identity_cost``'s)
    is ``target``. Returns V (n,3)."""
    D = smooth_displacement(P, rng)
    lo, hi = 0.0, 1.0
    while cost(P + hi * D) < target:
        hi *= 2
    for _ in range(40):  # the cost is a quadratic in the amplitude, 0 at 0: bisect to its crossing
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cost(P + mid * D) < target else (lo, mid)
    return P + hi * D


def probe(enc, views: int, res: int, P: np.ndarray, F0: np.ndarray, noun: str, seed: int = 1,
          stretch=STRETCH, twist=TWIST, grow=(), splay=(), runs=(), attributes=ATTRIBUTES,
          alpha: float | None = None, noise=(), noise_draws: int = 6) -> list[dict]:
    """One row per deformation of P (n,3), F0 (m,3): its identity cost (``identity_cost``; ``alpha``,
    default the demo preset's) and the cosine and directional scores of each prompt.
    ``twist``: signed degrees (a negative twist is the other hand's; 0 is the plain shape); ``grow``:
    factors of the whole shape; ``splay``: amounts of ``part_warp``'s spread of the lower part;
    ``runs``: (name, V (n,3)) of meshes of P's vertices in P's frame; ``noise``: identity costs of
    ``smooth_noise``'s deformations, ``noise_draws`` of each (the same draws for every camera seed),
    given as two rows, their mean and their highest score."""
    alpha = resolve_config("demo").alpha if alpha is None else alpha
    cost = identity_cost(P, F0, alpha)
    base = f"{'an' if noun[0] in 'aeiou' else 'a'} {noun}"
    prompts = tuple(f"a {a} {noun}" for a in attributes) + (("a cube",) if noun == "sphere" else ())
    renderer = Renderer(P, F0, res=res, spp=4)
    text = {p: enc.encode_text([p])[0] for p in prompts + (base,)}
    rows = []
    shapes = [(f"×{s:g}", P * [1.0, s, 1.0]) for s in stretch] + [(f"{a:g}°", twist_about_y(P, np.radians(a))) for a in twist]
    shapes += [(f"grown ×{g:g}", P * g) for g in grow]
    shapes += [(f"splay {a:g}", part_warp(P, np.random.default_rng(0), "splay", amount=a, cut=0.45, top=False,
                                          inward=False)) for a in splay]
    shapes += list(runs)
    shapes += [(f"noise {c:g} #{k}", smooth_noise(P, cost, c, np.random.default_rng(k)))
               for c in noise for k in range(noise_draws)]
    if noun == "sphere":
        on_cube = family_surface("box", P / np.linalg.norm(P, axis=1, keepdims=True))  # each point pushed out onto the cube
        shapes += [(f"cube {t:.0%}", (1 - t) * P + t * on_cube) for t in CUBE]
    plain_extent = float(np.abs(P).max())
    for name, V in shapes:
        extent = float(np.abs(V).max())
        cams = sample_cameras(np.random.default_rng(seed), views, extent=extent, framed=True, flip=0.5)
        own = [scaled(c, plain_extent / extent) for c in cams]  # the plain framed to its own size, as a run's
        img, src = embed(enc, renderer, V, cams, seed), embed(enc, renderer, P, own, seed)
        row = {"deformation": name, f"identity cost (α {alpha:g})": cost(V)}
        for p in prompts:
            row[f"cos '{p}'"] = float(-clip_loss(F.normalize(img, dim=-1), F.normalize(text[p], dim=-1)))
            row[f"dir '{p}'"] = float(-delta_clip_loss(img, src, text[p], text[base]))
        rows.append(row)
    for c in noise:
        draws = [r for r in rows if r["deformation"].startswith(f"noise {c:g} #")]
        rows = [r for r in rows if r not in draws]
        for what, pick in (("mean", np.mean), ("highest", np.max)):
            rows.append({k: f"noise {c:g} ({what} of {len(draws)})" if k == "deformation" else
                         float(pick([d[k] for d in draws])) for k in draws[0]})
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", nargs="+", default=[None], help="bundled-architecture weights (default: the shipped)")
    p.add_argument("--views", type=int, default=12)
    p.add_argument("--res", type=int, default=128)
    p.add_argument("--mesh", help="a mesh (y up) instead of the sphere")
    p.add_argument("--noun", default="sphere", help="the noun of the prompts: 'a tall NOUN' from 'a/an NOUN'")
    p.add_argument("--twists", nargs="*", type=float, default=TWIST,
                   help="twists in degrees, signed (the other hand's below 0; 0: the plain shape; none: no rows)")
    p.add_argument("--stretches", nargs="*", type=float, default=STRETCH, help="stretches along y (none: no rows)")
    p.add_argument("--grows", nargs="*", type=float, default=GROW,
                   help="factors of the whole shape (a run that grows its mesh; none: no rows)")
    p.add_argument("--splays", nargs="*", type=float, default=(),
                   help="amounts of a spread of the lower part (families.part_warp; none: no rows)")
    p.add_argument("--runs", nargs="*", default=(), metavar="MESH",
                   help="meshes a run wrote from --mesh (snapshots, result), scored as rows")
    p.add_argument("--noise", nargs="*", type=float, default=(), metavar="COST",
                   help="random smooth deformations at these identity costs (none: no rows)")
    p.add_argument("--noise-draws", type=int, default=6, help="random deformations at each --noise cost")
    p.add_argument("--attributes", nargs="+", default=ATTRIBUTES, help="the prompts' attributes: 'a ATTR NOUN'")
    p.add_argument("--seeds", nargs="+", type=int, default=[1], help="camera seeds; the table is their mean")
    a = p.parse_args()
    if a.runs and not a.mesh:
        raise SystemExit("--runs needs the --mesh they were made from")
    if a.noise and (a.noise_draws < 1 or min(a.noise) <= 0):
        raise SystemExit("--noise needs costs above 0 and --noise-draws of at least 1")
    runs = ()
    if a.mesh:
        m = load_mesh(a.mesh)
        (P, frame), F0 = normalize(m.V), m.F
        # a run writes its meshes in the input's frame and file order: back to the source's, then normalised alike
        runs = []
        for r in a.runs:
            V_file = load_mesh(r).V_file
            if V_file.shape != m.V_file.shape:
                raise SystemExit(f"{r} has {len(V_file)} vertices, {a.mesh} {len(m.V_file)}: --runs needs meshes a run "
                                 "wrote from --mesh")
            run_dir = Path(r).resolve().parent
            run_dir = run_dir.parent if run_dir.name == "snapshots" else run_dir
            name = f"{run_dir.name}/{Path(r).stem}"  # the run's folder and the file: result, iter_00025
            runs.append((name, frame.apply(V_file[m.vertex_map])))
    else:
        P, F0 = icosphere(3)
    from mideform.guidance.clip.encoders.specs import bundled_encoder

    for w in a.weights:
        enc = bundled_encoder(weights=w or None)
        tables = [probe(enc, a.views, a.res, P, F0, a.noun, s, a.stretches, a.twists, a.grows, a.splays, runs,
                        a.attributes, noise=a.noise, noise_draws=a.noise_draws) for s in a.seeds]
        rows = [{k: v if k == "deformation" else float(np.mean([t[i][k] for t in tables])) for k, v in row.items()}
                for i, row in enumerate(tables[0])]
        print(f"\n{Path(w).resolve() if w else 'shipped weights'}: {a.mesh or 'sphere'}\n")
        print("| " + " | ".join(rows[0]) + " |\n|" + "---|" * len(rows[0]))
        for r in rows:
            print("| " + " | ".join(f"{v:.4f}" if k != "deformation" else v for k, v in r.items()) + " |")


if __name__ == "__main__":
    main()
