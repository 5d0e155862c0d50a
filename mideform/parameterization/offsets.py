"""The paper's ablation: an offset per vertex, V = V₀ + D (``--param vertices``)."""
from __future__ import annotations

# torch and the solvers are imported where they are used, so that reading the settings (config,
# ``mideform --help``) imports neither

from typing import TYPE_CHECKING

import numpy as np

from ..geometry.strength_domain import PER_VERTEX
from .parameterization import (ParameterizationKind, free_faces, free_gradients, per_element, poisson_parts,
                               register_parameterization, sparse_torch)

if TYPE_CHECKING:  # annotations only
    import torch
    from ..geometry.poisson import PoissonSolver
    from .constraints import Constraints

__all__ = ["VertexOffsets", "OFFSETS"]


class VertexOffsets:
    """The paper's ablation: an offset per vertex, V = V₀ + D; J = G V for the regulariser."""

    strength_domain = PER_VERTEX
    linear = True

    def __init__(self, solver: PoissonSolver, V0: torch.Tensor, constraints: Constraints | None = None):
        import torch

        from .constraints import Constraints

        self.V0 = V0
        self.n_faces = solver.n_faces
        self.constraints = constraints or Constraints.none(solver.n_verts, solver.n_faces)
        self._free = free_faces(self.constraints, V0.device)
        self._moves = torch.from_numpy(~self.constraints.fixed)[:, None].to(V0.device)
        self.source_jacobians = solver.source_jacobians(torch.float32)
        self.parameter = torch.zeros_like(V0).requires_grad_(True)
        self._G = sparse_torch(solver.G).to(V0.device)

    def _offsets(self, D: torch.Tensor) -> torch.Tensor:
        return self.constraints.symmetric(D * self._moves) if self.constraints.active else D

    def vertices(self) -> torch.Tensor:
        return self.V0 + self._offsets(self.parameter)

    def jacobians(self, V: torch.Tensor) -> torch.Tensor:
        """Per-face gradients of V on the free faces, (k,3,3)."""
        return free_gradients(self._G, V, self.n_faces, self._free)

    def vertices_at(self, parameter: torch.Tensor, strength) -> np.ndarray:
        """(n,3) float64: V₀ + s_v·D, D = parameter (n,3); strength is one number or (n,) per vertex."""
        D = self._offsets(parameter.detach().double()).cpu().numpy()
        return self.V0.double().cpu().numpy() + per_element(strength, D.shape[0], "vertex")[..., None] * D

    def report(self) -> dict:
        return {"kind": "vertices"}


def build(V0, F, constraints, device, G, settings) -> VertexOffsets:
    return VertexOffsets(*poisson_parts(V0, F, constraints, device, G), constraints)


OFFSETS = register_parameterization(ParameterizationKind(
    name="vertices", help="an offset per vertex (the paper's ablation)", build=build))
