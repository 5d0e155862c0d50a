"""glTF 2.0 in and out (``.glb``, ``.gltf``): ``read_gltf`` for ``load_mesh``, ``write_gltf_like`` for results.

This module holds what both sides share (``GltfSource``, the format's constants); the reader is
``gltf_read``, the writer ``gltf_write``, and both are re-exported here.

Reading. Every mesh that the default scene (or scene 0; without scenes, every root node) draws is
one part of one mesh, in the scene's frame: each node's world transform (its ``matrix`` or
translation·rotation·scale, after its parents') is applied to its primitives' POSITION data. A mesh
that several nodes draw (instances) is read once per node, each instance its own part; the writer
gives each further instance its own copy of the mesh. Triangle strips and fans are read as
triangles (the file keeps its own indices); sparse accessors, normalised integer positions
(KHR_mesh_quantization), data: URIs and external buffers are read. Nothing is merged, re-indexed
or repaired on the way (as trimesh's processing would do).

Welding. glTF splits a vertex wherever an attribute changes (UV seams, hard edges, material
boundaries), so the parts' vertices are welded by exact position: one vertex per position is what
the rest of mideform sees as the file's vertices (``LoadedMesh.V_file``, ``F_file``), so the solve,
the metrics, the intersection check and the outputs written in file order (source_colors.ply,
best_*.obj, snapshots) do not tear at seams. ``GltfSource.split_to_file`` maps each of the file's
own vertices to its welded vertex, and the writer gives every copy that vertex's new position.
Positions are only welded where they are equal: parts whose vertices meet exactly (one node's
primitives, or nodes with the same transform) move as one; parts that meet only to float rounding
do not weld.

Writing. ``write_gltf_like`` puts the new positions, and normals recomputed for them, into the
input's own document and buffers: POSITION (min/max updated) and NORMAL data in each primitive's
local frame (the inverse of its node's world transform, so node transforms stay), written over the
old data where a tightly packed float buffer view holds only that, else into a view appended to
buffer 0. A recomputed normal is the area-weighted mean over the faces around a position, taken
over the split copies that shared one normal in the input: hard edges stay hard, UV seams stay
smooth. TANGENT is dropped (viewers compute it, MikkTSpace, where a normal map needs it). Every
other buffer view (indices, TEXCOORD, colours, images), the materials, textures, samplers,
animations and extensions are left as they were, byte for byte; external buffers and images of a
.gltf are copied next to the result.

Refused, one ``MeshError`` line each: Draco (KHR_draco_mesh_compression) and meshopt
(EXT_/KHR_meshopt_compression) compression, EXT_mesh_gpu_instancing, skins and morph targets,
primitives that draw points or lines next to triangles, files with no triangles at all (a point
cloud), and a broken container or buffer: bad magic, wrong version, a length that does not match,
a truncated chunk, bad JSON, a missing or short external buffer, views or accessors that run past
their data, indices out of range.

Why plain ``json`` and numpy rather than pygltflib (or trimesh): the writer must map back to the
file's own accessors and buffer views, and reading an accessor is a few lines of numpy. pygltflib's
document model writes its defaults into every object it saves (a material gains alphaMode,
doubleSided, emissiveFactor, metallicFactor and roughnessFactor, the asset pygltflib's generator,
[1, 0, 0, 1] becomes [1.0, 0.0, 0.0, 1.0]), its GLB loader checks neither the chunk lengths nor the
file's length, and its saver lays every buffer view out anew; trimesh (not a dependency) merges and
re-indexes on load and re-encodes images on export. The tests build their files with pygltflib
and read the results back with it, as a second implementation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["GLTF_EXTENSIONS", "GltfSource", "read_gltf", "write_gltf_like", "gltf_written"]

GLTF_EXTENSIONS = (".glb", ".gltf")

_COMPONENT = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_NORMALIZED_MAX = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_FLOAT = 5126
_TRIANGLES, _STRIP, _FAN = 4, 5, 6
_NOT_TRIANGLES = {0: "points", 1: "lines", 2: "a line loop", 3: "a line strip"}
_COMPRESSION = {"KHR_draco_mesh_compression": "Draco", "EXT_meshopt_compression": "meshopt",
                "KHR_meshopt_compression": "meshopt"}
_GLB_MAGIC, _GLB_JSON, _GLB_BIN = b"glTF", 0x4E4F534A, 0x004E4942
_REEXPORT = "re-export it"


@dataclass(frozen=True)
class _Block:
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
    blocks : list of _Block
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


def _transform(M: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(n,3) points through the (4,4) affine M, one element at a time (no BLAS), so that equal rows
    give equal results: split copies of a vertex stay exactly welded."""
    return P[:, 0:1] * M[:3, 0] + P[:, 1:2] * M[:3, 1] + P[:, 2:3] * M[:3, 2] + M[:3, 3]


# the two sides, after what they share (they import it from here)
from .gltf_read import read_gltf  # noqa: E402
from .gltf_write import gltf_written, write_gltf_like  # noqa: E402
