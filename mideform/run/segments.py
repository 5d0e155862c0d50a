"""A run in segments (``--remesh N``): when to remesh, the rebase, and the checks and writes of a
mesh whose triangles are no longer the input's.

``Remeshing`` is the run's remeshing state: the target length schedule (counted in remeshes,
times the source's mean edge length), the current rest (``rebase.Rest``), the last remesh's
result when the run has ended (``final``: written as the result, with its map onto the last rest
for ``apply``) and one record per segment for summary.json. ``remesh_now`` does one remesh after
an iteration: the deformed mesh is moved back where it adds crossings (on the segment's own path,
as the result is), remeshed, checked for crossings the remesh made (a remesh that makes one is
not taken: the rest is the checked mesh on its old triangles), and adopted as the next rest.
"""
from __future__ import annotations

import json
import time

import numpy as np

from ..geometry.backoff import back_off
from ..geometry.isotropic_remeshing import RemeshMap, remeshable, vertex_points
from ..options import schedule
from .rebase import Rest, mean_edge_length, moved_state, new_crossings, remesh_selection, remeshed_rest, rest_crossings

__all__ = ["Remeshing", "remesh_now", "untangle_on", "is_new_topology", "is_source", "identity_map"]


class Remeshing:
    """A remeshing run's state (module docstring). rest : the current ``Rest``; final : (Rest, RemeshMap
    onto the last rest) after the last iteration, else None; segments : [record]; base_length : the
    source's mean edge length (unit frame)."""

    def __init__(self, cfg, rest: Rest, base_length: float):
        self.cfg, self.rest, self.base_length = cfg, rest, float(base_length)
        self.source_rest = rest
        self.schedule = schedule(cfg.remesh_length)  # by remesh, from 0: RADmesh's count from 1
        self.final: tuple[Rest, RemeshMap] | None = None
        self.final_record: dict | None = None  # the intersection search's record of the result
        self.segments: list[dict] = []
        self._pairs = None  # the current rest's own crossings as written, found once per rest

    @classmethod
    def start(cls, cfg, loaded, V_unit, constraints) -> "Remeshing":
        """The first rest, the source (V_unit (n,3), ``loaded.F``); RemeshError (one line) for a mesh
        or region the remesher cannot take, before any output."""
        selected = remesh_selection(cfg, loaded)
        remeshable(loaded.F, selected, "region" if cfg.region else "mesh")
        return cls(cfg, Rest.of_source(V_unit, loaded.F, constraints, selected), mean_edge_length(V_unit, loaded.F))

    def due(self, done: int) -> bool:
        """Whether a remesh follows the iteration that made ``done`` iterations (RADmesh's: every N,
        and after the last)."""
        n = self.cfg.remesh
        return bool(n) and (done % n == 0 or done == self.cfg.iters)

    def length(self, done: int) -> float:
        """The target edge length of the remesh after ``done`` iterations (RADmesh's index done // N)."""
        return self.schedule(done // self.cfg.remesh - 1) * self.base_length

    def rest_pairs(self, transform) -> np.ndarray:
        if self._pairs is None:
            self._pairs = rest_crossings(self.rest.V, self.rest.F, transform)
        return self._pairs

    def adopt(self, rest: Rest) -> None:
        self.rest, self._pairs = rest, None

    # --- checkpoints --------------------------------------------------------------------------------
    def state(self) -> dict:
        final = None if self.final is None else {"rest": _tensors(self.final[0].state()),
                                                 "map": _tensors(_map_state(self.final[1]))}
        return {"rest": _tensors(self.rest.state()), "final": final, "final_record": self.final_record,
                "segments": self.segments}

    def load_state(self, state: dict) -> None:
        rest, self.final = read_rests(state)
        self.adopt(rest)
        self.final_record = state.get("final_record")
        self.segments = list(state.get("segments", []))


def read_rests(state: dict) -> tuple[Rest, tuple[Rest, RemeshMap] | None]:
    """A checkpoint's ``remeshing``: (the current rest, (the last remesh's result, its map onto that
    rest) or None)."""
    final = state.get("final")
    return Rest.from_state(_arrays(state["rest"])), None if final is None else (
        Rest.from_state(_arrays(final["rest"])), RemeshMap(**_arrays(final["map"])))


def _json_ready(record: dict) -> dict:
    """A record with JSON's types only (numpy numbers made plain): a checkpoint is read with weights_only."""
    return json.loads(json.dumps(record, default=lambda x: x.item() if isinstance(x, np.generic) else
                                 x.tolist() if isinstance(x, np.ndarray) else str(x)))


def _map_state(m: RemeshMap) -> dict:
    return {"face": m.face, "bary": m.bary, "parent": m.parent, "kept": m.kept, "kept_vertices": m.kept_vertices}


def _tensors(d: dict) -> dict:
    import torch

    return {k: torch.from_numpy(np.ascontiguousarray(v)) if isinstance(v, np.ndarray) else v for k, v in d.items()}


def _arrays(d: dict) -> dict:
    import torch

    return {k: v.numpy() if torch.is_tensor(v) else v for k, v in d.items()}


def identity_map(rest: Rest) -> RemeshMap:
    """The map of a mesh onto itself (a remesh not taken: the same triangles)."""
    n, m = len(rest.V), len(rest.F)
    return RemeshMap(*vertex_points(rest.F, n), np.arange(m), np.ones(m, bool), np.arange(n))


def untangle_on(rest: Rest, pairs, transform, vertices_at, domain, allow: bool, s_max: float = 1.0):
    """A mesh of ``rest``'s triangles moved back where it adds crossings the rest does not have
    (``pairs``: the rest's own, as written): ``geometry.backoff`` on the rest's triangles, as the mesh
    is written (an OBJ, exact). vertices_at : strength (one, or one per element of ``domain``) ->
    (n,3) unit frame, 0 the rest, ``s_max`` the mesh to check. Returns (V (n,3), the search's summary)."""
    found = back_off(vertices_at, rest.F, rest.V, domain, s_max=s_max, as_written=transform.invert, source_pairs=pairs,
                     allow=allow)
    return found.V, found.summary()


def is_new_topology(rest: Rest | None) -> bool:
    """Whether a rest's triangles are no longer the input's (a remesh was taken)."""
    return rest is not None and rest.remeshes > 0


def is_source(rest: Rest | None) -> bool:
    """Whether a rest is the source itself (no rebase yet)."""
    return rest is None or rest.iteration == 0


def remesh_now(run, untangle, rebuild) -> None:
    """The remesh after iteration ``run.done``: the deformed mesh checked (``untangle``: (V, parameter)
    -> (V, record), moved back on the segment's own path), remeshed, checked for crossings the remesh
    made, then the next rest (``rebuild``: Rest -> the segment's parts, for ``Deformation.rebase``),
    or after the last iteration, the result (``remeshing.final``)."""
    t0 = time.perf_counter()
    remeshing, d, cfg, loaded = run.remeshing, run.deformation, run.cfg, run.loaded
    rest = remeshing.rest
    with_parameter = d.parameterization.parameter.detach().clone()
    V = d.parameterization.vertices_at(with_parameter, 1.0)
    V_clean, record = untangle(V, with_parameter)
    length = remeshing.length(run.done)
    new, found = remeshed_rest(rest, V_clean, length, cfg.remesh_iters, run.source_V, loaded.F, run.done)
    made = np.zeros((0, 2), np.int64)
    if not cfg.allow_intersections:
        before = rest_crossings(V_clean, rest.F, run.transform)
        made = new_crossings(new, found, V_clean, rest.F, before, run.transform)
    if len(made):  # the remesh made crossings: the checked mesh, on its old triangles, is the rest
        new = Rest(V_clean, rest.F, rest.fixed, rest.free, rest.selected, rest.face, rest.bary, rest.parent, rest.kept,
                   rest.remeshes, run.done)
        found = identity_map(rest)
    final = run.done == cfg.iters
    if final:
        remeshing.final_record = _json_ready(dict(record, crossings_made_by_remesh=int(len(made))))
        remeshing.final = (new, found)
    else:
        parameterization, imaging, guidance = rebuild(new)
        state = moved_state(d.optimizer.state_dict(), found, rest.F, d.parameterization.strength_domain,
                            parameterization.parameter)
        d.rebase(parameterization, imaging, guidance, state)
        remeshing.adopt(new)
    remeshing.segments.append(_json_ready({
        "iteration": run.done, "remeshed": not len(made), "final": final, "faces_before": int(len(rest.F)),
        "faces_after": int(len(new.F)), "vertices_after": int(len(new.V)), "target_length": round(length, 6),
        "seconds": round(time.perf_counter() - t0, 4), "crossings_made_by_remesh": int(len(made)),
        "rest_check": {k: record[k] for k in ("mode", "s", "kept", "new_pairs_before", "new_pairs_after") if k in record}}))


# --- checkpoints of rests --------------------------------------------------------------------------
def rest_tensors(rest: Rest) -> dict:
    """A rest as a checkpoint holds it (tensors: ``torch.load(weights_only=True)`` reads no arrays)."""
    return _tensors(rest.state())


def rest_from_tensors(state: dict | None) -> Rest | None:
    return None if state is None else Rest.from_state(_arrays(state))


# --- what a remeshed run writes ---------------------------------------------------------------------
def source_colours(rest: Rest, V_source, F_source) -> np.ndarray:
    """(n,3) a rest's correspondence colours: the source's (``correspondence_colors`` of V_source,
    (k,3)) at each vertex's point on the source."""
    from ..io import correspondence_colors

    return rest.source_points(correspondence_colors(V_source), F_source)


def write_rest_mesh(path, loaded, transform, rest: Rest, V) -> None:
    """A mesh on a remeshed rest's triangles (V (n,3) unit frame), in the input's frame, as the input's
    format can hold a new topology (``io.remeshed_writers``: UVs and materials from the source points)."""
    from ..io.remeshed_writers import write_remeshed_mesh

    write_remeshed_mesh(path, loaded, transform.invert(np.asarray(V, np.float64)), rest.F, rest.face, rest.bary,
                        rest.parent, rest.kept)


def write_remeshed_outputs(out, loaded, transform, V_source, rest: Rest, V) -> dict:
    """``outputs.write_mesh_outputs`` for a result on a remeshed rest's triangles: the result in the
    input's format, the source's and the result's PLYs in correspondence colours (the result's from
    its source points). V_source (k,3), V (n,3): unit frame. Returns {name: path}."""
    from pathlib import Path

    from ..io import write_ply
    from .outputs import copy_materials, result_name

    out = Path(out)
    paths = {"result": out / result_name(loaded), "source_ply": out / "source_colors.ply",
             "result_ply": out / "result_colors.ply"}
    write_rest_mesh(paths["result"], loaded, transform, rest, V)
    copy_materials(out, loaded)
    V_src_file = transform.invert(np.asarray(V_source, np.float64))
    write_ply(paths["source_ply"], loaded.to_file_order(V_src_file), loaded.F_file,
              _file_colours(loaded, V_src_file))
    write_ply(paths["result_ply"], transform.invert(np.asarray(V, np.float64)), rest.F,
              source_colours(rest, V_src_file, loaded.F))
    return paths


def _file_colours(loaded, V_src_file) -> np.ndarray:
    from ..io import correspondence_colors

    return correspondence_colors(loaded.to_file_order(V_src_file))


def renderer_for(cfg, V, F, device: str):
    """A preview renderer of the mesh (V (n,3), F) in the run's scene (a result on new triangles)."""
    from ..render.formation import ImageFormation
    from .assemble import scene_settings

    return ImageFormation(V, F, **scene_settings(cfg, device)).renderer


def write_segment_figures(out, loaded, V_source, rest: Rest, V_result, snapshots: list, rows: list, res: int):
    """``figures.write_figures`` for meshes of several triangulations: each coloured by its source
    points. snapshots : [(iterations done, V (n,3), its Rest)]."""
    from .figures import write_figures

    F_src = loaded.F
    colour = {}

    def coloured(r: Rest):
        if id(r) not in colour:
            colour[id(r)] = (r.F, source_colours(r, V_source, F_src))
        return colour[id(r)]

    return write_figures(out, V_source, V_result, F_src, [(V, *coloured(r)) for _, V, r in snapshots], rows, res=res,
                         result=coloured(rest))


# --- apply: strength on the last segment ------------------------------------------------------------
class LastSegment:
    """``apply``'s path for a remeshed run: strength s from the last rest (0) to the result (1), along
    the parameterisation's own path on the rest's triangles, carried onto the result's triangles by
    the last remesh's map when the run ended with one.

    cfg : the run's DeformConfig; state : its checkpoint's ``remeshing``; parameter : its parameter;
    settings : the parameterisation's settings (``settings_of``, with apply's own λ)."""

    def __init__(self, cfg, state: dict, parameter, settings: dict):
        from ..parameterization.parameterization import build_parameterization

        (self.rest, self.final), self.parameter = read_rests(state), parameter
        self.parameterization = build_parameterization(cfg.param, self.rest.V, self.rest.F, self.rest.constraints,
                                                       **settings)
        self.out_rest = self.rest if self.final is None else self.final[0]

    def fits(self) -> bool:
        return tuple(self.parameter.shape) == tuple(self.parameterization.parameter.shape)

    def vertices_at(self, s) -> np.ndarray:
        """(n',3) unit frame: the mesh at strength s (one number, or per element of the
        parameterisation's domain when the run did not end with a remesh), on the result's triangles."""
        V = self.parameterization.vertices_at(self.parameter, s)
        return V if self.final is None else self.final[1].interpolate(self.rest.F, V)

    def untangled(self, s: float, transform, allow: bool):
        """The mesh at strength s (> 0) moved back where it adds crossings the last rest does not
        have: on the parameterisation's path, or, on a final remesh's triangles, per vertex on the
        straight line from the rest. Returns (V (n',3), the search's summary)."""
        from ..geometry.strength_domain import PER_VERTEX

        if self.final is None:
            path, domain, rest = self.vertices_at, self.parameterization.strength_domain, self.rest
        else:
            V0, V1 = self.vertices_at(0.0), self.vertices_at(s)
            rest, domain = _with_V(self.out_rest, V0), PER_VERTEX

            def path(u):
                u = np.asarray(u, np.float64) / s
                return V0 + (u[:, None] if u.ndim else u) * (V1 - V0)
        pairs = rest_crossings(rest.V, rest.F, transform)
        return untangle_on(rest, pairs, transform, path, domain, allow, s_max=s)


def _with_V(rest: Rest, V) -> Rest:
    from dataclasses import replace

    return replace(rest, V=np.asarray(V, np.float64))
