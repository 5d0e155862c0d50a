"""mideform: text-guided mesh deformation on Mitsuba 3: TextDeformer's per-face Jacobians guided by
CLIP, and Geometry in Style's per-vertex normals guided by score distillation (``docs/extending.md``
for a guidance or a parameterisation of one's own).

    import mideform
    summary = mideform.deform("spot.obj", "a giraffe", "a cow", out="out/giraffe")

    mideform.apply("out/giraffe", [0.5, 1.5], "out/giraffe_half.obj")

``deform`` mirrors ``mideform deform`` (see ``mideform.run.deform`` for its arguments: every
option, regions, anchors, several prompts and pictures included); ``apply`` mirrors
``mideform apply`` (``mideform.run.apply_run``).
"""
import os as _os

from .guidance.hub import downloads_allowed as _downloads_allowed

# Weights come from the local caches only (docs/diffusion.md): huggingface_hub reads HF_HUB_OFFLINE
# once, when it is first imported (open_clip and diffusers import it), and local_files_only alone
# still looks a Hub id up by DNS. MIDEFORM_ALLOW_DOWNLOAD=1 leaves it to the user.
if not _downloads_allowed():
    _os.environ.setdefault("HF_HUB_OFFLINE", "1")

__version__ = "0.2.0"
__all__ = ["deform", "apply", "__version__"]


def __getattr__(name: str):
    # torch, Mitsuba and open_clip take seconds to import: only pay for them when deform is used
    if name == "deform":
        from .run import deform

        return deform
    if name == "apply":
        from .run import apply_run

        return apply_run
    raise AttributeError(f"module 'mideform' has no attribute {name!r}")
