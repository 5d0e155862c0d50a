"""Geometry in Style's saved deformations applied: ``mideform apply FILE.npz --out MESH``.

Their runs save the optimised quantity with its source mesh in one ``.npz``: ``verts`` (n,3),
``faces`` (m,3), the quantity (``verts_normals`` (n,3), the target normals, not of unit length),
and the run's settings as a JSON string, ``deform_by_csd_cfg``. Their ``apply_saved_deform_qty_npz.py``
applies it as this module does:

1. the source is moved into their frame, twice: v ← (v − c)·s, c the box centre, s = 2 / its
   longest side (a box of side 2 about the origin);
2. the targets are normalised (``local_step_procrustes.normalize_target_normals``), the rotations
   are one local step at λ (``local_step_procrustes.lamb``), and one ARAP solve
   (``arap_energy_type`` ``spokes_and_rims_mine``) gives x;
3. x is re-centred on its vertex mean and scaled to the source's box diagonal (their
   ``recenter_rescale``): x ← (x − mean x)·|diag v| / |diag x|.

The mesh is written in that frame, so it can be compared with theirs directly; at strength s the
rotations are R_i^s (s = 0: the source re-centred on its vertex mean), and each strength passes the
same self-intersection check as ``apply`` of a run. Their solve pins vertex 0 (``pin_first_vertex``,
true unless the file says otherwise); mideform pins one vertex per part and keeps the parts
together, which is the same mesh after step 3 for a one-part mesh.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..config import ConfigError
from ..geometry.normals import LOCAL_STEPS, NormalsSolver
from ..geometry.intersections import intersecting_pairs
from ..geometry.strength_domain import PER_VERTEX
from ..geometry.backoff import back_off
from ..io import mesh_from_arrays, write_obj, write_ply

__all__ = ["SavedDeformation", "read_saved_deformation", "apply_saved_deformation", "their_frame"]

OTHER_QUANTITIES = ("faces_jacobians", "faces_3x2rotations", "verts_3x2rotations", "faces_normals_offset")
ENERGY = "spokes_and_rims_mine"
WRITERS = {".obj": write_obj, ".ply": write_ply}


@dataclass(frozen=True)
class SavedDeformation:
    """A saved deformation: V (n,3) float64 in their frame, F (m,3) int64, targets (n,3) float64 as
    saved, lam (their units), normalise (the targets before the local step), pin_first_vertex."""

    V: np.ndarray
    F: np.ndarray
    targets: np.ndarray
    lam: float
    normalise: bool
    pin_first_vertex: bool


def their_frame(V) -> np.ndarray:
    """(n,3) float64: V moved into a box of side 2 about the origin, as their apply path does (twice)."""
    V = np.asarray(V, dtype=np.float64)
    for _ in range(2):
        side = float((V.max(axis=0) - V.min(axis=0)).max())
        V = (V - 0.5 * (V.min(axis=0) + V.max(axis=0))) * (2.0 / side if side > 0 else 1.0)
    return V


def read_saved_deformation(path) -> SavedDeformation:
    """The saved deformation in ``path`` (.npz); ConfigError in one line for anything else."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            other = [k for k in OTHER_QUANTITIES if k in keys]
            if other:
                raise ConfigError(f"{path}: holds {other[0]}; mideform applies only a saved verts_normals deformation")
            missing = [k for k in ("verts", "faces", "verts_normals", "deform_by_csd_cfg") if k not in keys]
            if missing:
                raise ConfigError(f"{path}: no {', '.join(missing)}; not a Geometry in Style saved deformation")
            V, F, T = (np.asarray(z[k]) for k in ("verts", "faces", "verts_normals"))
            cfg = json.loads(str(z["deform_by_csd_cfg"]))
    except ConfigError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise ConfigError(f"{path}: unreadable as a saved deformation ({type(err).__name__}: {str(err).strip() or 'truncated'})") from None
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or T.shape != V.shape or len(F) == 0:
        raise ConfigError(f"{path}: verts {V.shape}, faces {F.shape}, verts_normals {T.shape}; expected (n,3), (m,3), (n,3)")
    if not (np.issubdtype(F.dtype, np.integer) and F.min() >= 0 and F.max() < len(V)):
        raise ConfigError(f"{path}: faces index outside the {len(V)} vertices")
    if not (np.isfinite(V).all() and np.isfinite(T).all()):
        raise ConfigError(f"{path}: verts or verts_normals hold NaN or infinity")
    if not isinstance(cfg, dict):
        raise ConfigError(f"{path}: deform_by_csd_cfg is not a JSON object")
    method, energy = cfg.get("solve_method", "arap"), cfg.get("arap_energy_type", ENERGY)
    if method != "arap" or energy != ENERGY:
        raise ConfigError(f"{path}: solved by {method} with {energy}; mideform applies only arap with {ENERGY}")
    step = cfg.get("local_step_procrustes") or {}
    lam = step.get("lamb")
    if not isinstance(lam, (int, float)) or not np.isfinite(lam) or lam < 0:
        raise ConfigError(f"{path}: local_step_procrustes.lamb is {lam!r}; expected a number >= 0")
    # their apply path keeps its default, true, unless the file sets a truthy value (`if v := cfg.get(…)`)
    return SavedDeformation(their_frame(V), F.astype(np.int64), T.astype(np.float64), float(lam),
                            bool(step.get("normalize_target_normals", True)), True)


def _recenter_rescale(X: np.ndarray, diagonal: float) -> np.ndarray:
    return (X - X.mean(axis=0)) * (diagonal / float(np.linalg.norm(X.max(axis=0) - X.min(axis=0))))


def apply_saved_deformation(path, strengths, out, *, lam: float | None = None, local_step: str = "gis",
                            allow_intersections: bool = False) -> dict:
    """Write the saved deformation in ``path`` at each strength (list of floats) to ``out`` (.obj or
    .ply; several strengths: ``<stem>_s<value><suffix>`` beside it), in their frame (module docstring).

    lam : λ to solve at (None: the file's); local_step : "gis" (theirs) or "minimiser".
    Returns {"parameterization", "outputs", "strengths", "written", "intersections", "solve_s"}, as
    ``apply_run`` does.
    """
    import time

    from .apply import _signed, strength_paths

    out = Path(out)
    if out.suffix.lower() not in WRITERS:
        raise ConfigError(f"--out {out}: give a file name ending in {' or '.join(WRITERS)}")
    if local_step not in LOCAL_STEPS:
        raise ConfigError(f"--normals-local-step {local_step}: choose one of {', '.join(LOCAL_STEPS)}")
    saved = read_saved_deformation(path)
    if lam is not None and not (np.isfinite(lam) and lam >= 0):
        raise ConfigError(f"--lambda {lam}: give a finite weight >= 0 (the file's own: {saved.lam:g})")
    lam = saved.lam if lam is None else float(lam)
    mesh_from_arrays(saved.V, saved.F, str(path))  # the mesh checks of any input
    solver = NormalsSolver(saved.V, saved.F, lam, local_step=local_step)
    targets = torch.from_numpy(saved.targets)
    with torch.no_grad():
        R = solver.rotations(targets, normalise=saved.normalise)
    rotvec = _rotvecs(R.numpy())
    diagonal = float(np.linalg.norm(saved.V.max(axis=0) - saved.V.min(axis=0)))
    V_source = _recenter_rescale(saved.V, diagonal)

    def vertices_at(s):
        s = np.asarray(s, dtype=np.float64)
        if not s.any():
            return V_source.copy()
        turn = R if (s == 1.0).all() else torch.from_numpy(_rotations(rotvec * (s[:, None] if s.ndim else s)))
        with torch.no_grad():
            X = solver.vertices_from_rotations(turn)
        return _recenter_rescale(X.numpy(), diagonal)

    paths, times, written, records = strength_paths(out, strengths), [], [], []
    source_pairs = intersecting_pairs(V_source, saved.F)
    out.parent.mkdir(parents=True, exist_ok=True)
    for s, target in zip(strengths, paths):
        t0 = time.perf_counter()
        V = vertices_at(s)
        times.append(time.perf_counter() - t0)
        record = None
        if s != 0.0:
            sign = 1.0 if s > 0 else -1.0
            found = back_off(lambda u: vertices_at(sign * np.asarray(u)), saved.F, V_source, PER_VERTEX, s_max=abs(s),
                             source_pairs=source_pairs, allow=allow_intersections)
            V, record = found.V, _signed(found.summary(), sign)
            s = record["s"]
        written.append(s)
        records.append(record)
        WRITERS[target.suffix.lower()](target, V, saved.F)
    return {"parameterization": {"kind": "normals", "lambda": lam, "lambda_units": "cot", "local_step": local_step,
                                 "centring": "their recenter_rescale", "source": str(path)},
            "outputs": [str(p) for p in paths], "strengths": list(strengths), "written": written,
            "intersections": records, "solve_s": times, "strip": None}


def _rotvecs(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def _rotations(rotvec: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()
