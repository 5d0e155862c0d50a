"""Per-face Jacobians of a map from a triangle mesh: J = G Φ.

Convention: ``J[f, c, k] = ∂Φ_c / ∂x_k`` on face f (row c is the gradient of output
coordinate c), so the source's own Jacobians are the tangent-plane projector (the identity
restricted to each face's plane).
"""
from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp
import torch


def gradient_operator(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Per-face gradient operator of piecewise-linear functions, from ``igl.grad``.

    V : (n,3) float array, F : (m,3) int array.
    Returns G : (3m, n) scipy csr_matrix; row ``k*m + f`` is ∂/∂x_k on face f.
    Rows of degenerate (zero-area) faces are zero instead of NaN/Inf.
    """
    G = igl.grad(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64))
    G = sp.csr_matrix(G)
    bad = ~np.isfinite(G.data)
    if bad.any():
        G.data[bad] = 0.0
        G.eliminate_zeros()
    return G


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Face areas. V : (n,3), F : (m,3) -> (m,) float64."""
    return 0.5 * igl.doublearea(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64))


def unstack(GV: torch.Tensor | np.ndarray, n_faces: int):
    """(3m, 3) stacked gradients (igl row order) -> (m, 3, 3) Jacobians ``J[f, c, k]``."""
    return GV.reshape(3, n_faces, 3).permute(1, 2, 0) if torch.is_tensor(GV) else GV.reshape(3, n_faces, 3).transpose(1, 2, 0)


def stack(J: torch.Tensor | np.ndarray):
    """(m, 3, 3) Jacobians -> (3m, 3) stacked in igl's row order (inverse of ``unstack``)."""
    if torch.is_tensor(J):
        return J.permute(2, 0, 1).reshape(-1, 3)
    return J.transpose(2, 0, 1).reshape(-1, 3)


def jacobians(G: sp.spmatrix, V: np.ndarray) -> np.ndarray:
    """Jacobians of the map x -> V(x) on the mesh G was built on.

    G : (3m, n) gradient operator, V : (n,3) float array -> J : (m,3,3) float64.
    """
    return unstack(np.asarray(G @ np.asarray(V, dtype=np.float64)), G.shape[0] // 3)
