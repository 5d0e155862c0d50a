"""Geometry in Style's published local step (``--normals-local-step gis``) against the minimiser.

    python benchmarks/gis_local_step.py [--meshes spot chair1] [--json benchmarks/results/gis_local_step.json]

Both are ``mideform.geometry.normals.NormalsSolver``'s, on the same spokes-and-rims cells, weights
(cot α + cot β, their units), Voronoi areas and normals. The energy the minimiser minimises is
E_i(R) = Σ w⁺_jk ‖R e_jk − e_jk‖² + λ a_i ‖R n_i − t_i‖² (weights clamped at 0); Geometry in
Style's step (``calc_rot_matrices_with_procrustes``) is the rotation factor of Σ w e eᵀ − λ a n tᵀ.

Rows, for each of the reference meshes in ``../shared/meshes`` (read, never shipped):
- random targets, each source normal tipped by 0.4 rad about a random axis, at λ 8: the median
  ratio of their step's energy to the minimiser's, and the median angle between the two rotations;
- the source's own normals as targets at λ 2, 8 and 32: how many vertices their step moves off
  the identity (angle > 1e-6 rad), and the largest angle. The minimiser is the identity at every λ.
And on the demo cube (``cube(3)``, 386 vertices) and ``icosphere(3)`` (642), with the source's own
normals as targets at λ 8, the vertices whose target gradient is not finite: their step
differentiated as their code differentiates it (through torch's SVD backward), and through
``special_procrustes``'s polar-factor backward, which mideform's ``gis`` step takes.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np
import torch

from mideform.geometry.normals import NormalsSolver, source_normals
from mideform.geometry.shapes import cube, icosphere
from mideform.io import load_mesh

SHARED = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def published_step(V, F, lam: float, targets: np.ndarray) -> np.ndarray:
    """(n,3,3) Geometry in Style's rotations for the targets (n,3): ``--normals-local-step gis``."""
    with torch.no_grad():
        return NormalsSolver(V, F, lam, local_step="gis").rotations(torch.from_numpy(targets)).numpy()


def energies(solver: NormalsSolver, R: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(n,) the minimiser's local energy of rotations R (n,3,3) for the targets (n,3)."""
    t = targets / np.linalg.norm(targets, axis=1, keepdims=True)
    e, w, own = solver.edges, np.maximum(solver.w, 0.0), solver.owner
    edge = np.zeros(solver.n_verts)
    np.add.at(edge, own, w * ((np.einsum("eab,eb->ea", R[own], e) - e) ** 2).sum(1))
    a_lam = np.linalg.norm(solver._an.numpy(), axis=1)
    return edge + a_lam * ((np.einsum("iab,ib->ia", R, solver.normals) - t) ** 2).sum(1)


def angle(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    c = (np.einsum("iab,iab->i", A, B) - 1) / 2
    return np.arccos(np.clip(c, -1, 1))


def tipped(normals: np.ndarray, rng, radians: float) -> np.ndarray:
    axis = rng.standard_normal(normals.shape)
    axis -= (axis * normals).sum(1, keepdims=True) * normals
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return np.cos(radians) * normals + np.sin(radians) * axis


def measure(name: str, seed: int = 0) -> dict:
    m = load_mesh(SHARED / f"{name}.obj")
    out = {"mesh": name, "vertices": int(len(m.V))}
    solver = NormalsSolver(m.V, m.F, lam=8.0, local_step="minimiser")
    t = tipped(source_normals(m.V, m.F), np.random.default_rng(seed), 0.4)
    with torch.no_grad():
        ours = solver.rotations(torch.from_numpy(t)).numpy()
    theirs = published_step(m.V, m.F, 8.0, t)
    E_ours, E_theirs = energies(solver, ours, t), energies(solver, theirs, t)
    ok = E_ours > 1e-12
    out["random_0.4_rad_lambda_8"] = {"median_energy_ratio": float(np.median(E_theirs[ok] / E_ours[ok])),
                                      "median_angle_deg": float(np.degrees(np.median(angle(ours, theirs))))}
    out["source_normals"] = {}
    for lam in (2.0, 8.0, 32.0):
        off = angle(published_step(m.V, m.F, lam, solver.normals), np.broadcast_to(np.eye(3), (len(m.V), 3, 3)))
        out["source_normals"][f"{lam:g}"] = {"moved_off_identity": int((off > 1e-6).sum()),
                                             "largest_angle_deg": float(np.degrees(off.max()))}
    return out


def published_step_torch(solver: NormalsSolver, targets: torch.Tensor) -> torch.Tensor:
    """Their step differentiated as their code is, through ``torch.linalg.svd``: their covariance
    C = −(Σ w e eᵀ − λ a n tᵀ) = U S Vᵀ, and R = U diag(−1, −1, det(U Vᵀ)) Vᵀ (``solver`` a gis one)."""
    t = torch.nn.functional.normalize(targets, dim=-1)
    U, _, Vh = torch.linalg.svd(-(solver._cov - solver._an[:, :, None] * t[:, None, :]))
    d = torch.sign(torch.linalg.det(U @ Vh))
    return U @ torch.diag_embed(torch.stack([-torch.ones_like(d), -torch.ones_like(d), d], -1)) @ Vh


def nan_gradients(V, F, lam: float = 8.0) -> dict:
    """Vertices whose target gradient is not finite at the source's own normals, both backwards."""
    solver = NormalsSolver(V, F, lam=lam, local_step="gis")
    w = torch.from_numpy(np.random.default_rng(0).standard_normal((len(V), 3, 3)))
    counts = {}
    for name, step in (("published_svd", lambda t: published_step_torch(solver, t)),
                       ("mideform_polar", solver.rotations)):
        t = torch.from_numpy(solver.normals.copy()).requires_grad_(True)
        (step(t) * w).sum().backward()
        counts[name] = int((~torch.isfinite(t.grad).all(dim=1)).sum())
    return {"vertices": int(len(V)), **counts}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--meshes", nargs="+", default=["spot", "chair1"])
    p.add_argument("--json", default=str(Path(__file__).resolve().parent / "results" / "gis_local_step.json"))
    a = p.parse_args(argv)
    if not SHARED.is_dir():
        print(f"gis_local_step: needs the reference meshes in {SHARED}", file=sys.stderr)
        return 1
    rows = [measure(name) for name in a.meshes]
    nan = {"cube(3)": nan_gradients(*cube(3)), "icosphere(3)": nan_gradients(*icosphere(3))}
    result = {"benchmark": "gis_local_step", "command": "python benchmarks/gis_local_step.py " +
              shlex.join(argv or sys.argv[1:]), "rows": rows, "nan_gradients_lambda_8": nan}
    print(json.dumps(result, indent=2))
    Path(a.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
