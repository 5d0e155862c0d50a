"""Geometry of a triangle mesh: normalisation, Jacobians, the Poisson solve, primitives, selections.

``V`` is an (n,3) float array of positions, ``F`` an (m,3) int array of vertex indices; the
functions are pure. Reading and writing meshes is ``mideform.io``. ``normalization`` is
re-exported here; ``jacobians``, ``poisson`` (which needs cholespy), ``normals`` (Geometry in
Style's rotations and ARAP solve), ``shapes``, ``selection`` (--region, --anchors), ``symmetry``,
``orientation``, ``intersections`` (self-intersections, grouped), ``source_crossings`` (which are
new, which the source's own), ``backoff`` and ``line_search`` (moving a result back off the new ones) and ``inspection`` (``mideform inspect``) are
imported from their modules.
"""
from .normalization import NormalizeTransform, normalize

__all__ = ["NormalizeTransform", "normalize"]
