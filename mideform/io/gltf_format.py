"""What the glTF reader (``gltf_read``) and writer (``gltf_write``) share: the format's constants,
the ``GltfSource`` a file is read into, its ``Block`` records and the point transform.

Both sides import from here and from nothing else of the glTF code, so there is no import cycle;
``mideform.io.gltf`` is the public face that re-exports the reader and writer (and says what is read,
written and refused).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["GLTF_EXTENSIONS", "COMPONENT", "NORMALIZED_MAX", "WIDTH", "FLOAT", "TRIANGLES", "STRIP", "FAN",
           "NOT_TRIANGLES", "COMPRESSION", "GLB_MAGIC", "GLB_JSON", "GLB_BIN", "REEXPORT", "Block", "GltfSource",
           "transform"]

GLTF_EXTENSIONS = (".glb", ".gltf")

COMPONENT = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}  # componentType -> dtype
NORMALIZED_MAX = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}  # a normalised integer's 1.0
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}  # values per element
FLOAT = 5126
TRIANGLES, STRIP, FAN = 4, 5, 6  # the primitive modes read as triangles
NOT_TRIANGLES = {0: "points", 1: "lines", 2: "a line loop", 3: "a line strip"}
COMPRESSION = {"KHR_draco_mesh_compression": "Draco", "EXT_meshopt_compression": "meshopt",
               "KHR_meshopt_compression": "meshopt"}
GLB_MAGIC, GLB_JSON, GLB_BIN = b"glTF", 0x4E4F534A, 0x004E4942
REEXPORT = "re-export it"  # the advice that ends a damaged file's message


@dataclass(frozen=True)
class Block:
    """One node's use of one POSITION accessor: rows ``start`` … ``start + count`` of the file's own
    (split) vertices, which the node's ``world`` (4,4) transform took to the scene's frame."""

    node: int
    accessor: int
    start: int
    count: int
    world: np.ndarray


@dataclass
class GltfSource:
    """A glTF file as read: what writing a result back into it needs.

    Attributes
    ----------
    path : Path
    document : dict
        The parsed JSON, as in the file (never changed; the writer edits a copy).
    buffers : list of bytes
        Each buffer's bytes (the BIN chunk, a data: URI or an external file).
    blocks : list of Block
        The (node, POSITION accessor) pairs the scene draws, in scene order.
    draws : list of (node, mesh) pairs
        The nodes that draw a mesh, in scene order (a mesh twice: instances).
    V_split : (n_split,3) float64 numpy array
        The file's own vertices in the scene's frame, block after block.
    F_split : (m,3) int64 numpy array
        The triangles, indexing ``V_split`` (strips and fans as triangles; mirrored nodes' turned
        so that every triangle faces outwards in the scene's frame).
    split_to_file : (n_split,) int64 numpy array
        For each of the file's own vertices its welded vertex: ``V_split == V[split_to_file]``.
    V : (n,3) float64 numpy array, F : (m,3) int64 numpy array
        The welded mesh (one vertex per position, in the order the file first uses them).
    normals : dict
        {(node, NORMAL accessor): (index into ``blocks``, (count,3) float64 normals as in the file)}.
    """

    path: Path
    document: dict
    buffers: list
    blocks: list
    draws: list
    V_split: np.ndarray
    F_split: np.ndarray
    split_to_file: np.ndarray
    V: np.ndarray
    F: np.ndarray
    normals: dict

    @property
    def n_split(self) -> int:
        return int(len(self.V_split))


def transform(M: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(n,3) points through the (4,4) affine M, one element at a time (no BLAS), so that equal rows
    give equal results: split copies of a vertex stay exactly welded."""
    return P[:, 0:1] * M[:3, 0] + P[:, 1:2] * M[:3, 1] + P[:, 2:3] * M[:3, 2] + M[:3, 3]
