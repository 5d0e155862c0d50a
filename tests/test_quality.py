"""The whole pipeline does what it should, with the shipped bundled encoder (a short version of
``benchmarks/quality.py``; the full one runs 3 seeds at the demo preset's length), and the
benchmark's results file: statistics over seeds, pooling, the Markdown table (hand-made values)."""
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mideform.io import load_mesh, write_obj
from mideform.evaluate.metrics import aspect_ratio, chamfer_to_cube, self_intersections
from mideform.run import deform
from mideform.geometry.shapes import icosphere

SOURCE = icosphere(3)  # 1,280 faces
ITERS = 60  # of the demo preset's 200; the thresholds below are about half the full run's effect
SHORT = dict(preset="demo", iters=ITERS, progress=False, figures=False)
CUBE_MIN_REDUCTION = 0.15  # Chamfer distance to a unit cube, the mesh scaled to unit volume
PROPORTION_MIN = 1.15  # height/width ratio, up for "tall", down for "flat"


def _run(tmp_path, prompt, name, **settings):
    summary = deform(SOURCE, prompt, "a sphere", tmp_path / name, **dict(SHORT, **settings))
    return load_mesh(tmp_path / name / "result.obj").V, summary


@pytest.fixture(scope="module")
def quality():
    spec = importlib.util.spec_from_file_location("quality", Path(__file__).resolve().parents[1] / "benchmarks"
                                                  / "quality.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def cube_result(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("q"), "a cube", "cube")


@pytest.mark.slow
def test_a_cube_moves_the_sphere_towards_a_cube(cube_result):
    V0, F = SOURCE
    reduction = 1 - chamfer_to_cube(cube_result[0], F) / chamfer_to_cube(V0, F)
    assert reduction > CUBE_MIN_REDUCTION, f"Chamfer to a cube reduced by only {100 * reduction:.1f} %"


@pytest.mark.slow
@pytest.mark.parametrize("word, sign", [("tall", 1), ("flat", -1)])
def test_tall_and_flat_change_the_proportions(tmp_path, word, sign):
    V, _ = _run(tmp_path, f"a {word} sphere", word)
    ratio = aspect_ratio(V) / aspect_ratio(SOURCE[0])
    assert np.log(ratio) * sign > np.log(PROPORTION_MIN), f"'a {word} sphere': height/width ×{ratio:.3f}"


@pytest.mark.slow
def test_vertex_offsets_intersect_themselves_where_jacobians_do_not_and_the_result_is_moved_off(tmp_path, cube_result):
    """Vertex offsets at the full step size (lr_decay 0) fold faces into the mesh within 60
    iterations; the Jacobians' run (the cube test's) adds no self-intersecting pair. What is written
    adds none either way: the vertex offsets' result is moved back along the line from the source.

    The vertex offsets' run is ``--deterministic`` in a process of its own: how many pairs a default
    run folds at 60 iterations varies with the thread timing (10 to 21 here, and once none), and one
    Dr.Jit thread would slow the rest of this process."""
    mesh = tmp_path / "sphere.obj"
    write_obj(mesh, *SOURCE)
    out = tmp_path / "vertices"
    cmd = [sys.executable, "-m", "mideform.cli", "deform", str(mesh), "--prompt", "a cube", "--base-prompt", "a sphere",
           "--preset", "demo", "--iters", str(ITERS), "--param", "vertices", "--lr-decay", "0", "--deterministic",
           "--out", str(out), "--no-images", "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    record = json.loads((out / "summary.json").read_text())["intersections"]
    jacobians = cube_result[1]["intersections"]
    assert jacobians["new_pairs_before"] == 0 and jacobians["s"] == 1.0
    assert record["new_pairs_before"] > 0 and record["s"] < 1.0
    V_vertices = load_mesh(out / "result.obj").V
    assert self_intersections(V_vertices, SOURCE[1])["pairs"] == 0
    assert self_intersections(cube_result[0], SOURCE[1])["pairs"] == 0


def _gis(faces, mean, std, volume):
    return {"area_ratio_mean": mean, "area_ratio_std": std, "faces": faces, "excluded_source_faces": 0,
            "volume_ratio": volume, "source_volume": 4.0, "result_volume": 4.0 * (volume or 0.0), "scale": 1.0}


def _record(seed, value, si, gis, **extra):
    return {"seed": seed, "dir": f"out/s{seed}", "wall_time_s": 10.0 + seed, "run_wall_time_s": 9.0 + seed,
            "iterations": 2, "value": value, "self_intersecting_faces_%": si, "intersecting_pairs": int(si),
            "geometry_in_style": gis, **extra}


def test_spread_is_the_sample_std_and_the_range(quality):
    # 1, 2, 4: mean 7/3, squared deviations 16/9 + 1/9 + 25/9 = 42/9 over n − 1 = 2: 7/3
    s = quality.spread([1.0, 2.0, 4.0])
    assert s == {"values": [1.0, 2.0, 4.0], "mean": pytest.approx(7 / 3), "std": pytest.approx((7 / 3) ** 0.5),
                 "min": 1.0, "max": 4.0}
    assert quality.spread([3.0])["std"] is None  # one seed has no spread
    with pytest.raises(ValueError, match="non-empty"):
        quality.spread([])


def test_a_row_pools_its_runs_as_geometry_in_style_does(quality):
    """Seed 0: 2 faces of area ratios 1 and 3 (mean 2, std 1); seed 1: 6 faces of ratio 5; volume ratios 0.5, 1.5."""
    runs = [_record(0, 10.0, 0.0, _gis(2, 2.0, 1.0, 0.5)),
            _record(1, 14.0, 2.0, _gis(6, 5.0, 0.0, 1.5), intersections={"s": 0.96875, "new_pairs_before": 3,
                                                                       "new_pairs_after": 0})]
    row = quality.result_row("ablation", "a cube", "Chamfer reduction %", "chamfer_reduction_%", runs,
                             before=0.12, variant="vertices", options={"param": "vertices"})
    assert row["seeds"] == [0, 1] and row["values"] == [10.0, 14.0]
    assert row["mean"] == 12.0 and row["std"] == pytest.approx(8 ** 0.5) and (row["min"], row["max"]) == (10, 14)
    assert row["self_intersecting_faces_%"]["mean"] == 1.0
    gis = row["geometry_in_style"]
    ratios = [1.0, 3.0, *[5.0] * 6]
    assert gis["area_ratio_mean"] == pytest.approx(np.mean(ratios)) == 34 / 8  # faces weigh, not runs (3.5)
    assert gis["area_ratio_std"] == pytest.approx(np.std(ratios))
    assert gis["volume_ratio_mean"] == pytest.approx(1.0) and gis["volume_ratio_std"] == pytest.approx(0.5)  # ddof=0
    assert gis["faces"] == 8 and gis["rows"] == 2
    assert row["runs"][1]["intersections"]["s"] == 0.96875 and "intersections" not in row["runs"][0]
    json.dumps(row)  # plain JSON all through


def test_quality_table_renders_the_results_file(quality):
    clean = {"s": 1.0, "new_pairs_before": 0, "new_pairs_after": 0}
    runs = [_record(0, 1.0, 0.0, _gis(2, 2.0, 1.0, 0.5), intersections=clean),
            _record(1, 2.0, 0.0, _gis(6, 5.0, 0.0, 1.5), intersections={"s": 0.96875, "new_pairs_before": 3}),
            _record(2, 4.0, 3.0, _gis(4, 1.0, 0.0, None), intersections=clean)]
    rows = [quality.result_row("tall", "a tall sphere", "height/width", "height_width", runs, before=1.0),
            quality.result_row("ablation", "a cube", "Chamfer reduction %", "chamfer_reduction_%", runs[:1],
                               variant="no-vc", options={"vc": False}),
            quality.result_row("ablation", "a tall sphere", "height/width", "height_width", runs,  # the same runs
                               variant="jacobians")]
    results = {"command": "python benchmarks/quality.py --seeds 0 1 2", "mideform_version": "9.9",
               "settings": {"seeds": [0, 1, 2]}, "rows": json.loads(json.dumps(rows))}
    lines = quality.quality_table(results).splitlines()
    assert lines[0].startswith("| prompt | measure | mean | spread")
    assert len(lines) == 2 + 2 + 2 and lines[4] == ""  # the row of the same runs again is left out
    # mean 7/3, std √(7/3) = 1.528; self-intersections 0, 0, 3: mean 1 ± √3; areas pooled over 12 faces:
    # (2·2 + 6·5 + 4·1)/12 = 3.167; volume ratios of the two runs with one: 1 ± 0.5
    assert lines[2] == ("| a tall sphere | height/width | 2.333 | ± 1.53; 1 – 4 | 0: 1, 1: 2, 2: 4 | 1 ± 1.73 | "
                        "seed 1: 0.969 (3 pairs) | "
                        f"3.167 / {np.std([1, 3, *[5] * 6, 1, 1, 1, 1]):.3f} | 1.000 ± 0.500 |")
    assert lines[3] == "| a cube, `--no-vc` | Chamfer reduction % | 1 | – | 0: 1 | 0 | 1 | 2.000 / 1.000 | 0.500 ± 0.000 |"
    assert lines[5] == "Made by `python benchmarks/quality.py --seeds 0 1 2` (mideform 9.9, seeds 0 1 2)."


def test_a_run_moved_back_locally_is_shown_with_what_it_kept(quality):
    local = {"s": 0.41, "mode": "local", "full_strength_share": 0.96, "kept": 0.93, "new_pairs_before": 12}
    runs = [_record(0, 1.0, 0.0, _gis(2, 2.0, 1.0, 0.5), intersections=local)]
    row = quality.result_row("tall", "a tall sphere", "height/width", "height_width", runs, before=1.0)
    line = quality.quality_table({"rows": [row]}).splitlines()[2]
    assert "seed 0: local, 96 % of faces at 1, kept 0.93 (lowest 0.410)" in line


@pytest.mark.slow
def test_the_benchmark_writes_its_results_file(quality, tmp_path):
    results = quality.main(["--iters", "2", "--seeds", "0", "--only", "tall", "--out", str(tmp_path / "runs"),
                            "--json", str(tmp_path / "q.json")])
    saved = json.loads((tmp_path / "q.json").read_text())
    assert saved == json.loads(json.dumps(results))
    assert [r["prompt"] for r in saved["rows"]] == ["a tall sphere"] and saved["rows"][0]["values"]
    run = saved["rows"][0]["runs"][0]
    assert run["iterations"] == 2 and run["wall_time_s"] > 0 and run["geometry_in_style"]["faces"] == 1280
    assert saved["command"].endswith("--json " + str(tmp_path / "q.json")) and saved["config"]["iters"] == 2
    assert "a tall sphere | height/width" in quality.quality_table(saved)
