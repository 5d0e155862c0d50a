"""Moving a deformation back where it added self-intersections: locally first, globally if need be.

A result may cross itself where its source did not. ``back_off`` keeps the edit everywhere else:

1. The result (strength ``s_max``) is checked; its new intersections (``find_intersections``:
   ones that touch none of the source's own) are what must go. None: the result is kept.
2. Around each new intersection a *site* is drawn: the vertices within geodesic distance R of its
   faces (Dijkstra along the edges of the source), with a weight w = 1 − smoothstep(d / R), 1 on
   the intersection and 0 from R on. R is ``radius`` of the box diagonal, and at least twice the
   largest displacement of the intersection's vertices: the falloff's steepest slope, 1.5 / R,
   times that displacement stays under 1, so holding the intersection back does not fold the
   faces around it. Sites that share a face are one site. With a mirror map the sites are
   mirrored too, so that a symmetric edit stays symmetric.
3. Each site k has a local strength σ_k in [0, 1]; the strength of a vertex is
   s_v = s_max · Π_k (1 − (1 − σ_k) w_k(v)), of a face the mean over its corners' weights. The
   caller's ``vertices_at`` turns that field into a mesh: J₀ + s_f (J − J₀), solved, for
   Jacobians; V₀ + s_v D for vertex offsets. Far from every site s = s_max exactly.
4. Every σ_k is searched at once, each on its own: σ = 0 is checked first (the sites at their
   source strength), then a scan down from 1 in ``coarse`` steps and a bisection to ``tol``, one
   check per probe for all the sites. A new intersection in a probe belongs to the site whose
   faces it touches; one that touches no site makes every site dirty (the solve is global).
5. The mesh at the σ found is checked once more. If it is clean it is the answer; else R doubles
   (``growth``), and when no R clears it, the global search of today (``backtrack``: one strength
   for the whole mesh on the line from the source) is the fallback.

Every verdict is on the mesh as it will be written (``as_written``). ``V`` is (n,3) float, ``F``
(m,3) int.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from .intersections import Intersections, _near, find_intersections, intersecting_pairs, pairs_not_in
from .line_search import backtrack

__all__ = ["back_off", "Backoff", "strength_field", "site_weights", "RADIUS", "GROWTH"]

RADIUS = 0.1  # a site's falloff radius, as a fraction of the source's bounding-box diagonal
GROWTH = (1, 2, 4)  # the radii tried, in units of RADIUS, before the global fallback


@dataclass
class Backoff:
    """What ``back_off`` wrote, and why.

    Attributes
    ----------
    V : (n,3) float64, the mesh to write (unit frame, the caller's vertex order)
    strength : float or (m,) / (n,) float64, the strength of each face or vertex (a float when
        one strength holds everywhere: ``mode`` "clean", "global" or "allowed")
    mode : "clean" (the result added none), "local", "global" (the fallback), "allowed"
    s_max : float, the strength asked for
    s : float, the lowest strength written anywhere
    s_dirty : float or None, a checked strength just above ``s`` where it crossed itself
    before : Intersections of the mesh at ``s_max``
    new_pairs_before : int, its crossing pairs that the source does not have (a set difference)
    kept : float, |V − V₀| / |V_raw − V₀| (Frobenius): how much of the edit is kept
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
    new_pairs_before: int
    kept: float
    full: float
    radius: float | None = None
    checked: list = field(default_factory=list)
    where: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready: the strengths, today's pair counts, the new intersections, what was kept."""
        return {"s": self.s, "s_max": self.s_max, "s_dirty": self.s_dirty, "mode": self.mode,
                "new_pairs_before": self.new_pairs_before, "new_pairs_after": 0 if self.mode != "allowed" else
                self.new_pairs_before, "source_pairs": int(len(self.before.source_pairs)),
                "new_intersections": self.where or self.before.summary(), "full_strength_share": round(self.full, 6),
                "lowest_strength": self.s, "kept": round(self.kept, 6), "radius": self.radius,
                "checks": len(self.checked), "allowed": self.mode == "allowed"}


def site_weights(V, F, seeds: list[np.ndarray], radius) -> np.ndarray:
    """(k,n) float64: per site, w = 1 − smoothstep(d / radius), d the edge-path distance to its seeds.

    V : (n,3) float; F : (m,3) int; seeds : k arrays of vertex indices; radius : > 0, one for all
    sites or (k,) one each.
    """
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(seeds),))
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    length = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    graph = sp.csr_matrix((np.maximum(length, 1e-300), (E[:, 0], E[:, 1])), shape=(len(V), len(V)))
    W = np.zeros((len(seeds), len(V)))
    for k, (s, r) in enumerate(zip(seeds, radii)):
        d = dijkstra(graph, directed=False, indices=np.unique(s), limit=r, min_only=True)
        x = np.clip(d / r, 0.0, 1.0)
        W[k] = np.where(np.isfinite(d), 1.0 - x * x * (3.0 - 2.0 * x), 0.0)
    return W


def strength_field(W: np.ndarray, sigma, F, domain: str, s_max: float = 1.0) -> np.ndarray:
    """The strength of each vertex or face for site weights W (k,n) and local strengths σ (k,).

    s_v = s_max · Π_k (1 − (1 − σ_k) W_kv); a face takes the mean of its corners' factors.
    domain : "vertices" -> (n,), "faces" -> (m,) for F (m,3).
    """
    sigma = np.asarray(sigma, dtype=np.float64).reshape(-1, 1)
    factor = np.prod(1.0 - (1.0 - sigma) * W, axis=0) if len(W) else np.ones(W.shape[1])
    if domain == "vertices":
        return s_max * factor
    if domain == "faces":
        return s_max * factor[np.asarray(F)].mean(axis=1)
    raise ValueError(f"domain={domain!r}: choose 'vertices' or 'faces'")


def back_off(vertices_at: Callable, F, V_source, domain: str, s_max: float = 1.0, tol: float = 1 / 64,
             as_written: Callable | None = None, F_check=None, coarse: int = 8, mirror=None,
             radius: float = RADIUS, growth=GROWTH, source_pairs=None) -> Backoff:
    """The result, moved back only where it adds self-intersections (module docstring).

    Parameters
    ----------
    vertices_at : callable strength -> (n,3) float array
        The mesh at a strength: a float (one strength everywhere, 0 the source, ``s_max`` the
        result) or an array over ``domain`` ((m,) per face or (n,) per vertex).
    F : (m,3) int array, the faces, indexing V_source (distances and the strength field)
    V_source : (n,3) float array, the source (unit frame)
    domain : "faces" (Jacobians) or "vertices" (vertex offsets, or any line V₀ + s (V − V₀))
    s_max, tol, coarse : as ``backtrack``; tol is a fraction of ``s_max`` here too
    as_written : callable (n,3) -> (n',3), the mesh as its file will hold it (default: as is)
    F_check : (m,3) int array indexing as_written's output (default F): same faces, same order
    mirror : (n,) int array or None, each vertex's mirror image (--symmetry): sites are mirrored
    radius : the sites' falloff radius as a fraction of the source's box diagonal
    growth : the multiples of ``radius`` tried before the global fallback
    source_pairs : (j,2) int array, the source's crossing pairs as written, if the caller has them

    Returns
    -------
    Backoff
    """
    s_max, tol = float(s_max), float(tol)
    if domain not in ("faces", "vertices"):
        raise ValueError(f"domain={domain!r}: choose 'vertices' or 'faces'")
    if not (np.isfinite(s_max) and s_max > 0):
        raise ValueError(f"s_max={s_max}: the strength to check must be a finite number > 0")
    if not 0 < tol <= 1:
        raise ValueError(f"tol={tol}: give a fraction of s_max in (0, 1], e.g. 1/64")
    F = np.ascontiguousarray(F, dtype=np.int64)
    F_check = F if F_check is None else np.ascontiguousarray(F_check, dtype=np.int64)
    V0 = np.asarray(V_source, dtype=np.float64)
    written = as_written if as_written is not None else (lambda X: np.asarray(X, dtype=np.float64))
    W0 = np.asarray(written(V0), dtype=np.float64)
    source = intersecting_pairs(W0, F_check) if source_pairs is None else np.asarray(source_pairs).reshape(-1, 2)
    near = _near(F_check, len(W0))
    checked: list = []

    def check(strength, label) -> Intersections:
        found = find_intersections(np.asarray(written(np.asarray(vertices_at(strength), dtype=np.float64))),
                                   F_check, source, near)
        checked.append((label, int(len(found.new_pairs()))))
        return found

    V_raw = np.asarray(vertices_at(s_max), dtype=np.float64)
    before = check(s_max, s_max)
    new_before = int(len(pairs_not_in(before.pairs, source)))

    where = before.summary(written(V_raw), F_check)

    def done(V, strength, mode, s, s_dirty, R=None) -> Backoff:
        return Backoff(V, strength, mode, s_max, float(s), s_dirty, before, new_before, _kept(V, V_raw, V0),
                       _full_share(strength, F, domain, s_max), R, checked, where)

    if before.new_count == 0:
        return done(V_raw, s_max, "clean", s_max, None)
    diagonal = float(np.linalg.norm(V0.max(axis=0) - V0.min(axis=0))) or 1.0
    seeds = [np.unique(F[before.faces(g)]) for g in before.new_groups()]
    if mirror is not None:
        seeds = [np.union1d(s, np.asarray(mirror)[s]) for s in seeds]
    moved = np.linalg.norm(V_raw - V0, axis=1)
    base = np.array([max(radius * diagonal, 2.0 * float(moved[s].max())) for s in seeds])
    for multiple in growth:
        R = base * multiple
        W, sites = _sites(V0, F, seeds, R)
        found = _search(check, W, sites, F, domain, s_max, tol, coarse)
        if found is not None:
            sigma, sigma_dirty = found
            strength = strength_field(W, sigma, F, domain, s_max)
            lowest = float(strength.min())
            k = int(np.argmin(sigma))
            return done(np.asarray(vertices_at(strength), dtype=np.float64), strength, "local", lowest,
                        float(s_max * sigma_dirty[k]), float(R.max()))
    line = backtrack(lambda s: vertices_at(s), F_check, V0, s_max=s_max, tol=tol, as_written=as_written,
                     coarse=coarse)
    checked.extend(line.checked)
    return done(np.asarray(vertices_at(line.s), dtype=np.float64), line.s, "global", line.s, line.s_dirty)


def _sites(V0, F, seeds, R):
    """Site weights (k,n) for the seeds (radii R (k,)), sites that share a face merged (with the
    largest radius of theirs); and each site's faces (bool (k,m))."""
    W = site_weights(V0, F, seeds, R)
    faces = (W[:, F] > 0).any(axis=2)  # (k, m): a face with a corner inside the site
    overlap = sp.csr_matrix(faces.astype(np.int64)) @ sp.csr_matrix(faces.astype(np.int64)).T
    count, label = connected_components(overlap > 0, directed=False)
    if count < len(seeds):
        merged = [np.concatenate([seeds[i] for i in np.flatnonzero(label == c)]) for c in range(count)]
        W = site_weights(V0, F, merged, [R[label == c].max() for c in range(count)])
        faces = (W[:, F] > 0).any(axis=2)
    return W, faces


def _dirty(found: Intersections, sites: np.ndarray) -> np.ndarray:
    """(k,) bool: the sites a new intersection of ``found`` touches; all of them for a stray one."""
    dirty = np.zeros(len(sites), dtype=bool)
    for g in found.new_groups():
        hit = sites[:, found.faces(g)].any(axis=1)
        dirty |= hit if hit.any() else True
    return dirty


def _search(check, W, sites, F, domain, s_max, tol, coarse):
    """σ per site (k,) whose mesh is checked clean, and the dirty σ above each; None if σ = 0 is not clean."""
    k = len(W)

    def probe(sigma, label):
        return _dirty(check(strength_field(W, sigma, F, domain, s_max), label), sites)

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
    if probe(lo, "local verify").any():
        return None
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
    return float((at_full[F].all(axis=1) if domain == "vertices" else at_full).mean())
