"""Geometry of a triangle mesh: normalisation, Jacobians, the Poisson solve, primitives, selections.

``V`` is an (n,3) float array of positions, ``F`` an (m,3) int array of vertex indices; the
functions are pure. Reading and writing meshes is ``mideform.io``. ``normalization`` is
re-exported here; ``jacobians``, ``poisson`` (which needs cholespy), ``normals`` (Geometry in
Style's rotations and ARAP solve), ``shapes``, ``selection`` (--region, --anchors), ``symmetry``,
``orientation``, ``intersections`` (self-intersections, grouped), ``source_crossings`` (which are
new, which the source's own), ``backoff`` and ``line_search`` (moving a result back off the new
ones), ``strength_domain`` (a strength per vertex or per face) and ``inspection`` (``mideform
inspect``) are imported from their modules.
"""
__all__ = ["NormalizeTransform", "normalize"]


def __getattr__(name: str):
    # normalization reads through mideform.io (libigl, scipy): only when asked for, so that the light
    # modules here (strength_domain) cost nothing to import
    if name in __all__:
        from . import normalization

        return getattr(normalization, name)
    raise AttributeError(f"module 'mideform.geometry' has no attribute {name!r}")
