"""No new self-intersections in what a run writes: deform's result and best meshes, apply's strengths."""
import json

import numpy as np
import torch
from conftest import vertex_run

import mideform.run.loop
from mideform.cli import main
from mideform.geometry import normalize
from mideform.geometry.intersections import new_pairs
from mideform.geometry.shapes import cube
from mideform.io import load_mesh, mesh_from_arrays, write_obj
from mideform.run.outputs import untangled

TINY = dict(preset="tiny", iters=1, views=2, res=16, spp=1, progress=False, figures=False)


def two_cubes():
    """Two cubes of side 1, 0.5 apart along x."""
    V, F = cube(1, size=1.0)
    return np.vstack([V - [0.75, 0, 0], V + [0.75, 0, 0]]), np.vstack([F, F + len(V)])


def pushed(V, amount):
    """The left cube moved right by ``amount``: from 0.5 on, it enters the right one."""
    V = V.copy()
    V[: len(V) // 2, 0] += amount
    return V


def line(V0, V1):
    """The mesh at strength t, one number or one per vertex."""
    return lambda t: V0 + np.reshape(t, (-1, 1)) * (V1 - V0)


def test_untangled_backs_off_to_just_before_the_cubes_touch():
    V, F = two_cubes()
    loaded = mesh_from_arrays(V, F)
    V_unit, transform = normalize(V)
    target = transform.apply(pushed(V, 1.0))
    _, record = untangled(loaded, transform, V_unit, line(V_unit, target))
    s = record["s"]
    # contact at t = 0.5 (the gap); the written mesh is checked clean, 1/64 further is not
    assert 0.5 - 1 / 64 <= s <= 0.5 and record["s_dirty"] <= s + 1 / 64 and record["new_pairs_before"] > 0
    assert record["new_pairs_after"] == 0 and not record["allowed"]
    V_allowed, kept = untangled(loaded, transform, V_unit, line(V_unit, target), allow=True)
    assert kept["s"] == 1.0 and kept["new_pairs_after"] == kept["new_pairs_before"] == record["new_pairs_before"]
    np.testing.assert_array_equal(V_allowed, line(V_unit, target)(1.0))


def test_a_result_that_intersects_itself_is_written_where_it_does_not(tmp_path, monkeypatch, capsys):
    V, F = two_cubes()
    path = tmp_path / "cubes.obj"
    write_obj(path, V, F)
    loaded = load_mesh(path)
    V_unit, transform = normalize(loaded.V)
    crossing = transform.apply(pushed(loaded.V, 1.0))  # what the run "made": the cubes overlapping

    def made(d):  # the offsets that give it, so that the mesh and its parameter agree
        with torch.no_grad():
            d.parameterization.parameter.copy_(torch.from_numpy(crossing) - d.parameterization.V0)
        return crossing

    monkeypatch.setattr(mideform.run.loop, "_current_vertices", made)
    summary = mideform.run.deform(path, "a cube", None, tmp_path / "run", param="vertices", **TINY)
    record = summary["intersections"]
    assert record["new_pairs_before"] > 0 and record["new_pairs_after"] == 0 and 0.5 - 1 / 64 <= record["s"] <= 0.5
    written = load_mesh(tmp_path / "run" / "result.obj").V_file
    assert len(new_pairs(V, written, F)) == 0
    further = V + (record["s_dirty"] - 0.0) * (pushed(V, 1.0) - V)
    assert len(new_pairs(V, further, F)) > 0  # at most 1/64 further along, it would intersect
    err = capsys.readouterr().err
    assert sum("new self-intersection moved back locally" in line for line in err.splitlines()) == 1
    saved = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert saved["intersections"]["s"] == record["s"] and "intersections" in saved["best"]["clip"]


def test_allow_intersections_keeps_the_raw_result(tmp_path, monkeypatch):
    V, F = two_cubes()
    path = tmp_path / "cubes.obj"
    write_obj(path, V, F)
    loaded = load_mesh(path)
    V_unit, transform = normalize(loaded.V)
    crossing = transform.apply(pushed(loaded.V, 1.0))
    monkeypatch.setattr(mideform.run.loop, "_current_vertices", lambda d: crossing)
    summary = mideform.run.deform(path, "a cube", None, tmp_path / "run", allow_intersections=True, **TINY)
    assert summary["intersections"]["s"] == 1.0 and summary["intersections"]["new_pairs_after"] > 0
    np.testing.assert_allclose(load_mesh(tmp_path / "run" / "result.obj").V_file, pushed(V, 1.0), atol=1e-9)


def test_a_source_that_intersects_itself_keeps_its_own_and_gets_none_new(tmp_path, monkeypatch):
    V, F = two_cubes()
    V = pushed(V, 0.7)  # the source already overlaps
    path = tmp_path / "overlap.obj"
    write_obj(path, V, F)
    loaded = load_mesh(path)
    _, transform = normalize(loaded.V)
    lifted = V.copy()
    lifted[:, 1] *= 1.5  # the same overlap, taller: the same faces cross, none that did not
    monkeypatch.setattr(mideform.run.loop, "_current_vertices", lambda d: transform.apply(lifted))
    summary = mideform.run.deform(path, "a cube", None, tmp_path / "run", **TINY)
    record = summary["intersections"]
    assert record["source_pairs"] > 0
    written = load_mesh(tmp_path / "run" / "result.obj").V_file
    assert len(new_pairs(V, written, F)) == 0
    assert record["s"] == 1.0 and record["new_pairs_before"] == 0  # its own pairs are not new: kept as made


def test_apply_lowers_a_strength_that_would_intersect_and_reports_it(tmp_path, capsys):
    V, F = two_cubes()
    _, ckpt = vertex_run(tmp_path, V, F)
    D = torch.zeros_like(ckpt["state"]["parameter"])
    D[: len(V) // 2, 0] = 0.3  # unit frame (scale 0.8): the left cube 0.375 right of where it was; the gap is 0.5
    ckpt["state"]["parameter"] = D
    torch.save(ckpt, tmp_path / "run" / "checkpoint.pt")
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "run"), "--strength", "1,2", "--out", str(tmp_path / "s.obj"),
                 "--no-images"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "lowest strength" not in out[0] and "lowest strength" in out[1]  # 1: clean; 2: into the other
    written = float(out[1].split("lowest strength ")[1].split(" ")[0])
    assert 4 / 3 - 2 / 64 <= written <= 4 / 3  # the cubes touch at 0.5 / 0.375; the search is to 1/64 of 2
    assert len(new_pairs(V, load_mesh(tmp_path / "s_s2.obj").V_file, F)) == 0
    assert main(["apply", str(tmp_path / "run"), "--strength", "2", "--out", str(tmp_path / "raw.obj"),
                 "--no-images", "--allow-intersections"]) == 0
    assert "kept" in capsys.readouterr().out
    assert len(new_pairs(V, load_mesh(tmp_path / "raw.obj").V_file, F)) > 0


def test_apply_refuses_an_out_file_of_another_format(tmp_path, capsys):
    V, F = two_cubes()
    path = tmp_path / "cubes.obj"
    write_obj(path, V, F)
    assert main(["deform", str(path), "--prompt", "a cube", "--preset", "tiny", "--iters", "1", "--res", "16",
                 "--views", "2", "--out", str(tmp_path / "run"), "--no-images", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "run"), "--strength", "1", "--out", str(tmp_path / "x.glb")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ".obj" in err and not (tmp_path / "x.glb").exists()
