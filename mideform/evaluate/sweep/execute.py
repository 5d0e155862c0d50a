"""Running a sweep's rows: one row in this process, in local worker processes or on a Dask cluster."""
from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import os
import traceback
from pathlib import Path

from .manifest import Row, read_manifest
from .report import _tables

__all__ = ["run_row", "sweep"]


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
        from ...guidance.clip.encoders import load_encoder
        from ..rprecision import eval_embeddings
        from ...geometry import normalize
        from ...io import load_mesh
        from ..metrics import mesh_metrics
        from ...run import deform

        opts = dict(row.options)
        preset = opts.pop("preset", "cpu")
        prompt = opts.pop("prompt", row.prompt or None)  # several prompts: the row's list
        summary = deform(row.mesh, prompt, row.base_prompt, run_dir / "run", preset=preset, progress=False,
                         resume=True, **opts)
        src = load_mesh(row.mesh)
        res = load_mesh(summary["outputs"]["result"])  # result.obj, or result.glb for a glTF row
        m = mesh_metrics(res.V_file, res.F_file, src.V_file)
        V_unit, _ = normalize(res.V, up=opts.get("up", "+y"))
        enc = load_encoder(eval_encoder)
        emb = eval_embeddings(V_unit, res.F, enc)
        out_row = dict(base, status="ok", iterations=summary["iterations_done"], wall_time_s=summary["wall_time_s"],
                       final_clip_loss=summary["final_losses"].get("clip"),
                       **{"self_intersection_faces_%": 100 * m["self_intersections"]["face_ratio"],
                          "intersecting_pairs_per_face": m["self_intersections"]["pairs_per_face"]},
                       flipped_faces=m["flipped_faces"], conformal_mean=m["distortion"]["conformal"]["mean"],
                       log_area_ratio_std=m["distortion"]["log_area_ratio_std"],
                       chamfer_to_source=m["chamfer_to_source"],
                       gis_area_ratio_mean=m["geometry_in_style"]["area_ratio_mean"],
                       gis_area_ratio_std=m["geometry_in_style"]["area_ratio_std"],
                       gis_faces=m["geometry_in_style"]["faces"],
                       gis_volume_ratio=m["geometry_in_style"]["volume_ratio"], eval_encoder=enc.describe()["name"],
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
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        from ...config import ConfigError

        raise ConfigError("--scheduler needs Dask's distributed scheduler: pip install 'mideform[sweep]'") from None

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
