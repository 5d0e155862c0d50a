"""TextDeformer's parameterisation: one 3×3 Jacobian per face, the vertices from the prefactored
Poisson solve (``--param jacobians``)."""
from __future__ import annotations

# torch and the solvers are imported where they are used, so that reading the settings (config,
# ``mideform --help``) imports neither

from typing import TYPE_CHECKING

import numpy as np

from ..geometry.strength_domain import PER_FACE
from .parameterization import ParameterizationKind, free_faces, per_element, poisson_parts, register_parameterization

if TYPE_CHECKING:  # annotations only
    import torch
    from ..geometry.poisson import PoissonSolver
    from .constraints import Constraints

__all__ = ["JacobianField", "JACOBIANS"]


class JacobianField:
    """One 3×3 Jacobian per face; vertices from the prefactored Poisson solve.

    solver : the ``PoissonSolver`` of the source mesh, with the constraints' fixed vertices. The
    parameter starts at J₀, so the first solve returns the source vertices.
    """

    strength_domain = PER_FACE
    linear = True

    def __init__(self, solver: PoissonSolver, V0: torch.Tensor, constraints: Constraints | None = None):
        import torch

        from .constraints import Constraints

        self.solver, self.V0 = solver, V0
        self.constraints = constraints or Constraints.none(solver.n_verts, solver.n_faces)
        self._free = free_faces(self.constraints, V0.device)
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
        import torch

        J0 = self.solver.J0
        s = per_element(strength, J0.shape[0], "face")[..., None, None]
        V = self.solver.forward_numpy(J0 + s * (parameter.detach().double().cpu().numpy() - J0))
        V0 = self.solver.V0
        return V0 + self.constraints.symmetric(torch.from_numpy(V - V0)).numpy()

    def report(self) -> dict:
        return {"kind": "jacobians"}


def build(V0, F, constraints, device, G, settings) -> JacobianField:
    return JacobianField(*poisson_parts(V0, F, constraints, device, G), constraints)


JACOBIANS = register_parameterization(ParameterizationKind(
    name="jacobians", help="per-face Jacobians, the vertices by a Poisson solve (TextDeformer)", build=build))
