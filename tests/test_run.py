"""End-to-end runs with the tiny random encoder: outputs, reproducibility, resume, failures."""
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import interrupt_at

from mideform.cli import main
from mideform.io import load_mesh, write_obj
from mideform.run.assemble import assemble, prepare_guidance
from mideform.run import RunError, deform
from mideform.geometry.shapes import icosphere

TINY = dict(preset="tiny", progress=False)


def same_result(a, b) -> bool:
    """Same result.obj up to float32 rounding (Mitsuba's parallel gradient accumulation)."""
    return np.abs(load_mesh(a / "result.obj").V_file - load_mesh(b / "result.obj").V_file).max() < 1e-5


@pytest.fixture
def mesh_with_unreferenced(tmp_path):
    """A sphere OBJ with one unreferenced vertex first, off-centre and not unit-scaled."""
    V, F = icosphere(2)
    V = np.vstack([[[9.0, 9.0, 9.0]], V * 3.0 + [10.0, 0, 0]])
    path = tmp_path / "ball.obj"
    write_obj(path, V, F + 1)
    return path


def test_tiny_deform_writes_every_output(tmp_path, mesh_with_unreferenced):
    out = tmp_path / "run"
    summary = deform(mesh_with_unreferenced, "a cube", "a sphere", out, figures=True, **TINY)
    for name in ("result.obj", "source_colors.ply", "result_colors.ply", "config.json", "summary.json",
                 "log.jsonl", "checkpoint.pt", "renders/result_front.png", "renders/source_top.png",
                 "snapshots/iter_00002.obj", "snapshots/iter_00004.obj", "figures/turntable.gif",
                 "figures/side_by_side.png", "figures/snapshots.png", "figures/losses.png"):
        assert (out / name).is_file(), name
    src = load_mesh(mesh_with_unreferenced)
    res = load_mesh(out / "result.obj")
    # same vertex order and faces as the input file, in the input's frame
    assert res.n_file_verts == src.n_file_verts == 163
    np.testing.assert_array_equal(res.F_file, src.F_file)
    assert np.allclose(res.V_file[0], [9, 9, 9])  # the unreferenced vertex is where it was
    moved = np.abs(res.V_file - src.V_file).max()
    assert 0 < moved < 1.0 and np.isfinite(res.V_file).all()
    assert np.allclose(res.V_file[1:].mean(0), src.V_file[1:].mean(0), atol=0.05)  # input frame kept
    assert summary["iterations_done"] == 4 and summary["encoder"]["name"] == "tiny"
    assert set(summary["final_losses"]) == {"clip", "delta_clip", "identity", "view_consistency", "total"}
    stages = summary["mean_time_per_stage_s"]
    # every stage of the loop is timed, and the stages add up to the time per iteration
    assert all(stages[k] > 0 for k in ("solve", "render_fwd", "render_bwd", "guidance_fwd", "guidance_bwd"))
    assert sum(stages.values()) == pytest.approx(summary["mean_time_per_iteration_s"], abs=1e-3)
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [r["iter"] for r in rows] == [0, 1, 2, 3]
    assert rows[-1]["identity"] != rows[0]["identity"]  # J moved
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["prompt"] == ["a cube"] and config["config"]["views"] == 2
    from PIL import Image

    gif = Image.open(out / "figures" / "turntable.gif")
    assert gif.n_frames == 24
    strip = Image.open(out / "figures" / "snapshots.png")
    side = Image.open(out / "figures" / "side_by_side.png")
    assert strip.size[0] == 3 * strip.size[1]  # source + 2 snapshots
    assert side.size[0] == 4 * side.size[1]  # source | result, from two sides


def test_same_seed_same_result(tmp_path, mesh_with_unreferenced):
    a = deform(mesh_with_unreferenced, "a cube", None, tmp_path / "a", figures=False, **TINY)
    b = deform(mesh_with_unreferenced, "a cube", None, tmp_path / "b", figures=False, **TINY)
    deform(mesh_with_unreferenced, "a cube", None, tmp_path / "c", figures=False, seed=1, **TINY)
    ra, rb, rc = (load_mesh(tmp_path / x / "result.obj").V_file for x in "abc")
    # equal up to float32 rounding: Mitsuba accumulates vertex gradients with parallel atomics
    assert np.abs(ra - rb).max() < 1e-5
    assert np.abs(ra - rc).max() > 1e-3
    assert a["final_losses"]["clip"] == pytest.approx(b["final_losses"]["clip"], abs=1e-5)


def test_ctrl_c_then_resume_gives_the_uninterrupted_result(tmp_path, mesh_with_unreferenced, monkeypatch):
    deform(mesh_with_unreferenced, "a cube", "a sphere", tmp_path / "straight", figures=False, **TINY)
    resume_normally = interrupt_at(monkeypatch, 3)
    code = main(["deform", str(mesh_with_unreferenced), "--prompt", "a cube", "--base-prompt", "a sphere",
                 "--preset", "tiny", "--out", str(tmp_path / "cut"), "--quiet", "--no-images"])
    assert code == 130
    summary = json.loads((tmp_path / "cut" / "summary.json").read_text())
    assert summary["interrupted"] and summary["iterations_done"] == 3
    assert (tmp_path / "cut" / "result.obj").is_file()  # outputs so far
    resume_normally()
    summary = deform(mesh_with_unreferenced, "a cube", "a sphere", tmp_path / "cut", resume=True, figures=False, **TINY)
    assert summary["iterations_done"] == 4
    assert same_result(tmp_path / "cut", tmp_path / "straight")


@pytest.mark.slow
def test_kill_9_then_resume(tmp_path, mesh_with_unreferenced):
    deform(mesh_with_unreferenced, "a cube", None, tmp_path / "straight", figures=False, **TINY)
    script = textwrap.dedent(f"""
        import os, signal
        from mideform.optimize.deformation import Deformation
        from mideform.run import deform
        real = Deformation.step
        def step(self, t):
            if t == 3:  # after the checkpoint at 2 and the log line of iteration 2
                os.kill(os.getpid(), signal.SIGKILL)
            return real(self, t)
        Deformation.step = step
        deform({str(mesh_with_unreferenced)!r}, "a cube", None, {str(tmp_path / 'killed')!r}, preset="tiny",
               progress=False, figures=False)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=300)
    assert proc.returncode == -9
    assert not (tmp_path / "killed" / "result.obj").exists()
    summary = deform(mesh_with_unreferenced, "a cube", None, tmp_path / "killed", resume=True, figures=False, **TINY)
    assert summary["iterations_done"] == 4
    rows = [json.loads(line) for line in (tmp_path / "killed" / "log.jsonl").read_text().splitlines()]
    assert [r["iter"] for r in rows] == [0, 1, 2, 3]  # no duplicated lines after the resume
    assert same_result(tmp_path / "killed", tmp_path / "straight")


def test_non_finite_step_is_rolled_back(tmp_path, mesh_with_unreferenced):
    from mideform.guidance.clip.encoders import load_encoder

    enc = load_encoder("tiny")
    real_encode = enc.encode_image
    calls = {"n": 0}

    def sometimes_nan(images):  # fault injection: the 2nd image batch embeds to NaN
        calls["n"] += 1
        emb = real_encode(images)
        return emb * float("nan") if calls["n"] == 2 else emb

    enc.encode_image = sometimes_nan
    summary = deform(mesh_with_unreferenced, "a cube", None, tmp_path / "nan", encoder=enc, figures=False, **TINY)
    rows = [json.loads(line) for line in (tmp_path / "nan" / "log.jsonl").read_text().splitlines()]
    assert [r["rolled_back"] for r in rows] == [False, True, False, False]
    assert rows[1]["rejected"] == "loss" and rows[2]["lr"] == pytest.approx(rows[0]["lr"] / 2)
    assert summary["rolled_back_steps"] == 1
    assert np.isfinite(load_mesh(tmp_path / "nan" / "result.obj").V).all()


def test_lr_decay_falls_over_the_last_part_of_the_run(tmp_path, mesh_with_unreferenced):
    from mideform.config import ConfigError

    deform(mesh_with_unreferenced, "a cube", None, tmp_path / "d", figures=False, iters=8, lr_decay=0.5, **TINY)
    lrs = [json.loads(line)["lr"] for line in (tmp_path / "d" / "log.jsonl").read_text().splitlines()]
    base = lrs[0]
    assert lrs[:4] == [base] * 4  # constant until the last half
    assert all(a > b > 0 for a, b in zip(lrs[3:], lrs[4:]))  # then strictly falling, never 0
    assert lrs[-1] < 0.2 * base
    # its checkpoint loads (a numpy step size in the optimizer's state once made torch.load refuse it)
    again = deform(mesh_with_unreferenced, "a cube", None, tmp_path / "d", figures=False, iters=8, lr_decay=0.5,
                   resume=True, **TINY)
    assert again["iterations_done"] == 8
    with pytest.raises(ConfigError, match="lr_decay=1.5"):
        deform(mesh_with_unreferenced, "a cube", None, tmp_path / "bad", figures=False, lr_decay=1.5, **TINY)


def test_view_elevations_follow_elev_beta(tmp_path, mesh_with_unreferenced):
    from mideform.config import ConfigError, DeformConfig
    from mideform.optimize.views import iteration_views

    for beta, lo, hi in ((5.0, 8, 12), (2.0, 18, 22)):
        cams = iteration_views(DeformConfig(views=400, elev_beta=beta), 0, 1.0).cameras
        assert lo < np.mean([c.elevation for c in cams]) < hi
    with pytest.raises(ConfigError, match="elev_beta=0"):
        deform(mesh_with_unreferenced, "a cube", None, tmp_path / "bad", figures=False, elev_beta=0, **TINY)


def test_flipped_views_are_drawn_and_never_paired_with_upright_ones(tmp_path, mesh_with_unreferenced):
    from mideform.config import ConfigError, DeformConfig
    from mideform.optimize.views import iteration_views

    for vc_views in (0, 2, 4):
        cfg = DeformConfig(views=8, flip_views=0.5, vc_views=vc_views, vc_every=1)
        n_pairs = 0
        for t in range(30):
            v = iteration_views(cfg, t, 1.0)
            sel = v.vc_views
            assert len(sel) == (8 if vc_views == 0 else vc_views)
            assert all(v.cameras[sel[i]].upside_down == v.cameras[sel[j]].upside_down for i, j in v.vc_pairs)
            n_pairs += len(v.vc_pairs)
        assert n_pairs > 0
    assert 0 < np.mean([c.upside_down for t in range(20) for c in iteration_views(cfg, t, 1.0).cameras]) < 1
    with pytest.raises(ConfigError, match="flip_views=2"):
        deform(mesh_with_unreferenced, "a cube", None, tmp_path / "bad", figures=False, flip_views=2, **TINY)


def test_views_are_a_function_of_config_iteration_and_extent():
    from mideform.config import DeformConfig
    from mideform.optimize.views import iteration_views

    cfg = DeformConfig(views=6, vc_every=2, cameras="framed")
    a, b = iteration_views(cfg, 3, 1.0), iteration_views(cfg, 3, 1.0)
    assert a.cameras == b.cameras and a.seeds == b.seeds
    assert all(np.array_equal(x, y) for x, y in zip(a.backgrounds, b.backgrounds))
    assert iteration_views(cfg, 4, 1.0).seeds != a.seeds  # another iteration, other views
    assert a.vc_views == () and a.vc_pairs == ()  # odd iteration: no view consistency (vc_every 2)
    assert len(iteration_views(cfg, 4, 1.0).vc_views) == 2
    # framed cameras follow the mesh's size
    assert iteration_views(cfg, 3, 2.0).cameras[0].distance > a.cameras[0].distance


def test_framed_views_frame_the_source_to_its_own_size_and_reference_views_share_the_cameras():
    from mideform.config import DeformConfig
    from mideform.optimize.views import iteration_views

    framed = iteration_views(DeformConfig(views=4, cameras="framed"), 3, 1.5, source_extent=1.0)
    assert [s.distance for s in framed.source_cameras] == pytest.approx([c.distance / 1.5 for c in framed.cameras])
    assert [(s.elevation, s.azimuth, s.fov, s.light_dir) for s in framed.source_cameras] == \
        [(c.elevation, c.azimuth, c.fov, c.light_dir) for c in framed.cameras]
    assert iteration_views(DeformConfig(views=4, cameras="framed"), 3, 1.0, source_extent=1.0).source_cameras is None
    assert iteration_views(DeformConfig(views=4, cameras="reference"), 3, 1.5, source_extent=1.0).source_cameras is None


def test_ablations_run(tmp_path, mesh_with_unreferenced):
    s = deform(mesh_with_unreferenced, "a cube", None, tmp_path / "v", param="vertices", vc=False, figures=False, **TINY)
    assert "view_consistency" not in s["final_losses"] and s["final_losses"]["identity"] > 0
    config = json.loads((tmp_path / "v" / "config.json").read_text())["config"]
    assert config["param"] == "vertices" and config["vc"] is False


def test_scene_xml_input(tmp_path, mesh_with_unreferenced):
    scene = tmp_path / "my_scene.xml"
    text = (Path(__file__).parents[1] / "scenes" / "default.xml").read_text()
    scene.write_text(text.replace('value="$mesh"', f'value="{mesh_with_unreferenced.name}"'))
    before = scene.read_text()
    s = deform(scene, "a cube", None, tmp_path / "s", figures=False, **TINY)
    assert s["mesh"]["vertices"] == 163
    assert (tmp_path / "s" / "scene.xml").is_file()
    assert scene.read_text() == before  # the user's file is untouched


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--prompt", "  "], "empty prompt"),
        (["--prompt", "a " * 100], "tokens"),
        (["--prompt", "a cube", "--encoder", "ViT-Nope-1"], "ViT-Nope-1"),
        (["--prompt", "a cube", "--encoder", "ViT-B-32:openai"], "not on this machine"),
        (["--prompt", "a cube", "--iters", "0"], "iters"),
        (["--prompt", "a cube", "--encoder", "bundled", "--vc-stride", "12"], "patch strides 16, 8, 4, 2, 1, got 12"),
        (["--prompt", "a cube", "--vc-stride", "40"], "stride must be an int in 1..16"),
        (["--prompt", "a cube", "--preset", "fast"], "invalid choice: 'fast' (choose from 'cpu', 'paper', 'demo', 'tiny', 'geometry-in-style')"),
        (["--prompt", "a cube", "--cameras", "close"], "invalid choice: 'close'"),
        (["--prompt", "a cube", "--lr", "fast"], "--lr: invalid float value: 'fast'"),
        (["--prompt", "a cube", "--vc-views", "1"], "vc_views=1: view consistency compares views"),
    ],
)
def test_bad_run_arguments(capsys, tmp_path, mesh_with_unreferenced, monkeypatch, args, needle):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.delenv("MIDEFORM_ALLOW_DOWNLOAD", raising=False)
    preset = [] if "--preset" in args else ["--preset", "tiny"]
    code = main(["deform", str(mesh_with_unreferenced), *preset, *args, "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err
    assert not (tmp_path / "o").exists()


def test_out_folder_of_another_run_is_refused(capsys, tmp_path, mesh_with_unreferenced):
    out = tmp_path / "o"
    deform(mesh_with_unreferenced, "a cube", None, out, figures=False, **TINY)
    before = (out / "result.obj").read_bytes()
    code = main(["deform", str(mesh_with_unreferenced), "--prompt", "a cone", "--preset", "tiny", "--out", str(out), "--quiet"])
    assert code == 2 and "holds another run" in capsys.readouterr().err
    code = main(["deform", str(mesh_with_unreferenced), "--prompt", "a cone", "--preset", "tiny", "--out", str(out),
                 "--quiet", "--resume"])
    assert code == 2 and "prompt" in capsys.readouterr().err
    assert (out / "result.obj").read_bytes() == before
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    code = main(["deform", str(mesh_with_unreferenced), "--prompt", "a cone", "--preset", "tiny", "--out", str(other), "--quiet"])
    assert code == 2 and "not empty" in capsys.readouterr().err
    assert [p.name for p in other.iterdir()] == ["notes.txt"]


def test_import_mideform_is_light_and_its_deform_and_apply_run(tmp_path):
    """``import mideform`` pulls in no torch; ``mideform.deform`` and ``mideform.apply`` then run."""
    import subprocess
    import sys

    code = ("import sys, mideform\n"
            "assert 'torch' not in sys.modules, 'import mideform imported torch'\n"
            "from mideform.geometry.shapes import icosphere\n"
            f"s = mideform.deform(icosphere(1), 'a cube', None, {str(tmp_path / 'r')!r}, preset='tiny', iters=1,\n"
            "                    figures=False, progress=False)\n"
            f"a = mideform.apply({str(tmp_path / 'r')!r}, [0.5], {str(tmp_path / 'half.obj')!r}, figures=False)\n"
            "print(s['iterations_done'], a['written'])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["1", "[0.5]"] and (tmp_path / "half.obj").is_file()


def test_framed_cameras_fill_the_view_and_bad_camera_mode_is_refused(tmp_path, mesh_with_unreferenced):
    from mideform.config import ConfigError, resolve_config
    from mideform.render.cameras import sample_cameras
    from mideform.render.renderer import Renderer

    rng = np.random.default_rng(0)
    for cam in sample_cameras(rng, 50, extent=2.0, framed=True):
        half_width = np.tan(np.radians(cam.fov) / 2) * (cam.distance - 2.0)  # at the shape's near side
        assert 0.85 <= half_width / 2.0 <= 1.35
    assert resolve_config("demo").cameras == "framed" and resolve_config("cpu").cameras == "reference"
    with pytest.raises(ConfigError, match="cameras='close'"):
        deform(mesh_with_unreferenced, "a cube", None, tmp_path / "o", figures=False, cameras="close", **TINY)
    # a run with cameras="framed" renders from framed views: its first view is the framed camera
    seen = []
    real_set_view = Renderer.set_view

    def recording(self, camera, *a, **k):
        seen.append(camera)
        return real_set_view(self, camera, *a, **k)

    from mideform.optimize.views import iteration_views

    Renderer.set_view = recording
    try:
        deform(mesh_with_unreferenced, "a cube", None, tmp_path / "f", figures=False, cameras="framed", **TINY)
    finally:
        Renderer.set_view = real_set_view
    cfg = resolve_config("tiny", prompt="a cube", cameras="framed")
    expected = iteration_views(cfg, 0, 1.0).cameras[0]
    assert seen[0].fov == expected.fov and seen[0].distance == pytest.approx(expected.distance, rel=1e-5)
    reference = iteration_views(resolve_config("tiny", prompt="a cube"), 0, 1.0).cameras[0]
    assert abs(reference.distance - expected.distance) > 1e-2  # the other mode would have been told apart


def test_light_spread_bounds_the_angle_between_light_and_view():
    from mideform.config import DeformConfig
    from mideform.optimize.views import iteration_views

    def angles(spread):
        cams = iteration_views(DeformConfig(views=200, light_spread=spread), 0, 1.0).cameras
        return [np.degrees(np.arccos(np.clip(np.dot(c.light_dir, -c.origin / np.linalg.norm(c.origin)), -1, 1)))
                for c in cams]

    assert max(angles(0.0)) < 1e-3  # the light along the view
    wide = angles(60.0)
    assert max(wide) <= 60.0 + 1e-6 and max(wide) > 45.0 and max(angles(30.0)) <= 30.0 + 1e-6


def test_a_run_made_before_a_setting_existed_resumes(tmp_path, mesh_with_unreferenced):
    out = tmp_path / "old"
    deform(mesh_with_unreferenced, "a cube", None, out, figures=False, **TINY)
    run_file = out / "config.json"
    made = json.loads(run_file.read_text())
    del made["config"]["light_spread"]  # as written by a version without the setting
    run_file.write_text(json.dumps(made))
    again = deform(mesh_with_unreferenced, "a cube", None, out, figures=False, resume=True, **TINY)
    assert again["iterations_done"] == 4
    with pytest.raises(RunError, match="light_spread"):  # a real difference is still refused
        deform(mesh_with_unreferenced, "a cube", None, out, figures=False, resume=True, light_spread=10.0, **TINY)


def test_paper_preset_without_clip_weights_is_refused_unless_an_encoder_is_given(capsys, tmp_path,
                                                                                 mesh_with_unreferenced, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "no_cache"))
    monkeypatch.delenv("MIDEFORM_ALLOW_DOWNLOAD", raising=False)
    code = main(["deform", str(mesh_with_unreferenced), "--prompt", "a cube", "--preset", "paper",
                 "--out", str(tmp_path / "p"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--preset paper runs with CLIP ViT-B/32" in err and "--encoder" in err
    assert not (tmp_path / "p").exists()
    # with an encoder named, the paper's settings run (here 1 iteration of them with the tiny model)
    s = deform(mesh_with_unreferenced, "a cube", None, tmp_path / "q", preset="paper", encoder="tiny", iters=1,
               views=2, res=32, spp=1, figures=False, progress=False)
    assert s["iterations_done"] == 1


def test_the_identity_regulariser_starts_at_the_normal_columns_cost(tmp_path, mesh_with_unreferenced):
    deform(mesh_with_unreferenced, "a cube", None, tmp_path / "i", figures=False, **TINY)
    rows = [json.loads(line) for line in (tmp_path / "i" / "log.jsonl").read_text().splitlines()]
    # J0 = I - nn^T per face: (J0 - I)^2 averaged over the 9 entries is 1/9 on every face
    assert rows[0]["identity"] == pytest.approx(1 / 9, rel=1e-4)


def test_best_meshes_are_the_vertices_of_the_lowest_losses(tmp_path, mesh_with_unreferenced):
    out = tmp_path / "b"
    s = deform(mesh_with_unreferenced, "a cube", "a sphere", out, figures=False, snapshot_every=1, **TINY)
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    src = load_mesh(mesh_with_unreferenced)
    for name in ("clip", "total"):
        best = min(range(len(rows)), key=lambda i: rows[i][name])
        assert {k: s["best"][name][k] for k in ("iteration", "loss")} == {"iteration": best, "loss": rows[best][name]}
        assert s["best"][name]["intersections"]["new_pairs_after"] == 0
        mesh = load_mesh(out / f"best_{name}.obj")
        np.testing.assert_array_equal(mesh.F_file, src.F_file)  # the input's faces and vertex order
        # the losses of iteration i are those of the vertices before its update: snapshot i (or the source)
        before = src.V_file if best == 0 else load_mesh(out / "snapshots" / f"iter_{best:05d}.obj").V_file
        np.testing.assert_allclose(mesh.V_file, before, atol=1e-5)


def test_a_z_up_mesh_is_deformed_upright_and_written_back_z_up(tmp_path):
    from mideform.geometry.inspection import inspect_mesh

    V, F = icosphere(2)
    V = V * [1.0, 1.0, 3.0] + [0.0, 0.0, 4.0]  # a tall ellipsoid, standing along z
    path = tmp_path / "z_up.obj"
    write_obj(path, V, F)
    assert inspect_mesh(path, up="+z")["height_over_width"] == pytest.approx(3.0, rel=1e-6)
    assert inspect_mesh(path)["height_over_width"] == pytest.approx(1 / 3, rel=1e-6)  # taken as +y: lying down
    out = tmp_path / "r"
    deform(path, "a cube", None, out, figures=False, up="+z", **TINY)
    res = load_mesh(out / "result.obj").V_file
    ext = res.max(0) - res.min(0)
    assert ext[2] > 2.5 * max(ext[0], ext[1])  # still standing along z, in the input's frame
    assert np.abs(res.mean(0) - V.mean(0)).max() < 0.1
    assert json.loads((out / "config.json").read_text())["config"]["up"] == "+z"


@pytest.mark.parametrize("up", [f.metadata["choices"] for f in __import__("dataclasses").fields(
    __import__("mideform.config", fromlist=["DeformConfig"]).DeformConfig) if f.name == "up"][0])
def test_every_up_axis_stands_a_mesh_up_along_it(tmp_path, up):
    from mideform.geometry.inspection import inspect_mesh

    axis = "xyz".index(up[1])
    V, F = icosphere(2)
    V[:, axis] *= 3.0  # long along that axis
    path = tmp_path / "m.obj"
    write_obj(path, V, F)
    assert inspect_mesh(path, up=up)["height_over_width"] == pytest.approx(3.0, rel=1e-6)  # stood up along it
    other = "+" + "xyz"[(axis + 1) % 3]
    assert inspect_mesh(path, up=other)["height_over_width"] == pytest.approx(1 / 3, rel=1e-6)  # lying down


TEXTURED_OBJ = """# a textured box: quads, UVs, normals, negative (relative) indices, a material
mtllib box.mtl
o box
g sides
usemtl wood
s 1
{v}
vt 0 0
vt 1 0
vt 1 1
vt 0 1
{vn}
f -8/-4/-6 -7/-3/-6 -6/-2/-6 -5/-1/-6
f 5/1/2 8/2/2 7/3/2 6/4/2
f 1/1/3 5/2/3 6/3/3 2/4/3
s off
f 2/1/4 6/2/4 7/3/4 3/4/4
f 3/1/5 7/2/5 8/3/5 4/4/5
f 5/1/6 1/2/6 4/3/6 8/4/6
"""


def test_a_textured_obj_comes_out_textured(tmp_path):
    corners = [(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1), (-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1)]
    normals = [(0, 0, 1), (0, 0, -1), (0, -1, 0), (1, 0, 0), (0, 1, 0), (-1, 0, 0)]
    text = TEXTURED_OBJ.format(v="\n".join(f"v {x} {y} {z}" for x, y, z in corners),
                               vn="\n".join(f"vn {x} {y} {z}" for x, y, z in normals))
    folder = tmp_path / "in"
    (folder / "tex").mkdir(parents=True)
    (folder / "box.obj").write_text(text)
    (folder / "box.mtl").write_text("newmtl wood\nKd 1 1 1\nmap_Kd tex/wood.png\n")
    from PIL import Image

    Image.new("RGB", (4, 4), (150, 90, 40)).save(folder / "tex" / "wood.png")
    out = tmp_path / "out"
    deform(folder / "box.obj", "a cube", None, out, figures=False, **TINY)
    result = (out / "result.obj").read_text().splitlines()
    source = text.splitlines()
    assert len(result) == len(source)
    for a, b in zip(source, result):  # every line but positions and normals is the input's
        if not a.startswith(("v ", "vn ")):
            assert a == b
    V = load_mesh(out / "result.obj").V_file
    assert np.abs(V - np.array(corners)).max() > 1e-4  # the positions are the result's
    vn = np.array([[float(x) for x in line.split()[1:]] for line in result if line.startswith("vn ")])
    np.testing.assert_allclose(np.linalg.norm(vn, axis=1), 1.0, atol=1e-6)
    assert (np.einsum("ij,ij->i", vn, np.array(normals, float)) > 0.9).all()  # still facing their sides
    assert (out / "box.mtl").read_text() == (folder / "box.mtl").read_text()
    assert (out / "tex" / "wood.png").read_bytes() == (folder / "tex" / "wood.png").read_bytes()
    snapshot = (out / "snapshots" / "iter_00004.obj").read_text().splitlines()
    assert [s for s in snapshot if s.startswith("vt")] == [s for s in source if s.startswith("vt")]
    assert (out / "best_total.obj").read_text().count("usemtl wood") == 1


def test_exr_renders_are_linear_with_alpha_and_depth(tmp_path, mesh_with_unreferenced):
    import OpenEXR

    out = tmp_path / "e"
    code = main(["deform", str(mesh_with_unreferenced), "--prompt", "a cube", "--preset", "tiny", "--out", str(out),
                 "--quiet", "--no-images", "--exr"])
    assert code == 0
    for who in ("result", "source"):
        for view in ("front", "side", "back", "top"):
            assert (out / "renders" / f"{who}_{view}.exr").is_file()
    with OpenEXR.File(str(out / "renders" / "source_front.exr"), separate_channels=True) as f:
        ch = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    assert {"R", "G", "B", "A", "Z"} <= set(ch) and ch["R"].dtype == np.float32
    hit = ch["A"] > 0
    assert 0.1 < hit.mean() < 0.9  # the sphere covers the middle of the view, not the corners
    assert (ch["Z"][~hit] == 0).all() and (ch["Z"][hit] > 0).all()
    centre = ch["Z"][16, 16]
    assert ch["Z"][hit].min() == pytest.approx(centre, rel=0.05)  # the nearest point faces the camera
    # linear radiance: the preview background 0.8 is stored as 0.8, not as its sRGB value 0.906
    assert np.median(ch["R"][~hit]) == pytest.approx(0.8, abs=0.02)


def test_location_augmentation_moves_the_model_as_the_reference_does():
    from mideform.config import DeformConfig, resolve_config
    from mideform.optimize.views import iteration_views, location_limit

    assert resolve_config("paper").aug_loc and not resolve_config("demo").aug_loc
    assert [location_limit(e) for e in (0.7, 1.0, 1.6, 2.0)] == [0.0, 1.0, 2.0, 2.0]  # 2.5·e // 2
    plain = iteration_views(DeformConfig(views=100), 0, 1.0).cameras
    moved = iteration_views(DeformConfig(views=100, aug_loc=True), 0, 1.0).cameras
    offsets = np.array([c.target for c in moved])
    assert np.abs(offsets[:, :2]).max() <= 1.0 and np.abs(offsets[:, :2]).max() > 0.9 and (offsets[:, 2] == 0).all()
    for a, b in zip(plain, moved):  # the same views, moved: direction, distance and light unchanged
        assert (a.elevation, a.azimuth, a.distance, a.fov, a.light_dir) == (b.elevation, b.azimuth, b.distance, b.fov,
                                                                           b.light_dir)
        np.testing.assert_allclose(b.origin - np.asarray(b.target), a.origin, atol=1e-12)
    assert all(c.target == (0.0, 0.0, 0.0) for c in plain)


def test_a_ply_with_colours_and_uvs_keeps_them(tmp_path):
    V, F = icosphere(2)
    n = len(V)
    rgb = (np.arange(n * 3).reshape(n, 3) % 256).astype(np.uint8)
    uv = np.stack([np.linspace(0, 1, n), np.linspace(1, 0, n)], 1).astype(np.float32)
    header = "\n".join(["ply", "format ascii 1.0", f"element vertex {n}", "property float x", "property float y",
                        "property float z", "property float nx", "property float ny", "property float nz",
                        "property uchar red", "property uchar green", "property uchar blue", "property float s",
                        "property float t", f"element face {len(F)}", "property list uchar int vertex_indices",
                        "end_header"])
    rows = [" ".join(map(str, [*V[i], *V[i], *rgb[i], *uv[i]])) for i in range(n)]
    faces = [f"3 {a} {b} {c}" for a, b, c in F]
    (tmp_path / "ball.ply").write_text(header + "\n" + "\n".join(rows + faces) + "\n")
    out = tmp_path / "o"
    deform(tmp_path / "ball.ply", "a cube", None, out, figures=False, **TINY)
    from mideform.io.ply import ply_vertex_properties

    props = ply_vertex_properties(out / "result.ply")
    assert list(props) == ["nx", "ny", "nz", "red", "green", "blue", "s", "t"]
    np.testing.assert_array_equal(np.stack([props[c] for c in ("red", "green", "blue")], 1), rgb)
    np.testing.assert_allclose(np.stack([props["s"], props["t"]], 1), uv)
    res = load_mesh(out / "result.ply").V_file
    np.testing.assert_allclose(res, load_mesh(out / "result.obj").V_file, atol=1e-12)
    N = np.stack([props[c] for c in ("nx", "ny", "nz")], 1)
    assert (np.einsum("ij,ij->i", N, res / np.linalg.norm(res, axis=1, keepdims=True)) > 0.9).all()  # recomputed


def test_silhouette_views_are_a_weighted_random_share_drawn_last():
    from mideform.config import DeformConfig
    from mideform.optimize.views import iteration_views

    all_views = iteration_views(DeformConfig(views=8, silhouette_views=1.0), 3, 1.0)
    share = iteration_views(DeformConfig(views=8, silhouette_views=0.25), 3, 1.0)
    assert all_views.silhouette_weights is None
    w = np.array(share.silhouette_weights)
    assert sorted(w) == [0.0] * 6 + [4.0] * 2  # 2 of 8 views, each standing for 4: the sum stays unbiased
    assert share.cameras == all_views.cameras and share.seeds == all_views.seeds  # drawn after everything else
    chosen = {tuple(np.flatnonzero(iteration_views(DeformConfig(views=8, silhouette_views=0.25), t, 1.0).silhouette_weights))
              for t in range(10)}
    assert len(chosen) > 3  # a different share each iteration
    odd = iteration_views(DeformConfig(views=6, silhouette_views=0.25), 0, 1.0).silhouette_weights
    assert sorted(odd) == [0.0] * 4 + [3.0] * 2  # ceil(1.5) = 2 views


def test_growing_a_framed_runs_mesh_changes_none_of_the_images_its_directional_loss_compares(monkeypatch):
    import torch

    from mideform.config import resolve_config
    from mideform.geometry.shapes import icosphere
    from mideform.guidance.clip.encoders import load_encoder
    from mideform.render.formation import ImageFormation

    V, F = icosphere(2)
    real, seen = ImageFormation.images, {}

    def watch(self, V, *args, **kw):  # the real render, kept for the test to compare
        images = real(self, V, *args, **kw)
        seen["source" if self is d.source_imaging else "mesh"] = images.detach()
        return images

    monkeypatch.setattr(ImageFormation, "images", watch)
    for cameras, unchanged in (("framed", True), ("reference", False)):
        cfg = resolve_config("tiny", prompt="a cube", base_prompt="a sphere", cameras=cameras, views=2, vc=False)
        d = assemble(V, F, cfg, prepare_guidance(cfg, encoder=load_encoder("tiny")))
        with torch.no_grad():
            d.parameterization.parameter.mul_(1.3)  # every Jacobian ×1.3: the sphere grown 1.3 times
        d.step(0)
        change = float((seen["mesh"] - seen["source"]).abs().mean())
        assert (change < 1e-3) == unchanged, (cameras, change)


def test_a_checkpoint_of_another_format_is_refused_in_one_line(tmp_path, mesh_with_unreferenced):
    import torch

    from mideform.run import apply_run

    out = tmp_path / "old"
    deform(mesh_with_unreferenced, "a cube", None, out, figures=False, **TINY)
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    ckpt["format"] = 1
    torch.save(ckpt, out / "checkpoint.pt")
    for attempt in (lambda: apply_run(out, [1.0], tmp_path / "a.obj"),
                    lambda: deform(mesh_with_unreferenced, "a cube", None, out, figures=False, resume=True, **TINY)):
        with pytest.raises(RunError, match="checkpoint format 1, this one reads 2") as err:
            attempt()
        assert "\n" not in str(err.value)
