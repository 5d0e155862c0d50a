"""geometry.normals: Geometry in Style's local rotation step and global ARAP solve, on hand cases,
invariants (the source's own normals are the identity at every λ), derivatives by finite
differences, a stable backward where singular values repeat, and the solve against a direct one."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from mideform.geometry.normals import NormalsSolver, normals_deform, source_normals, special_procrustes
from mideform.geometry.shapes import cube, icosphere


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _random_rotations(rng, k):
    q = rng.standard_normal((k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


@pytest.mark.parametrize("lam", [2.0, 8.0, 32.0])
def test_the_sources_own_normals_give_the_source(lam):
    for V, F in (icosphere(3), cube(3)):
        np.testing.assert_allclose(normals_deform(V, F, source_normals(V, F), lam), V, atol=1e-10)


def test_identity_rotations_give_the_source_and_parts_turn_as_one_object():
    V1, F1 = icosphere(2)
    V = np.vstack([V1, V1 + [3.0, 0, 0]])  # two spheres: one pin each (vertex 0 alone would leave one free)
    F = np.vstack([F1, F1 + len(V1)])
    solver = NormalsSolver(V, F)
    assert solver.parts_move_together
    I = torch.eye(3, dtype=torch.float64).expand(len(V), 3, 3)
    np.testing.assert_allclose(solver.vertices_from_rotations(I).numpy(), V, atol=1e-10)
    Q = _rotation([0, 0, 1], 0.3)
    X = solver.vertices_from_rotations(torch.from_numpy(np.tile(Q, (len(V), 1, 1)))).numpy()  # one rotation everywhere
    c = V.mean(0)  # the whole object turned about its centroid, the gap between the spheres included
    np.testing.assert_allclose(X, c + (V - c) @ Q.T, atol=1e-9)


def test_special_procrustes_is_the_rotation_factor_with_determinant_plus_one():
    rng = np.random.default_rng(0)
    R_true = _random_rotations(rng, 5)
    A = rng.standard_normal((5, 3, 3))
    P = A @ A.transpose(0, 2, 1) + 0.5 * np.eye(3)  # symmetric positive definite
    R = special_procrustes(torch.from_numpy(R_true @ P)).numpy()
    np.testing.assert_allclose(R, R_true, atol=1e-10)
    reflection = np.diag([1.0, 1.0, -1.0]) @ P[0]  # det < 0: the nearest rotation, not the reflection
    Rr = special_procrustes(torch.from_numpy(reflection)[None]).numpy()[0]
    assert np.linalg.det(Rr) == pytest.approx(1.0)
    best = max(np.trace(Q.T @ reflection) for Q in _random_rotations(rng, 2000))
    assert np.trace(Rr.T @ reflection) >= best - 1e-9


def test_the_local_step_minimises_its_energy():
    """At one vertex of a sphere with a target tipped by 0.4 rad, the energy Σ w‖R e − e‖² + λa‖R n − t‖²
    at the returned R is no larger than at 1,000 random rotations, nor at rotations near it."""
    V, F = icosphere(2)
    solver = NormalsSolver(V, F, lam=8.0)
    n = source_normals(V, F)
    i = 7
    t = n.copy()
    t[i] = _rotation([1, 0, 0], 0.4) @ n[i]
    R = solver.rotations(torch.from_numpy(t)).numpy()[i]
    mine = solver.owner == i
    e, w = solver.edges[mine], solver.w[mine]
    a = float(solver._an[i].norm() / 8.0)  # λ a_i n_i, n_i of unit length

    def energy(Q):
        return float((w * ((e @ Q.T - e) ** 2).sum(1)).sum() + 8.0 * a * ((Q @ n[i] - t[i]) ** 2).sum())

    rng = np.random.default_rng(2)
    assert all(energy(R) <= energy(Q) + 1e-12 for Q in _random_rotations(rng, 1000))
    for axis in np.eye(3):
        for angle in (-1e-3, 1e-3):
            assert energy(R) <= energy(_rotation(axis, angle) @ R) + 1e-12
    assert abs(np.linalg.det(R) - 1) < 1e-12 and not np.allclose(R, np.eye(3))


def test_gradients_match_finite_differences_in_float64():
    rng = np.random.default_rng(3)
    M = torch.from_numpy(rng.standard_normal((4, 3, 3))).requires_grad_(True)
    assert torch.autograd.gradcheck(special_procrustes, (M,), eps=1e-6, atol=1e-6)
    V, F = icosphere(1)
    solver = NormalsSolver(V, F, lam=8.0)
    t = torch.from_numpy(source_normals(V, F) + 0.2 * rng.standard_normal((len(V), 3))).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: solver(x)[:6], (t,), eps=1e-6, atol=1e-6)


def test_the_backward_is_finite_where_singular_values_repeat():
    """At the start (targets = the source's normals) symmetric fans have repeated singular values; the
    SVD's own backward is NaN there, the polar factor's is not."""
    for V, F in (cube(3), icosphere(3)):
        solver = NormalsSolver(V, F, lam=8.0)
        t = torch.from_numpy(source_normals(V, F)).requires_grad_(True)
        X = solver(t)
        (X * torch.from_numpy(np.random.default_rng(4).standard_normal(X.shape))).sum().backward()
        assert torch.isfinite(t.grad).all()


def test_the_global_solve_equals_a_direct_sparse_solve():
    V, F = icosphere(2)
    solver = NormalsSolver(V, F)
    R = torch.from_numpy(_random_rotations(np.random.default_rng(5), len(V)))
    X = solver.vertices_from_rotations(R).numpy()
    # the same energy assembled by hand: Σ w ‖(v_k − v_j) − R_owner e_jk‖², vertex 0 pinned, then re-centred
    E = len(solver.w)
    D = sp.csr_matrix((np.r_[np.ones(E), -np.ones(E)], (np.r_[solver.k, solver.j], np.r_[np.arange(E), np.arange(E)])),
                      shape=(len(V), E))
    L = (D @ sp.diags(solver.w) @ D.T).tocsc()
    r = np.einsum("eab,eb->ea", R.numpy()[solver.owner], solver.edges)
    b = D @ (solver.w[:, None] * r)
    free = np.arange(1, len(V))
    Y = np.tile(V[0], (len(V), 1))
    Y[free] = spla.spsolve(L[free][:, free], b[free] - L[free][:, [0]] @ V[[0]])
    Y += V.mean(0) - Y.mean(0)
    np.testing.assert_allclose(X, Y, atol=1e-9)


def test_fixed_vertices_stay_and_the_rest_moves():
    V, F = icosphere(2)
    fixed = V[:, 1] < 0
    t = source_normals(V, F)
    t[~fixed] = t[~fixed] @ _rotation([0, 0, 1], 0.5).T
    X = normals_deform(V, F, t, lam=8.0, fixed=fixed)
    np.testing.assert_array_equal(X[fixed], V[fixed])
    assert np.abs(X[~fixed] - V[~fixed]).max() > 1e-2


def test_bad_lambda_is_refused():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="lam"):
        NormalsSolver(V, F, lam=-1.0)


def test_a_flat_hexagon_fans_rotation_has_its_closed_form():
    """The centre of a regular hexagon fan in the xy plane: its cell's covariance is c·diag(1, 1, 0)
    (six-fold symmetry), n = z, and a target tipped by θ about x gives M = c·diag(1,1,0) + λa·t zᵀ,
    whose rotation factor turns about x by φ = atan2(λa sin θ, c + λa cos θ)."""
    ring = np.array([[np.cos(k * np.pi / 3), np.sin(k * np.pi / 3), 0.0] for k in range(6)])
    V = np.vstack([[0.0, 0.0, 0.0], ring])
    F = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    lam, theta = 8.0, 0.7
    solver = NormalsSolver(V, F, lam=lam)
    np.testing.assert_allclose(source_normals(V, F)[0], [0, 0, 1], atol=1e-12)
    cov = solver._cov[0].numpy()
    c = cov[0, 0]
    np.testing.assert_allclose(cov, c * np.diag([1.0, 1.0, 0.0]), atol=1e-12)
    b = float(solver._an[0].norm())  # λ a_0
    t = source_normals(V, F).copy()
    t[0] = [0.0, -np.sin(theta), np.cos(theta)]  # z turned by θ about x
    R = solver.rotations(torch.from_numpy(t)).numpy()[0]
    phi = np.arctan2(b * np.sin(theta), c + b * np.cos(theta))
    np.testing.assert_allclose(R, _rotation([1, 0, 0], phi), atol=1e-12)
    assert 0 < phi < theta  # part of the way: the edges hold back


def test_the_normals_settings_offer_every_local_step():
    """--normals-local-step's choices (declared without importing this module) are its LOCAL_STEPS."""
    from mideform.config import DeformConfig
    from mideform.geometry.normals import LOCAL_STEPS

    assert set(DeformConfig.__dataclass_fields__["normals_local_step"].metadata["choices"]) == set(LOCAL_STEPS)
