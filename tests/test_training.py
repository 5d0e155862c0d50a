"""The bundled-model training script runs end to end and writes weights the encoder loads."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mideform.guidance.encoders.clip import ClipEncoder

SCRIPT = Path(__file__).parents[1] / "training" / "train_bundled.py"


def test_training_script_writes_loadable_weights(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "3", "--shapes", "8", "--held-out", "4",
                           "--held-out-instances", "1", "--eval-every", "0", "--batch", "8", "--res", "32",
                           "--mild", "0.5", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    meta = json.loads((tmp_path / "bundled.json").read_text())
    assert meta["settings"]["mild"] == 0.5 and "at a mild strength" in (tmp_path / "bundled.md").read_text()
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
    assert "Trained in stages, each starting from the weights of the one before" in md and "--rounded 0" in md
    assert str(tmp_path / "a") not in md  # the stage before's output path was that day's; reproduce.py chains them
    missing = subprocess.run([sys.executable, str(SCRIPT), *common, "--init", str(tmp_path / "nope.safetensors"),
                              "--out", str(tmp_path / "c")], capture_output=True, text=True, timeout=600)
    assert missing.returncode != 0 and "no such weights file" in missing.stderr


def test_rounded_captions_label_plain_flat_faced_shapes_by_their_edges():
    import importlib.util

    import numpy as np

    spec = importlib.util.spec_from_file_location("train_bundled", SCRIPT)
    tb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tb)

    plain, held = tb.split_combos(4, 0)
    train, held_rc = tb.split_combos(4, 0, rounded_captions=12)
    assert held_rc == held and train[:len(plain)] == plain  # old captions keep their indices
    assert [c[3] for c in train[len(plain):]] == ["a rounded cube", "a rounded cylinder", "a rounded cone",
                                                 "a rounded pyramid"]
    sr = tb.ShapeRenderer.__new__(tb.ShapeRenderer)  # edges() needs no renderer
    sr.rounded, sr.rounded_captions = 2 / 3, 12.0
    rng = np.random.default_rng(0)
    cube, rounded_cube = ("box", None, None, "a cube"), ("box", None, None, "a rounded cube")
    sharp = [sr.edges(cube, rng) for _ in range(60)]
    soft = [sr.edges(rounded_cube, rng) for _ in range(60)]
    assert all(p >= 12 for p in sharp) and any(np.isinf(p) for p in sharp)
    assert all(4 <= p < 12 for p in soft)
    assert sr.edges(("box", "tall", None, "a tall box"), rng) is None  # others draw their own
    assert sr.edges(("sphere", None, None, "a sphere"), rng) is None
    sr.rounded_captions = 0.0
    assert sr.edges(cube, rng) is None  # off: as before
    # --plain-shapes: the extra shapes come from the captions without size or modifier only
    imgs, labels = tb.make_images(train, 0, 1, 16, 1, 0, "test", rounded_captions=12, plain_shapes=6)
    extra = labels[len(train):]
    assert len(imgs) == len(train) + 6 and all(train[k][1] is None and train[k][2] is None for k in extra)


def test_training_on_objects_with_generic_captions_scores_every_split(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "2", "--shapes", "6", "--objects", "9",
                           "--held-out", "4", "--held-out-objects", "3", "--generic", "0.3", "--held-out-instances", "1",
                           "--eval-every", "0", "--batch", "6", "--res", "32", "--views", "1",
                           "--reference-meshes", str(tmp_path / "none"), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-2000:]
    meta = json.loads((tmp_path / "bundled.json").read_text())
    train, held = meta["data"]["train_captions"], meta["data"]["held_out_captions"]
    assert {"a tall chair", "a twisted vase", "a bumpy cow", "a tall object", "an object", "a cube"} <= set(train)
    assert len(held) == 4 + 3 and not set(held) & set(train)
    assert sum(c.split()[-1] not in ("box", "sphere", "cylinder", "cone", "torus", "pyramid", "capsule", "disc")
               for c in held) == 3  # three of them are the objects'
    assert set(meta["scores"]) == {"held_out_captions", "seen_captions_new_shapes", "held_out_object_captions",
                                   "seen_object_captions_new_shapes", "held_out_parameter_ranges", "generic_captions"}
    assert meta["scores"]["generic_captions"]["n_captions"] == 35  # 5 sizes (with none) × 7 modifiers (with none)
    md = (tmp_path / "bundled.md").read_text()
    assert "CC0" in md and "spot" in md and "--objects 9" in md and "--generic 0.3" in md


def test_training_with_warps_distinct_deformations_low_twists_and_warped_contrasts_reports_them(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "2", "--shapes", "6", "--objects", "9",
                           "--held-out", "4", "--held-out-objects", "3", "--held-out-instances", "1", "--pairs", "4",
                           "--pair-batch", "2", "--warp-pairs", "3", "--warp-off", "2", "--distinct-deforms", "1",
                           "--low-twists", "0.5", "--contrast", "2", "--contrast-warps",
                           "--eval-every", "0", "--batch", "6", "--res", "32", "--views", "1",
                           "--reference-meshes", str(tmp_path / "none"), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-2000:]
    meta = json.loads((tmp_path / "bundled.json").read_text())
    assert all("warp_loss" in c and "distinct_loss" in c for c in meta["curve"])
    md = (tmp_path / "bundled.md").read_text()
    assert "--warp-pairs 3 --warp-off 2.0" in md and "3 objects were rendered plain and with a part warped" in md
    assert "--distinct-deforms 1.0 --distinct-margin 0.2" in md and "held at a cosine of at most 0.2" in md
    assert "--low-twists 0.5" in md and "50% of the objects' \"a twisted X\" images were twisted 9–92°" in md
    assert all("contrast_loss" in c for c in meta["curve"])
    assert "--contrast 2 --contrast-weight 1.0 --contrast-warps" in md and "twisted and with a part warped" in md


def _train_with_contrasts(tmp_path, *third) -> str:
    """bundled.md of a one-step training run with two contrast triplets whose third image ``third``
    (train_bundled.py's flags) chooses; asserts the run succeeded and reported a contrast loss at every step."""
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "1", "--shapes", "6", "--objects", "9",
                           "--held-out", "4", "--held-out-objects", "3", "--held-out-instances", "1", "--pairs", "4",
                           "--pair-batch", "2", "--contrast", "2", *third, "--eval-every", "0",
                           "--batch", "6", "--res", "32", "--views", "1",
                           "--reference-meshes", str(tmp_path / "none"), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-2000:]
    meta = json.loads((tmp_path / "bundled.json").read_text())
    assert all("contrast_loss" in c for c in meta["curve"])
    return (tmp_path / "bundled.md").read_text()


def test_training_with_noised_contrasts_reports_them(tmp_path):
    md = _train_with_contrasts(tmp_path, "--contrast-noise")
    assert "--contrast 2 --contrast-weight 1.0 --contrast-noise" in md
    assert "twisted and moved by a random smooth displacement" in md and "part warped" not in md


def test_training_with_run_contrasts_reports_them(tmp_path):
    from mideform.guidance.encoders import load_encoder
    from training.run_negatives import mine

    np.savez_compressed(tmp_path / "neg.npz", **mine(load_encoder("tiny"), 1, iters=2, snap_every=2, views=2,
                                                      families=("chair",), max_twist=1e9, log=lambda line: None))
    md = _train_with_contrasts(tmp_path, "--contrast-runs", str(tmp_path / "neg.npz"))
    assert f"--contrast 2 --contrast-weight 1.0 --contrast-runs {tmp_path / 'neg.npz'}" in md
    assert "twisted (34–92°) and as a short run of the model asked for their twist had left them" in md
    assert "random smooth" not in md


def test_training_with_pairs_learns_directions_and_reports_them(tmp_path):
    from training.directions import plain_index
    from training.train_bundled import split_combos

    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "2", "--shapes", "6", "--pairs", "4", "--pair-batch",
                           "2", "--held-out", "4", "--held-out-instances", "1", "--eval-every", "0", "--batch", "6",
                           "--res", "32", "--views", "1", "--reference-meshes", str(tmp_path / "none"),
                           "--generic", "0.3", "--pair-generic", "0.5", "--direction-both", "--family-changes", "5",
                           "--faint-pairs", "3", "--faint-only", "twisted", "--hand-weight", "0.5", "--hand-keep", "--hand-text", "attributed", "--hand-own", "--stretch-off", "2", "--chiral-twists",
                           "--growth-pairs", "2", "--growth-weight", "0.5", "--out", str(tmp_path)], capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    meta = json.loads((tmp_path / "bundled.json").read_text())
    assert all("direction_loss" in c for c in meta["curve"])
    assert meta["settings"]["pair_generic"] == 0.5 and meta["settings"]["direction_both"] is True
    train_c, _ = split_combos(4, 0)
    ds = meta["direction_scores_shipped"]
    assert ds["n_pairs"] == ds["n_directions"] == int((plain_index(train_c) >= 0).sum()) > 100
    assert 0.0 <= ds["change_to_text_change_R@1"] <= ds["change_to_text_change_R@5"] <= 1.0
    md = (tmp_path / "bundled.md").read_text()
    assert "**Directions**" in md and "--pairs 4" in md and "--pair-generic 0.5" in md and "generic text change" in md
    assert "--family-changes 5 --change-mild 0.5" in md and "'a sphere' → 'a cube'" in md
    assert "--faint-pairs 3" in md and "3 more pairs had their size or deformation at a faint strength" in md
    assert "--faint-only twisted" in md and "(only twisted)" in md and "--hand-weight 0.5" in md
    assert all("hand_loss" in c for c in meta["curve"]) and "`directions.hand_loss`, weight 0.5" in md
    assert "--hand-keep" in md and "mirrored pairs of other attributes were held on their own text change" in md
    assert "--hand-text attributed" in md and "the hand loss moved the attributed captions' embeddings" in md
    assert "--hand-own" in md and "the same pairs unmirrored were pointed along their text change" in md
    assert all("stretch_off_loss" in c for c in meta["curve"]) and "--stretch-off 2.0" in md
    assert "`directions.hold_off_loss`, weight 2" in md
    assert all("growth_loss" in c for c in meta["curve"]) and "--growth-pairs 2 --growth-weight 0.5" in md
    assert "2 more pairs were one shape smaller and at full size" in md and "`directions.growth_loss`, weight 0.5" in md


def test_faint_pairs_leave_out_surface_detail():
    """``make_pairs(faint=True)``: every pair a size or a deformation (surface detail has no faint
    band), the attributed shape changed from its plain twin."""
    from training.train_bundled import make_pairs

    combos = [("box", None, None, "a cube"), ("box", None, "bumpy", "a bumpy box"),
              ("box", None, "twisted", "a twisted box"), ("box", "tall", None, "a tall box")]
    plain, attributed, labels = make_pairs(combos, 6, 1, 24, 1, 0, "faint", faint=True)
    assert len(labels) == 6 and set(labels.tolist()) <= {2, 3} and {2, 3} <= set(labels.tolist())
    assert all(np.abs(p.astype(int) - a.astype(int)).max() > 0 for p, a in zip(plain, attributed))


@pytest.mark.parametrize("flag", [["--hand-keep"], ["--hand-text", "none"], ["--hand-unsized"], ["--hand-own"]])
def test_a_hand_option_without_the_hand_loss_is_refused_in_one_line(tmp_path, flag):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "1", "--shapes", "2", "--pairs", "2", *flag,
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0 and proc.stderr.strip() == \
        "--hand-keep, --hand-text, --hand-unsized and --hand-own need --hand-weight W > 0 (they change the hand loss)"
    assert not (tmp_path / "bundled.safetensors").exists()


@pytest.mark.parametrize("flags, message", [
    (["--stretch-off", "1"], "--stretch-off needs --pairs N > 0 (its stretches are pairs)"),
    (["--opposite-sizes", "1"], "--opposite-sizes needs --pairs N > 0 (it shapes the direction loss's text changes)"),
    (["--distinct-deforms", "1"], "--distinct-deforms needs --pairs N > 0 (it shapes the direction loss's text changes)"),
    (["--warp-pairs", "2"], "--warp-pairs needs --pairs N > 0 (it scores changes on the direction loss's text changes)"),
    (["--low-twists", "0.5"], "--low-twists needs --objects N > 0 (it changes the objects' twisted images)"),
    (["--contrast", "4"], "--contrast needs --pairs N > 0 (it scores changes on the direction loss's text changes)"),
    (["--pairs", "2", "--contrast-images", "1"],
     "--contrast-images needs --contrast N > 0 (it scores the contrast triplets' images)"),
    (["--pairs", "2", "--contrast-warps"],
     "--contrast-warps needs --contrast N > 0 (it changes the contrast triplets' third image)"),
    (["--pairs", "2", "--contrast", "2", "--contrast-warps", "--contrast-images", "1"],
     "--contrast-images needs a caption for each image: a warped object has none (leave out --contrast-warps)"),
    (["--pairs", "2", "--contrast-noise"],
     "--contrast-noise needs --contrast N > 0 (it changes the contrast triplets' third image)"),
    (["--pairs", "2", "--contrast", "2", "--contrast-noise", "--contrast-warps"],
     "--contrast-noise and --contrast-warps each choose the contrast's third image: give one"),
    (["--pairs", "2", "--contrast", "2", "--contrast-noise", "--contrast-images", "1"],
     "--contrast-images needs a caption for each image: a randomly moved object has none (leave out --contrast-noise)"),
    (["--pairs", "2", "--contrast-runs", "neg.npz"],
     "--contrast-runs needs --contrast N > 0 (it changes the contrast triplets' third image)"),
    (["--pairs", "2", "--contrast", "2", "--contrast-runs", "neg.npz", "--contrast-noise"],
     "--contrast-runs, --contrast-noise and --contrast-warps each choose the contrast's third image: give one"),
    (["--pairs", "2", "--contrast", "2", "--contrast-runs", "neg.npz", "--contrast-images", "1"],
     "--contrast-images needs a caption for each image: a run's snapshot has none (leave out --contrast-runs)"),
    (["--pairs", "2", "--contrast", "2", "--contrast-runs", "no/such.npz"],
     "--contrast-runs: no file no/such.npz (make one with training/run_negatives.py)"),
])
def test_a_trial_loss_without_the_data_it_scores_is_refused_in_one_line(tmp_path, flags, message):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "1", "--shapes", "2", *flags,
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0 and proc.stderr.strip() == message
    assert not (tmp_path / "bundled.safetensors").exists()


def test_stretched_pairs_are_held_off_their_own_familys_unsized_twist():
    """``--stretch-off``'s pairs: sizes without a modifier, each with its family's "a twisted X";
    a family without one (or without its plain caption) has none."""
    from training.train_bundled import stretch_twist_rows
    combos = [("box", None, None, "a cube"), ("box", None, "twisted", "a twisted box"),
              ("box", "tall", None, "a tall box"), ("box", "tall", "twisted", "a tall twisted box"),
              ("vase", None, None, "a vase"), ("vase", "flat", None, "a flat vase"),
              ("cup", None, "twisted", "a twisted cup"), ("cup", "tall", None, "a tall cup")]
    labels = np.array([2, 1, 5, 3, 2, 7, 0])
    pairs, rows = stretch_twist_rows(combos, labels)
    assert pairs.tolist() == [0, 4] and rows.tolist() == [1, 1]


def test_opposite_rows_pair_each_nouns_tall_caption_with_its_flat_and_wide_ones():
    """``--opposite-sizes``' rows: "a tall X" against "a flat X" and "a wide X", each from "an X";
    a noun without its plain caption has none, and a flat cylinder is a disc, not a flat cylinder."""
    from training.train_bundled import opposite_rows
    caps = ["a vase", "a tall vase", "a flat vase", "a wide vase", "a tall twisted vase", "a tall cup", "a flat cup",
            "a cylinder", "a tall cylinder", "a wide cylinder", "a disc", "an object", "a tall object", "a flat object"]
    rows, plain, pairs = opposite_rows(caps)
    named = sorted((caps[rows[a]], caps[rows[b]], caps[plain[a]]) for a, b in pairs)
    assert named == [("a tall cylinder", "a wide cylinder", "a cylinder"), ("a tall object", "a flat object", "an object"),
                     ("a tall vase", "a flat vase", "a vase"), ("a tall vase", "a wide vase", "a vase")]
    assert all(plain[a] == plain[b] for a, b in pairs) and len(set(rows.tolist())) == len(rows)


def test_distinct_rows_pair_each_nouns_deformations_with_its_other_one_word_attributes():
    """``--distinct-deforms``' rows: "a twisted X" (and bent, tapered) against each other one-word
    attribute of X, each from "an X"; two surfaces or two sizes are not paired, two-word captions
    and nouns without their plain caption have no rows, and a flat cylinder is a disc."""
    from training.train_bundled import distinct_rows
    caps = ["a chair", "a twisted chair", "a bent chair", "a bumpy chair", "a spiky chair", "a tall chair",
            "a flat chair", "a tall twisted chair", "a twisted cup", "a bumpy cup", "a cylinder", "a twisted cylinder",
            "a disc", "an object", "a twisted object", "a ridged object"]
    rows, plain, pairs = distinct_rows(caps)
    named = sorted(tuple(sorted((caps[rows[a]], caps[rows[b]]))) + (caps[plain[a]],) for a, b in pairs)
    chair = [("a bent chair", "a bumpy chair"), ("a bent chair", "a flat chair"), ("a bent chair", "a spiky chair"),
             ("a bent chair", "a tall chair"), ("a bent chair", "a twisted chair"), ("a bumpy chair", "a twisted chair"),
             ("a flat chair", "a twisted chair"), ("a spiky chair", "a twisted chair"), ("a tall chair", "a twisted chair")]
    assert named == sorted([c + ("a chair",) for c in chair] + [("a ridged object", "a twisted object", "an object")])
    assert all(plain[a] == plain[b] for a, b in pairs) and len(set(rows.tolist())) == len(rows)


def test_a_part_warp_moves_one_part_and_twists_nothing():
    """``families.part_warp``: a run's spread legs, no attribute. Each kind moves the part past its
    cut (up to WARP_AMOUNT of the half size) and leaves the other part where it was, with no twist."""
    from mideform.evaluate.metrics import twist
    from training.families import WARP_AMOUNT, part_warp
    from training.objects import attribute_mesh, object_mesh

    V0, F = object_mesh("chair", np.random.default_rng(0))
    V = attribute_mesh(V0, F, None, None, np.random.default_rng(1), turn=0.4)
    t = (V[:, 1] - V[:, 1].min()) / np.ptp(V[:, 1])
    for kind in ("splay", "bow"):
        for seed in range(4):
            W = part_warp(V, np.random.default_rng(seed), kind)
            moved = np.linalg.norm(W - V, axis=1)
            assert abs(twist(V, W)) < 0.5 and np.allclose(W[:, 1], V[:, 1])
            assert 0.02 < moved.max() <= WARP_AMOUNT[1] * 2 * 1.01
            assert min(moved[t < 0.3].max(), moved[t > 0.7].max()) < 1e-9  # one end only: the other is still
    with pytest.raises(ValueError, match="unknown warp 'swirl'"):
        part_warp(V, np.random.default_rng(0), "swirl")


def test_low_twists_twist_the_objects_twisted_images_less_and_nothing_else():
    """``--low-twists 1``: every "a twisted chair" image twisted 9–92° (the usual: 92–149°), while
    "a tall twisted chair" and the other captions are drawn as before, from the same random stream."""
    from mideform.evaluate.metrics import twist
    from mideform.geometry.normalization import normalize
    from training.objects import object_mesh
    from training.train_bundled import ShapeRenderer

    usual, low = ShapeRenderer(16, 1), ShapeRenderer(16, 1, low_twists=1.0)

    def angle(sr, combo, seed):
        V0, _ = object_mesh(combo[0], np.random.default_rng(seed))  # the instance the renderer draws first
        return abs(twist(normalize(V0)[0], sr.object_shape(combo, np.random.default_rng(seed))[0]))

    twisted, tall = ("chair", None, "twisted", "a twisted chair"), ("chair", "tall", "twisted", "a tall twisted chair")
    for seed in range(4):
        assert 92 <= angle(usual, twisted, seed) <= 149 and 9 <= angle(low, twisted, seed) <= 92
        assert np.array_equal(usual.object_shape(tall, np.random.default_rng(seed))[0],
                              low.object_shape(tall, np.random.default_rng(seed))[0])


def test_a_warped_contrast_changes_only_the_third_mesh():
    """``contrast_meshes(third="warp")``: the object plain and twisted as without it (drawn first, from
    the same stream), and the third a warp of the plain object, untwisted, instead of a resize."""
    from mideform.evaluate.metrics import aspect_ratio, twist
    from training.train_bundled import ShapeRenderer

    sr = ShapeRenderer(16, 1)
    plain, twisted, sized, _ = sr.contrast_meshes("chair", "tall", np.random.default_rng(3))
    plain_w, twisted_w, warped, _ = sr.contrast_meshes("chair", "tall", np.random.default_rng(3), "warp")
    assert np.array_equal(plain, plain_w) and np.array_equal(twisted, twisted_w)
    assert twist(plain, twisted) > 9.0 and twist(plain, warped) < 1.0
    assert aspect_ratio(sized) > 1.05 * aspect_ratio(plain)  # the size's third is taller
    assert np.abs(warped - plain).max() > 0.02 and abs(aspect_ratio(warped) / aspect_ratio(plain) - 1) < 0.3


def test_a_noised_contrast_moves_only_the_third_mesh_smoothly_and_untwisted():
    """``contrast_meshes(third="noise")``: the object plain and twisted as without it, and the third the
    plain object moved by a random smooth displacement (neighbouring vertices move alike), untwisted."""
    from mideform.evaluate.metrics import twist
    from training.train_bundled import ShapeRenderer

    sr = ShapeRenderer(16, 1)
    plain, twisted, _, _ = sr.contrast_meshes("chair", "tall", np.random.default_rng(3))
    plain_n, twisted_n, moved, _ = sr.contrast_meshes("chair", "tall", np.random.default_rng(3), "noise")
    assert np.array_equal(plain, plain_n) and np.array_equal(twisted, twisted_n)
    assert twist(plain, moved) < 3.0 < 9.0 < twist(plain, twisted)
    D = moved - plain
    assert 0.005 < np.abs(D).max() < 0.2
    gap = np.linalg.norm(plain[:, None] - plain[None, :200], axis=-1)  # (n, 200)
    i, j = np.nonzero((gap > 0) & (gap < 0.1))  # pairs of distinct near points (800-odd)
    assert len(i) > 100
    assert np.abs(D[i] - D[j]).max() < 0.25 * np.abs(D).max()  # smooth: they move alike (per-vertex noise: ~1.4)


def test_a_run_contrast_is_the_runs_source_a_twist_of_it_and_one_of_its_snapshots():
    """``run_contrast_meshes``: the mined object plain and turned as its run's source was, twisted at a
    mild strength (more than any kept snapshot's 15°), and the third one of the run's snapshots."""
    from mideform.evaluate.metrics import twist
    from training.objects import attribute_mesh, object_mesh
    from training.train_bundled import ShapeRenderer

    V0, F = object_mesh("chair", np.random.default_rng(2))
    source = attribute_mesh(V0, F, None, None, turn=1.0)
    runs = np.stack([source * [1.2, 1.0, 1.0], source * [1.0, 0.8, 1.0]])
    neg = dict(family="chair", V0=V0, F=F, turn=1.0, runs=runs)
    sr = ShapeRenderer(16, 1)
    thirds = []
    for seed in range(6):
        plain, twisted, third, _ = sr.run_contrast_meshes(neg, np.random.default_rng(seed))
        assert np.array_equal(plain, source) and 34.0 < twist(plain, twisted) < 93.0
        thirds.append(next(k for k in range(2) if np.array_equal(third, runs[k])))
    assert set(thirds) == {0, 1}  # either snapshot, drawn at random


def test_warp_rows_hold_each_objects_warp_off_its_deformations():
    """``--warp-pairs``' rows: an object family's plain combo with its unsized twisted, bent and
    tapered combos; sized deformations, surfaces, primitives and families without "an X" have none."""
    from training.train_bundled import warp_rows

    combos = [("chair", None, None, "a chair"), ("chair", None, "twisted", "a twisted chair"),
              ("chair", None, "bent", "a bent chair"), ("chair", "tall", "twisted", "a tall twisted chair"),
              ("chair", None, "bumpy", "a bumpy chair"), ("vase", None, "twisted", "a twisted vase"),
              ("box", None, None, "a cube"), ("box", None, "twisted", "a twisted box")]
    assert warp_rows(combos) == {0: [1, 2]}


def test_contrast_choices_pair_each_objects_twist_with_its_trained_sizes():
    """``--contrast``'s triplets: an object family's "a twisted X" with each of its trained sizes,
    only where "an X" is trained on too; primitives have none."""
    from training.train_bundled import contrast_choices

    combos = [("vase", None, None, "a vase"), ("vase", None, "twisted", "a twisted vase"),
              ("vase", "flat", None, "a flat vase"), ("vase", "tall", None, "a tall vase"),
              ("vase", "tall", "twisted", "a tall twisted vase"), ("cup", None, "twisted", "a twisted cup"),
              ("cup", "flat", None, "a flat cup"), ("box", None, None, "a cube"), ("box", None, "twisted", "a twisted box"),
              ("box", "tall", None, "a tall box")]
    assert sorted(contrast_choices(combos)) == [(1, 2), (1, 3)]


def test_unsized_hand_pairs_are_the_twists_without_a_size():
    """A mirror reverses a twist, not a stretch: ``--hand-unsized`` mirrors "a twisted box" only,
    not "a tall twisted box", and --hand-keep's other pairs are the untwisted ones either way."""
    from training.train_bundled import hand_pair_indices

    combos = [("box", None, None, "a cube"), ("box", None, "twisted", "a twisted box"),
              ("box", "tall", "twisted", "a tall twisted box"), ("box", "tall", None, "a tall box")]
    labels = np.array([1, 2, 3, 1, 2, 0])
    hand, other = hand_pair_indices(combos, labels)
    assert hand.tolist() == [0, 1, 3, 4] and other.tolist() == [2, 5]
    hand, other = hand_pair_indices(combos, labels, unsized=True)
    assert hand.tolist() == [0, 3] and other.tolist() == [2, 5]


def test_faint_only_draws_pairs_of_the_named_modifiers():
    from training.train_bundled import make_pairs

    combos = [("box", None, None, "a cube"), ("box", "tall", None, "a tall box"),
              ("box", None, "twisted", "a twisted box"), ("box", None, "bent", "a bent box")]
    _, _, labels = make_pairs(combos, 4, 1, 16, 1, 0, "faint", faint=True, only=("twisted",))
    assert labels.tolist() == [2] * 4
    with pytest.raises(SystemExit, match="no training caption has a modifier among flat"):
        make_pairs(combos, 2, 1, 16, 1, 0, "faint", faint=True, only=("flat",))


def test_a_run_from_cached_renders_says_so_in_its_report(tmp_path):
    """Rendering time is part of what a stage costs: a second run reading the first one's renders
    from ``--cache`` records which it reused, and ``bundled.md`` says so beside its time."""
    args = [sys.executable, str(SCRIPT), "--steps", "1", "--shapes", "4", "--pairs", "2", "--pair-batch", "2",
            "--held-out", "4", "--held-out-instances", "1", "--eval-every", "0", "--batch", "4", "--res", "16",
            "--views", "1", "--reference-meshes", str(tmp_path / "none"), "--cache", str(tmp_path / "data.npz")]
    for run in ("first", "second"):
        proc = subprocess.run(args + ["--out", str(tmp_path / run)], capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr[-2000:]
    first = json.loads((tmp_path / "first" / "bundled.json").read_text())["time_s"]
    second = json.loads((tmp_path / "second" / "bundled.json").read_text())["time_s"]
    assert "renders_reused" not in first and second["renders_reused"] == ["shapes", "pairs"]
    assert "the shapes and pairs read from the `--cache` of an earlier run" in (tmp_path / "second" / "bundled.md").read_text()
    assert "read from the `--cache`" not in (tmp_path / "first" / "bundled.md").read_text()


def test_pair_generic_without_generic_captions_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "1", "--shapes", "2", "--pairs", "2", "--res", "16",
                           "--views", "1", "--held-out", "4", "--held-out-instances", "1", "--pair-generic", "0.5",
                           "--reference-meshes", str(tmp_path / "none"), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines()[-1] == "--pair-generic needs --generic G > 0 and --pairs N > 0"


def test_reproduce_replays_the_shipped_chain_in_order(tmp_path):
    """``training/reproduce.py`` turns bundled.json's chain into one command per stage, each starting
    from the weights of the one before; the shipped folder is refused as the output."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("reproduce", SCRIPT.parent / "reproduce.py")
    rp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rp)
    meta = json.loads(rp.SHIPPED.read_text())
    cmds = rp.commands(meta, tmp_path)
    assert len(cmds) == len(rp.stages(meta)) >= 2
    assert "--init" not in cmds[0]
    for before, after in zip(cmds, cmds[1:]):
        assert after[after.index("--init") + 1] == str(Path(before[before.index("--out") + 1]) / "bundled.safetensors")
    assert cmds[-1][cmds[-1].index("--out") + 1] == str(tmp_path)
    steps = [int(c[c.index("--steps") + 1]) for c in cmds]
    assert steps == [s["steps"] for s in rp.stages(meta)]
    refused = subprocess.run([sys.executable, str(SCRIPT.parent / "reproduce.py"), "--out", str(rp.SHIPPED.parent),
                              "--dry-run"], capture_output=True, text=True, timeout=120)
    assert refused.returncode != 0 and "shipped weights' folder" in refused.stderr


def test_the_report_lists_the_renders_it_reused_as_english():
    from training.train_bundled import _times

    t = {"data": 189.4, "train": 532.4}
    assert _times(t) == "189 s of rendering, 532 s of training"
    assert "the shapes read from" in _times(t | {"renders_reused": ["shapes"]})
    assert "the shapes, pairs and faint pairs read from" in _times(t | {"renders_reused": ["shapes", "pairs", "faint pairs"]})


def test_chiral_twists_keep_the_hand_of_marked_images_on_the_same_random_stream():
    from training.train_bundled import augment

    x = torch.rand(16, 3, 24, 24)
    free = augment(x, np.random.default_rng(3))
    keep = np.arange(16) % 2 == 0  # every other image keeps its hand
    kept = augment(x, np.random.default_rng(3), keep)
    differ = [i for i in range(16) if not torch.allclose(free[i], kept[i])]
    assert differ and all(keep[i] for i in differ)  # only the marked images differ, where the flip was drawn
    # a kept image is its crop unflipped: mirroring the free run's copy gives it back
    assert all(torch.allclose(free[i].flip(-1), kept[i]) for i in differ)
    assert all(torch.allclose(free[i], kept[i]) for i in np.flatnonzero(~keep))
