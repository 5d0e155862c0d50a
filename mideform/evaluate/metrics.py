"""Quality metrics of a deformed mesh: self-intersections, flipped/degenerate faces, distortion of
the map from a source with the same connectivity, Geometry in Style's area and volume ratios,
Chamfer distance, proportions.

Pure functions of (V, F) arrays; V (n,3) float, F (m,3) int.
"""
from __future__ import annotations

import igl
import numpy as np

from ..geometry.intersections import intersecting_pairs, pairs_not_in
from ..geometry.orientation import flipped_faces
from ..geometry.source_crossings import find_intersections, source_crossings

__all__ = ["metrics_report", "self_intersections", "face_orientation", "distortion", "chamfer", "sample_surface",
           "volume", "aspect_ratio", "chamfer_to_cube", "mesh_metrics", "geometry_in_style",
           "geometry_in_style_ratios", "pool_area_ratios", "pool_geometry_in_style", "signed_volume"]


def self_intersections(V, F, pairs=None) -> dict:
    """Intersecting pairs of faces (exact predicates, ``geometry.intersections.intersecting_pairs``).

    pairs : (k,2) int array, optional: those pairs, where already found.
    Returns {"pairs": int, "faces_involved": int, "face_ratio": faces involved / faces,
    "pairs_per_face": pairs / faces}.
    """
    IF = intersecting_pairs(V, F) if pairs is None else np.asarray(pairs).reshape(-1, 2)
    involved = len(np.unique(IF)) if len(IF) else 0
    return {"pairs": int(len(IF)), "faces_involved": int(involved),
            "face_ratio": involved / len(F), "pairs_per_face": len(IF) / len(F)}


def face_orientation(V, F, V_source=None, eps: float = 1e-12) -> dict:
    """Degenerate faces (area <= eps·bbox diagonal²) and, with a source, faces whose normal flipped."""
    V = np.asarray(V, dtype=np.float64)
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = 0.5 * np.linalg.norm(N, axis=1)
    diag2 = float(np.sum(np.ptp(V, axis=0) ** 2))
    out = {"degenerate_faces": int((area <= eps * diag2).sum())}
    if V_source is not None:
        out["flipped_faces"] = flipped_faces(V_source, V, F)
    return out


def _frames(V, F):
    """Per-face 2D edge matrices (m,2,2) in each face's own orthonormal frame."""
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    l1 = np.linalg.norm(e1, axis=1)
    u = e1 / np.maximum(l1, 1e-300)[:, None]
    n = np.cross(e1, e2)
    w = np.cross(n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None], u)
    return np.stack([np.stack([l1, np.zeros_like(l1)], 1), np.stack([(e2 * u).sum(1), (e2 * w).sum(1)], 1)], 2)


def distortion(V_source, V, F) -> dict:
    """Distortion of the piecewise-linear map source -> result (same connectivity).

    Per face: area ratio |f'| / |f| (after scaling the result to the source's total area) and
    conformal distortion σ₁/σ₂ ≥ 1 of the map's 2×2 Jacobian. Returns summary statistics.
    """
    S = np.asarray(V_source, dtype=np.float64)
    V = np.asarray(V, dtype=np.float64)
    A0 = 0.5 * igl.doublearea(S, F)
    A1 = 0.5 * igl.doublearea(V, F)
    ok = A0 > 1e-14 * A0.sum()
    ratio = (A1[ok] / A1.sum()) / (A0[ok] / A0.sum())
    E0, E1 = _frames(S, F)[ok], _frames(V, F)[ok]
    Jm = E1 @ np.linalg.inv(E0)
    sv = np.linalg.svd(Jm, compute_uv=False)
    conf = sv[:, 0] / np.maximum(sv[:, 1], 1e-300)

    def stats(x):
        return {"mean": float(np.mean(x)), "median": float(np.median(x)), "p95": float(np.percentile(x, 95)),
                "max": float(np.max(x)), "min": float(np.min(x))}

    return {"area_ratio": stats(ratio), "log_area_ratio_std": float(np.std(np.log(np.maximum(ratio, 1e-300)))),
            "conformal": stats(conf)}


def sample_surface(V, F, n: int, seed: int = 0) -> np.ndarray:
    """n points uniformly on the surface (area-weighted), (n,3); deterministic for a seed."""
    rng = np.random.default_rng(seed)
    V = np.asarray(V, dtype=np.float64)
    A = 0.5 * igl.doublearea(V, F)
    f = rng.choice(len(F), size=n, p=A / A.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    a, b, c = 1 - s, s * (1 - r2), s * r2
    return a[:, None] * V[F[f, 0]] + b[:, None] * V[F[f, 1]] + c[:, None] * V[F[f, 2]]


def chamfer(V_a, F_a, V_b, F_b, n: int = 5000, seed: int = 0) -> float:
    """Symmetric Chamfer distance: mean point-to-surface distance a→b plus b→a (surface samples)."""
    Pa = sample_surface(V_a, F_a, n, seed)
    Pb = sample_surface(V_b, F_b, n, seed + 1)
    da = igl.point_mesh_squared_distance(Pa, np.asarray(V_b, np.float64), np.asarray(F_b, np.int64))[0]
    db = igl.point_mesh_squared_distance(Pb, np.asarray(V_a, np.float64), np.asarray(F_a, np.int64))[0]
    return float(np.sqrt(da).mean() + np.sqrt(db).mean())


def volume(V, F) -> float:
    """Enclosed volume of a closed, consistently oriented mesh (divergence theorem)."""
    V = np.asarray(V, dtype=np.float64)
    return float(abs(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum()) / 6.0)


def aspect_ratio(V) -> float:
    """Height (y extent) over width (the larger of the x and z extents)."""
    ext = np.ptp(np.asarray(V, dtype=np.float64), axis=0)
    return float(ext[1] / max(ext[0], ext[2]))


def twist(V_source, V, bands: int = 8) -> float:
    """How far a deformation twists a mesh about its up (y) axis, in degrees from bottom to top.

    V_source, V : (n,3) positions of the same vertices before and after, y up, in one frame.
    The vertices are cut into ``bands`` slabs by their height in the source; in each slab the
    deformed horizontal offsets from the slab's centroid are compared with the source's and the
    best-fitting rotation angle taken (the least-squares 2-D rotation, which weights a vertex by its
    squared distance from the axis). The twist is the slope of those angles over the source's
    normalised height (0 at the bottom, 1 at the top), as an absolute angle: 0 for any stretch,
    translation or turn of the whole mesh, and k·180/π for a twist whose angle grows by k radians
    from bottom to top (``training.families`` twists its shapes by 1.6–2.6 rad, about 90–150°).
    """
    V0, V1 = np.asarray(V_source, dtype=np.float64), np.asarray(V, dtype=np.float64)
    if V0.shape != V1.shape:
        raise ValueError(f"twist needs the same vertices before and after, not {V0.shape} and {V1.shape}")
    t = (V0[:, 1] - V0[:, 1].min()) / max(np.ptp(V0[:, 1]), 1e-12)
    band = np.minimum((t * bands).astype(int), bands - 1)
    heights, angles = [], []
    for b in range(bands):
        sel = band == b
        if sel.sum() < 3:
            continue
        p = V0[sel][:, [0, 2]] - V0[sel][:, [0, 2]].mean(0)
        q = V1[sel][:, [0, 2]] - V1[sel][:, [0, 2]].mean(0)
        cross = (p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]).sum()
        angles.append(np.arctan2(cross, (p * q).sum()))
        heights.append(t[sel].mean())
    if len(angles) < 2:
        return 0.0
    angles = np.unwrap(np.array(angles))
    slope = np.polyfit(np.array(heights), angles, 1)[0]
    return float(abs(np.degrees(slope)))


def chamfer_to_cube(V, F, n: int = 5000, yaw_steps: int = 18) -> float:
    """Chamfer distance between the mesh scaled to unit volume and an axis-aligned unit cube centred
    on its surface centroid, minimised over rotations about y (0..90°): how cube-like a shape is,
    whatever its size and yaw (a sphere scores about 0.12, a cube about 0)."""
    from ..geometry.shapes import cube

    V = np.asarray(V, dtype=np.float64)
    V = V / volume(V, F) ** (1.0 / 3.0)  # size-free: a deformation that only grows is no closer
    C, CF = cube(3, size=1.0)
    centre = sample_surface(V, F, 20000).mean(0)
    best = np.inf
    for a in np.linspace(0, np.pi / 2, yaw_steps, endpoint=False):
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        best = min(best, chamfer(V, F, C @ R.T + centre, CF, n))
    return float(best)


def signed_volume(V, F) -> float:
    """Signed volume Σ_f v₁·(v₂×v₃)/6 of the tetrahedra from the origin to each face.

    V : (n,3) float array; F : (m,3) int array. The enclosed volume of a closed mesh whose faces
    turn counter-clockwise seen from outside, minus it when they turn the other way; for an open
    mesh it depends on where the origin is. No abs(), unlike ``volume``: as Geometry in Style's
    ``calc_mesh_volume_estimate``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    return float(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0)


def _bbox_diagonal(V) -> float:
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def geometry_in_style_ratios(V_source, V, F) -> dict:
    """Geometry in Style's (CVPR 2025) per-face area ratios and volume ratio of the map source -> result.

    The protocol of its ``scratch_geomstyle_quantitative_comparison.py`` (notes in the issue 44
    write-up): the source is centred on its bounding-box centre and scaled so that the box's
    longest side is 2; the result is centred on its vertex mean (all vertices, unweighted) and
    scaled by (source box diagonal / result box diagonal). Then per face the area ratio
    A_result(f) / A_source(f) (unsigned areas, no weighting, no log) and the ratio of signed
    volumes Σ v₁·(v₂×v₃)/6, result over source, each about its own origin as above.

    Differences from the original, which has no guards: faces whose source area is at most
    1e-14 of the source's total area (zero-area faces, for which the original gives inf or nan) are
    left out and counted; a source of signed volume |V| <= 1e-12 (in the normalised frame, box side
    2; the original raises ZeroDivisionError) gives volume_ratio None. The original loads float32,
    this computes in float64 (expect differences ~1e-6 relative).

    Parameters
    ----------
    V_source : (n,3) float array
        The mesh before deformation, as loaded (all vertices of the file: they move the box and mean).
    V : (n,3) float array
        The result, same vertex order.
    F : (m,3) int array
        Their faces (the same for both).

    Returns
    -------
    dict
        "area_ratios": (m',) float64 array, the per-face ratios of the kept faces (for pooling);
        "excluded_source_faces": m - m'; "volume_ratio": float or None; "source_volume",
        "result_volume": the signed volumes in the normalised frames; "scale": the factor the result
        was scaled by.
    """
    S = np.asarray(V_source, dtype=np.float64)
    R = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if S.shape != R.shape:
        raise ValueError(f"the source has {S.shape} vertices, the result {R.shape}: not the same mesh")
    lo, hi = S.min(axis=0), S.max(axis=0)
    extent = float((hi - lo).max())
    if not extent > 0:
        raise ValueError("the source's bounding box has zero size: no area or volume ratio")
    S = (S - (lo + hi) / 2) * (2.0 / extent)  # longest bbox side 2, about the bbox centre
    R = R - R.mean(axis=0)  # the vertex mean, not the bbox centre
    diag = _bbox_diagonal(R)
    if not diag > 0:
        raise ValueError("the result's bounding box has zero size (collapsed to a point): no area or volume ratio")
    scale = _bbox_diagonal(S) / diag
    R = R * scale
    A0 = 0.5 * igl.doublearea(S, F)
    A1 = 0.5 * igl.doublearea(R, F)
    ok = A0 > 1e-14 * A0.sum()
    vol0, vol1 = signed_volume(S, F), signed_volume(R, F)
    return {"area_ratios": A1[ok] / A0[ok], "excluded_source_faces": int((~ok).sum()),
            "volume_ratio": vol1 / vol0 if abs(vol0) > 1e-12 else None,
            "source_volume": vol0, "result_volume": vol1, "scale": float(scale)}


def geometry_in_style(V_source, V, F) -> dict:
    """Geometry in Style's area and volume ratios of one (source, result) pair, for JSON.

    ``geometry_in_style_ratios`` summarised: {"area_ratio_mean", "area_ratio_std" (population,
    ddof=0, over the kept faces), "faces" (kept), "excluded_source_faces", "volume_ratio" (None for
    a source of zero volume), "source_volume", "result_volume", "scale"}. The paper reports, over
    its test set, area ratio mean/std 0.827/0.360 for TextDeformer, 1.288/0.363 for MeshUp and
    1.080/0.233 for itself; ``pool_geometry_in_style`` pools rows as it does.
    """
    r = geometry_in_style_ratios(V_source, V, F)
    a = r.pop("area_ratios")
    return {"area_ratio_mean": float(np.mean(a)) if len(a) else None,
            "area_ratio_std": float(np.std(a)) if len(a) else None, "faces": int(len(a)), **r}


def pool_area_ratios(faces, means, stds) -> tuple[float, float]:
    """Mean and population std of the concatenated per-face ratios of several rows, from each row's
    face count, mean and std (ddof=0) alone.

    faces, means, stds : (k,) arrays, one entry per row. Exact (to float rounding): the pooled
    variance is Σ n_i (σ_i² + (μ_i − μ)²) / Σ n_i with μ = Σ n_i μ_i / Σ n_i, the same number as
    ``np.std(np.concatenate(rows))``, so a row with more faces weighs more, as in Geometry in Style's
    grand mean. Rows need not keep their arrays (a sweep's rows are JSON files).
    """
    n = np.asarray(faces, dtype=np.float64)
    m = np.asarray(means, dtype=np.float64)
    sd = np.asarray(stds, dtype=np.float64)
    if n.shape != m.shape or n.shape != sd.shape or n.ndim != 1:
        raise ValueError(f"faces, means, stds: one entry per row each, not {n.shape}, {m.shape}, {sd.shape}")
    if not len(n) or n.sum() <= 0:
        raise ValueError("no faces to pool")
    mean = float((n * m).sum() / n.sum())
    var = float((n * (sd ** 2 + (m - mean) ** 2)).sum() / n.sum())
    return mean, var ** 0.5


def pool_geometry_in_style(rows) -> dict:
    """Geometry in Style's statistics over several rows, pooled as its script pools them.

    rows : list of ``geometry_in_style`` dicts. Area ratio: mean and std (ddof=0) of all rows'
    per-face ratios together (``pool_area_ratios``). Volume ratio: mean and std (ddof=0) over the
    rows, one ratio each; rows whose source has zero volume (volume_ratio None) are left out and
    counted. Returns {"area_ratio_mean", "area_ratio_std", "faces", "volume_ratio_mean",
    "volume_ratio_std", "rows", "volume_rows"} (None where nothing is left to pool).
    """
    rows = [r for r in rows if r and r.get("faces")]
    out = {"area_ratio_mean": None, "area_ratio_std": None, "faces": 0, "volume_ratio_mean": None,
           "volume_ratio_std": None, "rows": len(rows), "volume_rows": 0}
    if rows:
        out["area_ratio_mean"], out["area_ratio_std"] = pool_area_ratios(
            [r["faces"] for r in rows], [r["area_ratio_mean"] for r in rows], [r["area_ratio_std"] for r in rows])
        out["faces"] = int(sum(r["faces"] for r in rows))
    vols = [r["volume_ratio"] for r in rows if r.get("volume_ratio") is not None]
    if vols:
        out.update(volume_ratio_mean=float(np.mean(vols)), volume_ratio_std=float(np.std(vols)), volume_rows=len(vols))
    return out


def mesh_metrics(V, F, V_source=None) -> dict:
    """Everything ``mideform metrics`` prints for one mesh (and its source, same connectivity).

    With a source also: "new_self_intersections" (pairs the source has not, as
    ``geometry.intersections.new_pairs``, and the new intersections: pairs not near a crossing
    pair of the source, as ``find_intersections``: what ``deform`` moves back), "distortion", "geometry_in_style",
    "chamfer_to_source".
    """
    pairs = intersecting_pairs(V, F)
    out = {"vertices": int(len(V)), "faces": int(len(F)), "self_intersections": self_intersections(V, F, pairs)}
    out.update(face_orientation(V, F, V_source))
    if V_source is not None:
        source_pairs = intersecting_pairs(V_source, F)
        new = pairs_not_in(pairs, source_pairs)
        found = find_intersections(V, F, source_crossings(V_source, F, source_pairs)).summary()
        out["new_self_intersections"] = {"pairs": int(len(new)),
                                         "faces_involved": int(len(np.unique(new))) if len(new) else 0,
                                         "intersections": found["count"], "intersection_pairs": found["pairs"],
                                         "moved_source_intersections": found["moved_source_intersections"],
                                         "moved_source_pairs": found["moved_pairs"]}
        out["distortion"] = distortion(V_source, V, F)
        out["geometry_in_style"] = geometry_in_style(V_source, V, F)
        out["chamfer_to_source"] = chamfer(V_source, F, V, F)
    return out


def metrics_report(mesh, source=None) -> dict:
    """The ``mideform metrics`` report: mesh_metrics of a file, with a source of the same connectivity."""
    from ..io import MeshError, load_mesh

    m = load_mesh(mesh)
    V_src = None
    if source is not None:
        s = load_mesh(source)
        if s.n_file_verts != m.n_file_verts or not np.array_equal(s.F_file, m.F_file):
            raise MeshError(f"{source}: not the same connectivity as {mesh} ({s.n_file_verts} vs {m.n_file_verts} "
                            "vertices or other faces); --source must be the mesh that was deformed")
        V_src = s.V_file
    out = {"path": str(mesh), **mesh_metrics(m.V_file, m.F_file, V_src)}
    if source is not None:
        out["source"] = str(source)
    return out
