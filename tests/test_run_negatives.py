"""training/run_negatives.py: the model's own short runs on procedural objects, kept as negatives."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mideform.evaluate.metrics import twist
from mideform.guidance.encoders import load_encoder
from training.objects import attribute_mesh
from training.run_negatives import mine, read_negatives

SCRIPT = Path(__file__).resolve().parent.parent / "training" / "run_negatives.py"


@pytest.fixture(scope="module")
def mined():
    return mine(load_encoder("tiny"), 2, seed=5, iters=4, snap_every=2, views=2, families=("chair", "vase"),
                max_twist=1e9, log=lambda line: None)


def test_mined_negatives_are_the_snapshots_of_a_run_on_each_objects_own_plain_mesh(mined, tmp_path):
    np.savez_compressed(tmp_path / "neg.npz", **mined)
    objs = read_negatives(tmp_path / "neg.npz")
    assert [o["family"] for o in objs] == ["chair", "vase"]
    for o in objs:
        plain = attribute_mesh(o["V0"], o["F"], None, None, turn=o["turn"])  # the run's source
        assert o["runs"].shape == (2, *plain.shape) and o["iters"].tolist() == [2, 4]
        assert all(np.abs(r - plain).max() > 1e-4 for r in o["runs"])  # the run moved it
        assert np.abs(o["runs"]).max() == pytest.approx(1.0)  # kept normalised, as the contrast renders them
        assert np.allclose(o["twist"], [twist(plain, r) for r in o["runs"]], atol=1e-6)


def test_snapshots_twisted_past_the_limit_are_not_kept_and_an_object_without_any_is_left_out():
    kept = mine(load_encoder("tiny"), 1, seed=5, iters=2, snap_every=2, views=2, families=("chair",),
                max_twist=0.0, log=lambda line: None)
    assert kept == {}


@pytest.mark.parametrize("flags, message", [
    (["--objects", "0"], "--objects must be at least 1, got 0"),
    (["--families", "chair", "giraffe"],
     "unknown object families giraffe; choose from chair, table, stool, vase, cup, bottle, lamp, animal, cow"),
])
def test_bad_mining_settings_are_refused_in_one_line(tmp_path, flags, message):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--out", str(tmp_path / "n.npz"), *flags],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and proc.stderr.strip() == message
    assert not (tmp_path / "n.npz").exists()
