"""What the optimiser moves: per-face Jacobians (TextDeformer), per-vertex offsets (the ablation), or
per-vertex target normals (Geometry in Style: a rotation per vertex, one ARAP solve).

All three have the same interface: ``parameter`` (the leaf tensor Adam updates), ``vertices()``
(n,3), differentiable in it, ``jacobians(V)`` (k,3,3) of the k free faces for the identity
regulariser, ``source_jacobians`` J₀ = G V₀ (m,3,3), and ``vertices_at(parameter, s)``, the
mesh at strength s (0: the source, 1: the parameter's own), where s is one number or one per
element of ``strength_domain`` (per face for Jacobians, per vertex for offsets and normals: how
``geometry.backoff`` moves a result back only where it crosses itself), ``linear`` (whether the mesh
at strength s is the straight line V₀ + s·(V − V₀), true for the first two) and ``report()`` for
summary.json. All honour the run's ``Constraints``: fixed vertices stay where they are and
displacements stay mirror-symmetric.
"""
from __future__ import annotations

import numpy as np
import torch

from ..geometry.jacobians import gradient_operator, jacobians, unstack
from ..geometry.normals import NormalsSolver
from ..geometry.poisson import PoissonSolver
from .constraints import Constraints

__all__ = ["JacobianField", "VertexOffsets", "NormalField", "PARAMETERIZATIONS", "LAMBDA_UNITS", "make_parameterization"]


class JacobianField:
    """One 3×3 Jacobian per face; vertices from the prefactored Poisson solve.

    solver : the ``PoissonSolver`` of the source mesh, with the constraints' fixed vertices. The
    parameter starts at J₀, so the first solve returns the source vertices.
    """

    strength_domain = "faces"
    linear = True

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

    def report(self) -> dict:
        return {"kind": "jacobians"}


class VertexOffsets:
    """The paper's ablation: an offset per vertex, V = V₀ + D; J = G V for the regulariser."""

    strength_domain = "vertices"
    linear = True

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
        return _free_gradients(self._G, V, self.n_faces, self._free)

    def vertices_at(self, parameter: torch.Tensor, strength) -> np.ndarray:
        """(n,3) float64: V₀ + s_v·D, D = parameter (n,3); strength is one number or (n,) per vertex."""
        D = self._offsets(parameter.detach().double()).cpu().numpy()
        return self.V0.double().cpu().numpy() + _per_element(strength, D.shape[0], "vertex")[..., None] * D

    def report(self) -> dict:
        return {"kind": "vertices"}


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

    strength_domain = "vertices"
    linear = False

    def __init__(self, solver: NormalsSolver, V0: torch.Tensor, constraints: Constraints | None = None,
                 rescale: bool = False):
        self.solver, self.V0 = solver, V0
        self.rescale = rescale
        self.n_faces = len(solver.F)
        self.constraints = constraints or Constraints.none(solver.n_verts, self.n_faces)
        self._free = _free_faces(self.constraints, V0.device)
        G = gradient_operator(solver.V0, solver.F)
        self.source_jacobians = torch.as_tensor(jacobians(G, solver.V0), dtype=torch.float32, device=V0.device)
        self._G = _sparse_torch(G).to(V0.device)
        self.parameter = torch.tensor(solver.normals, dtype=torch.float32, device=V0.device).requires_grad_(True)
        pair = self.constraints.pair
        self._pair = None if pair is None else torch.from_numpy(pair)
        self._R = None if pair is None else torch.as_tensor(self.constraints.R, dtype=torch.float64)

    def _targets(self, parameter: torch.Tensor) -> torch.Tensor:
        """The unit target normals (n,3) float64 on the CPU, mirrored under ``--symmetry``."""
        t = torch.nn.functional.normalize(parameter.to("cpu", torch.float64), dim=-1)
        if self._pair is None:
            return t
        return torch.nn.functional.normalize(t + t[self._pair] @ self._R.T, dim=-1)

    def _placed(self, V: torch.Tensor) -> torch.Tensor:
        """The solved V made mirror-symmetric (``--symmetry``) and, with ``rescale``, re-centred on the
        source's vertex mean and scaled to the source's box diagonal (Geometry in Style's
        recenter_rescale, which puts the mean at the origin instead)."""
        V0 = torch.from_numpy(self.solver.V0)
        if self.constraints.pair is not None:
            V = V0 + self.constraints.symmetric(V - V0)
        if self.rescale:
            diagonal = lambda X: (X.max(0).values - X.min(0).values).norm()  # noqa: E731
            V = V0.mean(0) + (V - V.mean(0)) * (diagonal(V0) / diagonal(V))
        return V

    def vertices(self) -> torch.Tensor:
        """V = ARAP(R(t)) with the fixed vertices held, (n,3) float32 on the parameter's device."""
        V = self._placed(self.solver(self._targets(self.parameter)))
        return V.to(self.V0.device, torch.float32)

    def jacobians(self, V: torch.Tensor) -> torch.Tensor:
        """Per-face gradients of V on the free faces, (k,3,3)."""
        return _free_gradients(self._G, V, self.n_faces, self._free)

    def rotations(self, parameter: torch.Tensor) -> np.ndarray:
        """The local step's rotations (n,3,3) float64 for a parameter, without gradients."""
        with torch.no_grad():
            return self.solver.rotations(self._targets(parameter.detach())).numpy()

    def vertices_at(self, parameter: torch.Tensor, strength) -> np.ndarray:
        """(n,3) float64: the mesh solved from R_i^s = exp(s_i·log R_i); strength is one number or
        (n,) per vertex."""
        from scipy.spatial.transform import Rotation

        s = _per_element(strength, self.solver.n_verts, "vertex")
        if not s.any():  # every rotation the identity: the source itself, not its solve (to rounding)
            return self.solver.V0.copy()
        R = self.rotations(parameter)
        Rs = Rotation.from_rotvec(Rotation.from_matrix(R).as_rotvec() * (s[..., None] if s.ndim else s)).as_matrix()
        with torch.no_grad():
            return self._placed(self.solver.vertices_from_rotations(torch.from_numpy(Rs))).numpy()

    def report(self) -> dict:
        return {"kind": "normals", "lambda": self.solver.lam, "lambda_units": LAMBDA_UNITS,
                "local_step": self.solver.local_step, "centring": "rescale" if self.rescale else "centroid"}


PARAMETERIZATIONS = {"jacobians": JacobianField, "vertices": VertexOffsets, "normals": NormalField}
LAMBDA_UNITS = "cot"  # λ of the normals in Geometry in Style's units (edge weights cot α + cot β)


def make_parameterization(kind: str, V0, F, constraints: Constraints | None = None, device=None,
                          normals_lambda: float = 8.0, normals_centring: str = "centroid",
                          normals_local_step: str = "gis"):
    """The parameterisation named ``kind`` ("jacobians", "vertices" or "normals") of the source mesh.

    V0 : (n,3) float array (unit frame); F : (m,3) int; constraints : fixed vertices, free faces,
    symmetry (none by default); device : where its tensors and the Poisson solve live (default
    cpu); normals_lambda, normals_centring, normals_local_step : λ of the normals' local step (in
    Geometry in Style's units), their centring ("centroid" or "rescale", ``NormalField``) and their
    local step ("gis" or "minimiser", ``NormalsSolver``). Builds and prefactors its system once.
    """
    if kind not in PARAMETERIZATIONS:
        raise ValueError(f"param={kind!r}: choose one of {', '.join(PARAMETERIZATIONS)}")
    fixed = None if constraints is None else constraints.fixed
    V0_t = torch.tensor(np.asarray(V0), dtype=torch.float32, device=device)
    if kind == "normals":
        return NormalField(NormalsSolver(V0, F, normals_lambda, fixed, normals_local_step), V0_t, constraints,
                           normals_centring == "rescale")
    solver = PoissonSolver(V0, F, fixed=fixed, device=device)
    return PARAMETERIZATIONS[kind](solver, V0_t, constraints)


def _per_element(strength, count: int, what: str) -> np.ndarray:
    """A strength as a float64 array: a 0-d one for a number, else (count,)."""
    s = np.asarray(strength, dtype=np.float64)
    if s.ndim and s.shape != (count,):
        raise ValueError(f"strength has shape {s.shape}; give one number or one per {what} ({count},)")
    return s


def _free_gradients(G: torch.Tensor, V: torch.Tensor, n_faces: int, free: torch.Tensor | None) -> torch.Tensor:
    """J = G V (the per-face gradients of V (n,3), G the sparse (3m, n) operator) on the free faces, (k,3,3)."""
    J = unstack(torch.sparse.mm(G, V), n_faces)
    return J if free is None else J[free]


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
