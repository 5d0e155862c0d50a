"""--param normals in a run: the identity at iteration 0, strengths along R^s, a region's outside
held, symmetry, the intersection search on a fold, and ``apply --lambda``."""
import json

import numpy as np
import pytest
import torch
from conftest import interrupt_at

from mideform.cli import main
from mideform.geometry.backoff import back_off
from mideform.geometry.intersections import intersecting_pairs
from mideform.geometry.source_crossings import find_intersections, source_crossings
from mideform.geometry.normals import NormalsSolver, source_normals
from mideform.geometry.shapes import cube, icosphere
from mideform.io import load_mesh, write_obj
from mideform.parameterization.constraints import Constraints
from mideform.parameterization.parameterization import build_parameterization
from mideform.run import apply_run, deform

TINY = dict(preset="tiny", progress=False, figures=False, param="normals")


@pytest.fixture
def ball(tmp_path):
    V, F = icosphere(3)
    path = tmp_path / "ball.obj"
    write_obj(path, V * 2.0 + [5.0, 0, 0], F)
    return path


def _tilted(field, amount=0.3, seed=0):
    """The field's parameter moved off the source normals by random amounts."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        field.parameter.add_(amount * torch.randn(field.parameter.shape, generator=g))
    return field


def test_iteration_0_is_the_source_with_the_minimiser_and_strengths_run_along_the_rotations():
    V, F = icosphere(3)
    field = build_parameterization("normals", V, F, normals_local_step="minimiser")
    np.testing.assert_allclose(field.parameter.detach().numpy(), source_normals(V, F), atol=1e-7)
    assert np.abs(field.vertices().detach().numpy() - V).max() < 1e-6
    _tilted(field)
    V1 = field.vertices().detach().double().numpy()
    assert np.abs(V1 - V).max() > 1e-2
    np.testing.assert_allclose(field.vertices_at(field.parameter, 1.0), V1, atol=1e-6)  # s = 1: the run's own mesh
    np.testing.assert_array_equal(field.vertices_at(field.parameter, 0.0), V)  # s = 0: the source exactly
    zero = field.vertices_at(field.parameter, np.zeros(len(V)))  # per vertex: identity rotations, solved
    np.testing.assert_allclose(zero, V, atol=1e-12)
    # s per vertex: R_i^s = exp(s log R_i), so halving the angle of every rotation is s = 0.5 everywhere
    R = field.rotations(field.parameter)
    half = field.vertices_at(field.parameter, np.full(len(V), 0.5))
    np.testing.assert_allclose(half, field.vertices_at(field.parameter, 0.5), atol=1e-12)
    from scipy.spatial.transform import Rotation
    R_half = Rotation.from_rotvec(0.5 * Rotation.from_matrix(R).as_rotvec()).as_matrix()
    expected = field.solver.vertices_from_rotations(torch.from_numpy(R_half)).numpy()
    np.testing.assert_allclose(half, expected, atol=1e-12)


def test_the_gradient_reaches_the_normals_and_the_regulariser_sees_the_solved_mesh():
    V, F = icosphere(2)
    field = _tilted(build_parameterization("normals", V, F, normals_local_step="minimiser"), 0.2)
    Vt = field.vertices()
    w = torch.randn_like(Vt)
    (Vt * w).sum().backward()
    g = field.parameter.grad
    assert torch.isfinite(g).all() and g.abs().max() > 0
    # the gradient agrees with finite differences of the float64 solve along a random direction
    d = torch.randn_like(field.parameter) * 1e-3
    f = lambda P: float((torch.from_numpy(field.vertices_at(P, 1.0)) * w.double()).sum())
    fd = (f(field.parameter + d) - f(field.parameter - d)) / 2
    assert float((g * d).sum()) == pytest.approx(fd, rel=2e-2)
    J = field.jacobians(Vt.detach())
    assert J.shape == (len(F), 3, 3)
    J0 = field.jacobians(torch.from_numpy(V).float())
    torch.testing.assert_close(J0, field.source_jacobians, atol=1e-5, rtol=1e-5)


def test_held_vertices_and_mirrored_normals():
    V, F = icosphere(3)
    fixed = V[:, 1] < 0
    free = ~fixed[F].all(axis=1)
    from mideform.geometry.symmetry import mirror_pairs, reflection
    pair = mirror_pairs(V, "x")
    cons = Constraints(fixed, free, pair, reflection("x"))
    field = _tilted(build_parameterization("normals", V, F, cons))
    X = field.vertices().detach().numpy()
    assert np.abs(X[fixed] - V[fixed]).max() < 1e-6  # the held half stays
    assert np.abs(X[~fixed] - V[~fixed]).max() > 1e-3  # the rest moved
    mirrored = X[pair] * [-1, 1, 1]
    assert np.abs(mirrored - X).max() < 1e-5  # mirror-symmetric about x = 0


def test_a_fold_is_moved_back_along_the_rotations_where_it_crosses():
    """A bar bent upwards by its target normals until its end enters a block above it."""
    BV, BF = cube(3, size=1.0)
    BV = BV * [4, 0.3, 0.3]
    DV, DF = cube(2, size=1.0)
    V0, F = np.vstack([BV, DV * 0.6 + [1.2, 0.55, 0]]), np.vstack([BF, DF + len(BV)])
    field = build_parameterization("normals", V0, F, normals_lambda=16.0, normals_local_step="minimiser")
    n = source_normals(V0, F)
    th = 2.0 * np.clip((V0[:, 0] + 0.5) / 1.5, 0, 1) * (np.arange(len(V0)) < len(BV))  # bend from x = -0.5 on
    c, s = np.cos(th), np.sin(th)
    P = torch.from_numpy(np.stack([c * n[:, 0] - s * n[:, 1], s * n[:, 0] + c * n[:, 1], n[:, 2]], 1)).float()
    source = intersecting_pairs(V0, F)
    assert len(source) == 0
    assert find_intersections(field.vertices_at(P, 1.0), F, source_crossings(V0, F, source)).new_count == 1  # the bent end enters the block
    found = back_off(lambda u: field.vertices_at(P, u), F, V0, field.strength_domain)
    assert found.mode == "local"
    assert len(intersecting_pairs(found.V, F)) == 0
    s_v = found.strength
    far = V0[:, 0] < -1.5  # the bar's other end, away from the crossing
    assert np.all(s_v[far] == 1.0) and s_v.min() < 1.0
    np.testing.assert_allclose(found.V, field.vertices_at(P, s_v), atol=0)  # the mesh returned is the one solved


def test_a_region_holds_its_outside_in_a_normals_run(tmp_path, ball):
    s = deform(ball, "a cube", "a sphere", tmp_path / "r", region="box:-100,0,-100,100,100,100", **TINY)
    src = load_mesh(ball).V_file
    d = np.linalg.norm(load_mesh(tmp_path / "r" / "result.obj").V_file - src, axis=1)
    F = load_mesh(ball).F_file
    inside_faces = (src[F][:, :, 1] >= 0).all(axis=1)
    outside = np.ones(len(src), bool)
    outside[F[inside_faces].ravel()] = False
    outside[F[~inside_faces].ravel()] = True
    assert d[outside].max() < 1e-6 * 4
    assert d[~outside].max() > 1e-4
    assert s["parameterization"] == {"kind": "normals", "lambda": 8.0, "lambda_units": "cot", "local_step": "gis",
                                     "centring": "centroid"}


def test_apply_at_the_runs_own_lambda_writes_its_result_and_another_lambda_another_mesh(tmp_path, ball, capsys):
    deform(ball, "a cube", "a sphere", tmp_path / "r", normals_lambda=8.0, **TINY)
    res = load_mesh(tmp_path / "r" / "result.obj").V_file
    src = load_mesh(ball).V_file
    assert np.abs(res - src).max() > 1e-4
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "r"), "--strength", "1", "--lambda", "8", "--out", str(tmp_path / "a.obj")]) == 0
    assert "at λ 8" in capsys.readouterr().out
    np.testing.assert_allclose(load_mesh(tmp_path / "a.obj").V_file, res, atol=1e-5)
    out = apply_run(tmp_path / "r", [0.0, 1.0], tmp_path / "b.obj", figures=False, lam=4.0)
    assert out["parameterization"] == {"kind": "normals", "lambda": 4.0, "lambda_units": "cot", "local_step": "gis",
                                       "centring": "centroid"}
    at0, at4 = (load_mesh(p).V_file for p in out["outputs"])
    np.testing.assert_allclose(at0, src, atol=1e-9)
    assert np.abs(at4 - res).max() > 1e-5  # λ 4 follows the normals less: another mesh
    # the normals solved again at λ 4 by hand give the same mesh
    from mideform.geometry import normalize
    m = load_mesh(ball)
    V_unit, transform = normalize(m.V)
    P = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)["state"]["parameter"]
    with torch.no_grad():
        by_hand = NormalsSolver(V_unit, m.F, 4.0, local_step="gis")(P.double()).numpy()
    np.testing.assert_allclose(at4, m.to_file_order(transform.invert(by_hand)), atol=1e-5)


def test_lambda_on_a_jacobian_run_or_a_bad_lambda_is_one_line(tmp_path, ball, capsys):
    deform(ball, "a cube", None, tmp_path / "j", preset="tiny", progress=False, figures=False)
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "j"), "--strength", "1", "--lambda", "2", "--out", str(tmp_path / "x.obj")]) == 2
    err = capsys.readouterr().err.strip()
    assert "only a --param normals run has a λ" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x.obj").exists()
    deform(ball, "a cube", None, tmp_path / "n", **TINY)
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "n"), "--strength", "1", "--lambda", "-1", "--out", str(tmp_path / "y.obj")]) == 2
    assert "finite weight >= 0" in capsys.readouterr().err
    summary = json.loads((tmp_path / "n" / "summary.json").read_text())
    assert summary["parameterization"]["kind"] == "normals"


def test_deterministic_normals_runs_repeat_and_a_resumed_run_finishes_as_one(tmp_path, ball, monkeypatch):
    """--deterministic in two processes (it sets Dr.Jit's threads for the rest of a process, so not
    in this one), then Ctrl-C and --resume against the run straight through."""
    import subprocess
    import sys

    for name in ("a", "b"):
        subprocess.run([sys.executable, "-m", "mideform.cli", "deform", str(ball), "--prompt", "a cube", "--preset", "tiny",
                        "--param", "normals", "--deterministic", "--out", str(tmp_path / name), "--no-images", "--quiet"],
                       check=True, capture_output=True)
    assert (tmp_path / "a" / "result.obj").read_bytes() == (tmp_path / "b" / "result.obj").read_bytes()
    straight = deform(ball, "a cube", "a sphere", tmp_path / "s", **TINY)
    resume_normally = interrupt_at(monkeypatch, 3)
    with pytest.raises(KeyboardInterrupt):
        deform(ball, "a cube", "a sphere", tmp_path / "c", **TINY)
    resume_normally()
    c = deform(ball, "a cube", "a sphere", tmp_path / "c", resume=True, **TINY)
    assert c["iterations_done"] == straight["iterations_done"]
    diff = np.abs(load_mesh(tmp_path / "c" / "result.obj").V_file - load_mesh(tmp_path / "s" / "result.obj").V_file)
    assert diff.max() < 1e-5  # Mitsuba's parallel gradient sums: float32 rounding, as test_run's resume
