"""The bundled model's training (``training/``): its settings, losses, scores, report, and the six shipped stages."""
import hashlib
import json
import re
import shlex
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import torch

from training.settings import MODEL_CONFIG, ConfigError, TrainConfig, command, parse_config

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "mideform" / "weights"
# the six stages' flags, as bundled.md gives them
STAGES = re.findall(r"^\d\. `python training/train_bundled.py ([^`]*)`", (SHIPPED / "bundled.md").read_text(), re.M)


def _shipped_stages() -> list[dict]:
    """The recorded settings of each stage of the shipped weights, oldest first (bundled.json's ``init`` chain)."""
    runs = [json.loads((SHIPPED / "bundled.json").read_text())]
    while "init" in runs[-1]:
        runs.append(runs[-1]["init"])
    return [r["settings"] for r in reversed(runs)]


# --- settings: flags, checks, the command line -------------------------------------------------
@pytest.mark.parametrize("config, message", [
    (dict(steps=0), "--steps 0: must be an integer >= 1"),
    (dict(steps=2.5), "--steps 2.5: must be an integer >= 1"),
    (dict(lr=0.0), "--lr 0.0: must be a finite number > 0"),
    (dict(rounded=1.5), "--rounded 1.5: must be a finite number in [0, 1]"),
    (dict(generic=float("nan")), "--generic nan: must be a finite number in [0, 1]"),
    (dict(camera="orbit"), "--camera orbit: must be one of reference, framed, mixed"),
    # 7 families × 4 sizes × 6 modifiers, but the flat cylinder ("a disc"): 162
    (dict(held_out=163), "--held-out 163: must be an integer in 1..162"),
    (dict(objects=8, held_out_objects=217), "--held-out-objects 217: must be an integer in 0..216"),
    (dict(held_out_objects=3), "--held-out-objects needs --objects N > 0"),
    (dict(pairs=2, pair_generic=0.5), "--pair-generic needs --generic G > 0"),
    (dict(pair_generic=0.5), "--pair-generic needs --generic G > 0 and --pairs N > 0"),
    (dict(family_changes=5), "--family-changes needs --pairs N > 0"),
    (dict(pairs=4, change_mild=0.2), "--change-mild needs --family-changes N > 0"),
    (dict(direction_both=True), "--direction-both needs --pairs N > 0"),
    (dict(pair_mild_objects=True), "--pair-mild-objects needs --pairs N > 0"),
    (dict(pair_batch=8), "--pair-batch needs --pairs N > 0"),
])
def test_a_bad_setting_or_combination_is_refused_in_one_line(config, message):
    with pytest.raises(ConfigError) as err:
        TrainConfig(**config).validate()
    assert str(err.value) == message


def test_a_setting_at_its_default_needs_nothing_and_the_refusal_names_only_what_is_off():
    TrainConfig(pair_batch=16, change_mild=0.5, direction_weight=1.0).validate()  # the defaults: not given
    TrainConfig(pairs=4, family_changes=5, change_mild=0.2, generic=0.3, pair_generic=0.5).validate()
    # pair_generic needs generic and pairs: with both off it names both, with one on only the other
    with pytest.raises(ConfigError, match="^--pair-generic needs --generic G > 0 and --pairs N > 0$"):
        TrainConfig(pair_generic=0.5).validate()
    with pytest.raises(ConfigError) as err:
        TrainConfig(pair_generic=0.5, pairs=4).validate()
    assert "--generic" in str(err.value) and "--pairs" not in str(err.value)
    with pytest.raises(ConfigError) as err:
        TrainConfig(pair_generic=0.5, generic=0.3).validate()
    assert "--pairs" in str(err.value) and "--generic" not in str(err.value)


def test_a_missing_init_is_refused_and_the_command_line_exits_with_the_one_line(tmp_path, capsys):
    nope = tmp_path / "nope.safetensors"
    with pytest.raises(ConfigError, match=f"^--init {re.escape(str(nope))}: no such weights file$"):
        TrainConfig(init=str(nope)).validate()
    with pytest.raises(SystemExit) as exit_:  # train_bundled.main's parsing: the message alone, then exit
        parse_config(["--steps", "1", "--init", str(nope), "--out", str(tmp_path / "out")])
    assert exit_.value.code != 0
    assert capsys.readouterr().err.strip() == f"--init {nope}: no such weights file"


def test_every_setting_has_a_flag_and_no_flag_is_left_of_the_trials():
    import argparse

    from training.settings import add_flags

    parser = argparse.ArgumentParser()
    add_flags(parser)
    dests = set(vars(parser.parse_args([])))
    names = {f.name for f in fields(TrainConfig)}
    assert names <= dests  # each declared setting is reachable from the command line, by its own flag
    trials = {"faint_pairs", "chiral_twists", "hand_weight", "stretch_off", "opposite_sizes", "low_twists",
              "warp_pairs", "distinct_deforms", "contrast", "growth_pairs", "hand_text"}
    assert not names & trials
    with pytest.raises(SystemExit):
        parse_config(["--contrast", "4"])


def test_no_flags_give_the_declared_defaults():
    assert parse_config([]) == TrainConfig()
    assert TrainConfig().reference_meshes == str(ROOT.parent / "shared" / "meshes")


@pytest.mark.parametrize("stage", range(6))
def test_each_shipped_stage_command_parses_to_the_settings_it_recorded(stage):
    """bundled.md's commands give the settings each stage's bundled.json recorded (where it ran aside:
    --cache, --threads, --init, --reference-meshes), and the recorded settings give the command back."""
    assert len(STAGES) == 6
    recorded = {k: v for k, v in _shipped_stages()[stage].items()
                if k not in ("cache", "threads", "init", "reference_meshes", "report_only")}
    parsed = parse_config(shlex.split(STAGES[stage])).settings()
    assert {k: parsed[k] for k in recorded} == recorded
    assert command(recorded) == "python training/train_bundled.py " + STAGES[stage]


def test_the_command_line_leaves_out_the_settings_that_are_off_and_those_they_switch_off():
    settings = TrainConfig(steps=5, objects=0, held_out_objects=0, pairs=0, init="w.safetensors").settings()
    line = command({k: v for k, v in settings.items() if k != "init"})
    assert line.startswith("python training/train_bundled.py --steps 5 --batch 96 --lr 0.001 ")
    for absent in ("--objects", "--pairs", "--pair-batch", "--direction-weight", "--change-mild", "--cache",
                   "--threads", "--reference-meshes", "--report-only", "--direction-both", "--init"):
        assert absent not in line
    assert "--rounded-captions 0.0 --plain-shapes 0 --elev-beta 5.0 --mild 0.0" in line  # shown though at their default
    on = command(TrainConfig(pairs=4, family_changes=5, direction_both=True).settings())
    assert "--pairs 4 --family-changes 5 --change-mild 0.5 --pair-batch 16 --direction-weight 1.0 --direction-both" in on
    assert "--faint-pairs" not in command({**settings, "faint_pairs": 3})  # a trial's setting, from an older record


# --- the model, the losses, the scores --------------------------------------------------------
def test_the_architecture_is_the_shipped_weights_and_they_are_float16():
    from safetensors.torch import load_file

    from mideform.guidance.clip.encoders.clip import ClipEncoder

    model = ClipEncoder("bundled", None, config=MODEL_CONFIG, seed=0).model
    assert sum(p.numel() for p in model.parameters()) == 7_054_489
    shipped = load_file(str(SHIPPED / "bundled.safetensors"))
    state = model.state_dict()
    assert {k: tuple(v.shape) for k, v in shipped.items()} == {k: tuple(v.shape) for k, v in state.items()}
    assert {v.dtype for v in shipped.values()} == {torch.float16}


def test_rank_recall_on_a_hand_made_similarity():
    """Six images of captions 0–5 and a seventh caption no image shows. Image→text: images 0, 1, 3
    rank their caption first, 2 and 4 third, 5 sixth of 7; text→image: captions 0, 1, 2, 4 rank their
    image first, 3 fourth, 5 last of 6; caption 6 has no image and is no query."""
    from training.evaluation import rank_recall

    sim = torch.eye(6, 7)
    sim[:, 6] = -5.0
    sim[4, [0, 1]] = 0.9
    sim[4, 4] = 0.5  # image 4: two captions above its own
    sim[2, [3, 5]] = 1.5  # image 2: two captions above its own
    sim[[0, 1], 3] = 0.5
    sim[3, 3] = 0.2  # caption 3: two images above its own
    sim[5, 5] = -1.0  # image 5: every caption but the seventh above its own; caption 5: every image above
    r = rank_recall(sim, torch.arange(6), 7)
    assert r["image_to_text_R@1"] == pytest.approx(3 / 6) and r["image_to_text_R@5"] == pytest.approx(5 / 6)
    assert r["text_to_image_R@1"] == pytest.approx(4 / 6) and r["text_to_image_R@5"] == pytest.approx(5 / 6)
    assert (r["n_images"], r["n_captions"]) == (6, 7)


def test_text_to_image_recall_counts_a_caption_once_whichever_of_its_images_ranks_first():
    from training.evaluation import rank_recall

    sim = torch.tensor([[0.9, 0.0], [0.1, 0.2], [0.0, 0.8]])  # images 0 and 1 show caption 0
    r = rank_recall(sim, torch.tensor([0, 0, 1]), 2)
    assert r["image_to_text_R@1"] == pytest.approx(2 / 3)  # image 1 scores caption 1 higher
    assert r["text_to_image_R@1"] == 1.0  # caption 0's best image is one of its own


def test_the_image_to_text_target_shares_its_weight_with_the_generic_caption():
    """−log of the softmax at the own caption, or with --generic G the mix (1 − G)·own + G·generic."""
    from training.objective import image_to_text_loss

    logits = torch.tensor([[2.0, 0.0, 1.0], [0.0, 3.0, 0.0]])
    y, generic_of = torch.tensor([0, 1]), torch.tensor([2, 2, 2])
    logp = torch.log_softmax(logits, 1)
    assert image_to_text_loss(logits, y) == pytest.approx(float(-(logp[0, 0] + logp[1, 1]) / 2))
    mixed = -(0.7 * logp[0, 0] + 0.3 * logp[0, 2] + 0.7 * logp[1, 1] + 0.3 * logp[1, 2]) / 2
    assert image_to_text_loss(logits, y, generic_of, 0.3) == pytest.approx(float(mixed))


def test_the_text_to_image_target_shares_one_among_the_images_of_a_caption():
    from training.objective import text_to_image_loss

    logits = torch.tensor([[2.0, 0.0], [1.0, 0.0], [0.0, 3.0]])  # images 0 and 1 show caption 0
    y = torch.tensor([0, 0, 1])
    cols = torch.log_softmax(logits[:, y].T, 1)  # each image's caption against the three images
    expected = -(0.5 * (cols[0, 0] + cols[0, 1]) + 0.5 * (cols[1, 0] + cols[1, 1]) + cols[2, 2]) / 3
    assert text_to_image_loss(logits, y) == pytest.approx(float(expected))


def test_pair_targets_put_the_family_changes_after_the_caption_changes():
    from training.captions import split_combos, with_generic
    from training.directions import plain_index
    from training.objective import generic_rows, pair_targets

    train_c, _ = split_combos(4, 0)
    captions, generic_of, _ = with_generic(train_c)
    tall_box, cube = train_c.index(("box", "tall", None, "a tall box")), train_c.index(("box", None, None, "a cube"))
    with_plain = np.flatnonzero(plain_index(train_c) >= 0)
    t = pair_targets(train_c, np.array([tall_box, with_plain[0]]), np.array([0, 3]),
                     (generic_rows(captions, generic_of)[1], generic_of))
    assert t.direction.tolist() == [int(np.flatnonzero(with_plain == tall_box)[0]), 0,
                                    len(with_plain), len(with_plain) + 3]
    assert t.family.tolist() == ["box", train_c[with_plain[0]][0], "sphere", "sphere"]
    rows = generic_rows(captions, generic_of)[1]
    assert captions[rows[t.generic[0]]] == "a tall object" and t.generic[2:].tolist() == [-100, -100]
    assert cube not in with_plain


def test_a_batch_is_named_parts_and_one_forward_pass_hands_each_part_its_own_embeddings():
    from training.batch import draw_batch, encode_parts

    rng = np.random.default_rng(0)
    imgs = rng.integers(0, 255, size=(10, 8, 8, 3), dtype=np.uint8)
    pairs = {"plain": np.zeros((5, 8, 8, 3), np.uint8), "attributed": np.full((5, 8, 8, 3), 255, np.uint8)}
    batch = draw_batch(np.random.default_rng(1), imgs, np.arange(10) * 3, 4, pairs, 3)
    assert list(batch.parts) == ["images", "plain", "attributed"]
    assert [len(v) for v in batch.parts.values()] == [4, 3, 3] and len(batch.pairs) == 3
    assert batch.parts["plain"].max() == 0 and batch.parts["attributed"].min() == 1
    assert (batch.y % 3 == 0).all()

    class Sum(torch.nn.Module):  # an "image tower" whose embedding shows which image it came from
        def encode_image(self, x):
            return x.sum((1, 2, 3))[:, None].expand(-1, 2)

    emb = encode_parts(Sum(), lambda x: x, batch.parts)
    assert list(emb) == list(batch.parts)
    for name, part in batch.parts.items():
        assert torch.equal(emb[name][:, 0], part.sum((1, 2, 3)))


def test_an_augmented_image_is_a_square_crop_of_at_least_85_percent_kept_or_mirrored_left_to_right():
    """Ramps across (channel 0) and down (channel 1) the image: a crop of c pixels resized back spans
    (c − 1)/(S − 1) of each ramp, the same across and down (square), rising down (never turned upside
    down) and across either way (mirrored or not)."""
    from training.batch import augment

    S = 20
    x = torch.zeros(16, 3, S, S)
    x[:, 0] = torch.linspace(0, 1, S)[None, None, :]
    x[:, 1] = torch.linspace(0, 1, S)[None, :, None]
    out = augment(x, np.random.default_rng(3))
    across = out[:, 0, 0, -1] - out[:, 0, 0, 0]
    down = out[:, 1, -1, 0] - out[:, 1, 0, 0]
    assert (down >= (int(0.85 * S) - 1) / (S - 1) - 1e-6).all() and (down <= 1 + 1e-6).all()
    assert torch.allclose(across.abs(), down, atol=1e-6)
    assert (across > 0).any() and (across < 0).any()


# --- captions and renders ---------------------------------------------------------------------
def test_rounded_captions_label_plain_flat_faced_shapes_by_their_edges():
    from training.captions import split_combos
    from training.datasets import ShapeRenderer, make_images

    plain, held = split_combos(4, 0)
    train, held_rc = split_combos(4, 0, rounded_captions=12)
    assert held_rc == held and train[:len(plain)] == plain  # old captions keep their indices
    assert [c[3] for c in train[len(plain):]] == ["a rounded cube", "a rounded cylinder", "a rounded cone",
                                                 "a rounded pyramid"]
    sr = ShapeRenderer.__new__(ShapeRenderer)  # edges() needs no renderer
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
    some = train[:8] + train[len(plain):]  # the box's first captions ("a cube" among them) and the rounded ones
    imgs, labels = make_images(some, 0, 1, 16, 1, 0, "test", rounded_captions=12, plain_shapes=6)
    extra = labels[len(some):]
    assert len(imgs) == len(some) + 6 and all(some[k][1] is None and some[k][2] is None for k in extra)


def test_held_out_captions_are_never_trained_on_and_have_a_size_and_a_modifier():
    from training.captions import split_combos

    train, held = split_combos(24, 0, 0.0, 24, objects=True)
    assert len(held) == 48 and not {c[3] for c in held} & {c[3] for c in train}
    assert all(c[1] is not None and c[2] is not None for c in held)
    assert sum(c[0] in ("box", "sphere", "cylinder", "cone", "torus", "pyramid", "capsule") for c in held) == 24


# --- the report ---------------------------------------------------------------------------------
def test_the_shipped_report_is_what_the_report_writes_from_its_record():
    """mideform/weights/bundled.md is ``report.markdown`` of bundled.json: the commands, the data
    paragraph and the score rows are those of the record (regenerate it with --report-only)."""
    from training.report import markdown

    assert markdown(json.loads((SHIPPED / "bundled.json").read_text())) == (SHIPPED / "bundled.md").read_text()


def test_the_report_lists_the_renders_it_reused_as_english():
    from training.report import times

    t = {"data": 189.4, "train": 532.4}
    assert times(t) == "189 s of rendering, 532 s of training"
    assert times(t | {"renders_reused": ["shapes"]}) == \
        "189 s of rendering, the shapes read from the `--cache` of an earlier run, 532 s of training"
    assert "the shapes, pairs and family changes read from" in times(
        t | {"renders_reused": ["shapes", "pairs", "family changes"]})


def test_reproduce_replays_the_shipped_chain_in_order(tmp_path, monkeypatch):
    """``training/reproduce.py`` turns bundled.json's chain into one command per stage, each starting
    from the weights of the one before; the shipped folder is refused as the output."""
    from training import reproduce as rp

    meta = json.loads(rp.SHIPPED.read_text())
    cmds = rp.commands(meta, tmp_path)
    assert len(cmds) == len(rp.stages(meta)) == 6
    assert "--init" not in cmds[0]
    for before, after in zip(cmds, cmds[1:]):
        assert after[after.index("--init") + 1] == str(Path(before[before.index("--out") + 1]) / "bundled.safetensors")
    assert cmds[-1][cmds[-1].index("--out") + 1] == str(tmp_path)
    assert [c[2:c.index("--init") if "--init" in c else c.index("--out")] for c in cmds] == \
        [shlex.split(s) for s in STAGES]  # bundled.md's commands
    monkeypatch.setattr(sys, "argv", ["reproduce.py", "--out", str(rp.SHIPPED.parent), "--dry-run"])
    with pytest.raises(SystemExit, match="shipped weights' folder"):
        rp.main()


# --- the six stages, end to end ---------------------------------------------------------------
TINY = {"--steps": "3", "--batch": "8", "--shapes": "16", "--objects": "8", "--pairs": "8", "--family-changes": "4",
        "--views": "1", "--res": "16", "--spp": "1", "--held-out-instances": "1", "--eval-every": "2",
        "--pair-batch": "4"}


def _tiny(flags: list[str]) -> list[str]:
    """A stage's flags with its sizes cut to TINY's."""
    return [TINY.get(flags[i - 1], v) if i else v for i, v in enumerate(flags)]


@pytest.mark.slow
def test_the_six_shipped_stages_run_at_tiny_sizes_each_from_the_one_before(tmp_path):
    """bundled.md's six commands, their sizes cut (TINY; the first stage 30 steps so that its loss can
    be seen to fall), chained as the shipped stages were (``--init`` the stage before's weights, one
    ``--cache``), without the reference meshes."""
    from safetensors.torch import load_file

    from mideform.guidance.clip.encoders.clip import ClipEncoder
    from training.train_bundled import main

    shipped = load_file(str(SHIPPED / "bundled.safetensors"))
    before = {k: v.to(torch.float16) for k, v in
              ClipEncoder("bundled", None, config=MODEL_CONFIG, seed=0).model.state_dict().items()}  # stage 1's start
    previous = None
    for k, line in enumerate(STAGES, 1):
        out = tmp_path / f"stage-{k}"
        flags = _tiny(shlex.split(line)) + (["--steps", "30"] if k == 1 else [])
        given = flags + ["--reference-meshes", str(tmp_path / "none"), "--cache", str(tmp_path / "data.npz"),
                         "--out", str(out)] + (["--init", str(previous / "bundled.safetensors")] if previous else [])
        main(given)
        meta = json.loads((out / "bundled.json").read_text())
        assert meta["settings"] == parse_config(given).settings()
        weights = load_file(str(out / "bundled.safetensors"))
        assert {n: (w.shape, w.dtype) for n, w in weights.items()} == \
            {n: (w.shape, w.dtype) for n, w in shipped.items()}
        assert max(float((weights[n].float() - before[n].float()).abs().max()) for n in weights) > 1e-3
        if previous:
            assert meta["init"]["sha256"] == hashlib.sha256((previous / "bundled.safetensors").read_bytes()).hexdigest()
            assert meta["init"]["settings"] == json.loads((previous / "bundled.json").read_text())["settings"]
        assert set(meta["scores_shipped"]) == set(meta["scores"])  # no reference rows: they were absent
        md = (out / "bundled.md").read_text()
        assert md.count("python training/train_bundled.py") == k and str(tmp_path) not in md
        assert f"`{command({n: v for n, v in meta['settings'].items() if n != 'init'})}`" in md
        if k == 1:
            assert np.mean([c["loss"] for c in meta["curve"][-2:]]) < meta["curve"][0]["loss"] - 0.1
        if k >= 4:
            assert all("direction_loss" in c for c in meta["curve"])
            ds = meta["direction_scores_shipped"]
            assert ds["n_pairs"] == ds["n_directions"] == 496  # one per training caption with a size or modifier
        previous, before = out, weights
    enc = ClipEncoder("bundled", str(previous / "bundled.safetensors"), config=MODEL_CONFIG)
    assert enc.encode_image(torch.rand(1, 3, 64, 64)).shape == (1, MODEL_CONFIG["embed_dim"])
    reused = [json.loads((tmp_path / f"stage-{k}" / "bundled.json").read_text())["time_s"].get("renders_reused")
              for k in range(1, 7)]
    # stages 3–6 share the tiny shapes (one --cache); 5 and 6 the pairs; the first two re-render theirs
    assert reused == [None, None, None, ["shapes"], ["shapes"], ["shapes", "pairs"]]
    assert set(json.loads((tmp_path / "stage-6" / "bundled.json").read_text())["scores"]) == {
        "held_out_captions", "seen_captions_new_shapes", "held_out_object_captions",
        "seen_object_captions_new_shapes", "held_out_parameter_ranges", "generic_captions"}
