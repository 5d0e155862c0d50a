"""``mideform apply FILE.npz``: Geometry in Style's saved deformations applied in their frame,
checked against numbers from their code on a closed cell; their format's refusals in one line;
and a normals run replayed at its λ, in their units."""
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mideform.cli import main
from mideform.geometry import normalize
from mideform.geometry.normals import NormalsSolver
from mideform.geometry.shapes import icosphere
from mideform.io import load_mesh, write_obj
from mideform.run import deform
from mideform.run.saved_deformation import read_saved_deformation, their_frame

CELLS = json.loads((Path(__file__).parent / "data" / "gis" / "their_cells.json").read_text())
CFG = {"solve_method": "arap", "arap_energy_type": "spokes_and_rims_mine",
       "local_step_procrustes": {"lamb": 8.0, "normalize_target_normals": True}}


def saved(path, V, F, targets, cfg=CFG, **extra):
    np.savez(path, verts=np.asarray(V, np.float32), faces=np.asarray(F, np.int64),
             verts_normals=np.asarray(targets, np.float32), deform_by_csd_cfg=json.dumps(cfg), **extra)
    return path


def test_a_saved_deformation_lands_on_their_codes_mesh(tmp_path, capsys):
    """The tetrahedron of side 2 about the origin is already in their frame; their code's solve,
    re-centred and rescaled, is the file's ``deformed_recenter_rescale``."""
    c = CELLS["tet"]
    path = tmp_path / "tet.npz"
    np.savez(path, verts=np.array(c["V"]), faces=np.array(c["F"]), verts_normals=np.array(c["targets"]),
             deform_by_csd_cfg=json.dumps(CFG))
    assert main(["apply", str(path), "--out", str(tmp_path / "tet.obj")]) == 0  # --strength 1 by default
    assert "strength 1 at λ 8" in capsys.readouterr().out
    V = load_mesh(tmp_path / "tet.obj").V_file
    np.testing.assert_allclose(V, np.array(c["deformed_recenter_rescale"]), atol=1e-12)
    assert main(["apply", str(path), "--out", str(tmp_path / "min.obj"), "--normals-local-step", "minimiser"]) == 0
    assert np.abs(load_mesh(tmp_path / "min.obj").V_file - V).max() > 1e-3
    assert main(["apply", str(path), "--strength", "0", "--out", str(tmp_path / "zero.ply")]) == 0
    src = np.array(c["V"])
    np.testing.assert_allclose(load_mesh(tmp_path / "zero.ply").V_file, src - src.mean(axis=0), atol=1e-12)


def test_their_frame_and_the_files_settings(tmp_path):
    V, F = icosphere(2)
    V = V * [3.0, 1.0, 0.5] + [10.0, -2.0, 4.0]
    path = saved(tmp_path / "s.npz", V, F, 2.0 * V, dict(CFG, local_step_procrustes={"lamb": 3.5}))
    s = read_saved_deformation(path)
    np.testing.assert_allclose(s.V.max(axis=0) + s.V.min(axis=0), 0.0, atol=1e-6)
    assert np.ptp(s.V, axis=0).max() == pytest.approx(2.0)
    np.testing.assert_allclose(their_frame(s.V), s.V, atol=1e-12)  # once there, it stays
    assert s.lam == 3.5 and s.normalise and s.pin_first_vertex


def test_a_saved_deformation_at_another_lambda_and_strengths(tmp_path, capsys):
    V, F = icosphere(3)
    rng = np.random.default_rng(0)
    path = saved(tmp_path / "b.npz", V, F, V + 0.3 * rng.standard_normal(V.shape))
    assert main(["apply", str(path), "--lambda", "2", "--strength", "0.5,1", "--out", str(tmp_path / "b.obj")]) == 0
    out = capsys.readouterr().out
    assert "strength 0.5 at λ 2" in out and "strength 1 at λ 2" in out
    s = read_saved_deformation(path)
    with torch.no_grad():
        X = NormalsSolver(s.V, s.F, 2.0, local_step="gis")(torch.from_numpy(s.targets)).numpy()
    X = (X - X.mean(axis=0)) * np.linalg.norm(np.ptp(s.V, axis=0)) / np.linalg.norm(np.ptp(X, axis=0))
    np.testing.assert_allclose(load_mesh(tmp_path / "b_s1.obj").V_file, X, atol=1e-10)


@pytest.mark.parametrize("case, words", [
    ("jacobians", "holds faces_jacobians"),
    ("energy", "mideform applies only arap with spokes_and_rims_mine"),
    ("missing", "no deform_by_csd_cfg"),
    ("lamb", "local_step_procrustes.lamb"),
    ("truncated", "unreadable as a saved deformation"),
    ("garbage", "unreadable as a saved deformation"),
    ("shapes", "expected (n,3), (m,3), (n,3)"),
])
def test_what_is_not_a_saved_normals_deformation_is_one_line(tmp_path, capsys, case, words):
    V, F = icosphere(1)
    path = tmp_path / "x.npz"
    if case == "jacobians":
        saved(path, V, F, V, faces_jacobians=np.zeros((len(F), 3, 3)))
    elif case == "energy":
        saved(path, V, F, V, dict(CFG, arap_energy_type="spokes_mine"))
    elif case == "missing":
        np.savez(path, verts=V, faces=F, verts_normals=V)
    elif case == "lamb":
        saved(path, V, F, V, dict(CFG, local_step_procrustes={"lamb": "eight"}))
    elif case == "truncated":
        saved(path, V, F, V)
        path.write_bytes(path.read_bytes()[:300])
    elif case == "garbage":
        path.write_bytes(b"not a zip file at all")
    elif case == "shapes":
        saved(path, V, F, V[:-1])
    capsys.readouterr()
    assert main(["apply", str(path), "--out", str(tmp_path / "o.obj")]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o.obj").exists()


def test_a_normals_run_replays_at_its_lambda_in_their_units(tmp_path, capsys):
    """``apply`` solves a normals run at its own λ (Geometry in Style's units, recorded in
    config.json); ``apply RUN --lambda L`` alone means --strength 1."""
    V, F = icosphere(3)
    ball = tmp_path / "ball.obj"
    write_obj(ball, V, F)
    deform(ball, "a cube", "a sphere", tmp_path / "r", preset="tiny", progress=False, figures=False, param="normals",
           normals_local_step="minimiser", normals_lambda=8.0)
    run_file = tmp_path / "r" / "config.json"
    meta = json.loads(run_file.read_text())
    assert meta["units"] == {"normals_lambda": "cot"}
    assert main(["apply", str(tmp_path / "r"), "--strength", "1", "--out", str(tmp_path / "old.obj")]) == 0
    assert "at λ 8" in capsys.readouterr().out
    m = load_mesh(ball)
    V_unit, transform = normalize(m.V)
    P = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)["state"]["parameter"]
    with torch.no_grad():
        by_hand = NormalsSolver(V_unit, m.F, 8.0, local_step="minimiser")(P.double()).numpy()
    np.testing.assert_allclose(load_mesh(tmp_path / "old.obj").V_file, m.to_file_order(transform.invert(by_hand)),
                               atol=1e-5)
    assert main(["apply", str(tmp_path / "r"), "--lambda", "8", "--out", str(tmp_path / "l.obj")]) == 0
    np.testing.assert_allclose(load_mesh(tmp_path / "l.obj").V_file, load_mesh(tmp_path / "old.obj").V_file, atol=1e-9)
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "r"), "--out", str(tmp_path / "none.obj")]) == 2
    assert "give --strength" in capsys.readouterr().err
