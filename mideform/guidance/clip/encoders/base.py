"""The image/text encoder interface every loss uses.

An ``Encoder`` is a frozen, pretrained (or random, for tests and timing) vision-language model.
Losses see only this interface: text embeddings, image embeddings and per-patch tokens, all
differentiable with respect to the *images* only. Images enter as renders, (b, 3, H, W) floats
in [0, 1]; each encoder does its own resize and normalisation inside, differentiably.
"""
from __future__ import annotations

import abc

import torch

__all__ = ["Encoder", "EncoderError"]


class EncoderError(ValueError):
    """An encoder spec, prompt or weights file is unusable; the message is one line saying why."""


class Encoder(torch.nn.Module, metaclass=abc.ABCMeta):
    """A frozen image/text encoder: parameters never require grad, gradients flow to the images.

    Attributes
    ----------
    input_size : int
        Side of the square image the vision tower takes (e.g. 224); inputs are resized to it.
    embed_dim : int
        Size d of the joint text/image embedding.
    patch_size : int
        Side of one ViT patch in pixels at ``input_size``.
    context_length : int
        Most tokens one prompt may have, start and end tokens included.
    """

    input_size: int
    embed_dim: int
    patch_size: int
    context_length: int

    @abc.abstractmethod
    def encode_text(self, prompts: list[str]) -> torch.Tensor:
        """Embed k prompts: (k, d) float, not normalised. Raises EncoderError for a bad prompt."""

    @abc.abstractmethod
    def encode_image(self, images: torch.Tensor) -> torch.Tensor:
        """Embed images (b, 3, H, W) float in [0, 1]: (b, d), not normalised, differentiable in images."""

    @abc.abstractmethod
    def patch_tokens(self, images: torch.Tensor, stride: int, block: int = -1, grid: str = "exact") -> torch.Tensor:
        """Per-patch tokens (b, h, w, c) of transformer block ``block`` with the patch stride reduced to ``stride``.

        ``h = (input_size - patch_size) // stride + 1`` (likewise w). Differentiable in images.
        grid : how the position embedding reaches the denser grid: "exact" (resized to (h, w)) or
        "reference" (TextDeformer's scale factor, ``interpolate_pos_embed``).
        """

    def encode_image_and_tokens(self, images: torch.Tensor, stride: int, block: int = -1, grid: str = "exact"):
        """(embedding (b, d) or None, tokens (b, h, w, c)); the embedding only for stride == patch_size.

        Encoders that can do both in one pass override this; the default makes two calls.
        """
        emb = self.encode_image(images) if stride == self.patch_size else None
        return emb, self.patch_tokens(images, stride, block, grid)

    @abc.abstractmethod
    def count_tokens(self, prompt: str) -> int:
        """Number of tokens ``prompt`` becomes, start and end tokens included (no truncation)."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """What this encoder is, for run summaries: name, pretrained, source, embed_dim, patch_size, input_size."""

    def check_stride(self, stride: int) -> None:
        """Raise EncoderError unless ``patch_tokens`` takes this stride (an int in 1..patch_size here)."""
        if isinstance(stride, bool) or not isinstance(stride, int) or not 1 <= stride <= self.patch_size:
            raise EncoderError(f"stride must be an int in 1..{self.patch_size} (the patch size), got {stride!r}")

    def check_prompt(self, prompt: str) -> None:
        """Raise EncoderError if ``prompt`` is empty/blank or has more tokens than ``context_length``.

        Tokenizers silently truncate long prompts; this refuses them instead, naming the counts.
        """
        if not isinstance(prompt, str):
            raise EncoderError(f"a prompt must be a str, got {type(prompt).__name__}: {prompt!r}")
        if not prompt.strip():
            raise EncoderError(f"empty prompt {prompt!r}: give a text description of the target shape")
        n_tokens = self.count_tokens(prompt)
        if n_tokens > self.context_length:
            shown = prompt if len(prompt) <= 40 else prompt[:37] + "..."
            raise EncoderError(
                f"prompt {shown!r} has {n_tokens} tokens (start/end included), more than the text encoder's "
                f"context length of {self.context_length}: shorten it"
            )
