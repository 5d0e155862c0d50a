"""``deform()``: one text-guided deformation run from a mesh file to a folder of results.

Handles what a long run needs: the output folder (never overwriting another run), checkpoints
written atomically every N iterations, ``resume``, Ctrl-C (writes a checkpoint and the outputs
so far), a progress bar, the per-iteration log and ``summary.json``.
"""
from __future__ import annotations

import io
import json
import sys
import time
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import torch
from tqdm import tqdm

from . import __version__
from .config import DeformConfig, resolve_config
from .figures import write_figures
from .geometry.mesh import LoadedMesh, MeshError, load_mesh, normalize, write_obj
from .optimize.deformation import STAGES, Deformation
from .atomic import atomic_write_bytes
from .outputs import preview_images, save_png, write_json, write_mesh_outputs
from .render.renderer import parse_scene_xml

__all__ = ["deform", "RunError", "Interrupted", "load_input"]

CHECKPOINT = "checkpoint.pt"
RUN_FILE = "config.json"


class RunError(ValueError):
    """The run cannot start as asked (output folder, resume); one line saying what to do."""


class Interrupted(KeyboardInterrupt):
    """Raised after Ctrl-C once the checkpoint and the outputs so far are written."""

    def __init__(self, iteration: int, out: Path):
        super().__init__(f"interrupted after {iteration} iterations; outputs and checkpoint in {out}")
        self.iteration, self.out = iteration, out


# --- input -----------------------------------------------------------------------------------------
def load_input(path):
    """A mesh file, or a scene XML whose ``mesh`` shape names one. Returns (LoadedMesh, scene or None).

    For a scene, the mesh file is read with mideform's loader and the scene is used with its
    ``filename`` replaced by ``$mesh`` (written next to the outputs by ``deform``).
    """
    path = Path(path)
    if path.suffix.lower() != ".xml":
        return load_mesh(path), None
    root = parse_scene_xml(path)
    shape = next((s for s in root.iter("shape") if s.get("id") == "mesh"), None)
    name = None if shape is None else next((e for e in shape if e.get("name") == "filename"), None)
    if name is None or name.get("value", "").startswith("$"):
        raise MeshError(f'{path}: needs <shape id="mesh"> with <string name="filename" value="your_mesh.obj"/>')
    mesh_path = (path.parent / name.get("value")).resolve()
    name.set("value", "$mesh")
    if shape.get("type") not in ("ply",):
        shape.set("type", "ply")  # mideform hands Mitsuba the mesh as PLY, whatever the file was
    buf = io.BytesIO()
    ElementTree.ElementTree(root).write(buf, encoding="utf-8", xml_declaration=True)
    return load_mesh(mesh_path), buf.getvalue()


def from_arrays(V, F, name="mesh") -> LoadedMesh:
    """A LoadedMesh for arrays given in code (nothing dropped, file order = given order)."""
    from .geometry.mesh import mesh_report

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if not np.isfinite(V).all():
        raise MeshError(f"{name}: vertex positions contain NaN or Inf")
    report = dict(mesh_report(V, F), unreferenced_vertices=0, triangulated_polygons=0)
    return LoadedMesh(Path(name), V, F, V.copy(), F.copy(), np.arange(len(V)), len(V), report)


# --- output folder -----------------------------------------------------------------------------------
def _identity(cfg: DeformConfig, mesh_label: str) -> dict:
    return {"mideform": __version__, "mesh": mesh_label, "config": cfg.to_dict()}


def _prepare_out(out: Path, identity: dict, resume: bool) -> bool:
    """Check the folder; return True if a checkpoint there should be resumed."""
    run_file = out / RUN_FILE
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} is a file; give a folder")
    if out.is_dir() and any(out.iterdir()):
        if not run_file.is_file():
            raise RunError(f"--out {out} is not empty and holds no mideform run; choose a new or empty folder")
        try:
            theirs = json.loads(run_file.read_text())
        except ValueError:
            raise RunError(f"{run_file} is unreadable; choose another --out") from None
        if not resume:
            raise RunError(f"--out {out} holds another run; pass --resume to continue it or choose another --out")
        ours_cfg, theirs_cfg = identity["config"], theirs.get("config", {})
        diff = sorted(k for k in set(ours_cfg) | set(theirs_cfg) if ours_cfg.get(k) != theirs_cfg.get(k))
        if theirs.get("mesh") != identity["mesh"]:
            diff.insert(0, "mesh")
        if diff:
            raise RunError(f"--resume: the run in {out} has other settings ({', '.join(diff)}); use the same ones or another --out")
        return (out / CHECKPOINT).is_file()
    return False


def _save_checkpoint(out: Path, deformation: Deformation, done: int, wall: float) -> None:
    buf = io.BytesIO()
    torch.save({"format": 1, "iterations_done": done, "wall_s": wall, "state": deformation.state_dict()}, buf)
    atomic_write_bytes(out / CHECKPOINT, buf.getvalue())


def _read_log(path: Path, keep_below: int) -> list[dict]:
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:  # a line cut by kill -9
            continue
        if row.get("iter", keep_below) < keep_below:
            rows.append(row)
    return rows


def _write_log(path: Path, rows: list[dict]) -> None:
    atomic_write_bytes(path, "".join(json.dumps(r) + "\n" for r in rows).encode())


# --- the run ------------------------------------------------------------------------------------------
def deform(mesh, prompt: str | None = None, base_prompt: str | None = None, out="out", *, preset: str = "cpu",
           config_file=None, resume: bool = False, progress: bool = True, encoder=None, images: bool = True,
           **settings) -> dict:
    """Deform ``mesh`` towards ``prompt``; write results to ``out``; return the summary dict.

    mesh : path of an OBJ/PLY/OFF file or scene XML, or a (V, F) pair of arrays.
    prompt / base_prompt : target text and a text describing the source (enables the Δclip loss).
    preset : "cpu" (default), "paper", "tiny"; config_file : JSON/TOML of settings;
    settings : any ``DeformConfig`` field (iters, views, res, alpha, beta, param, vc, seed, …).
    encoder : an encoder spec (as ``--encoder``) or an already loaded Encoder object.
    Mirrors ``mideform deform``; raises MeshError / ConfigError / EncoderError / RunError for bad
    input, ``Interrupted`` after Ctrl-C (outputs and checkpoint written).
    """
    from .guidance.encoders import EncoderError, load_encoder

    if isinstance(encoder, str):  # a spec, like --encoder; else an Encoder object (or None)
        settings["encoder"], encoder = encoder, None
    cfg = resolve_config(preset, config_file, prompt=prompt, base_prompt=base_prompt, **settings)
    if not isinstance(cfg.prompt, str) or not cfg.prompt.strip():
        raise EncoderError("empty prompt: give --prompt with a text description of the target shape")
    out = Path(out)
    scene_xml = None
    if isinstance(mesh, (tuple, list)):
        loaded, label = from_arrays(*mesh), "<arrays>"
    else:
        loaded, scene_xml = load_input(mesh)
        label = str(Path(mesh).resolve())
    identity = _identity(cfg, label)
    do_resume = _prepare_out(out, identity, resume)
    if encoder is None and cfg.encoder == "auto":
        from .guidance.encoders import auto_encoder

        encoder, note = auto_encoder()
        if note:
            print(f"mideform: {note}", file=sys.stderr)
    elif encoder is None:
        encoder = load_encoder(cfg.encoder)
    for p in filter(None, (cfg.prompt, cfg.base_prompt)):
        encoder.check_prompt(p)
    if cfg.vc:
        encoder.check_stride(cfg.vc_stride)  # before any output, not at the first view-consistency step
    out.mkdir(parents=True, exist_ok=True)
    if scene_xml is not None:
        atomic_write_bytes(out / "scene.xml", scene_xml)
        cfg = type(cfg)(**dict(cfg.to_dict(), scene=str(out / "scene.xml")))
    V_unit, transform = normalize(loaded.V)
    deformation = Deformation(V_unit, loaded.F, cfg, encoder)
    start, wall_before = 0, 0.0
    if do_resume:
        ckpt = torch.load(out / CHECKPOINT, weights_only=True)
        deformation.load_state_dict(ckpt["state"])
        start, wall_before = int(ckpt["iterations_done"]), float(ckpt["wall_s"])
    write_json(out / RUN_FILE, identity)
    log_path = out / "log.jsonl"
    rows = _read_log(log_path, start)
    _write_log(log_path, rows)
    t_begin = time.perf_counter()
    done = start
    bar = tqdm(range(start, cfg.iters), initial=start, total=cfg.iters, disable=not progress,
               desc="deform", unit="it", dynamic_ncols=True)
    try:
        with open(log_path, "a") as log:
            for t in bar:
                step = deformation.step(t)
                row = {"iter": t, **step.losses, "lr": step.lr, "rolled_back": step.rolled_back,
                       "times": {k: round(v, 5) for k, v in step.times.items()}}
                log.write(json.dumps(row) + "\n")
                log.flush()
                rows.append(row)
                done = t + 1
                if step.rolled_back:
                    tqdm.write(f"iteration {t}: non-finite {step.losses['rejected']}; step undone, lr -> {step.lr:g}")
                bar.set_postfix({k: f"{v:.3f}" for k, v in step.losses.items() if k in ("clip", "delta_clip", "identity", "view_consistency")}
                                | {"s/it": f"{sum(step.times.values()):.2f}"})
                if done % cfg.snapshot_every == 0 or done == cfg.iters:
                    _snapshot(out, deformation, loaded, transform, done)
                if done % cfg.checkpoint_every == 0:
                    _save_checkpoint(out, deformation, done, wall_before + time.perf_counter() - t_begin)
    except KeyboardInterrupt:
        bar.close()
        wall = wall_before + time.perf_counter() - t_begin
        _save_checkpoint(out, deformation, done, wall)
        _finish(out, deformation, loaded, transform, cfg, encoder, rows, done, wall, images, interrupted=True)
        raise Interrupted(done, out) from None
    bar.close()
    wall = wall_before + time.perf_counter() - t_begin
    _save_checkpoint(out, deformation, done, wall)
    return _finish(out, deformation, loaded, transform, cfg, encoder, rows, done, wall, images)


def _current_vertices(deformation: Deformation) -> np.ndarray:
    with torch.no_grad():
        V = deformation.vertices().double().numpy()
    if not np.isfinite(V).all():  # cannot happen after a rolled-back step; never write it
        raise RuntimeError("the deformed mesh has non-finite vertices; not written")
    return V


def _snapshot(out, deformation, loaded, transform, done) -> None:
    V = loaded.to_file_order(transform.invert(_current_vertices(deformation)))
    (out / "snapshots").mkdir(exist_ok=True)
    write_obj(out / "snapshots" / f"iter_{done:05d}.obj", V, loaded.F_file)


def _finish(out, deformation, loaded, transform, cfg, encoder, rows, done, wall, images, interrupted=False) -> dict:
    V_res = _current_vertices(deformation)
    paths = write_mesh_outputs(out, loaded, transform, deformation.V0.double().numpy(), V_res)
    if images:
        for name, img in preview_images(deformation.renderer, V_res).items():
            save_png(out / "renders" / f"result_{name}.png", img)
        for name, img in preview_images(deformation.renderer, deformation.V0.numpy()).items():
            save_png(out / "renders" / f"source_{name}.png", img)
        snapshots = [transform.apply(load_mesh(p).V_file[loaded.vertex_map])
                     for p in sorted((out / "snapshots").glob("iter_*.obj"))][-6:]
        write_figures(out, deformation.V0.double().numpy(), V_res, loaded.F, snapshots, rows,
                      res=max(96, min(256, 2 * cfg.res)))
    stage_means = {s: float(np.mean([r["times"].get(s, 0.0) for r in rows])) if rows else 0.0 for s in STAGES}
    last = rows[-1] if rows else {}
    summary = {
        "iterations_done": done,
        "iterations": cfg.iters,
        "interrupted": interrupted,
        "wall_time_s": round(wall, 3),
        "mean_time_per_iteration_s": round(sum(stage_means.values()), 4),
        "mean_time_per_stage_s": {k: round(v, 5) for k, v in stage_means.items()},
        "final_losses": {k: last[k] for k in ("clip", "delta_clip", "identity", "view_consistency", "total") if k in last},
        "rolled_back_steps": deformation.rollbacks,
        "encoder": encoder.describe(),
        "mesh": {"vertices": int(loaded.n_file_verts), "faces": int(len(loaded.F_file)),
                 "input": str(loaded.path)},
        "outputs": {k: str(v) for k, v in paths.items()},
    }
    write_json(out / "summary.json", summary)
    return summary
