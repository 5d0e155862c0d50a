"""Score distillation with models: the gradient through a tiny IF UNet against a hand computation, the
cascade's stage II, v-prediction, SD's latents, the loaders' checks and refusals, the Hugging Face cache
without the network, the prompt cache, the settings, and the guidance in a run. Every model is a tiny
random one built here from a config (tiny_diffusion.py); the tiny IF stages are built from IF's own
block types, which ``test_the_tiny_if_stages_are_built_as_if_builds_its_own`` checks.

The pure maths (the gradient with a stand-in predictor, CFG's forms, timesteps, schedules, view words)
is in test_score_distillation_maths.py and runs without diffusers; here only the tests that build or
load a model skip without the [diffusion] extra (``needs_diffusers``, and the ``models`` fixture)."""
import importlib.util
import json
import socket

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import tiny_diffusion as tiny
from mideform.config import ConfigError, resolve_config
from mideform.guidance.diffusion.models import DiffusionError, check_folder, parse_spec, resolve_folder
from mideform.guidance.diffusion.prompt_embeddings import prompt_embeddings
from mideform.guidance.diffusion.score_distillation import cascaded_condition, sds_gradient
from mideform.guidance.diffusion.score_model import load_score_model
from mideform.options import schedule



def _installed(name: str) -> bool:
    """Whether ``name`` can be imported, without importing it (diffusers takes seconds)."""
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # a blocked import (sys.modules[name] = None, or a refusing finder)
        return False


EXTRA_MISSING = "the [diffusion] extra (diffusers, transformers) is not installed"
needs_diffusers = pytest.mark.skipif(not (_installed("diffusers") and _installed("transformers")), reason=EXTRA_MISSING)
T5 = tiny.T5_WIDTH  # the width of IF's text embeddings (its UNets project them to their cross-attention width)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    pytest.importorskip("diffusers", reason=EXTRA_MISSING)
    pytest.importorskip("transformers", reason=EXTRA_MISSING)
    root = tmp_path_factory.mktemp("diffusion")
    return {"if1": tiny.if_stage1(root / "if1"), "if2": tiny.if_stage2(root / "if2"),
            "sd": tiny.stable_diffusion(root / "sd"), "sd_v": tiny.stable_diffusion(root / "sd_v", "v_prediction")}


def _unet_eps(model, x_t, t, emb, labels=None):
    return model.unet(x_t, t, encoder_hidden_states=emb, class_labels=labels, return_dict=False)[0].float()


# --- the gradient ------------------------------------------------------------------------------
@pytest.mark.parametrize("form", ["standard", "gis"])
def test_the_gradient_is_w_t_times_the_guided_noise_less_the_noise(models, form):
    m = load_score_model(parse_spec(f"if:{models['if1']}"))
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(2, 3, 64, 64, generator=g) * 2 - 1
    noise = torch.randn(2, 3, 64, 64, generator=g)
    t = torch.tensor([30, 700])
    text, uncond = torch.randn(2, 77, T5, generator=g), torch.randn(2, 77, T5, generator=g)
    got = sds_gradient(m.predict, x0, t, noise, m.alphas_cumprod, m.add_noise, text, uncond, 7.5, form)
    # by hand: the noised image, both predictions separately, the guidance, w(t)
    ab = m.scheduler.alphas_cumprod[t].view(-1, 1, 1, 1)
    x_t = ab.sqrt() * x0 + (1 - ab).sqrt() * noise
    with torch.no_grad():
        e_y, e_0 = _unet_eps(m, x_t, t, text)[:, :3], _unet_eps(m, x_t, t, uncond)[:, :3]
    e_hat = e_0 + 7.5 * (e_y - e_0) if form == "standard" else e_y + 7.5 * (e_y - e_0)
    torch.testing.assert_close(got, (1 - ab) * (e_hat - noise), atol=1e-5, rtol=1e-4)
    assert got.abs().max() > 0


def test_the_cascaded_stage_two_takes_the_upsampled_image_noised_at_s(models):
    m = load_score_model(parse_spec(f"if:{models['if2']}", 2))
    g = torch.Generator().manual_seed(1)
    z0 = torch.rand(1, 3, 64, 64, generator=g) * 2 - 1
    x0 = torch.rand(1, 3, 256, 256, generator=g) * 2 - 1
    t, s = torch.tensor([500]), torch.tensor([100])
    noise_t, noise_s = torch.randn(1, 3, 256, 256, generator=g), torch.randn(1, 3, 256, 256, generator=g)
    text, uncond = torch.randn(1, 77, T5, generator=g), torch.randn(1, 77, T5, generator=g)
    cond = cascaded_condition(z0, s, noise_s, m.add_noise, 256)
    ab_s = m.scheduler.alphas_cumprod[s].view(-1, 1, 1, 1)
    up = F.interpolate(z0, (256, 256), mode="bilinear", align_corners=False)
    torch.testing.assert_close(cond, ab_s.sqrt() * up + (1 - ab_s).sqrt() * noise_s)
    got = sds_gradient(m.predict, x0, t, noise_t, m.alphas_cumprod, m.add_noise, text, uncond, 4.0, "gis",
                       condition=cond, class_labels=s)
    ab = m.scheduler.alphas_cumprod[t].view(-1, 1, 1, 1)
    inp = torch.cat([ab.sqrt() * x0 + (1 - ab).sqrt() * noise_t, cond], 1)
    with torch.no_grad():
        e_y, e_0 = _unet_eps(m, inp, t, text, s)[:, :3], _unet_eps(m, inp, t, uncond, s)[:, :3]
    torch.testing.assert_close(got, (1 - ab) * (e_y + 4.0 * (e_y - e_0) - noise_t), atol=1e-5, rtol=1e-4)
    # the class labels matter: another s gives another gradient
    other = sds_gradient(m.predict, x0, t, noise_t, m.alphas_cumprod, m.add_noise, text, uncond, 4.0, "gis",
                         condition=cond, class_labels=torch.tensor([900]))
    assert (other - got).abs().max() > 1e-6


def test_a_v_prediction_model_is_turned_into_noise(models):
    m = load_score_model(parse_spec(f"sd:{models['sd_v']}"))
    assert m.v_prediction and m.kind == "sd"
    x_t, t, emb = torch.randn(2, 4, 16, 16), torch.tensor([100, 800]), torch.randn(2, 77, 16)
    v = _unet_eps(m, x_t, t, emb)
    ab = m.scheduler.alphas_cumprod[t].view(-1, 1, 1, 1)
    torch.testing.assert_close(m.predict(x_t, t, emb), ab.sqrt() * v + (1 - ab).sqrt() * x_t, atol=1e-5, rtol=1e-4)


def test_sd_latents_are_the_vaes_with_one_views_encoder_recomputed_at_a_time(models):
    from mideform.guidance.diffusion.guidance import SdsGuidance

    m = load_score_model(parse_spec(f"sd:{models['sd']}"))
    cfg = resolve_config("tiny", prompt="a cube", guidance="sds", diffusion=f"sd:{models['sd']}")
    sds = SdsGuidance(cfg, m, None, {"a cube": torch.zeros(1, 77, 16)}, torch.zeros(1, 77, 16))
    x = (torch.rand(2, 3, 64, 64) * 2 - 1).requires_grad_(True)
    w = torch.randn(2, 4, 8, 8)
    z = sds._latents(x, torch.Generator().manual_seed(5))  # checkpointed per view
    assert z.shape == (2, 4, 8, 8)
    (z * w).sum().backward()
    # by hand, without checkpointing: the posterior's mean + std · ε with the same ε, times the factor
    eps = torch.randn((2, 4, 8, 8), generator=torch.Generator().manual_seed(5))
    x2 = x.detach().clone().requires_grad_(True)
    post = m.vae.encode(x2).latent_dist
    z2 = (post.mean + post.std * eps) * m.vae.config.scaling_factor
    (z2 * w).sum().backward()
    torch.testing.assert_close(z, z2.detach())
    torch.testing.assert_close(x.grad, x2.grad)
    assert x.grad.abs().max() > 0


# --- finding and checking models ------------------------------------------------------------------
IF_BLOCKS = {"down_block_types": ["ResnetDownsampleBlock2D"] * 3 + ["SimpleCrossAttnDownBlock2D"],
             "mid_block_type": "UNetMidBlock2DSimpleCrossAttn",
             "up_block_types": ["SimpleCrossAttnUpBlock2D"] + ["ResnetUpsampleBlock2D"] * 3}
IF_OPTIONS = {"encoder_hid_dim_type": "text_proj", "addition_embed_type": "text", "cross_attention_norm": "group_norm",
              "resnet_time_scale_shift": "scale_shift", "act_fn": "gelu"}
IF_STAGE1 = {"class_embed_type": None, "time_embedding_act_fn": None, "mid_block_scale_factor": 1}
IF_STAGE2 = {"class_embed_type": "timestep", "time_embedding_act_fn": "gelu", "mid_block_scale_factor": 1.414}


def test_the_tiny_if_stages_are_built_as_if_builds_its_own(models, tmp_path):
    """IF-I's and IF-II's block types and options in the saved configs (not Stable Diffusion's), T5's
    states projected from their own width, which is not the cross-attention's, and the loaded UNets'
    added-KV attention, the projection and the pooled text embedding as diffusers builds them."""
    from diffusers.models.attention_processor import AttnAddedKVProcessor, AttnAddedKVProcessor2_0
    from diffusers.models.embeddings import TextTimeEmbedding

    for key, stage, own in (("if1", 1, IF_STAGE1), ("if2", 2, IF_STAGE2)):
        config = json.loads((models[key] / "unet" / "config.json").read_text())
        t5 = json.loads((models[key] / "text_encoder" / "config.json").read_text())
        assert {k: config.get(k) for k in IF_BLOCKS} == IF_BLOCKS, key
        assert {k: config.get(k) for k in (*IF_OPTIONS, *own)} == {**IF_OPTIONS, **own}, key
        assert t5["model_type"] == "t5" and config["encoder_hid_dim"] == t5["d_model"] == T5, key
        assert config["cross_attention_dim"] != t5["d_model"], key
        m = load_score_model(parse_spec(f"if:{models[key]}", stage))
        processors = {type(p) for p in m.unet.attn_processors.values()}
        assert processors and processors <= {AttnAddedKVProcessor, AttnAddedKVProcessor2_0}, (key, processors)
        proj = m.unet.encoder_hid_proj
        assert (proj.in_features, proj.out_features) == (t5["d_model"], config["cross_attention_dim"]), key
        assert isinstance(m.unet.add_embedding, TextTimeEmbedding), key
        assert (m.unet.class_embedding is not None) == (stage == 2), key
    # the text encoder's embeddings, as prompt_embeddings gives them, are T5's width, which the UNet takes
    emb, uncond, _ = prompt_embeddings(parse_spec(f"if:{models['if1']}"), models["if1"], ["a cube"], cache=tmp_path)
    assert emb["a cube"].shape == uncond.shape == (1, 77, T5)
    m = load_score_model(parse_spec(f"if:{models['if1']}"))
    out = m.predict(torch.zeros(2, 3, 64, 64), torch.tensor([10, 10]), torch.cat([emb["a cube"], uncond]))
    assert out.shape == (2, 6, 64, 64) and (out[0] - out[1]).abs().max() > 0  # the text reaches the noise


def test_specs():
    assert parse_spec("if").source == "DeepFloyd/IF-I-XL-v1.0"
    assert parse_spec("if:m").source == "DeepFloyd/IF-I-M-v1.0"
    assert parse_spec("if", 2).source == "DeepFloyd/IF-II-L-v1.0" and parse_spec("if", 2).kind == "if2"
    assert parse_spec("sd:org/name").kind == "sd"
    with pytest.raises(DiffusionError, match="IF stage II comes as"):
        parse_spec("if:XL", 2)
    for bad in ("sd", "dalle", "sd:x"):
        if bad == "sd:x":
            with pytest.raises(DiffusionError, match="--diffusion-stage2"):
                parse_spec(bad, 2)
        else:
            with pytest.raises(DiffusionError):
                parse_spec(bad)


def test_wrong_folders_are_one_line(models, tmp_path):
    (tmp_path / "empty").mkdir()
    cases = [(f"if:{tmp_path / 'empty'}", 1, "not a diffusers pipeline"),
             (f"if:{models['sd']}", 1, "is a Stable Diffusion pipeline, not DeepFloyd IF stage I (give it as sd:PATH)"),
             (f"sd:{models['if1']}", 1, "is a DeepFloyd IF stage I pipeline, not Stable Diffusion"),
             (f"if:{models['if1']}", 2, "not DeepFloyd IF stage II"),
             (f"if:{tmp_path / 'nothing'}", 1, "no folder")]
    for text, stage, words in cases:
        spec = parse_spec(text, stage)
        with pytest.raises(DiffusionError) as err:
            check_folder(resolve_folder(spec), spec)
        assert words in str(err.value) and "\n" not in str(err.value)
    # a UNet of the wrong kind under the right pipeline name
    bad = tmp_path / "bad"
    tiny.if_stage1(bad)
    cfg = json.loads((bad / "unet" / "config.json").read_text())
    (bad / "unet" / "config.json").write_text(json.dumps(dict(cfg, in_channels=4)))
    with pytest.raises(DiffusionError, match="takes 4 channels; DeepFloyd IF stage I takes 3"):
        check_folder(bad, parse_spec(f"if:{bad}"))


def test_a_missing_model_names_the_id_the_cache_and_the_licence(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))
    monkeypatch.delenv("MIDEFORM_ALLOW_DOWNLOAD", raising=False)
    with pytest.raises(DiffusionError) as err:
        resolve_folder(parse_spec("if"))
    msg = str(err.value)
    assert "DeepFloyd/IF-I-XL-v1.0" in msg and str(tmp_path / "hub") in msg and "licence" in msg and "\n" not in msg


@pytest.fixture
def no_network(monkeypatch):
    """Any socket connection or name lookup fails the test."""
    def refuse(*a, **k):
        raise AssertionError(f"network use: {a[:2]}")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)


@needs_diffusers
def test_a_model_in_the_hub_cache_loads_without_the_network(tmp_path, monkeypatch, no_network):
    cache = tiny.hub_cache(tmp_path / "hub", "someone/tiny-sd", tiny.stable_diffusion)
    monkeypatch.setenv("HF_HUB_CACHE", str(cache))
    spec = parse_spec("sd:someone/tiny-sd")
    folder = resolve_folder(spec)
    assert folder == cache / "models--someone--tiny-sd" / "snapshots" / "0123456789abcdef0123456789abcdef01234567"
    m = load_score_model(spec)
    assert m.vae is not None and m.size == 16 * 8  # its UNet's sample size times the VAE's factor (512 for SD 1.x)
    emb, uncond, report = prompt_embeddings(spec, folder, ["a cube"], cache=tmp_path / "prompts")
    assert emb["a cube"].shape == (1, 77, 16) and report["misses"] == 2


def test_the_prompt_cache_hits_misses_and_keys_by_model(models, tmp_path, no_network):
    spec = parse_spec(f"if:{models['if1']}")
    cache = tmp_path / "prompts"
    first, u1, r1 = prompt_embeddings(spec, models["if1"], ["a cube", "a tall sphere"], "blurry", cache=cache)
    assert (r1["hits"], r1["misses"]) == (0, 3) and r1["dtype"] == "torch.bfloat16"
    again, u2, r2 = prompt_embeddings(spec, models["if1"], ["a cube", "a tall sphere"], "blurry", cache=cache)
    assert (r2["hits"], r2["misses"]) == (3, 0)
    torch.testing.assert_close(again["a cube"], first["a cube"])
    assert (first["a cube"] - first["a tall sphere"]).abs().max() > 0  # different prompts, different embeddings
    _, _, r3 = prompt_embeddings(spec, models["if1"], ["A Cube "], "blurry", cache=cache)
    assert r3["misses"] == 1  # the key is the text as given
    sd = parse_spec(f"sd:{models['sd']}")
    _, _, r4 = prompt_embeddings(sd, models["sd"], ["a cube"], "blurry", cache=cache)
    assert r4["misses"] == 2  # another model's encoder: its own entries


# --- settings ------------------------------------------------------------------------------------------
def test_sds_turns_the_clip_terms_off_unless_weighted():
    c = resolve_config("demo", prompt="a cube", guidance="sds")
    assert (c.w_clip, c.w_delta, c.beta) == (0.0, 0.0, 0.0)
    c = resolve_config("demo", prompt="a cube", guidance="sds", w_clip=0.5)
    assert (c.w_clip, c.w_delta, c.beta) == (0.5, 0.0, 0.0)
    assert resolve_config("demo", prompt="a cube").w_clip == 1.0


@pytest.mark.parametrize("settings, words", [
    (dict(image_prompt=("x.png",)), "score distillation is guided by text"),
    (dict(diffusion="sd:x", diffusion_stage2="if"), "is not IF stage I"),
    (dict(stage2_weight="0.1>0.2"), "needs its length"),
    (dict(diffusion="dalle"), "--diffusion dalle"),
])
def test_sds_settings_that_do_not_fit_are_one_line(settings, words):
    with pytest.raises(ConfigError, match=words):
        resolve_config("tiny", prompt="a cube", guidance="sds", **settings)


def test_the_geometry_in_style_preset():
    c = resolve_config("geometry-in-style", prompt="a 3d render of a robot lion")
    assert (c.param, c.normals_lambda, c.guidance, c.diffusion_stage2, c.iters, c.lr, c.sds_passes) == \
        ("normals", 8.0, "sds", "if", 2500, 0.002, 2)
    assert (c.w_sds, c.alpha, c.w_clip, c.beta, c.guidance_scale, c.cfg_form, c.views, c.res) == \
        (100.0, 0.0, 0.0, 0.0, 100.0, "gis", 8, 512)
    assert schedule(c.stage2_weight)(999) == pytest.approx(0.2)
    assert (c.dist_max, c.elev_beta, c.fov_min, c.fov_max, c.fov, c.background, c.guidance_res, c.normals_centring,
            c.light, c.scene, c.tone, c.recentre, c.t_min, c.t_max) == \
        (3.0, 1.0, 60.0, 60.0, "reference", "white", 224, "rescale", "cosine", "reference", "linear", True, 0.02, 0.98)
    from mideform.render.cameras import reference_fov
    assert reference_fov(60.0) == 90.0  # their integer projection matrix's quirk, as --fov reference rounds it


def test_the_preset_without_the_if_weights_is_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    from mideform.cli import main

    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))
    monkeypatch.delenv("MIDEFORM_ALLOW_DOWNLOAD", raising=False)
    from mideform.geometry.shapes import icosphere
    from mideform.io import write_obj
    write_obj(tmp_path / "ball.obj", *icosphere(2))
    code = main(["deform", str(tmp_path / "ball.obj"), "--prompt", "a cube", "--preset", "geometry-in-style",
                 "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "DeepFloyd/IF-I-XL-v1.0" in err and "licence" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


# --- in a run ------------------------------------------------------------------------------------------
def test_a_tiny_sds_run_moves_the_mesh_with_the_region_symmetry_and_intersection_check(models, tmp_path, monkeypatch):
    from mideform.geometry.shapes import icosphere
    from mideform.io import load_mesh, write_obj
    from mideform.run import deform

    monkeypatch.setenv("MIDEFORM_CACHE", str(tmp_path / "cache"))
    V, F = icosphere(3)
    write_obj(tmp_path / "ball.obj", V, F)
    s = deform(tmp_path / "ball.obj", "a cube", None, tmp_path / "r", preset="tiny", guidance="sds",
               diffusion=f"if:{models['if1']}", diffusion_stage2=f"if:{models['if2']}", stage2_weight="0.5",
               region="box:-2,-0.2,-2,2,2,2", symmetry="x", sds_passes=2, lr=0.02, progress=False, figures=False)
    assert s["guidance"]["kind"] == "sds" and s["guidance"]["stage2"]["kind"] == "if2"
    assert s["encoder"] is None and "rss" in s["peak_memory_mib"]
    assert s["intersections"]["new_pairs_after"] == 0  # the mesh written adds no self-intersection
    res = load_mesh(tmp_path / "r" / "result.obj").V_file
    d = np.linalg.norm(res - V, axis=1)
    assert d.max() > 1e-4  # it moved
    inside = np.zeros(len(V), bool)
    inside[F[(V[F][:, :, 1] >= -0.2).all(axis=1)].ravel()] = True
    assert d[~inside].max() < 1e-6  # the region's outside held
    mirrored = res[np.argmin(np.linalg.norm((V * [-1, 1, 1])[:, None] - V[None], axis=2), axis=1)] * [-1, 1, 1]
    assert np.abs(mirrored - res).max() < 1e-5
    log = [json.loads(line) for line in (tmp_path / "r" / "log.jsonl").read_text().splitlines()]
    assert all("sds" in row and "clip" not in row for row in log)
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    steps = ckpt["state"]["optimizer"]["state"][0]["step"]
    assert float(steps) == 2 * s["iterations_done"]  # two Adam steps per render


def test_two_passes_step_with_g1_then_g1_plus_g2_both_at_the_first_parameters(models, tmp_path, monkeypatch):
    """Geometry in Style's loop: two losses with fresh noise, a step after each, the gradients not
    cleared in between, both at the iteration's first parameters. Each pass's gradient is
    recomputed here on its own from the same parameters, views and noise."""
    from mideform.geometry.shapes import icosphere
    from mideform.run.assemble import assemble, prepare_guidance

    monkeypatch.setenv("MIDEFORM_CACHE", str(tmp_path / "cache"))
    V, F = icosphere(2)
    cfg = resolve_config("tiny", prompt="a cube", guidance="sds", diffusion=f"if:{models['if1']}", sds_passes=2,
                         lr=0.05, t_min=0.3, t_max=0.7)
    d = assemble(V, F, cfg, prepare_guidance(cfg))
    grads, step = [], d.optimizer.step
    monkeypatch.setattr(d.optimizer, "step", lambda: (grads.append(d.parameterization.parameter.grad.clone()), step())[1])
    start = d.parameterization.parameter.detach().clone()
    d.step(0)
    assert len(grads) == 2
    g1, g12 = grads
    # each pass alone, at the parameters the iteration started from: the same render, pass 0 then pass 1
    from mideform.optimize.views import iteration_views
    from mideform.guidance.guidance import Clock
    from mideform.optimize.losses import loss_weights

    e = assemble(V, F, cfg, prepare_guidance(cfg))
    with torch.no_grad():
        e.parameterization.parameter.copy_(start)
    extent = float((V.max(0) - V.min(0)).max()) / 2
    views = iteration_views(cfg, 0, extent, e.source_extent)
    alone, w = [], loss_weights(cfg)
    for k in range(2):  # pass k: its own render of the same views, the guidance's k-th draw of noise
        terms = e.losses(e.vertices(), views, Clock(), pass_index=k)
        e.optimizer.zero_grad()
        sum(w[n] * v for n, v in terms.items()).backward()
        alone.append(e.parameterization.parameter.grad.clone())
    torch.testing.assert_close(g1, alone[0], atol=1e-6, rtol=1e-4)
    torch.testing.assert_close(g12, alone[0] + alone[1], atol=1e-6, rtol=1e-4)
    assert (alone[1] - alone[0]).abs().max() > 1e-6 * alone[0].abs().max()  # fresh noise: another gradient


def test_importing_mideform_turns_the_hub_offline_unless_downloads_are_allowed():
    import os
    import subprocess
    import sys

    code = "import mideform, huggingface_hub.constants as c; print(c.HF_HUB_OFFLINE)"
    env = {k: v for k, v in os.environ.items() if k not in ("HF_HUB_OFFLINE", "MIDEFORM_ALLOW_DOWNLOAD")}
    run = lambda extra: subprocess.run([sys.executable, "-c", code], env=dict(env, **extra), capture_output=True,  # noqa: E731
                                       text=True, check=True).stdout.strip()
    assert run({}) == "True"
    assert run({"MIDEFORM_ALLOW_DOWNLOAD": "1"}) == "False"


def test_stable_diffusion_guidance_reaches_the_views_through_its_vae(models, tmp_path, monkeypatch):
    from types import SimpleNamespace

    from mideform.guidance.guidance import Clock, RenderedViews
    from mideform.guidance.diffusion.guidance import SdsGuidance

    monkeypatch.setenv("MIDEFORM_CACHE", str(tmp_path / "cache"))
    spec = parse_spec(f"sd:{models['sd']}")
    cfg = resolve_config("tiny", prompt="a cube", guidance="sds", diffusion=f"sd:{models['sd']}", view_prompts=True)
    emb, uncond, _ = prompt_embeddings(spec, models["sd"], ["a cube" + s for s in ("", ", front view", ", side view",
                                                                                   ", back view", ", overhead view")])
    sds = SdsGuidance(cfg, load_score_model(spec), None, emb, uncond)
    images = torch.rand(2, 3, 32, 32, requires_grad=True)
    cams = [SimpleNamespace(elevation=10.0, azimuth=0.0), SimpleNamespace(elevation=80.0, azimuth=90.0)]
    loss = sds.terms(RenderedViews(images, SimpleNamespace(cameras=cams, iteration=3), None, ()), Clock())["sds"]
    loss.backward()
    assert torch.isfinite(images.grad).all() and images.grad.abs().max() > 0


def test_bench_times_score_distillation_through_the_registry(models, tmp_path, monkeypatch, capsys):
    """bench builds its guidance as a run does, so it times score distillation's stages too."""
    from mideform.cli import main

    monkeypatch.setenv("MIDEFORM_CACHE", str(tmp_path / "cache"))
    assert main(["bench", "--preset", "tiny", "--guidance", "sds", "--diffusion", f"if:{models['if1']}",
                 "--timed-iters", "1", "--subdivisions", "1"]) == 0
    out = capsys.readouterr().out
    assert "guidance sds" in out and "guidance_fwd" in out


def test_bench_of_a_missing_model_is_one_line(capsys, tmp_path, monkeypatch):
    from mideform.cli import main

    monkeypatch.setenv("MIDEFORM_CACHE", str(tmp_path / "cache"))
    assert main(["bench", "--guidance", "sds", "--diffusion", f"if:{tmp_path / 'nowhere'}", "--timed-iters", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mideform: error:")


def test_clip_terms_weighted_beside_score_distillation_run_both(models, tmp_path, monkeypatch):
    from mideform.geometry.shapes import icosphere
    from mideform.run import deform

    monkeypatch.setenv("MIDEFORM_CACHE", str(tmp_path / "cache"))
    s = deform(icosphere(2), "a cube", None, tmp_path / "r", preset="tiny", iters=2, guidance="sds",
               diffusion=f"if:{models['if1']}", w_clip=0.5, progress=False, figures=False)
    assert s["guidance"]["kind"] == "combined" and s["encoder"] is not None
    row = json.loads((tmp_path / "r" / "log.jsonl").read_text().splitlines()[-1])
    assert "clip" in row and "sds" in row
