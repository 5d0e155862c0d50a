"""glTF 2.0 in and out (``.glb``, ``.gltf``): ``read_gltf`` for ``load_mesh``, ``write_gltf_like`` for results.

This module is the public face: the reader is ``gltf_read``, the writer ``gltf_write``, and what both
share (``GltfSource``, the format's constants) is ``gltf_format``; each imports only ``gltf_format``,
and this module re-exports them.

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

from .gltf_format import GLTF_EXTENSIONS, GltfSource
from .gltf_read import read_gltf
from .gltf_write import gltf_written, write_gltf_like

__all__ = ["GLTF_EXTENSIONS", "GltfSource", "read_gltf", "write_gltf_like", "gltf_written"]
