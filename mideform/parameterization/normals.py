"""Geometry in Style's parameterisation: a target normal per vertex, a rotation per vertex from the
local step and one ARAP solve (``--param normals``), with its settings."""
from __future__ import annotations

# torch and the solvers are imported where they are used, so that reading the settings (config,
# ``mideform --help``) imports neither

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..geometry.strength_domain import PER_VERTEX
from ..options import ConfigError, option
from .parameterization import (ParameterizationKind, free_faces, free_gradients, per_element, register_parameterization,
                               sparse_torch)

if TYPE_CHECKING:  # annotations only
    import torch
    from ..geometry.normals import NormalsSolver
    from .constraints import Constraints

__all__ = ["NormalField", "NormalsSettings", "NORMALS", "LAMBDA_UNITS"]

LAMBDA_UNITS = "cot"  # λ of the normals in Geometry in Style's units (edge weights cot α + cot β)


@dataclass(frozen=True)
class NormalsSettings:
    """The settings of the normals (fields of ``DeformConfig``)."""

    normals_lambda: float = option(8.0, "target normals (param normals): the weight λ of the target normal against "
                                        "the one-ring's edges in the local step, in Geometry in Style's units (edge "
                                        "weights cot α + cot β: their configs' 8 is 8 here)", low=0)
    normals_local_step: str = option("gis", "target normals (param normals): the local step's rotations: Geometry in "
                                     "Style's published step (gis), or the true minimiser of its energy (minimiser; "
                                     "docs/method.md)", choices=("gis", "minimiser"))  # geometry.normals.LOCAL_STEPS (test_normals)
    normals_centring: str = option("centroid", "target normals (param normals): each part kept on its source centroid, or the "
                                   "mesh re-centred on its vertex mean and scaled to the source's box diagonal "
                                   "(rescale, Geometry in Style's recenter_rescale)", choices=("centroid", "rescale"))


class NormalField:
    """Geometry in Style's parameterisation: a target normal per vertex, V = ARAP(R(t)).

    solver : the ``NormalsSolver`` of the source mesh (λ and the constraints' fixed vertices in
    it). The parameter (n,3) starts at the source's area-weighted normals, the ones the local step
    uses, so with the minimiser iteration 0 is the identity (Geometry in Style's step already turns
    some vertices there, as theirs does); it is normalised before the local step (a copy: the leaf
    itself is not renormalised in place). With ``--symmetry`` the targets are mirrored before the
    local step (t_i and R t_pair(i) averaged) and the displacements after the solve, as for the
    others. The identity regulariser sees J = G V on the free faces. The solve runs on the CPU in
    float64 (cholespy's double factor); on CUDA the parameter and V move there and back.

    At strength s (per vertex) the mesh is solved from R_i^s = exp(s·log R_i): s = 0 is the source
    exactly, s = 1 the run's own mesh, and each strength is one back-substitution.
    """

    strength_domain = PER_VERTEX
    linear = False

    def __init__(self, solver: NormalsSolver, V0: torch.Tensor, constraints: Constraints | None = None,
                 rescale: bool = False):
        import torch

        from ..geometry.jacobians import jacobians
        from .constraints import Constraints

        self.solver, self.V0 = solver, V0
        self.rescale = rescale
        self.n_faces = len(solver.F)
        self.constraints = constraints or Constraints.none(solver.n_verts, self.n_faces)
        self._free = free_faces(self.constraints, V0.device)
        self.source_jacobians = torch.as_tensor(jacobians(solver.G, solver.V0), dtype=torch.float32, device=V0.device)
        self._G = sparse_torch(solver.G).to(V0.device)
        self.parameter = torch.tensor(solver.normals, dtype=torch.float32, device=V0.device).requires_grad_(True)
        pair = self.constraints.pair
        self._pair = None if pair is None else torch.from_numpy(pair)
        self._R = None if pair is None else torch.as_tensor(self.constraints.R, dtype=torch.float64)

    def _targets(self, parameter: torch.Tensor) -> torch.Tensor:
        """The unit target normals (n,3) float64 on the CPU, mirrored under ``--symmetry``."""
        import torch

        t = torch.nn.functional.normalize(parameter.to("cpu", torch.float64), dim=-1)
        if self._pair is None:
            return t
        return torch.nn.functional.normalize(t + t[self._pair] @ self._R.T, dim=-1)

    def _placed(self, V: torch.Tensor) -> torch.Tensor:
        """The solved V made mirror-symmetric (``--symmetry``) and, with ``rescale``, re-centred on the
        source's vertex mean and scaled to the source's box diagonal (Geometry in Style's
        recenter_rescale, which puts the mean at the origin instead)."""
        import torch

        V0 = torch.from_numpy(self.solver.V0)
        if self.constraints.pair is not None:
            V = V0 + self.constraints.symmetric(V - V0)
        if self.rescale:
            diagonal = lambda X: (X.max(0).values - X.min(0).values).norm()  # noqa: E731
            V = V0.mean(0) + (V - V.mean(0)) * (diagonal(V0) / diagonal(V))
        return V

    def vertices(self) -> torch.Tensor:
        """V = ARAP(R(t)) with the fixed vertices held, (n,3) float32 on the parameter's device."""
        import torch

        V = self._placed(self.solver(self._targets(self.parameter)))
        return V.to(self.V0.device, torch.float32)

    def jacobians(self, V: torch.Tensor) -> torch.Tensor:
        """Per-face gradients of V on the free faces, (k,3,3)."""
        return free_gradients(self._G, V, self.n_faces, self._free)

    def rotations(self, parameter: torch.Tensor) -> np.ndarray:
        """The local step's rotations (n,3,3) float64 for a parameter, without gradients."""
        import torch

        with torch.no_grad():
            return self.solver.rotations(self._targets(parameter.detach())).numpy()

    def vertices_at(self, parameter: torch.Tensor, strength) -> np.ndarray:
        """(n,3) float64: the mesh solved from R_i^s = exp(s_i·log R_i); strength is one number or
        (n,) per vertex."""
        import torch

        from scipy.spatial.transform import Rotation

        s = per_element(strength, self.solver.n_verts, "vertex")
        if not s.any():  # every rotation the identity: the source itself, not its solve (to rounding)
            return self.solver.V0.copy()
        R = self.rotations(parameter)
        Rs = Rotation.from_rotvec(Rotation.from_matrix(R).as_rotvec() * (s[..., None] if s.ndim else s)).as_matrix()
        with torch.no_grad():
            return self._placed(self.solver.vertices_from_rotations(torch.from_numpy(Rs))).numpy()

    def report(self) -> dict:
        return {"kind": "normals", "lambda": self.solver.lam, "lambda_units": LAMBDA_UNITS,
                "local_step": self.solver.local_step, "centring": "rescale" if self.rescale else "centroid"}


def check(cfg) -> None:
    if cfg.normals_centring == "rescale" and (cfg.region or cfg.anchors):
        raise ConfigError("--normals-centring rescale moves every vertex; it cannot hold --region's outside or --anchors")


def build(V0, F, constraints, device, G, settings: NormalsSettings) -> NormalField:
    import torch

    from ..geometry.normals import NormalsSolver

    fixed = None if constraints is None else constraints.fixed
    solver = NormalsSolver(V0, F, settings.normals_lambda, fixed, settings.normals_local_step, G=G)
    return NormalField(solver, torch.tensor(np.asarray(V0), dtype=torch.float32, device=device), constraints,
                       settings.normals_centring == "rescale")


NORMALS = register_parameterization(ParameterizationKind(
    name="normals", help="per-vertex target normals, a rotation each and one ARAP solve (Geometry in Style)",
    build=build, settings=NormalsSettings, check=check))
