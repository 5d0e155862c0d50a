"""Vertex selections a user gives by file or box: ``--region`` and ``--anchors``.

A selection is a file of vertex indices (text with one 0-based index per line, or ``.npy``), in
the input file's vertex order, a ``.npy`` boolean mask with one entry per vertex of the file (as
RADmesh saves its selections), or ``box:xmin,ymin,zmin,xmax,ymax,zmax`` in the input's own
coordinates. ``select_vertices`` turns one into an (n,) bool mask over a ``LoadedMesh``'s kept
vertices; ``region_constraint`` turns a region into the vertices held fixed. Bad input raises
``SelectionError`` with one line.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["SelectionError", "select_vertices", "region_constraint"]


class SelectionError(ValueError):
    """A vertex selection that cannot be used: one line saying what is wrong and what to do."""


def _read_indices(path: Path, flag: str, n_file: int) -> np.ndarray:
    if not path.is_file():
        raise SelectionError(f"{flag} {path}: no such file; give a vertex index file (.txt or .npy) "
                             "or box:xmin,ymin,zmin,xmax,ymax,zmax")
    try:
        if path.suffix.lower() == ".npy":
            idx = np.load(path, allow_pickle=False)
        else:
            lines = [ln.split("#")[0].strip() for ln in path.read_text().splitlines()]
            idx = np.array([int(ln) for ln in lines if ln], dtype=np.int64)
    except (ValueError, UnicodeDecodeError, OSError):
        raise SelectionError(f"{flag} {path}: not a list of vertex indices (one integer per line, or an "
                             ".npy integer array)") from None
    idx = np.asarray(idx).reshape(-1)
    if idx.dtype == bool:  # a mask, one entry per vertex of the file (RADmesh saves its selections so)
        if idx.size != n_file:
            raise SelectionError(f"{flag} {path}: a boolean mask of {idx.size} entries; the mesh has {n_file} vertices "
                                 "(give one entry per vertex of the file, or vertex indices)")
        return np.flatnonzero(idx)
    if idx.size and not (np.issubdtype(idx.dtype, np.integer) or np.all(np.mod(idx, 1) == 0)):
        raise SelectionError(f"{flag} {path}: vertex indices must be integers")
    return idx.astype(np.int64)


def _parse_box(spec: str, flag: str) -> np.ndarray:
    try:
        box = np.array([float(t) for t in spec[len("box:"):].split(",")], dtype=np.float64)
    except ValueError:
        box = np.zeros(0)
    if box.shape != (6,) or not np.isfinite(box).all():
        raise SelectionError(f"{flag} {spec}: expected box:xmin,ymin,zmin,xmax,ymax,zmax (six numbers)")
    if (box[:3] > box[3:]).any():
        raise SelectionError(f"{flag} {spec}: each min must be <= its max")
    return box


def select_vertices(spec: str, loaded, flag: str = "--region") -> np.ndarray:
    """The vertices ``spec`` selects: (n,) bool over ``loaded.V`` (the kept vertices).

    spec : an index file (indices into the file's vertices, 0-based) or ``box:…`` in the input's
    coordinates; loaded : the ``LoadedMesh``; flag : the option's name, for messages. Indices of
    vertices no face uses select nothing (they never move).
    """
    n_file = int(loaded.n_file_verts)
    if spec.startswith("box:"):
        box = _parse_box(spec, flag)
        return np.all((loaded.V >= box[:3]) & (loaded.V <= box[3:]), axis=1)
    idx = _read_indices(Path(spec), flag, n_file)
    bad = idx[(idx < 0) | (idx >= n_file)]
    if bad.size:
        raise SelectionError(f"{flag} {spec}: vertex index {int(bad[0])} is out of range; the mesh has "
                             f"{n_file} vertices (0..{n_file - 1})")
    in_file = np.zeros(n_file, bool)
    in_file[idx] = True
    return in_file[loaded.vertex_map]


def region_constraint(F: np.ndarray, inside: np.ndarray, spec: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Which vertices a region leaves fixed, and which faces it frees.

    F : (m,3) int; inside : (n,) bool, the selected vertices. A face is free when its three
    vertices are selected; every vertex of a face that is not free stays where it is, so the
    outside does not move and the seam stays connected. Returns (fixed (n,) bool, free (m,) bool).
    """
    F = np.asarray(F, dtype=np.int64)
    free = inside[F].all(axis=1)
    if not free.any():
        raise SelectionError(f"--region {spec}: no face has all three vertices inside the region; "
                             "select a larger part of the mesh")
    fixed = np.ones(len(inside), bool)
    fixed[F[free].ravel()] = False
    fixed[F[~free].ravel()] = True
    return fixed, free
