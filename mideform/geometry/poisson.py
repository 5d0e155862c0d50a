"""Poisson solve from per-face Jacobians to vertex positions, prefactored once (cholespy).

    Φ* = argmin_Φ  Σ_f |f| ‖∇_f Φ − J_f‖²   ⇔   (Gᵀ M G) Φ = Gᵀ M J

L = Gᵀ M G is singular once per connected component (translations). The system is solved for
the displacement u = Φ − V₀ from J − J₀, so J₀ = G V₀ returns V₀ exactly. One vertex per
component is pinned (its row and column replaced by the identity), which makes the matrix
positive definite for every mesh, including ones with several components or isolated
vertices. After the solve each component is translated to a centroid that is linear in J, so
the map from J to V is affine: V(J₀ + s·(J − J₀)) = V₀ + s·(V(J) − V₀).

Fixed vertices (anchors, the outside of a region) are hard constraints: their rows and columns
are dropped the same way, with u = 0 there, before the one factorisation. A component that
holds a fixed vertex is held by it, with no pin and no re-centring.

Parts move together: the Jacobians say how each part is shaped, not where it is. So that a
multi-part mesh (a chair whose legs are separate parts) deforms as one object, a full 3×3 map
is fitted to all the Jacobians, A = (Σ|f| J_f J₀_fᵀ)(Σ|f| J₀_f J₀_fᵀ)⁻¹ (linear in J, and A = S
when J = S·J₀), and each part's centroid is placed at c + A (c₀ᵢ − c), c the source's vertex
centroid: a global stretch of the Jacobians stretches the whole mesh, gaps included. Where the
fit is ill-conditioned (every face in one plane: no normal direction to fit), condition number
above ``PART_FIT_MAX_CONDITION``, each part keeps its source centroid instead. A single part
always keeps its source centroid (A does not move it).
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import torch
from cholespy import CholeskySolverD, MatrixType
from scipy.sparse.csgraph import connected_components

from .jacobians import face_areas, gradient_operator, jacobians

__all__ = ["PoissonSolver", "PART_FIT_MAX_CONDITION"]

PART_FIT_MAX_CONDITION = 100.0  # above it, parts keep their source centroids (see the module docstring)


class PoissonSolver:
    """A prefactored Poisson system for one source mesh, optionally with vertices held in place.

    Parameters
    ----------
    V : (n,3) float array, source vertex positions (define G, M and the centroids kept).
    F : (m,3) int array.
    fixed : (n,) bool array or None, vertices held at their source positions (anchors, the
        outside of a region): hard constraints, eliminated from the system before factoring.

    The system is solved for the displacement u = Φ − V₀ from J − J₀: (Gᵀ M G) u = Gᵀ M (J − J₀)
    with u = 0 on the fixed vertices, whose rows and columns are therefore dropped (replaced by
    the identity) and whose known value, 0, adds nothing to the right-hand side; the matrix stays
    symmetric positive definite. A component with a fixed vertex is held by it: no pin, no
    centring. Each other component has one pinned vertex and is re-centred (module docstring).

    device : where the factor and every operator live (default cpu); cholespy is built from
        tensors on it, so a CUDA solver solves on the GPU.

    Use ``solver.solve(J)`` with J a (m,3,3) torch tensor (any float dtype; the solve runs in
    float64 on the solver's device) to get V (n,3) with the dtype/device of J; differentiable,
    the backward pass reuses the factor. J = J₀ gives V₀ exactly.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, fixed: np.ndarray | None = None, device=None, G=None):
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        self.V0 = V
        self.device = dev = torch.device(device or "cpu")
        self.n_verts, self.n_faces = len(V), len(F)
        self.fixed = np.zeros(self.n_verts, bool) if fixed is None else np.asarray(fixed, bool).copy()
        if self.fixed.shape != (self.n_verts,):
            raise ValueError(f"fixed has shape {self.fixed.shape}; expected ({self.n_verts},)")
        self.G = gradient_operator(V, F) if G is None else G  # G: (3m, n), given by a caller that has it
        self.areas = face_areas(V, F)
        GtM = (self.G.T @ sp.diags(np.tile(self.areas, 3))).tocsr()
        L = (GtM @ self.G).tocsr()
        # Components of L's graph, not of F: a vertex touched only by zero-area faces has an
        # empty row in L and must be pinned on its own, or the system is singular.
        pattern = abs(L) > 0
        self.n_components, self.labels = connected_components(pattern, directed=False)
        held = np.zeros(self.n_components, bool)
        held[self.labels[self.fixed]] = True
        self.centred = ~held  # components without a fixed vertex: pinned, then re-centred
        # pin each free component's lowest-index vertex; deterministic for a given mesh
        order = np.argsort(self.labels, kind="stable")
        first = np.r_[0, np.flatnonzero(np.diff(self.labels[order])) + 1]
        pins = np.zeros(self.n_components, dtype=np.int64)
        pins[self.labels[order[first]]] = order[first]
        self.pins = pins[self.centred]
        # Dirichlet rows in place (row/column of each pin and fixed vertex replaced by the
        # identity, its right-hand side zero) rather than removed, so vectors need no gather/scatter.
        keep = (~self.fixed).astype(np.float64)
        keep[self.pins] = 0.0
        K = sp.diags(keep)
        Lp = (K @ L @ K + sp.diags(1.0 - keep)).tocoo()
        # cholespy's solver lives on the device of the arrays it is built from (CPU or CUDA)
        self._factor = CholeskySolverD(
            self.n_verts, *(torch.from_numpy(a).to(dev) for a in (Lp.row.astype(np.int32), Lp.col.astype(np.int32),
                                                                 Lp.data.copy())), MatrixType.COO
        )
        # Right-hand side as one sparse operator on the flat J (9m,) in its own [f, c, k] memory
        # order, giving the flat (3n,) rhs [v, c]: no transposes or copies per call (measured
        # faster than a (n, 3m) operator on a transposed (3m, 3) J, which needs a strided copy).
        A = (K @ GtM).tocoo()  # (n, 3m), columns k*m + f
        f, k = A.col % self.n_faces, A.col // self.n_faces
        rows = (3 * A.row[:, None] + np.arange(3)).ravel()  # (v, c)
        cols = (9 * f[:, None] + 3 * np.arange(3) + k[:, None]).ravel()  # (f, c, k)
        vals = np.repeat(A.data, 3)
        rhs_op = sp.csr_matrix((vals, (rows, cols)), shape=(3 * self.n_verts, 9 * self.n_faces))
        self._rhs_op, self._rhs_op_T = _csr(rhs_op, dev), _csr(rhs_op.T.tocsr(), dev)
        # per-component centring of the free components: subtract each one's vertex mean
        # (self-adjoint, so the backward pass applies the same map to the gradient)
        counts = np.bincount(self.labels, minlength=self.n_components).astype(np.float64)
        onehot = sp.csr_matrix((np.ones(self.n_verts), (np.arange(self.n_verts), self.labels)))
        self.source_centroids = (sp.diags(1.0 / counts) @ onehot.T) @ V
        self._labels = torch.from_numpy(self.labels.astype(np.int64)).to(dev)
        self._centring = torch.from_numpy(self.centred / counts).to(dev)  # (components,) 1/count, 0 if held
        self.J0 = jacobians(self.G, V)
        self._J0 = torch.from_numpy(self.J0).to(dev)
        self._V0 = torch.from_numpy(V).to(dev)
        # the part fit: centroids c + A(J) (c0_i - c), A = K(J) M3^-1 (module docstring); only
        # without fixed vertices (those hold their parts where they are)
        self.parts_move_together, self.part_fit_condition = False, None
        if self.n_components > 1 and not self.fixed.any():
            M3 = np.einsum("f,fck,fdk->cd", self.areas, self.J0, self.J0)
            self.part_fit_condition = float(np.linalg.cond(M3))
            if self.part_fit_condition <= PART_FIT_MAX_CONDITION:
                self.parts_move_together = True
                self._M3_inv = torch.from_numpy(np.linalg.inv(M3)).to(dev)
                self._D = torch.from_numpy(self.source_centroids - V.mean(axis=0)).to(dev)  # (components, 3)
                self._areas = torch.from_numpy(self.areas).to(dev)

    # --- the map J -> V -----------------------------------------------------------------------
    def solve_raw(self, rhs: torch.Tensor) -> torch.Tensor:
        """L_p⁻¹ rhs with the pinned system. rhs : (n, k) float64 on the solver's device -> (n, k)."""
        out = torch.empty_like(rhs)
        self._factor.solve(rhs.contiguous(), out)
        return out

    def _centre(self, X: torch.Tensor) -> torch.Tensor:
        """X (n,3) less the vertex mean of each free component (held components unchanged)."""
        means = torch.zeros(self.n_components, X.shape[1], dtype=X.dtype, device=X.device).index_add(0, self._labels, X)
        return X - (means * self._centring[:, None])[self._labels]

    def part_map(self, J: torch.Tensor) -> torch.Tensor:
        """The 3×3 map A fitted to the Jacobians J (m,3,3): A = (Σ|f| J_f J₀_fᵀ)(Σ|f| J₀_f J₀_fᵀ)⁻¹."""
        return torch.einsum("f,fck,fdk->cd", self._areas, J, self._J0) @ self._M3_inv

    def solve(self, J: torch.Tensor) -> torch.Tensor:
        """Vertex positions from Jacobians. J : (m,3,3) tensor -> V : (n,3), same dtype/device.

        Differentiable in J: the prefactored solve is ``_Solve`` (its backward reuses the factor),
        the centring and the part fit are plain torch.
        """
        if J.shape != (self.n_faces, 3, 3):
            raise ValueError(f"J has shape {tuple(J.shape)}; expected ({self.n_faces}, 3, 3) for this mesh")
        dJ = J.to(dtype=torch.float64, device=self.device) - self._J0
        u = self._centre(_Solve.apply(dJ, self))
        if self.parts_move_together:
            u = u + (self._D @ self.part_map(dJ).T)[self._labels]
        return (self._V0 + u).to(dtype=J.dtype, device=J.device)

    def forward_numpy(self, J: np.ndarray) -> np.ndarray:
        """``solve`` for an array, without gradients: J (m,3,3) -> V (n,3) float64 array."""
        with torch.no_grad():
            return self.solve(torch.as_tensor(np.asarray(J, dtype=np.float64), device=self.device)).cpu().numpy()

    def adjoint_numpy(self, grad_V: np.ndarray) -> np.ndarray:
        """The adjoint of the affine map J -> V: grad_V (n,3) -> grad_J (m,3,3) float64 array (the
        map's linear part does not depend on J, so it is taken at J₀)."""
        J = self._J0.clone().requires_grad_(True)
        g = torch.as_tensor(np.asarray(grad_V, dtype=np.float64), device=self.device)
        return torch.autograd.grad(self.solve(J), J, g)[0].cpu().numpy()

    def source_jacobians(self, dtype=torch.float32, device=None) -> torch.Tensor:
        """J₀ = G V₀ of the source mesh, (m,3,3) (on the solver's device by default)."""
        return torch.as_tensor(self.J0, dtype=dtype, device=device or self.device)


class _Solve(torch.autograd.Function):
    """u = L_p⁻¹ B dJ, B the right-hand side operator Gᵀ M (pinned rows zeroed); backward Bᵀ L_p⁻¹ g
    with the same factor (L_p is symmetric). The sparse product B dJ is in here too: autograd
    through a torch sparse product rebuilds the transpose every backward pass, 9× slower than the
    prebuilt ``_rhs_op_T`` (measured at 50,000 columns)."""

    @staticmethod
    def forward(ctx, dJ, solver):
        ctx.solver = solver
        return solver.solve_raw((solver._rhs_op @ dJ.reshape(-1)).reshape(-1, 3))

    @staticmethod
    def backward(ctx, grad_u):
        s = ctx.solver
        return (s._rhs_op_T @ s.solve_raw(grad_u).reshape(-1)).reshape(s.n_faces, 3, 3), None


def _csr(A, device) -> torch.Tensor:
    """A scipy CSR matrix as a float64 torch sparse CSR tensor on ``device``."""
    with warnings.catch_warnings():  # "Sparse CSR tensor support is in beta state"
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(torch.from_numpy(A.indptr.astype(np.int64)), torch.from_numpy(A.indices.astype(np.int64)),
                                       torch.from_numpy(A.data), A.shape, check_invariants=False).to(device)
