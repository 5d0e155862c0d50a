"""Geometry of a triangle mesh: normalisation, Jacobians, the Poisson solve, primitives, selections.

``V`` is an (n,3) float array of positions, ``F`` an (m,3) int array of vertex indices; the
functions are pure. Reading and writing meshes is ``mideform.io``. ``normalization`` is
re-exported here; ``jacobians``, ``poisson`` (which needs cholespy), ``normals`` (Geometry in
Style's rotations and ARAP solve), ``shapes``, ``selection`` (--region, --anchors), ``symmetry``,
``isotropic_remeshing`` (``remesh``, re-exported here: Botsch–Kobbelt remeshing with its map),
``orientation``, ``intersections`` (self-intersections, grouped), ``source_crossings`` (which are
new, which the source's own), ``backoff`` and ``line_search`` (moving a result back off the new
ones), ``strength_domain`` (a strength per vertex or per face) and ``inspection`` (``mideform
inspect``) are imported from their modules.
"""
__all__ = ["NormalizeTransform", "normalize", "remesh"]
_FROM = {"NormalizeTransform": "normalization", "normalize": "normalization", "remesh": "isotropic_remeshing"}


def __getattr__(name: str):
    # normalization reads through mideform.io (libigl, scipy) and the remesher through gpytoolbox: only
    # when asked for, so that the light modules here (strength_domain) cost nothing to import
    if name in _FROM:
        import importlib

        return getattr(importlib.import_module(f".{_FROM[name]}", __name__), name)
    raise AttributeError(f"module 'mideform.geometry' has no attribute {name!r}")
