"""``benchmarks/direction_probe.py``: signed twists, and the table as the mean over camera seeds."""
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "direction_probe.py"


@pytest.fixture(scope="module")
def direction_probe():
    spec = importlib.util.spec_from_file_location("direction_probe", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow  # the script in a subprocess (10-15 s)
def test_the_table_is_the_mean_of_its_camera_seeds_with_signed_twists(direction_probe):
    from mideform.geometry.shapes import icosphere
    from mideform.guidance.clip.encoders import load_encoder

    P, F0 = icosphere(3)  # the script's own sphere
    enc = load_encoder("bundled")
    runs = [direction_probe.probe(enc, 2, 32, P, F0, "sphere", seed, (), (-30, 0, 30)) for seed in (1, 2)]
    assert [r["deformation"] for r in runs[0]] == ["-30°", "0°", "30°", "cube 25%", "cube 50%", "cube 75%"]
    # The plain shape against itself: zero but for the renderer's float noise. Not exactly 0: CI's
    # machine once gave a non-zero value (the two renders of the same mesh need not be bit-identical
    # across machines); a twist of 1° already scores 0.04-0.16 on some prompt here.
    assert max(abs(v) for k, v in runs[0][1].items() if k.startswith("dir")) < 1e-3
    assert runs[0][0]["cos 'a twisted sphere'"] != runs[1][0]["cos 'a twisted sphere'"]  # the seeds' cameras differ
    out = subprocess.run([sys.executable, str(SCRIPT), "--views", "2", "--res", "32", "--twists", "-30", "0", "30",
                          "--stretches", "--seeds", "1", "2"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    row = next(line for line in out.stdout.splitlines() if line.startswith("| -30° |"))
    mean = np.mean([r[0]["cos 'a twisted sphere'"] for r in runs])
    header = next(line for line in out.stdout.splitlines() if line.startswith("| deformation |"))
    col = [c.strip() for c in header.strip("|").split("|")].index("cos 'a twisted sphere'")
    assert float(row.strip("|").split("|")[col]) == pytest.approx(mean, abs=1e-4)


def test_a_grown_shape_and_its_plain_shape_look_alike_as_a_run_frames_them(direction_probe):
    """Framed views of the whole shape grown ×1.2 show it as they show the plain shape (every cosine
    the same), and the plain shape framed to its own size, as a run frames its source, looks as the
    grown one does: no directional term sees a change (before runs did that, "a twisted chair"
    scored a grown chair1 0.116)."""
    from mideform.geometry.shapes import icosphere
    from mideform.guidance.clip.encoders import load_encoder

    P, F0 = icosphere(3)
    stretched, plain, grown = direction_probe.probe(load_encoder("bundled"), 2, 32, P, F0, "sphere", 1, (1.25,), (0,),
                                                    (1.2,))[:3]
    assert stretched["deformation"] == "×1.25" and plain["deformation"] == "0°"
    assert grown["deformation"] == "grown ×1.2"
    assert all(grown[k] == pytest.approx(plain[k], abs=1e-4) for k in plain if k.startswith("cos"))
    assert max(abs(v) for k, v in grown.items() if k.startswith("dir")) < 0.01
    assert max(abs(v) for k, v in stretched.items() if k.startswith("dir")) > 0.05  # a real change is seen


@pytest.mark.slow  # the script in a subprocess (10-15 s)
def test_a_runs_own_mesh_is_scored_in_its_sources_frame_and_a_strangers_is_refused(tmp_path):
    """``--runs``: a mesh a run wrote from ``--mesh`` is brought into the source's normalised frame, so
    the source's own file scores as the plain shape (no change on any direction) and a twisted copy
    does not; a mesh of other vertices is refused in one line."""
    from mideform.geometry.shapes import icosphere
    from mideform.io.writers import write_obj
    from training.families import twist_about_y

    P, F0 = icosphere(2)
    src, same, twisted, other = (tmp_path / f"{n}.obj" for n in ("src", "same", "twisted", "other"))
    V = P * [3.0, 2.0, 1.0] + [1.0, 5.0, 0.0]  # not normalised, not round about y: the probe must bring it back
    write_obj(src, V, F0)
    write_obj(same, V, F0)
    write_obj(twisted, twist_about_y(V - [1.0, 0.0, 0.0], np.radians(90)) + [1.0, 0.0, 0.0], F0)
    write_obj(other, *icosphere(1))
    args = [sys.executable, str(SCRIPT), "--views", "2", "--res", "32", "--mesh", str(src), "--noun", "vase",
            "--twists", "0", "--stretches", "--grows", "--attributes", "twisted"]
    out = subprocess.run(args + ["--runs", str(same), str(twisted)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = {line.split("|")[1].strip(): [float(v) for v in line.strip().strip("|").split("|")[1:]]
            for line in out.stdout.splitlines() if line.startswith("| ") and not line.startswith("| deformation")}
    same, twisted = f"{tmp_path.name}/same", f"{tmp_path.name}/twisted"  # each row named by its folder and file
    assert set(rows) == {"0°", same, twisted}
    assert rows[same] == pytest.approx(rows["0°"], abs=1e-4) and rows[same][-1] == pytest.approx(0.0, abs=1e-4)
    assert abs(rows[twisted][-1]) > 0.01
    bad = subprocess.run(args + ["--runs", str(other)], capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and bad.stderr.strip().splitlines()[-1] == \
        f"{other} has 42 vertices, {src} 162: --runs needs meshes a run wrote from --mesh"


def test_each_row_costs_what_the_runs_identity_regulariser_charges_for_it(direction_probe):
    """The cost column is α·(identity loss of the deformed mesh's Jacobians G·V, less the source's):
    nothing for the plain shape, more for a larger twist, and α times the loss's own change."""
    import igl
    import torch

    from mideform.geometry.jacobians import unstack
    from mideform.geometry.shapes import icosphere
    from mideform.guidance.clip.encoders import load_encoder
    from mideform.optimize.losses import identity_loss
    from training.families import twist_about_y

    P, F0 = icosphere(2)
    rows = direction_probe.probe(load_encoder("bundled"), 2, 32, P, F0, "vase", 1, (1.25,), (0, 15, 30), (),
                                 attributes=("twisted",), alpha=2.0)
    cost = {r["deformation"]: r["identity cost (α 2)"] for r in rows}
    assert cost["0°"] == pytest.approx(0.0, abs=1e-12)
    assert cost["30°"] > cost["15°"] > 0.0 and cost["×1.25"] > 0.0
    G = igl.grad(P, F0)
    J = [unstack(torch.from_numpy(np.asarray(G @ V)), len(F0)) for V in (P, twist_about_y(P, np.radians(30)))]
    assert cost["30°"] == pytest.approx(2.0 * float(identity_loss(J[1]) - identity_loss(J[0])), rel=1e-9)


@pytest.mark.slow  # the script in a subprocess (10-15 s)
def test_every_weights_file_gets_its_own_table():
    """``--weights A B`` prints a table for each (the second used to be scored with the first's rows
    as its run meshes)."""
    from mideform.guidance.clip.encoders.specs import BUNDLED_WEIGHTS

    out = subprocess.run([sys.executable, str(SCRIPT), "--views", "2", "--res", "32", "--twists", "0", "30",
                          "--stretches", "--grows", "--weights", str(BUNDLED_WEIGHTS), str(BUNDLED_WEIGHTS)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    tables = [line for line in out.stdout.splitlines() if line.startswith("| 30° |")]
    assert len(tables) == 2 and tables[0] == tables[1]  # the same weights, the same cameras: the same row


def test_random_smooth_deformations_cost_what_is_asked_and_their_rows_are_the_mean_and_highest_of_the_draws(
        direction_probe):
    """``smooth_noise`` scales a random smooth displacement to the asked identity cost; ``--noise``'s
    two rows are the mean and the highest of its draws, each scored as a run's mesh would be."""
    from mideform.geometry.shapes import icosphere
    from mideform.guidance.clip.encoders import load_encoder

    P, F0 = icosphere(2)
    cost = direction_probe.identity_cost(P, F0, 4.5)
    draws = [direction_probe.smooth_noise(P, cost, 0.03, np.random.default_rng(k)) for k in range(2)]
    for V in draws:
        assert cost(V) == pytest.approx(0.03, rel=1e-6)
    assert not np.allclose(draws[0], draws[1])
    enc = load_encoder("bundled")
    rows = direction_probe.probe(enc, 2, 32, P, F0, "vase", 1, (), (), (), attributes=("twisted",), noise=(0.03,),
                                 noise_draws=2)
    as_runs = direction_probe.probe(enc, 2, 32, P, F0, "vase", 1, (), (), (), attributes=("twisted",),
                                    runs=[(f"draw {k}", V) for k, V in enumerate(draws)])
    by_name = {r["deformation"]: r for r in rows}
    assert list(by_name) == ["noise 0.03 (mean of 2)", "noise 0.03 (highest of 2)"]
    scores = [r["dir 'a twisted vase'"] for r in as_runs]
    assert scores[0] != pytest.approx(scores[1])
    assert by_name["noise 0.03 (mean of 2)"]["dir 'a twisted vase'"] == pytest.approx(np.mean(scores), abs=1e-6)
    assert by_name["noise 0.03 (highest of 2)"]["dir 'a twisted vase'"] == pytest.approx(max(scores), abs=1e-6)
