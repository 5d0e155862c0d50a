"""Normalisation to the unit frame: ``normalize`` and the ``NormalizeTransform`` it returns.

As in TextDeformer, the bounding-box centre moves to the origin and the longest side is scaled to
2; the transform maps (n,3) positions between the original and the unit frame both ways, so a
result can be written back at the input's size and place.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import MeshError, _as_V

__all__ = ["NormalizeTransform", "normalize"]


@dataclass(frozen=True, eq=False)
class NormalizeTransform:
    """The similarity ``V_unit = (V - center) * scale`` that ``normalize`` applied.

    Attributes
    ----------
    center : (3,) float64 numpy array (read-only)
        Centre of the original bounding box.
    scale : float
        2 / longest side of the original bounding box.
    """

    center: np.ndarray
    scale: float

    def __post_init__(self):
        center = np.array(self.center, dtype=np.float64).reshape(3)
        center.setflags(write=False)
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "scale", float(self.scale))

    def apply(self, V) -> np.ndarray:
        """(n,3) positions in the original frame -> (n,3) positions in the unit frame."""
        return (_as_V(V) - self.center) * self.scale

    def invert(self, V) -> np.ndarray:
        """(n,3) positions in the unit frame -> (n,3) positions in the original frame."""
        return _as_V(V) / self.scale + self.center


def normalize(V) -> tuple[np.ndarray, NormalizeTransform]:
    """Move the bounding-box centre to the origin and scale the longest side to 2 (as TextDeformer).

    Parameters
    ----------
    V : (n,3) float array

    Returns
    -------
    V_unit : (n,3) float64 numpy array
        Inside [-1, 1]³, touching ±1 along the longest axis.
    transform : NormalizeTransform
        ``transform.invert(V_unit)`` gives ``V`` back.

    Raises
    ------
    MeshError
        No vertices, NaN/Inf positions, or all vertices at one point (zero-size bounding box).
    """
    V = _as_V(V)
    if len(V) == 0 or not np.isfinite(V).all():
        raise MeshError(
            "cannot normalise: V is empty or has NaN/Inf positions; load the mesh with load_mesh"
        )
    lo, hi = V.min(axis=0), V.max(axis=0)
    longest = float((hi - lo).max())
    if longest <= 0:
        raise MeshError("cannot normalise: all vertices are at the same position (zero-size mesh)")
    transform = NormalizeTransform(center=(lo + hi) / 2, scale=2.0 / longest)
    return transform.apply(V), transform
