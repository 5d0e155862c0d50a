"""Self-intersections of a triangle mesh: the crossing face pairs, grouped into intersections.

``intersecting_pairs`` lists the face pairs that cross (libigl's exact predicates). Pairs are
grouped into *intersections*: connected sets of pairs, linked where their faces share a vertex or
lie within one ring of each other (``group_pairs``), so that the curve along which one part
crosses another is one intersection however many faces it runs through. Which crossings of a
deformed mesh are new and which are its source's own is ``geometry.source_crossings``.
``new_pairs`` is the plain set difference of face pairs (what ``mideform metrics`` also reports).
``obj_written`` rounds positions as an OBJ written by ``mideform.io`` holds them, so a check can
run on the coordinates of the file. The search back towards the source is ``geometry.backoff``.

``V`` is an (n,3) float array of positions, ``F`` an (m,3) int array of vertex indices.
"""
from __future__ import annotations

import igl.predicates
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

__all__ = ["intersecting_pairs", "new_pairs", "pairs_not_in", "rows_not_in", "group_pairs", "linked_faces", "welded_faces",
           "obj_written", "OBJ_DIGITS"]

OBJ_DIGITS = 17  # significant digits of an OBJ position as mideform.io writes it (write_obj, write_obj_like)


def intersecting_pairs(V, F) -> np.ndarray:
    """The pairs of faces that intersect, each row sorted (i < j), rows in lexicographic order.

    Pairs as ``igl.predicates.find_self_intersections`` reports them: exact predicates, and faces
    that share a vertex or an edge only count where they meet beyond what they share. Vertices at
    the same position count as one (``welded_faces``): faces that meet along a seam of an unwelded
    file (a UV seam, a hard edge) share that edge and do not cross there.

    Parameters
    ----------
    V : (n,3) float array
    F : (m,3) int array

    Returns
    -------
    (k,2) int64 numpy array
        Face indices into F; (0,2) for a mesh without self-intersections.

    Examples
    --------
    >>> V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [.5, .5, -1], [.5, .5, 1], [1.5, 1.5, 0]])
    >>> intersecting_pairs(V, np.array([[3, 4, 5], [0, 1, 2]])).tolist()
    [[0, 1]]
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if len(F) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    _, IF, _ = igl.predicates.find_self_intersections(V, welded_faces(V, F))
    pairs = np.sort(np.asarray(IF, dtype=np.int64).reshape(-1, 2), axis=1)
    return np.unique(pairs, axis=0) if len(pairs) else np.zeros((0, 2), dtype=np.int64)


def welded_faces(V, F) -> np.ndarray:
    """F (m,3) with every vertex replaced by the first vertex at its exact position: (m,3) int64.

    The same faces in the same order; vertices that an unwelded file splits at a seam become one,
    so that faces along the seam share their edge. V : (n,3) float array.
    """
    V = np.asarray(V)
    F = np.asarray(F, dtype=np.int64)
    if len(V) == 0:
        return F
    key = np.asarray(V, dtype=np.float64) + 0.0  # -0.0 and 0.0 are one position (unique compares bytes)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return np.ascontiguousarray(first[inverse.reshape(-1)][F], dtype=np.int64)


def pairs_not_in(pairs, known) -> np.ndarray:
    """The rows of ``pairs`` that are not rows of ``known``: a set difference of face pairs.

    pairs : (k,2) int array; known : (j,2) int array; both sorted per row (i < j), as
    ``intersecting_pairs`` returns them. Returns the (k',2) int64 rows of ``pairs`` kept, in order.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return pairs[rows_not_in(pairs, known)]


def rows_not_in(pairs, known) -> np.ndarray:
    """(k,) bool: which rows of ``pairs`` (k,2) are not rows of ``known`` (j,2) (``pairs_not_in``'s test)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    known = np.asarray(known, dtype=np.int64).reshape(-1, 2)
    if len(pairs) == 0 or len(known) == 0:
        return np.ones(len(pairs), bool)
    known_set = {tuple(p) for p in known.tolist()}
    return np.array([tuple(p) not in known_set for p in pairs.tolist()], dtype=bool)


def new_pairs(V_source, V, F) -> np.ndarray:
    """The intersecting face pairs of the result (V, F) that the source (V_source, F) does not have.

    Parameters
    ----------
    V_source : (n,3) float array
        The mesh before deformation, same connectivity F.
    V : (n,3) float array
        The mesh after.
    F : (m,3) int array

    Returns
    -------
    (k,2) int64 numpy array
        Sorted pairs (i < j), as ``intersecting_pairs``. A pair the source had is never new, even
        if the result has it too; a source pair the result no longer has does not offset a new one.
    """
    return pairs_not_in(intersecting_pairs(V, F), intersecting_pairs(V_source, F))


def obj_written(V, digits: int = OBJ_DIGITS) -> np.ndarray:
    """Positions as an OBJ file holds them: each coordinate printed with ``digits`` significant
    digits (``%.{digits}g``) and read back.

    mideform writes OBJ positions with 17 significant digits (libigl's ``writeOBJ`` for
    ``write_obj``, ``%.17g`` in ``write_obj_like``), which reads every float64 back exactly (IEEE 754
    guarantees 17 are enough), so with the default this returns a float64 copy of V. PLY results are
    doubles, also exact. What changes the coordinates between the optimiser and the file is the map
    from the unit frame to the input's frame, which the caller applies before this.

    Parameters
    ----------
    V : (n,3) float array
    digits : int, 1..17

    Returns
    -------
    (n,3) float64 numpy array
    """
    if not 1 <= int(digits) <= 17:
        raise ValueError(f"digits={digits}: give 1..17 significant digits")
    V = np.array(V, dtype=np.float64)
    if digits == 17:  # the text round trip is the identity on float64: skip the formatting
        return V
    return np.array([float(f"{x:.{int(digits)}g}") for x in V.ravel()], dtype=np.float64).reshape(V.shape)


def _near(F, n_verts: int | None = None) -> sp.csr_matrix:
    """(n,n) bool: vertices within one ring of each other, the diagonal included."""
    F = np.asarray(F, dtype=np.int64)
    n = int(F.max()) + 1 if n_verts is None else int(n_verts)
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2], np.arange(n)])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0], np.arange(n)])
    A = sp.csr_matrix((np.ones(len(i), bool), (i, j)), shape=(n, n))
    return (A + A.T).tocsr()


def _incidence(faces, F, n: int) -> sp.csr_matrix:
    """(len(faces), n) bool: each listed face's three vertices."""
    faces = np.asarray(faces, dtype=np.int64)
    rows = np.repeat(np.arange(len(faces)), 3)
    return sp.csr_matrix((np.ones(3 * len(faces), bool), (rows, F[faces].ravel())), shape=(len(faces), n))


def linked_faces(faces_a, faces_b, F, near: sp.csr_matrix | None = None) -> sp.csr_matrix:
    """(len(faces_a), len(faces_b)) bool: the faces that share a vertex or lie within one ring.

    faces_a, faces_b : (ka,), (kb,) int face indices into F (m,3); near : ``_near(F)``, if made.
    """
    F = np.asarray(F, dtype=np.int64)
    near = _near(F) if near is None else near
    n = near.shape[0]
    return ((_incidence(faces_a, F, n) @ near) @ _incidence(faces_b, F, n).T).tocsr()


def group_pairs(pairs, F, near: sp.csr_matrix | None = None) -> tuple[np.ndarray, int]:
    """The intersections of a mesh: its crossing pairs grouped into connected sets.

    Two pairs are in one intersection when a face of one and a face of the other are the same,
    share a vertex or lie within one ring (a vertex of one is an edge away from a vertex of the
    other), or through a chain of such pairs: the pairs along one crossing curve, or a part pushed
    through a patch of faces, make one intersection.

    Parameters
    ----------
    pairs : (k,2) int array, face pairs as ``intersecting_pairs`` returns them
    F : (m,3) int array
    near : optional ``_near(F)``, when the caller has it

    Returns
    -------
    labels : (k,) int64 array, the intersection of each pair, numbered 0.. in order of first pair
    count : int, the number of intersections
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if len(pairs) == 0:
        return np.zeros(0, dtype=np.int64), 0
    faces, inverse = np.unique(pairs, return_inverse=True)
    inverse = inverse.reshape(-1, 2)
    k = len(faces)
    crossing = sp.csr_matrix((np.ones(len(pairs), bool), (inverse[:, 0], inverse[:, 1])), shape=(k, k))
    graph = linked_faces(faces, faces, F, near) + crossing
    _, face_label = connected_components(graph, directed=False)
    first = face_label[inverse[:, 0]]
    _, order = np.unique(first, return_index=True)  # number the intersections in order of first pair
    renumber = np.empty(face_label.max() + 1, dtype=np.int64)
    renumber[first[np.sort(order)]] = np.arange(len(order))
    return renumber[first], int(len(order))
