"""TextDeformer's CLIP guidance: ``kind.py`` (its settings and its entry in ``GUIDANCES``),
``guidance.py`` (``ClipGuidance``, the three terms of a run), ``losses.py`` (the terms as pure
functions), ``targets.py`` (picture targets) and ``encoders/`` (CLIP and the bundled model)."""
from .kind import CLIP, ClipSettings  # noqa: F401

__all__ = ["CLIP", "ClipSettings"]
