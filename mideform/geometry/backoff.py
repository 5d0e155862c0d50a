"""Moving a deformation back where it added self-intersections: locally first, globally if need be.

A result may cross itself where its source did not. ``back_off`` keeps the edit everywhere else:

1. The result (strength ``s_max``) is checked; its new intersections (``find_intersections``:
   crossing pairs that are not near a crossing pair of the source) are what must go. None: the
   result is kept.
2. Around each new intersection a *site* is drawn: the vertices within geodesic distance R of its
   faces and their one ring (Dijkstra along the edges of the source), with a weight
   w = 1 − smoothstep(d / R), 1 there and 0 from R on. R is ``radius`` of the box diagonal, and at least twice the
   largest displacement of the intersection's vertices: the falloff's steepest slope, 1.5 / R,
   times that displacement stays under 1, so holding the intersection back does not fold the
   faces around it. Sites that share a face are one site. With a mirror map the sites are
   mirrored too, so that a symmetric edit stays symmetric.
3. Each site k has a local strength σ_k in [0, 1]; the strength of a vertex is
   s_v = s_max · Π_k (1 − (1 − σ_k) w_k(v)), of a face the mean of its corners' strengths. The
   caller's ``vertices_at`` turns that field into a mesh: J₀ + s_f (J − J₀), solved, for
   Jacobians; V₀ + s_v D for vertex offsets. Far from every site s = s_max exactly.
4. Every σ_k is searched at once, each on its own: σ = 0 is checked first (the sites at their
   source strength), then a scan down from 1 in ``coarse`` steps and a bisection to ``tol``, one
   check per probe for all the sites. A new intersection in a probe belongs to the site whose
   faces it touches; one that touches no site makes every site dirty (the solve is global).
5. The mesh at the σ found is checked once more, and that very mesh is returned. If it is not
   clean R doubles (``growth``), and when no R clears it, the global search of today
   (``backtrack``: one strength for the whole mesh on the line from the source) is the fallback; at
   strength 0 the source itself is returned.

Every verdict is on the mesh as it will be written (``as_written``), with vertices at one position
taken as one (``welded_faces``). ``V`` is (n,3) float, ``F`` (m,3) int.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from .intersections import _incidence, _near, pairs_not_in, welded_faces
from .line_search import backtrack, check_search
from .orientation import flipped_faces
from .source_crossings import Intersections, edge_graph, find_intersections, source_crossings

__all__ = ["back_off", "Backoff", "strength_field", "site_weights", "RADIUS", "GROWTH"]

RADIUS = 0.1  # a site's falloff radius, as a fraction of the source's bounding-box diagonal
GROWTH = (1, 2, 4)  # the radii tried, in units of RADIUS, before the global fallback


@dataclass
class Backoff:
    """What ``back_off`` wrote, and why.

    Attributes
    ----------
    V : (n,3) float64, the mesh to write (unit frame, the caller's vertex order): the one checked
    strength : float or (m,) / (n,) float64, the strength of each face or vertex (a float when
        one strength holds everywhere: ``mode`` "clean", "global" or "allowed")
    mode : "clean" (the result added none), "local", "global" (the fallback), "allowed" (kept as made)
    s_max : float, the strength asked for
    s : float, the lowest strength written anywhere
    s_dirty : float or None, a checked strength above ``s`` where it crossed itself (the local
        search's: the lowest site's)
    before : Intersections of the mesh at ``s_max``
    after : Intersections of the mesh written (none of them new)
    new_pairs_before, new_pairs_after : int, crossing pairs the source does not have (a set
        difference) at ``s_max`` and in the mesh written (the source's own intersections moved)
    kept : float, |V − V₀| / |V_raw − V₀| (Frobenius): how much of the edit is kept
    flipped_before, flipped_after : int, faces whose normal points against the source's, at
        ``s_max`` and in the mesh written (as written: the file's frame and faces)
    full : float, the share of faces at full strength
    radius : float or None, the largest falloff radius of the sites (unit frame) when local
    checked : list of (strength label, new pairs) in the order checked
    where : ``before.summary`` with where the new intersections are, as written
    """

    V: np.ndarray
    strength: object
    mode: str
    s_max: float
    s: float
    s_dirty: float | None
    before: Intersections
    after: Intersections
    new_pairs_before: int
    new_pairs_after: int
    kept: float
    full: float
    flipped_before: int = 0
    flipped_after: int = 0
    radius: float | None = None
    checked: list = field(default_factory=list)
    where: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready: the strengths, the pair counts, the new intersections, what was kept."""
        return {"s": self.s, "s_max": self.s_max, "s_dirty": self.s_dirty, "mode": self.mode,
                "new_pairs_before": self.new_pairs_before, "new_pairs_after": self.new_pairs_after,
                "source_pairs": int(len(self.before.source_pairs)), "result_pairs": int(len(self.after.pairs)),
                "flipped_faces_before": self.flipped_before, "flipped_faces": self.flipped_after,
                "new_intersections": self.where or self.before.summary(),
                "new_intersections_after": self.after.new_count, "full_strength_share": round(self.full, 6),
                "lowest_strength": self.s, "kept": round(self.kept, 6), "radius": self.radius,
                "checks": len(self.checked), "allowed": self.mode == "allowed"}


def site_weights(V, F, seeds: list[np.ndarray], radius) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per site, the vertices it reaches and their weights w = 1 − smoothstep(d / radius), d the
    edge-path distance to the site's seeds (0 < w <= 1; every other vertex has w = 0).

    V : (n,3) float; F : (m,3) int; seeds : k arrays of vertex indices; radius : > 0, one for all
    sites or (k,) one each. Returns k pairs (indices (j,) int64, weights (j,) float64).
    """
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(seeds),))
    if not (np.isfinite(radii).all() and (radii > 0).all()):
        raise ValueError(f"radius={radius}: give distances > 0")
    graph = edge_graph(V, F)
    out = []
    for s, r in zip(seeds, radii):
        d = dijkstra(graph, directed=False, indices=np.unique(s), limit=r, min_only=True)
        reached = np.flatnonzero(d < r)
        x = d[reached] / r
        out.append((reached, 1.0 - x * x * (3.0 - 2.0 * x)))
    return out


def strength_field(sites, sigma, F, domain, s_max: float = 1.0, n_verts: int | None = None) -> np.ndarray:
    """The strength of each element of ``domain`` for the sites' weights (``site_weights``) and local strengths σ (k,).

    s_v = s_max · Π_k (1 − (1 − σ_k) w_kv) per vertex, in the domain's form (``StrengthDomain``:
    per face, the mean of its corners'). F : (m,3); n_verts : n (default: F's count).
    """
    F = np.asarray(F)
    factor = np.ones(int(n_verts) if n_verts is not None else int(F.max()) + 1 if F.size else 0)
    for (idx, w), s in zip(sites, np.asarray(sigma, dtype=np.float64).reshape(-1)):
        factor[idx] *= 1.0 - (1.0 - s) * w
    return s_max * domain.per_element(factor, F)


def back_off(vertices_at: Callable, F, V_source, domain, s_max: float = 1.0, tol: float = 1 / 64,
             as_written: Callable | None = None, F_check=None, coarse: int = 8, mirror=None,
             radius: float = RADIUS, growth=GROWTH, source_pairs=None, allow: bool = False) -> Backoff:
    """The result, moved back only where it adds self-intersections (module docstring).

    Parameters
    ----------
    vertices_at : callable strength -> (n,3) float array
        The mesh at a strength: a float (one strength everywhere, 0 the source, ``s_max`` the
        result) or an array over ``domain`` ((m,) per face or (n,) per vertex).
    F : (m,3) int array, the faces, indexing V_source (distances and the strength field)
    V_source : (n,3) float array, the source (unit frame); returned itself at strength 0
    domain : the ``StrengthDomain`` of vertices_at's strengths (the parameterisation's own)
    s_max, tol, coarse : as ``backtrack``; tol is a fraction of ``s_max`` here too
    as_written : callable (n,3) -> (n',3), the mesh as its file will hold it (default: as is)
    F_check : (m,3) int array indexing as_written's output (default F): same faces, same order
    mirror : (n,) int array or None, each vertex's mirror image (--symmetry): sites are mirrored
    radius : the sites' falloff radius as a fraction of the source's box diagonal
    growth : the multiples of ``radius`` tried before the global fallback
    source_pairs : (j,2) int array, the source's crossing pairs as written, if the caller has them
    allow : only check and report: the result is returned as it is (``mode`` "allowed")

    Returns
    -------
    Backoff
    """
    s_max, tol, coarse = check_search(s_max, tol, coarse)
    if not (np.isfinite(radius) and radius > 0) or not growth:
        raise ValueError(f"radius={radius}, growth={growth}: need radius > 0 and at least one growth")
    F = np.ascontiguousarray(F, dtype=np.int64)
    F_check = F if F_check is None else np.ascontiguousarray(F_check, dtype=np.int64)
    V0 = np.asarray(V_source, dtype=np.float64)
    written = as_written if as_written is not None else (lambda X: np.asarray(X, dtype=np.float64))
    W0 = np.asarray(written(V0), dtype=np.float64)
    F_link = welded_faces(W0, F_check)  # rings over the source's seams
    crossings = source_crossings(W0, F_check, None if source_pairs is None else np.asarray(source_pairs).reshape(-1, 2),
                                 F_link=F_link)
    source = crossings.pairs
    near = _near(F_link, len(W0))
    checked: list = []

    def check_mesh(V, label) -> Intersections:
        found = find_intersections(np.asarray(written(V), dtype=np.float64), F_check, crossings, near, F_link)
        checked.append((label, int(len(found.new_pairs()))))
        return found

    def check(strength, label) -> Intersections:
        return check_mesh(np.asarray(vertices_at(strength), dtype=np.float64), label)

    V_raw = np.asarray(vertices_at(s_max), dtype=np.float64)
    before = check_mesh(V_raw, s_max)
    where = before.summary(written(V_raw), F_check)

    def done(V, after, strength, mode, s, s_dirty, R=None) -> Backoff:
        return Backoff(V, strength, mode, s_max, float(s), s_dirty, before, after,
                       int(len(pairs_not_in(before.pairs, source))), int(len(pairs_not_in(after.pairs, source))),
                       _kept(V, V_raw, V0), _full_share(strength, F, domain, s_max),
                       flipped_faces(W0, written(V_raw), F_check), flipped_faces(W0, written(V), F_check),
                       R, checked, where)

    if allow or before.new_count == 0:
        return done(V_raw, before, s_max, "allowed" if allow else "clean", s_max, None)
    diagonal = float(np.linalg.norm(V0.max(axis=0) - V0.min(axis=0))) or 1.0
    ring = _near(F, len(V0))  # a site holds the intersection's faces and their one ring at full weight
    seeds = [np.unique(ring[np.unique(F[before.faces(g)])].indices) for g in before.new_groups()]
    if mirror is not None:
        seeds = [np.union1d(s, np.asarray(mirror)[s]) for s in seeds]
    moved = np.linalg.norm(V_raw - V0, axis=1)
    base = np.array([max(radius * diagonal, 2.0 * float(moved[s].max())) for s in seeds])
    for multiple in growth:
        sites, faces, R = _sites(V0, F, seeds, base * multiple)
        found = _search(check, sites, faces, F, domain, s_max, tol, coarse, len(V0))
        if found is None:
            continue
        sigma, sigma_dirty = found
        strength = strength_field(sites, sigma, F, domain, s_max, len(V0))
        V = np.asarray(vertices_at(strength), dtype=np.float64)
        after = check_mesh(V, "local verify")
        if after.new_count == 0:
            k = int(np.argmin(sigma))
            return done(V, after, strength, "local", float(strength.min()), float(s_max * sigma_dirty[k]),
                        float(R.max()))
    line = backtrack(vertices_at, F_check, V0, s_max=s_max, tol=tol, as_written=as_written, coarse=coarse,
                     crossings=crossings)
    checked.extend(line.checked)
    V = V0.copy() if line.s == 0.0 else np.asarray(vertices_at(line.s), dtype=np.float64)
    after = check_mesh(V, "global verify")
    if after.new_count:  # the mesh solved again is not the one checked (rounding): the source itself
        V, line_s = V0.copy(), 0.0
        after = check_mesh(V, "source")
    else:
        line_s = line.s
    return done(V, after, line_s, "global", line_s, line.s_dirty)


def _sites(V0, F, seeds, R):
    """The sites' weights (``site_weights``), sites that share a face merged until none do (a
    merged site takes its largest radius); each site's faces, (k,m) bool sparse; the radii (k,)."""
    seeds, R = list(seeds), np.asarray(R, dtype=np.float64)
    incidence = _incidence(np.arange(len(F)), F, len(V0))
    while True:
        sites = site_weights(V0, F, seeds, R)
        rows = np.concatenate([np.full(len(idx), k) for k, (idx, _) in enumerate(sites)])
        cols = np.concatenate([idx for idx, _ in sites])
        reached = sp.csr_matrix((np.ones(len(rows), bool), (rows, cols)), shape=(len(sites), incidence.shape[1]))
        faces = (reached.astype(np.int32) @ incidence.T.astype(np.int32)) > 0  # (k, m): a corner inside
        count, label = connected_components((faces.astype(np.int32) @ faces.T.astype(np.int32)) > 0, directed=False)
        if count == len(seeds):
            return sites, faces.tocsr(), R
        seeds = [np.unique(np.concatenate([seeds[i] for i in np.flatnonzero(label == c)])) for c in range(count)]
        R = np.array([R[label == c].max() for c in range(count)])


def _dirty(found: Intersections, faces) -> np.ndarray:
    """(k,) bool: the sites a new intersection of ``found`` touches; all of them for a stray one."""
    dirty = np.zeros(faces.shape[0], dtype=bool)
    for g in found.new_groups():
        hit = np.asarray(faces[:, found.faces(g)].sum(axis=1)).ravel() > 0
        dirty |= hit if hit.any() else True
    return dirty


def _search(check, sites, faces, F, domain, s_max, tol, coarse, n_verts):
    """σ per site (k,) whose mesh is checked clean, and the dirty σ above each; None if σ = 0 is not clean."""
    k = len(sites)

    def probe(sigma, label):
        return _dirty(check(strength_field(sites, sigma, F, domain, s_max, n_verts), label), faces)

    if probe(np.zeros(k), "local σ=0").any():
        return None
    lo, hi = np.zeros(k), np.ones(k)
    open_ = np.ones(k, dtype=bool)  # still scanning down
    for step in range(coarse - 1, 0, -1):
        level = step / coarse
        dirty = probe(np.where(open_, level, lo), f"local σ={level:g}")
        clean_now, still, disturbed = open_ & ~dirty, open_ & dirty, ~open_ & dirty
        lo[clean_now], hi[still] = level, level
        hi[disturbed], lo[disturbed] = lo[disturbed], 0.0  # a settled site made dirty by another's step
        open_ = still | disturbed
        if not open_.any():
            break
    lo[open_] = 0.0  # σ = 0 was checked clean for every site at once
    for _ in range(4 * int(np.ceil(np.log2(1 / tol))) + 4):  # each site is bisected; a cap for coupled sites
        wide = hi - lo > tol
        if not wide.any():
            break
        mid = np.where(wide, 0.5 * (lo + hi), lo)
        dirty = probe(mid, "local bisection")
        lo[wide & ~dirty], hi[wide & dirty] = mid[wide & ~dirty], mid[wide & dirty]
        again = dirty & ~wide
        hi[again], lo[again] = lo[again], 0.0
    return lo, hi


def _kept(V, V_raw, V0) -> float:
    raw = float(np.linalg.norm(V_raw - V0))
    return 1.0 if raw == 0.0 else float(np.linalg.norm(V - V0)) / raw


def _full_share(strength, F, domain, s_max) -> float:
    """The share of faces at full strength (a vertex field: all three corners at it)."""
    if np.isscalar(strength) or np.ndim(strength) == 0:
        return 1.0 if float(strength) >= s_max else 0.0
    strength = np.asarray(strength)
    at_full = strength >= s_max * (1 - 1e-12)
    return float(domain.full_faces(at_full, F).mean())
