"""Botsch–Kobbelt isotropic remeshing of a mesh or of a region of it, with the map back onto it.

``remesh(V, F, length, selection)`` remeshes with gpytoolbox's ``remesh_botsch`` (MIT; splits,
collapses, flips and tangential smoothing, projected back onto the input). It returns only the
new mesh, so the correspondence RADmesh's own remesher returns is computed here: each new
vertex's face and barycentric coordinates on the input (``igl.point_mesh_squared_distance``),
and each new face's parent, the input face its centroid lies on.

With a selection, only the faces whose three vertices are selected are remeshed: they are cut
out as an open patch, remeshed with the patch's border held (gpytoolbox's feature vertices, which
it returns first and in the order given) and stitched back by the border's indices. Every vertex
not strictly inside the patch keeps its index and its position, every face outside keeps its
index, corners and order; the new vertices and faces come after them.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["RemeshError", "RemeshMap", "remesh", "remeshable", "vertex_points", "surface_points", "values_at"]


class RemeshError(ValueError):
    """A mesh, region or schedule the remesher cannot take: one line saying what to do."""


@dataclass(frozen=True)
class RemeshMap:
    """Where a remeshed mesh lies on the mesh it was made from.

    face : (n',) int64, each new vertex's face of the input; bary : (n',3) float64, its barycentric
    coordinates there (rows sum to 1); parent : (m',) int64, each new face's input face (−1 where its
    centroid lies farther than the target length from the input: no face to inherit from);
    kept : (m',) bool, the new faces that are input faces, unchanged (outside the selection; they
    come first, in the input's order, their parents their own indices); kept_vertices : (k,) int64,
    the input vertices kept (outside or on the border of the selection), in order: the new mesh's
    first k vertices, at the same positions.
    """

    face: np.ndarray
    bary: np.ndarray
    parent: np.ndarray
    kept: np.ndarray
    kept_vertices: np.ndarray

    @property
    def n_kept(self) -> int:
        return len(self.kept_vertices)

    def interpolate(self, F_old: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Per-vertex values (n, …) of the input moved to the new vertices (n', …), barycentrically."""
        return values_at(F_old, self.face, self.bary, values)


def values_at(F, face, bary, values) -> np.ndarray:
    """Per-vertex values (n, …) of the mesh with faces F at points given by face (k,) and barycentric
    coordinates bary (k,3): (k, …)."""
    values = np.asarray(values)
    corners = values[np.asarray(F)[face]]  # (k, 3, …)
    w = np.asarray(bary).reshape(np.shape(bary) + (1,) * (values.ndim - 1)).astype(values.dtype)
    return (w * corners).sum(axis=1)


def remeshable(F: np.ndarray, selection: np.ndarray | None = None, what: str = "mesh") -> None:
    """Raise ``RemeshError`` (one line) if the faces to remesh are not a manifold the remesher can
    take: an edge shared by more than two faces, a vertex where sheets meet, or nothing selected.
    F : (m,3) int; selection : (n,) bool or None (every face); what : what the faces are, for the message."""
    import igl

    F = np.ascontiguousarray(F, dtype=np.int64)
    patch = F if selection is None else F[np.asarray(selection, bool)[F].all(axis=1)]
    if len(patch) == 0:
        raise RemeshError("--remesh: no face has all three vertices in the region; select a larger part of the mesh")
    ok_edges = bool(igl.is_edge_manifold(patch)[0])
    bad_vertices = int((~igl.is_vertex_manifold(patch)[np.unique(patch)]).sum())
    if not ok_edges or bad_vertices:
        part, why = what, ("edges shared by more than two faces" if not ok_edges else
                           f"{bad_vertices} vertices where sheets meet")
        raise RemeshError(f"--remesh: the {part} is not manifold ({why}); "
                          "repair it (e.g. split the non-manifold parts) or run without --remesh")


def remesh(V, F, length: float, selection=None, iterations: int = 5, project: bool = True):
    """Remesh (V, F) towards edges of ``length``, or only its ``selection``.

    V : (n,3) float; F : (m,3) int; length : the target edge length, in V's units; selection : (n,)
    bool, the vertices whose faces (all three corners selected) are remeshed, or None for all;
    iterations : remeshing passes; project : pull the new vertices back onto the input surface.
    Returns (V' (n',3) float64, F' (m',3) int64, ``RemeshMap``). Raises ``RemeshError`` for a
    non-manifold patch (``remeshable``) or a length that is not positive.
    """
    import igl

    with warnings.catch_warnings():  # gpytoolbox's own modules import deprecated numpy and scipy names
        warnings.simplefilter("ignore", DeprecationWarning)
        from gpytoolbox import remesh_botsch

    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if not (np.isfinite(length) and length > 0):
        raise RemeshError(f"--remesh: target edge length {length!r}; give a positive length")
    remeshable(F, selection)
    in_patch = np.ones(len(F), bool) if selection is None else np.asarray(selection, bool)[F].all(axis=1)
    patch_faces = np.flatnonzero(in_patch)
    Vp, Fp, _, to_old = igl.remove_unreferenced(V, F[patch_faces])  # to_old: patch vertex -> input vertex
    border = np.unique(igl.boundary_facets(Fp)[0]) if len(Fp) else np.zeros(0, np.int64)
    # the patch's border is held: features come back first, in the order given
    U, G = remesh_botsch(Vp, Fp.astype(np.int32), int(iterations), float(length), bool(project),
                         feature=border.astype(np.int32))
    U, G = np.asarray(U, np.float64), np.asarray(G, np.int64)
    k = len(border)
    outside_faces = np.flatnonzero(~in_patch)
    inside = np.zeros(len(V), bool)
    inside[to_old] = True
    inside[to_old[border]] = False  # held: on the border
    kept_vertices = np.flatnonzero(~inside)  # in their input order, at the front
    renumber = np.full(len(V), -1, np.int64)
    renumber[kept_vertices] = np.arange(len(kept_vertices))
    # the remeshed patch's vertices: its first k are the border's (input vertices), the rest new
    patch_index = np.concatenate([renumber[to_old[border]], len(kept_vertices) + np.arange(len(U) - k)])
    V_new = np.concatenate([V[kept_vertices], U[k:]])
    F_new = np.concatenate([renumber[F[outside_faces]], patch_index[G]])
    if (F_new < 0).any():  # cannot happen: every outside corner is kept
        raise RemeshError("--remesh: the remeshed region did not stitch back onto the mesh")
    # where each vertex lies on the input: its own corner for the kept ones, a projection for the new
    face = np.empty(len(V_new), np.int64)
    bary = np.zeros((len(V_new), 3))
    own_face, own_bary = vertex_points(F, len(V))
    n_kept = len(kept_vertices)
    face[:n_kept], bary[:n_kept] = own_face[kept_vertices], own_bary[kept_vertices]
    if len(V_new) > n_kept:
        face[n_kept:], bary[n_kept:] = surface_points(V_new[n_kept:], V, F, patch_faces)
    parent = np.concatenate([outside_faces, _parents(V_new, F_new[len(outside_faces):], V, F, patch_faces, length)])
    kept = np.zeros(len(F_new), bool)
    kept[:len(outside_faces)] = True
    return V_new, F_new, RemeshMap(face, bary, parent, kept, kept_vertices)


def vertex_points(F: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each of the n vertices as a point of the mesh: (n,) the first face it is a corner of (−1 for an
    unused vertex) and (n,3) barycentric coordinates there, 1 at its own corner."""
    F = np.asarray(F, np.int64)
    face, corner = np.full(n, -1, np.int64), np.zeros(n, np.int64)
    flat = F.ravel()
    order = np.arange(flat.size)[::-1]  # the first face wins: written last
    face[flat[order]], corner[flat[order]] = order // 3, order % 3
    bary = np.zeros((n, 3))
    bary[np.arange(n), corner] = 1.0
    return face, bary


def surface_points(P: np.ndarray, V: np.ndarray, F: np.ndarray, faces: np.ndarray | None = None):
    """Each point of P (k,3) on its closest face of (V, F), among ``faces`` (indices, default all):
    (k,) face and (k,3) barycentric coordinates (clipped to the triangle, summing to 1)."""
    import igl

    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    faces = np.arange(len(F)) if faces is None else np.asarray(faces)
    _, i, C = igl.point_mesh_squared_distance(np.asarray(P, np.float64), V, F[faces])
    T = F[faces[i]]
    b = igl.barycentric_coordinates(np.ascontiguousarray(C), V[T[:, 0]], V[T[:, 1]], V[T[:, 2]])
    b = np.clip(np.nan_to_num(b, nan=1.0 / 3.0), 0.0, None)
    return faces[i], b / b.sum(axis=1, keepdims=True)


def _parents(V_new, F_patch, V, F, faces, length) -> np.ndarray:
    """Each new face's input face: the one its centroid is closest to (−1 when farther than ``length``)."""
    import igl

    if len(F_patch) == 0:
        return np.zeros(0, np.int64)
    d2, i, _ = igl.point_mesh_squared_distance(V_new[F_patch].mean(axis=1), V, F[faces])
    return np.where(d2 <= length**2, faces[i], -1).astype(np.int64)
