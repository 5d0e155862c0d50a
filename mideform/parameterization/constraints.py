"""What a run holds still or keeps symmetric: ``--region``, ``--anchors`` and ``--symmetry``.

``constraints_for(config, loaded, transform)`` reads the options against the input mesh and
returns one ``Constraints``: the vertices fixed in the Poisson solve (anchors, and the outside of
a region), the faces whose Jacobians can move, and the mirror pairing with its reflection in the
unit frame. The parameterisation applies them; they are the same for a run and for ``apply``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..geometry.normalization import up_rotation
from ..geometry.selection import SelectionError, region_constraint, select_vertices
from ..geometry.symmetry import mirror_pairs, reflection, symmetrize

__all__ = ["Constraints", "constraints_for"]


@dataclass(frozen=True)
class Constraints:
    """fixed : (n,) bool, vertices held at the source; free_faces : (m,) bool, faces whose
    Jacobian reaches the geometry; pair : (n,) int64 or None, each vertex's mirror image;
    R : (3,3) the reflection in the unit frame (with ``pair``)."""

    fixed: np.ndarray
    free_faces: np.ndarray
    pair: np.ndarray | None = None
    R: np.ndarray | None = None

    @classmethod
    def none(cls, n_verts: int, n_faces: int) -> "Constraints":
        return cls(np.zeros(n_verts, bool), np.ones(n_faces, bool))

    @property
    def active(self) -> bool:
        return bool(self.fixed.any() or self.pair is not None or not self.free_faces.all())

    def symmetric(self, u: torch.Tensor) -> torch.Tensor:
        """Displacements u (n,3) made mirror-symmetric (unchanged without ``--symmetry``)."""
        if self.pair is None:
            return u
        return symmetrize(u, torch.from_numpy(self.pair).to(u.device), torch.as_tensor(self.R, dtype=u.dtype, device=u.device))

    def report(self) -> dict:
        """For summary.json: how many vertices are held, faces free, vertices paired."""
        return {"fixed_vertices": int(self.fixed.sum()), "free_faces": int(self.free_faces.sum()),
                "mirror_pairs": None if self.pair is None else int((self.pair != np.arange(len(self.pair))).sum() // 2)}


def constraints_for(cfg, loaded, transform) -> Constraints:
    """The constraints ``cfg`` (region, anchors, symmetry) asks for on ``loaded`` (a LoadedMesh)
    normalised by ``transform``. Raises SelectionError / SymmetryError (one line) for bad input."""
    n, F = len(loaded.V), loaded.F
    fixed, free = np.zeros(n, bool), np.ones(len(F), bool)
    if cfg.region:
        fixed, free = region_constraint(F, select_vertices(cfg.region, loaded, "--region"), cfg.region)
    if cfg.anchors:
        fixed = fixed | select_vertices(cfg.anchors, loaded, "--anchors")
    pair = R = None
    if cfg.symmetry:
        pair = mirror_pairs(loaded.V, cfg.symmetry)
        fixed = fixed | fixed[pair]  # a held vertex holds its mirror image too, or symmetry would move it
        U = up_rotation(transform.up)  # input frame -> unit frame (the scale does not change a reflection)
        R = U @ reflection(cfg.symmetry) @ U.T
    if fixed.all():
        raise _no_free(cfg)
    # faces whose three vertices are all held cannot change the geometry
    free = free & ~fixed[F].all(axis=1)
    return Constraints(fixed, free, pair, R)


def _no_free(cfg):
    what = " and ".join(f"--{k} {getattr(cfg, k)}" for k in ("region", "anchors") if getattr(cfg, k))
    return SelectionError(f"{what} hold every vertex; nothing is left to deform")
