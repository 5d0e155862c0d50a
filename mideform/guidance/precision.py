"""A guidance's arithmetic (``--precision``): fp32, or bf16 / fp16 under autocast, chosen for the device."""
from __future__ import annotations

__all__ = ["guidance_precision", "cpu_has_bf16"]


def cpu_has_bf16(cpuinfo: str = "/proc/cpuinfo") -> bool:
    """Whether this CPU computes bfloat16 natively (AVX-512 BF16 or AMX), from the kernel's CPU flags.

    torch says so only through private functions (``torch.cpu._is_avx512_bf16_supported``); the
    flags in /proc/cpuinfo are the kernel's public word. Elsewhere (no such file): False, so fp32.
    """
    try:
        with open(cpuinfo) as f:
            flags = {w for line in f if line.startswith("flags") for w in line.split(":", 1)[1].split()}
    except OSError:
        return False
    return bool(flags & {"avx512_bf16", "amx_bf16"})


def guidance_precision(requested: str, device: str) -> str:
    """The encoder arithmetic for ``--precision requested`` on ``device``: auto is fp16 on CUDA
    (the reference runs CLIP in half precision there), bf16 on a CPU with native bfloat16
    (``cpu_has_bf16``; about twice as fast as fp32 there), else fp32."""
    if requested != "auto":
        return requested
    if device == "cuda":
        return "fp16"
    return "bf16" if cpu_has_bf16() else "fp32"
