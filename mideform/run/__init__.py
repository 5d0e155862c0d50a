"""The run stage: ``deform`` (the loop from a mesh file to a folder of results), ``apply`` (a
finished run at another strength), and what a run writes (``outputs``, ``figures``).

``loop`` holds the run (output folder, checkpoints, resume, Ctrl-C, the log, ``summary.json``),
``assemble`` builds a ``Deformation`` from its parts, ``apply`` is ``mideform apply``.
"""
from .apply import apply_run, parse_strengths, strength_paths
from .loop import Interrupted, RunError, deform, load_input

__all__ = ["deform", "apply_run", "RunError", "Interrupted", "load_input", "parse_strengths", "strength_paths"]
