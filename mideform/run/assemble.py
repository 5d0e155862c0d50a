"""A ``Deformation`` from its parts: the run builds the stages, in the order the data flows.

mesh → parameterisation (the prefactored solve, from ``PARAMETERIZATIONS``) → image formation
(Mitsuba scenes of the deformed mesh and of the source) → guidance (each part from
``GUIDANCES``, built from what its ``prepare`` loaded) → the optimisation, which is given them all.
"""
from __future__ import annotations

from ..guidance.guidance import Combined, guidance_parts
from ..guidance.precision import guidance_precision
from ..optimize.deformation import Deformation
from ..parameterization.constraints import Constraints
from ..parameterization.parameterization import build_parameterization, settings_of
from ..render.backend import resolve_device
from ..render.cameras import framed
from ..render.formation import ImageFormation

__all__ = ["assemble", "segment_parts", "prepare_guidance"]


def prepare_guidance(config, device: str = "cpu", **given) -> dict:
    """{guidance name: what it loaded} for each part of the run's guidance (``guidance_parts``), each
    checked before anything is written. given : what the caller passed in, by name (``encoder``:
    a loaded Encoder for CLIP's; ``explicit``: the settings the caller named)."""
    return {kind.name: kind.prepare(config, device, given) for kind in guidance_parts(config)}


def assemble(V, F, config, prepared: dict, constraints: Constraints | None = None,
             device: str | None = None) -> Deformation:
    """The deformation of the mesh (V, F) that ``config`` describes, with every part built here.

    V : (n,3) float array, source vertices (normalised: bbox centred, longest side 2).
    F : (m,3) int array.
    config : DeformConfig.
    prepared : {guidance name: what its ``GuidanceKind.prepare`` loaded}, for each part of
        ``guidance_parts(config)``.
    constraints : ``Constraints`` (region, anchors, symmetry), or None for none.
    device : "cpu" or "cuda" (None: ``resolve_device(config.device)``).
    """
    name = device or resolve_device(config.device)[0]
    precision = guidance_precision(config.precision, name)
    parameterization, imaging, guidance = segment_parts(V, F, config, prepared, constraints, name, precision)
    source_imaging = ImageFormation(V, F, **scene_settings(config, name))  # the source's own scenes: positions go in once
    source_imaging.set_positions(framed(parameterization.V0, config.recentre))
    return Deformation(parameterization, imaging, source_imaging, guidance, config, name, precision)


def segment_parts(V, F, config, prepared: dict, constraints: Constraints | None, device: str, precision: str):
    """What deforms one rest shape (V (n,3), F (m,3)): (parameterisation, image formation, guidance),
    built for a run's start and again on each remeshed rest (``Deformation.rebase``)."""
    parameterization = build_parameterization(config.param, V, F, constraints, device,
                                              **settings_of(config.param, config))
    imaging = ImageFormation(V, F, **scene_settings(config, device))
    kinds = guidance_parts(config)
    missing = [k.name for k in kinds if k.name not in prepared]
    if missing:
        raise ValueError(f"assemble: nothing prepared for the guidance {', '.join(missing)}; pass prepare_guidance(config)")
    parts = [kind.build(prepared[kind.name], config, len(V), device, precision) for kind in kinds]
    return parameterization, imaging, parts[0] if len(parts) == 1 else Combined(*parts)


def scene_settings(config, device: str) -> dict:
    return dict(scene=config.scene, res=config.res, spp=config.spp, sppp=config.sppp, device=device,
                background=config.background, tone=config.tone)
