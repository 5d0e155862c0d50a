"""``mideform sweep``: run a manifest of (mesh, prompt, base prompt, options) rows and tabulate them.

Rows run in local worker processes (``concurrent.futures``) or, given a scheduler address, on a
Dask cluster (``dask.distributed``). Each row writes its run to ``OUT/runs/ROW_ID/`` and its
metrics to ``metrics.json`` there; a row whose metrics exist is not run again, so a sweep can be
resumed. Failures (missing mesh, bad options, a crash) are reported in the table; the other rows
go on. Then: ``table.csv``/``table.md`` (one line per row), ``variants.csv``/``variants.md`` (the
paper's Table 1: means per variant — default, vertices, no-vc — and CLIP R-precision), loss
curves and a bar chart (PNG).
"""
from __future__ import annotations

import concurrent.futures
import csv
import hashlib
import io
import json
import multiprocessing
import os
import traceback
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from ..config import DeformConfig

__all__ = ["Row", "read_manifest", "run_row", "sweep", "variant_of", "ManifestError"]

METRIC_COLUMNS = ("self_intersection_faces_%", "intersecting_pairs_per_face", "flipped_faces", "conformal_mean",
                  "log_area_ratio_std", "chamfer_to_source", "r_precision_top1", "final_clip_loss", "wall_time_s")


class ManifestError(ValueError):
    """The manifest file itself cannot be read; one line."""


@dataclass
class Row:
    """One manifest row: what to deform into what, with which settings."""

    index: int
    mesh: str
    prompt: str
    base_prompt: str | None = None
    options: dict = field(default_factory=dict)
    problem: str | None = None  # set when the row cannot run (reported in the table)

    @property
    def variant(self) -> str:
        return variant_of(self.options)

    @property
    def id(self) -> str:
        key = json.dumps([self.mesh, self.prompt, self.base_prompt, self.options], sort_keys=True)
        stem = Path(self.mesh).stem or "mesh"
        return f"{stem}-{self.variant}-{hashlib.sha1(key.encode()).hexdigest()[:8]}"


def variant_of(options: dict) -> str:
    """'vertices', 'no-vc', 'vertices-no-vc' or 'default' from a row's options."""
    parts = []
    if options.get("param") == "vertices":
        parts.append("vertices")
    if options.get("vc") is False:
        parts.append("no-vc")
    return "-".join(parts) or "default"


_FIELD_TYPES = {f.name: f.type for f in fields(DeformConfig)}


def _coerce(key: str, value):
    """A manifest option value to the DeformConfig field's type ('10' -> 10, 'false' -> False)."""
    if key == "preset":
        return str(value)
    kind = str(_FIELD_TYPES.get(key, "str"))
    if isinstance(value, str):
        v = value.strip()
        if "bool" in kind:
            if v.lower() in ("true", "1", "yes"):
                return True
            if v.lower() in ("false", "0", "no"):
                return False
            raise ValueError(f"{key}={value!r}: expected true or false")
        if "int" in kind:
            return int(v)
        if "float" in kind:
            return float(v)
        return v
    return value


def _parse_options(text) -> dict:
    if text is None or text == "":
        return {}
    if isinstance(text, dict):
        items = text.items()
    else:  # CSV: "param=vertices;vc=false;iters=50"
        items = []
        for part in str(text).replace(",", ";").split(";"):
            if part.strip():
                if "=" not in part:
                    raise ValueError(f"option {part.strip()!r} is not key=value")
                k, v = part.split("=", 1)
                items.append((k.strip().replace("-", "_"), v))
    out = {}
    for k, v in items:
        k = k.replace("-", "_")
        if k not in _FIELD_TYPES and k != "preset":
            raise ValueError(f"unknown option {k!r}")
        out[k] = _coerce(k, v)
    return out


def read_manifest(path) -> list[Row]:
    """Rows of a YAML (list of mappings) or CSV (columns mesh, prompt, base_prompt, options) manifest.

    Mesh paths are relative to the manifest's folder. Bad rows are kept with ``problem`` set;
    duplicates of an earlier row are marked as such. Raises ManifestError if the file is unusable.
    """
    path = Path(path)
    if not path.is_file():
        raise ManifestError(f"{path}: manifest not found")
    text = path.read_text()
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ManifestError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
        if isinstance(data, dict) and "rows" in data:
            data = data["rows"]
        if not isinstance(data, list):
            raise ManifestError(f"{path}: expected a list of rows (mesh, prompt, base_prompt, options)")
        raw = data
    elif path.suffix.lower() == ".csv":
        raw = list(csv.DictReader(io.StringIO(text)))
        if raw and not {"mesh", "prompt"} <= set(raw[0]):
            raise ManifestError(f"{path}: the CSV needs columns mesh, prompt (and base_prompt, options)")
    else:
        raise ManifestError(f"{path}: use a .yaml/.yml or .csv manifest")
    rows, seen = [], {}
    for i, r in enumerate(raw):
        if not isinstance(r, dict):
            rows.append(Row(i, "", "", problem=f"row {i} is not a mapping"))
            continue
        mesh = str(r.get("mesh") or "")
        row = Row(i, str((path.parent / mesh).resolve()) if mesh else "", str(r.get("prompt") or ""),
                  (r.get("base_prompt") or None))
        try:
            row.options = _parse_options(r.get("options"))
        except ValueError as exc:
            row.problem = f"bad options: {exc}"
        if not row.problem and not mesh:
            row.problem = "no mesh given"
        elif not row.problem and not Path(row.mesh).is_file():
            row.problem = f"mesh not found: {mesh}"
        elif not row.problem and not row.prompt.strip():
            row.problem = "empty prompt"
        if not row.problem:
            if row.id in seen:
                row.problem = f"duplicate of row {seen[row.id]}"
            else:
                seen[row.id] = i
        rows.append(row)
    return rows


def run_row(row: Row, out: str, eval_encoder: str = "auto", threads: int | None = None) -> dict:
    """Run one row (unless its metrics exist) and return its metrics dict; never raises."""
    run_dir = Path(out) / "runs" / row.id
    done = run_dir / "metrics.json"
    if done.is_file():
        return dict(json.loads(done.read_text()), skipped=True)
    base = {"row": row.index, "id": row.id, "mesh": row.mesh, "prompt": row.prompt, "variant": row.variant}
    try:
        if threads:
            import torch

            torch.set_num_threads(threads)
        from ..guidance.encoders import load_encoder
        from .rprecision import eval_embeddings
        from ..geometry.mesh import load_mesh, normalize
        from .metrics import mesh_metrics
        from ..run import deform

        opts = dict(row.options)
        preset = opts.pop("preset", "cpu")
        summary = deform(row.mesh, row.prompt, row.base_prompt, run_dir / "run", preset=preset, progress=False,
                         resume=True, **opts)
        src = load_mesh(row.mesh)
        res = load_mesh(run_dir / "run" / "result.obj")
        m = mesh_metrics(res.V_file, res.F_file, src.V_file)
        V_unit, _ = normalize(res.V)
        enc = load_encoder(eval_encoder)
        emb = eval_embeddings(V_unit, res.F, enc)
        out_row = dict(base, status="ok", iterations=summary["iterations_done"], wall_time_s=summary["wall_time_s"],
                       final_clip_loss=summary["final_losses"].get("clip"),
                       **{"self_intersection_faces_%": 100 * m["self_intersections"]["face_ratio"],
                          "intersecting_pairs_per_face": m["self_intersections"]["pairs_per_face"]},
                       flipped_faces=m["flipped_faces"], conformal_mean=m["distortion"]["conformal"]["mean"],
                       log_area_ratio_std=m["distortion"]["log_area_ratio_std"],
                       chamfer_to_source=m["chamfer_to_source"], eval_encoder=enc.describe()["name"],
                       embedding=emb.tolist())
        done.write_text(json.dumps(out_row))
        return out_row
    except Exception as exc:  # a failing row is reported, the sweep goes on
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        (run_dir).mkdir(parents=True, exist_ok=True)
        (run_dir / "error.txt").write_text(traceback.format_exc())
        return dict(base, status=f"failed: {first}")


def _run_local(rows, out, workers, eval_encoder, report):
    threads = max(1, (os.cpu_count() or 1) // workers)
    if workers == 1:
        return [report(run_row(r, out, eval_encoder)) for r in rows]
    ctx = multiprocessing.get_context("spawn")  # Mitsuba/Dr.Jit state must not be forked
    results = []
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(run_row, r, out, eval_encoder, threads) for r in rows]
        for f in concurrent.futures.as_completed(futures):
            results.append(report(f.result()))
    return results


def _run_dask(rows, out, scheduler, eval_encoder, report):
    from dask.distributed import Client, as_completed

    client = scheduler if not isinstance(scheduler, str) else Client(scheduler, timeout="10s")
    try:
        futures = client.map(run_row, rows, out=str(out), eval_encoder=eval_encoder, pure=False)
        return [report(f.result()) for f in as_completed(futures)]
    finally:
        if isinstance(scheduler, str):
            client.close()


def sweep(manifest, out, workers: int = 1, scheduler=None, eval_encoder: str = "auto", log=print) -> dict:
    """Run every row of ``manifest`` into ``out``; write and return the tables.

    scheduler : None (local processes, ``workers`` of them), a Dask scheduler address
    ('tcp://host:8786'), or a ``dask.distributed.Client``. An unreachable scheduler is reported
    and the rows run locally instead.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = read_manifest(manifest)
    runnable = [r for r in rows if not r.problem]
    results = [{"row": r.index, "id": r.id if r.mesh else "", "mesh": r.mesh, "prompt": r.prompt,
                "variant": r.variant, "status": f"not run: {r.problem}"} for r in rows if r.problem]
    for r in results:
        log(f"row {r['row']}: {r['status']}")

    def report(res):
        log(f"row {res['row']} ({res['id']}): {'skipped (done before)' if res.get('skipped') else res['status']}")
        return res

    if scheduler is not None:
        try:
            results += _run_dask(runnable, out, scheduler, eval_encoder, report)
            runnable = []
        except (OSError, TimeoutError) as exc:
            log(f"scheduler {scheduler} unreachable ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                "running the rows locally")
    if runnable:
        results += _run_local(runnable, out, workers, eval_encoder, report)
    results.sort(key=lambda r: r["row"])
    return _tables(results, out, eval_encoder, log)


def _tables(results, out: Path, eval_encoder: str, log) -> dict:
    ok = [r for r in results if r.get("status") == "ok"]
    if ok:  # R-precision needs the whole set's prompts: computed here, not per row
        import torch

        from ..guidance.encoders import load_encoder
        from .rprecision import r_precision

        enc = load_encoder(eval_encoder)
        prompts = sorted({r["prompt"] for r in ok})
        rp = r_precision([torch.tensor(r["embedding"]) for r in ok], [r["prompt"] for r in ok], prompts, enc)
        for r, p in zip(ok, rp["per_result_top1"]):
            r["r_precision_top1"] = p
    cols = ["row", "id", "mesh", "prompt", "variant", "status", "iterations", *METRIC_COLUMNS]
    table = [{c: _short(r.get(c)) for c in cols} for r in results]
    variants = []
    for v in sorted({r["variant"] for r in ok}):
        vr = [r for r in ok if r["variant"] == v]
        line = {"variant": v, "rows": len(vr)}
        for c in METRIC_COLUMNS:
            vals = [r[c] for r in vr if isinstance(r.get(c), (int, float))]
            line[c] = _short(float(np.mean(vals))) if vals else ""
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
    from ..atomic import atomic_write_bytes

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
        for key in ("clip", "delta_clip", "identity", "view_consistency", "total"):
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
