"""Procedural meshes, so the demo and the tests need no files.

All return (V, F): V (n,3) float64 centred at the origin, F (m,3) int64, outward-facing
counter-clockwise triangles. The attributed shape families the bundled encoder is trained on are
in ``training/families.py``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["icosphere", "cube", "SHAPES", "make_shape"]


def _icosahedron():
    t = (1.0 + 5 ** 0.5) / 2.0
    V = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    F = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    return V / np.linalg.norm(V, axis=1, keepdims=True), F


def _subdivide(V, F):
    """One loop-free 1→4 split: each edge gets one shared midpoint vertex."""
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(edges, axis=0, return_inverse=True)
    mids = len(V) + inv.reshape(3, -1).T  # (m,3): midpoint of edge (0,1), (1,2), (2,0)
    V = np.vstack([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
    a, b, c = F.T
    ab, bc, ca = mids.T
    F = np.concatenate([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])
    return V, F


def icosphere(subdivisions: int = 3, radius: float = 1.0):
    """Geodesic sphere: 10·4^s + 2 vertices, 20·4^s faces (s=3: 642 / 1280; s=4: 2562 / 5120)."""
    V, F = _icosahedron()
    for _ in range(subdivisions):
        V, F = _subdivide(V, F)
        V /= np.linalg.norm(V, axis=1, keepdims=True)
    return V * radius, F.astype(np.int64)


def cube(subdivisions: int = 3, size: float = 2.0):
    """Axis-aligned cube of side ``size`` with flat faces: each face a (2^s)×(2^s) grid of quads.

    s=3: 386 vertices, 768 faces.
    """
    n = 2 ** subdivisions
    t = np.linspace(-1.0, 1.0, n + 1)
    uu, vv = np.meshgrid(t, t, indexing="ij")
    quads = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = quads[:-1, :-1].ravel(), quads[1:, :-1].ravel(), quads[1:, 1:].ravel(), quads[:-1, 1:].ravel()
    grid_F = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])
    Vs, Fs = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            P = np.zeros(((n + 1) ** 2, 3))
            P[:, axis] = sign
            P[:, (axis + 1) % 3] = uu.ravel()
            P[:, (axis + 2) % 3] = vv.ravel()
            f = grid_F if sign > 0 else grid_F[:, ::-1]  # outward counter-clockwise
            Fs.append(f + sum(len(v) for v in Vs))
            Vs.append(P)
    V, F = np.concatenate(Vs), np.concatenate(Fs)
    # merge the copies of vertices along the cube's edges
    V_unique, inverse = np.unique(np.round(V, 12), axis=0, return_inverse=True)
    return V_unique * (size / 2.0), inverse.reshape(-1)[F].astype(np.int64)


SHAPES = {"sphere": icosphere, "cube": cube}


def make_shape(name: str, subdivisions: int = 3):
    """A procedural mesh by name (see ``SHAPES``); ValueError naming the valid ones otherwise."""
    if name not in SHAPES:
        raise ValueError(f"unknown shape {name!r}; choose one of: {', '.join(sorted(SHAPES))}")
    return SHAPES[name](subdivisions)
