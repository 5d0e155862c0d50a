"""The device (--device auto/cpu/cuda): the choice, the refusal, one code path, no host round trips.

CUDA itself is never needed: the choice is tested with ``cuda_unavailable`` replaced, and the
step's checks run on the CPU, again on CUDA where a machine has one (skipped elsewhere).
"""
from __future__ import annotations

import collections
import traceback

import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode

from mideform.cli import main
from mideform.config import resolve_config
from mideform.geometry.shapes import icosphere
from mideform.guidance.clip.encoders import load_encoder
from mideform.guidance import precision
from mideform.guidance.precision import cpu_has_bf16, guidance_precision
from mideform.run.assemble import assemble, prepare_guidance
from mideform.render import backend
from mideform.render.backend import DeviceError, resolve_device

HAS_CUDA = backend.cuda_unavailable() is None
DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not HAS_CUDA, reason="no CUDA device here"))]
# reads of a tensor's values into Python or numpy: on CUDA each is a copy to the host
ARRAY_READS = ("numpy", "__array__", "cpu")
SCALAR_READS = ("tolist", "item", "__float__", "__bool__", "__int__", "__index__")


def test_cpu_is_cpu_without_looking_for_cuda(monkeypatch):
    monkeypatch.setattr(backend, "cuda_unavailable", lambda: pytest.fail("cpu must not probe CUDA"))
    assert resolve_device("cpu") == ("cpu", None)


def test_auto_takes_cuda_only_when_it_works(monkeypatch):
    monkeypatch.setattr(backend, "cuda_unavailable", lambda: None)
    assert resolve_device("auto") == ("cuda", None)
    monkeypatch.setattr(backend, "cuda_unavailable", lambda: "torch sees no CUDA device")
    assert resolve_device("auto") == ("cpu", "torch sees no CUDA device")


def test_cuda_needs_both_torch_and_drjit(monkeypatch):
    import drjit as dr

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert "torch sees no CUDA device" in backend.cuda_unavailable()
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(dr, "has_backend", lambda b: False)
    assert "Dr.Jit cannot start its CUDA backend" in backend.cuda_unavailable()


def test_cuda_without_one_is_one_line(monkeypatch):
    monkeypatch.setattr(backend, "cuda_unavailable", lambda: "torch sees no CUDA device")
    with pytest.raises(DeviceError, match=r"^--device cuda: torch sees no CUDA device; use --device cpu \(or auto\)$"):
        resolve_device("cuda")
    with pytest.raises(DeviceError, match="choose one of auto, cpu, cuda"):
        resolve_device("tpu")


def test_one_process_renders_with_one_variant():
    backend.mitsuba("cpu")
    with pytest.raises(DeviceError, match="already renders with llvm_ad_rgb"):
        backend.mitsuba("cuda")
    assert backend.current_device() == "cpu"


def test_guidance_precision(monkeypatch):
    assert guidance_precision("auto", "cuda") == "fp16"  # as the reference's CLIP on a GPU
    assert guidance_precision("fp32", "cuda") == "fp32" and guidance_precision("bf16", "cpu") == "bf16"

    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: False)
    assert guidance_precision("auto", "cpu") == "fp32"  # emulated bfloat16 would be slower
    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: True)
    assert guidance_precision("auto", "cpu") == "bf16"


def test_cpu_has_bf16_reads_the_kernels_flags(tmp_path):
    (tmp_path / "plain").write_text("processor : 0\nflags : fpu sse2 avx2 avx512f\n")
    (tmp_path / "bf16").write_text("processor : 0\nflags : fpu avx512f avx512_bf16\n")
    (tmp_path / "amx").write_text("processor : 0\nflags : fpu amx_tile amx_bf16\n")
    assert not cpu_has_bf16(str(tmp_path / "plain")) and not cpu_has_bf16(str(tmp_path / "missing"))
    assert cpu_has_bf16(str(tmp_path / "bf16")) and cpu_has_bf16(str(tmp_path / "amx"))
    assert cpu_has_bf16() == (torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())  # as torch sees it


@pytest.mark.skipif(HAS_CUDA, reason="this machine has CUDA")
@pytest.mark.parametrize("command", ["deform", "bench"])
def test_device_cuda_on_a_machine_without_one_exits_2(capsys, tmp_path, sphere_obj, command):
    args = (["deform", str(sphere_obj), "--prompt", "a cube", "--preset", "tiny", "--out", str(tmp_path / "o"), "--quiet"]
            if command == "deform" else ["bench", "--preset", "tiny", "--encoder", "tiny", "--timed-iters", "1"])
    code = main([*args, "--device", "cuda"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--device cuda:" in err[0], err
    assert not (tmp_path / "o").exists()


def test_auto_says_which_device_and_the_run_records_it(capsys, tmp_path, sphere_obj):
    import json

    out = tmp_path / "o"
    code = main(["deform", str(sphere_obj), "--prompt", "a cube", "--preset", "tiny", "--out", str(out), "--quiet",
                 "--no-images"])
    expected = "cuda" if HAS_CUDA else "cpu"
    lines = [l for l in capsys.readouterr().err.splitlines() if l.startswith("mideform: device")]
    assert code == 0 and len(lines) == 1 and lines[0].startswith(f"mideform: device {expected}")
    summary = json.loads((out / "summary.json").read_text())
    config = json.loads((out / "config.json").read_text())
    variant = backend.VARIANTS[expected]
    assert summary["device"]["device"] == expected and summary["device"]["variant"] == variant
    assert config["device"]["variant"] == variant and config["config"]["device"] == "auto"


def _deformation(device, **settings):
    V, F = icosphere(2)
    cfg = resolve_config("tiny", prompt="a cube", base_prompt="a sphere", views=4, vc_views=0, vc_every=1,
                         device=device, **settings)
    return assemble(V, F, cfg, prepare_guidance(cfg, encoder=load_encoder("tiny")))


class _Watch(TorchFunctionMode):
    """Records the devices of every tensor a torch call takes or returns, and each read to the host."""

    def __init__(self):
        super().__init__()
        self.devices, self.reads, self.where = set(), collections.Counter(), collections.defaultdict(list)

    def __torch_function__(self, func, types, args=(), kwargs=None):
        name = getattr(func, "__name__", "")
        if name in ARRAY_READS + SCALAR_READS:
            frames = traceback.extract_stack()
            if not any("torch/optim" in f.filename for f in frames):  # Adam reads its step count, a CPU number
                self.reads[name] += 1
                self.where[name].append(next(f"{f.filename}:{f.lineno}" for f in reversed(frames[:-1])
                                             if "mideform" in f.filename))
        out = func(*args, **(kwargs or {}))
        for x in (*args, *(kwargs or {}).values(), *(out if isinstance(out, (tuple, list)) else (out,))):
            if isinstance(x, torch.Tensor):
                self.devices.add(x.device.type)
        return out


@pytest.mark.parametrize("device", DEVICES)
def test_every_tensor_of_a_step_is_on_the_configured_device(device):
    d = _deformation(device)
    d.step(0)
    with _Watch() as watch:
        result = d.step(1)
    assert not result.rolled_back
    assert watch.devices == {device}, watch.devices
    assert d.parameterization.parameter.device.type == device and next(d.guidance.encoder.parameters()).device.type == device


@pytest.mark.parametrize("device", DEVICES)
def test_a_step_reads_no_array_back_and_three_numbers(device, monkeypatch):
    """The mesh, images and gradients stay on the device: no tensor is turned into numpy or copied
    to the CPU, and Dr.Jit arrays go to torch without numpy. What a step reads back are three small
    results: the mesh's extent (the views' distance), the logged losses with the similarities in
    one vector, and one vector of the finiteness checks."""
    d = _deformation(device, silhouette_views=0.5)
    d.step(0)
    mi = d.renderer.mi
    drjit_reads = []
    for cls in {type(mi.Float(0.0)), type(mi.UInt32(0)), type(mi.TensorXf(np.zeros((1, 1), np.float32)))}:
        for name in ("numpy", "__array__"):
            original = getattr(cls, name)
            monkeypatch.setattr(cls, name, lambda self, *a, _o=original, _n=name, **k: (drjit_reads.append(_n), _o(self, *a, **k))[1])
    with _Watch() as watch:
        d.step(1)
    assert not drjit_reads, drjit_reads
    assert not any(watch.reads[k] for k in ARRAY_READS), dict(watch.where)
    assert sum(watch.reads[k] for k in SCALAR_READS) == 3 and watch.reads["tolist"] == 2, dict(watch.where)


def test_a_step_uploads_the_mesh_once_and_the_source_never_again():
    d = _deformation("cpu")
    before = d.imaging.uploads, d.source_imaging.uploads
    for t in range(3):  # view consistency every iteration: its visibility rays use the same upload
        d.step(t)
    assert d.imaging.uploads - before[0] == 3 and d.source_imaging.uploads == before[1] == 1
