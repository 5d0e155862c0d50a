"""Geometry in Style's local step and units in ``geometry.normals``: their rotations and their
global solve on hand-made cells (numbers from their code, ``data/gis/their_cells.json``), a
backward that is finite where theirs is not and equal to theirs where theirs is, λ in their units,
iteration 0 under their step, and a global system that is positive definite on any mesh."""
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mideform.geometry.jacobians import face_areas, gradient_operator
from mideform.geometry.normals import NormalsSolver, source_normals
from mideform.geometry.poisson import PoissonSolver
from mideform.geometry.shapes import cube, icosphere
from mideform.io import load_mesh

DATA = Path(__file__).parent / "data"
CELLS = json.loads((DATA / "gis" / "their_cells.json").read_text())
SHARED = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def _their_step(M_theirs: torch.Tensor) -> torch.Tensor:
    """Their arithmetic, from its description: C = U S Vᵀ (torch's SVD and its backward), rows 0
    and 1 of Vᵀ negated, the determinant fixed by U's last column, the transpose returned:
    U diag(−1, −1, det(U Vᵀ)) Vᵀ. C is their covariance, Σ L e eᵀ + λ a n tᵀ (L < 0 off the diagonal)."""
    U, _, Vh = torch.linalg.svd(M_theirs)
    d = torch.sign(torch.linalg.det(U @ Vh))
    D = torch.diag_embed(torch.stack([-torch.ones_like(d), -torch.ones_like(d), d], -1))
    return U @ D @ Vh


@pytest.mark.parametrize("name", ["hexfan", "tet", "grid2x2"])
def test_the_gis_step_gives_their_rotations(name):
    c = CELLS[name]
    V, F = np.array(c["V"]), np.array(c["F"])
    solver = NormalsSolver(V, F, c["lam"], local_step="gis")
    np.testing.assert_allclose(solver.normals, np.array(c["source_normals"]), atol=1e-14)
    R = solver.rotations(torch.tensor(c["targets"], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(R, np.array(c["rotations"]), atol=1e-12)
    mine = NormalsSolver(V, F, c["lam"], local_step="minimiser").rotations(torch.tensor(c["targets"])).numpy()
    assert np.abs(mine - R).max() > 1e-2  # the minimiser is another step


def test_their_rotations_solved_on_a_closed_cell_give_their_mesh():
    """On a closed mesh the global systems agree; on an open one theirs carries half the weight on
    the boundary's right-hand side (docs/method.md), so only the closed cell is compared."""
    c = CELLS["tet"]
    solver = NormalsSolver(np.array(c["V"]), np.array(c["F"]), c["lam"], local_step="gis")
    X = solver.vertices_from_rotations(torch.tensor(c["rotations"], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(X - X.mean(axis=0), np.array(c["deformed_recenter_only"]), atol=1e-12)


def test_lambda_is_in_their_units():
    """The edge weights are cot α + cot β, twice libigl's cotmatrix (their L = −2·cotmatrix), so
    λ 8 here is their λ 8; the minimiser at λ 2x is libigl's weights at λ x."""
    import igl

    V, F = icosphere(2)
    solver = NormalsSolver(V, F, 8.0)
    C = igl.cotmatrix(V, F).tocsr()
    np.testing.assert_allclose(solver.w, 2.0 * np.asarray(C[solver.j, solver.k]).ravel(), rtol=1e-10)
    rng = np.random.default_rng(0)
    t = torch.from_numpy(source_normals(V, F) + 0.4 * rng.standard_normal((len(V), 3)))
    R16 = NormalsSolver(V, F, 16.0, local_step="minimiser").rotations(t).numpy()
    # the same step in libigl's weights at λ 8, by hand: Σ ½(cot α + cot β) e eᵀ + 8 a t nᵀ
    half = 0.5 * solver.w
    cov = np.zeros((len(V), 3, 3))
    np.add.at(cov, solver.owner, half[:, None, None] * solver.edges[:, :, None] * solver.edges[:, None, :])
    area = np.asarray(igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal())
    tt = torch.nn.functional.normalize(t, dim=-1).numpy()
    M = cov + 8.0 * area[:, None, None] * tt[:, :, None] * solver.normals[:, None, :]
    U, _, Vh = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vh))
    R8 = U @ np.diag([1.0, 1.0, 0.0])[None] @ Vh + d[:, None, None] * (U[:, :, 2:] @ Vh[:, 2:, :])
    np.testing.assert_allclose(R16, R8, atol=1e-10)


def test_the_gis_backward_is_finite_and_equals_theirs_where_theirs_is():
    V, F = cube(3)
    solver = NormalsSolver(V, F, 8.0, local_step="gis")
    n = len(V)
    cov, an = solver._cov, solver._an  # Σ w e eᵀ and λ a n, their step's constant parts

    def theirs(t):
        t = torch.nn.functional.normalize(t, dim=-1)
        return _their_step(-(cov - an[:, :, None] * t[:, None, :]))  # their covariance is minus mideform's M

    G = torch.randn(n, 3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    # at the source's own normals: their SVD backward meets repeated singular values
    t0 = torch.from_numpy(solver.normals).clone().requires_grad_(True)
    (theirs(t0) * G).sum().backward()
    bad = ~torch.isfinite(t0.grad).all(dim=1)
    assert bad.sum() > 0
    t1 = torch.from_numpy(solver.normals).clone().requires_grad_(True)
    (solver.rotations(t1) * G).sum().backward()
    assert torch.isfinite(t1.grad).all()
    # off them, where theirs is finite, the two gradients are one
    g = torch.Generator().manual_seed(1)
    t = (torch.from_numpy(solver.normals) + 0.3 * torch.randn(n, 3, dtype=torch.float64, generator=g))
    a, b = t.clone().requires_grad_(True), t.clone().requires_grad_(True)
    torch.testing.assert_close(solver.rotations(a), theirs(b), atol=1e-12, rtol=0)
    (solver.rotations(a) * G).sum().backward()
    (theirs(b) * G).sum().backward()
    fine = torch.isfinite(b.grad).all(dim=1)
    assert fine.sum() > 0.9 * n
    torch.testing.assert_close(a.grad[fine], b.grad[fine], atol=1e-8, rtol=1e-6)
    sub = torch.randn(6, 3, dtype=torch.float64, generator=g)

    def some(x):
        tt = t.clone()
        tt[:6] = x
        return solver.rotations(tt)[:6]

    assert torch.autograd.gradcheck(some, (t[:6].clone() + 0.01 * sub).requires_grad_(True), eps=1e-6, atol=1e-5)


def test_the_gis_step_at_the_sources_own_normals_is_their_iteration_0():
    """t = n: M = Σ w e eᵀ − λ a n nᵀ. On a cube and a sphere at their λ 8 that is the identity; from
    about twice it on, the normal term outweighs the cell and every vertex makes a half turn, so
    with their step iteration 0 is the source only below that λ (the minimiser's is at every λ)."""
    for V, F in (cube(3), icosphere(3)):
        for lam, turned in ((2.0, 0), (8.0, 0), (32.0, len(V))):
            solver = NormalsSolver(V, F, lam, local_step="gis")
            R = solver.rotations(torch.from_numpy(solver.normals)).numpy()
            assert (np.abs(R - np.eye(3)).max(axis=(1, 2)) > 1e-9).sum() == turned
            if turned:  # a half turn: R = 2 u uᵀ − I, trace −1
                np.testing.assert_allclose(np.trace(R, axis1=1, axis2=2), -1.0, atol=1e-9)
            X = solver(torch.from_numpy(solver.normals)).numpy()
            assert (np.abs(X - V).max() > 1e-6) == bool(turned)
            mine = NormalsSolver(V, F, lam, local_step="minimiser")
            np.testing.assert_allclose(mine(torch.from_numpy(mine.normals)).numpy(), V, atol=1e-10)


def _jittered_grid():
    return load_mesh(DATA / "mesh" / "good" / "jittered_grid.obj")


def test_the_global_system_is_positive_definite_on_an_open_mesh_with_obtuse_triangles():
    """A jittered 6×6 grid: its cells' incidence matrix with cot weights is indefinite (the solver
    before Gᵀ M G failed to factor it, as on a downloaded bunny); the Jacobians take it, so must the normals."""
    m = _jittered_grid()
    V, F = m.V, m.F
    G = gradient_operator(V, F)
    weights = np.tile(face_areas(V, F), 3)
    L = (G.T @ (weights[:, None] * G.toarray()))
    assert np.linalg.eigvalsh(L).min() > -1e-12  # Gᵀ M G: positive semi-definite
    PoissonSolver(V, F)  # the Jacobians' system takes it
    for step in ("minimiser", "gis"):
        solver = NormalsSolver(V, F, 8.0, local_step=step)
        X = solver(torch.from_numpy(source_normals(V, F))).numpy()
        assert np.isfinite(X).all()
        R = torch.from_numpy(np.repeat(np.eye(3)[None], len(V), axis=0))
        np.testing.assert_allclose(solver.vertices_from_rotations(R).numpy(), V, atol=1e-12)
    np.testing.assert_allclose(NormalsSolver(V, F, 8.0, local_step="minimiser")(
        torch.from_numpy(source_normals(V, F))).numpy(), V, atol=1e-12)  # clamped weights: the identity


def test_slivers_holes_and_zero_area_faces_solve():
    V, F = icosphere(2)
    F = F[V[F].mean(axis=1)[:, 2] < 0.7]  # a hole
    V = V.copy()
    a, b, c = F[0]
    V[c] = 0.5 * (V[a] + V[b]) + 1e-9 * (V[c] - V[a])  # a sliver
    V2 = np.vstack([V, [[5, 5, 5], [6, 5, 5], [7, 5, 5]]])  # a zero-area face of three vertices in a line
    F2 = np.vstack([F, [[len(V), len(V) + 1, len(V) + 2]]])
    for step in ("minimiser", "gis"):
        solver = NormalsSolver(V2, F2, 8.0, local_step=step)
        t = torch.from_numpy(source_normals(V2, F2)) + 0.2
        assert np.isfinite(solver(t).numpy()).all()


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/meshes is not here (test meshes of unknown licence)")
@pytest.mark.parametrize("name", sorted(p.name for p in SHARED.glob("*.obj")) if SHARED.is_dir() else [])
def test_the_normals_take_every_shared_mesh(name):
    m = load_mesh(SHARED / name)
    rng = np.random.default_rng(0)
    for step in ("minimiser", "gis"):
        solver = NormalsSolver(m.V, m.F, 8.0, local_step=step)
        t = torch.from_numpy(solver.normals + 0.2 * rng.standard_normal(solver.normals.shape))
        assert np.isfinite(solver(t).numpy()).all()
