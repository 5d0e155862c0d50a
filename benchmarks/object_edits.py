"""Attribute edits of real meshes with the bundled encoder, on meshes it never trained on.

    python benchmarks/object_edits.py [--seeds 0 1 2] [--views 12] [--w-clip 1] [--meshes ../shared/meshes] [--only vase1 chair1:twisted …] [--out out/object_edits]

``--preset demo`` (200 iterations) with ``--views 12`` (twice the demo's 6: with 6 a run's
gradient is noisy enough that one seed of "a flat vase" flattens the vase and the next does not) from the base prompt "a/an X" to "a tall X", "a flat X",
"a twisted X", on reference meshes of ``../shared/meshes`` (test data only; their licences are not
all known, and none of them is trained on):
- vase1 ("a vase") and chair1 ("a chair"): categories the bundled model knows, meshes it never saw;
  "twisted" on the chairs only: vase1 is nearly a surface of revolution, which a twist maps onto itself,
  so no render sees it (a 20° turn moves its surface by 1 % of its radius, chair1's by 8 %);
- chair2 ("a chair"), "twisted" only: a four-legged chair, next to chair1's swivel chair (one
  post on a star base), whose seat and back turned about the post look like the chair swivelled;
- shoe1 with the generic captions ("an object" → "a tall object"): a category it never saw.
Measured on the result against its source (same vertices, y up): height/width
(``metrics.aspect_ratio``) after / before, and the twist about y (``metrics.twist``, degrees from
bottom to top). Goals: tall ≥ 1.3×, flat ≤ 1/1.3, twisted: a twist of at least 15° on every seed,
more than the same mesh's "tall" run. Prints Markdown and writes ``--json``; a finished run in ``--out`` is reused (resume).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from mideform import __version__
from mideform.evaluate.metrics import aspect_ratio, twist
from mideform.io import load_mesh
from mideform.run import deform

EDITS = (  # (mesh, noun of its prompts, attribute), in the order they run
    ("vase1", "vase", "tall"), ("vase1", "vase", "flat"), ("chair1", "chair", "twisted"), ("chair2", "chair", "twisted"),
    ("shoe1", "object", "tall"),
    ("chair1", "chair", "tall"), ("chair1", "chair", "flat"),
)
TWIST_GOAL = 15.0  # degrees


def _article(word: str) -> str:
    return "an" if word[0] in "aeiou" else "a"


VIEWS = 12  # views an iteration (the demo preset's: 6)


def run_edit(path: Path, noun: str, attr: str, seed: int, out: Path, views: int = VIEWS, w_clip: float = 1.0) -> dict:
    prompt, base = f"a {attr} {noun}", f"{_article(noun)} {noun}"
    t0 = time.time()
    deform(path, prompt, base, out, preset="demo", seed=seed, progress=False, figures=False, resume=True, views=views,
           w_clip=w_clip)
    src, res = load_mesh(path), load_mesh(out / "result.obj")
    return {"prompt": prompt, "seed": seed, "ratio": aspect_ratio(res.V_file) / aspect_ratio(src.V_file),
            "twist_deg": twist(src.V_file, res.V_file), "time_s": round(time.time() - t0, 1)}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--views", type=int, default=VIEWS, help=f"views an iteration (default {VIEWS}; the demo preset's: 6)")
    p.add_argument("--w-clip", type=float, default=1.0,
                   help="weight of the runs' CLIP cosine loss (default 1, the preset's; 0: the directional loss only)")
    p.add_argument("--meshes", default=str(Path(__file__).resolve().parents[2] / "shared" / "meshes"))
    p.add_argument("--only", nargs="+", metavar="MESH[:ATTR]", help="these meshes (vase1) or rows (chair1:twisted) only")
    p.add_argument("--out", default="out/object_edits")
    p.add_argument("--json", default="benchmarks/results/object_edits.json", help="the results file")
    args = p.parse_args()
    folder = Path(args.meshes)
    if not folder.is_dir():
        raise SystemExit(f"{folder}: no reference meshes here (they are test data, not part of the package)")
    edits = [e for e in EDITS if not args.only or e[0] in args.only or f"{e[0]}:{e[2]}" in args.only]
    if not edits:
        raise SystemExit(f"--only {' '.join(args.only)}: no such rows; rows are {', '.join(f'{m}:{a}' for m, _, a in EDITS)}")
    rows = []
    for name, noun, attr in edits:
        for s in args.seeds:
            r = run_edit(folder / f"{name}.obj", noun, attr, s, Path(args.out) / f"{name}_{attr}_s{s}", args.views,
                         args.w_clip)
            r["mesh"] = name
            rows.append(r)
            print(json.dumps(r), flush=True)
    results = {"benchmark": "object_edits", "mideform_version": __version__,
               "command": "python benchmarks/object_edits.py " + " ".join(sys.argv[1:]),
               "settings": {"preset": "demo", "views": args.views, "w_clip": args.w_clip, "seeds": args.seeds},
               "edits": [list(e) for e in edits], "rows": rows}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    print("\n" + edits_table(results))


def edits_table(results: dict) -> str:
    """The Markdown table of an object_edits results file: per edit the seeds' values, the mean and
    spread (min – max), the goal and whether every seed met it; then the command."""
    seeds = results["settings"]["seeds"]
    lines = ["| mesh (never trained on) | edit | measure | " + " | ".join(f"seed {s}" for s in seeds)
             + " | mean (min – max) | goal | met |", "|---|---|---|" + "---:|" * len(seeds) + "---:|---|---|"]
    rows = results["rows"]
    for name, noun, attr in results["edits"]:
        rs = sorted((r for r in rows if r["mesh"] == name and r["prompt"] == f"a {attr} {noun}"), key=lambda r: r["seed"])
        if attr == "twisted":
            vals, goal = [r["twist_deg"] for r in rs], f"≥ {TWIST_GOAL:.0f}°"
            met = sum(v >= TWIST_GOAL for v in vals)
            cells = [f"{v:.1f}°" for v in vals]
            summary = f"{np.mean(vals):.1f}° ({min(vals):.1f} – {max(vals):.1f})"
            measure = "twist about y, bottom to top"
        else:
            vals = [r["ratio"] for r in rs]
            goal = "≥ ×1.30" if attr == "tall" else "≤ ×0.77"
            met = sum(v >= 1.3 for v in vals) if attr == "tall" else sum(v <= 1 / 1.3 for v in vals)
            cells = [f"×{v:.2f}" for v in vals]
            summary = f"×{np.mean(vals):.2f} ({min(vals):.2f} – {max(vals):.2f})"
            measure = "height/width, after / before"
        lines.append(f"| {name} | \"{_article(noun)} {noun}\" → \"a {attr} {noun}\" | {measure} | " + " | ".join(cells)
                     + f" | {summary} | {goal} | {met} of {len(vals)} |")
    s = results["settings"]
    return "\n".join(lines) + (f"\n\nThe demo preset at {s['views']} views an iteration, 200 iterations; made by "
                               f"`{results['command'].strip()}` (mideform {results['mideform_version']}).\n")


if __name__ == "__main__":
    main()
