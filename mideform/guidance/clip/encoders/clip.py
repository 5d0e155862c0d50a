"""open_clip's CLIP ViTs as an ``Encoder``, with dense (reduced-stride) patch tokens.

``ClipEncoder(arch, pretrained)`` builds and freezes the open_clip model (its weights found by
``weights``); ``specs.load_encoder`` turns a command-line spec into one.

``patch_tokens`` replays ``VisionTransformer.forward`` (open_clip 4.3) up to a chosen block, with the
patch-embedding convolution applied at a smaller stride and the positional embedding's patch grid
interpolated bicubically to the denser grid (as in Amir et al., "Deep ViT Features as Dense Visual
Descriptors", which TextDeformer uses).
"""
from __future__ import annotations

import contextlib
import logging
import os

import open_clip
import torch
import torch.nn.functional as F
from open_clip.transformer import VisionTransformer

from .base import Encoder, EncoderError
from .stem import ConvStem
from ...hub import first_line
from .weights import _pretrained_weights

__all__ = ["ClipEncoder", "interpolate_pos_embed"]

DEFAULT_ARCH = "ViT-B-32"
DEFAULT_PRETRAINED = "openai"

_CHECKPOINT_SUFFIXES = (".safetensors", ".pt", ".pth", ".bin")
_SPEC_EXAMPLES = (
    "ViT-B-32, ViT-B-32:openai, ViT-B-16:laion2b_s34b_b79k, ViT-L-14, "
    "ViT-B-32:/path/file.safetensors, random:ViT-B-32, tiny, bundled, auto"
)


class ClipEncoder(Encoder):
    """A frozen open_clip CLIP model with a ViT image tower, as an ``Encoder``.

    Parameters
    ----------
    arch : str
        open_clip architecture name (``open_clip.list_models()``), e.g. 'ViT-B-32', 'ViT-L-14'.
    pretrained : str or None
        An open_clip pretrained tag for ``arch`` ('openai', 'laion2b_s34b_b79k', ...), a local
        checkpoint path (.safetensors, .pt, .pth, .bin), or None for random weights.
    device : torch.device or str, optional
        Where the model lives (CPU if not given); images and results are on this device.
    config : dict, optional
        An open_clip model config (embed_dim, vision_cfg, text_cfg) to build instead of the registered
        one; ``arch`` is then only its name. This is how ``tiny_encoder`` builds its models.
    seed : int
        Seed of the random initialisation (the global RNG is left untouched).

    Raises EncoderError for an unknown architecture or tag, missing weights, a checkpoint that does
    not fit, or a model whose image tower is not an open_clip ViT.
    """

    def __init__(
        self,
        arch: str = DEFAULT_ARCH,
        pretrained: str | None = DEFAULT_PRETRAINED,
        device: torch.device | str | None = None,
        *,
        config: dict | None = None,
        seed: int = 0,
    ):
        super().__init__()
        model, source = _create_model(arch, pretrained, config=config, seed=seed)
        visual = getattr(model, "visual", None)
        if not isinstance(visual, VisionTransformer):
            raise EncoderError(
                f"{arch} has a {type(visual).__name__} image tower; mideform needs an open_clip ViT "
                f"(e.g. {_SPEC_EXAMPLES})"
            )
        if visual.image_size[0] != visual.image_size[1] or visual.patch_size[0] != visual.patch_size[1]:
            raise EncoderError(
                f"{arch} has non-square images {visual.image_size} or patches {visual.patch_size}; "
                "mideform needs square ones"
            )
        model.eval()
        model.requires_grad_(False)
        self.model = model

        preprocess_cfg = open_clip.get_model_preprocess_cfg(model)
        self.input_size = int(visual.image_size[0])
        self.patch_size = int(visual.patch_size[0])
        self.embed_dim = int(visual.output_dim)
        self.context_length = int(open_clip.get_model_tokenize_cfg(model).get("context_length", 77))
        self.n_blocks = len(visual.transformer.resblocks)
        self.token_dim = int(visual.transformer.width)
        self.name = arch
        self.pretrained = pretrained
        self.source = source
        # Tiny configs override the text tower of DEFAULT_ARCH but keep its standard tokenizer.
        self.tokenizer = open_clip.get_tokenizer(
            DEFAULT_ARCH if config is not None else arch, context_length=self.context_length
        )
        mean = torch.tensor(preprocess_cfg["mean"], dtype=torch.float32).view(1, 3, 1, 1)
        std = torch.tensor(preprocess_cfg["std"], dtype=torch.float32).view(1, 3, 1, 1)
        self.register_buffer("mean", mean, persistent=False)
        self.register_buffer("std", std, persistent=False)
        if device is not None:
            self.to(device)

    def train(self, mode: bool = True):
        """Set the wrapper's flag only: the CLIP model stays in eval mode (no dropout, no patch dropout)."""
        super().train(mode)
        self.model.eval()
        return self

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        """Images (b, 3, H, W) float in [0, 1] -> (b, 3, S, S) normalised model input, S = input_size.

        Antialiased bicubic resize (Keys a = −0.5, as the reference's resize_right cubic; no crop:
        renders are square, other aspect ratios are squashed), then the model's mean/std. Differentiable; cast to the model's dtype; on the images' device.
        """
        if not isinstance(images, torch.Tensor) or images.ndim != 4 or images.shape[1] != 3:
            shape = tuple(images.shape) if isinstance(images, torch.Tensor) else type(images).__name__
            raise EncoderError(f"images must be a (b, 3, H, W) tensor in [0, 1], got {shape}")
        if not images.is_floating_point():
            raise EncoderError(f"images must be float in [0, 1], got {images.dtype}")
        images = images.to(dtype=self.mean.dtype)
        size = (self.input_size, self.input_size)
        if tuple(images.shape[-2:]) != size:
            images = F.interpolate(images, size=size, mode="bicubic", align_corners=False, antialias=True)
        return (images - self.mean) / self.std

    def encode_text(self, prompts: list[str]) -> torch.Tensor:
        """Embed k prompts: (k, embed_dim) float, not normalised, no grad (precompute once per run).

        A single str is taken as one prompt. Raises EncoderError for an empty or over-long prompt.
        """
        if isinstance(prompts, str):
            prompts = [prompts]
        prompts = list(prompts)
        if not prompts:
            raise EncoderError("encode_text needs at least one prompt")
        for prompt in prompts:
            self.check_prompt(prompt)
        tokens = self.tokenizer(prompts).to(self.mean.device)
        with torch.no_grad():
            return self.model.encode_text(tokens)

    def encode_image(self, images: torch.Tensor) -> torch.Tensor:
        """Embed images (b, 3, H, W) float in [0, 1]: (b, embed_dim), not normalised, differentiable in images."""
        return self.model.encode_image(self.preprocess(images))

    def patch_tokens(self, images: torch.Tensor, stride: int, block: int = -1, grid: str = "exact") -> torch.Tensor:
        """Tokens (b, h, w, token_dim) of resblock ``block`` for patches taken every ``stride`` pixels.

        images : (b, 3, H, W) float in [0, 1], resized to input_size S first.
        stride : 1 <= stride <= patch_size P; h = w = (S - P) // stride + 1 (stride = P is the model's own grid).
        block : index into the transformer's resblocks, negative from the end (-1: the last).
        grid : "exact" or "reference", how the position embedding is resampled (``interpolate_pos_embed``).
        The class token is dropped; no ln_post. Differentiable in images.
        """
        return self._replay(images, stride, block, embed=False, grid=grid)[1]

    def encode_image_and_tokens(self, images: torch.Tensor, stride: int, block: int = -1, grid: str = "exact"):
        """One pass for both: (embedding (b, d) or None, tokens (b, h, w, token_dim)).

        The embedding is the model's own (as ``encode_image``) and is returned only for
        ``stride == patch_size``: with a reduced stride the class token sees another grid.
        """
        return self._replay(images, stride, block, embed=stride == self.patch_size, grid=grid)

    def check_stride(self, stride: int) -> None:
        """Any int in 1..patch_size; with a convolutional stem (the bundled model) patch_size / 2^k."""
        super().check_stride(stride)
        if isinstance(self.model.visual.conv1, ConvStem):
            self.model.visual.conv1.check_stride(stride)

    def _replay(self, images, stride, block, embed, grid="exact"):
        self.check_stride(stride)
        if isinstance(block, bool) or not isinstance(block, int) or not -self.n_blocks <= block < self.n_blocks:
            raise EncoderError(
                f"block must be an int in {-self.n_blocks}..{self.n_blocks - 1} ({self.name} has "
                f"{self.n_blocks} blocks), got {block!r}"
            )
        visual = self.model.visual
        x = self.preprocess(images)
        # VisionTransformer._embeds, with the patch convolution's stride reduced (same weights).
        conv = visual.conv1
        if isinstance(conv, ConvStem):
            x = conv(x, stride=stride)
        else:
            x = F.conv2d(x, conv.weight, conv.bias, stride=stride, padding=conv.padding)
        n_images, width, h, w = x.shape
        x = x.flatten(2).transpose(1, 2)  # (b, h*w, width)
        cls = visual.class_embedding.to(x.dtype).expand(n_images, 1, width)
        pos = interpolate_pos_embed(visual.positional_embedding, visual.grid_size, (h, w),
                                    reference=grid == "reference").to(x.dtype)
        x = torch.cat([cls, x], dim=1) + pos
        # patch_dropout is left out: it is the identity in eval mode and would drop grid positions.
        x = visual.ln_pre(x)
        last = self.n_blocks - 1 if embed else block % self.n_blocks
        tokens = None
        for i, resblock in enumerate(visual.transformer.resblocks[: last + 1]):
            x = resblock(x)  # open_clip 4.x blocks are batch-first: (b, 1 + h*w, width)
            if i == block % self.n_blocks:
                tokens = x[:, 1:].reshape(n_images, h, w, width)
        if not embed:
            return None, tokens
        pooled, _ = visual._pool(x)  # VisionTransformer.forward's tail
        if visual.proj is not None:
            pooled = pooled @ visual.proj
        return pooled, tokens

    def count_tokens(self, prompt: str) -> int:
        """Tokens of ``prompt`` with start and end tokens, counted before the tokenizer's silent truncation."""
        return len(self.tokenizer.encode(prompt, add_special_tokens=True))

    def describe(self) -> dict:
        """name, pretrained, source, embed_dim, patch_size, input_size, context_length, n_blocks, token_dim."""
        return {
            "name": self.name,
            "pretrained": self.pretrained,
            "source": self.source,
            "embed_dim": self.embed_dim,
            "patch_size": self.patch_size,
            "input_size": self.input_size,
            "context_length": self.context_length,
            "n_blocks": self.n_blocks,
            "token_dim": self.token_dim,
        }

    def extra_repr(self) -> str:
        return f"{self.name}, pretrained={self.pretrained!r}"


def interpolate_pos_embed(
    pos_embed: torch.Tensor, grid: tuple[int, int], new_grid: tuple[int, int], reference: bool = False
) -> torch.Tensor:
    """Resample a ViT positional embedding to another patch grid; the class-token row is kept.

    pos_embed : (1 + gh*gw, c) float, class token first, then the patch grid row-major.
    grid : (gh, gw); new_grid : (h, w). Returns (1 + h*w, c), bicubic (align_corners=False),
    differentiable. Written here because open_clip's ``resize_pos_embed`` works on state dicts in place.

    reference : TextDeformer's resampling (``utilities/clip_spatial.py``): the scale factor
    ((h + 0.1)/gh, (w + 0.1)/gw) with ``recompute_scale_factor=False``, so that the source
    coordinate of output cell i is (i + ½)·gh/(h + 0.1) − ½ rather than (i + ½)·gh/h − ½ (25.1/7
    against 25/7 for B/32 at stride 8: up to 0.027 source cells at the far edge); the embedding as it
    is when the grid does not change.
    """
    (gh, gw), (h, w) = grid, new_grid
    n_rows, channels = pos_embed.shape
    if n_rows != 1 + gh * gw:
        raise ValueError(f"pos_embed has {n_rows} rows, expected 1 + {gh}*{gw} = {1 + gh * gw}")
    if reference and (h, w) == (gh, gw):
        return pos_embed
    patches = pos_embed[1:].reshape(1, gh, gw, channels).permute(0, 3, 1, 2)
    if reference:
        patches = F.interpolate(patches, scale_factor=((h + 0.1) / gh, (w + 0.1) / gw), mode="bicubic",
                                align_corners=False, recompute_scale_factor=False)
    else:
        patches = F.interpolate(patches, size=(h, w), mode="bicubic", align_corners=False)
    return torch.cat([pos_embed[:1], patches.permute(0, 2, 3, 1).reshape(h * w, channels)])


# --- model creation -------------------------------------------------------------------------------


def _check_arch(arch: str) -> None:
    if arch not in open_clip.list_models():
        raise EncoderError(
            f"unknown encoder architecture {arch!r}; valid examples: {_SPEC_EXAMPLES} "
            f"(open_clip.list_models() lists all {len(open_clip.list_models())} architectures)"
        )


def _check_vit_config(arch: str, config: dict) -> None:
    """Refuse, before any weights are looked for, configs whose image tower is not open_clip's ViT."""
    vision_cfg = (config or {}).get("vision_cfg")
    if (
        not isinstance(vision_cfg, dict)
        or vision_cfg.get("timm_model_name")
        or isinstance(vision_cfg.get("layers"), (list, tuple))  # ModifiedResNet stages
        or "patch_size" not in vision_cfg
    ):
        raise EncoderError(
            f"{arch} has no open_clip ViT image tower (ResNet, timm or other tower); mideform needs one, "
            f"e.g. {_SPEC_EXAMPLES}"
        )


def _create_with_stem(base: str, create_kwargs: dict, stem: dict, checkpoint: str | None, arch: str):
    """open_clip's model for ``create_kwargs`` with a ``ConvStem`` in place of ``visual.conv1``, then
    the checkpoint (if any) loaded strictly (create_model would load it before the stem is there)."""
    with _quiet_logger("open_clip.factory"):
        model = open_clip.create_model(base, pretrained=None, **create_kwargs)
    model.visual.conv1 = ConvStem(stem["channels"], model.visual.transformer.width)
    if model.visual.conv1.patch_size != model.visual.patch_size[0]:
        raise EncoderError(f"{arch}: a stem of {len(stem['channels'])} stride-2 layers has patch size "
                           f"{model.visual.conv1.patch_size}, the config says {model.visual.patch_size[0]}")
    if checkpoint is not None:
        try:
            open_clip.load_checkpoint(model, checkpoint, strict=True)
        except Exception as exc:
            raise EncoderError(f"could not load {checkpoint} into {arch}: {first_line(exc)}") from exc
    model.eval()
    return model


def _create_model(arch: str, pretrained: str | None, *, config: dict | None, seed: int):
    """(open_clip model, source string) for an architecture (or explicit config) and weights."""
    if config is None:
        _check_arch(arch)
    _check_vit_config(arch, config if config is not None else open_clip.get_model_config(arch))
    base, create_kwargs = arch, {}
    stem = None
    if config is not None:
        config = dict(config)
        stem = config.pop("conv_stem", None)  # not an open_clip key: put in place of conv1 below
        # create_model's documented **model_kwargs override replaces the base config's top-level keys
        # (embed_dim, vision_cfg, text_cfg, quick_gelu): the tiny model runs the same code as ViT-B-32
        # without registering a config in open_clip's module-global registry.
        base = DEFAULT_ARCH
        create_kwargs.update(config)

    if pretrained is None:
        checkpoint, source = None, f"random init (seed {seed})"
    else:
        tag_cfg = open_clip.get_pretrained_cfg(arch, pretrained) if config is None else {}
        if tag_cfg:
            checkpoint = _pretrained_weights(arch, pretrained, tag_cfg)
            # What create_model(arch, pretrained=tag) would take from the tag: activation and preprocessing.
            create_kwargs["force_quick_gelu"] = bool(tag_cfg.get("quick_gelu", False))
            create_kwargs["force_preprocess_cfg"] = {
                key: tag_cfg[key] for key in ("mean", "std", "interpolation", "resize_mode") if key in tag_cfg
            }
        else:
            checkpoint = _checkpoint_file(arch, pretrained, tiny=config is not None)
        source = checkpoint

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        if stem is not None:
            return _create_with_stem(base, create_kwargs, stem, checkpoint, arch), source
        if checkpoint is None:
            with _quiet_logger("open_clip.factory"):  # "initialized randomly" is what we asked for
                return open_clip.create_model(base, pretrained=None, **create_kwargs), source
        try:
            # open_clip.load_checkpoint reads .safetensors with safetensors and anything else with
            # torch.load(weights_only=True), then loads strictly.
            return open_clip.create_model(base, pretrained=checkpoint, **create_kwargs), source
        except Exception as exc:
            raise EncoderError(f"could not load {checkpoint} into {arch}: {first_line(exc)}") from exc


def _checkpoint_file(arch: str, value: str, *, tiny: bool) -> str:
    """``value`` as a checkpoint path, or EncoderError saying it is neither a tag nor a usable file."""
    looks_like_path = (
        "/" in value or os.sep in value or value.lower().endswith(_CHECKPOINT_SUFFIXES) or os.path.exists(value)
    )
    if not looks_like_path:
        if tiny:
            raise EncoderError(f"the tiny encoder has no pretrained tags ({value!r}): give a checkpoint path or none")
        raise EncoderError(
            f"unknown pretrained tag {value!r} for {arch} (and no such file); its tags: "
            f"{_short_list(open_clip.list_pretrained_tags_by_model(arch))}"
        )
    if not os.path.isfile(value):
        raise EncoderError(f"checkpoint file not found: {value}")
    if not value.lower().endswith(_CHECKPOINT_SUFFIXES):
        raise EncoderError(f"checkpoint {value} must be .safetensors (preferred), .pt, .pth or .bin")
    return value


@contextlib.contextmanager
def _quiet_logger(name: str):
    logger = logging.getLogger(name)
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _short_list(items: list[str], limit: int = 10) -> str:
    if not items:
        return "none"
    shown = ", ".join(items[:limit])
    return shown if len(items) <= limit else f"{shown}, ... ({len(items)} in all)"

