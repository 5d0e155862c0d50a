"""The bundled-model training script runs end to end and writes weights the encoder loads."""
import json
import subprocess
import sys
from pathlib import Path

import torch

from mideform.encoders.clip import ClipEncoder

SCRIPT = Path(__file__).parents[1] / "training" / "train_bundled.py"


def test_training_script_writes_loadable_weights(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "3", "--shapes", "8", "--held-out", "4",
                           "--held-out-instances", "1", "--eval-every", "0", "--batch", "8", "--res", "32",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    meta = json.loads((tmp_path / "bundled.json").read_text())
    assert len(meta["data"]["held_out_captions"]) == 4
    assert not set(meta["data"]["held_out_captions"]) & set(meta["data"]["train_captions"])
    assert meta["curve"] and {"image_to_text_R@1", "text_to_image_R@5"} <= set(meta["scores"]["held_out_captions"])
    size_mb = (tmp_path / "bundled.safetensors").stat().st_size / 1e6
    assert size_mb <= 20
    enc = ClipEncoder("bundled", str(tmp_path / "bundled.safetensors"), config=meta["model_config"])
    assert enc.encode_image(torch.rand(1, 3, 64, 64)).shape == (1, meta["model_config"]["embed_dim"])
    assert enc.patch_tokens(torch.rand(1, 3, 64, 64), stride=8).shape[1:3] == (15, 15)


def test_training_goes_on_from_earlier_weights_and_records_the_chain(tmp_path):
    common = ["--steps", "2", "--shapes", "6", "--held-out", "4", "--held-out-instances", "1", "--eval-every", "0",
              "--batch", "6", "--res", "32"]
    first = subprocess.run([sys.executable, str(SCRIPT), *common, "--rounded", "0", "--out", str(tmp_path / "a")],
                           capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    second = subprocess.run([sys.executable, str(SCRIPT), *common, "--init", str(tmp_path / "a" / "bundled.safetensors"),
                             "--out", str(tmp_path / "b")], capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr[-2000:]
    meta = json.loads((tmp_path / "b" / "bundled.json").read_text())
    first_meta = json.loads((tmp_path / "a" / "bundled.json").read_text())
    assert meta["init"]["settings"]["rounded"] == 0 and meta["init"]["settings"]["steps"] == 2
    assert meta["init"]["scores_shipped"] == first_meta["scores_shipped"]
    md = (tmp_path / "b" / "bundled.md").read_text()
    assert "Trained in stages" in md and "--rounded 0" in md and "--init " in md
    missing = subprocess.run([sys.executable, str(SCRIPT), *common, "--init", str(tmp_path / "nope.safetensors"),
                              "--out", str(tmp_path / "c")], capture_output=True, text=True, timeout=600)
    assert missing.returncode != 0 and "no such weights file" in missing.stderr
