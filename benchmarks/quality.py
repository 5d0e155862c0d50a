"""Does the whole pipeline do what it should? Deformations with the bundled encoder, measured.

    python benchmarks/quality.py [--seeds 0 1 2] [--iters N] [--out out/quality] [--json PATH] [--resume]
                                 [--set aug_loc=true …]

For each seed, with ``--preset demo`` on a 1,280-face icosphere:
- "a cube": Chamfer distance to a unit cube (the mesh scaled to unit volume), before and after (reduction %);
- "a tall sphere" / "a flat sphere": height/width ratio, before and after;
- ablations on "a cube": Jacobians vs ``--param vertices`` (self-intersecting faces), default vs
  ``--no-vc``;
- parameterisations: each of the three tasks with ``--param normals`` (Geometry in Style's
  normals through the minimiser, λ 16 in their units) and ``--param vertices`` beside the
  Jacobian rows above (their own step, ``gis``: ``benchmarks/local_steps.py``);
- λ on "a cube": ``--param normals`` (the minimiser) at ``--normals-lambda`` 4 and 64 beside 16.
  ``quality_demo.json`` was written before λ took Geometry in Style's units: its λ 8, 2 and 32
  (libigl's weights, ½(cot α + cot β)) are these 16, 4 and 64.
Every run is also measured as Geometry in Style (CVPR 2025) measures its peers: the per-face area
ratio (mean/std over the faces) and the signed volume ratio, ``metrics.geometry_in_style``.
Prints one table per experiment (Markdown), per seed, then each row's mean ± spread over seeds;
writes the machine-readable results to ``--json`` (default ``benchmarks/results/quality_demo.json``).
``quality_table(results)`` renders that file as the Markdown table the docs show.

The JSON: {"benchmark", "mideform_version", "command", "argv", "settings" (preset, source, seeds,
the overrides), "config" (the demo preset resolved with them, for "a cube"), "started",
"wall_time_s", "rows": [row]}; a row is one prompt (and variant) and its measure:
{"experiment", "prompt", "variant", "options", "measure", "key", "before", "seeds", "values",
"mean", "std" (sample, ddof=1; None for one seed), "min", "max", "self_intersecting_faces_%"
(the same statistics), "geometry_in_style" (pooled over the row's runs as its script pools them:
area ratio over all the runs' faces together, volume ratio mean/std (ddof=0) over the runs),
"runs": [{"seed", "dir", "wall_time_s" (the deform call), "run_wall_time_s" (summary.json's),
"iterations", "value", "self_intersecting_faces_%", "intersecting_pairs", "geometry_in_style",
and "intersections" where the run's summary.json has one}]}.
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
from mideform.config import parse_setting, resolve_config
from mideform.evaluate.metrics import (aspect_ratio, chamfer_to_cube, geometry_in_style, pool_geometry_in_style,
                                       self_intersections)
from mideform.geometry.shapes import icosphere
from mideform.io import load_mesh
from mideform.run.outputs import write_json
from mideform.run import deform

SOURCE = icosphere(3)
BASE_PROMPT = "a sphere"
DEFAULT_JSON = Path(__file__).resolve().parent / "results" / "quality_demo.json"
ABLATIONS = (("jacobians", {}), ("vertices", {"param": "vertices"}), ("no-vc", {"vc": False}))
TASKS = {"cube": "a cube", "tall": "a tall sphere", "flat": "a flat sphere"}
NORMALS = {"param": "normals", "normals_local_step": "minimiser", "normals_lambda": 16.0}
PARAMS = (("normals", NORMALS), ("vertices", {"param": "vertices"}))
LAMBDAS = (4.0, 64.0)


def run(prompt, out, seed, **settings) -> dict:
    """Deform the source sphere; returns the run's record.

    {"seed", "dir", "V" (the result's (n,3) vertices, unit frame = the sphere's), "wall_time_s" (the
    deform call, loading included), "run_wall_time_s" and "iterations" (from its summary), and
    "intersections" where its summary.json has that entry}.
    """
    t0 = time.perf_counter()
    summary = deform(SOURCE, prompt, BASE_PROMPT, out, preset="demo", seed=seed, progress=False, figures=False,
                     **settings)
    record = {"seed": seed, "dir": str(out), "wall_time_s": time.perf_counter() - t0,
              "run_wall_time_s": summary.get("wall_time_s"), "iterations": summary.get("iterations_done"),
              "V": load_mesh(Path(out) / "result.obj").V}
    written = json.loads((Path(out) / "summary.json").read_text())  # what the run recorded, as a reader sees it
    if "intersections" in written:
        record["intersections"] = written["intersections"]
    return record


def _measured(record: dict, value: float) -> dict:
    """A run's record for the JSON: the row's measure, self-intersections, Geometry in Style's ratios."""
    V0, F = SOURCE
    si = self_intersections(record["V"], F)
    out = {k: v for k, v in record.items() if k != "V"}
    out.update({"value": float(value), "self_intersecting_faces_%": 100 * si["face_ratio"],
                "intersecting_pairs": si["pairs"], "geometry_in_style": geometry_in_style(V0, record["V"], F)})
    return out


def spread(values) -> dict:
    """{"values", "mean", "std" (sample, ddof=1; None for fewer than 2), "min", "max"} of a list of numbers."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or len(v) == 0:
        raise ValueError(f"spread needs a non-empty list of numbers, not {values!r}")
    return {"values": v.tolist(), "mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else None,
            "min": float(v.min()), "max": float(v.max())}


def result_row(experiment: str, prompt: str, measure: str, key: str, runs: list[dict], before=None,
               variant=None, options=None) -> dict:
    """One row of the JSON from its runs (``_measured`` records, one per seed): the measure's
    statistics over seeds, the self-intersections' and the pooled Geometry in Style ratios."""
    stats = spread([r["value"] for r in runs])
    return {"experiment": experiment, "prompt": prompt, "variant": variant, "options": dict(options or {}),
            "measure": measure, "key": key, "before": before, "seeds": [r["seed"] for r in runs], **stats,
            "self_intersecting_faces_%": spread([r["self_intersecting_faces_%"] for r in runs]),
            "geometry_in_style": pool_geometry_in_style([r["geometry_in_style"] for r in runs]), "runs": runs}


def cube_experiment(out, seeds, **settings):
    """Rows per seed, the results {seed: record} (the ablation's Jacobian variant reuses them) and the JSON row."""
    V0, F = SOURCE
    before = chamfer_to_cube(V0, F)
    rows, results, runs = [], {}, []
    for s in seeds:
        rec = results[s] = run("a cube", Path(out) / f"cube_s{s}", s, **settings)
        after = chamfer_to_cube(rec["V"], F)
        rows.append({"seed": s, "before": before, "after": after, "reduction_%": 100 * (1 - after / before)})
        runs.append(_measured(rec, rows[-1]["reduction_%"]))
    return rows, results, result_row("cube", "a cube", "Chamfer reduction %", "chamfer_reduction_%", runs,
                                     before=before)


def proportion_experiment(out, seeds, word, **settings):
    V0, F = SOURCE
    before = aspect_ratio(V0)
    rows, runs = [], []
    for s in seeds:
        rec = run(f"a {word} sphere", Path(out) / f"{word}_s{s}", s, **settings)
        after = aspect_ratio(rec["V"])
        rows.append({"seed": s, "before": before, "after": after, "ratio": after / before})
        runs.append(_measured(rec, after))
    return rows, result_row(word, f"a {word} sphere", "height/width", "height_width", runs, before=before)


def ablation_experiment(out, seeds, jacobian_results=None, **settings):
    """'a cube' with Jacobians (reusing ``jacobian_results`` {seed: record} where given), vertices,
    no VC: per-seed rows and one JSON row per variant (measure: Chamfer reduction %; the
    self-intersecting faces are every row's column)."""
    V0, F = SOURCE
    before = chamfer_to_cube(V0, F)
    rows, json_rows = [], []
    for variant, extra in ABLATIONS:
        runs = []
        for s in seeds:
            if variant == "jacobians" and jacobian_results and s in jacobian_results:
                rec = jacobian_results[s]
            else:
                rec = run("a cube", Path(out) / f"abl_{variant}_s{s}", s, **extra, **settings)
            si = self_intersections(rec["V"], F)
            after = chamfer_to_cube(rec["V"], F)
            rows.append({"variant": variant, "seed": s, "self_intersecting_faces_%": 100 * si["face_ratio"],
                         "intersecting_pairs": si["pairs"], "chamfer_to_cube": after,
                         "chamfer_reduction_%": 100 * (1 - after / before)})
            runs.append(_measured(rec, rows[-1]["chamfer_reduction_%"]))
        json_rows.append(result_row("ablation", "a cube", "Chamfer reduction %", "chamfer_reduction_%", runs,
                                    before=before, variant=variant, options=extra))
    return rows, json_rows


def _task_value(task: str, V) -> float:
    """A task's measure of the result V: Chamfer reduction % for "cube", height/width otherwise."""
    V0, F = SOURCE
    if task == "cube":
        return 100 * (1 - chamfer_to_cube(V, F) / chamfer_to_cube(V0, F))
    return aspect_ratio(V)


def _task_row(experiment, task, variant, extra, runs):
    V0, F = SOURCE
    if task == "cube":
        return result_row(experiment, TASKS[task], "Chamfer reduction %", "chamfer_reduction_%", runs,
                          before=chamfer_to_cube(V0, F), variant=variant, options=extra)
    return result_row(experiment, TASKS[task], "height/width", "height_width", runs, before=aspect_ratio(V0),
                      variant=variant, options=extra)


def param_experiment(out, seeds, **settings):
    """Each task with the other parameterisations (``PARAMS``): one JSON row per (task, param).
    The cube's vertex runs are the ablation's (same folder, reused with --resume)."""
    json_rows = []
    for task in TASKS:
        for variant, extra in PARAMS:
            name = "abl_vertices" if (task, variant) == ("cube", "vertices") else f"{task}_{variant}"
            runs = [_measured(rec, _task_value(task, rec["V"]))
                    for rec in (run(TASKS[task], Path(out) / f"{name}_s{s}", s, **extra, **settings) for s in seeds)]
            json_rows.append(_task_row("params", task, variant, extra, runs))
    return json_rows


def lambda_experiment(out, seeds, **settings):
    """"a cube" with ``--param normals`` at each λ of ``LAMBDAS`` (λ 16 is the params experiment's row)."""
    json_rows = []
    for lam in LAMBDAS:
        extra = dict(NORMALS, normals_lambda=lam)
        runs = [_measured(rec, _task_value("cube", rec["V"]))
                for rec in (run("a cube", Path(out) / f"cube_normals_l{lam:g}_s{s}", s, **extra, **settings)
                            for s in seeds)]
        json_rows.append(_task_row("lambda", "cube", f"normals λ {lam:g}", extra, runs))
    return json_rows


def _fmt(v) -> str:
    if v is None:
        return "–"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def table(rows) -> str:
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(_fmt(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def _mean_spread(stats: dict) -> str:
    """'mean ± std (min – max)' of a ``spread`` dict; the mean alone for one seed."""
    if stats["std"] is None:
        return f"{_fmt(stats['mean'])} (one seed)"
    return f"{_fmt(stats['mean'])} ± {_fmt(stats['std'])} ({_fmt(stats['min'])} – {_fmt(stats['max'])})"


def _flag(key: str, value) -> str:
    """A setting as the command-line flag that gives it: ``--param vertices``, ``--no-vc``."""
    name = key.replace("_", "-")
    if isinstance(value, bool):
        return f"`--{name}`" if value else f"`--no-{name}`"
    return f"`--{name} {value}`"


def _written_at(row: dict) -> str:
    """How the runs' results were written: "1" where every run's result added no self-intersection,
    else per moved run its lowest strength, and for a local move the share of faces kept at full
    strength and the edit kept (a results file from before local moves has only s and the pairs)."""
    moved = [(r["seed"], r["intersections"]) for r in row["runs"]
             if r.get("intersections") and r["intersections"]["s"] < 1.0]
    if not any(r.get("intersections") for r in row["runs"]):
        return "–"

    def one(seed, i):
        if i.get("mode") == "local":
            return (f"seed {seed}: local, {100 * i['full_strength_share']:.0f} % of faces at 1, kept "
                    f"{i['kept']:.2f} (lowest {i['s']:.3f})")
        return f"seed {seed}: {i['s']:.3f} ({i['new_pairs_before']} pairs)"

    return "1" if not moved else ", ".join(one(s, i) for s, i in moved)


def quality_table(results: dict) -> str:
    """The Markdown table of a quality results file (the dict ``main`` writes to ``--json``).

    One line per row: prompt (and the variant's flags), measure, mean, spread over seeds (sample std, min – max),
    the per-seed values, self-intersecting faces % (mean ± std over seeds), where on the line from the
    source the results were written (1: as made; below 1, moved back off new self-intersections), Geometry in Style's area
    ratio (mean / std over all the row's faces) and volume ratio (mean ± std over its runs); then a
    line naming the command, the version and the seeds. A row made of the same runs as an earlier
    one (the ablation's Jacobian variant reuses the "a cube" runs) is not repeated.
    """
    head = ["prompt", "measure", "mean", "spread (std; min – max)", "per seed", "self-intersecting faces %",
            "written at", "area ratio (mean / std)", "volume ratio"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    shown = set()
    for row in results["rows"]:
        runs = tuple(r["dir"] for r in row["runs"])
        if runs in shown:
            continue
        shown.add(runs)
        prompt = row["prompt"] + "".join(f", {_flag(k, v)}" for k, v in (row.get("options") or {}).items())
        spread_text = ("–" if row["std"] is None
                       else f"± {row['std']:.3g}; {_fmt(row['min'])} – {_fmt(row['max'])}")
        seeds = ", ".join(f"{s}: {_fmt(v)}" for s, v in zip(row["seeds"], row["values"]))
        si = row["self_intersecting_faces_%"]
        gis = row["geometry_in_style"]
        area = ("–" if gis["area_ratio_mean"] is None
                else f"{gis['area_ratio_mean']:.3f} / {gis['area_ratio_std']:.3f}")
        vol = ("–" if gis["volume_ratio_mean"] is None
               else f"{gis['volume_ratio_mean']:.3f} ± {gis['volume_ratio_std']:.3f}")
        si_text = _fmt(si["mean"]) + ("" if si["std"] is None else f" ± {si['std']:.3g}")
        lines.append("| " + " | ".join([prompt, row["measure"], _fmt(row["mean"]), spread_text, seeds, si_text,
                                        _written_at(row), area, vol]) + " |")
    seeds = results.get("settings", {}).get("seeds")
    lines += ["", f"Made by `{results.get('command', 'python benchmarks/quality.py')}` (mideform "
                  f"{results.get('mideform_version', '?')}, seeds {' '.join(map(str, seeds or []))})."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--iters", type=int)
    p.add_argument("--out", default="out/quality")
    p.add_argument("--json", default=str(DEFAULT_JSON), metavar="PATH",
                   help="machine-readable results (default benchmarks/results/quality_demo.json)")
    p.add_argument("--only", choices=("cube", "tall", "flat", "ablation", "params", "lambda"), nargs="+")
    p.add_argument("--resume", action="store_true", help="reuse finished runs in --out made with the same settings")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", help="other settings on top of the demo preset")
    argv = sys.argv[1:] if argv is None else list(argv)
    a = p.parse_args(argv)
    settings = {"iters": a.iters} if a.iters else {}
    for item in a.set:
        key, _, value = item.partition("=")
        settings[key] = parse_setting(key, value)
    config = resolve_config("demo", prompt="a cube", base_prompt=BASE_PROMPT, seed=a.seeds[0], **settings).to_dict()
    if a.resume:  # finished runs in --out with the same settings are reused, interrupted ones continued
        settings["resume"] = True
    started, t0 = datetime.datetime.now().astimezone().isoformat(timespec="seconds"), time.perf_counter()
    todo = a.only or ["cube", "tall", "flat", "ablation", "params", "lambda"]
    json_rows, cube_results = [], None
    if "cube" in todo:
        rows, cube_results, row = cube_experiment(a.out, a.seeds, **settings)
        json_rows.append(row)
        print("\n'a cube': Chamfer distance to a unit cube, the mesh scaled to unit volume\n" + table(rows))
        print(f"reduction % over seeds: {_mean_spread(row)}")
    for word in ("tall", "flat"):
        if word in todo:
            rows, row = proportion_experiment(a.out, a.seeds, word, **settings)
            json_rows.append(row)
            print(f"\n'a {word} sphere': height/width\n" + table(rows))
            print(f"height/width over seeds: {_mean_spread(row)}")
    if "ablation" in todo:
        rows, ablation_rows = ablation_experiment(a.out, a.seeds, cube_results, **settings)
        json_rows += ablation_rows
        print("\nablations on 'a cube'\n" + table(rows))
        for row in ablation_rows:
            print(f"{row['variant']}: reduction % {_mean_spread(row)}; self-intersecting faces % "
                  f"{_mean_spread(row['self_intersecting_faces_%'])}")
    for name, experiment in (("params", param_experiment), ("lambda", lambda_experiment)):
        if name in todo:
            rows = experiment(a.out, a.seeds, **settings)
            json_rows += rows
            for row in rows:
                print(f"{name}: {row['prompt']} {row['variant']}: {row['measure']} {_mean_spread(row)}")
    results = {
        "benchmark": "quality", "mideform_version": mideform.__version__,
        "command": "python benchmarks/quality.py" + (" " + shlex.join(argv) if argv else ""), "argv": argv,
        "settings": {"preset": "demo", "source": "icosphere(3)", "source_faces": int(len(SOURCE[1])),
                     "base_prompt": BASE_PROMPT, "seeds": a.seeds, "experiments": todo,
                     "overrides": {k: v for k, v in settings.items() if k != "resume"}, "resume": a.resume},
        "config": {k: v for k, v in config.items() if k not in ("prompt", "seed")},
        "started": started, "wall_time_s": time.perf_counter() - t0, "rows": json_rows,
    }
    write_json(a.json, results)
    print(f"\nover seeds {' '.join(map(str, a.seeds))}\n" + quality_table(results) + f"wrote {a.json}")
    return results


if __name__ == "__main__":
    main()
