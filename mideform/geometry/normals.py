"""Geometry in Style's deformation: a target normal per vertex, a local rotation per vertex, one ARAP solve.

Local step, one Procrustes step from the source, per vertex i. The cell(i) is the "spokes and
rims" cell: the directed edges of the faces around i, each once (an interior spoke is there in
both directions, a rim once), e_jk = p_k − p_j a source edge, w_jk = cot α + cot β its weight
(Geometry in Style's, twice libigl's ``cotmatrix``: λ here is λ in their configs), a_i the
vertex's Voronoi area (libigl's ``massmatrix``), n_i its area-weighted source normal, t_i the
target. Two steps:

- ``minimiser``: the rotation that minimises the energy,

      R_i = argmin_{R ∈ SO(3)}  Σ_{(j,k) ∈ cell(i)} w⁺_jk ‖R e_jk − e_jk‖²  +  λ·a_i·‖R n_i − t_i‖²,

  the rotation factor of M_i = Σ w⁺ e eᵀ + λ a_i t_i n_iᵀ (a weighted Kabsch), with the weights
  clamped at 0 (w⁺: a negative weight, from an obtuse angle, makes M_i indefinite). With t = n,
  M_i is symmetric positive semi-definite and R_i = I at every λ.
- ``gis``: Geometry in Style's published step (``calc_rot_matrices_with_procrustes``): the
  covariance with their negative Laplacian weights and λ a n tᵀ, two singular vectors negated and
  the determinant fixed, which is the rotation factor of M_i = Σ w e eᵀ − λ a_i n_i t_iᵀ. It
  turns further than the minimiser, and some vertices leave the identity at t = n
  (``docs/method.md``). Every published Geometry in Style result comes from it.

The backward pass of both is the polar factor's, dR = U X Vᵀ with
X_ab = (Uᵀ dM V − Vᵀ dMᵀ U)_ab / (σ_a + σ_b), which stays finite where singular values repeat (a
symmetric vertex fan with its own normal as the target), where the SVD's own backward is NaN.

Global step, the vertices from those rotations, the same energy's minimiser over V:

    V = argmin_V  Σ_f Σ_{i ∈ f} Σ_{(j,k) ∈ f} ω_jk ‖(v_k − v_j) − R_i e_jk‖²   ⇔   L (V − V₀) = B (R − I) e

ω_jk an edge's weight shared by the faces that use it, so the weights add up to L = Gᵀ M G, the
Poisson solve's matrix: positive semi-definite by construction, for any mesh (the cells'
incidence matrix with these weights is not, on an open mesh with obtuse triangles). On a closed
mesh this is Geometry in Style's system. It is prefactored once with cholespy and solved for the
displacement from the source, so identity rotations give the source exactly. One vertex per
connected component of L's graph is pinned and each component re-centred (pinning vertex 0
alone, as Geometry in Style's code does, leaves a second sphere free to drift); held vertices
(``fixed``) keep their source positions and hold their components. Parts move as one object, as
the Poisson solve moves them: a 3×3 map is fitted to the parts' solved shapes,
A = (Σ x̃ p̃ᵀ)(Σ p̃ p̃ᵀ)⁻¹ (x̃, p̃ each vertex less its part's mean, solved and source), and each
part's centroid placed at c + A(c₀ᵢ − c), c the source's vertex centroid, so one rotation
everywhere turns the whole object, gaps included (each part keeps its own source centroid where
the fit is ill-conditioned, as in ``poisson``). A is linear in the solved vertices, so V stays
linear in the rotations.

``V`` is (n,3) float, ``F`` (m,3) int, targets (n,3).
"""
from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp
import torch
from cholespy import CholeskySolverD, MatrixType
from scipy.sparse.csgraph import connected_components

from .jacobians import face_areas, gradient_operator
from .poisson import PART_FIT_MAX_CONDITION

__all__ = ["NormalsSolver", "normals_deform", "special_procrustes", "source_normals", "LOCAL_STEPS", "NormalsError"]


def source_normals(V, F) -> np.ndarray:
    """(n,3) float64 area-weighted vertex normals (libigl's), the ones the local step uses; 0 at a
    vertex whose faces all have zero area (it has no normal: its normal term is then 0)."""
    N = np.asarray(igl.per_vertex_normals(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64),
                                          igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA))
    return np.where(np.isfinite(N).all(axis=1, keepdims=True), N, 0.0)


class _Procrustes(torch.autograd.Function):
    """R = U D Vᵀ for M = U S Vᵀ (D fixes the determinant to +1), with the polar factor's backward."""

    @staticmethod
    def forward(ctx, M):
        U, S, Vh = torch.linalg.svd(M)
        d = torch.sign(torch.linalg.det(U @ Vh))
        d = torch.where(d == 0, torch.ones_like(d), d)
        Ut = U.clone()
        Ut[..., :, 2] = Ut[..., :, 2] * d[..., None]  # Ũ = U D: R = Ũ Vᵀ, M = Ũ (D S) Vᵀ
        St = S.clone()
        St[..., 2] = St[..., 2] * d
        ctx.save_for_backward(Ut, St, Vh)
        return Ut @ Vh

    @staticmethod
    def backward(ctx, G):
        Ut, St, Vh = ctx.saved_tensors
        V = Vh.transpose(-1, -2)
        H = Ut.transpose(-1, -2) @ G @ V
        denom = St[..., :, None] + St[..., None, :]
        K = 1.0 / torch.where(denom.abs() < 1e-12, torch.full_like(denom, 1e-12), denom)
        B = K * (H - H.transpose(-1, -2))
        return Ut @ B @ Vh


def special_procrustes(M: torch.Tensor) -> torch.Tensor:
    """The rotation nearest each M (..., 3, 3): the maximiser of tr(Rᵀ M) over SO(3), differentiable
    with a backward that is finite where M's singular values repeat."""
    return _Procrustes.apply(M)


class _SymmetricSolve(torch.autograd.Function):
    """x = A⁻¹ b with a prefactored symmetric A; the backward is the same solve."""

    @staticmethod
    def forward(ctx, b, solver):
        ctx.solver = solver
        return solver._solve(b)

    @staticmethod
    def backward(ctx, g):
        return ctx.solver._solve(g.contiguous()), None


LOCAL_STEPS = ("minimiser", "gis")


class NormalsError(ValueError):
    """A mesh the normals' solve cannot take; one line saying what to do instead."""


class NormalsSolver:
    """The prefactored local and global steps of one source mesh.

    Parameters
    ----------
    V : (n,3) float array, the source; F : (m,3) int array.
    lam : float >= 0, the weight λ of the normal term, in Geometry in Style's units (edge weights
        cot α + cot β): λ 8 here is their λ 8.
    fixed : (n,) bool array or None, vertices held at their source positions (eliminated before
        factoring, as the Poisson solve does).
    local_step : "minimiser" (the energy's minimiser) or "gis" (Geometry in Style's published
        step; module docstring).

    ``solver(targets)`` maps target normals (n,3) torch (any length; normalised here) to V (n,3),
    differentiable; ``rotations(targets)`` is the local step alone, (n,3,3);
    ``vertices_from_rotations(R)`` the global step alone.
    """

    def __init__(self, V, F, lam: float = 8.0, fixed=None, local_step: str = "minimiser", G=None):
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        if not (np.isfinite(lam) and lam >= 0):
            raise ValueError(f"lam={lam}: give a finite weight >= 0")
        if local_step not in LOCAL_STEPS:
            raise ValueError(f"local_step={local_step!r}: choose one of {', '.join(LOCAL_STEPS)}")
        self.V0, self.F, self.lam, self.n_verts, self.local_step = V, F, float(lam), len(V), local_step
        self.fixed = np.zeros(len(V), bool) if fixed is None else np.asarray(fixed, bool).copy()
        n = len(V)
        # L = Gᵀ M G: positive semi-definite by construction (a sum of per-face |f|·|∇u|²), zero rows
        # for vertices only zero-area faces touch; its off-diagonals are −½(cot α + cot β)
        self.G = G = gradient_operator(V, F) if G is None else G  # (3m, n), given by a caller that has it
        L = (G.T @ sp.diags(np.tile(face_areas(V, F), 3)) @ G).tocsr()
        # the cells: each face's three directed edges go into the cells of its three corners, each once per cell
        face_edges = np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1)  # (m, 3 edges, 2)
        own = np.repeat(F[:, :, None], 3, axis=2)  # (m, 3 owners, 3 edges): every corner owns every edge
        entries = np.concatenate([own.reshape(-1, 1), np.repeat(face_edges[:, None], 3, axis=1).reshape(-1, 2)], 1)
        cells = np.unique(entries, axis=0)  # (owner, j, k), each directed edge once per cell
        w = -2.0 * np.asarray(L[cells[:, 1], cells[:, 2]]).ravel()  # cot α + cot β, Geometry in Style's weight
        self.owner, self.j, self.k, self.w = cells[:, 0], cells[:, 1], cells[:, 2], w
        e = V[self.k] - V[self.j]
        self.edges = e
        # the local step's constant part: Σ w e eᵀ per owner, and λ a n for the normal term. The
        # minimiser takes the weights clamped at 0: an obtuse angle makes cot α + cot β negative, and
        # a negative weight makes the cell's covariance indefinite, whose rotation factor is a half
        # turn even at the source's own normals. Geometry in Style's step keeps them, as theirs does.
        cov = np.zeros((n, 3, 3))
        kept = w if local_step == "gis" else np.maximum(w, 0.0)
        np.add.at(cov, self.owner, kept[:, None, None] * e[:, :, None] * e[:, None, :])
        area = np.asarray(igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal())
        area = np.where(np.isfinite(area), area, 0.0)
        self.normals = source_normals(V, F)
        self._cov = torch.from_numpy(cov)
        self._an = torch.from_numpy(self.lam * area[:, None] * self.normals)  # (n,3): λ a_i n_i
        # the global step: L u = B (R − I) e for the displacement u = V − V₀, over every face's
        # (owner, edge) pair; an edge's weight is shared by the faces that use it, so that the
        # weights add up to L's (identity rotations give u = 0 exactly)
        und = np.sort(face_edges.reshape(-1, 2), axis=1)
        _, edge_id, uses = np.unique(und, axis=0, return_inverse=True, return_counts=True)
        edge_id = edge_id.reshape(-1)
        share = (-np.asarray(L[und[:, 0], und[:, 1]]).ravel() / uses[edge_id]).reshape(-1, 3)  # (m, 3 edges)
        glob = entries.reshape(len(F), 3, 3, 3)  # (face, owner, edge, (owner, j, k))
        self._g_owner = torch.from_numpy(glob[..., 0].reshape(-1))
        gj, gk = glob[..., 1].reshape(-1), glob[..., 2].reshape(-1)
        gw = np.repeat(share[:, None, :], 3, axis=1).reshape(-1) / 3.0  # three owners share a face's edge
        self._g_edges = torch.from_numpy(V[gk] - V[gj])
        E = len(gj)
        D = sp.csr_matrix((np.r_[gw, -gw], (np.r_[gk, gj], np.r_[np.arange(E), np.arange(E)])), shape=(n, E)).tocoo()
        self._rhs = torch.sparse_coo_tensor(torch.from_numpy(np.vstack([D.row, D.col]).astype(np.int64)),
                                            torch.from_numpy(D.data), (n, E), check_invariants=False).coalesce()
        _, labels = connected_components(L != 0, directed=False)  # L's graph: zero-area faces link nothing
        self.labels = labels
        held = np.zeros(labels.max() + 1, bool)
        held[labels[self.fixed]] = True
        order = np.argsort(labels, kind="stable")
        first = np.r_[0, np.flatnonzero(np.diff(labels[order])) + 1]
        pins = order[first][~held[labels[order[first]]]]  # each free component's lowest-index vertex
        keep = (~self.fixed).astype(np.float64)
        keep[pins] = 0.0
        self._keep = torch.from_numpy(keep)
        K = sp.diags(keep)
        Lp = (K @ L @ K + sp.diags(1.0 - keep)).tocoo()
        self._factor = _factorise(n, Lp)
        counts = np.bincount(labels).astype(np.float64)
        self._free_component = torch.from_numpy((~held)[labels])
        self._labels = torch.from_numpy(labels.astype(np.int64))
        self._counts = torch.from_numpy(counts)
        self._centroids = torch.from_numpy((sp.csr_matrix((np.ones(n), (labels, np.arange(n)))) @ V) / counts[:, None])
        self._V0 = torch.from_numpy(V)
        # the part fit (module docstring): only with several parts and no held vertex
        self.parts_move_together = False
        if len(counts) > 1 and not self.fixed.any():
            P = V - self._centroids.numpy()[labels]
            PP = P.T @ P
            if np.linalg.cond(PP) <= PART_FIT_MAX_CONDITION:
                self.parts_move_together = True
                self._P = torch.from_numpy(P)
                self._PP_inv = torch.from_numpy(np.linalg.inv(PP))
                self._offsets = self._centroids - torch.from_numpy(V.mean(axis=0))  # c0_i - c

    # --- the two steps -------------------------------------------------------------------------
    def rotations(self, targets: torch.Tensor, normalise: bool = True) -> torch.Tensor:
        """The local step: (n,3,3) float64 rotations for targets (n,3) (normalised here unless
        ``normalise`` is False: a saved deformation whose run did not)."""
        t = targets.to(torch.float64)
        t = torch.nn.functional.normalize(t, dim=-1) if normalise else t
        if self.local_step == "gis":
            M = self._cov - self._an[:, :, None] * t[:, None, :]  # Σ w e eᵀ − λ a n tᵀ: their step
        else:
            M = self._cov + t[:, :, None] * self._an[:, None, :]  # Σ w e eᵀ + λ a t nᵀ: the minimiser
        return special_procrustes(M)

    def vertices_from_rotations(self, R: torch.Tensor) -> torch.Tensor:
        """The global step: (n,3) float64 vertices for rotations R (n,3,3)."""
        turn = R.to(torch.float64)[self._g_owner] - torch.eye(3, dtype=torch.float64)
        r = torch.einsum("eab,eb->ea", turn, self._g_edges)  # (R_i − I) e_jk
        rhs = self._keep[:, None] * torch.sparse.mm(self._rhs, r)  # pinned and fixed rows: u = 0
        u = _SymmetricSolve.apply(rhs.contiguous(), self)
        return self._centre(self._V0 + u)

    def __call__(self, targets: torch.Tensor) -> torch.Tensor:
        """V (n,3) float64 from target normals (n,3): the local step, then the global one."""
        return self.vertices_from_rotations(self.rotations(targets))

    def _solve(self, b: torch.Tensor) -> torch.Tensor:
        x = torch.zeros_like(b)
        self._factor.solve(b.detach().contiguous(), x)
        return x

    def _centre(self, X: torch.Tensor) -> torch.Tensor:
        """Each free component moved so that its vertex mean is its source centroid, or, for parts
        that move together, c + A(c₀ᵢ − c) (module docstring)."""
        sums = torch.zeros((len(self._counts), 3), dtype=X.dtype).index_add_(0, self._labels, X)
        means = sums / self._counts[:, None]
        goal = self._centroids
        if self.parts_move_together:
            A = ((X - means[self._labels]).T @ self._P) @ self._PP_inv
            goal = (self._centroids - self._offsets) + self._offsets @ A.T
        shift = goal - means
        return X + torch.where(self._free_component[:, None], shift[self._labels], torch.zeros_like(X))


def _factorise(n: int, Lp: sp.coo_matrix) -> CholeskySolverD:
    """cholespy's factor of the pinned system, or one line saying why not (never a traceback)."""
    try:
        return CholeskySolverD(n, torch.from_numpy(Lp.row.astype(np.int32)), torch.from_numpy(Lp.col.astype(np.int32)),
                               torch.from_numpy(Lp.data.copy()), MatrixType.COO)
    except (ValueError, RuntimeError) as err:
        raise NormalsError(f"the normals' ARAP system of this mesh cannot be factorised ({str(err).strip()}); "
                           "--param jacobians takes any mesh") from None


def normals_deform(V, F, targets, lam: float = 8.0, fixed=None, local_step: str = "minimiser") -> np.ndarray:
    """The mesh (V, F) deformed towards the target vertex normals, as Geometry in Style deforms it.

    V : (n,3) float; F : (m,3) int; targets : (n,3) float (normalised here); lam : λ of the normal
    term (their units); fixed : (n,) bool vertices held; local_step : "minimiser" or "gis".
    Returns (n,3) float64. ``NormalsSolver`` once per mesh when solving many times (it prefactors).
    """
    solver = NormalsSolver(V, F, lam, fixed, local_step)
    with torch.no_grad():
        return solver(torch.as_tensor(np.asarray(targets, dtype=np.float64))).numpy()
