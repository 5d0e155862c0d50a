"""Replaying a finished run at another strength: ``mideform apply`` (Geometry in Style's replay).

The map from Jacobians to vertices is affine and prefactored, so the mesh at strength s is one
solve from J₀ + s·(J − J₀), J the run's last Jacobians: s = 0 gives the source, s = 1 the run's
``result.obj`` (to float rounding), s > 1 exaggerates. The run's own constraints (region,
anchors, symmetry) hold at every strength, and the outputs keep the input's UVs and materials
as ``result.obj`` does. As ``deform`` does, a strength whose mesh would add a self-intersection
the source does not have is moved back where it would (J₀ + s_f·(J − J₀), s_f lowered around
each new intersection only; one strength for the whole mesh when that cannot clear it), and
reported (``allow_intersections`` keeps it).

A ``--param normals`` run keeps its target normals, so it can also be solved again at another λ
(``lam``, Geometry in Style's ``--lamb`` replay): the local step with the new weight, then the same
global solve; its strength s is R_i^s = exp(s·log R_i) per vertex (s = 0 the source, 1 the mesh at
that λ, which at the run's own λ is its result).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..config import ConfigError, DeformConfig
from ..io import load_mesh
from ..geometry import normalize
from ..parameterization.constraints import constraints_for
from ..parameterization.parameterization import build_parameterization, settings_of
from ..io.gltf import GLTF_EXTENSIONS
from .outputs import copy_materials, result_name, untangled, write_result_mesh, written_source_pairs
from .folder import CHECKPOINT, RUN_FILE, RunError, read_checkpoint
from .loop import load_input
from .segments import LastSegment, is_new_topology, write_rest_mesh

__all__ = ["apply_run", "parse_strengths", "strength_paths"]


def parse_strengths(text) -> list[float]:
    """'0,0.5,1' (or a number, or a list of numbers) -> [0.0, 0.5, 1.0]; ConfigError if not numbers."""
    items = text.split(",") if isinstance(text, str) else np.atleast_1d(text).tolist()
    try:
        values = [float(t) for t in items if str(t).strip()]
    except ValueError:
        raise ConfigError(f"--strength {text}: expected numbers, comma-separated (e.g. 0,0.5,1,1.5)") from None
    if not values or not all(np.isfinite(values)):
        raise ConfigError(f"--strength {text}: expected finite numbers, comma-separated (e.g. 0,0.5,1,1.5)")
    return values


def strength_paths(out, strengths: list[float]) -> list[Path]:
    """One strength: ``out`` itself; several: ``<stem>_s<value><suffix>`` beside it."""
    out = Path(out)
    if len(strengths) == 1:
        return [out]
    return [out.with_name(f"{out.stem}_s{s:g}{out.suffix or '.obj'}") for s in strengths]


def _read_run(run_dir: Path):
    try:
        meta = json.loads((run_dir / RUN_FILE).read_text())
        known = {k: v for k, v in meta["config"].items() if k in DeformConfig.__dataclass_fields__}
        cfg = DeformConfig(**known)
    except FileNotFoundError:
        raise RunError(f"{run_dir}: no {RUN_FILE}; give the folder of a mideform deform run") from None
    except (ValueError, KeyError, TypeError):
        raise RunError(f"{run_dir / RUN_FILE}: unreadable; give the folder of a mideform deform run") from None
    if not (run_dir / CHECKPOINT).is_file():
        raise RunError(f"{run_dir}: no {CHECKPOINT}; the run has not finished an iteration")
    ckpt = read_checkpoint(run_dir)  # a GPU run's too, on the CPU
    state = ckpt["state"]
    mesh = Path(meta.get("mesh", ""))
    if mesh.is_file():
        loaded, _ = load_input(mesh)
    elif (run_dir / "source_colors.ply").is_file():  # a run from arrays, or the input moved: its own copy
        loaded = load_mesh(run_dir / "source_colors.ply")
    else:
        raise RunError(f"{run_dir}: the input mesh {mesh} is gone and the run has no source_colors.ply")
    return cfg, state["parameter"], loaded, ckpt.get("remeshing")


def _signed(record: dict, sign: float) -> dict:
    """The search's record with its strengths on the side asked for (a negative S reverses the edit)."""
    if sign > 0:
        return record
    return dict(record, **{k: -record[k] for k in ("s", "s_max", "s_dirty", "lowest_strength") if record.get(k) is not None})


def apply_run(run_dir, strengths, out, *, figures: bool = True, allow_intersections: bool = False,
              lam: float | None = None, local_step: str | None = None) -> dict:
    """Write the run in ``run_dir`` at each strength in ``strengths`` (list of floats) to ``out``.

    out : the mesh file for one strength; for several, ``<stem>_s<value>.obj`` beside it and,
    with ``figures``, ``<stem>_strip.png`` (the meshes left to right in correspondence colours).
    allow_intersections : write each strength as asked even where it adds self-intersections.
    lam : for a ``--param normals`` run, the λ to solve its normals at, in Geometry in Style's units
    (None: the run's own).
    local_step : for a ``--param normals`` run, "gis" or "minimiser" (None: the run's own).
    Returns {"parameterization": {"kind", and "lambda" for normals}, "outputs": [paths], "strengths": asked, "written": per strength the lowest strength
    written anywhere (lowered where it added self-intersections), "intersections": per strength
    the search's record (None for 0), "solve_s": [seconds per strength], "strip": path or None}.
    """
    run_dir, out = Path(run_dir), Path(out)
    if out.is_dir():
        raise ConfigError(f"--out {out} is a folder; give a mesh file name such as {out / 'result.obj'}")
    cfg, parameter, loaded, remeshed = _read_run(run_dir)
    if remeshed is not None and min(strengths) < 0:
        raise ConfigError(f"--strength {min(strengths):g}: {run_dir} was remeshed during its run; a strength below 0 "
                          "has no mesh to go back past its last rest shape (give strengths >= 0)")
    if lam is not None:
        if "normals_lambda" not in settings_of(cfg.param, cfg):
            raise ConfigError(f"--lambda {lam:g}: only a --param normals run has a λ; {run_dir} is a --param {cfg.param} run")
        if not (np.isfinite(lam) and lam >= 0):
            raise ConfigError(f"--lambda {lam}: give a finite weight >= 0 (the run's own: {cfg.normals_lambda:g})")
    if local_step is not None and "normals_local_step" not in settings_of(cfg.param, cfg):
        raise ConfigError(f"--normals-local-step {local_step}: only a --param normals run has one; {run_dir} is a "
                          f"--param {cfg.param} run")
    wanted = Path(result_name(loaded)).suffix
    if out.suffix.lower() != wanted and not (loaded.gltf is not None and out.suffix.lower() in GLTF_EXTENSIONS):
        raise ConfigError(f"--out {out}: the run's input is written as {wanted}; give a file name ending in {wanted}")
    V_unit, transform = normalize(loaded.V, up=cfg.up)
    own = settings_of(cfg.param, cfg)
    if lam is not None:
        own["normals_lambda"] = lam
    if local_step is not None:
        own["normals_local_step"] = local_step
    if remeshed is not None:
        segment = LastSegment(cfg, remeshed, parameter, own)
        if not segment.fits():
            raise RunError(f"{run_dir}: the checkpoint's parameter does not fit its rest shape (a damaged run folder?)")
        rest = segment.out_rest

        def write(path, V):
            if is_new_topology(rest):
                write_rest_mesh(path, loaded, transform, rest, V)
            else:
                write_result_mesh(path, loaded, loaded.to_file_order(transform.invert(V)))

        def strip_renderer(meshes):
            from .figures import COLOR_SCENE, Renderer
            from .segments import source_colours

            return Renderer(meshes[0], rest.F, scene=COLOR_SCENE, res=192, spp=16,
                            vertex_colors=source_colours(rest, V_unit, loaded.F))

        found = _write_strengths(strengths, out, loaded, segment.vertices_at,
                                 lambda s: segment.untangled(s, transform, allow_intersections), write,
                                 strip_renderer if figures else None)
        return {"parameterization": segment.parameterization.report(), **found}
    parameterization = build_parameterization(cfg.param, V_unit, loaded.F, constraints_for(cfg, loaded, transform), **own)
    if parameter.shape != parameterization.parameter.shape:
        raise RunError(f"{run_dir}: the checkpoint does not fit the mesh {loaded.path} (was it changed?)")
    source_pairs = written_source_pairs(loaded, transform, V_unit)

    def untangle(s):  # along the line to S, either way (S < 0 reverses the deformation)
        sign = 1.0 if s > 0 else -1.0
        V, record = untangled(loaded, transform, V_unit, lambda u: parameterization.vertices_at(parameter, sign * np.asarray(u)),
                              abs(s), allow=allow_intersections, domain=parameterization.strength_domain,
                              mirror=parameterization.constraints.pair, source_pairs=source_pairs)
        return V, _signed(record, sign)

    def strip_renderer(meshes):
        from .figures import color_renderer

        return color_renderer(V_unit, loaded.F, res=192)

    found = _write_strengths(strengths, out, loaded, lambda s: parameterization.vertices_at(parameter, s), untangle,
                             lambda path, V: write_result_mesh(path, loaded, loaded.to_file_order(transform.invert(V))),
                             strip_renderer if figures else None)
    return {"parameterization": parameterization.report(), **found}


def _write_strengths(strengths, out, loaded, solve, untangle, write, strip_renderer) -> dict:
    """Each strength's mesh written (``strength_paths``): solve(s) the mesh (n,3) unit frame, timed;
    for s ≠ 0 untangle(s) -> (mesh, the search's record) moved back where it adds crossings; write(path,
    mesh); with several strengths and a strip_renderer (meshes -> Renderer), the strip beside them.
    Returns apply_run's "outputs", "strengths", "written", "intersections", "solve_s" and "strip"."""
    paths, times, meshes, written, records = strength_paths(out, strengths), [], [], [], []
    out.parent.mkdir(parents=True, exist_ok=True)
    for s, path in zip(strengths, paths):
        t0 = time.perf_counter()
        V = solve(s)  # the solve, with the factor made once
        times.append(time.perf_counter() - t0)
        record = None
        if s != 0.0:
            V, record = untangle(s)
            s = record["s"]
        written.append(s)
        records.append(record)
        meshes.append(V)
        write(path, V)
    copy_materials(out.parent, loaded)
    strip = None
    if strip_renderer is not None and len(strengths) > 1:
        from .figures import snapshot_strip
        from ..render.previews import save_png

        strip = out.with_name(f"{out.stem}_strip.png")
        save_png(strip, snapshot_strip(strip_renderer(meshes), meshes))
    return {"outputs": [str(p) for p in paths], "strengths": list(strengths), "written": written,
            "intersections": records, "solve_s": times, "strip": None if strip is None else str(strip)}
