"""Tiny random diffusion pipelines for the tests, built from configs and saved with ``save_pretrained``:
DeepFloyd IF stage I and II (a T5 text encoder; UNets of IF's own block types, ``if_unet``) and Stable
Diffusion (a CLIP text encoder, SD's block types and a VAE). Tokenizers are made here (a word-level
vocabulary with ``tokenizers``; IF stage I's a sentencepiece model), never committed."""
from __future__ import annotations

from pathlib import Path

import torch

WORDS = ["<pad>", "</s>", "<unk>", "a", "cube", "sphere", "tall", "flat", "cow", "robot", "lion", "chair", "front",
         "side", "back", "overhead", "view", "of", "the", "3d", "render", ",", "blurry", "ugly"]


def tokenizer():
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    t = Tokenizer(models.WordLevel({w: i for i, w in enumerate(WORDS)}, unk_token="<unk>"))
    t.pre_tokenizer = pre_tokenizers.Whitespace()
    return PreTrainedTokenizerFast(tokenizer_object=t, pad_token="<pad>", eos_token="</s>", unk_token="<unk>",
                                   model_max_length=77)


def unet(in_channels: int, out_channels: int, **kw):
    """A Stable Diffusion UNet: SD's block types, cross-attention over the text encoder's states as they are."""
    from diffusers import UNet2DConditionModel

    torch.manual_seed(in_channels)
    # four levels, attention at the coarsest only
    return UNet2DConditionModel(sample_size=16, in_channels=in_channels, out_channels=out_channels, layers_per_block=1,
                                block_out_channels=(8, 8, 16, 16), down_block_types=("DownBlock2D",) * 3 + ("CrossAttnDownBlock2D",),
                                up_block_types=("CrossAttnUpBlock2D",) + ("UpBlock2D",) * 3, cross_attention_dim=16,
                                norm_num_groups=4, attention_head_dim=2, **kw)


# DeepFloyd IF's UNets, as IF-I-*-v1.0 and IF-II-*-v1.0 configure theirs (and diffusers' own IF pipeline
# tests, tests/pipelines/deepfloyd_if/__init__.py, build their dummies): ResNet down/upsampling blocks,
# "simple" cross-attention blocks whose attention takes the text as added keys and values beside the
# image's own, T5's states projected (encoder_hid_dim -> cross_attention_dim) and pooled into the time
# embedding (addition_embed_type "text"), group norm over the text, scale-shift time conditioning.
T5_WIDTH = 24  # the tiny T5's hidden size: IF's encoder_hid_dim (T5-XXL's 4096)
IF_CROSS_WIDTH = 32  # the IF UNets' cross_attention_dim, not T5's; a multiple of 32 (the text's group norm's groups)
IF_DOWN_BLOCKS = ("ResnetDownsampleBlock2D",) * 3 + ("SimpleCrossAttnDownBlock2D",)
IF_MID_BLOCK = "UNetMidBlock2DSimpleCrossAttn"
IF_UP_BLOCKS = ("SimpleCrossAttnUpBlock2D",) + ("ResnetUpsampleBlock2D",) * 3
IF_OPTIONS = dict(encoder_hid_dim=T5_WIDTH, encoder_hid_dim_type="text_proj", cross_attention_dim=IF_CROSS_WIDTH,
                  addition_embed_type="text", addition_embed_type_num_heads=2, cross_attention_norm="group_norm",
                  resnet_time_scale_shift="scale_shift", act_fn="gelu")
IF_STAGE2_OPTIONS = dict(class_embed_type="timestep", time_embedding_act_fn="gelu", mid_block_scale_factor=1.414)


def if_unet(in_channels: int, out_channels: int, sample_size: int, **kw):
    """An IF UNet (stage I: 3 channels in; stage II: 6, with ``IF_STAGE2_OPTIONS``): four levels,
    attention at the coarsest and in the middle only, as stage II's 256² input attends over 32²
    positions there."""
    from diffusers import UNet2DConditionModel
    from diffusers.models.attention_processor import AttnAddedKVProcessor

    torch.manual_seed(in_channels)
    u = UNet2DConditionModel(sample_size=sample_size, in_channels=in_channels, out_channels=out_channels,
                             layers_per_block=1, block_out_channels=(8, 8, 16, 16), norm_num_groups=4, attention_head_dim=8,
                             down_block_types=IF_DOWN_BLOCKS, mid_block_type=IF_MID_BLOCK, up_block_types=IF_UP_BLOCKS,
                             **IF_OPTIONS, **kw)
    # the added-KV processor (these blocks' own default is its scaled_dot_product_attention twin,
    # AttnAddedKVProcessor2_0, which is what from_pretrained gives back: processors are not saved)
    u.set_attn_processor(AttnAddedKVProcessor())
    return u


def t5_tokenizer(folder: Path):
    """A T5 tokenizer as IF ships its own: a sentencepiece model (spiece.model) and its config, no
    tokenizer.json, so that loading it goes through sentencepiece as a real IF folder's does."""
    import sentencepiece as spm
    from transformers import T5Tokenizer

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = folder / "text.txt"
    text.write_text("\n".join([" ".join(WORDS[3:])] * 20 + ["a cube", "a tall sphere", "a flat sphere"] * 20))
    spm.SentencePieceTrainer.train(input=str(text), model_prefix=str(folder / "spiece"), vocab_size=30,
                                   model_type="unigram", pad_id=0, eos_id=1, unk_id=2, bos_id=-1, minloglevel=2)
    text.unlink()
    return T5Tokenizer(vocab_file=str(folder / "spiece.model"), extra_ids=0)


def _as_if_ships_it(tokenizer_folder: Path, spiece: Path) -> None:
    """The saved tokenizer folder as IF's: its sentencepiece model instead of tokenizer.json."""
    (tokenizer_folder / "tokenizer.json").unlink(missing_ok=True)
    (tokenizer_folder / "spiece.model").write_bytes(spiece.read_bytes())


def t5():
    from transformers import T5Config, T5EncoderModel

    torch.manual_seed(1)
    return T5EncoderModel(T5Config(vocab_size=len(WORDS) + 8, d_model=T5_WIDTH, d_ff=32, num_layers=1, num_heads=2, d_kv=8))


def if_stage1(folder: Path) -> Path:
    from diffusers import DDPMScheduler, IFPipeline

    sched = DDPMScheduler(num_train_timesteps=1000, beta_schedule="squaredcos_cap_v2", variance_type="learned_range")
    folder = Path(folder)
    tok = t5_tokenizer(folder.parent / f"{folder.name}-spiece")
    IFPipeline(tokenizer=tok, text_encoder=t5(), unet=if_unet(3, 6, 64), scheduler=sched, safety_checker=None,
               feature_extractor=None, watermarker=None, requires_safety_checker=False).save_pretrained(folder)
    _as_if_ships_it(folder / "tokenizer", folder.parent / f"{folder.name}-spiece" / "spiece.model")
    return folder


def if_stage2(folder: Path) -> Path:
    from diffusers import DDPMScheduler, IFSuperResolutionPipeline

    sched = DDPMScheduler(num_train_timesteps=1000, beta_schedule="squaredcos_cap_v2", variance_type="learned_range")
    IFSuperResolutionPipeline(tokenizer=tokenizer(), text_encoder=t5(), unet=if_unet(6, 6, 256, **IF_STAGE2_OPTIONS),
                              scheduler=sched, image_noising_scheduler=DDPMScheduler(), safety_checker=None,
                              feature_extractor=None, watermarker=None, requires_safety_checker=False).save_pretrained(folder)
    return Path(folder)


def stable_diffusion(folder: Path, prediction_type: str = "epsilon") -> Path:
    from diffusers import AutoencoderKL, PNDMScheduler, StableDiffusionPipeline
    from transformers import CLIPTextConfig, CLIPTextModel

    torch.manual_seed(2)
    clip = CLIPTextModel(CLIPTextConfig(vocab_size=len(WORDS) + 8, hidden_size=16, intermediate_size=32, num_hidden_layers=1,
                                        num_attention_heads=2, max_position_embeddings=77))
    vae = AutoencoderKL(block_out_channels=(4, 4, 8, 8), down_block_types=("DownEncoderBlock2D",) * 4,  # ÷8, as SD's
                        up_block_types=("UpDecoderBlock2D",) * 4, latent_channels=4, norm_num_groups=4, layers_per_block=1)
    StableDiffusionPipeline(vae=vae, text_encoder=clip, tokenizer=tokenizer(), unet=unet(4, 4),
                            scheduler=PNDMScheduler(prediction_type=prediction_type, steps_offset=1), safety_checker=None,
                            feature_extractor=None, requires_safety_checker=False).save_pretrained(folder)
    return Path(folder)


def hub_cache(root: Path, repo_id: str, build, revision: str = "0123456789abcdef0123456789abcdef01234567") -> Path:
    """A Hugging Face cache (``hub/models--ORG--NAME/snapshots/<hash>/``, ``refs/main``) holding one
    tiny pipeline made by ``build(folder)``; returns the cache folder (HF_HUB_CACHE)."""
    repo = root / ("models--" + repo_id.replace("/", "--"))
    build(repo / "snapshots" / revision)
    (repo / "refs").mkdir(parents=True, exist_ok=True)
    (repo / "refs" / "main").write_text(revision)
    return root
