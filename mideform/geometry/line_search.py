"""The global fallback: one strength for the whole mesh, searched on the line from the source.

``backtrack`` searches the straight line from the source (strength 0) to the result (strength
``s_max``) for the strongest mesh verified to add no new self-intersection (``find_intersections``:
a crossing pair that is not near one of the source's own). ``geometry.backoff`` calls it when moving back
locally cannot clear the result.

``V`` is an (n,3) float array of positions, ``F`` an (m,3) int array of vertex indices.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .intersections import _near, welded_faces
from .source_crossings import SourceCrossings, find_intersections, source_crossings

__all__ = ["backtrack", "Backtrack", "check_search"]


@dataclass(frozen=True)
class Backtrack:
    """What ``backtrack`` found.

    Attributes
    ----------
    s : float
        The strength of the mesh to write: ``s_max`` when that mesh adds no intersections, else the
        strongest strength found whose mesh is verified to add none (0 at worst: the source).
    s_max : float
        The strength asked for.
    s_dirty : float or None
        The checked strength just above ``s`` whose mesh adds intersections (``s_dirty - s <=
        tol·s_max``); None when ``s == s_max``.
    new_pairs_before : int
        The pairs of the new intersections of the mesh at ``s_max``.
    new_pairs_after : int
        The pairs of the new intersections of the mesh at ``s``: 0, by construction.
    pairs_before : (k,2) int64 numpy array
        Those pairs at ``s_max`` (face indices, i < j).
    source_pairs : int
        Intersecting pairs of the source itself (never counted as new).
    checked : list of (s, new pair count)
        Every strength whose mesh was checked, in the order checked.
    clean : bool
        True when the mesh at ``s_max`` added no intersections (nothing searched, ``s == s_max``).
    """

    s: float
    s_max: float
    s_dirty: float | None
    new_pairs_before: int
    new_pairs_after: int
    pairs_before: np.ndarray
    source_pairs: int
    checked: list = field(default_factory=list)
    clean: bool = True

    def summary(self) -> dict:
        """A JSON-ready dict: s, s_max, s_dirty, the counts, clean, the pairs at s_max as lists."""
        return {"s": self.s, "s_max": self.s_max, "s_dirty": self.s_dirty,
                "new_pairs_before": self.new_pairs_before, "new_pairs_after": self.new_pairs_after,
                "source_pairs": self.source_pairs, "clean": self.clean,
                "pairs_before": self.pairs_before.tolist(), "checked": [list(c) for c in self.checked]}


def check_search(s_max, tol, coarse) -> tuple[float, float, int]:
    """(s_max, tol, coarse) as numbers, or ValueError naming the one out of range."""
    s_max, tol, coarse = float(s_max), float(tol), int(coarse)
    if not (np.isfinite(s_max) and s_max > 0):
        raise ValueError(f"s_max={s_max}: the strength to check must be a finite number > 0")
    if not 0 < tol <= 1:
        raise ValueError(f"tol={tol}: give a fraction of s_max in (0, 1], e.g. 1/64")
    if coarse < 1:
        raise ValueError(f"coarse={coarse}: give at least 1 step")
    return s_max, tol, coarse


def backtrack(vertices_at: Callable[[float], np.ndarray], F, V_source, s_max: float = 1.0, tol: float = 1 / 64,
              as_written: Callable[[np.ndarray], np.ndarray] | None = None, coarse: int = 8,
              source_pairs=None, crossings: SourceCrossings | None = None) -> Backtrack:
    """The strongest mesh on the line from the source to the result verified to add no self-intersections.

    The mesh at ``s_max`` is checked first; if it adds no new intersection (``find_intersections``:
    for a source without any, no intersecting pair at all) it is
    the answer and nothing is searched. Otherwise, because intersections need not grow with s (a
    part can pass through another and out again), the search first steps down from ``s_max`` in
    ``coarse`` equal steps to the first mesh that adds none, then bisects between it and the step
    above (which adds some), keeping the lower end a mesh *checked* to add none and the upper end
    one checked to add some, until they are at most ``tol·s_max`` apart. It returns the lower end.

    Guarantee: the mesh at the returned ``s`` was checked and adds no intersecting pair, and the
    mesh at ``s_dirty``, at most ``tol·s_max`` further along, adds some. A clean stretch narrower
    than ``s_max/coarse`` above the returned s can be missed; a dirty one is never returned into.
    Cost: 1 check when the result is clean, at most ``coarse`` + log2(1/(coarse·tol)) + 1 otherwise
    (12 with the defaults).

    Parameters
    ----------
    vertices_at : callable s -> (n,3) float array
        The mesh at strength s, in the same vertex order for every s (e.g. ``lambda s: V_source +
        s * (V - V_source)``, or ``apply``'s Poisson solve at strength s).
    F : (m,3) int array
    V_source : (n,3) float array
        The source (strength 0); its own intersecting pairs are not new.
    s_max : float > 0
        The strength asked for: 1 for ``deform``'s result, S for ``apply --strength S``.
    tol : float in (0, 1]
        How close, as a fraction of ``s_max``, the returned s is to a checked dirty strength (1/64:
        the search stops within 1/64 of the way from the source to the result).
    as_written : callable (n,3) -> (n,3), optional
        Maps a mesh into the coordinates its file will hold (for a run: the unit frame to the
        input's frame, then ``obj_written``), so the check runs on exactly what is written. Applied
        to the source too. Must keep the vertex order (F indexes its output).
    coarse : int >= 1
        Steps of the downward scan before the bisection.
    source_pairs : (j,2) int array, the source's crossing pairs as written, if the caller has them.
    crossings : ``source_crossings`` of the source as written, if the caller has them (then
        ``source_pairs`` is not read).

    s = 0 stands for the source itself: the caller writes ``V_source`` there (``vertices_at(0)``
    may differ from it by rounding).

    Returns
    -------
    Backtrack

    Examples
    --------
    >>> found = backtrack(lambda s: V0 + s * (V1 - V0), F, V0)    # doctest: +SKIP
    >>> V_write = V0 + found.s * (V1 - V0)                           # doctest: +SKIP
    """
    s_max, tol, coarse = check_search(s_max, tol, coarse)
    F = np.ascontiguousarray(F, dtype=np.int64)
    written = as_written if as_written is not None else (lambda V: np.asarray(V, dtype=np.float64))
    V0 = np.asarray(written(np.asarray(V_source, dtype=np.float64)), dtype=np.float64)
    F_link = welded_faces(V0, F)
    if crossings is None:
        crossings = source_crossings(V0, F, None if source_pairs is None else np.asarray(source_pairs).reshape(-1, 2),
                                     F_link=F_link)
    source = crossings.pairs
    near = _near(F_link, len(V0))
    checked: list[tuple[float, int]] = []

    def pairs_at(s: float) -> np.ndarray:
        V = np.asarray(written(np.asarray(vertices_at(s), dtype=np.float64)), dtype=np.float64)
        if V.shape != V0.shape:
            raise ValueError(f"vertices_at({s}) has shape {V.shape}, the source {V0.shape}")
        found = find_intersections(V, F, crossings, near, F_link).new_pairs()
        checked.append((s, int(len(found))))
        return found

    before = pairs_at(s_max)
    if len(before) == 0:
        return Backtrack(s_max, s_max, None, 0, 0, before, int(len(source)), checked, True)

    # scan down: the first clean step below the dirty top; s = 0 is the source unless shown otherwise
    step = s_max / coarse
    lo, hi = 0.0, s_max
    for k in range(coarse - 1, 0, -1):
        s = step * k
        if len(pairs_at(s)) == 0:
            lo = s
            break
        hi = s
    while hi - lo > tol * s_max:
        mid = 0.5 * (lo + hi)
        if len(pairs_at(mid)) == 0:
            lo = mid
        else:
            hi = mid
    return Backtrack(lo, s_max, hi, int(len(before)), 0, before, int(len(source)), checked, False)
