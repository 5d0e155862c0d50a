"""Remeshing during a run (--remesh): the remesher and its map, the rebase, and what a run writes."""
import dataclasses
import json

import numpy as np
import pytest
import torch

from mideform import deform
from mideform.cli import main
from mideform.config import ConfigError, DeformConfig
from mideform.geometry import remesh  # the public name (its module is isotropic_remeshing)
from mideform.geometry.isotropic_remeshing import RemeshError
from mideform.geometry.shapes import icosphere
from mideform.geometry.strength_domain import PER_FACE, PER_VERTEX
from mideform.io import load_mesh, write_obj
from mideform.options import schedule
from mideform.run.apply import apply_run
from mideform.run.rebase import moved_state
from conftest import interrupt_at

TINY = dict(preset="tiny", progress=False, figures=False)
TOP = "box:-2,0.3,-2,2,2,2"  # the top of a unit sphere


@pytest.fixture
def deterministic():
    """``--deterministic`` in this process (Dr.Jit on one thread, torch's deterministic algorithms),
    undone afterwards: Mitsuba's own parallel work (writing a bitmap) waits forever on one thread."""
    import drjit as dr

    threads = dr.thread_count()
    yield dict(deterministic=True)
    dr.set_thread_count(threads)
    torch.use_deterministic_algorithms(False)


def test_the_map_gives_each_new_vertex_its_point_on_the_input():
    V, F = icosphere(3)
    U, G, found = remesh(V, F, 0.1)
    P = (found.bary[:, :, None] * V[F[found.face]]).sum(axis=1)
    assert len(U) != len(V) and np.abs(P - U).max() < 1e-9  # projected onto the input: exact
    assert np.allclose(found.bary.sum(axis=1), 1) and (found.bary >= 0).all()
    assert (found.parent >= 0).all()
    centroids = U[G].mean(axis=1)
    # each parent is the input face nearest the new face's centroid (the sphere's faces are small)
    assert np.linalg.norm(centroids - V[F[found.parent]].mean(axis=1), axis=1).max() < 0.2


def test_a_region_remesh_keeps_the_outside_and_its_order():
    V, F = icosphere(3)
    inside = V[:, 1] > 0.3
    U, G, found = remesh(V, F, 0.05, inside)
    outside = ~inside[F].all(axis=1)
    kept = found.kept_vertices
    assert np.array_equal(U[:len(kept)], V[kept])  # every vertex not strictly inside, bit for bit, in order
    renumber = np.full(len(V), -1)
    renumber[kept] = np.arange(len(kept))
    assert np.array_equal(G[:outside.sum()], renumber[F[outside]])  # the outside faces first, in order
    assert found.kept.sum() == outside.sum() and np.array_equal(found.parent[:outside.sum()], np.flatnonzero(outside))
    assert len(G) > len(F)  # the inside did change (shorter edges)


def test_a_non_manifold_mesh_is_refused_in_one_line(tmp_path, capsys):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0.0]])
    F = np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]])  # three faces on one edge
    with pytest.raises(RemeshError, match="not manifold"):
        remesh(V, F, 0.5)
    path = tmp_path / "fin.obj"
    write_obj(path, V, F)
    code = main(["deform", str(path), "--prompt", "a cube", "--preset", "tiny", "--remesh", "2",
                 "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "not manifold" in err[0]
    assert not (tmp_path / "run").exists()  # refused before any output


def test_the_length_schedule_is_radmeshs():
    s = schedule("1.7>1.3:10; 1.3>1:5")
    # their parser's ramp, remesh k = optim_i // 100 from 1 (the schedule's step k − 1): 1.7 at the
    # first, 1.3 at the tenth and eleventh, 1.0 from the fifteenth on; their remesh 0 extrapolates
    got = [s(k - 1) for k in range(1, 18)]
    assert s(-1) == pytest.approx(1.7 + 0.4 / 9)
    assert got[0] == 1.7 and got[9] == pytest.approx(1.3) and got[10] == 1.3 and got[14] == 1.0 and got[16] == 1.0
    assert got[1] == pytest.approx(1.7 - 0.4 / 9)
    with pytest.raises(ConfigError, match="remesh-length"):
        DeformConfig(remesh_length="1.7>x").validate()
    with pytest.raises(ConfigError, match="factors > 0"):
        DeformConfig(remesh_length="1>0:3").validate()


def test_symmetry_is_refused_with_remesh():
    with pytest.raises(ConfigError, match="symmetry"):
        DeformConfig(remesh=10, symmetry="x").validate()


def test_adams_moments_move_with_the_map_and_keep_the_step():
    V, F = icosphere(2)
    U, G, found = remesh(V, F, 0.2)
    vertex = torch.nn.Parameter(torch.zeros(len(V), 3))
    opt = torch.optim.Adam([vertex])
    vertex.grad = torch.from_numpy(V).float()  # a moment that is the position itself
    opt.step()
    new = torch.nn.Parameter(torch.zeros(len(U), 3))
    state = moved_state(opt.state_dict(), found, F, PER_VERTEX, new)
    m = state["state"][0]["exp_avg"].numpy()
    assert np.allclose(m, 0.1 * U, atol=1e-6)  # (1 − β₁)·g, interpolated at each new vertex: 0.1·its position
    assert float(state["state"][0]["step"]) == 1.0
    face = torch.nn.Parameter(torch.zeros(len(F), 3, 3))
    opt = torch.optim.Adam([face])
    face.grad = torch.arange(len(F), dtype=torch.float32)[:, None, None].expand(-1, 3, 3).clone()
    opt.step()
    state = moved_state(opt.state_dict(), found, F, PER_FACE, torch.zeros(len(G), 3, 3))
    assert np.allclose(state["state"][0]["exp_avg"].numpy()[:, 0, 0], 0.1 * found.parent)


def _run(path, out, **settings):
    return deform(path, "a cube", out=out, **dict(TINY, **settings))


def test_the_outside_of_a_region_is_unchanged_after_several_remeshes(tmp_path, sphere_obj):
    s = _run(sphere_obj, tmp_path / "run", iters=8, remesh=2, remesh_length="0.6", region=TOP)
    assert sum(seg["remeshed"] for seg in s["segments"]) >= 3 and s["segments"][-1]["final"]
    src, res = load_mesh(sphere_obj), load_mesh(tmp_path / "run" / "result.obj")
    outside = ~(src.V[:, 1] >= 0.3)[src.F].all(axis=1)
    assert len(res.F) != len(src.F)  # the region was remeshed
    # the outside's triangles, corner by corner, bit for bit and in the source's order
    assert np.array_equal(res.V[res.F[:outside.sum()]], src.V[src.F[outside]])


def test_a_remesh_that_keeps_the_length_leaves_the_guidance_term_within_noise(tmp_path, deterministic):
    """α = 0 and the same views each iteration: remeshing a uniform sphere at its own edge length
    every other iteration changes the CLIP term less than the render's own pixel noise does."""
    from mideform.config import resolve_config
    from mideform.geometry import normalize
    from mideform.guidance.guidance import Clock
    from mideform.optimize.views import iteration_views
    from mideform.run.assemble import assemble, prepare_guidance

    V, F = icosphere(3)
    settings = dict(iters=10, alpha=0.0, **deterministic)
    logs = []
    for name, extra in (("plain", {}), ("remeshed", dict(remesh=2, remesh_length="1"))):
        summary = deform((V, F), "a cube", out=tmp_path / name, **TINY, **settings, **extra)
        logs.append(np.array([json.loads(line)["clip"] for line in open(tmp_path / name / "log.jsonl")]))
    assert summary["segments"] and all(seg["remeshed"] for seg in summary["segments"])
    # the noise: the same mesh and cameras, other pixel samples
    cfg = resolve_config("tiny", None, prompt="a cube", alpha=0.0)
    d = assemble(normalize(V)[0], F, cfg, prepare_guidance(cfg, "cpu"), device="cpu")
    spread = []
    for t in range(3):
        views = iteration_views(cfg, t, 1.0, 1.0)
        with torch.no_grad():
            spread.append(np.std([float(d.losses(d.vertices(), dataclasses.replace(
                views, seeds=tuple(s + 1000 * k for s in views.seeds)), Clock())["clip"]) for k in range(8)]))
    assert np.abs(logs[0] - logs[1]).max() < 3 * max(spread)


def test_resume_after_a_remesh_equals_the_run_uninterrupted(tmp_path, sphere_obj, monkeypatch, deterministic):
    kw = dict(iters=7, remesh=2, remesh_length="0.7", region="box:-2,0,-2,2,2,2", **deterministic)
    _run(sphere_obj, tmp_path / "straight", **kw)
    resume_normally = interrupt_at(monkeypatch, 5)
    with pytest.raises(KeyboardInterrupt):
        _run(sphere_obj, tmp_path / "cut", **kw)
    resume_normally()
    s = _run(sphere_obj, tmp_path / "cut", resume=True, **kw)
    assert s["iterations_done"] == 7 and len(s["segments"]) == 4
    for name in ("result.obj", "best_total.obj", "snapshots/iter_00006.obj"):
        assert (tmp_path / "cut" / name).read_bytes() == (tmp_path / "straight" / name).read_bytes(), name


@pytest.mark.parametrize("param", ["jacobians", "normals"])
def test_apply_goes_from_the_last_rest_to_the_result(tmp_path, sphere_obj, param):
    import igl

    _run(sphere_obj, tmp_path / "run", iters=5, remesh=2, remesh_length="0.8", param=param)
    written = apply_run(tmp_path / "run", [0, 1], tmp_path / "out" / "result.obj", figures=False)
    at0, at1 = (load_mesh(p) for p in written["outputs"])
    result = load_mesh(tmp_path / "run" / "result.obj")
    assert np.abs(at1.V - result.V).max() < 1e-5 and np.array_equal(at1.F, result.F)
    # s = 0: the last rest (the mesh of the remesh after iteration 4), on the result's triangles
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    rest = ckpt["remeshing"]["rest"]
    assert rest["iteration"] == 4
    from mideform.geometry import normalize
    _, transform = normalize(load_mesh(sphere_obj).V)
    rest_V = transform.invert(rest["V"].numpy())
    d2, _, _ = igl.point_mesh_squared_distance(at0.V, rest_V, rest["F"].numpy())
    assert np.sqrt(d2).max() < 1e-9 and np.abs(at0.V - at1.V).max() > 1e-3
    with pytest.raises(ConfigError, match="below 0"):
        apply_run(tmp_path / "run", [-0.5], tmp_path / "out" / "neg.obj")


def test_a_textured_mesh_keeps_its_texture_through_remeshes(tmp_path):
    """A textured OBJ (UVs, a material and its image) remeshed inside a region: the result names the
    material, every face has UVs, and the outside's UVs are the source's own text."""
    V, F = icosphere(2)
    uv = np.c_[np.arctan2(V[:, 2], V[:, 0]) / (2 * np.pi) + 0.5, V[:, 1] * 0.5 + 0.5]
    lines = ["mtllib skin.mtl", *(f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in V), *(f"vt {u:.6f} {v:.6f}" for u, v in uv),
             "usemtl skin", *(f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in F)]
    (tmp_path / "ball.obj").write_text("\n".join(lines) + "\n")
    (tmp_path / "skin.mtl").write_text("newmtl skin\nmap_Kd skin.png\n")
    (tmp_path / "skin.png").write_bytes(b"\x89PNG not really")
    _run(tmp_path / "ball.obj", tmp_path / "run", iters=4, remesh=2, remesh_length="0.6", region=TOP)
    text = (tmp_path / "run" / "result.obj").read_text().splitlines()
    assert "mtllib skin.mtl" in text and "usemtl skin" in text
    assert (tmp_path / "run" / "skin.png").read_bytes() == b"\x89PNG not really"
    faces = [ln for ln in text if ln.startswith("f ")]
    assert faces and all(all("/" in c for c in ln.split()[1:]) for ln in faces)
    vts = [ln for ln in text if ln.startswith("vt ")]
    outside = ~(V[:, 1] >= 0.3)[F].all(axis=1)
    source_vt = {f"vt {u:.6f} {v:.6f}" for u, v in uv[F[outside].ravel()]}
    assert source_vt <= set(vts)  # the outside's UV lines, as the source wrote them


@pytest.mark.skipif(not __import__("pathlib").Path(__file__).parent.parent.joinpath("..", "shared", "meshes",
                                                                                    "spot.obj").is_file(),
                    reason="../shared/meshes is not here")
def test_spot_keeps_its_uvs_through_a_remesh(tmp_path, shared_meshes):
    s = _run(shared_meshes / "spot.obj", tmp_path / "run", iters=2, remesh=2, remesh_length="1.2",
             region="box:-1,0.2,-1,1,1,1")
    text = (tmp_path / "run" / "result.obj").read_text()
    assert "mtllib spot.mtl" in text and text.count("\nvt ") > 1000
    assert s["result_mesh"]["faces"] != 5856


def test_a_glb_is_written_remeshed_with_its_texture_bytes(tmp_path):
    from test_gltf import read_back, textured_box, view_bytes

    box = textured_box(tmp_path / "box.glb")
    s = _run(box, tmp_path / "run", iters=2, remesh=2, remesh_length="0.5")
    src_doc, src_blob, _ = read_back(box)
    doc, blob, accessor = read_back(tmp_path / "run" / "result.glb")
    assert s["result_mesh"]["faces"] > 12
    assert sum(accessor(p.indices).size // 3 for m in doc.meshes for p in m.primitives) == s["result_mesh"]["faces"]
    images = [view_bytes(d, b, im.bufferView) for d, b in ((src_doc, src_blob), (doc, blob)) for im in d.images]
    assert len(images) == 2 and images[0] == images[1]
    assert all(p.attributes.TEXCOORD_0 is not None for m in doc.meshes for p in m.primitives)


def test_anchors_are_never_remeshed_and_stay_in_place(tmp_path, sphere_obj):
    bottom = "box:-2,-2,-2,2,-0.6,2"
    _run(sphere_obj, tmp_path / "run", iters=4, remesh=2, remesh_length="0.6", anchors=bottom)
    src, res = load_mesh(sphere_obj), load_mesh(tmp_path / "run" / "result.obj")
    anchored = src.V[src.V[:, 1] <= -0.6]
    assert len(anchored) and len(res.F) != len(src.F)
    found = {tuple(p) for p in res.V.tolist()}
    assert all(tuple(p) in found for p in anchored.tolist())  # each anchor, bit for bit
