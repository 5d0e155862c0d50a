"""Control over a deformation: --region, --anchors, several prompts, --image-prompt, --symmetry, apply."""
import json

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial import cKDTree

from mideform.cli import main
from mideform.io import load_mesh, write_obj
from mideform.geometry.shapes import icosphere
from mideform.run import apply_run, deform

TINY = dict(preset="tiny", progress=False, figures=False)


@pytest.fixture
def ball(tmp_path):
    """A sphere OBJ (642 vertices) with one unreferenced vertex first, off-centre and scaled, so
    that file indices, kept indices and the unit frame all differ."""
    V, F = icosphere(3)
    V = np.vstack([[[9.0, 9.0, 9.0]], V * 3.0 + [10.0, 0, 0]])
    path = tmp_path / "ball.obj"
    write_obj(path, V, F + 1)
    return path


def diagonal(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def moved(a, b):
    """Per file vertex, how far it moved: (n,)."""
    return np.linalg.norm(load_mesh(b).V_file - load_mesh(a).V_file, axis=1)


# --- regions and anchors ---------------------------------------------------------------------------
def test_a_region_moves_only_its_inside(tmp_path, ball):
    src = load_mesh(ball)
    s = deform(ball, "a cube", "a sphere", tmp_path / "r", region="box:-100,0,-100,100,100,100", **TINY)
    d = moved(ball, tmp_path / "r" / "result.obj")
    V = src.V_file
    inside_faces = (V[src.F_file][:, :, 1] >= 0).all(axis=1)
    outside = np.ones(len(V), bool)
    outside[src.F_file[inside_faces].ravel()] = False
    outside[src.F_file[~inside_faces].ravel()] = True  # the seam holds too
    assert d[outside].max() < 1e-6 * diagonal(V)
    assert d[~outside].max() > 1e-4 * diagonal(V)  # the inside did deform
    assert s["constraints"]["free_faces"] == int(inside_faces.sum())
    # without the region the same run moves the bottom too (so the check above can fail)
    deform(ball, "a cube", "a sphere", tmp_path / "all", **TINY)
    assert moved(ball, tmp_path / "all" / "result.obj")[outside].max() > 1e-4 * diagonal(V)


def test_anchors_from_an_index_file_hold_in_the_files_vertex_order(tmp_path, ball):
    src = load_mesh(ball)
    bottom = np.flatnonzero(src.V_file[:, 1] < -2.4)  # file indices (0 is the unreferenced vertex)
    np.save(tmp_path / "bottom.npy", bottom)
    (tmp_path / "bottom.txt").write_text("# the bottom cap\n" + "\n".join(map(str, bottom)) + "\n")
    for name in ("bottom.npy", "bottom.txt"):
        deform(ball, "a tall sphere", None, tmp_path / f"run_{name}", anchors=str(tmp_path / name), **TINY)
        d = moved(ball, tmp_path / f"run_{name}" / "result.obj")
        assert d[bottom].max() < 1e-6 * diagonal(src.V_file)
        assert d.max() > 1e-4 * diagonal(src.V_file)


def test_a_boolean_npy_mask_selects_as_its_index_file(ball, tmp_path):
    """RADmesh saves a selection as a boolean mask of the file's vertices: the same vertices as the
    index file of its True entries (before, a mask's True and False read as the indices 1 and 0)."""
    from mideform.geometry.selection import SelectionError, select_vertices

    src = load_mesh(ball)
    mask = src.V_file[:, 1] > 0.5
    np.save(tmp_path / "mask.npy", mask)
    np.save(tmp_path / "indices.npy", np.flatnonzero(mask))
    by_mask = select_vertices(str(tmp_path / "mask.npy"), src)
    assert np.array_equal(by_mask, select_vertices(str(tmp_path / "indices.npy"), src)) and by_mask.sum() > 2
    np.save(tmp_path / "short.npy", mask[:-1])
    with pytest.raises(SelectionError, match="boolean mask of .* entries; the mesh has"):
        select_vertices(str(tmp_path / "short.npy"), src)


def test_anchors_and_a_region_combine(tmp_path, ball):
    src = load_mesh(ball)
    top = int(np.argmax(src.V_file[:, 1]))
    (tmp_path / "top.txt").write_text(f"{top}\n")
    deform(ball, "a cube", "a sphere", tmp_path / "r", region="box:-100,0,-100,100,100,100",
           anchors=str(tmp_path / "top.txt"), **TINY)
    d = moved(ball, tmp_path / "r" / "result.obj")
    assert d[top] < 1e-6 * diagonal(src.V_file) and d[src.V_file[:, 1] < -0.5].max() < 1e-6 * diagonal(src.V_file)
    assert d.max() > 1e-4 * diagonal(src.V_file)


def one_line_error(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("mideform: error: ") and err.count("\n") == 1, err
    return err


@pytest.mark.parametrize("option, value, words", [
    ("--anchors", "idx.txt", "out of range"),
    ("--region", "box:100,100,100,200,200,200", "no face"),
    ("--region", "box:1,2,3", "six numbers"),
    ("--region", "missing.txt", "no such file"),
    ("--anchors", "words.txt", "not a list of vertex indices"),
    ("--anchors", "box:-100,-100,-100,100,100,100", "nothing is left to deform"),
])
def test_bad_selections_are_one_line_and_exit_2_before_any_output(tmp_path, ball, capsys, monkeypatch,
                                                                   option, value, words):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "idx.txt").write_text("0\n643\n")
    (tmp_path / "words.txt").write_text("top\n")
    err = one_line_error(["deform", str(ball), "--prompt", "a cube", "--preset", "tiny", "--quiet",
                          "--out", str(tmp_path / "o"), option, value], capsys)
    assert words in err
    assert not (tmp_path / "o").exists()


# --- symmetry -------------------------------------------------------------------------------------
def asymmetry(V, axis=0):
    """Largest distance from a vertex's mirror image (about the bbox centre) to the mesh's vertices."""
    M = V.copy()
    M[:, axis] = V[:, axis].min() + V[:, axis].max() - V[:, axis]
    return float(cKDTree(V).query(M)[0].max())


def test_symmetry_keeps_a_symmetric_source_symmetric(tmp_path, ball):
    src = load_mesh(ball)
    deform(ball, "a cube", "a sphere", tmp_path / "s", symmetry="x", **TINY)
    deform(ball, "a cube", "a sphere", tmp_path / "n", **TINY)
    sym = load_mesh(tmp_path / "s" / "result.obj").V
    free = load_mesh(tmp_path / "n" / "result.obj").V
    assert asymmetry(sym) < 1e-5 * diagonal(src.V)
    assert asymmetry(free) > 1e-4 * diagonal(src.V)  # random views alone break the symmetry
    assert np.abs(sym - src.V).max() > 1e-4 * diagonal(src.V)


def test_symmetry_about_an_axis_of_a_z_up_mesh_is_in_the_inputs_frame(tmp_path):
    V, F = icosphere(2)
    V = V * [1.0, 2.0, 3.0]  # mirror-symmetric about x, y and z, with different extents
    write_obj(tmp_path / "e.obj", V, F)
    deform(tmp_path / "e.obj", "a cube", "a sphere", tmp_path / "s", symmetry="z", up="+z", **TINY)
    R = load_mesh(tmp_path / "s" / "result.obj").V
    assert asymmetry(R, axis=2) < 1e-5 * diagonal(V)


def test_an_asymmetric_source_is_refused_with_its_distance(tmp_path, capsys):
    V, F = icosphere(2)
    V[0] += [0.05, 0.0, 0.0]
    write_obj(tmp_path / "a.obj", V, F)
    err = one_line_error(["deform", str(tmp_path / "a.obj"), "--prompt", "a cube", "--preset", "tiny", "--quiet",
                          "--out", str(tmp_path / "o"), "--symmetry", "x"], capsys)
    assert "not mirror-symmetric about x" in err and "of the bounding-box diagonal" in err
    assert not (tmp_path / "o").exists()


# --- several prompts --------------------------------------------------------------------------------
def test_prompt_weights_choose_between_prompts(tmp_path, ball):
    deform(ball, "a cube", "a sphere", tmp_path / "cube", **TINY)
    deform(ball, "a cone", "a sphere", tmp_path / "cone", **TINY)
    s = deform(ball, ["a cube", "a cone"], "a sphere", tmp_path / "10", prompt_weights=(1, 0), **TINY)
    deform(ball, ["a cube", "a cone"], "a sphere", tmp_path / "01", prompt_weights=(0, 2), **TINY)
    deform(ball, ["a cube", "a cone"], "a sphere", tmp_path / "11", **TINY)

    def V(name):
        return load_mesh(tmp_path / name / "result.obj").V

    assert np.abs(V("10") - V("cube")).max() < 1e-5 and np.abs(V("01") - V("cone")).max() < 1e-5
    assert np.abs(V("11") - V("cube")).max() > 1e-4 and np.abs(V("11") - V("cone")).max() > 1e-4
    assert [t["prompt"] for t in s["targets"]] == ["a cube", "a cone"] and [t["weight"] for t in s["targets"]] == [1, 0]
    last = json.loads((tmp_path / "10" / "log.jsonl").read_text().splitlines()[-1])
    assert [t["final_similarity"] for t in s["targets"]] == pytest.approx(last["similarity"], abs=1e-6)
    assert len(set(last["similarity"])) == 2


def test_the_similarity_loss_is_the_weighted_sum_of_the_per_prompt_losses(tmp_path, ball):
    s = deform(ball, ["a cube", "a cone"], None, tmp_path / "w", prompt_weights=(1, 3), **TINY)
    assert [t["weight"] for t in s["targets"]] == [0.25, 0.75]
    for line in (tmp_path / "w" / "log.jsonl").read_text().splitlines():
        row = json.loads(line)
        cube, cone = row["similarity"]
        assert row["clip"] == pytest.approx(-(0.25 * cube + 0.75 * cone), abs=1e-6)


@pytest.mark.parametrize("weights, words", [("1,2,3", "3 weights for 2 targets"), ("0,0", "all weights are 0"),
                                            ("1,-1", "must be numbers >= 0")])
def test_bad_prompt_weights_are_one_line(tmp_path, ball, capsys, weights, words):
    err = one_line_error(["deform", str(ball), "--prompt", "a cube", "--prompt", "a cone", "--prompt-weights", weights,
                          "--preset", "tiny", "--out", str(tmp_path / "o")], capsys)
    assert words in err


# --- image prompts ------------------------------------------------------------------------------------
def picture(path, color=(200, 40, 40), size=48):
    img = np.full((size, size, 3), 255, np.uint8)
    img[size // 4: 3 * size // 4, size // 4: 3 * size // 4] = color
    Image.fromarray(img).save(path)
    return path


def test_an_image_prompt_runs_image_to_image(tmp_path, ball):
    target = picture(tmp_path / "t.png")
    s = deform(ball, None, None, tmp_path / "i", image_prompt=str(target), **TINY)
    assert s["targets"] == [{"image": str(target), "weight": 1.0, "final_similarity": s["targets"][0]["final_similarity"]}]
    assert np.isfinite(s["final_losses"]["delta_clip"]) and s["final_losses"]["delta_clip"] != 0  # from the source's renders
    b = deform(ball, None, None, tmp_path / "b", image_prompt=str(target),
               base_image=str(picture(tmp_path / "b.jpg", (40, 40, 200))), **TINY)
    assert b["final_losses"]["delta_clip"] != s["final_losses"]["delta_clip"]  # the base picture is used
    m = deform(ball, "a cube", "a sphere", tmp_path / "m", image_prompt=str(target), prompt_weights=(1, 1), **TINY)
    assert [("prompt" in t, "image" in t) for t in m["targets"]] == [(True, False), (False, True)]


def test_an_image_prompts_directional_loss_starts_from_the_source_render():
    from mideform.config import resolve_config
    from mideform.guidance.clip.encoders import load_encoder
    from mideform.guidance.clip.losses import DELTA_EPS
    from mideform.guidance.clip.targets import ImageTargets
    from mideform.guidance.clip.kind import ClipParts
    from mideform.run.assemble import assemble

    V, F = icosphere(1)
    enc = load_encoder("tiny")
    target = torch.rand(3, 40, 40, generator=torch.Generator().manual_seed(0))
    d = assemble(V, F, resolve_config("tiny", image_prompt="x.png"), {"clip": ClipParts(enc, ImageTargets((target,)))})
    emb, src = torch.randn(2, 4, enc.embed_dim, generator=torch.Generator().manual_seed(1))
    direction = torch.nn.functional.normalize(d.guidance.target_embs[0] - src, dim=-1)  # per view: source render -> picture
    change = emb - src
    soft = DELTA_EPS * src.norm(dim=-1)
    expected = -((change * direction).sum(-1) / torch.sqrt(change.square().sum(-1) + soft ** 2)).mean()
    assert torch.allclose(d.guidance.directional(emb, src), expected, atol=1e-6)
    fixed_base = -((change * torch.nn.functional.normalize(d.guidance.target_embs[0] - src[0], dim=-1)).sum(-1)
                   / torch.sqrt(change.square().sum(-1) + soft ** 2)).mean()
    assert not torch.allclose(d.guidance.directional(emb, src), fixed_base, atol=1e-4)  # not one base for every view


@pytest.mark.parametrize("content", [b"not an image", b"\x89PNG\r\n\x1a\n broken"])
def test_a_file_that_is_not_an_image_is_one_line(tmp_path, ball, capsys, content):
    (tmp_path / "x.png").write_bytes(content)
    err = one_line_error(["deform", str(ball), "--image-prompt", str(tmp_path / "x.png"), "--preset", "tiny",
                          "--out", str(tmp_path / "o")], capsys)
    assert "not a readable PNG or JPEG image" in err and not (tmp_path / "o").exists()


def test_no_target_at_all_is_one_line(tmp_path, ball, capsys):
    err = one_line_error(["deform", str(ball), "--preset", "tiny", "--out", str(tmp_path / "o")], capsys)
    assert "--prompt" in err and "--image-prompt" in err


# --- apply ------------------------------------------------------------------------------------------
def test_apply_strength_0_is_the_source_and_1_the_result(tmp_path, ball, capsys):
    deform(ball, "a cube", "a sphere", tmp_path / "r", symmetry="x", **TINY)
    code = main(["apply", str(tmp_path / "r"), "--strength", "0,0.5,1,2", "--out", str(tmp_path / "a" / "m.obj")])
    assert code == 0 and "solve" in capsys.readouterr().out
    src, res = load_mesh(ball).V_file, load_mesh(tmp_path / "r" / "result.obj").V_file
    at = {s: load_mesh(tmp_path / "a" / f"m_s{s}.obj").V_file for s in ("0", "0.5", "1", "2")}
    diag = diagonal(src)
    assert np.abs(at["0"] - src).max() < 1e-9 * diag
    assert np.abs(at["1"] - res).max() < 1e-6 * diag
    assert np.abs((at["2"] - src) - 2 * (at["1"] - src)).max() < 1e-7 * diag  # exaggerated, linearly
    assert np.abs(at["0.5"] - src).max() > 1e-5 * diag
    assert asymmetry(load_mesh(tmp_path / "a" / "m_s2.obj").V) < 1e-5 * diag  # the run's constraints hold
    strip = Image.open(tmp_path / "a" / "m_strip.png")
    assert strip.width == 4 * strip.height


def test_apply_solves_from_the_scaled_jacobians(tmp_path, ball):
    """The strength mesh is the Poisson solve of J0 + s (J - J0), not a blend of two meshes."""
    from mideform.geometry import normalize
    from mideform.geometry.poisson import PoissonSolver

    deform(ball, "a cube", "a sphere", tmp_path / "r", **TINY)
    J = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)["state"]["parameter"].double().numpy()
    m = load_mesh(ball)
    V_unit, transform = normalize(m.V)
    solver = PoissonSolver(V_unit, m.F)
    expected = m.to_file_order(transform.invert(solver.forward_numpy(solver.J0 + 1.5 * (J - solver.J0))))
    apply_run(tmp_path / "r", [1.5], tmp_path / "x.obj")
    assert np.abs(load_mesh(tmp_path / "x.obj").V_file - expected).max() < 1e-9 * diagonal(m.V)


def test_apply_keeps_uvs_and_materials(tmp_path):
    from test_run import TEXTURED_OBJ

    corners = [(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1), (-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1)]
    normals = [(0, 0, 1), (0, 0, -1), (0, -1, 0), (1, 0, 0), (0, 1, 0), (-1, 0, 0)]
    (tmp_path / "box.obj").write_text(TEXTURED_OBJ.format(v="\n".join(f"v {x} {y} {z}" for x, y, z in corners),
                                                          vn="\n".join(f"vn {x} {y} {z}" for x, y, z in normals)))
    (tmp_path / "box.mtl").write_text("newmtl wood\nKd 0.6 0.4 0.2\n")
    deform(tmp_path / "box.obj", "a tall cube", "a cube", tmp_path / "r", **TINY)
    apply_run(tmp_path / "r", [0.5], tmp_path / "out" / "half.obj")
    text = (tmp_path / "out" / "half.obj").read_text()
    assert "mtllib box.mtl" in text and "usemtl wood" in text and text.count("\nvt ") == 4
    assert "f -8/-4/-6" in text and (tmp_path / "out" / "box.mtl").is_file()


def test_apply_of_a_folder_that_is_no_run_is_one_line(tmp_path, capsys):
    err = one_line_error(["apply", str(tmp_path), "--strength", "1", "--out", str(tmp_path / "x.obj")], capsys)
    assert "config.json" in err
    err = one_line_error(["apply", str(tmp_path), "--strength", "a,b", "--out", str(tmp_path / "x.obj")], capsys)
    assert "expected numbers" in err


# --- the sweep ------------------------------------------------------------------------------------
def test_a_sweep_manifest_takes_the_control_options(tmp_path, ball):
    import yaml

    from mideform.evaluate.sweep import read_manifest

    (tmp_path / "top.txt").write_text("1\n")
    rows = [{"mesh": "ball.obj", "prompt": ["a cube", "a cone"], "options": {"prompt_weights": "1,2", "preset": "tiny"}},
            {"mesh": "ball.obj", "prompt": "a cube", "options": {"anchors": "top.txt", "symmetry": "x",
                                                                 "region": "box:-100,0,-100,100,100,100"}}]
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(rows))
    a, b = read_manifest(tmp_path / "m.yaml")
    assert a.problem is None and a.options["prompt"] == ("a cube", "a cone") and a.options["prompt_weights"] == (1.0, 2.0)
    assert b.problem is None and b.options["anchors"] == str((tmp_path / "top.txt").resolve())
    assert a.variant == "weighted" and b.variant == "region-anchors-sym-x"


def test_apply_of_a_run_made_from_arrays_uses_the_runs_own_source_copy(tmp_path):
    V, F = icosphere(2)
    deform((V, F), "a cube", "a sphere", tmp_path / "r", **TINY)
    apply_run(tmp_path / "r", [0.0, 1.0], tmp_path / "a.obj", figures=False)
    np.testing.assert_allclose(load_mesh(tmp_path / "a_s0.obj").V, V, atol=1e-6)
    np.testing.assert_allclose(load_mesh(tmp_path / "a_s1.obj").V, load_mesh(tmp_path / "r" / "result.obj").V, atol=1e-6)


def test_the_command_line_and_the_python_api_take_the_control_options():
    import mideform
    from mideform.cli import parser
    from mideform.flags import config_overrides

    args = parser().parse_args(["deform", "m.obj", "--prompt", "a cube", "--prompt", "a cone", "--prompt-weights",
                                 "1,2", "--image-prompt", "p.png", "--symmetry", "z", "--anchors", "a.txt",
                                 "--region", "box:0,0,0,1,1,1"])
    o = config_overrides(args)
    assert o["prompt"] == ("a cube", "a cone") and o["prompt_weights"] == (1.0, 2.0) and o["image_prompt"] == ("p.png",)
    assert (o["symmetry"], o["anchors"], o["region"]) == ("z", "a.txt", "box:0,0,0,1,1,1")
    assert mideform.apply is apply_run and mideform.deform is deform
