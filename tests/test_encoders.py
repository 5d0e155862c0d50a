"""mideform.guidance.clip.encoders: shapes, the strided patch-token replay against open_clip's own forward,
gradients, prompt checks, spec parsing and weights lookup. Tiny random models only; no network."""
import math
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # belt and braces: nothing here may reach the network

import time

import open_clip
import pytest
import torch
import torch.nn.functional as F
from safetensors.torch import save_file

from mideform.guidance.clip.encoders import (
    ClipEncoder,
    Encoder,
    EncoderError,
    interpolate_pos_embed,
    load_encoder,
    tiny_encoder,
)


@pytest.fixture(scope="module")
def enc():
    return load_encoder("tiny")  # 64x64 input, patch 16, 2 blocks, width 64, embed 32


def _images(n=2, size=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 3, size, size, generator=g)


def _hooked_block_tokens(encoder, images, block):
    """Patch tokens of resblock ``block`` in open_clip's own, unmodified encode_image forward."""
    visual = encoder.model.visual
    seen = []
    handle = visual.transformer.resblocks[block].register_forward_hook(lambda m, i, out: seen.append(out))
    try:
        with torch.no_grad():
            encoder.model.encode_image(encoder.preprocess(images))
    finally:
        handle.remove()
    (out,) = seen
    gh, gw = visual.grid_size
    return out[:, 1:].reshape(out.shape[0], gh, gw, out.shape[-1])


# --- shapes and contract --------------------------------------------------------------------------


def test_tiny_shapes_and_description(enc):
    assert isinstance(enc, Encoder) and isinstance(enc, ClipEncoder)
    images = _images()
    assert enc.encode_text(["a cow", "a photo of a cactus", "x"]).shape == (3, 32)
    assert enc.encode_image(images).shape == (2, 32)
    assert enc.patch_tokens(images, stride=16).shape == (2, 4, 4, 64)
    assert enc.patch_tokens(images, stride=8).shape == (2, 7, 7, 64)
    info = enc.describe()
    assert info["name"] == "tiny" and info["pretrained"] is None
    assert (info["embed_dim"], info["patch_size"], info["input_size"]) == (32, 16, 64)
    assert (info["n_blocks"], info["token_dim"], info["context_length"]) == (2, 64, 77)


def test_preprocessing_comes_from_model_config(enc):
    cfg = open_clip.get_model_preprocess_cfg(enc.model)
    assert torch.equal(enc.mean.flatten(), torch.tensor(cfg["mean"], dtype=torch.float32))
    assert torch.equal(enc.std.flatten(), torch.tensor(cfg["std"], dtype=torch.float32))
    x = torch.full((1, 3, 64, 64), 0.5)
    expected = (0.5 - torch.tensor(cfg["mean"])) / torch.tensor(cfg["std"])
    torch.testing.assert_close(enc.preprocess(x)[0, :, 10, 10], expected)


def test_parameters_frozen_and_eval_even_after_train(enc):
    assert not any(p.requires_grad for p in enc.parameters())
    enc.train()
    try:
        assert enc.training and not enc.model.training
        assert not enc.model.visual.training
    finally:
        enc.eval()


# --- the patch-token replay -----------------------------------------------------------------------


@pytest.mark.parametrize("block", [0, 1, -1, -2])
def test_stride_equal_to_patch_reproduces_open_clip_forward(enc, block):
    images = _images()
    expected = _hooked_block_tokens(enc, images, block)
    with torch.no_grad():
        got = enc.patch_tokens(images, stride=enc.patch_size, block=block)
    assert got.shape == expected.shape == (2, 4, 4, 64)
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)
    # ... and open_clip's forward_intermediates agrees too
    index = block % enc.n_blocks
    with torch.no_grad():
        out = enc.model.visual.forward_intermediates(
            enc.preprocess(images), indices=[index], output_fmt="NLC", intermediates_only=True
        )
    torch.testing.assert_close(got, out["image_intermediates"][0].reshape(2, 4, 4, 64), rtol=0, atol=1e-5)


def test_blocks_differ(enc):
    images = _images(1)
    first = enc.patch_tokens(images, stride=16, block=0)
    last = enc.patch_tokens(images, stride=16, block=-1)
    assert (first - last).abs().max() > 1e-3


@pytest.mark.parametrize("layers", [1, 2, 3])
@pytest.mark.parametrize("patch_size", [8, 16])
def test_any_depth_and_patch_size(layers, patch_size):
    encoder = tiny_encoder(layers=layers, patch_size=patch_size)
    assert encoder.n_blocks == layers and encoder.patch_size == patch_size
    images = _images(1)
    with torch.no_grad():
        own = encoder.patch_tokens(images, stride=patch_size)
        torch.testing.assert_close(own, _hooked_block_tokens(encoder, images, -1), rtol=0, atol=1e-5)
        for stride in (patch_size // 2, 3, 1):
            tokens = encoder.patch_tokens(images, stride=stride)
            side = (64 - patch_size) // stride + 1
            assert tokens.shape == (1, side, side, 64)
            assert torch.isfinite(tokens).all()


def test_pos_embed_interpolation_to_same_grid_is_identity():
    pos = torch.randn(1 + 5 * 5, 12, generator=torch.Generator().manual_seed(1))
    assert torch.equal(interpolate_pos_embed(pos, (5, 5), (5, 5)), pos)


def _bicubic_1d(values, x, a=-0.75):
    """values (n,) sampled at x by torch's bicubic kernel (Keys, a = −0.75), edges clamped: by hand."""
    def w(t):
        t = abs(t)
        return (a + 2) * t**3 - (a + 3) * t**2 + 1 if t <= 1 else a * t**3 - 5 * a * t**2 + 8 * a * t - 4 * a if t < 2 else 0.0
    f = math.floor(x)
    return sum(values[min(max(k, 0), len(values) - 1)] * w(x - k) for k in range(f - 1, f + 3))


def test_the_references_pos_embed_samples_at_its_scale_factor():
    """Rows that vary along the columns only: output cell i reads the 7 source columns at
    (i + ½)·7/25 − ½ resized to the grid, at (i + ½)·7/25.1 − ½ as the reference resamples."""
    column = [0.0, 1.0, 4.0, 9.0, 16.0, 25.0, 36.0]
    pos = torch.cat([torch.zeros(1), torch.tensor(column).repeat(7)])[:, None].repeat(1, 2)
    exact = interpolate_pos_embed(pos, (7, 7), (25, 25))[1:, 0].reshape(25, 25)[12]
    ref = interpolate_pos_embed(pos, (7, 7), (25, 25), reference=True)[1:, 0].reshape(25, 25)[12]
    by_hand = {scale: torch.tensor([_bicubic_1d(column, (i + 0.5) * 7 / scale - 0.5) for i in range(25)])
               for scale in (25, 25.1)}
    torch.testing.assert_close(exact, by_hand[25].float(), atol=1e-4, rtol=0)
    torch.testing.assert_close(ref, by_hand[25.1].float(), atol=1e-4, rtol=0)
    assert not torch.allclose(exact, ref, atol=1e-3)
    assert torch.equal(interpolate_pos_embed(pos, (7, 7), (7, 7), reference=True), pos)  # the grid unchanged


def test_pos_embed_interpolation_keeps_class_row_and_constants():
    pos = torch.cat([torch.full((1, 3), 7.0), torch.full((16, 3), -2.0)])
    out = interpolate_pos_embed(pos, (4, 4), (9, 9))
    assert out.shape == (1 + 81, 3)
    assert torch.equal(out[0], pos[0])
    torch.testing.assert_close(out[1:], torch.full((81, 3), -2.0))
    with pytest.raises(ValueError, match="rows"):
        interpolate_pos_embed(pos, (3, 3), (9, 9))


def test_bad_stride_or_block(enc):
    images = _images(1)
    for stride in (0, 17, 2.0):
        with pytest.raises(EncoderError, match="stride"):
            enc.patch_tokens(images, stride=stride)
    for block in (2, -3):
        with pytest.raises(EncoderError, match="2 blocks"):
            enc.patch_tokens(images, stride=8, block=block)
    with pytest.raises(EncoderError, match=r"\(b, 3, H, W\)"):
        enc.encode_image(torch.rand(3, 64, 64))


# --- gradients ------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["encode_image", "patch_tokens"])
def test_gradients_reach_the_images(enc, which):
    images = _images(2, size=80).requires_grad_(True)  # not input_size: the resize is differentiated too
    out = enc.encode_image(images) if which == "encode_image" else enc.patch_tokens(images, stride=8)
    (out * torch.linspace(-1, 1, out.numel()).reshape(out.shape)).sum().backward()
    grad = images.grad
    assert grad is not None and torch.isfinite(grad).all()
    assert grad.abs().sum() > 0
    assert (grad[0].abs().sum() > 0) and (grad[1].abs().sum() > 0)


def test_text_embeddings_carry_no_graph(enc):
    text = enc.encode_text(["a cow"])
    assert not text.requires_grad and torch.isfinite(text).all()


# --- input resolution -----------------------------------------------------------------------------


def test_encode_image_accepts_twice_the_resolution(enc):
    def smooth(seed, size):
        coarse = torch.rand(1, 3, 8, 8, generator=torch.Generator().manual_seed(seed))
        return F.interpolate(coarse, size=(size, size), mode="bilinear", align_corners=False)

    e1, e2, other = (enc.encode_image(smooth(s, n)) for s, n in ((2, 64), (2, 128), (3, 64)))
    assert e2.shape == (1, 32)
    # the same smooth picture at 2x is much closer than another picture (~0.002 vs ~0.1 here)
    assert (e1 - e2).norm() < 0.2 * (e1 - other).norm()
    flat = torch.full((1, 3, 64, 64), 0.3)
    torch.testing.assert_close(enc.encode_image(flat), enc.encode_image(torch.full((1, 3, 128, 128), 0.3)))


# --- prompts --------------------------------------------------------------------------------------


def test_count_tokens_includes_start_and_end(enc):
    assert enc.count_tokens("a photo") == 4
    assert enc.count_tokens("a " * 75) == 77


@pytest.mark.parametrize("prompt", ["", "   ", "\n\t"])
def test_empty_prompt_is_refused(enc, prompt):
    with pytest.raises(EncoderError, match="empty prompt"):
        enc.encode_text([prompt])


def test_over_long_prompt_is_refused_with_counts(enc):
    enc.check_prompt("a " * 75)  # 77 tokens: exactly fits
    with pytest.raises(EncoderError) as info:
        enc.encode_text(["a cow", "a " * 80])
    message = str(info.value)
    assert "82 tokens" in message and "77" in message and "\n" not in message
    assert isinstance(info.value, ValueError)
    with pytest.raises(EncoderError, match="78 tokens"):
        enc.check_prompt("a " * 76)


def test_no_prompts_is_refused(enc):
    with pytest.raises(EncoderError, match="at least one"):
        enc.encode_text([])


# --- specs, weights -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "spec, needle",
    [
        ("ViT-Z-99", "unknown encoder architecture 'ViT-Z-99'"),
        ("ViT-Z-99:openai", "unknown encoder architecture"),
        ("ViT-B-32:nonsense_tag", "unknown pretrained tag 'nonsense_tag' for ViT-B-32"),
        ("ViT-B-32:/no/such/file.safetensors", "checkpoint file not found"),
        ("ViT-B-32:", "needs a pretrained tag"),
        ("random:", "needs an architecture"),
        ("RN50", "no open_clip ViT image tower"),
        ("tiny:openai", "no pretrained tags"),
        ("", "empty encoder spec"),
    ],
)
def test_bad_specs(spec, needle):
    with pytest.raises(EncoderError) as info:
        load_encoder(spec)
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_unknown_arch_lists_valid_examples():
    with pytest.raises(EncoderError) as info:
        load_encoder("ViT-Z-99")
    assert "ViT-B-32" in str(info.value) and "tiny" in str(info.value)


def test_tiny_options_only_for_tiny():
    encoder = load_encoder("tiny", layers=3, patch_size=8, image_size=32)
    assert (encoder.n_blocks, encoder.patch_size, encoder.input_size) == (3, 8, 32)
    with pytest.raises(EncoderError, match="only to the 'tiny'"):
        load_encoder("random:ViT-B-32", layers=3)
    with pytest.raises(EncoderError, match="unknown tiny encoder options"):
        load_encoder("tiny", depth=3)
    with pytest.raises(EncoderError, match="divisible"):
        tiny_encoder(width=64, heads=3)


@pytest.fixture
def empty_caches(tmp_path, monkeypatch):
    """Point the Hugging Face hub cache and open_clip's ~/.cache/clip at an empty folder."""
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hub"))
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("MIDEFORM_ALLOW_DOWNLOAD", raising=False)
    return tmp_path


def test_missing_weights_fail_fast_with_one_clear_line(empty_caches):
    start = time.perf_counter()
    with pytest.raises(EncoderError) as info:
        load_encoder("ViT-B-32:openai")
    assert time.perf_counter() - start < 5.0
    message = str(info.value)
    assert "\n" not in message
    assert "ViT-B-32:openai" in message
    assert "timm/vit_base_patch32_clip_224.openai/open_clip_model.safetensors" in message
    assert str(empty_caches / "hub") in message and "HF_HOME" in message
    assert "MIDEFORM_ALLOW_DOWNLOAD=1" in message
    assert "--encoder ViT-B-32:/path/file.safetensors" in message
    with pytest.raises(EncoderError, match="ViT-B-32:openai are not on this machine"):
        load_encoder("ViT-B-32")  # the default tag is openai


def test_allowed_download_failure_is_one_line(empty_caches, monkeypatch):
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)  # its http layer then refuses
    monkeypatch.setenv("MIDEFORM_ALLOW_DOWNLOAD", "1")
    start = time.perf_counter()
    with pytest.raises(EncoderError) as info:
        load_encoder("ViT-B-32:openai")
    assert time.perf_counter() - start < 5.0
    assert str(info.value).startswith("downloading the weights for ViT-B-32:openai failed")
    assert "\n" not in str(info.value)


def test_url_tags_are_looked_for_in_open_clip_cache(empty_caches):
    with pytest.raises(EncoderError) as info:
        load_encoder("ViT-B-32:laion400m_e31")
    assert str(empty_caches / ".cache" / "clip" / "vit_b_32-quickgelu-laion400m_e31-d867053b.pt") in str(info.value)


def test_cached_weights_are_used_with_the_tags_settings(empty_caches, monkeypatch):
    # A hub cache holding the file, laid out as huggingface_hub writes it.
    repo = empty_caches / "hub" / "models--timm--vit_base_patch32_clip_224.openai"
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text("abc123")
    weights = repo / "snapshots" / "abc123" / "open_clip_model.safetensors"
    weights.parent.mkdir(parents=True)
    weights.write_bytes(b"not really weights")
    seen = {}

    def fake_create_model(name, pretrained=None, **kwargs):
        seen.update(name=name, pretrained=pretrained, **kwargs)
        raise RuntimeError("stop here")

    monkeypatch.setattr(open_clip, "create_model", fake_create_model)
    with pytest.raises(EncoderError, match="could not load .* into ViT-B-32: stop here"):
        load_encoder("ViT-B-32:openai")
    assert seen["name"] == "ViT-B-32" and seen["pretrained"] == str(weights)
    assert seen["force_quick_gelu"] is True  # the openai weights were trained with QuickGELU
    assert tuple(seen["force_preprocess_cfg"]["mean"]) == open_clip.OPENAI_DATASET_MEAN


@pytest.mark.parametrize("suffix", [".safetensors", ".pt"])
def test_checkpoint_round_trip(tmp_path, suffix):
    original = tiny_encoder(seed=3)
    state = {k: v.contiguous() for k, v in original.model.state_dict().items()}
    path = tmp_path / f"tiny{suffix}"
    save_file(state, str(path)) if suffix == ".safetensors" else torch.save(state, path)
    loaded = load_encoder(f"tiny:{path}")  # seed 0 init, then the file's weights
    assert loaded.describe()["source"] == str(path)
    images, prompts = _images(1), ["a cow"]
    with torch.no_grad():
        assert torch.equal(loaded.encode_image(images), original.encode_image(images))
        assert torch.equal(loaded.encode_text(prompts), original.encode_text(prompts))
        assert torch.equal(loaded.patch_tokens(images, 8), original.patch_tokens(images, 8))
        assert not torch.equal(tiny_encoder(seed=0).encode_image(images), original.encode_image(images))


def test_checkpoint_of_another_architecture_is_refused(tmp_path):
    path = tmp_path / "two_blocks.safetensors"
    save_file({k: v.contiguous() for k, v in tiny_encoder().model.state_dict().items()}, str(path))
    with pytest.raises(EncoderError, match="could not load .*two_blocks.safetensors into tiny"):
        load_encoder(f"tiny:{path}", layers=3)


def test_tiny_is_seeded_and_leaves_global_rng_alone():
    torch.manual_seed(123)
    expected_next = torch.rand(3)
    torch.manual_seed(123)
    a, b, c = tiny_encoder(), tiny_encoder(), tiny_encoder(seed=1)
    assert torch.equal(torch.rand(3), expected_next)
    pa, pb, pc = (e.model.visual.conv1.weight for e in (a, b, c))
    assert torch.equal(pa, pb) and not torch.equal(pa, pc)


def test_random_vit_b32_dense_tokens():
    encoder = load_encoder("random:ViT-B-32")
    assert (encoder.input_size, encoder.patch_size, encoder.n_blocks) == (224, 32, 12)
    with torch.no_grad():
        tokens = encoder.patch_tokens(torch.rand(1, 3, 224, 224), stride=8)
    assert tokens.shape == (1, 25, 25, 768)
    assert torch.isfinite(tokens).all()


def test_one_pass_embedding_and_tokens_match_separate_calls():
    from mideform.guidance.clip.encoders import tiny_encoder

    enc = tiny_encoder(layers=3, patch_size=16, image_size=64)
    images = torch.rand(2, 3, 64, 64)
    emb, tokens = enc.encode_image_and_tokens(images, stride=16)
    torch.testing.assert_close(emb, enc.encode_image(images), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(tokens, enc.patch_tokens(images, stride=16), atol=1e-6, rtol=1e-6)
    emb8, tokens8 = enc.encode_image_and_tokens(images, stride=8, block=1)
    assert emb8 is None
    torch.testing.assert_close(tokens8, enc.patch_tokens(images, stride=8, block=1))


def test_the_bundled_model_names_the_words_it_never_saw(capsys, tmp_path):
    """With the bundled model (what auto falls back to without CLIP weights), one line names the
    prompt's words absent from its training captions, and the run goes on."""
    from mideform.geometry.shapes import icosphere
    from mideform.guidance.clip.encoders.specs import bundled_vocabulary, unknown_words
    from mideform.run import deform

    known, data = bundled_vocabulary()
    assert {"tall", "sphere", "cube", "twisted", "a"} <= known and "giraffe" not in known
    assert unknown_words(["a tall sphere", "a sphere", None]) is None
    line = unknown_words(["a tall giraffe", "a zebra"])
    assert line.startswith("the bundled encoder never saw 'giraffe', 'zebra' in training") and "box, sphere" in line
    summary = deform(icosphere(1), "a tall giraffe", "a zebra", tmp_path / "o", preset="tiny", encoder="bundled",
                     iters=1, progress=False, figures=False)
    err = capsys.readouterr().err.splitlines()
    assert [l for l in err if "never saw" in l] == [f"mideform: {line}"]
    assert summary["iterations_done"] == 1 and summary["encoder"]["name"] == "bundled"
    deform(icosphere(1), "a tall sphere", "a sphere", tmp_path / "p", preset="tiny", encoder="bundled", iters=1,
           progress=False, figures=False)
    assert "never saw" not in capsys.readouterr().err


def test_the_bundled_encoder_loads_other_weights_of_its_architecture_with_their_config(tmp_path):
    """bundled_encoder(weights=W) loads W with the model config in the .json beside it (a training
    run's output), and refuses in one line weights without that .json."""
    import shutil

    from mideform.guidance.clip.encoders.specs import BUNDLED_WEIGHTS, bundled_encoder

    shipped = bundled_encoder("cpu")
    sd = {k: v.clone() for k, v in shipped.model.state_dict().items()}
    sd["text_projection"] = sd["text_projection"] * 2.0  # scales every text embedding, its direction unchanged
    save_file(sd, str(tmp_path / "other.safetensors"))
    shutil.copy(BUNDLED_WEIGHTS.replace(".safetensors", ".json"), tmp_path / "other.json")
    other = bundled_encoder("cpu", str(tmp_path / "other.safetensors"))
    assert other.model.visual.positional_embedding.shape == shipped.model.visual.positional_embedding.shape
    assert torch.equal(other.model.text_projection, 2.0 * shipped.model.text_projection)
    assert not torch.equal(other.model.text_projection, shipped.model.text_projection)
    (tmp_path / "other.json").unlink()
    with pytest.raises(EncoderError, match="^no bundled weights at .*other.safetensors with other.json beside them$"):
        bundled_encoder("cpu", str(tmp_path / "other.safetensors"))


def test_the_bundled_spec_with_a_path_loads_those_weights_and_reads_their_vocabulary(tmp_path):
    """--encoder bundled:/path loads a training run's weights, and the words it warns about are those
    missing from that run's captions, not the shipped model's."""
    import json
    import shutil

    from mideform.guidance.clip.encoders.specs import BUNDLED_WEIGHTS, bundled_encoder, unknown_words

    shutil.copy(BUNDLED_WEIGHTS, tmp_path / "run.safetensors")
    meta = json.loads(open(BUNDLED_WEIGHTS.replace(".safetensors", ".json")).read())
    assert unknown_words(["a zebra"]) is not None
    meta["data"]["train_captions"] = [*meta["data"]["train_captions"], "a zebra"]
    (tmp_path / "run.json").write_text(json.dumps(meta))
    enc = load_encoder(f"bundled:{tmp_path / 'run.safetensors'}")
    assert enc.name == "bundled" and enc.pretrained == str(tmp_path / "run.safetensors")
    shipped = bundled_encoder("cpu")
    assert all(torch.equal(a, b) for a, b in zip(enc.model.state_dict().values(), shipped.model.state_dict().values()))
    assert unknown_words(["a zebra"], enc.pretrained) is None
    with pytest.raises(EncoderError, match="^'bundled:' needs a weights path"):
        load_encoder("bundled:")
    with pytest.raises(EncoderError, match="^no bundled weights at"):
        load_encoder(f"bundled:{tmp_path / 'missing.safetensors'}")
