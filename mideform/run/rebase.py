"""Remeshing during a run (``--remesh N``), as RADmesh does it: the deformed mesh, remeshed, becomes
the rest shape of the next segment.

A ``Rest`` is the mesh a segment deforms from, with what follows it through each remesh: the
constraints (held vertices, free faces, which vertices may be remeshed: the region less the
anchors), each vertex's point on the source (a face of the input and barycentric coordinates,
composed across remeshes by interpolating the source positions and projecting them back onto the
source, as RADmesh carries its original-surface xyz) and each face's source face. The first rest
is the source itself.

``remeshed_rest`` makes the next rest from the current deformed mesh; ``moved_state`` moves Adam's
moments onto it (per vertex barycentrically, per face through each new face's parent; the step
count kept) while the parameter restarts at its kind's identity on the new rest; ``rest_crossings``
and ``new_crossings`` are the checks that keep every rest free of crossings the source does not have.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..geometry.intersections import intersecting_pairs, rows_not_in
from ..geometry.isotropic_remeshing import RemeshMap, remesh, surface_points, values_at, vertex_points
from ..geometry.selection import select_vertices
from ..parameterization.constraints import Constraints

__all__ = ["Rest", "remesh_selection", "remeshed_rest", "moved_state", "rest_crossings", "new_crossings",
           "mean_edge_length"]


@dataclass
class Rest:
    """The rest shape of a segment, in the unit frame.

    V : (n,3) float64; F : (m,3) int64; fixed : (n,) bool, held in the solve; free : (m,) bool, faces
    whose Jacobian reaches the geometry; selected : (n,) bool, the vertices whose faces may be
    remeshed; face : (n,) int64 and bary : (n,3) float64, each vertex's point on the source (faces of
    ``LoadedMesh.F``); parent : (m,) int64, each face's source face (−1: none); kept : (m,) int64,
    the source face a face is, unchanged (−1: a new face); remeshes : how many remeshes made it;
    iteration : the iterations done when it became the rest.
    """

    V: np.ndarray
    F: np.ndarray
    fixed: np.ndarray
    free: np.ndarray
    selected: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    parent: np.ndarray
    kept: np.ndarray
    remeshes: int = 0
    iteration: int = 0

    @classmethod
    def of_source(cls, V, F, constraints: Constraints, selected: np.ndarray) -> "Rest":
        """The source (V (n,3) unit frame, F (m,3)) as the first rest: each vertex its own corner."""
        F = np.asarray(F, np.int64)
        m = len(F)
        face, bary = vertex_points(F, len(V))
        return cls(np.asarray(V, np.float64), F, constraints.fixed.copy(), constraints.free_faces.copy(),
                   np.asarray(selected, bool).copy(), face, bary, np.arange(m), np.arange(m))

    @property
    def constraints(self) -> Constraints:
        return Constraints(self.fixed, self.free)

    def source_points(self, V_source, F_source) -> np.ndarray:
        """(n,3) each vertex's point on the source mesh (V_source (k,3), F_source: the source's faces)."""
        return values_at(F_source, self.face, self.bary, V_source)

    def state(self) -> dict:
        """The rest as a checkpoint holds it (arrays and numbers)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_state(cls, state: dict) -> "Rest":
        return cls(**{f.name: (np.asarray(state[f.name]) if isinstance(state[f.name], np.ndarray) else state[f.name])
                      for f in fields(cls)})


def remesh_selection(cfg, loaded) -> np.ndarray:
    """(n,) bool: the vertices whose faces a remesh may change: the region's (all without one), less
    the anchors, which are never remeshed."""
    selected = select_vertices(cfg.region, loaded, "--region") if cfg.region else np.ones(len(loaded.V), bool)
    if cfg.anchors:
        selected = selected & ~select_vertices(cfg.anchors, loaded, "--anchors")
    return selected


def mean_edge_length(V, F) -> float:
    """The mean edge length of (V, F), each edge once (``igl.avg_edge_length``, RADmesh's measure)."""
    import igl

    return float(igl.avg_edge_length(np.asarray(V, np.float64), np.asarray(F, np.int64)))


def remeshed_rest(rest: Rest, V, length: float, iterations: int, V_source, F_source,
                  iteration: int) -> tuple[Rest, RemeshMap]:
    """The next rest: (V (n,3), rest.F), the deformed mesh of ``rest``'s segment, remeshed towards
    edges of ``length`` where ``rest.selected`` allows. V_source (k,3), F_source: the source, onto
    which the new vertices' source points are projected. Returns (new Rest, the map onto (V, rest.F))."""
    V_new, F_new, found = remesh(V, rest.F, length, rest.selected, iterations)
    k, n_new, keep_v = found.n_kept, len(V_new), found.kept_vertices
    # the kept vertices keep their source points exactly; the new ones: interpolated, projected back
    points = found.interpolate(rest.F, rest.source_points(V_source, F_source))
    face, bary = np.empty(n_new, np.int64), np.empty((n_new, 3))
    face[:k], bary[:k] = rest.face[keep_v], rest.bary[keep_v]
    if n_new > k:
        face[k:], bary[k:] = surface_points(points[k:], V_source, F_source)
    n_out = int(found.kept.sum())
    fixed = np.concatenate([rest.fixed[keep_v], np.zeros(n_new - k, bool)])
    selected = np.concatenate([rest.selected[keep_v], np.ones(n_new - k, bool)])
    outside = found.parent[found.kept]  # the faces kept, in order
    free = np.concatenate([rest.free[outside], np.ones(len(F_new) - n_out, bool)]) & ~fixed[F_new].all(axis=1)
    parent = np.where(found.parent >= 0, rest.parent[np.maximum(found.parent, 0)], -1)
    kept = np.concatenate([rest.kept[outside], np.full(len(F_new) - n_out, -1, np.int64)])
    new = Rest(V_new, F_new, fixed, free, selected, face, bary, parent, kept, rest.remeshes + 1, iteration)
    return new, found


def moved_state(state: dict, found: RemeshMap, F_old: np.ndarray, domain, parameter) -> dict:
    """Adam's ``state_dict`` moved onto the remeshed mesh for ``parameter``, the new leaf tensor:
    ``exp_avg`` and ``exp_avg_sq`` per vertex (``domain.name == "vertices"``) interpolated at each new
    vertex's point on the old mesh, per face taken from each new face's parent (0 without one), as
    RADmesh moves them; the step count kept."""
    import torch

    old = state["state"].get(0)
    moved = {"state": {}, "param_groups": state["param_groups"]}
    if old is None:
        return moved
    entry = {"step": old["step"].clone() if torch.is_tensor(old["step"]) else old["step"]}
    for key in ("exp_avg", "exp_avg_sq"):
        m = old[key].detach().double().cpu().numpy()
        if domain.name == "vertices":
            values = found.interpolate(F_old, m)
        else:
            values = np.where((found.parent >= 0).reshape((-1,) + (1,) * (m.ndim - 1)), m[np.maximum(found.parent, 0)], 0.0)
        entry[key] = torch.as_tensor(values, dtype=parameter.dtype, device=parameter.device).reshape(parameter.shape)
    moved["state"][0] = entry
    return moved


def rest_crossings(V, F, transform) -> np.ndarray:
    """(j,2) the crossing face pairs of a remeshed mesh (V (n,3) unit frame, F) as it is written: in the
    input's frame, positions exact (a remeshed mesh is written as OBJ with 17 digits)."""
    return intersecting_pairs(transform.invert(np.asarray(V, np.float64)), F)


def new_crossings(rest: Rest, found: RemeshMap, V_before, F_before, before_pairs, transform) -> np.ndarray:
    """(k,2) the crossing pairs of the remeshed ``rest`` whose parents on the mesh it was made from
    (V_before, F_before, with its own crossings ``before_pairs``) did not cross: crossings the remesh
    made, which would be new to the source."""
    pairs = rest_crossings(rest.V, rest.F, transform)
    if not len(pairs):
        return pairs
    parents = np.sort(found.parent[pairs], axis=1)
    # a pair with no parent, or one parent (a fold), or parents that did not cross before: made here
    made = (parents < 0).any(axis=1) | (parents[:, 0] == parents[:, 1])
    made[~made] = rows_not_in(parents[~made], before_pairs)
    return pairs[made]
