"""What the optimiser moves: per-face Jacobians (TextDeformer) or per-vertex offsets (the ablation).

Both have the same interface: ``parameter`` (the leaf tensor Adam updates), ``vertices()``
(n,3), differentiable in it, ``jacobians(V)`` (k,3,3) of the k free faces for the identity
regulariser, ``source_jacobians`` J₀ = G V₀ (m,3,3), and ``vertices_at(parameter, s)``, the
mesh at strength s (0: the source, 1: the parameter's own), where s is one number or one per
element of ``strength_domain`` (per face for Jacobians, per vertex for offsets: how
``geometry.backoff`` moves a result back only where it crosses itself). Both honour the run's
``Constraints``: fixed vertices stay where they are and displacements stay mirror-symmetric.
"""
from __future__ import annotations

import numpy as np
import torch

from ..geometry.jacobians import unstack
from ..geometry.poisson import PoissonSolver
from .constraints import Constraints

__all__ = ["JacobianField", "VertexOffsets", "PARAMETERIZATIONS", "make_parameterization"]


class JacobianField:
    """One 3×3 Jacobian per face; vertices from the prefactored Poisson solve.

    solver : the ``PoissonSolver`` of the source mesh, with the constraints' fixed vertices. The
    parameter starts at J₀, so the first solve returns the source vertices.
    """

    strength_domain = "faces"

    def __init__(self, solver: PoissonSolver, V0: torch.Tensor, constraints: Constraints | None = None):
        self.solver, self.V0 = solver, V0
        self.constraints = constraints or Constraints.none(solver.n_verts, solver.n_faces)
        self._free = _free_faces(self.constraints, V0.device)
        self.source_jacobians = solver.source_jacobians(torch.float32)
        self.parameter = self.source_jacobians.clone().requires_grad_(True)

    def vertices(self) -> torch.Tensor:
        """V = argmin Σ|f|·‖∇_f V − J_f‖² with the fixed vertices held, (n,3)."""
        V = self.solver.solve(self.parameter)
        if self.constraints.pair is None:
            return V
        V0 = self.V0.to(V.dtype)
        return V0 + self.constraints.symmetric(V - V0)

    def jacobians(self, V: torch.Tensor) -> torch.Tensor:
        """The Jacobians of the free faces, (k,3,3) (V is not needed)."""
        return self.parameter if self._free is None else self.parameter[self._free]

    def vertices_at(self, parameter: torch.Tensor, strength) -> np.ndarray:
        """(n,3) float64: the mesh solved from J₀ + s_f·(J − J₀), J = parameter (m,3,3); strength is
        one number or (m,) per face."""
        J0 = self.solver.J0
        s = _per_element(strength, J0.shape[0], "face")[..., None, None]
        V = self.solver.forward_numpy(J0 + s * (parameter.detach().double().cpu().numpy() - J0))
        V0 = self.solver.V0
        return V0 + self.constraints.symmetric(torch.from_numpy(V - V0)).numpy()


class VertexOffsets:
    """The paper's ablation: an offset per vertex, V = V₀ + D; J = G V for the regulariser."""

    strength_domain = "vertices"

    def __init__(self, solver: PoissonSolver, V0: torch.Tensor, constraints: Constraints | None = None):
        self.V0 = V0
        self.n_faces = solver.n_faces
        self.constraints = constraints or Constraints.none(solver.n_verts, solver.n_faces)
        self._free = _free_faces(self.constraints, V0.device)
        self._moves = torch.from_numpy(~self.constraints.fixed)[:, None].to(V0.device)
        self.source_jacobians = solver.source_jacobians(torch.float32)
        self.parameter = torch.zeros_like(V0).requires_grad_(True)
        self._G = _sparse_torch(solver.G).to(V0.device)

    def _offsets(self, D: torch.Tensor) -> torch.Tensor:
        return self.constraints.symmetric(D * self._moves) if self.constraints.active else D

    def vertices(self) -> torch.Tensor:
        return self.V0 + self._offsets(self.parameter)

    def jacobians(self, V: torch.Tensor) -> torch.Tensor:
        """Per-face gradients of V on the free faces, (k,3,3)."""
        J = unstack(torch.sparse.mm(self._G, V), self.n_faces)
        return J if self._free is None else J[self._free]

    def vertices_at(self, parameter: torch.Tensor, strength) -> np.ndarray:
        """(n,3) float64: V₀ + s_v·D, D = parameter (n,3); strength is one number or (n,) per vertex."""
        D = self._offsets(parameter.detach().double()).cpu().numpy()
        return self.V0.double().cpu().numpy() + _per_element(strength, D.shape[0], "vertex")[..., None] * D


PARAMETERIZATIONS = {"jacobians": JacobianField, "vertices": VertexOffsets}


def make_parameterization(kind: str, V0, F, constraints: Constraints | None = None, device=None):
    """The parameterisation named ``kind`` ("jacobians" or "vertices") of the source mesh.

    V0 : (n,3) float array (unit frame); F : (m,3) int; constraints : fixed vertices, free faces,
    symmetry (none by default); device : where its tensors and the Poisson solve live (default
    cpu). Builds and prefactors the Poisson system once.
    """
    if kind not in PARAMETERIZATIONS:
        raise ValueError(f"param={kind!r}: choose one of {', '.join(PARAMETERIZATIONS)}")
    fixed = None if constraints is None else constraints.fixed
    solver = PoissonSolver(V0, F, fixed=fixed, device=device)
    return PARAMETERIZATIONS[kind](solver, torch.tensor(np.asarray(V0), dtype=torch.float32, device=device), constraints)


def _per_element(strength, count: int, what: str) -> np.ndarray:
    """A strength as a float64 array: a 0-d one for a number, else (count,)."""
    s = np.asarray(strength, dtype=np.float64)
    if s.ndim and s.shape != (count,):
        raise ValueError(f"strength has shape {s.shape}; give one number or one per {what} ({count},)")
    return s


def _free_faces(constraints: Constraints, device) -> torch.Tensor | None:
    """The free faces' indices (k,) int64 on ``device`` (no mask to count on the host each step),
    or None when every face is free."""
    free = constraints.free_faces
    return None if free.all() else torch.from_numpy(np.flatnonzero(free)).to(device)


def _sparse_torch(G) -> torch.Tensor:
    """A scipy sparse matrix as a float32 torch sparse COO tensor."""
    G = G.tocoo()
    idx = torch.from_numpy(np.vstack([G.row, G.col]).astype(np.int64))
    return torch.sparse_coo_tensor(idx, torch.from_numpy(G.data).float(), G.shape, check_invariants=False).coalesce()
