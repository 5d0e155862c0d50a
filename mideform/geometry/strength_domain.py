"""Where a strength lives: one per vertex or one per face.

A parameterisation moves a mesh back towards its source at a strength s (0: the source, 1: the
result) that can differ from place to place: per face for Jacobians, per vertex for offsets and
normals. ``geometry.backoff`` lowers s smoothly around each new self-intersection; it builds that
field per vertex and asks the parameterisation's domain for its own form of it.
"""
from __future__ import annotations

import numpy as np

__all__ = ["StrengthDomain", "PER_VERTEX", "PER_FACE"]


class StrengthDomain:
    """name : "vertices" or "faces" (for the records); per_element(factor, F) : a per-vertex field
    (n,) in this domain's form; full_faces(at_full, F) : (m,) bool, the faces at full strength from
    this domain's (k,) bool ``at_full`` (a vertex field: all three corners at it)."""

    def __init__(self, name: str, per_element, full_faces):
        self.name, self._per_element, self._full_faces = name, per_element, full_faces

    def per_element(self, factor: np.ndarray, F: np.ndarray) -> np.ndarray:
        return self._per_element(np.asarray(factor), np.asarray(F))

    def full_faces(self, at_full: np.ndarray, F: np.ndarray) -> np.ndarray:
        return self._full_faces(np.asarray(at_full), np.asarray(F))

    def __repr__(self) -> str:
        return f"StrengthDomain({self.name!r})"


PER_VERTEX = StrengthDomain("vertices", lambda factor, F: factor, lambda at_full, F: at_full[F].all(axis=1))
PER_FACE = StrengthDomain("faces", lambda factor, F: factor[F].mean(axis=1), lambda at_full, F: at_full)
