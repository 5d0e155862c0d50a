"""Score distillation: ``kind.py`` (its settings, their checks and its entry in ``GUIDANCES``),
``guidance.py`` (``SdsGuidance``, a run's term), ``score_distillation.py`` (the gradient, CFG's
forms, timesteps: pure torch; its stage II weight read by ``options.schedule``), ``models.py`` (which model a spec names, and where its folder is), ``score_model.py`` (a UNet and
its scheduler, loaded with diffusers) and ``prompt_embeddings.py`` (the text encoder's embeddings,
cached). diffusers and transformers are imported only where a model is loaded."""
from .kind import SDS, SdsSettings  # noqa: F401

__all__ = ["SDS", "SdsSettings"]
