"""Writing a remeshed result in its input's own format: new triangles, the input's UVs and materials.

A remeshed result no longer has the input's connectivity, so ``obj_template`` and ``gltf_write``
(new positions in the input's own text or buffers) cannot carry it. ``write_remeshed_mesh`` writes
the new triangles and carries what lives on the source surface through each new vertex's point on
it: a source face and barycentric coordinates. It checks its arguments, makes the transfer below and
writes OBJ and PLY itself; a glTF document is ``remeshed_gltf``'s.

Transfer. A new face takes its attributes from one source face P: its kept face, else its parent,
else the face of its first corner's point. A corner at p = Σ_j b_j s_j on source face (s_0, s_1, s_2)
gets coordinates β on P = (a_0, a_1, a_2): b moved onto P's corners where every s_j with b_j ≠ 0 is
one of them (exact), else the least-squares solution of p ≈ Σ_i β_i a_i, Σ β_i = 1, in P's plane (not
clamped: a point just across P's edge continues P's map, across a UV seam too). Its value is
Σ_i β_i x_i of P's per-corner values x_i (OBJ ``vt``, glTF TEXCOORD_n and COLOR_n); where β is
one-hot (a kept face, a corner at one of P's vertices) P's own value is taken, not computed: the same
``vt`` line or float32 value. So a seam vertex takes its face's side, and outside a remeshed region
UVs are the source's exactly.

What each input gets:
- OBJ with ``vt`` or materials: its ``mtllib`` lines verbatim (``run.outputs.copy_materials`` copies
  the files), ``v`` at 17 digits, the source ``vt`` lines one-hot corners use (verbatim) and one ``vt``
  per other distinct UV (u v, shortest exact text), ``usemtl`` by P, and one area-weighted ``vn`` per
  vertex where the input had normals. Faces in ``F``'s order, those without material first where the
  input mixes both. Dropped: groups, objects, smoothing groups, colours after x y z, a ``vt``'s w,
  hard edges; a source face with a missing or out-of-range ``vt`` index has no UVs.
- PLY with per-vertex properties beyond x y z: a plain OBJ at ``path`` and ``path.with_suffix(".ply")``
  with each property Σ_j b_j x_j at the source point (integers rounded and clipped to their type,
  normals recomputed by ``writers.write_ply_like``).
- glTF to a ``.glb``/``.gltf`` path: a new document (``remeshed_gltf.write_remeshed_gltf``), one
  mesh, a primitive per (material, attribute set) of the faces' P, with POSITION, NORMAL and P's
  TEXCOORD_n and COLOR_n; the input's materials, textures and images (that module says what is not
  carried).
- Anything else (OFF, arrays, glTF to another extension): a plain OBJ (``writers.write_obj``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_write_bytes
from .errors import MeshError, as_faces
from .gltf_format import GLTF_EXTENSIONS
from .gltf_write import normal_sums
from .obj_template import obj_index
from .ply import ply_vertex_properties
from .remeshed_gltf import write_remeshed_gltf
from .writers import write_obj, write_ply_like

__all__ = ["write_remeshed_mesh"]


def write_remeshed_mesh(path, loaded, V, F, face, bary, parent, kept=None) -> None:
    """Write a remeshed result to ``path`` in its input's own format, UVs and materials carried (see top).

    Parameters
    ----------
    path : str or Path
        The result; for a glTF input ``.glb`` or ``.gltf`` (a ``.gltf`` gets ``<stem>.bin`` beside it),
        else an OBJ. Every write is atomic.
    loaded : LoadedMesh
        The input, as ``load_mesh`` read it.
    V : (n',3) float array
        New positions, in the input's frame.
    F : (m',3) int array
        New triangles, indexing ``V``.
    face : (n',) int array
        Each new vertex's source face, an index into ``loaded.F`` (= ``loaded.F_file``, same order).
    bary : (n',3) float array
        Its barycentric coordinates on that face (rows sum to 1).
    parent : (m',) int array
        Each new face's source face, or -1 (then its first corner's ``face``).
    kept : (m',) int array or None
        For a new face that is a source face unchanged, that face's index, else -1: its corners keep
        the file's own attributes (the same ``vt`` lines, the same UV values, the same material).

    Raises
    ------
    MeshError
        An argument of the wrong shape, or an index out of range (one line naming it).
    """
    path = Path(path)
    V, F, face, bary, parent, kept = _checked(loaded, V, F, face, bary, parent, kept)
    source = loaded.path
    if loaded.gltf is not None and path.suffix.lower() in GLTF_EXTENSIONS:
        P, beta, pick = _corner_weights(loaded, F, face, bary, parent, kept)
        write_remeshed_gltf(path, loaded.gltf, V, F, N=_unit_normals(V, F), P=P, beta=beta, pick=pick)
        return
    if source.suffix.lower() == ".obj" and source.is_file():
        obj = _ObjCorners(source, loaded.F_file)
        if obj.vt_lines or obj.names:
            _write_obj(path, obj, V, F, *_corner_weights(loaded, F, face, bary, parent, kept))
            return
    write_obj(path, V, F)
    if source.suffix.lower() == ".ply" and source.is_file():
        properties = ply_vertex_properties(source)
        if properties:
            write_ply_like(path.with_suffix(".ply"), V, F, _interpolated(properties, loaded.F_file[face], bary))


def _checked(loaded, V, F, face, bary, parent, kept):
    """The arguments as checked arrays, or the MeshError for the first one that is wrong."""
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(f"V has shape {V.shape}, expected (n,3): one new position per row")
    if not np.isfinite(V).all():
        raise MeshError("V has NaN/Inf positions: refusing to write a broken mesh")
    F = as_faces(F, len(V))
    if len(F) == 0:
        raise MeshError("F has no faces: a remeshed result needs its triangles")
    n, m, n_source = len(V), len(F), len(loaded.F_file)
    face = _indices(face, (n,), "face", "one source face per new vertex", 0, n_source)
    bary = np.asarray(bary, dtype=np.float64)
    if bary.shape != (n, 3):
        raise MeshError(f"bary has shape {bary.shape}, expected ({n}, 3): barycentric coordinates per new vertex")
    if not np.isfinite(bary).all() or np.abs(bary.sum(axis=1) - 1.0).max(initial=0.0) > 1e-6:
        raise MeshError("bary has rows with NaN/Inf or not summing to 1: give barycentric coordinates")
    parent = _indices(parent, (m,), "parent", "one source face (or -1) per new face", -1, n_source)
    if kept is not None:
        kept = _indices(kept, (m,), "kept", "one source face (or -1) per new face", -1, n_source)
    return V, F, face, bary, parent, kept


def _indices(x, shape, name: str, what: str, low: int, high: int) -> np.ndarray:
    x = np.asarray(x)
    if x.shape != shape or (x.size and x.dtype.kind not in "iu"):
        raise MeshError(f"{name} has shape {x.shape} and dtype {x.dtype}, expected {shape} integers: {what}")
    x = x.astype(np.int64)
    if x.size and (x.min() < low or x.max() >= high):
        raise MeshError(f"{name} has values outside [{low}, {high}): give indices into the source's faces")
    return x


def _corner_weights(loaded, F, face, bary, parent, kept):
    """Each new face's source face P (m',), its corners' coordinates on P, β (m',3,3) (see top), and
    which of P's corners a corner's β is exactly (one-hot), else -1 (m',3)."""
    Vs, Fs = loaded.V_file, loaded.F_file
    P = np.where(parent >= 0, parent, face[F[:, 0]])
    if kept is not None:
        P = np.where(kept >= 0, kept, P)
    b, S, A = bary[F], Fs[face[F]], Fs[P]  # (m',3,3): a corner's coordinates, its face's vertices; P's vertices
    match = S[:, :, :, None] == A[:, None, None, :]  # (m', corner, j, i): s_j is a_i
    match &= np.cumsum(match, axis=-1) == 1  # a face that repeats a vertex: its first corner
    beta = np.einsum("mcj,mcji->mci", b, match.astype(np.float64))
    off = ~((b == 0) | match.any(axis=-1)).all(axis=-1)  # (m',3): a point not on P's vertices' span
    if off.any():
        p = np.einsum("kj,kjd->kd", b[off], Vs[S[off]])
        beta[off] = _barycentric(p, Vs[np.broadcast_to(A[:, None, :], S.shape)[off]])
    one_hot = (beta.max(axis=-1) == 1.0) & ((beta == 0.0).sum(axis=-1) == 2)
    return P, beta, np.where(one_hot, beta.argmax(axis=-1), -1)


def _barycentric(p: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(k,3) coordinates of points p (k,3) in the planes of triangles T (k,3,3), by least squares;
    a degenerate triangle gives its corner nearest to the point."""
    e1, e2, w = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0], p - T[:, 0]
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    det = d11 * d22 - d12 * d12
    ok = det > 1e-12 * d11 * d22
    safe = np.where(ok, det, 1.0)
    u = (d22 * (w * e1).sum(1) - d12 * (w * e2).sum(1)) / safe
    v = (d11 * (w * e2).sum(1) - d12 * (w * e1).sum(1)) / safe
    out = np.column_stack([1.0 - u - v, u, v])
    nearest = np.argmin(((T - p[:, None, :]) ** 2).sum(-1), axis=1)
    out[~ok] = np.eye(3)[nearest[~ok]]
    return out


def _unit_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n,3) area-weighted vertex normals; +z where a vertex has no area around it."""
    N = normal_sums(V, F)
    length = np.linalg.norm(N, axis=1, keepdims=True)
    return np.where(length > 0, N / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])


class _ObjCorners:
    """What an OBJ's faces carry, per triangle of ``F_file`` (its polygons fanned (0, j, j+1) from the
    first corner, as libigl reads them): ``vt`` (m,3) source ``vt`` index per corner (-1: none; a face
    has all three or none), ``material`` (m,) index into ``names`` (-1: none), the ``vt`` lines verbatim
    and their (u, v) values, the ``mtllib`` lines, and whether the file has ``vn`` lines."""

    def __init__(self, path: Path, F_file: np.ndarray):
        self.mtllib, self.vt_lines, self.names, self.has_vn = [], [], [], False
        uv, vt, material, corners = [], [], [], []
        current, n_v = -1, 0
        for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                n_v += 1
            elif parts[0] == "vn":
                self.has_vn = True
            elif parts[0] == "vt":
                try:
                    uv.append([float(t) for t in (parts[1:3] + ["0"])[:2]])
                except (ValueError, IndexError):
                    raise MeshError(f"{path}: line {lineno}: a vt needs numbers u [v]: fix the line") from None
                self.vt_lines.append(line.rstrip("\r\n"))
            elif parts[0] == "mtllib":
                self.mtllib.append(line.strip())
            elif parts[0] == "usemtl":
                name = line.split(maxsplit=1)[1].strip() if len(parts) > 1 else ""
                if name not in self.names:
                    self.names.append(name)
                current = self.names.index(name)
            elif parts[0] == "f" and len(parts) >= 4:
                fields = [c.split("/") for c in parts[1:]]
                v = [obj_index(f[0], n_v) for f in fields]
                t = [obj_index(f[1], len(uv)) if len(f) > 1 else None for f in fields]
                if any(i is None or not 0 <= i < len(uv) for i in t):
                    t = [-1] * len(t)
                for j in range(1, len(fields) - 1):
                    corners.append((v[0], v[j], v[j + 1]))
                    vt.append((t[0], t[j], t[j + 1]))
                    material.append(current)
        if len(corners) != len(F_file) or (len(corners) and (np.array(corners) != F_file).any()):
            raise MeshError(f"{path}: its faces no longer match the mesh that was read (was it changed since?): "
                            "rerun on the file as it is now")
        self.uv = np.array(uv, dtype=np.float64).reshape(-1, 2)
        self.vt = np.array(vt, dtype=np.int64).reshape(-1, 3)
        self.material = np.array(material, dtype=np.int64)


def _write_obj(path: Path, obj: _ObjCorners, V, F, P, beta, pick) -> None:
    """The OBJ of new triangles F on V with UVs and materials from their parent faces P (see top)."""
    corner_vt = obj.vt[P]  # (m',3): P's vt at P's corners
    has_uv = np.broadcast_to((corner_vt >= 0).all(axis=1)[:, None], F.shape)
    use_source = (pick >= 0) & has_uv
    source_vt = np.take_along_axis(corner_vt, np.maximum(pick, 0), axis=1)
    table = obj.uv if len(obj.uv) else np.zeros((1, 2))  # materials but no vt: every corner without UV
    uv = np.einsum("mci,mid->mcd", beta, table[np.maximum(corner_vt, 0)])
    used = np.unique(source_vt[use_source])
    new_uv, new_index = np.unique(uv[has_uv & ~use_source], axis=0, return_inverse=True)
    out_vt = np.zeros(F.shape, dtype=np.int64)  # 1-based vt per corner, 0 for none
    out_vt[use_source] = np.searchsorted(used, source_vt[use_source]) + 1
    out_vt[has_uv & ~use_source] = len(used) + np.asarray(new_index).ravel() + 1
    lines = [f"{line}\n" for line in obj.mtllib]
    lines += ["v " + " ".join(f"{x:.17g}" for x in row) + "\n" for row in V]
    lines += [obj.vt_lines[i] + "\n" for i in used]
    lines += [f"vt {float(u)!r} {float(v)!r}\n" for u, v in new_uv]  # shortest exact text
    if obj.has_vn:
        lines += ["vn " + " ".join(f"{x:.9g}" for x in row) + "\n" for row in _unit_normals(V, F)]
    material = obj.material[P]
    current = -1
    for f in np.argsort(material >= 0, kind="stable"):  # faces without material before any usemtl
        if material[f] != current:
            current = int(material[f])
            lines.append(f"usemtl {obj.names[current]}\n")
        corners = []
        for v, t in zip(F[f] + 1, out_vt[f]):
            corners.append(f"{v}/{t or ''}/{v}" if obj.has_vn else (f"{v}/{t}" if t else f"{v}"))
        lines.append("f " + " ".join(corners) + "\n")
    atomic_write_bytes(path, "".join(lines).encode())


def _interpolated(properties: dict, corners: np.ndarray, bary: np.ndarray) -> dict:
    """{name: (n',) Σ_j b_j x_j of the file's per-vertex values x at the corners (n',3) of each new
    vertex's source face}, in each property's own type (integers rounded and clipped to it)."""
    out = {}
    for name, values in properties.items():
        x = values[corners].astype(np.float64)
        y = np.where(bary != 0, bary * x, 0.0).sum(axis=1)  # a weight of 0 ignores its corner, Inf included
        if values.dtype.kind in "iu":
            info = np.iinfo(values.dtype)
            y = np.clip(np.round(y), info.min, info.max)
        out[name] = y.astype(values.dtype)
    return out
