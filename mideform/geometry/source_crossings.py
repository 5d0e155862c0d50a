"""Which crossings of a deformed mesh are its source's own, and which are new.

A source that already crosses itself (horns through a head, a pin through a ball) keeps crossing
when it is edited: the curve along which one part meets another slides onto neighbouring faces, so
as a set of face pairs it looks new at the first step of any edit. Such a slide is the source's
own. A crossing that *grows* along the surface, or a new one, is not.

The rule is decided per crossing pair (f, g) of the deformed mesh: it is the source's own when the
source has a crossing pair (a, b) with f near a and g near b (or the other way round). "Near" is
measured on the source's surface: a corner of f lies within ``radius`` of a corner of a along the
source's edges (Dijkstra, vertices at one position welded), or within one ring of it. ``radius``
is ``NEAR_RADIUS`` of the source's box diagonal, so it does not shrink as the mesh gets finer; the
ring keeps it at least one face wide on a coarse mesh. A crossing that grows beyond that distance
from every crossing of the source is new where it grows. Every other pair is new, and the new
pairs are grouped into intersections (``intersections.group_pairs``), which is what
``geometry.backoff`` moves back. For a source without self-intersections every pair is new: the
strict rule, exactly ``intersecting_pairs(V, F)``.

``V`` is an (n,3) float array of positions, ``F`` an (m,3) int array of vertex indices.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from .intersections import _incidence, _near, group_pairs, intersecting_pairs, welded_faces

__all__ = ["NEAR_RADIUS", "SourceCrossings", "source_crossings", "Intersections", "find_intersections", "edge_graph"]

NEAR_RADIUS = 0.2  # how far a source crossing may slide, as a fraction of the source's box diagonal


@dataclass(frozen=True)
class SourceCrossings:
    """The source's own crossing pairs and, for each face of the mesh, which of them it is near.

    The source's crossing faces are grouped into clusters whose faces lie within a quarter of the
    radius of the cluster's first face along the surface (``_clusters``). A face is near a cluster
    when it is near one of its faces, and two clusters are partners when faces of theirs cross in
    the source. So "near a source pair (a, b)" is decided to within that quarter radius, and the
    cost grows with the clusters, not with every crossing face.

    Attributes
    ----------
    pairs : (j,2) int64 array, the source's crossing face pairs (i < j), as ``intersecting_pairs``
    faces : (s,) int64 array, the faces of those pairs, sorted
    cluster : (s,) int64 array, the cluster of each of those faces
    zone : (m,c) bool csr matrix, face f near cluster k
    partner : (c,c) bool csr matrix, symmetric: clusters whose faces cross each other in the source
    radius : float, the distance "near" stands for (the source's units)
    """

    pairs: np.ndarray
    faces: np.ndarray
    cluster: np.ndarray
    zone: sp.csr_matrix
    partner: sp.csr_matrix
    radius: float

    def owns(self, pairs) -> np.ndarray:
        """(k,) bool: per crossing pair (k,2) of a deformed mesh, whether it is the source's own
        (f near a and g near b for a source pair (a, b)). All False for a source without any."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if len(pairs) == 0 or len(self.pairs) == 0:
            return np.zeros(len(pairs), dtype=bool)
        zone = self.zone.astype(np.int32)
        reach = (zone[pairs[:, 0]] @ self.partner.astype(np.int32)).multiply(zone[pairs[:, 1]])
        return np.asarray(reach.sum(axis=1)).ravel() > 0


def source_crossings(V_source, F, pairs=None, radius: float = NEAR_RADIUS, F_link=None) -> SourceCrossings:
    """The source's crossings and their zones, for ``find_intersections`` on meshes of this source.

    Parameters
    ----------
    V_source : (n,3) float array, the source as the file holds it (the frame the check runs in)
    F : (m,3) int array, the faces (indexing V_source)
    pairs : (j,2) int array, the source's crossing pairs, if the caller has them
    radius : how far from a crossing face "near" reaches, as a fraction of the box diagonal (> 0)
    F_link : (m,3) int array, the connectivity the distances run on (default ``welded_faces``:
        an unwelded file's seams are crossed)

    Returns
    -------
    SourceCrossings
    """
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius={radius}: give a fraction of the box diagonal > 0, e.g. {NEAR_RADIUS}")
    V = np.asarray(V_source, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    pairs = intersecting_pairs(V, F) if pairs is None else np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    F_link = welded_faces(V, F) if F_link is None else np.asarray(F_link, dtype=np.int64)
    distance = float(radius) * (float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if len(V) else 0.0)
    faces = np.unique(pairs)
    if len(faces) == 0:
        return SourceCrossings(pairs, faces, np.zeros(0, np.int64), sp.csr_matrix((len(F), 0), dtype=bool),
                               sp.csr_matrix((0, 0), dtype=bool), distance)
    n = len(V)
    graph = edge_graph(V, F_link)
    cluster = _clusters(graph, F_link[faces], 0.25 * distance)
    c = int(cluster.max()) + 1
    of = np.searchsorted(faces, pairs)  # the pairs' faces as rows of ``faces``
    a, b = cluster[of[:, 0]], cluster[of[:, 1]]
    partner = sp.csr_matrix((np.ones(2 * len(pairs), bool), (np.r_[a, b], np.r_[b, a])), shape=(c, c))
    ring = _near(F_link, n)
    rows, cols = [], []
    for k in range(c):
        seeds = np.unique(F_link[faces[cluster == k]])
        d = dijkstra(graph, directed=False, indices=seeds, limit=distance, min_only=True)
        reached = np.union1d(np.flatnonzero(d <= distance), ring[seeds].indices)  # the ring: at least one face wide
        rows.append(np.full(len(reached), k))
        cols.append(reached)
    reach = sp.csr_matrix((np.ones(sum(map(len, rows)), np.int32), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(c, n))
    everyone = _incidence(np.arange(len(F)), F_link, n).astype(np.int32)  # (m,n)
    zone = (everyone @ reach.T) > 0  # (m,c): a corner of f reached from the cluster
    return SourceCrossings(pairs, faces, cluster, zone.tocsr(), partner, distance)


def edge_graph(V, F) -> sp.csr_matrix:
    """(n,n) the edges of (V, F) (n,3 float; m,3 int), each once, weighted by length: Dijkstra's graph."""
    n = len(V)
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    length = np.maximum(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1), 1e-300)
    return sp.csr_matrix((length, (E[:, 0], E[:, 1])), shape=(n, n))


def _clusters(graph, corners, spread: float) -> np.ndarray:
    """(s,) cluster labels for faces with corners (s,3): greedily, the first face left and every
    face left whose first corner lies within ``spread`` of its first corner along the edges."""
    first = corners[:, 0]
    labels = np.full(len(corners), -1, dtype=np.int64)
    k = 0
    for i in range(len(corners)):
        if labels[i] >= 0:
            continue
        d = dijkstra(graph, directed=False, indices=first[i], limit=spread)
        labels[(labels < 0) & (d[first] <= spread)] = k
        labels[i] = k
        k += 1
    return labels


@dataclass(frozen=True)
class Intersections:
    """The intersections of a deformed mesh, each new or the source's own.

    Attributes
    ----------
    pairs : (k,2) int64 array, every crossing face pair (i < j), as ``intersecting_pairs``
    labels : (k,) int64 array, the intersection of each pair: the new pairs grouped among
        themselves and the source's own among themselves (``group_pairs``), numbered in order of
        first pair
    new : (g,) bool array, per intersection: True for a new one, False for the source's own
    source_pairs : (j,2) int64 array, the source's own crossing pairs
    """

    pairs: np.ndarray
    labels: np.ndarray
    new: np.ndarray
    source_pairs: np.ndarray

    @property
    def count(self) -> int:
        return int(len(self.new))

    @property
    def new_count(self) -> int:
        return int(self.new.sum())

    def new_pairs(self) -> np.ndarray:
        """(k',2) the pairs of the new intersections (all pairs for a source without any)."""
        return self.pairs[self.new[self.labels]] if len(self.pairs) else self.pairs

    def group(self, g: int) -> np.ndarray:
        """(k_g,2) the pairs of intersection g."""
        return self.pairs[self.labels == g]

    def faces(self, g: int) -> np.ndarray:
        """The faces of intersection g, sorted."""
        return np.unique(self.group(g))

    def new_groups(self) -> list[int]:
        return [int(g) for g in np.flatnonzero(self.new)]

    def summary(self, V=None, F=None, listed: int = 10) -> dict:
        """JSON-ready counts: new intersections (count, pairs, faces) and the source's own (moved);
        with the mesh (V (n,3), F (m,3)) also where the first ``listed`` new ones are (the centroid
        of their faces' corners), largest first."""
        new = self.new_pairs()
        moved = self.pairs[~self.new[self.labels]] if len(self.pairs) else self.pairs
        out = {"count": self.new_count, "pairs": int(len(new)),
               "faces": int(len(np.unique(new))) if len(new) else 0,
               "moved_source_intersections": int(self.count - self.new_count), "moved_pairs": int(len(moved))}
        if V is not None:
            groups = sorted(self.new_groups(), key=lambda g: -len(self.group(g)))[:listed]
            out["where"] = [{"pairs": int(len(self.group(g))), "faces": int(len(self.faces(g))),
                             "at": [round(float(x), 6) for x in np.asarray(V)[np.asarray(F)[self.faces(g)]]
                                    .reshape(-1, 3).mean(axis=0)]} for g in groups]
        return out


def find_intersections(V, F, source: SourceCrossings, near: sp.csr_matrix | None = None, F_link=None) -> Intersections:
    """The intersections of (V, F), each new or the source's own (module docstring).

    Parameters
    ----------
    V : (n,3) float array, the deformed mesh
    F : (m,3) int array
    source : ``source_crossings`` of the source (same F)
    near : optional ``intersections._near(F_link)``, when the caller has it
    F_link : (m,3) int array, the connectivity the new pairs are grouped on (default
        ``welded_faces(V, F)``; a caller checking many meshes of one source passes the source's,
        so that a seam stays one)

    Returns
    -------
    Intersections
    """
    F = np.asarray(F, dtype=np.int64)
    pairs = intersecting_pairs(V, F)
    own = source.owns(pairs)
    F_link = welded_faces(V, F) if F_link is None else np.asarray(F_link, dtype=np.int64)
    if len(pairs) and near is None:
        near = _near(F_link, len(V))
    labels = np.zeros(len(pairs), dtype=np.int64)
    kinds = []
    offset = 0
    for mine in (False, True):  # new pairs grouped among themselves, the source's own among theirs
        these = own == mine
        part, count = group_pairs(pairs[these], F_link, near)
        labels[these] = part + offset
        kinds += [not mine] * count
        offset += count
    labels, new = _in_order(labels, np.array(kinds, dtype=bool))
    return Intersections(pairs, labels, new, source.pairs)


def _in_order(labels, new) -> tuple[np.ndarray, np.ndarray]:
    """Labels renumbered 0.. in order of each group's first pair, and ``new`` with them."""
    if len(labels) == 0:
        return labels, new
    _, first = np.unique(labels, return_index=True)
    order = labels[np.sort(first)]
    renumber = np.empty(len(new), dtype=np.int64)
    renumber[order] = np.arange(len(order))
    return renumber[labels], new[order]
