"""Does the paper preset train with the reference's plain directional cosine? Softened against plain.

    python benchmarks/delta_softening.py [--seeds 0 1] [--iters 100] [--out out/delta] [--json PATH]

The paper preset's settings, cut to what 2 CPU cores run in minutes (views, resolution and
iterations below; the bundled encoder, since CLIP's weights may not be on the machine), on the
1,280-face sphere, "a sphere" → "a tall sphere", with ``--delta-softening`` 0.1 (mideform's) and 0
(the reference's plain cosine, guarded against a zero norm only). At the first iteration every render
equals its source render, so the image change d is 0: the plain cosine's gradient there is of order
1/|guard|, and Adam's second moment, which remembers it for ~1/(1 − β₂) = 1000 steps, then scales
every later step down. Prints and writes, per softening and seed, the height/width after the run,
the largest step of the first iterations, and the final directional cosine.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mideform import __version__
from mideform.evaluate.metrics import aspect_ratio
from mideform.geometry.shapes import icosphere
from mideform.io import load_mesh
from mideform.run import deform

SOURCE = icosphere(3)
CUT = dict(views=8, res=128, iters=100, vc_views=0, snapshot_every=1000, checkpoint_every=1000)


def run(softening: float, seed: int, out: Path, iters: int) -> dict:
    settings = dict(CUT, iters=iters)
    t0 = time.perf_counter()
    summary = deform(SOURCE, "a tall sphere", "a sphere", out, preset="paper", encoder="bundled", seed=seed,
                     delta_softening=softening, progress=False, figures=False, resume=True, **settings)
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    V = load_mesh(out / "result.obj").V
    return {"softening": softening, "seed": seed, "height_over_width": aspect_ratio(V) / aspect_ratio(SOURCE[0]),
            "final_delta_clip": summary["final_losses"].get("delta_clip"),
            "delta_clip_at": {str(t): rows[t].get("delta_clip") for t in (0, 1, 10, iters - 1) if t < len(rows)},
            "seconds": round(time.perf_counter() - t0, 1)}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--iters", type=int, default=CUT["iters"])
    p.add_argument("--softenings", type=float, nargs="+", default=[0.1, 0.0])
    p.add_argument("--out", default="out/delta_softening")
    p.add_argument("--json", default="benchmarks/results/delta_softening.json")
    a = p.parse_args()
    rows = [run(s, seed, Path(a.out) / f"soft{s:g}_s{seed}", a.iters) for s in a.softenings for seed in a.seeds]
    print("| softening | seed | height/width | ΔCLIP at 0, 1, 10, last | final ΔCLIP |")
    print("|---:|---:|---:|---|---:|")
    for r in rows:
        at = ", ".join(f"{v:.3f}" if v is not None else "–" for v in r["delta_clip_at"].values())
        print(f"| {r['softening']:g} | {r['seed']} | ×{r['height_over_width']:.3f} | {at} | {r['final_delta_clip']:.3f} |")
    for s in a.softenings:
        vals = [r["height_over_width"] for r in rows if r["softening"] == s]
        print(f"softening {s:g}: height/width mean ×{np.mean(vals):.3f} over seeds {a.seeds}")
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps({"benchmark": "delta_softening", "mideform_version": __version__,
                                        "command": "python benchmarks/delta_softening.py", "settings": CUT | {"iters": a.iters},
                                        "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
