"""--deterministic: the same command twice, in two processes and two fresh folders, writes the same bytes."""
import subprocess
import sys

import pytest

from mideform.geometry.shapes import icosphere
from mideform.io import write_obj


@pytest.mark.slow
def test_two_deterministic_runs_write_byte_identical_results(tmp_path):
    mesh = tmp_path / "sphere.obj"
    write_obj(mesh, *icosphere(2))
    results = []  # at these settings three default runs wrote three different results
    for k in range(2):
        out = tmp_path / f"run{k}"
        cmd = [sys.executable, "-m", "mideform.cli", "deform", str(mesh), "--prompt", "a tall sphere", "--base-prompt",
               "a sphere", "--preset", "tiny", "--iters", "4", "--views", "4", "--res", "64", "--spp", "4", "--deterministic",
               "--out", str(out), "--no-images", "--quiet"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        results.append((out / "result.obj").read_bytes())
    assert results[0] == results[1]
    assert results[0] != mesh.read_bytes()  # the run moved the mesh


def test_a_run_resumes_with_deterministic_or_allow_intersections_changed_but_not_its_seed(tmp_path, monkeypatch):
    import mideform.run.loop
    from mideform.geometry.shapes import icosphere as sphere
    from mideform.run import RunError, deform

    called = []  # not for real here: one Dr.Jit thread would stay for the rest of the test process
    monkeypatch.setattr(mideform.run.loop, "make_deterministic", lambda: called.append(True))

    run = dict(preset="tiny", iters=2, figures=False, progress=False)
    deform(sphere(1), "a cube", None, tmp_path / "r", **run)
    again = deform(sphere(1), "a cube", None, tmp_path / "r", resume=True, deterministic=True, allow_intersections=True,
                   **run)
    assert again["iterations_done"] == 2 and called == [True]
    with pytest.raises(RunError, match="other settings \\(seed\\)"):
        deform(sphere(1), "a cube", None, tmp_path / "r", resume=True, seed=5, **run)
