"""Rewrite the generated tables of README.md and docs/*.md from their sources (python scripts/docs_tables.py).

A generated table sits between two markers,

    <!-- generated: NAME (python scripts/docs_tables.py) -->
    …
    <!-- end: NAME -->

and NAME says where it comes from: the settings ``DeformConfig`` collects (``options``,
``presets``), the bundled model's ``mideform/weights/bundled.json`` (``retrieval``) or a result file
in ``benchmarks/results/`` that a benchmark wrote (``quality``, ``object_edits``, ``scaling``,
``bridge``, ``paper_cost``, ``delta_softening``, ``reference_images``, ``determinism``,
``self_intersecting``, ``near_radius``, ``local_steps``, ``gis_local_step``, ``param_speed``, ``sds_speed``, ``normals_spot``). Running a
benchmark again and then this script updates the docs; ``tests/test_docs.py`` fails while a table is
out of date. ``--check`` only reports the stale ones (exit 1).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without an install too

RESULTS = ROOT / "benchmarks" / "results"
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"(<!-- generated: (\w+) \(python scripts/docs_tables.py\) -->\n)(.*?)(<!-- end: \2 -->)", re.S)


def _small(x: float) -> str:
    """A tiny distance in one significant figure; an exact 0 as 0."""
    return "0" if x == 0 else f"{x:.0e}"


def _json(name: str) -> dict:
    return json.loads((RESULTS / name).read_text())


def _made_by(r: dict, version: bool = True) -> str:
    """The footer naming the command that wrote a results file (and the version it ran)."""
    return f"Made by `{r['command'].strip()}`" + (f" (mideform {r['mideform_version']})" if version else "") + "."


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def options() -> str:
    """The option table: flag, meaning, default and presets, allowed values (``mideform.flags``)."""
    from mideform.flags import option_rows

    rows = ["| flag | setting | default (presets) | allowed |", "|---|---|---|---|"]
    rows += [f"| `{r['flag']}` | {r['help']} | {r['defaults']} | {r['allowed']} |" for r in option_rows()]
    return "\n".join(rows) + "\n"


def presets() -> str:
    """The presets table: what each is for and the settings it gives, beside the defaults."""
    from mideform.flags import shown
    from mideform.presets import PRESET_USES, PRESETS

    rows = ["| preset | for | settings (the others are the defaults) |", "|---|---|---|"]
    for name, values in PRESETS.items():
        given = ", ".join(f"`{k}={shown(v)}`" for k, v in values.items()) or "the defaults"
        rows.append(f"| `{name}` | {PRESET_USES[name]} | {given} |")
    return "\n".join(rows) + "\n"


RETRIEVAL_SETS = (  # (key in bundled.json's scores, what the set is)
    ("held_out_captions", "caption combinations never trained on, primitives (\"a tall twisted box\")"),
    ("held_out_object_captions", "caption combinations never trained on, objects"),
    ("held_out_parameter_ranges", "objects from the last 20 % of each parameter range"),
    ("generic_captions", "generic captions (\"a tall object\")"),
    ("reference_category", "reference meshes, their category (\"a chair\", \"a vase\", \"an animal\")"),
    ("reference_attributes", "reference meshes with an attribute applied (\"a tall chair\")"),
    ("reference_generic", "reference meshes of unseen categories, generic (\"a tall object\": shoes, guitar, …)"),
)


def retrieval() -> str:
    meta = json.loads((ROOT / "mideform" / "weights" / "bundled.json").read_text())
    scores = meta.get("scores_shipped") or meta["scores"]
    lines = [_row(["held-out set", "captions", "images", "image→text R@1", "R@5", "text→image R@1", "R@5"]),
             "|---|---:|---:|---:|---:|---:|---:|"]
    for key, what in RETRIEVAL_SETS:
        if key in scores:
            s = scores[key]
            lines.append(_row([what, s["n_captions"], s["n_images"], *(f"{s[k]:.2f}" for k in (
                "image_to_text_R@1", "image_to_text_R@5", "text_to_image_R@1", "text_to_image_R@5"))]))
    return "\n".join(lines) + "\n\nFrom `mideform/weights/bundled.json` (the shipped float16 weights' scores).\n"


def quality() -> str:
    from benchmarks.quality import quality_table

    return quality_table(_json("quality_demo.json"))


def object_edits() -> str:
    from benchmarks.object_edits import edits_table

    return edits_table(_json("object_edits.json"))


def scaling() -> str:
    r = _json("scaling_cpu.json")
    stages = ["render_fwd", "render_bwd", "guidance_fwd", "guidance_bwd", "solve"]
    lines = [_row(["faces", "s / iteration", "× the first", "peak memory (max RSS)", *stages]),
             "|---:|---:|---:|---:|" + "---:|" * len(stages)]
    base = r["rows"][0]["total"]
    for row in r["rows"]:
        lines.append(_row([f"{row['faces']:,} ({row['shape']})", f"{row['total']:.2f}", f"{row['total'] / base:.2f}",
                           f"{row['peak_mib'] / 1024:.2f} GiB", *(f"{row.get(k, 0.0):.3f}" for k in stages)]))
    return "\n".join(lines) + "\n\n" + _made_by(r) + "\n"


def poisson() -> str:
    r = _json("poisson_cpu.json")
    lines = [_row(["faces", "factor (once)", "one bare solve", "forward", "backward", "(forward + backward) ÷ 2 bare solves"]),
             "|---:|---:|---:|---:|---:|---:|"]
    for row in r["rows"]:
        lines.append(_row([f"{row['faces']:,}", f"{1e3 * row['setup_s']:.0f} ms", f"{1e3 * row['raw_s']:.2f} ms",
                           f"{1e3 * row['forward_s']:.2f} ms", f"{1e3 * row['backward_s']:.2f} ms",
                           f"{(row['forward_s'] + row['backward_s']) / (2 * row['raw_s']):.1f}"]))
    return "\n".join(lines) + "\n\n" + _made_by(r) + "\n"


def _speed_compare(name: str) -> tuple[str, dict]:
    """The header line and {faces: {stage: (old, new, ratio)}} of a ``speed_compare.py`` output."""
    text = (RESULTS / name).read_text()
    header = text.splitlines()[0].lstrip("# ").strip()
    tables, faces = {}, None
    for line in text.splitlines():
        if m := re.match(r"icosphere\(\d\) \(([\d,]+) faces\)", line):
            faces = m.group(1)
            tables[faces] = {}
        elif faces and (m := re.match(r"\s+(\w[\w ]*?)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)$", line)):
            tables[faces][m.group(1)] = tuple(float(x) for x in m.groups()[1:])
    return header, tables


def bridge() -> str:
    header, tables = _speed_compare("bridge_cpu.txt")
    lines = [_row(["stage", *(f"{f} faces: old / new / new÷old" for f in tables)]), "|---|" + "---:|" * len(tables)]
    for stage in ("render_bwd", "render_fwd", "total", "peak MiB"):
        cells = [f"{t[stage][0]:g} / {t[stage][1]:g} / **{t[stage][2]:.2f}**" if stage in t else "–" for t in tables.values()]
        lines.append(_row([stage, *cells]))
    command, _, how = header.partition(", run in ")
    return "\n".join(lines) + f"\n\nSeconds per iteration; `{command}`" + (f", run in {how}" if how else "") + ".\n"


def paper_cost() -> str:
    r = _json("paper_cost_cpu.json")
    lines = [_row(["backgrounds", "s / iteration", "render forward", "render backward", "peak memory"]), "|---|---:|---:|---:|---:|"]
    for row in r["rows"]:
        lines.append(_row([row["label"], f"{row['total']:.2f}", f"{row['render_fwd']:.2f}", f"{row['render_bwd']:.2f}",
                           f"{row['peak_mib'] / 1024:.2f} GiB"]))
    env, screen = r["rows"][0], r["rows"][1]
    return ("\n".join(lines) + f"\n\nThe coverage pass costs ×{screen['render_fwd'] / env['render_fwd']:.2f} in render "
            f"forward and ×{screen['render_bwd'] / env['render_bwd']:.2f} in render backward, ×{screen['total'] / env['total']:.2f} "
            f"the iteration. " + _made_by(r, version=False) + "\n")


def delta_softening() -> str:
    r = _json("delta_softening.json")
    lines = [_row(["softening", "seed", "height/width", "ΔCLIP at iterations 0, 1, 10, last"]), "|---:|---:|---:|---|"]
    for row in r["rows"]:
        at = ", ".join("–" if v is None else f"{v:.3f}" for v in row["delta_clip_at"].values())
        lines.append(_row([f"{row['softening']:g}", row["seed"], f"×{row['height_over_width']:.2f}", at]))
    s = r["settings"]
    return ("\n".join(lines) + f"\n\nThe paper preset cut to {s['views']} views at {s['res']}², {s['iters']} iterations, "
            f"the bundled encoder, sphere → \"a tall sphere\"; made by `{r['command']}`.\n")


def reference_images() -> str:
    r = _json("reference_images.json")
    light, fr = r["light"], r["framing"]
    return "\n".join([
        _row(["measure", "value"]), "|---|---:|",
        _row(["pixels of the unit sphere compared (random reference views)", f"{light['pixels']:,} ({light['views']} views)"]),
        _row(["shading difference, point light without falloff against directional: mean", f"{light['mean_abs_difference']:.4f}"]),
        _row(["the same, 95th percentile / largest", f"{light['p95_abs_difference']:.3f} / {light['max_abs_difference']:.3f}"]),
        _row(["angle between the two light directions: mean / largest", f"{light['mean_angle_deg']:.1f}° / {light['max_angle_deg']:.1f}°"]),
        _row(["share of the image the unit sphere covers, the reference's three fovs", f"{fr['covered_reference_fov']:.3f}"]),
        _row(["the same with U(30°, 90°)", f"{fr['covered_uniform_fov']:.3f}"]),
        _row(["the reference's fovs 36.9° / 53.1° / 90°, how often", " / ".join(f"{v:.3f}" for v in fr["reference_fov_share"].values())]),
    ]) + f"\n\nPixel values on the reference's scale (0.80 facing the light); made by `{r['command']}`.\n"


def control() -> str:
    r = _json("control_gallery.json")
    n = r["numbers"]
    a, g, t, sy, st = n["anchors"], n["region"], n["two_prompts"], n["symmetry"], n["strength"]
    c0, c1 = n["image"]["chamfer_to_cube"]
    sims = " and ".join(f"{x['final_similarity']:.2f}" for x in t["targets"])
    hw = " / ".join(f"×{v / st['height_over_width'][0]:.2f}" for v in st["height_over_width"])
    rows = [
        (f"`--anchors box:-2,-2,-2,2,-0.6,2 --prompt \"a tall sphere\"`: the bottom cap ({a['held_vertices']} vertices) "
         f"moves at most {_small(a['held_max_move_of_diagonal'])} of the diagonal while the rest grows, height/width "
         f"×{a['height_over_width'][1] / a['height_over_width'][0]:.2f}", "control_anchors.png"),
        (f"`--region box:-2,0,-2,2,2,2 --prompt \"a cube\"`: only the top half ({g['free_faces']} faces) deforms, moving up "
         f"to {g['inside_max_move_of_diagonal']:.2f} of the diagonal; the rest moves at most "
         f"{_small(g['outside_max_move_of_diagonal'])}", "control_region.png"),
        (f"`--image-prompt cube.png`, a render of a cube and no text: Chamfer to a unit cube {c0:.3f} → {c1:.3f} "
         f"({100 * (1 - c1 / c0):.0f} % closer)", "control_image.png"),
        (f"`--prompt \"a tall sphere\" --prompt \"a cube\"`, equal weights: final similarities {sims}, height/width "
         f"×{t['height_over_width']:.2f}: the targets are averaged, not both met", "control_two_prompts.png"),
        (f"`--symmetry x --prompt \"a cube\"`: every vertex's mirror image is a vertex to {_small(sy['asymmetry_of_diagonal'])} of "
         f"the diagonal (the two-prompt run, without the flag: {sy['without_symmetry']:.2f})", "control_symmetry.png"),
        (f"`mideform apply RUN --strength 0,0.5,1,1.5` of the anchored run: height/width {hw}; each solve "
         f"{min(st['solve_ms']):.1f}–{max(st['solve_ms']):.1f} ms", "control_strength_strip.png"),
    ]
    lines = ["| run | source and result |", "|---|---|"]
    lines += [f"| {text} | ![{Path(img).stem}](gallery/{img}) |" for text, img in rows]
    return "\n".join(lines) + "\n\n" + _made_by(r) + "\n"


def determinism() -> str:
    r = _json("determinism.json")
    lines = [_row(["runs", "result files identical", "largest vertex difference", "measure (" + r["measure"] + ")",
                   "s / run"]), "|---|---|---:|---|---:|"]
    for row in r["rows"]:
        lines.append(_row([row["label"], "yes" if row["identical"] else "no", f"{row['max_vertex_difference']:.2e}",
                           " / ".join(f"{v:.3f}" for v in row["measures"]), f"{row['seconds']:.0f}"]))
    return "\n".join(lines) + "\n\n" + _made_by(r, version=False) + "\n"


def self_intersecting() -> str:
    r = _json("self_intersecting.json")
    measures = {"tall": "height/width ×", "crumple": "height/width ×", "region": "largest move in the region, of the diagonal"}
    lines = [_row(["mesh", "run", "seed", "source intersections (pairs)", "new pairs as a set", "new intersections",
                   "written", "lowest strength", "faces at full strength", "edit kept", "measure", "raw", "written"]),
             "|---|---|---:|---:|---:|---:|---|---:|---:|---:|---|---:|---:|"]
    for run in r["runs"]:
        lines.append(_row([run["mesh"].replace("_", " "), run["kind"], run["seed"],
                           f"{run['source_intersections']} ({run['source_pairs']})", run["new_pairs_set_difference"],
                           run["new_intersections"], run["mode"], f"{run['s']:.3f}",
                           f"{100 * run['full_strength_share']:.0f} %", f"{run['kept']:.2f}", measures[run["kind"]],
                           f"{run['measure_raw']:.3f}", f"{run['measure_written']:.3f}"]))
    strengths = [f"{s:g}" for s in r["strengths"]]
    lines += ["", "Each run applied at other strengths (`mideform apply RUN --strength S`): the crossing pairs written "
              "(the source has the pairs in the first column), how, and the faces turned over against the source's.", "",
              _row(["mesh", "run", "seed", "source pairs", *(f"pairs written at {s}" for s in strengths),
                    *(f"faces turned over at {s}" for s in strengths), f"edit kept at {strengths[0]}"]),
              "|---|---|---:|---:|" + "---:|" * (2 * len(strengths) + 1)]
    for run in r["runs"]:
        at = run["applied"]
        lines.append(_row([run["mesh"].replace("_", " "), run["kind"], run["seed"], run["source_pairs"],
                           *(f"{at[s]['pairs']:,} ({at[s]['mode']})" for s in strengths),
                           *(f"{at[s]['flipped_faces']:,}" for s in strengths), f"{at[strengths[0]]['kept']:.2f}"]))
    return "\n".join(lines) + "\n\n" + _made_by(r) + "\n"


def local_steps() -> str:
    """The normals' two local steps on the quality tasks (``benchmarks/local_steps.py``)."""
    r = _json("local_steps.json")
    lines = [_row(["local step", "task", "measure", "mean", "spread (std; min – max)", "per seed",
                   "self-intersecting faces %", "area ratio mean / std", "volume ratio"]),
             "|---|---|---|---:|---|---|---:|---:|---:|"]
    for row in r["rows"]:
        g = row["geometry_in_style"]
        std = "–" if row["std"] is None else f"± {row['std']:.3g}; {row['min']:.4g} – {row['max']:.4g}"
        lines.append(_row([f"`{row['variant']}`", row["prompt"], row["measure"], f"{row['mean']:.4g}", std,
                           ", ".join(f"{s}: {v:.4g}" for s, v in zip(row["seeds"], row["values"])),
                           f"{row['self_intersecting_faces_%']['mean']:.2g}",
                           f"{g['area_ratio_mean']:.3f} / {g['area_ratio_std']:.3f}",
                           f"{g['volume_ratio_mean']:.3f}"]))
    return "\n".join(lines) + "\n\n" + _made_by(r) + "\n"


def near_radius() -> str:
    """How far the raw results' crossing pairs lie from the source's (``pair_radii``), per run."""
    r = _json("self_intersecting.json")

    def cell(x):
        return "–" if x is None else f"{x:.3f}"

    lines = [_row(["mesh", "run", "seed", "crossing pairs (raw)", "median", "99th percentile", "largest",
                   f"beyond {r['near_radius']:g}"]), "|---|---|---:|---:|---:|---:|---:|---:|"]
    for run in r["runs"]:
        d = run["raw_pair_radii"]
        lines.append(_row([run["mesh"].replace("_", " "), run["kind"], run["seed"], d["pairs"], cell(d["median"]),
                           cell(d["p99"]), cell(d["max"]), d["beyond_radius"]]))
    return "\n".join(lines) + "\n\n" + _made_by(r) + "\n"


def gis_local_step() -> str:
    r = _json("gis_local_step.json")
    lams = list(r["rows"][0]["source_normals"])
    lines = [_row(["mesh", "vertices", "random 0.4 rad targets, λ 8: energy ÷ the minimiser's (median)",
                   "angle to the minimiser (median)", *(f"own normals, λ {lam}: vertices off the identity" for lam in lams)]),
             "|---|---:|---:|---:|" + "---:|" * len(lams)]
    for row in r["rows"]:
        rnd = row["random_0.4_rad_lambda_8"]
        lines.append(_row([row["mesh"], f"{row['vertices']:,}", f"×{rnd['median_energy_ratio']:.1f}",
                           f"{rnd['median_angle_deg']:.1f}°",
                           *(f"{row['source_normals'][lam]['moved_off_identity']:,}" for lam in lams)]))
    nan = r.get("nan_gradients_lambda_8", {})
    text = "; ".join(f"{mesh}: {c['published_svd']:,} of {c['vertices']:,} through the SVD's backward, "
                     f"{c['mideform_polar']:,} through the polar factor's" for mesh, c in nan.items())
    note = f"\n\nNon-finite target gradients at the source's own normals, λ 8: {text}." if nan else ""
    return "\n".join(lines) + note + "\n\n" + _made_by(r, version=False) + "\n"


def param_speed() -> str:
    r = _json("param_speed.json")
    lines = [_row(["faces", "parameterisation", "s / iteration", "the solve (s)", "× the Jacobians'", "peak memory (max RSS)"]),
             "|---:|---|---:|---:|---:|---:|"]
    for row in r["rows"]:
        lines.append(_row([f"{row['faces']:,}", f"`--param {row['param']}`", f"{row['s_per_iteration']:.3f}",
                           f"{row['solve_s']:.3f}", f"{row['ratio_to_jacobians']:.2f}", f"{row['peak_mib'] / 1024:.2f} GiB"]))
    return "\n".join(lines) + (f"\n\nMeans of {r['rounds']} rounds of {r['iters']} iterations, the three alternated in "
                               f"each round. " + _made_by(r) + "\n")


def sds_speed() -> str:
    r = _json("sds_speed_cpu.json")
    m = r["mean"]
    parts = [("render (Mitsuba, forward)", m.get("render_fwd", 0.0)), ("resize and VAE encoder, forward", m.get("guidance_fwd", 0.0)),
             ("UNet (batch 2 per view: classifier-free guidance)", m.get("unet_s", 0.0)),
             ("backward: VAE (its forward again, per view)", m.get("guidance_bwd", 0.0)),
             ("backward: Mitsuba's adjoint", m.get("render_bwd", 0.0)), ("the solve, forward and backward", m.get("solve", 0.0)),
             ("Adam and the rest", m.get("optimizer", 0.0) + m.get("other", 0.0))]
    lines = [_row(["stage", "s / iteration", "share"]), "|---|---:|---:|"]
    lines += [_row([name, f"{v:.2f}", f"{100 * v / m['wall_s']:.0f} %"]) for name, v in parts]
    lines.append(_row(["**one iteration**", f"**{m['wall_s']:.2f}**", ""]))
    return "\n".join(lines) + (
        f"\n\n{r['views']} view{'s' if r['views'] != 1 else ''} at {r['res']}², `--param {r['param']}`, "
        f"{r['unet_parameters'] / 1e6:.1f} M UNet and {r['vae_parameters'] / 1e6:.1f} M VAE parameters in "
        f"{r['dtype']}, {r['torch_threads']} threads; peak memory (max RSS) {r['peak_rss_mib'] / 1024:.1f} GiB. "
        f"Means of {r['iters']} iterations after one warm-up. " + _made_by(r) + "\n")


def normals_spot() -> str:
    r = _json("normals_spot.json")
    lines = [_row(["`--param`", "seed", "height/width ÷ the source's", "area ratio (mean / std)", "volume ratio",
                   "self-intersecting faces %", "written at", "s / iteration"]), "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for row in r["rows"]:
        g = row["geometry_in_style"]
        lines.append(_row([row["param"], row["seed"], f"×{row['height_width_ratio']:.3f}",
                           f"{g['area_ratio_mean']:.3f} / {g['area_ratio_std']:.3f}",
                           "–" if g.get("volume_ratio") is None else f"{g['volume_ratio']:.3f}",
                           f"{row['self_intersecting_faces_%']:.2f}", f"{row['written_at']:.3g}",
                           f"{row['s_per_iteration']:.2f}"]))
    return "\n".join(lines) + (f"\n\n{r['mesh']} ({r['faces']:,} faces), \"{r['base_prompt']}\" → \"{r['prompt']}\", "
                               f"`--preset {r['preset']}`, one process. " + _made_by(r) + "\n")


GENERATORS = {f.__name__: f for f in (gis_local_step, param_speed, sds_speed, normals_spot, options, presets, retrieval, quality, object_edits, scaling, bridge, paper_cost,
                                      delta_softening, reference_images, determinism, control, poisson,
                                      self_intersecting, near_radius, local_steps)}


def updated(text: str) -> str:
    """``text`` with every generated block rewritten; KeyError for an unknown NAME."""
    def fill(m):
        if m.group(2) not in GENERATORS:
            raise KeyError(f"unknown generated table {m.group(2)!r}; known: {', '.join(GENERATORS)}")
        return m.group(1) + GENERATORS[m.group(2)]() + m.group(4)

    return BLOCK.sub(fill, text)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="only say which files are out of date (exit 1 if any)")
    a = p.parse_args()
    stale = []
    for path in DOCS:
        text = path.read_text()
        new = updated(text)
        if new != text:
            stale.append(path)
            if not a.check:
                path.write_text(new)
    for path in stale:
        print(f"{path.relative_to(ROOT)}: {'out of date' if a.check else 'tables rewritten'}")
    return 1 if a.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
