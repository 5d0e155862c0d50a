"""Remeshing during a run (--remesh), with the bundled model: what it does to shape and triangles.

    python benchmarks/remesh_quality.py [--seeds 0,1,2] [--out /tmp/remesh_runs] [--json FILE]

Two edits, each with and without ``--remesh 50 --remesh-length 1``, over several seeds (the demo
preset, 200 iterations, base prompt "a sphere" as the demo's):
- "a tall sphere" on the demo sphere (1,280 faces): height over width, and the triangles' quality:
  each edge's length over the target (the source's mean edge length: --remesh-length 1), median and
  95th percentile, and the smallest angle;
- "a cube" on a coarse icosphere (level 1, 80 faces): the Chamfer distance to a cube
  (``chamfer_to_cube``), before and after, and its reduction.
Also seconds per iteration and the share of the run's time the remeshes took (summary.json's
segments). Prints one table (mean ± standard deviation over the seeds) and writes the rows to --json.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mideform import deform
from mideform.evaluate.metrics import aspect_ratio, chamfer_to_cube
from mideform.geometry.shapes import icosphere
from mideform.io import load_mesh

EDITS = {  # name: (prompt, icosphere level)
    "tall sphere": ("a tall sphere", 3),
    "cube": ("a cube", 1),
}
BASE_PROMPT = "a sphere"  # as the demo and benchmarks/quality.py
REMESH = dict(remesh=50, remesh_length="1", remesh_iters=2)


def edge_lengths(V, F) -> np.ndarray:
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    return np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)


def smallest_angle(V, F) -> float:
    """The smallest corner angle over all faces, degrees."""
    best = 180.0
    for k in range(3):
        a, b, c = V[F[:, k]], V[F[:, (k + 1) % 3]], V[F[:, (k + 2) % 3]]
        u, w = b - a, c - a
        cos = (u * w).sum(1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-300)
        best = min(best, float(np.degrees(np.arccos(np.clip(cos, -1, 1))).min()))
    return best


def measure(V0, F0, V, F) -> dict:
    target = edge_lengths(V0, F0).mean()  # --remesh-length 1: the source's mean edge length
    ratio = edge_lengths(V, F) / target
    return {"faces": int(len(F)), "height_over_width": aspect_ratio(V), "edge_median": float(np.median(ratio)),
            "edge_p95": float(np.percentile(ratio, 95)), "edge_max_over_min": float(ratio.max() / ratio.min()),
            "smallest_angle": smallest_angle(V, F)}


def one_run(edit: str, seed: int, remeshed: bool, out: Path, iters: int | None = None) -> dict:
    prompt, level = EDITS[edit]
    V0, F0 = icosphere(level)
    folder = out / f"{edit.replace(' ', '_')}_{'remesh' if remeshed else 'plain'}_{seed}"
    shutil.rmtree(folder, ignore_errors=True)
    s = deform((V0, F0), prompt, BASE_PROMPT, out=folder, preset="demo", seed=seed, progress=False, figures=edit == "tall sphere",
               iters=iters, **(REMESH if remeshed else {}))
    res = load_mesh(folder / "result.obj")
    V, F = res.V, res.F
    row = {"edit": edit, "seed": seed, "remesh": remeshed, **measure(V0, F0, V, F),
           "s_per_it": s["wall_time_s"] / s["iterations_done"],
           "remesh_share": sum(g["seconds"] for g in s.get("segments", [])) / s["wall_time_s"]}
    if edit == "cube":
        before, after = chamfer_to_cube(V0, F0), chamfer_to_cube(V, F)
        row.update(chamfer_before=before, chamfer_after=after, chamfer_reduction=1 - after / before)
    row["folder"] = str(folder)
    return row


def wireframes(meshes: list[tuple[str, np.ndarray, np.ndarray]], path: Path) -> None:
    """A PNG of each mesh's front-facing triangles from the front (orthographic, x right, y up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    fig, axes = plt.subplots(1, len(meshes), figsize=(3.2 * len(meshes), 4.2))
    for ax, (title, V, F) in zip(np.atleast_1d(axes), meshes):
        T = V[F]
        n_z = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])[:, 2]
        front = T[n_z > 0]
        ax.add_collection(PolyCollection(front[:, :, :2], facecolors="0.9", edgecolors="0.15", linewidths=0.4))
        ax.set_xlim(V[:, 0].min() - 0.05, V[:, 0].max() + 0.05)
        ax.set_ylim(V[:, 1].min() - 0.05, V[:, 1].max() + 0.05)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def table(rows: list[dict]) -> str:
    cols = ["faces", "height_over_width", "edge_median", "edge_p95", "smallest_angle", "chamfer_reduction", "s_per_it",
            "remesh_share"]
    lines = ["| edit | --remesh | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 2)]
    for edit in EDITS:
        for remeshed in (False, True):
            group = [r for r in rows if r["edit"] == edit and r["remesh"] == remeshed]
            if not group:
                continue
            cells = []
            for c in cols:
                vals = np.array([r[c] for r in group if c in r], dtype=float)
                cells.append("–" if not len(vals) else f"{vals.mean():.3g} ± {vals.std():.2g}")
            lines.append(f"| {edit} | {'50, length 1' if remeshed else 'no'} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--out", default="/tmp/remesh_runs")
    ap.add_argument("--json", default=None)
    ap.add_argument("--edits", default=",".join(EDITS))
    ap.add_argument("--iters", type=int, default=None, help="fewer iterations than the demo's 200 (a quick look)")
    ap.add_argument("--pictures", default=None, help="a folder for seed 0's wireframes (docs/gallery)")
    args = ap.parse_args()
    rows = []
    for edit in args.edits.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            for remeshed in (False, True):
                rows.append(one_run(edit, seed, remeshed, Path(args.out), args.iters))
                print(json.dumps(rows[-1]), flush=True)
    for edit in EDITS:  # the sources' own triangles, for reference
        V0, F0 = icosphere(EDITS[edit][1])
        print(f"source of {edit!r}: " + json.dumps({k: round(v, 4) for k, v in measure(V0, F0, V0, F0).items()}))
    print(table(rows))
    if args.pictures:
        for edit in EDITS:
            group = [r for r in rows if r["edit"] == edit and r["seed"] == rows[0]["seed"]]
            meshes = [(f"{edit}, {'--remesh 50' if r['remesh'] else 'no remesh'}: {r['faces']} faces",
                       *(lambda m: (m.V, m.F))(load_mesh(Path(r["folder"]) / "result.obj"))) for r in group]
            if meshes:
                wireframes(meshes, Path(args.pictures) / f"remesh_{edit.replace(' ', '_')}_wireframe.png")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
