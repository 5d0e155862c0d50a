"""Face orientation: ``outward_faces`` turns every face of a closed part outwards for rendering;
``flipped_faces`` counts the faces a deformation turned over.

Mitsuba's projective integrator takes a face's orientation into its silhouette gradients. With a
part's faces turned inwards (a negative signed volume, as many exported meshes have), the image is
the same under two-sided shading but the silhouette gradient is not: measured on a sphere, the
vertex gradient's norm doubles and its cosine to the outward one is 0.73. A demo run on a
lat-long sphere collapsed after 60 iterations that way, while the same sphere turned outwards did
not. So renders use faces made consistent per part (libigl's ``bfs_orient``) and turned outwards
where the part encloses a volume; the output files keep the input's own faces.
"""
from __future__ import annotations

import igl
import numpy as np

__all__ = ["outward_faces", "signed_volumes", "flipped_faces"]


def signed_volumes(V: np.ndarray, F: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Signed volume of each part of the mesh, (k,): Σ over its faces of det(a−c, b−c, d−c)/6, c the
    part's vertex centroid (so an open part gets a value too). labels : (m,) part of each face."""
    V = np.asarray(V, dtype=np.float64)
    k = int(labels.max()) + 1 if len(labels) else 0
    corners = V[F]  # (m,3,3)
    count = np.bincount(labels, minlength=k)[:, None] * 3
    centres = np.zeros((k, 3))
    np.add.at(centres, labels, corners.sum(axis=1))
    centres /= np.maximum(count, 1)
    a, b, d = (corners - centres[labels][:, None, :]).transpose(1, 0, 2)
    return np.bincount(labels, weights=np.einsum("ij,ij->i", a, np.cross(b, d)) / 6.0, minlength=k)


def outward_faces(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """F (m,3) with each part's faces oriented consistently, and outwards where its signed volume
    is negative. V : (n,3). The same triangles, some with two corners swapped."""
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return F
    FF, parts = igl.bfs_orient(F)
    FF, parts = np.asarray(FF, dtype=np.int64), np.asarray(parts, dtype=np.int64).ravel()
    inward = signed_volumes(V, FF, parts) < 0
    flip = inward[parts]
    FF[flip] = FF[flip][:, ::-1]
    return FF


def flipped_faces(V_source, V, F) -> int:
    """How many faces of (V, F) have a normal that points against the same face's in (V_source, F).

    V_source, V : (n,3) float arrays; F : (m,3) int array. A face that degenerates to a line or a
    point (a zero normal) is not counted.
    """
    V_source, V, F = np.asarray(V_source, dtype=np.float64), np.asarray(V, dtype=np.float64), np.asarray(F)
    N0 = np.cross(V_source[F[:, 1]] - V_source[F[:, 0]], V_source[F[:, 2]] - V_source[F[:, 0]])
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return int(((N * N0).sum(axis=1) < 0).sum())
