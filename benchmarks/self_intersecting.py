"""Meshes that already intersect themselves: how much of an edit the no-new-intersection rule keeps.

    python benchmarks/self_intersecting.py [--seeds 0 1] [--iters N] [--out out/self_intersecting] [--json PATH]
                                           [--resume]

Downloaded meshes often cross themselves: parts pushed through each other (horns through a head, a
pin through a ball, legs through a body). For each such mesh, with ``--preset demo`` and the
bundled encoder:
- a whole-mesh attribute edit, "a tall …" (measure: height/width, result over source), per seed;
- one region run (the top half of the mesh free; measure: the largest move inside the region,
  as a share of the box diagonal), seed 0;
- one crumpling run, seed 0: vertex offsets at a learning rate of 0.2 for 3 iterations (2 views
  at 48 pixels), an edit that crosses itself nearly everywhere once exaggerated.
Each run's ``summary.json`` says how its result was written (``intersections``: mode, s,
the share of faces at full strength, the edit kept); the raw result, as the optimiser made it,
is ``mideform apply RUN --strength 1 --allow-intersections``, and its measure is reported beside
the written one. Each run is also applied at strengths 1, 3 and 6 (``mideform apply``), and the
crossing pairs and flipped faces of what is written there are counted.

Meshes: a 1,280-face sphere with a rod through it and an insect whose legs and head cross its body
(both made here), and, where ``../shared/meshes`` exists, spot with two horns through its head
(the mesh is only read there, never shipped).
Writes ``benchmarks/results/self_intersecting.json``, which ``scripts/docs_tables.py`` renders.
"""
from __future__ import annotations

import argparse
import datetime
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

import mideform
from mideform.evaluate.metrics import aspect_ratio
from scipy.sparse.csgraph import dijkstra

from mideform.geometry.intersections import group_pairs, intersecting_pairs, welded_faces
from mideform.geometry.source_crossings import NEAR_RADIUS, edge_graph
from mideform.geometry.orientation import flipped_faces
from mideform.geometry.shapes import cube, icosphere
from mideform.io import load_mesh, write_obj
from mideform.run.outputs import write_json
from mideform.run import apply_run, deform

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JSON = ROOT / "benchmarks" / "results" / "self_intersecting.json"
SHARED = ROOT.parent / "shared" / "meshes"


def pinned_sphere():
    """A 1,280-face unit sphere with a 0.16×0.16×2.6 rod through it along z: two crossings."""
    V, F = icosphere(3)
    R, RF = cube(2, size=1.0)
    R = R * [0.16, 0.16, 2.6] + [0.1, 0.2, 0.0]
    return np.vstack([V, R]), np.vstack([F, RF + len(V)])


def horned_spot():
    """spot (y up, head towards −z) with two horns, thin ellipsoids half inside its head."""
    m = load_mesh(SHARED / "spot.obj")
    H, HF = icosphere(2)
    parts, faces, n = [m.V], [m.F], len(m.V)
    for x in (-0.13, 0.13):
        parts.append(H * [0.05, 0.22, 0.05] + [x, 0.78, -0.42])
        faces.append(HF + n)
        n += len(H)
    return np.vstack(parts), np.vstack(faces)


def insect():
    """A 880-face insect: an ellipsoid body along x, a head half inside it, six legs through it."""
    body, body_f = icosphere(2)
    ball, ball_f = icosphere(1)
    parts = [(body * [0.9, 0.35, 0.35], body_f), (ball * 0.25 + [0.95, 0.05, 0.0], ball_f)]
    parts += [(ball * [0.05, 0.05, 0.45] + [x, -0.2, 0.4 * side], ball_f) for x in (-0.5, 0.0, 0.5) for side in (-1, 1)]
    offsets = np.cumsum([0] + [len(P) for P, _ in parts[:-1]])
    return np.vstack([P for P, _ in parts]), np.vstack([PF + k for (_, PF), k in zip(parts, offsets)])


MESHES = {"pinned_sphere": (pinned_sphere, "a tall sphere", "a sphere"),
          "insect": (insect, "a tall object", "an object"),
          "horned_spot": (horned_spot, "a tall cow", "a cow")}
STRENGTHS = (1.0, 3.0, 6.0)
CRUMPLE = dict(param="vertices", lr=0.2, iters=3, views=2, res=48)  # an edit that crosses itself once exaggerated


def pair_radii(V0, V, F) -> np.ndarray:
    """Per crossing pair (f, g) of (V, F): the smallest ``radius`` (a fraction of the source's box
    diagonal) at which ``source_crossings`` would call it the source's own, the ring floor left
    out: min over the source's pairs (a, b) of max(d(f, a), d(g, b)), either way round, d the
    edge-path distance between the faces' nearest corners on the source. Empty for a clean V."""
    pairs, source = intersecting_pairs(V, F), intersecting_pairs(V0, F)
    if len(pairs) == 0 or len(source) == 0:
        return np.full(len(pairs), np.inf)
    FL = welded_faces(V0, F)
    graph = edge_graph(V0, FL)
    faces = np.unique(source)
    corners = np.unique(FL[faces])
    to_face = dijkstra(graph, directed=False, indices=corners)[:, FL].min(axis=2)  # (corners, m): nearest corner
    at = np.searchsorted(corners, FL[faces])  # (s, 3) rows of each crossing face's corners
    d = to_face[at].min(axis=1)  # (s, m): d(a, f)
    a, b = np.searchsorted(faces, source[:, 0]), np.searchsorted(faces, source[:, 1])
    f, g = pairs[:, 0], pairs[:, 1]
    one = np.maximum(d[a][:, f], d[b][:, g])  # (j, k)
    other = np.maximum(d[a][:, g], d[b][:, f])
    return np.minimum(one, other).min(axis=0) / float(np.linalg.norm(np.ptp(V0, axis=0)))


def _radii(r) -> dict:
    finite = r[np.isfinite(r)]
    return {"pairs": int(len(r)), "median": float(np.median(finite)) if len(finite) else None,
            "p99": float(np.quantile(finite, 0.99)) if len(finite) else None,
            "max": float(finite.max()) if len(finite) else None,
            "beyond_radius": int((r > NEAR_RADIUS).sum())}


def top_half(V) -> str:
    lo, hi = V.min(axis=0), V.max(axis=0)
    mid = 0.5 * (lo[1] + hi[1])
    pad = 0.01 * (hi - lo)
    return "box:" + ",".join(f"{x:.6g}" for x in (*(lo - pad)[:1], mid, (lo - pad)[2], *(hi + pad)))


def _measure(kind, V0, V, region_mask):
    if kind in ("tall", "crumple"):
        return aspect_ratio(V) / aspect_ratio(V0)
    diagonal = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    return float(np.linalg.norm(V - V0, axis=1)[region_mask].max() / diagonal)


def one_run(name, mesh_path, V0, F, prompt, base, out, seed, kind, iters, resume=False):
    settings = dict(preset="demo", seed=seed, progress=False, figures=False, resume=resume)
    if iters:
        settings["iters"] = iters
    if kind == "crumple":
        settings.update(CRUMPLE)
    region_mask = None
    if kind == "region":
        spec = top_half(V0)
        settings["region"] = spec
        box = np.array([float(t) for t in spec[4:].split(",")])
        region_mask = np.all((V0 >= box[:3]) & (V0 <= box[3:]), axis=1)
    t0 = time.perf_counter()
    summary = deform(mesh_path, prompt, base, out, **settings)
    wall = time.perf_counter() - t0
    written = load_mesh(Path(out) / "result.obj").V_file
    raw_path = Path(out) / "raw.obj"
    raw_path.unlink(missing_ok=True)
    apply_run(out, [1.0], raw_path, figures=False, allow_intersections=True)
    raw = load_mesh(raw_path).V_file
    rec = summary["intersections"]
    slide = _radii(pair_radii(V0, raw, F))  # how far the raw result's crossings lie from the source's
    at = {}
    for s in STRENGTHS:
        path = Path(out) / f"strength_{s:g}.obj"
        path.unlink(missing_ok=True)
        applied = apply_run(out, [s], path, figures=False)["intersections"][0]
        V = load_mesh(path).V_file
        at[f"{s:g}"] = {"pairs": int(len(intersecting_pairs(V, F))), "flipped_faces": flipped_faces(V0, V, F),
                        "mode": applied["mode"], "kept": applied["kept"], "s": applied["s"]}
    return {"mesh": name, "kind": kind, "prompt": prompt, "seed": seed, "dir": str(out), "wall_time_s": wall,
            "source_intersections": int(group_pairs(intersecting_pairs(V0, F), F)[1]),
            "source_pairs": rec["source_pairs"], "mode": rec["mode"], "s": rec["s"],
            "full_strength_share": rec["full_strength_share"], "kept": rec["kept"],
            "new_intersections": rec["new_intersections"]["count"], "new_pairs_set_difference": rec["new_pairs_before"],
            "moved_source_intersections": rec["new_intersections"]["moved_source_intersections"],
            "flipped_faces": rec.get("flipped_faces"), "applied": at, "raw_pair_radii": slide,
            "measure_raw": _measure(kind, V0, raw, region_mask), "measure_written": _measure(kind, V0, written, region_mask)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--iters", type=int)
    p.add_argument("--out", default="out/self_intersecting")
    p.add_argument("--json", default=str(DEFAULT_JSON), metavar="PATH")
    p.add_argument("--resume", action="store_true", help="finished runs in --out are written again, not run again")
    args = p.parse_args(argv)
    started, t0 = datetime.datetime.now().isoformat(timespec="seconds"), time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for name, (make, prompt, base) in MESHES.items():
        if name == "horned_spot" and not (SHARED / "spot.obj").is_file():
            print(f"skipping {name}: {SHARED} is not here", file=sys.stderr)
            continue
        V0, F = make()
        mesh_path = out / f"{name}.obj"
        write_obj(mesh_path, V0, F)
        for seed in args.seeds:
            runs.append(one_run(name, mesh_path, V0, F, prompt, base, out / f"{name}_tall_s{seed}", seed, "tall",
                                args.iters, args.resume))
            print(json.dumps(runs[-1]), flush=True)
        for kind in ("region", "crumple"):
            runs.append(one_run(name, mesh_path, V0, F, prompt, base, out / f"{name}_{kind}_s{args.seeds[0]}",
                                args.seeds[0], kind, args.iters if kind == "region" else None, args.resume))
            print(json.dumps(runs[-1]), flush=True)
    write_json(args.json, {"benchmark": "self_intersecting", "mideform_version": mideform.__version__,
                           "near_radius": NEAR_RADIUS, "strengths": list(STRENGTHS),
                           "command": "python benchmarks/self_intersecting.py " + shlex.join(argv or sys.argv[1:]),
                           "started": started, "wall_time_s": time.perf_counter() - t0, "runs": runs})


if __name__ == "__main__":
    main()
