"""A sweep's report: the per-row and per-variant tables (CSV and Markdown, with R-precision) and plots.

A variant's line holds the mean of each metric over its rows, except Geometry in Style's ratios
(``gis_*``), pooled as its comparison script pools them: the area ratio's mean and std are those of
all the variant's rows' per-face ratios together (a row with more faces weighs more), the volume
ratio's mean and std (ddof=0) are over the rows, one ratio each.
"""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from ...optimize.losses import loss_names
from ..metrics import pool_area_ratios

__all__ = ["METRIC_COLUMNS", "GIS_COLUMNS", "variant_statistics"]

METRIC_COLUMNS = ("self_intersection_faces_%", "intersecting_pairs_per_face", "flipped_faces", "conformal_mean",
                  "log_area_ratio_std", "chamfer_to_source", "r_precision_top1", "final_clip_loss", "wall_time_s")
# per row: Geometry in Style's area ratio mean/std over the row's faces and its volume ratio (the row
# also keeps gis_faces, the faces its area ratio is over, for pooling); per variant also gis_volume_ratio_std
GIS_COLUMNS = ("gis_area_ratio_mean", "gis_area_ratio_std", "gis_volume_ratio")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def variant_statistics(rows: list[dict]) -> dict:
    """The metric columns of one variant's line from its rows' metrics (dicts as ``run_row`` returns).

    Each of METRIC_COLUMNS: the mean over the rows that have it ("" if none). Geometry in Style:
    "gis_area_ratio_mean"/"gis_area_ratio_std" over the concatenated per-face ratios of the rows
    (``metrics.pool_area_ratios`` of their gis_faces, means and stds), "gis_volume_ratio" and
    "gis_volume_ratio_std" the mean and population std over the rows with a volume ratio.
    """
    line = {}
    for c in METRIC_COLUMNS:
        vals = [r[c] for r in rows if _number(r.get(c))]
        line[c] = float(np.mean(vals)) if vals else ""
    areas = [r for r in rows if _number(r.get("gis_faces")) and r["gis_faces"] > 0
             and _number(r.get("gis_area_ratio_mean")) and _number(r.get("gis_area_ratio_std"))]
    line["gis_area_ratio_mean"], line["gis_area_ratio_std"] = (
        pool_area_ratios([r["gis_faces"] for r in areas], [r["gis_area_ratio_mean"] for r in areas],
                         [r["gis_area_ratio_std"] for r in areas]) if areas else ("", ""))
    vols = [r["gis_volume_ratio"] for r in rows if _number(r.get("gis_volume_ratio"))]
    line["gis_volume_ratio"] = float(np.mean(vols)) if vols else ""
    line["gis_volume_ratio_std"] = float(np.std(vols)) if vols else ""
    return line


def _tables(results, out: Path, eval_encoder: str, log) -> dict:
    ok = [r for r in results if r.get("status") == "ok"]
    if ok:  # R-precision needs the whole set's prompts: computed here, not per row
        import torch

        from ...guidance.clip.encoders import load_encoder
        from ..rprecision import r_precision

        enc = load_encoder(eval_encoder)
        prompts = sorted({r["prompt"] for r in ok})
        rp = r_precision([torch.tensor(r["embedding"]) for r in ok], [r["prompt"] for r in ok], prompts, enc)
        for r, p in zip(ok, rp["per_result_top1"]):
            r["r_precision_top1"] = p
    cols = ["row", "id", "mesh", "prompt", "variant", "status", "iterations", *METRIC_COLUMNS, *GIS_COLUMNS]
    table = [{c: _short(r.get(c)) for c in cols} for r in results]
    variants = []
    for v in sorted({r["variant"] for r in ok}):
        vr = [r for r in ok if r["variant"] == v]
        line = {"variant": v, "rows": len(vr), **{c: _short(x) for c, x in variant_statistics(vr).items()}}
        if vr:
            prompts = sorted({r["prompt"] for r in ok})
            rp = r_precision([torch.tensor(r["embedding"]) for r in vr], [r["prompt"] for r in vr], prompts, enc)
            line["r_precision_top1"], line["r_precision_top5"] = _short(rp["top1"]), _short(rp["top5"])
        variants.append(line)
    _write_table(out / "table", table)
    if variants:
        _write_table(out / "variants", variants)
    _plots(results, variants, out)
    log(f"wrote {out / 'table.md'}, {out / 'variants.md'} and plots in {out / 'plots'}")
    return {"rows": table, "variants": variants}


def _short(v):
    if isinstance(v, float):
        return float(f"{v:.4g}")
    if isinstance(v, str) and len(v) > 120:
        return v[:117] + "..."
    return v if v is not None else ""


def _write_table(stem: Path, rows: list[dict]) -> None:
    from ...io.atomic import atomic_write_bytes

    keys = list(rows[0]) if rows else []
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic_write_bytes(stem.with_suffix(".csv"), buf.getvalue().encode())
    md = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    md += ["| " + " | ".join(str(r.get(k, "")) for k in keys) + " |" for r in rows]
    atomic_write_bytes(stem.with_suffix(".md"), ("\n".join(md) + "\n").encode())


def _plots(results, variants, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    for r in results:
        log_path = out / "runs" / str(r.get("id")) / "run" / "log.jsonl"
        if r.get("status") != "ok" or not log_path.is_file():
            continue
        rows = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
        fig, ax = plt.subplots(figsize=(5, 3))
        for key in (*loss_names(), "total"):
            pts = [(x["iter"], x[key]) for x in rows if key in x]
            if pts:
                ax.plot(*zip(*pts), label=key)
        ax.set_xlabel("iteration")
        ax.set_title(f"{r['prompt']} ({r['variant']})", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(plots / f"losses_{r['id']}.png", dpi=100)
        plt.close(fig)
    if variants:
        metrics = [c for c in ("self_intersection_faces_%", "conformal_mean", "chamfer_to_source", "r_precision_top1")
                   if any(isinstance(v.get(c), float) for v in variants)]
        fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3))
        for ax, c in zip(np.atleast_1d(axes), metrics):
            ax.bar([v["variant"] for v in variants], [v.get(c) or 0.0 for v in variants], color="#4c72b0")
            ax.set_title(c, fontsize=9)
            ax.tick_params(axis="x", labelsize=8, rotation=20)
        fig.tight_layout()
        fig.savefig(plots / "variants.png", dpi=100)
        plt.close(fig)
