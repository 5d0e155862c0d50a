"""Mirror symmetry of a mesh: vertex pairs across a plane, and symmetric displacements.

``mirror_pairs`` pairs each vertex with the vertex at its mirror image across the plane through
the bounding-box centre normal to an axis; ``symmetrize`` makes displacements u (n,3) symmetric
under that pairing, u ← ½(u + R u[pair]), R the reflection. Applied to displacements (not
positions), so a zero displacement stays exactly zero.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

__all__ = ["AXES", "SymmetryError", "mirror_pairs", "reflection", "symmetrize", "MAX_ASYMMETRY"]

AXES = {"x": 0, "y": 1, "z": 2}
MAX_ASYMMETRY = 1e-6  # of the bounding-box diagonal: the largest mismatch a mirror pair may have


class SymmetryError(ValueError):
    """The mesh is not symmetric enough for ``--symmetry``: one line with how far off it is."""


def reflection(axis: str) -> np.ndarray:
    """The 3×3 reflection that flips ``axis`` ("x", "y" or "z")."""
    R = np.eye(3)
    R[AXES[axis], AXES[axis]] = -1.0
    return R


def mirror_pairs(V: np.ndarray, axis: str) -> np.ndarray:
    """For each vertex, the index of its mirror image. V : (n,3) in the frame whose ``axis`` is
    meant; the plane passes through the bounding-box centre. Returns pair (n,) int64, an
    involution (pair[pair] = identity); raises ``SymmetryError`` if a vertex's mirror image is
    further than ``MAX_ASYMMETRY`` of the diagonal from every vertex, or the matches are not mutual.
    """
    V = np.asarray(V, dtype=np.float64)
    a = AXES[axis]
    lo, hi = V.min(0), V.max(0)
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    M = V.copy()
    M[:, a] = (lo[a] + hi[a]) - V[:, a]
    dist, pair = cKDTree(V).query(M)
    worst = int(np.argmax(dist))
    if dist[worst] > MAX_ASYMMETRY * diag:
        raise SymmetryError(f"--symmetry {axis}: the mesh is not mirror-symmetric about {axis}: vertex {worst}'s "
                            f"mirror image is {dist[worst]:.3g} from the nearest vertex ({dist[worst] / diag:.2e} of "
                            f"the bounding-box diagonal, limit {MAX_ASYMMETRY:g})")
    pair = pair.astype(np.int64)
    unmatched = np.flatnonzero(pair[pair] != np.arange(len(V)))
    if unmatched.size:
        raise SymmetryError(f"--symmetry {axis}: vertices do not pair up one to one across the {axis} plane "
                            f"(vertex {int(unmatched[0])}; duplicate vertices?)")
    return pair


def symmetrize(u: torch.Tensor, pair: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """½(u + R u[pair]): u (n,3) displacements, pair (n,) int64, R (3,3) the reflection in u's frame."""
    return 0.5 * (u + u[pair] @ R.T)
