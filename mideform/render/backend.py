"""Mitsuba / Dr.Jit set-up: the device (CPU or CUDA), its Mitsuba variant, and a working libLLVM.

``--device cpu`` runs Mitsuba's ``llvm_ad_rgb`` variant with torch on the CPU, ``--device cuda``
``cuda_ad_rgb`` with torch on ``cuda``; ``auto`` takes cuda when both torch and Dr.Jit can use a
CUDA device. One process uses one device: the variant is set once, by the first ``mitsuba(device)``.

Dr.Jit's LLVM backend needs libLLVM >= 15 that works; Debian 12's LLVM 14 and 15 do not
(15 crashes with ``Cannot select: fminimum``), Debian's ``libllvm19`` does. ``mitsuba()``
points ``DRJIT_LIBLLVM_PATH`` at it unless the user already set the variable.
``peak_memory_mib(device)`` is what the process has used at most, on the host and the device.
"""
from __future__ import annotations

import glob
import os

VARIANTS = {"cpu": "llvm_ad_rgb", "cuda": "cuda_ad_rgb"}
DEVICES = ("auto", *VARIANTS)

# Newest first; the first one that exists is used.
_LLVM_CANDIDATES = [
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.{v}*",
    "/usr/lib/x86_64-linux-gnu/libLLVM-{v}.so",
    "/usr/lib/aarch64-linux-gnu/libLLVM.so.{v}*",
    "/usr/lib/aarch64-linux-gnu/libLLVM-{v}.so",
    "/usr/lib/llvm-{v}/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
]


class BackendError(RuntimeError):
    """Mitsuba or its LLVM backend cannot be started."""


class DeviceError(BackendError):
    """The requested device cannot be used here (the message is one line)."""


def cuda_unavailable() -> str | None:
    """Why this machine cannot run the cuda device, or None when torch and Dr.Jit both see one."""
    import torch

    if not torch.cuda.is_available():
        return "torch sees no CUDA device"
    import drjit as dr

    try:
        if not dr.has_backend(dr.JitBackend.CUDA):
            return "Dr.Jit cannot start its CUDA backend (no driver, or libcuda.so not found)"
    except Exception as exc:  # Dr.Jit raises on a broken driver
        return f"Dr.Jit cannot start its CUDA backend ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
    return None


def resolve_device(requested: str) -> tuple[str, str | None]:
    """The device a run uses for ``--device requested`` ("auto", "cpu" or "cuda"), and why auto
    chose the CPU (None otherwise). Raises DeviceError for cuda on a machine without it."""
    if requested not in DEVICES:
        raise DeviceError(f"device={requested!r}: choose one of {', '.join(DEVICES)}")
    if requested == "cpu":
        return "cpu", None
    why = cuda_unavailable()
    if requested == "cuda" and why is not None:
        raise DeviceError(f"--device cuda: {why}; use --device cpu (or auto)")
    return ("cpu", why) if why is not None else ("cuda", None)


def current_device() -> str:
    """The device of the Mitsuba variant set in this process ("cpu" when none is set yet)."""
    import sys

    mi = sys.modules.get("mitsuba")
    variant = mi.variant() if mi is not None else None
    return next((d for d, v in VARIANTS.items() if v == variant), "cpu")


def find_libllvm() -> str | None:
    """Path of the newest libLLVM (>= 16) on this machine, or None."""
    for version in range(22, 15, -1):
        for pattern in _LLVM_CANDIDATES:
            hits = sorted(glob.glob(pattern.format(v=version)))
            if hits:
                return hits[0]
    return None


def mitsuba(device: str | None = None):
    """Import Mitsuba with the variant of ``device`` ("cpu" or "cuda"; None: the one already set,
    else cpu) and return the module.

    Raises BackendError with what to install when no usable libLLVM is found, and DeviceError when
    another device's variant is already in use (one process, one device).
    """
    if device is None:
        device = current_device()
    if device not in VARIANTS:
        raise DeviceError(f"device={device!r}: choose one of {', '.join(VARIANTS)}")
    variant = VARIANTS[device]
    if device == "cpu" and not os.environ.get("DRJIT_LIBLLVM_PATH"):
        path = find_libllvm()
        if path is None:
            raise BackendError(
                "no usable libLLVM found (Dr.Jit needs LLVM >= 16): install Debian's 'libllvm19' "
                "(apt-get install libllvm19) or set DRJIT_LIBLLVM_PATH to a libLLVM.so"
            )
        os.environ["DRJIT_LIBLLVM_PATH"] = path
    import mitsuba as mi

    if mi.variant() is not None and mi.variant() != variant:
        # objects made under one variant do not work under another: refuse rather than mix
        raise DeviceError(f"this process already renders with {mi.variant()}; one process uses one device")
    if mi.variant() != variant:
        try:
            mi.set_variant(variant)
        except Exception as exc:  # Mitsuba raises ImportError/AttributeError variants
            hint = (f"check DRJIT_LIBLLVM_PATH={os.environ.get('DRJIT_LIBLLVM_PATH')} points to a working libLLVM >= 16"
                    if device == "cpu" else "check the CUDA driver")
            raise BackendError(f"Mitsuba variant {variant} failed to start ({exc}); {hint}") from exc
    return mi


def make_deterministic() -> None:
    """The same run repeats byte for byte on this machine, from here on in this process.

    Two runs part at the vertex gradient: Mitsuba's adjoint scatters each sample's derivative into
    the vertices with parallel atomic adds, whose order, and so whose float rounding, varies with
    the thread timing (the images, the image gradients and the Poisson solve repeat exactly). One
    Dr.Jit thread orders them; torch is told to use deterministic algorithms where it has a choice
    and keeps its number of threads. CUDA's atomics are not ordered by this.
    """
    import drjit as dr
    import torch

    if dr.thread_count() != 1:
        dr.set_thread_count(1)
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.set_num_threads(torch.get_num_threads())


def peak_memory_mib(device: str = "cpu") -> dict:
    """The process's peak memory so far in MiB: {"rss": max RSS} and, on CUDA, {"cuda": torch's peak allocation}."""
    import resource

    out = {"rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}  # KiB on Linux
    if device == "cuda":
        import torch

        out["cuda"] = torch.cuda.max_memory_allocated() / 2**20
    return out
