"""Guidance: what turns a run's rendered views into loss terms.

``guidance.py`` is the interface (``Guidance``, ``RenderedViews``, ``Combined``) and the registry of
the guidances a run can name (``GUIDANCES``); ``hub.py`` is the Hugging Face download switch and
cache folder that every guidance's weights go through. Each guidance has its folder:

- ``clip/``: TextDeformer's terms (similarity, ΔCLIP, view consistency) from an image/text
  encoder (``clip/encoders/``: CLIP and the bundled model), with picture targets;
- ``diffusion/``: score distillation from DeepFloyd IF (stage I, cascaded with stage II) or Stable
  Diffusion, as Geometry in Style computes it.

Importing this package enters both in ``GUIDANCES``; neither loads a model until a run asks.
"""
from . import clip, diffusion  # noqa: F401  (each enters itself in GUIDANCES)
from .guidance import GUIDANCES, Guidance, GuidanceKind, LossTerm, RenderedViews, register_guidance

__all__ = ["GUIDANCES", "Guidance", "GuidanceKind", "LossTerm", "RenderedViews", "register_guidance"]
