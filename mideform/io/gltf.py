"""glTF 2.0 in and out (``.glb``, ``.gltf``): ``read_gltf`` for ``load_mesh``, ``write_gltf_like`` for results.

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

import base64
import binascii
import copy
import json
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_write_bytes
from .errors import MeshError, _n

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


# --- reading -------------------------------------------------------------------------------------


def read_gltf(path: Path, data: bytes, label: str) -> GltfSource:
    """Read a .glb or .gltf file whose bytes are ``data`` (see top); MeshError when it cannot."""
    try:
        return _read(path, data, label)
    except MeshError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:  # JSON not shaped like glTF
        what = f"{type(exc).__name__} {exc}"[:80]
        raise MeshError(f"{label}: its glTF JSON is malformed ({what}): the file is damaged; {_REEXPORT}") from None


def _read(path: Path, data: bytes, label: str) -> GltfSource:
    doc, bin_chunk = _container(path, data, label)
    _check_document(doc, label)
    parts = _Parts(doc, _buffers(doc, bin_chunk, path, label), label)
    for node_index, world in _scene_nodes(doc, label):
        parts.add_node(node_index, world)
    return parts.source(path)


class _Parts:
    """The primitives a scene draws, gathered node by node: blocks of the file's own vertices in the
    scene's frame, their triangles and the file's normals for them."""

    def __init__(self, doc: dict, buffers: list, label: str):
        self.doc, self.buffers, self.label = doc, buffers, label
        self.blocks: dict[tuple[int, int], _Block] = {}
        self.normals: dict = {}
        self.draws: list = []
        self.V: list = []
        self.F: list = []
        self.skipped: list = []  # (primitive, mode) of primitives that draw points or lines
        self.n = 0

    def add_node(self, node_index: int, world: np.ndarray) -> None:
        doc, label = self.doc, self.label
        node = doc["nodes"][node_index]
        if "mesh" not in node:
            return
        where = _name(doc, "nodes", node_index, "node")
        if "skin" in node:
            raise MeshError(f"{label}: {where} is skinned: mideform deforms static meshes; apply the pose (or "
                            "remove the armature) and re-export")
        if "EXT_mesh_gpu_instancing" in (node.get("extensions") or {}):
            raise MeshError(f"{label}: {where} is instanced with EXT_mesh_gpu_instancing, which mideform does not "
                            "read: re-export with the instances realised")
        mesh_index = int(node["mesh"])
        mesh = _item(doc, "meshes", mesh_index, label)
        _check_transform(world, where, label)
        self.draws.append((node_index, mesh_index))
        for k, prim in enumerate(mesh.get("primitives", [])):
            self._add_primitive(node_index, world, prim, f"primitive {k} of {_name(doc, 'meshes', mesh_index, 'mesh')}")

    def _add_primitive(self, node_index: int, world: np.ndarray, prim: dict, what: str) -> None:
        doc, buffers, label = self.doc, self.buffers, self.label
        if prim.get("targets"):
            raise MeshError(f"{label}: {what} has morph targets: mideform deforms static meshes; apply or remove "
                            "the shape keys and re-export")
        compressed = set(prim.get("extensions") or {}) & set(_COMPRESSION)
        if compressed:
            raise _compressed(label, compressed)
        mode = int(prim.get("mode", _TRIANGLES))
        if mode in _NOT_TRIANGLES:
            self.skipped.append((what, mode))
            return
        if mode not in (_TRIANGLES, _STRIP, _FAN):
            raise MeshError(f"{label}: {what} has mode {mode}, not a glTF primitive mode: the file is damaged; "
                            f"{_REEXPORT}")
        attributes = prim.get("attributes", {})
        if attributes.get("POSITION") is None:
            raise MeshError(f"{label}: {what} has no POSITION attribute: the file is damaged; {_REEXPORT}")
        key = (node_index, int(attributes["POSITION"]))
        if key not in self.blocks:
            P = _accessor(doc, buffers, key[1], label, f"the POSITION of {what}")
            if P.shape[1] != 3:
                raise MeshError(f"{label}: the POSITION of {what} is not VEC3: the file is damaged; {_REEXPORT}")
            self.blocks[key] = _Block(node_index, key[1], self.n, len(P), world)
            self.V.append(_transform(world, P.astype(np.float64)))
            self.n += len(P)
        block = self.blocks[key]
        normal = attributes.get("NORMAL")
        if normal is not None and (node_index, int(normal)) not in self.normals:
            N = _accessor(doc, buffers, int(normal), label, f"the NORMAL of {what}")
            if N.shape != (block.count, 3):
                raise MeshError(f"{label}: the NORMAL of {what} has {N.shape[0]} VEC{N.shape[1]} values for "
                                f"{block.count} positions: the file is damaged; {_REEXPORT}")
            self.normals[(node_index, int(normal))] = (list(self.blocks).index(key), N.astype(np.float64))
        T = _primitive_triangles(doc, buffers, prim, mode, block.count, what, label)
        if np.linalg.det(world[:3, :3]) < 0:  # a mirror turns the file's triangles inside out
            T = T[:, [0, 2, 1]]
        self.F.append(T + block.start)

    def source(self, path: Path) -> GltfSource:
        """The gathered parts as one welded mesh, or the MeshError for a scene without triangles."""
        label = self.label
        if not self.F or not sum(len(f) for f in self.F):
            drawn = sorted({_NOT_TRIANGLES[m] for _, m in self.skipped})
            if drawn:
                raise MeshError(f"{label}: no triangles, its primitives draw {' and '.join(drawn)}: mideform "
                                "needs a triangle mesh, not a point cloud")
            if not self.F:
                raise MeshError(f"{label}: its scene draws no mesh: is the mesh in the default scene?")
        if self.skipped:
            what, mode = self.skipped[0]
            raise MeshError(f"{label}: {what} draws {_NOT_TRIANGLES[mode]} (mode {mode}), not triangles: "
                            "mideform deforms triangle meshes; remove it and re-export")
        V_split = np.concatenate(self.V)
        F_split = np.concatenate(self.F).astype(np.int64)
        V, split_to_file = _weld(V_split)
        return GltfSource(path, self.doc, self.buffers, list(self.blocks.values()), self.draws, V_split, F_split,
                          split_to_file, V, split_to_file[F_split], self.normals)


def _container(path: Path, data: bytes, label: str) -> tuple[dict, bytes | None]:
    """The JSON document and the BIN chunk (None for .gltf) of a GLB or glTF file."""
    if path.suffix.lower() == ".gltf" and data[:4] != _GLB_MAGIC:
        return _json(data, label), None
    if data[:4] != _GLB_MAGIC:
        raise MeshError(f"{label}: not a GLB file (it does not start with 'glTF'): is it another format "
                        "renamed to .glb?")
    if len(data) < 20:
        raise MeshError(f"{label}: only {len(data)} bytes, less than a GLB header: the file is truncated; "
                        f"{_REEXPORT}")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise MeshError(f"{label}: GLB version {version}: mideform reads glTF 2.0; re-export it as glTF 2.0")
    if length != len(data):
        raise MeshError(f"{label}: its GLB header says {length} bytes but the file has {len(data)}: the file "
                        f"is truncated or damaged; {_REEXPORT}")
    chunks, offset = [], 12
    while offset < length:
        if offset + 8 > length:
            raise MeshError(f"{label}: a GLB chunk header is cut off at byte {offset}: the file is damaged; "
                            f"{_REEXPORT}")
        size, kind = struct.unpack_from("<II", data, offset)
        if offset + 8 + size > length:
            raise MeshError(f"{label}: a GLB chunk of {size} bytes at byte {offset} runs past the end of the "
                            f"file: the file is truncated or damaged; {_REEXPORT}")
        chunks.append((kind, data[offset + 8 : offset + 8 + size]))
        offset += 8 + size
    if not chunks or chunks[0][0] != _GLB_JSON:
        raise MeshError(f"{label}: its first GLB chunk is not JSON: the file is damaged; {_REEXPORT}")
    bin_chunk = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == _GLB_BIN else None
    return _json(chunks[0][1], label), bin_chunk


def _json(data: bytes, label: str) -> dict:
    try:
        doc = json.loads(data.decode("utf-8").lstrip("\ufeff"))
    except UnicodeDecodeError:
        raise MeshError(f"{label}: its JSON is not UTF-8 text: is it another format renamed?") from None
    except json.JSONDecodeError as exc:
        raise MeshError(f"{label}: its JSON is broken (line {exc.lineno} column {exc.colno}: {exc.msg}): the "
                        f"file is damaged; {_REEXPORT}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise MeshError(f"{label}: its JSON has no glTF 'asset': is it really a glTF file?")
    return doc


def _check_document(doc: dict, label: str) -> None:
    version = str(doc["asset"].get("version", ""))
    if not version.startswith("2."):
        raise MeshError(f"{label}: glTF version {version or '(none)'}: mideform reads glTF 2.0; re-export it "
                        "as glTF 2.0")
    used = set(doc.get("extensionsUsed") or []) | set(doc.get("extensionsRequired") or [])
    if used & set(_COMPRESSION):
        raise _compressed(label, used & set(_COMPRESSION))


def _compressed(label: str, names: set) -> MeshError:
    name = sorted(names)[0]
    return MeshError(f"{label}: its meshes are {_COMPRESSION[name]}-compressed ({name}), which mideform does "
                     "not read: re-export it without mesh compression")


def _buffers(doc: dict, bin_chunk: bytes | None, path: Path, label: str) -> list[bytes]:
    """Every buffer's bytes, checked against its byteLength."""
    out = []
    for i, buffer in enumerate(doc.get("buffers") or []):
        length, uri = int(buffer["byteLength"]), buffer.get("uri")
        if uri is None:
            if i != 0 or bin_chunk is None:
                raise MeshError(f"{label}: buffer {i} has no uri and the file has no GLB BIN chunk for it: the "
                                f"file is damaged; {_REEXPORT}")
            data, what, slack = bin_chunk, "the GLB BIN chunk", 3  # padded to 4 bytes
        elif uri.startswith("data:"):
            try:
                data = base64.b64decode(uri.split(",", 1)[1], validate=True)
            except (IndexError, binascii.Error):
                raise MeshError(f"{label}: buffer {i}'s data: URI is not base64 data: the file is damaged; "
                                f"{_REEXPORT}") from None
            what, slack = f"buffer {i}'s data: URI", 0
        else:
            file = path.parent / urllib.parse.unquote(uri)
            try:
                data = file.read_bytes()
            except FileNotFoundError:
                raise MeshError(f"{label}: its buffer file {uri!r} is missing (looked for {file}): put it next "
                                "to the .gltf") from None
            except OSError as exc:
                raise MeshError(f"{label}: cannot read its buffer file {file} ({exc.strerror}): check the "
                                "file") from None
            what, slack = f"its buffer file {uri!r}", 0
        if not length <= len(data) <= length + slack:
            raise MeshError(f"{label}: {what} has {len(data)} bytes but buffer {i} says {length}: it is "
                            f"truncated or the wrong file; {_REEXPORT}")
        out.append(bytes(data[:length]))
    return out


def _item(doc: dict, kind: str, index, label: str) -> dict:
    items = doc.get(kind) or []
    if not isinstance(index, int) or not 0 <= index < len(items):
        singular = {"meshes": "mesh", "accessors": "accessor", "bufferViews": "bufferView"}.get(kind, kind[:-1])
        raise MeshError(f"{label}: it refers to {singular} {index} but has {len(items)}: the file is damaged; "
                        f"{_REEXPORT}")
    return items[index]


def _name(doc: dict, kind: str, index: int, singular: str) -> str:
    name = (doc.get(kind) or [{}] * (index + 1))[index].get("name")
    return f"{singular} {index} ({name!r})" if name else f"{singular} {index}"


def _scene_nodes(doc: dict, label: str) -> list[tuple[int, np.ndarray]]:
    """(node, (4,4) world transform) for every node of the scene, depth first, in the file's order."""
    nodes = doc.get("nodes") or []
    if doc.get("scenes"):
        roots = _item(doc, "scenes", doc.get("scene", 0), label).get("nodes", [])
    else:  # no scenes: every node that is nobody's child
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    out, seen = [], set()
    stack = [(r, np.eye(4)) for r in reversed(roots)]
    while stack:
        i, parent = stack.pop()
        node = _item(doc, "nodes", i, label)
        if i in seen:
            raise MeshError(f"{label}: node {i} is reached twice in the scene (a cycle, or two parents): the "
                            f"file is damaged; {_REEXPORT}")
        seen.add(i)
        world = parent @ _local_transform(node, i, label)
        out.append((i, world))
        stack.extend((c, world) for c in reversed(node.get("children", [])))
    return out


def _local_transform(node: dict, i: int, label: str) -> np.ndarray:
    """A node's (4,4) transform: its column-major ``matrix``, or T·R·S (rotation a quaternion x, y, z, w)."""
    if "matrix" in node:
        M = np.array(node["matrix"], dtype=np.float64)
        if M.shape != (16,):
            raise MeshError(f"{label}: node {i}'s matrix has {M.size} numbers, not 16: the file is damaged; "
                            f"{_REEXPORT}")
        M = M.reshape(4, 4).T
    else:
        t = np.array(node.get("translation", [0, 0, 0]), dtype=np.float64)
        q = np.array(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
        x, y, z, w = q / (np.linalg.norm(q) or 1.0)  # as viewers do with a quaternion a little off unit length
        s = np.array(node.get("scale", [1, 1, 1]), dtype=np.float64)
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        M = np.eye(4)
        M[:3, :3] = R * s  # R @ diag(s)
        M[:3, 3] = t
    if not np.isfinite(M).all():
        raise MeshError(f"{label}: node {i}'s transform has NaN or Inf: the file is damaged; {_REEXPORT}")
    return M


def _check_transform(world: np.ndarray, where: str, label: str) -> None:
    s = np.linalg.svd(world[:3, :3], compute_uv=False)
    if not s[-1] > 1e-12 * s[0]:
        raise MeshError(f"{label}: {where}'s transform flattens its mesh (a zero scale): mideform cannot write "
                        "positions back in its frame; fix the scale and re-export")


def _transform(M: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(n,3) points through the (4,4) affine M, one element at a time (no BLAS), so that equal rows
    give equal results: split copies of a vertex stay exactly welded."""
    return P[:, 0:1] * M[:3, 0] + P[:, 1:2] * M[:3, 1] + P[:, 2:3] * M[:3, 2] + M[:3, 3]


def _accessor(doc: dict, buffers: list, index, label: str, what: str) -> np.ndarray:
    """Accessor ``index`` as a (count, width) array: float64 where normalised, else its own type."""
    acc = _item(doc, "accessors", index, label)
    count, width = int(acc["count"]), _WIDTH.get(acc.get("type"))
    component = acc.get("componentType")
    if width is None or component not in _COMPONENT or count < 0:
        raise MeshError(f"{label}: accessor {index} ({what}) has no valid type, componentType or count: the "
                        f"file is damaged; {_REEXPORT}")
    dtype = np.dtype(_COMPONENT[component])
    if "bufferView" in acc:
        out = _view_rows(doc, buffers, acc["bufferView"], int(acc.get("byteOffset", 0)), count, width, dtype,
                         label, f"accessor {index} ({what})")
    else:
        out = np.zeros((count, width), dtype)
    sparse = acc.get("sparse")
    if sparse:
        n = int(sparse["count"])
        ind = sparse["indices"]
        if ind.get("componentType") not in (5121, 5123, 5125):
            raise MeshError(f"{label}: accessor {index}'s sparse indices are not unsigned integers: the file is "
                            f"damaged; {_REEXPORT}")
        rows = _view_rows(doc, buffers, ind["bufferView"], int(ind.get("byteOffset", 0)), n, 1,
                          np.dtype(_COMPONENT[ind["componentType"]]), label, f"accessor {index}'s sparse indices")
        values = _view_rows(doc, buffers, sparse["values"]["bufferView"], int(sparse["values"].get("byteOffset", 0)),
                            n, width, dtype, label, f"accessor {index}'s sparse values")
        rows = rows[:, 0].astype(np.int64)
        if len(rows) and rows.max() >= count:
            raise MeshError(f"{label}: accessor {index}'s sparse indices run past its {count} elements: the file "
                            f"is damaged; {_REEXPORT}")
        out[rows] = values
    if acc.get("normalized") and component in _NORMALIZED_MAX:
        out = np.maximum(out / _NORMALIZED_MAX[component], -1.0)
    return out


def _view_rows(doc, buffers, view_index, offset, count, width, dtype, label, what) -> np.ndarray:
    """``count`` rows of ``width`` values of ``dtype`` from a buffer view, ``offset`` bytes in (its stride kept)."""
    view = _item(doc, "bufferViews", view_index, label)
    b = view["buffer"]
    if not isinstance(b, int) or not 0 <= b < len(buffers):
        raise MeshError(f"{label}: bufferView {view_index} refers to buffer {b} but the file has {len(buffers)}: "
                        f"the file is damaged; {_REEXPORT}")
    start, length = int(view.get("byteOffset", 0)), int(view["byteLength"])
    if start < 0 or start + length > len(buffers[b]):
        raise MeshError(f"{label}: bufferView {view_index} runs past the end of buffer {b} ({start} + {length} > "
                        f"{len(buffers[b])} bytes): the file is damaged; {_REEXPORT}")
    element = dtype.itemsize * width
    stride = int(view.get("byteStride") or element)
    end = offset + (stride * (count - 1) + element if count else 0)
    if offset < 0 or stride < element or end > length:
        raise MeshError(f"{label}: {what} runs past the end of its bufferView {view_index}: the file is damaged; "
                        f"{_REEXPORT}")
    return np.ndarray((count, width), dtype, buffer=buffers[b], offset=start + offset,
                      strides=(stride, dtype.itemsize)).copy()


def _primitive_triangles(doc, buffers, prim, mode, n_verts, what, label) -> np.ndarray:
    """(m,3) int64 triangles of a primitive, indexing its own vertices; strips and fans as the spec's
    triangles (those that repeat a vertex, strip restarts, dropped)."""
    if "indices" in prim:
        acc = _item(doc, "accessors", prim["indices"], label)
        if acc.get("componentType") not in (5121, 5123, 5125) or acc.get("type") != "SCALAR":
            raise MeshError(f"{label}: the indices of {what} are not unsigned integer scalars: the file is "
                            f"damaged; {_REEXPORT}")
        idx = _accessor(doc, buffers, prim["indices"], label, f"the indices of {what}")[:, 0].astype(np.int64)
    else:
        idx = np.arange(n_verts, dtype=np.int64)
    bad = int((idx >= n_verts).sum())
    if bad:
        raise MeshError(f"{label}: {_n(bad, 'index', 'indices')} of {what} out of range [0, {n_verts}): fix the "
                        "file's indices")
    if mode == _TRIANGLES:
        if len(idx) % 3:
            raise MeshError(f"{label}: {what} has {len(idx)} indices, not a whole number of triangles: the file "
                            f"is damaged; {_REEXPORT}")
        return idx.reshape(-1, 3)
    if len(idx) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    i = np.arange(len(idx) - 2)
    if mode == _STRIP:  # p_i = (v_i, v_{i+1+i%2}, v_{i+2-i%2})
        T = np.stack([idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]], axis=1)
    else:  # fan: p_i = (v_{i+1}, v_{i+2}, v_0)
        T = np.stack([idx[i + 1], idx[i + 2], np.full(len(i), idx[0])], axis=1)
    keep = (T[:, 0] != T[:, 1]) & (T[:, 1] != T[:, 2]) & (T[:, 2] != T[:, 0])
    return T[keep]


def _weld(V_split: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One vertex per exact position, in the order the file first uses each; and each split vertex's."""
    if len(V_split) == 0:
        return V_split.copy(), np.zeros(0, dtype=np.int64)
    key = V_split + 0.0  # -0.0 and 0.0 are one position
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return V_split[first[order]], rank[np.asarray(inverse).ravel()]


# --- writing -------------------------------------------------------------------------------------


def write_gltf_like(path, source: GltfSource, V_file) -> None:
    """Write ``source``'s file to ``path`` (.glb or .gltf) with new positions and normals for them.

    Parameters
    ----------
    path : str or Path
        ``.glb`` (one file) or ``.gltf`` (with ``<stem>.bin`` and the input's other external buffers
        and images beside it); either from either input. Every write is atomic.
    source : GltfSource
        The input, as ``read_gltf`` read it (``LoadedMesh.gltf``).
    V_file : (n,3) float array
        New positions of the welded vertices (``LoadedMesh.V_file`` order), in the scene's frame.
    """
    path = Path(path)
    V_file = np.asarray(V_file, dtype=np.float64)
    if V_file.shape != source.V.shape:
        raise MeshError(f"V_file has shape {V_file.shape}, expected {source.V.shape} (one row per welded vertex)")
    if not np.isfinite(V_file).all():
        raise MeshError("V has NaN/Inf positions: refusing to write a broken mesh")
    P = V_file[source.split_to_file]  # every split copy at its welded vertex's position
    out = _Output(source)
    positions = {}  # (node, input POSITION accessor) -> accessor in the output
    for b in source.blocks:
        local = _transform(np.linalg.inv(b.world), P[b.start : b.start + b.count]).astype("<f4")
        positions[(b.node, b.accessor)] = out.vec3(b.accessor, "POSITION", local)
    sums = _normal_sums(P, source.F_split)
    normals = {key: out.vec3(key[1], "NORMAL", _new_normals(source.blocks[i], N, sums, source.split_to_file))
               for key, (i, N) in source.normals.items()}
    drawn: set[int] = set()
    for node_index, mesh_index in source.draws:
        original = source.document["meshes"][mesh_index]
        if mesh_index in drawn:  # a further instance: its own copy of the mesh, sharing all but positions and normals
            out.doc["meshes"].append(copy.deepcopy(original))
            out.doc["nodes"][node_index]["mesh"] = len(out.doc["meshes"]) - 1
        drawn.add(mesh_index)
        mesh = out.doc["meshes"][out.doc["nodes"][node_index]["mesh"]]
        for prim, prim_in in zip(mesh["primitives"], original["primitives"]):
            attributes, given = prim["attributes"], prim_in["attributes"]
            attributes["POSITION"] = positions[(node_index, int(given["POSITION"]))]
            if "NORMAL" in given:
                attributes["NORMAL"] = normals[(node_index, int(given["NORMAL"]))]
            attributes.pop("TANGENT", None)  # no longer fits the new shape; viewers recompute it
    out.write(path)


def gltf_written(source: GltfSource, V_file) -> np.ndarray:
    """The welded positions (n,3) as a file written by ``write_gltf_like`` holds them, read back:
    each node's vertices in its own frame as float32, then through its transform again (the
    copy first in the file stands for a vertex that several nodes share)."""
    P = np.asarray(V_file, dtype=np.float64)[source.split_to_file]
    back = np.empty_like(P)
    for b in source.blocks:
        rows = slice(b.start, b.start + b.count)
        local = _transform(np.linalg.inv(b.world), P[rows]).astype("<f4").astype(np.float64)
        back[rows] = _transform(b.world, local)
    first = np.full(len(source.V), -1, dtype=np.int64)
    order = np.arange(len(P))[::-1]
    first[source.split_to_file[order]] = order  # the last write wins: the first copy in the file
    return back[first]


def _normal_sums(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n,3): at each vertex, the sum of its faces' cross products (area-weighted normals)."""
    N = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    S = np.zeros_like(P)
    for c in range(3):
        np.add.at(S, F[:, c], N)
    return S


def _new_normals(block: _Block, N_old: np.ndarray, sums: np.ndarray, split_to_file: np.ndarray) -> np.ndarray:
    """(count,3) float32 unit normals of a block's vertices, in its node's frame.

    The split copies of one position that had one normal in the file share the sum of their faces'
    normals (a UV seam stays smooth), copies with other normals keep their own (a hard edge stays
    hard). n_local ∝ Aᵀ n_world for the node's linear part A; a zero sum keeps the file's normal.
    """
    rows = np.arange(block.start, block.start + block.count)
    key = np.column_stack([split_to_file[rows].astype(np.float64), N_old + 0.0])  # -0.0 is 0.0
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = np.asarray(group).ravel()
    G = np.zeros((int(group.max()) + 1 if len(group) else 0, 3))
    np.add.at(G, group, sums[rows])
    W, A = G[group], block.world[:3, :3]
    local = W[:, 0:1] * A[0] + W[:, 1:2] * A[1] + W[:, 2:3] * A[2]  # (Aᵀ n)ᵀ = nᵀ A, element-wise as _transform
    length = np.linalg.norm(local, axis=1, keepdims=True)
    old_length = np.linalg.norm(N_old, axis=1, keepdims=True)
    old = N_old / np.where(old_length > 0, old_length, 1.0)
    return np.where(length > 0, local / np.where(length > 0, length, 1.0), old).astype("<f4")


class _Output:
    """The document and buffers being written: new accessor data goes over the input's own where nothing
    else uses it, else into new accessors and buffer views appended to buffer 0."""

    def __init__(self, source: GltfSource):
        self.source = source
        self.doc = copy.deepcopy(source.document)
        self.buffers = [bytearray(b) for b in source.buffers]
        if not self.buffers:
            self.doc["buffers"], self.buffers = [{"byteLength": 0}], [bytearray()]
        self.doc.setdefault("accessors", [])
        self.doc.setdefault("bufferViews", [])
        self.rewritten: set[int] = set()
        drawn = {m for _, m in source.draws}
        self.uses: dict[int, set] = {}  # accessor -> how the input uses it
        for mi, mesh in enumerate(source.document.get("meshes") or []):
            for prim in mesh.get("primitives", []):
                for name, a in prim.get("attributes", {}).items():
                    self.uses.setdefault(int(a), set()).add(name if mi in drawn else "other")
                for a in [prim.get("indices")] + [t for ts in prim.get("targets", []) for t in ts.values()]:
                    if a is not None:
                        self.uses.setdefault(int(a), set()).add("other")
        self.view_uses: dict[int, int] = {}
        _count_views(source.document, self.view_uses)

    def vec3(self, old: int, name: str, values: np.ndarray) -> int:
        """Write (n,3) float32 ``values`` for input accessor ``old`` (its ``name`` attribute); returns the
        accessor index now holding them: ``old`` itself the first time where only ``name`` attributes of the
        drawn meshes use it, else a new accessor."""
        acc = {"componentType": _FLOAT, "count": int(len(values)), "type": "VEC3"}
        if name == "POSITION" and len(values):
            acc["min"], acc["max"] = values.min(axis=0).tolist(), values.max(axis=0).tolist()
        given = self.source.document["accessors"][old]
        if old in self.rewritten or self.uses.get(old, set()) != {name}:
            acc["bufferView"] = self._append(values)
            self.doc["accessors"].append(acc)
            return len(self.doc["accessors"]) - 1
        self.rewritten.add(old)
        acc.update({k: given[k] for k in ("name", "extras", "extensions") if k in given})
        view = given.get("bufferView")
        if view is not None and self._fits(given, view, values):
            v = self.doc["bufferViews"][view]
            start = int(v.get("byteOffset", 0)) + int(given.get("byteOffset", 0))
            self.buffers[v["buffer"]][start : start + values.nbytes] = values.tobytes()
            acc["bufferView"], acc["byteOffset"] = view, int(given.get("byteOffset", 0))
        else:
            acc["bufferView"] = self._append(values)
        self.doc["accessors"][old] = acc
        return old

    def _fits(self, given: dict, view: int, values: np.ndarray) -> bool:
        """Whether ``values`` can go over the input's data of accessor ``given``: float VEC3, not sparse, in a
        tightly packed buffer view that nothing else uses."""
        v = self.source.document["bufferViews"][view]
        return (given.get("componentType") == _FLOAT and given.get("type") == "VEC3" and "sparse" not in given
                and v.get("byteStride") in (None, 12) and self.view_uses.get(view) == 1)

    def _append(self, values: np.ndarray) -> int:
        buf = self.buffers[0]
        buf.extend(b"\0" * (-len(buf) % 4))
        self.doc["bufferViews"].append({"buffer": 0, "byteOffset": len(buf), "byteLength": int(values.nbytes),
                                        "target": 34962})
        buf.extend(values.tobytes())
        return len(self.doc["bufferViews"]) - 1

    def write(self, path: Path) -> None:
        """The files: external buffers and images copied beside ``path``, then ``path`` itself."""
        doc, source_dir = self.doc, self.source.path.parent
        glb = path.suffix.lower() == ".glb"
        for i, buffer in enumerate(doc["buffers"]):
            buffer["byteLength"] = len(self.buffers[i])
            uri = buffer.get("uri")
            if i == 0:
                buffer.pop("uri", None)
                if not glb:
                    buffer["uri"] = _free_name(doc, f"{path.stem}.bin")
                    atomic_write_bytes(path.parent / buffer["uri"], bytes(self.buffers[0]))
            elif uri is not None and not uri.startswith("data:"):
                buffer["uri"] = _copy_beside(uri, source_dir, path.parent, self.buffers[i])
        for image in doc.get("images") or []:
            uri = image.get("uri")
            if uri is not None and not uri.startswith("data:"):
                image["uri"] = _copy_beside(uri, source_dir, path.parent)
        text = json.dumps(doc, ensure_ascii=False, separators=(",", ":") if glb else None, indent=None if glb else 2)
        if not glb:
            atomic_write_bytes(path, (text + "\n").encode("utf-8"))
            return
        body = text.encode("utf-8")
        body += b" " * (-len(body) % 4)
        data = bytes(self.buffers[0]) + b"\0" * (-len(self.buffers[0]) % 4)
        chunks = struct.pack("<II", len(body), _GLB_JSON) + body + struct.pack("<II", len(data), _GLB_BIN) + data
        atomic_write_bytes(path, _GLB_MAGIC + struct.pack("<II", 2, 12 + len(chunks)) + chunks)


def _count_views(node, counts: dict) -> None:
    """How many times each buffer view is named (any "bufferView" key, extensions included)."""
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "bufferView" and isinstance(v, int):
                counts[v] = counts.get(v, 0) + 1
            else:
                _count_views(v, counts)
    elif isinstance(node, list):
        for v in node:
            _count_views(v, counts)


def _free_name(doc: dict, name: str) -> str:
    """``name``, or ``<stem>_<k><suffix>`` where another buffer or image of ``doc`` already uses it."""
    taken = {x.get("uri") for x in (doc.get("buffers") or [])[1:] + (doc.get("images") or [])}
    stem, suffix, k = Path(name).stem, Path(name).suffix, 1
    while name in taken:
        name, k = f"{stem}_{k}{suffix}", k + 1
    return name


def _copy_beside(uri: str, source_dir: Path, out_dir: Path, data: bytes | None = None) -> str:
    """Copy the file ``uri`` names (relative to ``source_dir``) to the same place under ``out_dir`` (its
    name only when it lies outside ``source_dir``), once; returns the uri to write. A missing file is left
    to be missing, as in the input."""
    src = source_dir / urllib.parse.unquote(uri)
    try:
        rel = src.resolve().relative_to(source_dir.resolve())
    except ValueError:
        rel = Path(src.name)
    target = out_dir / rel
    if data is None and src.is_file():
        data = src.read_bytes()
    if data is not None and not target.exists():
        atomic_write_bytes(target, bytes(data))
    return urllib.parse.quote(rel.as_posix())
