"""RADmesh's parameterisation: Geometry in Style's target normals plus a scale per vertex, so that a
patch can grow (``--param normals-scale``).

Each vertex has a target normal and three scales s (RADmesh's ``verts_normals_and_scale``, mode
``coord456``). The local step gives R_i from the normals, as ``--param normals`` does; the global
ARAP solve then takes M_i = diag(s'_i)·R_i, the rotation first, then a scale along the world's x, y
and z (their ``scale_matrices_packed.bmm(rot_matrices_packed)``). ARAP alone keeps edge lengths; the
scale is what lets a region grow. s' is s clamped by RADmesh's softcap: s below the knee
t = m/(1+e) unchanged, above it m·σ((k/m)(s − o)), which meets the line with slope 1 at t and tends
to m, and never below the floor μ (e = (k − 2 − √(k(k−4)))/2, o = t + (m/k)·ln e; their example's
μ 0.005, m 10, k 12). The scale's identity regulariser is their mode "det": the mean over the
vertices of (s_x·s_y·s_z − 1)², on the unclamped s, weighted by ``w_scale`` (0 in their examples).

At strength s the mesh is solved from (diag(s'_i)·R_i)^s = diag(s'_i^s)·exp(s·log R_i): s = 0 the
source, 1 the run's own mesh. A remesh restarts the scale at 1 on the new rest, as RADmesh's does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..options import ConfigError, LossTerm, option
from .normals import NormalField, NormalsSettings, check as normals_check
from .parameterization import ParameterizationKind, per_element, register_parameterization

if TYPE_CHECKING:  # annotations only
    import torch

__all__ = ["NormalScaleField", "NormalsScaleSettings", "NORMALS_SCALE", "softcap", "SCALE_IDENTITY"]

SCALE_IDENTITY = LossTerm("scale_identity", "w_scale", "the scales' identity regulariser: mean over the vertices of "
                                                        "(s_x·s_y·s_z − 1)² (RADmesh's det mode)")


@dataclass(frozen=True)
class NormalsScaleSettings(NormalsSettings):
    """The normals' settings, and the scale's (fields of ``DeformConfig``)."""

    scale_min: float = option(0.005, "normals with a scale (param normals-scale): the scale's floor (RADmesh's "
                                     "clamp min)", low=0)
    scale_max: float = option(10.0, "normals with a scale: the value the scale's softcap tends to (RADmesh's clamp "
                                    "max)", low=0, low_open=True)
    scale_softcap: float = option(12.0, "normals with a scale: the softcap's sharpness k, at least 4 (RADmesh's "
                                        "softcap_k; 12 in their localised example)", low=4)
    w_scale: float = option(0.0, "normals with a scale: weight of the scales' identity regulariser, mean of "
                                 "(s_x·s_y·s_z − 1)² (RADmesh's scale_id_loss weight; 0 in their examples)", low=0)


def softcap(s, floor: float, top: float, k: float):
    """RADmesh's clamp of the scales (module docstring): a torch tensor or numpy array, elementwise."""
    e = (k - 2.0 - math.sqrt(k * (k - 4.0))) / 2.0
    knee = top / (1.0 + e)
    shift = knee + (top / k) * math.log(e)
    if isinstance(s, np.ndarray):
        capped = np.where(s < knee, s, top / (1.0 + np.exp(-(k / top) * (s - shift))))
        return np.maximum(capped, floor)
    import torch

    capped = torch.where(s < knee, s, top * torch.sigmoid((k / top) * (s - shift)))
    return torch.clamp(capped, min=floor)


class NormalScaleField(NormalField):
    """Target normals and a scale per vertex: parameter (n,6), the normals then the scales (1 at the
    start); V = ARAP(diag(s')·R(t)). The rest is ``NormalField``'s."""

    def __init__(self, solver, V0, constraints=None, rescale: bool = False, clamp=(0.005, 10.0, 12.0)):
        import torch

        super().__init__(solver, V0, constraints, rescale)
        self.clamp = tuple(float(x) for x in clamp)
        ones = torch.ones_like(self.parameter)
        self.parameter = torch.cat([self.parameter.detach(), ones], dim=1).requires_grad_(True)

    def _matrices(self, parameter: torch.Tensor) -> torch.Tensor:
        """M_i = diag(s'_i)·R_i, (n,3,3) float64 on the CPU, differentiable in the parameter."""
        import torch

        R = self.solver.rotations(self._targets(parameter[:, :3]))
        s = softcap(parameter[:, 3:].to("cpu", torch.float64), *self.clamp)
        return s[:, :, None] * R

    def vertices(self) -> torch.Tensor:
        import torch

        V = self._placed(self.solver.vertices_from_rotations(self._matrices(self.parameter)))
        return V.to(self.V0.device, torch.float32)

    def terms(self) -> dict:
        """{"scale_identity": mean over the vertices of (s_x·s_y·s_z − 1)²}, on the unclamped scales."""
        return {SCALE_IDENTITY.name: (self.parameter[:, 3:].prod(dim=1) - 1.0).square().mean()}

    def vertices_at(self, parameter: torch.Tensor, strength) -> np.ndarray:
        """(n,3) float64: the mesh solved from diag(s'_i^s)·R_i^s; strength one number or (n,) per vertex."""
        import torch

        from scipy.spatial.transform import Rotation

        s = per_element(strength, self.solver.n_verts, "vertex")
        if not s.any():
            return self.solver.V0.copy()
        p = parameter.detach()
        R = self.rotations(p[:, :3])
        power = s[..., None] if s.ndim else s
        Rs = Rotation.from_rotvec(Rotation.from_matrix(R).as_rotvec() * power).as_matrix()
        scale = softcap(p[:, 3:].double().cpu().numpy(), *self.clamp) ** power
        with torch.no_grad():
            return self._placed(self.solver.vertices_from_rotations(torch.from_numpy(scale[:, :, None] * Rs))).numpy()

    def report(self) -> dict:
        return dict(super().report(), kind="normals-scale", scale_clamp={"min": self.clamp[0], "max": self.clamp[1],
                                                                         "softcap_k": self.clamp[2]})


def check(cfg) -> None:
    normals_check(cfg)
    if cfg.symmetry:
        raise ConfigError(f"--param normals-scale with --symmetry {cfg.symmetry}: the scales are along the world's "
                          "axes and have no mirror form; drop one of them")


def build(V0, F, constraints, device, G, settings: NormalsScaleSettings) -> NormalScaleField:
    import torch

    from ..geometry.normals import NormalsSolver

    fixed = None if constraints is None else constraints.fixed
    solver = NormalsSolver(V0, F, settings.normals_lambda, fixed, settings.normals_local_step, G=G)
    return NormalScaleField(solver, torch.tensor(np.asarray(V0), dtype=torch.float32, device=device), constraints,
                            settings.normals_centring == "rescale",
                            (settings.scale_min, settings.scale_max, settings.scale_softcap))


NORMALS_SCALE = register_parameterization(ParameterizationKind(
    name="normals-scale", help="per-vertex target normals and a scale each, one ARAP solve (RADmesh's)",
    build=build, settings=NormalsScaleSettings, check=check, terms=(SCALE_IDENTITY,)))
