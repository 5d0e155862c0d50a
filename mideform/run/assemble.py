"""A ``Deformation`` from its parts: the run builds the stages, in the order the data flows.

mesh → parameterisation (the prefactored solve) → image formation (Mitsuba scenes of the deformed
mesh and of the source) → guidance (the encoder and its targets) → the optimisation, which is
given them all.
"""
from __future__ import annotations

import numpy as np
import torch

from ..geometry.orientation import outward_faces
from ..guidance.clip_guidance import ClipGuidance
from ..guidance.guidance import Combined
from ..optimize.constraints import Constraints
from ..optimize.deformation import Deformation, encoder_precision
from ..optimize.parameterization import make_parameterization
from ..render.backend import resolve_device
from ..render.cameras import framed
from ..render.formation import ImageFormation

__all__ = ["assemble"]


def assemble(V, F, config, encoder, constraints: Constraints | None = None, images=None, device: str | None = None,
             diffusion=None) -> Deformation:
    """The deformation of the mesh (V, F) that ``config`` describes, with every part built here.

    V : (n,3) float array, source vertices (normalised: bbox centred, longest side 2).
    F : (m,3) int array.
    config : DeformConfig.
    encoder : a loaded ``Encoder`` (``mideform.guidance.encoders``), moved to the device; None for
        score distillation without CLIP's terms.
    constraints : ``Constraints`` (region, anchors, symmetry), or None for none.
    images : ``ImageTargets`` read from ``--image-prompt`` / ``--base-image`` (None: none).
    device : "cpu" or "cuda" (None: ``resolve_device(config.device)``).
    diffusion : with ``--guidance sds``, the ``sds_guidance.DiffusionParts`` the run loaded.
    """
    name = device or resolve_device(config.device)[0]
    precision = encoder_precision(config.precision, name)
    F_out = outward_faces(np.asarray(V, dtype=np.float32), F)  # for the scenes: silhouette gradients need it
    param = make_parameterization(config.param, V, F, constraints, device=torch.device(name),
                                  normals_lambda=config.normals_lambda, normals_centring=config.normals_centring,
                                  normals_local_step=config.normals_local_step)
    kw = dict(scene=config.scene, res=config.res, spp=config.spp, sppp=config.sppp, device=name,
              background=config.background, tone=config.tone, outward=False)
    imaging = ImageFormation(V, F_out, **kw)
    source_imaging = ImageFormation(V, F_out, **kw)  # the source in scenes of its own: its positions go in once
    source_imaging.set_positions(framed(param.V0, config.recentre))
    guidance = None if encoder is None else ClipGuidance(encoder, config, len(V), images, precision, name)
    if config.guidance == "sds":
        from ..guidance.sds_guidance import SdsGuidance

        d = diffusion
        sds = SdsGuidance(config, d.stage1, d.stage2, d.embeddings, d.uncond, name, d.report)
        guidance = sds if guidance is None else Combined(sds, guidance)
    return Deformation(param, imaging, source_imaging, guidance, config, name, precision)
