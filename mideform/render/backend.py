"""Mitsuba / Dr.Jit set-up: find a working libLLVM, pick the ``llvm_ad_rgb`` variant.

Dr.Jit's LLVM backend needs libLLVM >= 15 that works; Debian 12's LLVM 14 and 15 do not
(15 crashes with ``Cannot select: fminimum``), Debian's ``libllvm19`` does. ``mitsuba()``
points ``DRJIT_LIBLLVM_PATH`` at it unless the user already set the variable.
"""
from __future__ import annotations

import glob
import os

VARIANT = "llvm_ad_rgb"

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


def find_libllvm() -> str | None:
    """Path of the newest libLLVM (>= 16) on this machine, or None."""
    for version in range(22, 15, -1):
        for pattern in _LLVM_CANDIDATES:
            hits = sorted(glob.glob(pattern.format(v=version)))
            if hits:
                return hits[0]
    return None


def mitsuba():
    """Import Mitsuba with the ``llvm_ad_rgb`` variant set and return the module.

    Raises BackendError with what to install when no usable libLLVM is found.
    """
    if not os.environ.get("DRJIT_LIBLLVM_PATH"):
        path = find_libllvm()
        if path is None:
            raise BackendError(
                "no usable libLLVM found (Dr.Jit needs LLVM >= 16): install Debian's 'libllvm19' "
                "(apt-get install libllvm19) or set DRJIT_LIBLLVM_PATH to a libLLVM.so"
            )
        os.environ["DRJIT_LIBLLVM_PATH"] = path
    import mitsuba as mi

    if mi.variant() != VARIANT:
        try:
            mi.set_variant(VARIANT)
        except Exception as exc:  # Mitsuba raises ImportError/AttributeError variants
            raise BackendError(
                f"Mitsuba variant {VARIANT} failed to start ({exc}); check DRJIT_LIBLLVM_PATH="
                f"{os.environ.get('DRJIT_LIBLLVM_PATH')} points to a working libLLVM >= 16"
            ) from exc
    return mi
