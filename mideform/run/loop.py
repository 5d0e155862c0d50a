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
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..io.atomic import atomic_write_bytes
from ..config import ConfigError, DeformConfig, resolve_config
from .figures import write_figures
from ..io import LoadedMesh, load_mesh, mesh_from_arrays
from ..geometry import NormalizeTransform, normalize
from ..geometry.strength_domain import PER_VERTEX
from ..optimize.losses import loss_names
from ..guidance.guidance import guidance_parts
from ..parameterization.constraints import constraints_for
from ..guidance.precision import guidance_precision
from ..optimize.deformation import STAGES, Deformation
from .assemble import assemble, prepare_guidance, segment_parts
from .segments import (Remeshing, is_new_topology, is_source, remesh_now, renderer_for, rest_from_tensors, rest_tensors,
                       untangle_on, write_remeshed_outputs, write_rest_mesh, write_segment_figures)
from .rebase import rest_crossings
from .snapshots import in_input_frame, read_snapshots, write_snapshot
from .folder import (CHECKPOINT, CHECKPOINT_FORMAT, RUN_FILE, RunError, prepare_out, read_log,
                     run_identity, write_log)
from .outputs import backoff_note, untangled, write_json, written_source_pairs, write_mesh_outputs, write_result_mesh
from ..render.backend import VARIANTS, make_deterministic, peak_memory_mib, resolve_device
from ..render.previews import preview_images, preview_layers, save_exr, save_png
from ..render.scenes import scene_mesh_file

__all__ = ["deform", "RunError", "Interrupted", "load_input"]

FIGURE_SNAPSHOTS = 6  # the last N snapshots go into the figures
BEST = ("total",)  # best_<name>.obj: the vertices with the lowest such loss, beside each guidance's ``keep_best``


class Interrupted(KeyboardInterrupt):
    """Raised after Ctrl-C once the checkpoint and the outputs so far are written."""

    def __init__(self, iteration: int, out: Path):
        super().__init__(f"interrupted after {iteration} iterations; outputs and checkpoint in {out}")
        self.iteration, self.out = iteration, out


def load_input(path):
    """A mesh file, or a scene XML whose ``mesh`` shape names one. Returns (LoadedMesh, scene XML bytes or None).

    For a scene, the mesh file is read with mideform's loader and the scene is used with its
    ``filename`` replaced by ``$mesh`` (written next to the outputs by ``deform``).
    """
    path = Path(path)
    if path.suffix.lower() != ".xml":
        return load_mesh(path), None
    mesh_path, scene_xml = scene_mesh_file(path)
    return load_mesh(mesh_path), scene_xml


@dataclass
class _Run:
    """What the loop and the outputs share: the folder, the mesh and its frame, the state, the log.

    snapshots : [(iterations done, (n,3) vertices in the unit frame)], kept in memory for the figures.
    best : {loss name: {"loss": float, "iteration": int, "V": (n,3) float32 tensor, unit frame,
    "parameter": the parameter V was solved from}}.
    """

    out: Path
    cfg: DeformConfig
    loaded: LoadedMesh
    transform: NormalizeTransform
    deformation: Deformation
    rows: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)
    best: dict = field(default_factory=dict)
    done: int = 0
    wall: float = 0.0
    source_pairs: dict = field(default_factory=dict)  # {obj: the source's own crossing pairs as written}, found once
    remeshing: Remeshing | None = None  # --remesh: the rest shape and the segments so far
    prepared: dict = field(default_factory=dict)  # what each guidance loaded (a rebase builds its guidance again)

    @property
    def source_V(self) -> np.ndarray:
        """(n,3) float64 the source in the unit frame (the first rest)."""
        return self.deformation.source.double().cpu().numpy()

    @cached_property
    def kept_best(self) -> tuple[str, ...]:
        """The losses whose lowest mesh is kept: each guidance's ``keep_best``, then ``BEST``."""
        return (*(n for kind in guidance_parts(self.cfg) for n in kind.keep_best), *BEST)


# --- the run ------------------------------------------------------------------------------------------
def deform(mesh, prompt: str | None = None, base_prompt: str | None = None, out="out", *, preset: str = "cpu",
           config_file=None, resume: bool = False, progress: bool = True, encoder=None, figures: bool = True,
           exr: bool = False, **settings) -> dict:
    """Deform ``mesh`` towards ``prompt``; write results to ``out``; return the summary dict.

    mesh : path of an OBJ/PLY/OFF/glTF/GLB file or scene XML, or a (V, F) pair of arrays.
    prompt / base_prompt : target text and a text describing the source (enables the Δclip loss).
    preset : "cpu" (default), "paper", "demo", "tiny"; config_file : JSON/TOML of settings;
    settings : any ``DeformConfig`` field (iters, views, res, alpha, beta, param, guidance, seed, …).
    encoder : for CLIP's guidance, an encoder spec (as ``--encoder``) or an already loaded Encoder.
    figures : PNG renders and figures; exr : also ``renders/*.exr``, linear radiance with alpha and depth.
    Mirrors ``mideform deform``; raises MeshError / ConfigError / RunError or a guidance's own
    error for bad input, ``Interrupted`` after Ctrl-C (outputs and checkpoint written).
    """
    if isinstance(encoder, str):  # a spec, like --encoder; else an Encoder object (or None)
        settings["encoder"], encoder = encoder, None
    explicit = {k for k, v in settings.items() if v is not None}
    cfg = _absolute_paths(resolve_config(preset, config_file, prompt=prompt, base_prompt=base_prompt, **settings))
    if not cfg.prompt and not cfg.image_prompt:
        raise ConfigError("no target: give --prompt with a text description of the target shape, or --image-prompt")
    out = Path(out)
    scene_xml = None
    if isinstance(mesh, (tuple, list)):
        loaded, label = mesh_from_arrays(*mesh), "<arrays>"
    else:
        loaded, scene_xml = load_input(mesh)
        label = str(Path(mesh).resolve())
    device, why = resolve_device(cfg.device)  # --device cuda without one: one line, before any output
    identity = run_identity(cfg, label)
    identity["device"] = {"device": device, "variant": VARIANTS[device],
                          "encoder_precision": guidance_precision(cfg.precision, device)}
    V_unit, transform = normalize(loaded.V, up=cfg.up)
    constraints = constraints_for(cfg, loaded, transform)  # bad --region/--anchors/--symmetry: before any output
    # a mesh or region the remesher cannot take: one line, before any output
    remeshing = Remeshing.start(cfg, loaded, V_unit, constraints) if cfg.remesh else None
    ckpt = prepare_out(out, identity, resume, device)  # the checkpoint to resume (resumable elsewhere), or None
    # each guidance loads and checks what it needs (a missing model: one line), before any output
    prepared = prepare_guidance(cfg, device, encoder=encoder, explicit=explicit)
    if cfg.device == "auto":  # after every check of the input: a refused run prints only its error
        print(f"mideform: device {device}" + (f" ({why})" if why else ""), file=sys.stderr)
    if cfg.deterministic:
        make_deterministic()
        if device == "cuda":
            print("mideform: --deterministic orders Mitsuba's work on the CPU only; on CUDA two runs can still part",
                  file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    if scene_xml is not None:
        atomic_write_bytes(out / "scene.xml", scene_xml)
        cfg = type(cfg)(**dict(cfg.to_dict(), scene=str(out / "scene.xml")))
    deformation = assemble(V_unit, loaded.F, cfg, prepared, constraints, device=device)
    run = _Run(out, cfg, loaded, transform, deformation, remeshing=remeshing, prepared=prepared)
    if ckpt is not None:
        if remeshing is not None:  # the rest the checkpoint was taken on
            remeshing.load_state(ckpt["remeshing"])
            if not is_source(remeshing.rest):
                run.deformation.rebase(*_segment(run, remeshing.rest))
        run.deformation.load_state_dict(ckpt["state"])
        run.done, run.wall = int(ckpt["iterations_done"]), float(ckpt["wall_s"])
        run.best = {k: dict(b, rest=rest_from_tensors(b.get("rest"))) if "rest" in b else b
                    for k, b in ckpt["best"].items()}
        run.snapshots = read_snapshots(run, {int(k): rest_from_tensors(r)
                                              for k, r in (ckpt.get("snapshot_rests") or {}).items()})
    write_json(out / RUN_FILE, identity)
    log_path = out / "log.jsonl"
    run.rows = read_log(log_path, run.done)
    write_log(log_path, run.rows)
    try:
        _loop(run, log_path, progress)
    except KeyboardInterrupt:
        _save_checkpoint(run)
        _finish(run, figures, exr, interrupted=True)
        raise Interrupted(run.done, out) from None
    _save_checkpoint(run)
    return _finish(run, figures, exr)


def _segment(run: _Run, rest) -> tuple:
    """The parameterisation, image formation and guidance of a rest shape, for ``Deformation.rebase``."""
    d = run.deformation
    return segment_parts(rest.V, rest.F, run.cfg, run.prepared, rest.constraints, d.device_name, d.precision)


def _absolute_paths(cfg: DeformConfig) -> DeformConfig:
    """The files a config names (region, anchors, pictures) as absolute paths, so that config.json
    finds them again from anywhere (``apply``, ``--resume``)."""
    def absolute(p):
        return p if p is None or p.startswith("box:") else str(Path(p).resolve())

    return type(cfg)(**dict(cfg.to_dict(), region=absolute(cfg.region), anchors=absolute(cfg.anchors),
                            image_prompt=tuple(absolute(p) for p in cfg.image_prompt),
                            base_image=absolute(cfg.base_image)))


def _loop(run: _Run, log_path: Path, progress: bool) -> None:
    """Iterations ``run.done`` … ``iters − 1``: one step, one log line, snapshots and checkpoints."""
    cfg, t_begin, wall_before, names = run.cfg, time.perf_counter(), run.wall, loss_names()
    bar = tqdm(range(run.done, cfg.iters), initial=run.done, total=cfg.iters, disable=not progress,
               desc="deform", unit="it", dynamic_ncols=True)
    try:
        with open(log_path, "a") as log:
            for t in bar:
                step = run.deformation.step(t)
                row = {"iter": t, **step.losses, "similarity": step.similarities, "lr": step.lr,
                       "rolled_back": step.rolled_back,
                       "times": {k: round(v, 5) for k, v in step.times.items()}}
                log.write(json.dumps(row) + "\n")
                log.flush()
                run.rows.append(row)
                _keep_best(run, step)
                run.done = t + 1
                run.wall = wall_before + time.perf_counter() - t_begin
                if step.rolled_back:
                    tqdm.write(f"iteration {t}: non-finite {step.losses['rejected']}; step undone, lr -> {step.lr:g}")
                bar.set_postfix({k: f"{step.losses[k]:.3f}" for k in names if k in step.losses}
                                | {"s/it": f"{sum(step.times.values()):.2f}"})
                if run.done % cfg.snapshot_every == 0 or run.done == cfg.iters:
                    write_snapshot(run, _current_vertices(run.deformation))
                if run.remeshing is not None and run.remeshing.due(run.done):
                    remesh_now(run, lambda V, p: _untangle(run, V, f"the rest at iteration {run.done}", p),
                               lambda rest: _segment(run, rest))
                if run.done % cfg.checkpoint_every == 0:
                    _save_checkpoint(run)
    finally:
        bar.close()
        run.wall = wall_before + time.perf_counter() - t_begin


def _target_labels(cfg) -> list[dict]:
    """[{"prompt": text} or {"image": path}, with "weight"], in the order of ``prompt_weights``."""
    labels = [{"prompt": p} for p in cfg.prompt] + [{"image": str(p)} for p in cfg.image_prompt]
    for label, w in zip(labels, cfg.target_weights):
        label["weight"] = round(w, 6)
    return labels


def _keep_best(run: _Run, step) -> None:
    """Remember the vertices of the lowest finite losses so far: each guidance's ``keep_best`` and the total."""
    for name in run.kept_best:
        loss = step.losses.get(name)
        if step.vertices is None or loss is None or not np.isfinite(loss):
            continue
        if name not in run.best or loss < run.best[name]["loss"]:
            run.best[name] = {"loss": float(loss), "iteration": int(step.iteration), "V": step.vertices.clone(),
                              "parameter": None if step.parameter is None else step.parameter.clone()}
            if run.remeshing is not None:  # the rest it deforms, whose triangles it has
                run.best[name]["rest"] = run.remeshing.rest


def _save_checkpoint(run: _Run) -> None:
    buf = io.BytesIO()
    best = {k: dict(b, rest=None if b.get("rest") is None else rest_tensors(b["rest"]))
            for k, b in run.best.items()}
    torch.save({"format": CHECKPOINT_FORMAT, "iterations_done": run.done, "wall_s": run.wall,
                "state": run.deformation.state_dict(), "best": best,
                "remeshing": None if run.remeshing is None else run.remeshing.state(),
                "snapshot_rests": {str(snap[0]): rest_tensors(snap[2]) for snap in run.snapshots[-FIGURE_SNAPSHOTS:]
                                   if len(snap) == 3 and is_new_topology(snap[2])}}, buf)
    atomic_write_bytes(run.out / CHECKPOINT, buf.getvalue())


def _current_vertices(deformation: Deformation) -> np.ndarray:
    with torch.no_grad():
        V = deformation.vertices().detach().double().cpu().numpy()
    if not np.isfinite(V).all():  # cannot happen after a rolled-back step; never write it
        raise RuntimeError("the deformed mesh has non-finite vertices; not written")
    return V


def _untangle(run: _Run, V: np.ndarray, what: str, parameter=None, rest=None) -> tuple[np.ndarray, dict]:
    """V (n,3, unit frame) moved back where, as written, it adds a self-intersection
    (``outputs.untangled``): with its parameter, J₀ + s_f·(J − J₀) solved (or V₀ + s_v·D, or R_i^s), else
    per vertex on the straight line from the rest (the solve is affine, so a single strength is
    the line J₀ + s·(J − J₀) and the run's constraints hold on it); one line says what it did.
    rest : the ``Rest`` V deforms (--remesh; default the current one); only the current segment's
    parameter has a path, an earlier segment's mesh goes back along the straight line."""
    remeshing = run.remeshing
    rest = rest if rest is not None else None if remeshing is None else remeshing.rest
    current = remeshing is None or rest is remeshing.rest
    parameter = parameter if current else None
    parameterization = run.deformation.parameterization
    V_src = run.source_V if is_source(rest) else rest.V

    def vertices_at(s):
        s = np.asarray(s, dtype=np.float64)
        if parameter is not None and (s.ndim or not parameterization.linear):  # normals: R^s is not the line
            return parameterization.vertices_at(parameter, s)
        return V_src + (s[:, None] if s.ndim else s) * (V - V_src)

    domain = parameterization.strength_domain if parameter is not None else PER_VERTEX
    allow = run.cfg.allow_intersections
    if not is_source(rest):
        pairs = remeshing.rest_pairs(run.transform) if current else rest_crossings(rest.V, rest.F, run.transform)
        V_out, record = untangle_on(rest, pairs, run.transform, vertices_at, domain, allow)
    else:
        obj = what != "the result" and run.loaded.gltf is not None  # best_*.obj of a glTF input: 17-digit OBJ
        if obj not in run.source_pairs:
            run.source_pairs[obj] = written_source_pairs(run.loaded, run.transform, V_src, obj=obj)
        source = run.source_pairs[obj]
        V_out, record = untangled(run.loaded, run.transform, V_src, vertices_at, allow=allow, domain=domain,
                                  mirror=parameterization.constraints.pair, source_pairs=source, obj=obj)
    note = backoff_note(record, what)
    if note:
        print(f"mideform: {note}", file=sys.stderr)
    return V_out, record


def _finish(run: _Run, figures: bool, exr: bool = False, interrupted: bool = False) -> dict:
    """The outputs of a run so far: meshes, renders, figures and summary.json; returns the summary."""
    d, cfg, loaded = run.deformation, run.cfg, run.loaded
    remeshing = run.remeshing
    V_src = run.source_V
    out_rest = None if remeshing is None else remeshing.rest
    if remeshing is not None and remeshing.final is not None:  # the last remesh, checked when it was made
        out_rest = remeshing.final[0]
        V_res, intersections = out_rest.V, remeshing.final_record
    else:
        V_res, intersections = _untangle(run, _current_vertices(d), "the result", d.parameterization.parameter)
    if is_new_topology(out_rest):
        paths = write_remeshed_outputs(run.out, loaded, run.transform, V_src, out_rest, V_res)
    else:
        paths = write_mesh_outputs(run.out, loaded, run.transform, V_src, V_res)
    best_intersections = {}
    for name, best in run.best.items():
        paths[f"best_{name}"] = run.out / f"best_{name}.obj"
        rest = best.get("rest")
        V_best, best_intersections[name] = _untangle(run, best["V"].double().cpu().numpy(), f"best_{name}.obj",
                                                     best["parameter"], rest)
        if is_new_topology(rest):
            write_rest_mesh(paths[f"best_{name}"], loaded, run.transform, rest, V_best)
        else:
            write_result_mesh(paths[f"best_{name}"], loaded, in_input_frame(run, V_best))
    F_res = loaded.F if out_rest is None else out_rest.F
    renderer = d.renderer if remeshing is None else renderer_for(cfg, V_res, F_res, d.device_name)
    source_renderer = d.renderer if remeshing is None else d.source_imaging.renderer
    if figures:
        for name, img in preview_images(renderer, V_res).items():
            save_png(run.out / "renders" / f"result_{name}.png", img)
        for name, img in preview_images(source_renderer, V_src).items():
            save_png(run.out / "renders" / f"source_{name}.png", img)
        res = max(96, min(256, 2 * cfg.res))
        if remeshing is None:
            snapshots = [V for _, V in run.snapshots][-FIGURE_SNAPSHOTS:]
            write_figures(run.out, V_src, V_res, loaded.F, snapshots, run.rows, res=res)
        else:
            write_segment_figures(run.out, loaded, V_src, out_rest, V_res, run.snapshots[-FIGURE_SNAPSHOTS:],
                                           run.rows, res)
    if exr:
        for who, r, V in (("result", renderer, V_res), ("source", source_renderer, V_src)):
            for name, layers in preview_layers(r, V).items():
                save_exr(run.out / "renders" / f"{who}_{name}.exr", layers)
    rows = run.rows
    stage_means = {s: float(np.mean([r["times"].get(s, 0.0) for r in rows])) if rows else 0.0 for s in STAGES}
    last = rows[-1] if rows else {}
    similarity = next((r["similarity"] for r in reversed(rows) if r.get("similarity")), None)
    targets = _target_labels(cfg)
    for k, t in enumerate(targets):
        t["final_similarity"] = None if similarity is None else round(float(similarity[k]), 6)
    summary = {
        "iterations_done": run.done,
        "iterations": cfg.iters,
        "interrupted": interrupted,
        "wall_time_s": round(run.wall, 3),
        "mean_time_per_iteration_s": round(sum(stage_means.values()), 4),
        "mean_time_per_stage_s": {k: round(v, 5) for k, v in stage_means.items()},
        "final_losses": {k: last[k] for k in (*loss_names(), "total") if k in last},
        "targets": targets,
        "constraints": d.parameterization.constraints.report(),
        "parameterization": d.parameterization.report(),
        "best": {name: {"iteration": b["iteration"], "loss": b["loss"], "intersections": best_intersections[name]}
                 for name, b in run.best.items()},
        "intersections": intersections,
        "rolled_back_steps": d.rollbacks,
        **({} if remeshing is None else {"segments": remeshing.segments,
                                         "result_mesh": {"vertices": int(len(V_res)), "faces": int(len(F_res))}}),
        "encoder": None if getattr(d.guidance, "encoder", None) is None else d.guidance.encoder.describe(),
        "guidance": d.guidance.describe(),
        "peak_memory_mib": {k: round(v, 1) for k, v in peak_memory_mib(d.device_name).items()},
        "device": {"device": d.device_name, "variant": VARIANTS[d.device_name], "encoder_precision": d.precision},
        "mesh": {"vertices": int(loaded.n_file_verts), "faces": int(len(loaded.F_file)),
                 "input": str(loaded.path), "format": loaded.format,
                 "file_vertices": int(loaded.report.get("file_vertices", loaded.n_file_verts))},
        "outputs": {k: str(v) for k, v in paths.items()},
    }
    write_json(run.out / "summary.json", summary)
    return summary
