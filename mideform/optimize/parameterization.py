"""What the optimiser moves: per-face Jacobians (TextDeformer) or per-vertex offsets (the ablation).

Both have the same interface: ``parameter`` (the leaf tensor Adam updates), ``vertices()``
(n,3), differentiable in it, ``jacobians(V)`` (m,3,3) for the identity regulariser, and
``source_jacobians`` J₀ = G V₀ (m,3,3).
"""
from __future__ import annotations

import numpy as np
import torch

from ..geometry.jacobians import unstack
from ..geometry.poisson import PoissonSolver

__all__ = ["JacobianField", "VertexOffsets", "PARAMETERIZATIONS", "make_parameterization"]


class JacobianField:
    """One 3×3 Jacobian per face; vertices from the prefactored Poisson solve.

    solver : the ``PoissonSolver`` of the source mesh. The parameter starts at J₀, so the first
    solve returns the source vertices.
    """

    def __init__(self, solver: PoissonSolver, V0: torch.Tensor):
        self.solver = solver
        self.source_jacobians = solver.source_jacobians(torch.float32)
        self.parameter = self.source_jacobians.clone().requires_grad_(True)

    def vertices(self) -> torch.Tensor:
        """V = argmin Σ|f|·‖∇_f V − J_f‖², (n,3)."""
        return self.solver.solve(self.parameter)

    def jacobians(self, V: torch.Tensor) -> torch.Tensor:
        """The Jacobians themselves, (m,3,3) (V is not needed)."""
        return self.parameter


class VertexOffsets:
    """The paper's ablation: an offset per vertex, V = V₀ + D; J = G V for the regulariser."""

    def __init__(self, solver: PoissonSolver, V0: torch.Tensor):
        self.V0 = V0
        self.n_faces = solver.n_faces
        self.source_jacobians = solver.source_jacobians(torch.float32)
        self.parameter = torch.zeros_like(V0).requires_grad_(True)
        self._G = _sparse_torch(solver.G)

    def vertices(self) -> torch.Tensor:
        return self.V0 + self.parameter

    def jacobians(self, V: torch.Tensor) -> torch.Tensor:
        """Per-face gradients of V, (m,3,3)."""
        return unstack(torch.sparse.mm(self._G, V), self.n_faces)


PARAMETERIZATIONS = {"jacobians": JacobianField, "vertices": VertexOffsets}


def make_parameterization(kind: str, solver: PoissonSolver, V0: torch.Tensor):
    """The parameterisation named ``kind`` ("jacobians" or "vertices") of the source mesh V0 (n,3)."""
    if kind not in PARAMETERIZATIONS:
        raise ValueError(f"param={kind!r}: choose one of {', '.join(PARAMETERIZATIONS)}")
    return PARAMETERIZATIONS[kind](solver, V0)


def _sparse_torch(G) -> torch.Tensor:
    """A scipy sparse matrix as a float32 torch sparse COO tensor."""
    G = G.tocoo()
    idx = torch.from_numpy(np.vstack([G.row, G.col]).astype(np.int64))
    return torch.sparse_coo_tensor(idx, torch.from_numpy(G.data).float(), G.shape, check_invariants=False).coalesce()
