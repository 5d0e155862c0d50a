"""mideform.guidance.clip.encoders.stem: the convolutional ViT stem, its reduced-stride tokens and its loading."""
import pytest
import torch

from mideform.guidance.clip.encoders import ClipEncoder, EncoderError
from mideform.guidance.clip.encoders.specs import tiny_config
from mideform.guidance.clip.encoders.stem import ConvStem


def _stem(seed=0):
    torch.manual_seed(seed)
    stem = ConvStem([8, 16, 16, 32], 32)  # patch 16
    for norm in stem.norms:  # eval-mode BatchNorm that is not the identity
        norm.running_mean.uniform_(-0.3, 0.3)
        norm.running_var.uniform_(0.5, 2.0)
        norm.weight.data.uniform_(0.5, 1.5)
        norm.bias.data.uniform_(-0.2, 0.2)
    return stem.eval()


@pytest.mark.parametrize("stride", [8, 4, 2])
def test_reduced_stride_contains_the_stems_own_grid(stride):
    stem, x = _stem(), torch.rand(2, 3, 64, 64)
    full, dense = stem(x), stem(x, stride=stride)
    k = 16 // stride
    assert full.shape == (2, 32, 4, 4)
    assert dense.shape == (2, 32, (64 - 16) // stride + 1, (64 - 16) // stride + 1)
    torch.testing.assert_close(dense[..., ::k, ::k], full[..., : dense[..., ::k, ::k].shape[-1], :dense[..., ::k, ::k].shape[-1]])


def test_reduced_stride_token_sees_the_shifted_patch():
    """Token (i, j) at stride 8 is the stem's token of the image shifted by (8i, 8j), away from the border."""
    stem, x = _stem(1), torch.rand(1, 3, 64, 64)
    dense = stem(x, stride=8)
    shifted = stem(torch.roll(x, shifts=(-8, -8), dims=(2, 3)))
    torch.testing.assert_close(dense[..., 3:5:2, 3:5:2], shifted[..., 1:2, 1:2])


def test_bad_stride_is_one_line():
    with pytest.raises(EncoderError, match="strides 16, 8, 4, 2, 1, got 6"):
        _stem()(torch.rand(1, 3, 64, 64), stride=6)


def test_clip_encoder_with_a_stem_saves_and_loads(tmp_path):
    from safetensors.torch import save_file

    config = dict(tiny_config(), conv_stem={"channels": [8, 16, 16, 32]})
    enc = ClipEncoder("stem-test", None, config=config, seed=3)
    assert isinstance(enc.model.visual.conv1, ConvStem)
    path = tmp_path / "w.safetensors"
    save_file({k: v.contiguous() for k, v in enc.model.state_dict().items()}, str(path))
    again = ClipEncoder("stem-test", str(path), config=config)
    x = torch.rand(2, 3, 64, 64)
    torch.testing.assert_close(again.encode_image(x), enc.encode_image(x))
    emb, tokens = again.encode_image_and_tokens(x, stride=16)
    torch.testing.assert_close(emb, enc.encode_image(x))
    assert again.patch_tokens(x, stride=8).shape == (2, 7, 7, 64)
    wrong = dict(config, conv_stem={"channels": [8, 16, 32]})  # patch 8 against the config's 16
    with pytest.raises(EncoderError, match="patch size 8"):
        ClipEncoder("stem-test", None, config=wrong)
