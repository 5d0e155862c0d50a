"""Writing a result back into its glTF input: new positions and normals in the input's own
document and buffers (``mideform.io.gltf`` says what is kept byte for byte).

``normal_sums`` (area-weighted vertex normals), ``free_name`` and ``copy_beside`` (a written
document's file names) also serve ``remeshed_gltf``, which writes a new document for a new mesh.
"""
from __future__ import annotations

import copy
import json
import struct
import urllib.parse
from pathlib import Path

import numpy as np

from .atomic import atomic_write_bytes
from .errors import MeshError
from .gltf_format import FLOAT, GLB_BIN, GLB_JSON, GLB_MAGIC, Block, GltfSource, transform

__all__ = ["write_gltf_like", "gltf_written", "normal_sums", "free_name", "copy_beside"]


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
        local = transform(np.linalg.inv(b.world), P[b.start : b.start + b.count]).astype("<f4")
        positions[(b.node, b.accessor)] = out.vec3(b.accessor, "POSITION", local)
    sums = normal_sums(P, source.F_split)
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
        local = transform(np.linalg.inv(b.world), P[rows]).astype("<f4").astype(np.float64)
        back[rows] = transform(b.world, local)
    first = np.full(len(source.V), -1, dtype=np.int64)
    order = np.arange(len(P))[::-1]
    first[source.split_to_file[order]] = order  # the last write wins: the first copy in the file
    return back[first]


def normal_sums(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n,3): at each vertex, the sum of its faces' cross products (area-weighted normals)."""
    N = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    S = np.zeros_like(P)
    for c in range(3):
        np.add.at(S, F[:, c], N)
    return S


def _new_normals(block: Block, N_old: np.ndarray, sums: np.ndarray, split_to_file: np.ndarray) -> np.ndarray:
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
    local = W[:, 0:1] * A[0] + W[:, 1:2] * A[1] + W[:, 2:3] * A[2]  # (Aᵀ n)ᵀ = nᵀ A, element-wise as transform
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
        acc = {"componentType": FLOAT, "count": int(len(values)), "type": "VEC3"}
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
        return (given.get("componentType") == FLOAT and given.get("type") == "VEC3" and "sparse" not in given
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
                    buffer["uri"] = free_name(doc, f"{path.stem}.bin")
                    atomic_write_bytes(path.parent / buffer["uri"], bytes(self.buffers[0]))
            elif uri is not None and not uri.startswith("data:"):
                buffer["uri"] = copy_beside(uri, source_dir, path.parent, self.buffers[i])
        for image in doc.get("images") or []:
            uri = image.get("uri")
            if uri is not None and not uri.startswith("data:"):
                image["uri"] = copy_beside(uri, source_dir, path.parent)
        text = json.dumps(doc, ensure_ascii=False, separators=(",", ":") if glb else None, indent=None if glb else 2)
        if not glb:
            atomic_write_bytes(path, (text + "\n").encode("utf-8"))
            return
        body = text.encode("utf-8")
        body += b" " * (-len(body) % 4)
        data = bytes(self.buffers[0]) + b"\0" * (-len(self.buffers[0]) % 4)
        chunks = struct.pack("<II", len(body), GLB_JSON) + body + struct.pack("<II", len(data), GLB_BIN) + data
        atomic_write_bytes(path, GLB_MAGIC + struct.pack("<II", 2, 12 + len(chunks)) + chunks)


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


def free_name(doc: dict, name: str) -> str:
    """``name``, or ``<stem>_<k><suffix>`` where another buffer or image of ``doc`` already uses it."""
    taken = {x.get("uri") for x in (doc.get("buffers") or [])[1:] + (doc.get("images") or [])}
    stem, suffix, k = Path(name).stem, Path(name).suffix, 1
    while name in taken:
        name, k = f"{stem}_{k}{suffix}", k + 1
    return name


def copy_beside(uri: str, source_dir: Path, out_dir: Path, data: bytes | None = None) -> str:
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
