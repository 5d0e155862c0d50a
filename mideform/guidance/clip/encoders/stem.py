"""A convolutional patch stem for a ViT, with its patch stride reducible for dense tokens.

A ViT trained from scratch on a few thousand renders hardly learns with the usual one-layer
patchify stem (measured: chance level after 250–1000 steps on 7 shape families, an open_clip and a
torchvision ViT alike), while a stem of stride-2 3×3 convolutions learns within the same budget
(Xiao et al., *Early Convolutions Help Transformers See Better*, 2021). The bundled encoder puts
this stem in place of open_clip's ``VisionTransformer.conv1``; everything after it is open_clip's.

Reduced stride: the view-consistency loss wants patch tokens every ``s < P`` pixels. Turning the
last k stride-2 layers into stride 1 and dilating every later 3×3 layer by 2 per turned layer
(the "à trous" trick) gives a dense map whose every 2^k-th entry is exactly the stem's own output,
so s = P / 2^k for k = 0 .. number of stride-2 layers. BatchNorm in eval mode is a per-channel
affine map and commutes with this.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .base import EncoderError

__all__ = ["ConvStem"]


class ConvStem(nn.Module):
    """Stride-2 3×3 conv + BatchNorm + ReLU layers, then a 1×1 projection to the ViT width.

    channels : output channels of each stride-2 layer; their number n fixes the patch size 2^n.
    width : the ViT's token width.
    Input (b, 3, S, S) -> (b, width, S / 2^n, S / 2^n), like ``nn.Conv2d(3, width, P, stride=P)``.
    """

    def __init__(self, channels: list[int], width: int):
        super().__init__()
        chans = [3] + [int(c) for c in channels]
        self.convs = nn.ModuleList(nn.Conv2d(a, b, 3, stride=2, padding=1, bias=False) for a, b in zip(chans, chans[1:]))
        self.norms = nn.ModuleList(nn.BatchNorm2d(c) for c in chans[1:])
        self.proj = nn.Conv2d(chans[-1], width, 1)
        self.patch_size = 2 ** len(channels)

    def forward(self, x: torch.Tensor, stride: int | None = None) -> torch.Tensor:
        """Tokens (b, width, h, w) for patches every ``stride`` pixels (None: the patch size).

        With stride s < P, h = w = (S - P) // s + 1, the same grid as the one-layer stem's
        ``conv2d(x, weight, stride=s)``: token (i, j) sees the patch starting at pixel (s·i, s·j).
        """
        P = self.patch_size
        stride = P if stride is None else stride
        self.check_stride(stride)
        turned = int(round(math.log2(P / stride)))
        n = len(self.convs)
        dilation = 1
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms)):
            step = 1 if i >= n - turned else 2
            x = F.conv2d(x, conv.weight, None, stride=step, padding=dilation, dilation=dilation)
            x = F.relu(norm(x))
            if step == 1:
                dilation *= 2
        x = self.proj(x)
        if turned:
            size = (x.shape[-1] * stride - P) // stride + 1  # drop the positions past the last full patch
            x = x[..., :size, :size]
        return x

    def check_stride(self, stride: int) -> None:
        """Raise EncoderError unless stride is patch_size / 2^k, k = 0 .. number of stride-2 layers."""
        strides = [self.patch_size >> k for k in range(len(self.convs) + 1)]
        if isinstance(stride, bool) or not isinstance(stride, int) or stride not in strides:
            raise EncoderError(f"this encoder's convolutional stem takes patch strides "
                               f"{', '.join(map(str, strides))}, got {stride!r}")
