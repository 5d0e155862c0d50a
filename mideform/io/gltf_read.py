"""Reading a glTF 2.0 file (``.glb``, ``.gltf``) into a ``GltfSource``: what ``load_mesh`` reads.

The container, buffers, scene nodes and their transforms, accessors (sparse and quantised too), primitives
as triangles, and the weld by exact position; ``mideform.io.gltf`` says what is read and what is refused.
``accessor`` and ``primitive_triangles`` also serve ``remeshed_gltf``, which reads a source's UVs and colours.
"""
from __future__ import annotations

import base64
import binascii
import json
import struct
import urllib.parse
from pathlib import Path

import numpy as np

from .errors import MeshError
from .gltf_format import (COMPONENT, COMPRESSION, FAN, GLB_BIN, GLB_JSON, GLB_MAGIC, NORMALIZED_MAX, NOT_TRIANGLES,
                          REEXPORT, STRIP, TRIANGLES, WIDTH, Block, GltfSource, transform)

__all__ = ["read_gltf", "accessor", "primitive_triangles"]


def read_gltf(path: Path, data: bytes, label: str) -> GltfSource:
    """Read a .glb or .gltf file whose bytes are ``data`` (see top); MeshError when it cannot."""
    try:
        return _read(path, data, label)
    except MeshError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:  # JSON not shaped like glTF
        what = f"{type(exc).__name__} {exc}"[:80]
        raise MeshError(f"{label}: its glTF JSON is malformed ({what}): the file is damaged; {REEXPORT}") from None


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
        self.blocks: dict[tuple[int, int], Block] = {}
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
        compressed = set(prim.get("extensions") or {}) & set(COMPRESSION)
        if compressed:
            raise _compressed(label, compressed)
        mode = int(prim.get("mode", TRIANGLES))
        if mode in NOT_TRIANGLES:
            self.skipped.append((what, mode))
            return
        if mode not in (TRIANGLES, STRIP, FAN):
            raise MeshError(f"{label}: {what} has mode {mode}, not a glTF primitive mode: the file is damaged; "
                            f"{REEXPORT}")
        attributes = prim.get("attributes", {})
        if attributes.get("POSITION") is None:
            raise MeshError(f"{label}: {what} has no POSITION attribute: the file is damaged; {REEXPORT}")
        key = (node_index, int(attributes["POSITION"]))
        if key not in self.blocks:
            P = accessor(doc, buffers, key[1], label, f"the POSITION of {what}")
            if P.shape[1] != 3:
                raise MeshError(f"{label}: the POSITION of {what} is not VEC3: the file is damaged; {REEXPORT}")
            self.blocks[key] = Block(node_index, key[1], self.n, len(P), world)
            self.V.append(transform(world, P.astype(np.float64)))
            self.n += len(P)
        block = self.blocks[key]
        normal = attributes.get("NORMAL")
        if normal is not None and (node_index, int(normal)) not in self.normals:
            N = accessor(doc, buffers, int(normal), label, f"the NORMAL of {what}")
            if N.shape != (block.count, 3):
                raise MeshError(f"{label}: the NORMAL of {what} has {N.shape[0]} VEC{N.shape[1]} values for "
                                f"{block.count} positions: the file is damaged; {REEXPORT}")
            self.normals[(node_index, int(normal))] = (list(self.blocks).index(key), N.astype(np.float64))
        T = primitive_triangles(doc, buffers, prim, mode, block.count, what, label)
        if np.linalg.det(world[:3, :3]) < 0:  # a mirror turns the file's triangles inside out
            T = T[:, [0, 2, 1]]
        self.F.append(T + block.start)

    def source(self, path: Path) -> GltfSource:
        """The gathered parts as one welded mesh, or the MeshError for a scene without triangles."""
        label = self.label
        if not self.F or not sum(len(f) for f in self.F):
            drawn = sorted({NOT_TRIANGLES[m] for _, m in self.skipped})
            if drawn:
                raise MeshError(f"{label}: no triangles, its primitives draw {' and '.join(drawn)}: mideform "
                                "needs a triangle mesh, not a point cloud")
            if not self.F:
                raise MeshError(f"{label}: its scene draws no mesh: is the mesh in the default scene?")
        if self.skipped:
            what, mode = self.skipped[0]
            raise MeshError(f"{label}: {what} draws {NOT_TRIANGLES[mode]} (mode {mode}), not triangles: "
                            "mideform deforms triangle meshes; remove it and re-export")
        V_split = np.concatenate(self.V)
        F_split = np.concatenate(self.F).astype(np.int64)
        V, split_to_file = _weld(V_split)
        return GltfSource(path, self.doc, self.buffers, list(self.blocks.values()), self.draws, V_split, F_split,
                          split_to_file, V, split_to_file[F_split], self.normals)


def _container(path: Path, data: bytes, label: str) -> tuple[dict, bytes | None]:
    """The JSON document and the BIN chunk (None for .gltf) of a GLB or glTF file."""
    if path.suffix.lower() == ".gltf" and data[:4] != GLB_MAGIC:
        return _json(data, label), None
    if data[:4] != GLB_MAGIC:
        raise MeshError(f"{label}: not a GLB file (it does not start with 'glTF'): is it another format "
                        "renamed to .glb?")
    if len(data) < 20:
        raise MeshError(f"{label}: only {len(data)} bytes, less than a GLB header: the file is truncated; "
                        f"{REEXPORT}")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise MeshError(f"{label}: GLB version {version}: mideform reads glTF 2.0; re-export it as glTF 2.0")
    if length != len(data):
        raise MeshError(f"{label}: its GLB header says {length} bytes but the file has {len(data)}: the file "
                        f"is truncated or damaged; {REEXPORT}")
    chunks, offset = [], 12
    while offset < length:
        if offset + 8 > length:
            raise MeshError(f"{label}: a GLB chunk header is cut off at byte {offset}: the file is damaged; "
                            f"{REEXPORT}")
        size, kind = struct.unpack_from("<II", data, offset)
        if offset + 8 + size > length:
            raise MeshError(f"{label}: a GLB chunk of {size} bytes at byte {offset} runs past the end of the "
                            f"file: the file is truncated or damaged; {REEXPORT}")
        chunks.append((kind, data[offset + 8 : offset + 8 + size]))
        offset += 8 + size
    if not chunks or chunks[0][0] != GLB_JSON:
        raise MeshError(f"{label}: its first GLB chunk is not JSON: the file is damaged; {REEXPORT}")
    bin_chunk = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == GLB_BIN else None
    return _json(chunks[0][1], label), bin_chunk


def _json(data: bytes, label: str) -> dict:
    try:
        doc = json.loads(data.decode("utf-8").lstrip("\ufeff"))
    except UnicodeDecodeError:
        raise MeshError(f"{label}: its JSON is not UTF-8 text: is it another format renamed?") from None
    except json.JSONDecodeError as exc:
        raise MeshError(f"{label}: its JSON is broken (line {exc.lineno} column {exc.colno}: {exc.msg}): the "
                        f"file is damaged; {REEXPORT}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise MeshError(f"{label}: its JSON has no glTF 'asset': is it really a glTF file?")
    return doc


def _check_document(doc: dict, label: str) -> None:
    version = str(doc["asset"].get("version", ""))
    if not version.startswith("2."):
        raise MeshError(f"{label}: glTF version {version or '(none)'}: mideform reads glTF 2.0; re-export it "
                        "as glTF 2.0")
    used = set(doc.get("extensionsUsed") or []) | set(doc.get("extensionsRequired") or [])
    if used & set(COMPRESSION):
        raise _compressed(label, used & set(COMPRESSION))


def _compressed(label: str, names: set) -> MeshError:
    name = sorted(names)[0]
    return MeshError(f"{label}: its meshes are {COMPRESSION[name]}-compressed ({name}), which mideform does "
                     "not read: re-export it without mesh compression")


def _buffers(doc: dict, bin_chunk: bytes | None, path: Path, label: str) -> list[bytes]:
    """Every buffer's bytes, checked against its byteLength."""
    out = []
    for i, buffer in enumerate(doc.get("buffers") or []):
        length, uri = int(buffer["byteLength"]), buffer.get("uri")
        if uri is None:
            if i != 0 or bin_chunk is None:
                raise MeshError(f"{label}: buffer {i} has no uri and the file has no GLB BIN chunk for it: the "
                                f"file is damaged; {REEXPORT}")
            data, what, slack = bin_chunk, "the GLB BIN chunk", 3  # padded to 4 bytes
        elif uri.startswith("data:"):
            try:
                data = base64.b64decode(uri.split(",", 1)[1], validate=True)
            except (IndexError, binascii.Error):
                raise MeshError(f"{label}: buffer {i}'s data: URI is not base64 data: the file is damaged; "
                                f"{REEXPORT}") from None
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
                            f"truncated or the wrong file; {REEXPORT}")
        out.append(bytes(data[:length]))
    return out


def _item(doc: dict, kind: str, index, label: str) -> dict:
    items = doc.get(kind) or []
    if not isinstance(index, int) or not 0 <= index < len(items):
        singular = {"meshes": "mesh", "accessors": "accessor", "bufferViews": "bufferView"}.get(kind, kind[:-1])
        raise MeshError(f"{label}: it refers to {singular} {index} but has {len(items)}: the file is damaged; "
                        f"{REEXPORT}")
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
                            f"file is damaged; {REEXPORT}")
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
                            f"{REEXPORT}")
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
        raise MeshError(f"{label}: node {i}'s transform has NaN or Inf: the file is damaged; {REEXPORT}")
    return M


def _check_transform(world: np.ndarray, where: str, label: str) -> None:
    s = np.linalg.svd(world[:3, :3], compute_uv=False)
    if not s[-1] > 1e-12 * s[0]:
        raise MeshError(f"{label}: {where}'s transform flattens its mesh (a zero scale): mideform cannot write "
                        "positions back in its frame; fix the scale and re-export")


def accessor(doc: dict, buffers: list, index, label: str, what: str) -> np.ndarray:
    """Accessor ``index`` as a (count, width) array: float64 where normalised, else its own type."""
    acc = _item(doc, "accessors", index, label)
    count, width = int(acc["count"]), WIDTH.get(acc.get("type"))
    component = acc.get("componentType")
    if width is None or component not in COMPONENT or count < 0:
        raise MeshError(f"{label}: accessor {index} ({what}) has no valid type, componentType or count: the "
                        f"file is damaged; {REEXPORT}")
    dtype = np.dtype(COMPONENT[component])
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
                            f"damaged; {REEXPORT}")
        rows = _view_rows(doc, buffers, ind["bufferView"], int(ind.get("byteOffset", 0)), n, 1,
                          np.dtype(COMPONENT[ind["componentType"]]), label, f"accessor {index}'s sparse indices")
        values = _view_rows(doc, buffers, sparse["values"]["bufferView"], int(sparse["values"].get("byteOffset", 0)),
                            n, width, dtype, label, f"accessor {index}'s sparse values")
        rows = rows[:, 0].astype(np.int64)
        if len(rows) and rows.max() >= count:
            raise MeshError(f"{label}: accessor {index}'s sparse indices run past its {count} elements: the file "
                            f"is damaged; {REEXPORT}")
        out[rows] = values
    if acc.get("normalized") and component in NORMALIZED_MAX:
        out = np.maximum(out / NORMALIZED_MAX[component], -1.0)
    return out


def _view_rows(doc, buffers, view_index, offset, count, width, dtype, label, what) -> np.ndarray:
    """``count`` rows of ``width`` values of ``dtype`` from a buffer view, ``offset`` bytes in (its stride kept)."""
    view = _item(doc, "bufferViews", view_index, label)
    b = view["buffer"]
    if not isinstance(b, int) or not 0 <= b < len(buffers):
        raise MeshError(f"{label}: bufferView {view_index} refers to buffer {b} but the file has {len(buffers)}: "
                        f"the file is damaged; {REEXPORT}")
    start, length = int(view.get("byteOffset", 0)), int(view["byteLength"])
    if start < 0 or start + length > len(buffers[b]):
        raise MeshError(f"{label}: bufferView {view_index} runs past the end of buffer {b} ({start} + {length} > "
                        f"{len(buffers[b])} bytes): the file is damaged; {REEXPORT}")
    element = dtype.itemsize * width
    stride = int(view.get("byteStride") or element)
    end = offset + (stride * (count - 1) + element if count else 0)
    if offset < 0 or stride < element or end > length:
        raise MeshError(f"{label}: {what} runs past the end of its bufferView {view_index}: the file is damaged; "
                        f"{REEXPORT}")
    return np.ndarray((count, width), dtype, buffer=buffers[b], offset=start + offset,
                      strides=(stride, dtype.itemsize)).copy()


def primitive_triangles(doc, buffers, prim, mode, n_verts, what, label) -> np.ndarray:
    """(m,3) int64 triangles of a primitive, indexing its own vertices; strips and fans as the spec's
    triangles (those that repeat a vertex, strip restarts, dropped)."""
    if "indices" in prim:
        acc = _item(doc, "accessors", prim["indices"], label)
        if acc.get("componentType") not in (5121, 5123, 5125) or acc.get("type") != "SCALAR":
            raise MeshError(f"{label}: the indices of {what} are not unsigned integer scalars: the file is "
                            f"damaged; {REEXPORT}")
        idx = accessor(doc, buffers, prim["indices"], label, f"the indices of {what}")[:, 0].astype(np.int64)
    else:
        idx = np.arange(n_verts, dtype=np.int64)
    bad = int((idx >= n_verts).sum())
    if bad:
        raise MeshError(f"{label}: {bad} {'index' if bad == 1 else 'indices'} of {what} out of range [0, {n_verts}): "
                        "fix the file's indices")
    if mode == TRIANGLES:
        if len(idx) % 3:
            raise MeshError(f"{label}: {what} has {len(idx)} indices, not a whole number of triangles: the file "
                            f"is damaged; {REEXPORT}")
        return idx.reshape(-1, 3)
    if len(idx) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    i = np.arange(len(idx) - 2)
    if mode == STRIP:  # p_i = (v_i, v_{i+1+i%2}, v_{i+2-i%2})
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
