"""A glTF document for a remeshed result: the new triangles, with the input's materials, UVs and colours.

A remeshed result no longer has the input's connectivity, so ``gltf_write`` (new positions in the
input's own buffers) cannot carry it; ``write_remeshed_gltf`` writes a new document instead, for a
``.glb`` or ``.gltf`` path (``remeshed_writers.write_remeshed_mesh`` calls it, after the transfer
described there has given each new face its source face P and its corners' coordinates β on P).

What it holds: one node (identity: V is in the scene's frame), one mesh, a primitive per (material,
attribute set) of the faces' P, with POSITION, NORMAL (area-weighted: seams smooth, hard edges lost)
and P's primitives' TEXCOORD_n and COLOR_n, each Σ_i β_i x_i of P's per-corner values x_i, or P's own
float32 value where β is one-hot; a glTF vertex per distinct (vertex, values). The materials, textures,
samplers and images are the input's (bytes in buffer views copied unchanged, external files beside the
result, data: URIs kept), and the extensions they use are kept in ``extensionsUsed`` and
``extensionsRequired``. Not carried: node hierarchy and transforms, cameras, lights, animations,
TANGENT, custom attributes, root extensions (skins, morph targets and compression are refused at load).
"""
from __future__ import annotations

import copy
import json
import struct
from pathlib import Path

import numpy as np

from .atomic import atomic_write_bytes
from .errors import MeshError
from .gltf_format import FAN, FLOAT, GLB_BIN, GLB_JSON, GLB_MAGIC, STRIP, TRIANGLES, GltfSource
from .gltf_read import accessor, primitive_triangles
from .gltf_write import copy_beside, free_name

__all__ = ["write_remeshed_gltf"]


def write_remeshed_gltf(path, source: GltfSource, V, F, *, N, P, beta, pick) -> None:
    """Write a new glTF document of triangles F on V, with materials and attributes from source faces P.

    The arrays are as ``remeshed_writers.write_remeshed_mesh`` checks and transfers them; that is the
    entry point, this the glTF half of it (see top).

    Parameters
    ----------
    path : str or Path
        ``.glb`` (one file) or ``.gltf`` (with ``<stem>.bin`` beside it). Every write is atomic.
    source : GltfSource
        The input, as ``read_gltf`` read it (``LoadedMesh.gltf``).
    V : (n',3) float64 array
        New positions, in the scene's frame.
    F : (m',3) int64 array
        New triangles, indexing ``V``.
    N : (n',3) float64 array
        Unit vertex normals of V and F.
    P : (m',) int64 array
        Each new face's source face, an index into ``source.F_split`` (the file's triangles, in order).
    beta : (m',3,3) float64 array
        Each new corner's coordinates on its face's P (rows sum to 1).
    pick : (m',3) int64 array
        Which of P's corners a corner's β is exactly (one-hot), else -1: that corner's own values are
        written, not computed.

    Raises
    ------
    MeshError
        The source's primitives no longer match the mesh that was read.
    """
    path = Path(path)
    material, attributes = _gltf_corners(source)
    rows, which, own = np.arange(len(F))[:, None], np.maximum(pick, 0), (pick >= 0)[:, :, None]
    carried = {}  # (name, width) -> ((m',3,width) values at the new corners, (m',) whether P has them)
    for key, (values, has) in attributes.items():
        X = values[P]  # (m',3,width): P's corners
        carried[key] = (np.where(own, X[rows, which], np.einsum("mci,miw->mcw", beta, X)), has[P])  # own: P's value
    doc = {"asset": copy.deepcopy(source.document.get("asset", {"version": "2.0"}))}
    doc.update({k: copy.deepcopy(source.document[k]) for k in ("materials", "textures", "samplers")
                if source.document.get(k)})
    out = _Buffer(doc)
    signature = np.column_stack([material[P]] + [has.astype(np.int64) for _, has in carried.values()])
    primitives = []
    for group in np.unique(signature, axis=0):  # one primitive per material and attribute set
        faces = np.flatnonzero((signature == group).all(axis=1))
        keys = [key for key, on in zip(carried, group[1:]) if on]
        prim = _primitive(out, V, N, F[faces], {key: carried[key][0][faces] for key in keys})
        if group[0] >= 0:
            prim["material"] = int(group[0])
        primitives.append(prim)
    images = _images(source, out, path)
    if images:
        doc["images"] = images
    name = source.document["meshes"][source.draws[0][1]].get("name") if source.draws else None
    doc["meshes"] = [{"primitives": primitives, **({"name": name} if name else {})}]
    doc["nodes"], doc["scenes"], doc["scene"] = [{"mesh": 0}], [{"nodes": [0]}], 0
    found = _extension_names([doc.get(k) for k in ("materials", "textures", "samplers", "images")])
    for key in ("extensionsUsed", "extensionsRequired"):
        used = [e for e in source.document.get(key) or [] if e in found]
        if used:
            doc[key] = used
    _write_container(path, doc, bytes(out.data))


def _gltf_corners(source: GltfSource) -> tuple[np.ndarray, dict]:
    """Per source triangle (``GltfSource.F_split`` order): its primitive's material (m,) (-1: none), and
    {(attribute, width): ((m,3,width) float64 per-corner values, (m,) bool whether its primitive has it)}
    for the TEXCOORD_n and COLOR_n attributes; the primitives replayed in the reader's order."""
    doc, buffers, label = source.document, source.buffers, str(source.path)
    blocks = {(b.node, b.accessor): b for b in source.blocks}
    m = len(source.F_split)
    material, attributes, rows = np.full(m, -1, dtype=np.int64), {}, []
    start = 0
    for node_index, mesh_index in source.draws:
        for k, prim in enumerate(doc["meshes"][mesh_index].get("primitives", [])):
            mode = int(prim.get("mode", TRIANGLES))
            if mode not in (TRIANGLES, STRIP, FAN):
                continue
            block = blocks[(node_index, int(prim["attributes"]["POSITION"]))]
            what = f"primitive {k} of mesh {mesh_index}"
            T = primitive_triangles(doc, buffers, prim, mode, block.count, what, label)
            if np.linalg.det(block.world[:3, :3]) < 0:  # as the reader turned them
                T = T[:, [0, 2, 1]]
            faces = slice(start, start + len(T))
            material[faces] = prim.get("material", -1)
            for name, index in prim["attributes"].items():
                if name.startswith(("TEXCOORD_", "COLOR_")):
                    X = accessor(doc, buffers, int(index), label, f"the {name} of {what}").astype(np.float64)
                    if len(X) != block.count:
                        continue  # damaged: not carried
                    values, has = attributes.setdefault((name, X.shape[1]), (np.zeros((m, 3, X.shape[1])),
                                                                             np.zeros(m, dtype=bool)))
                    values[faces], has[faces] = X[T], True
            rows.append(T + block.start)
            start += len(T)
    if start != m or not (np.concatenate(rows) == source.F_split).all():
        raise MeshError(f"{label}: its primitives no longer match the mesh that was read: rerun on the file")
    return material, attributes


class _Buffer:
    """Buffer 0 of a new document: ``view`` appends bytes as a buffer view, ``accessor`` an array."""

    def __init__(self, doc: dict):
        self.doc, self.data = doc, bytearray()
        doc["bufferViews"], doc["accessors"] = [], []

    def view(self, data: bytes, target: int | None = None) -> int:
        self.data.extend(b"\0" * (-len(self.data) % 4))
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(data)}
        self.doc["bufferViews"].append(view if target is None else dict(view, target=target))
        self.data.extend(data)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, values: np.ndarray, bounds: bool = False) -> int:
        """Accessor of (count,) uint32 indices or (count,width) float32 values (min and max with ``bounds``)."""
        scalar = values.ndim == 1
        acc = {"bufferView": self.view(np.ascontiguousarray(values).tobytes(), 34963 if scalar else 34962),
               "componentType": 5125 if scalar else FLOAT, "count": int(len(values)),
               "type": "SCALAR" if scalar else f"VEC{values.shape[1]}"}
        if bounds:
            acc["min"], acc["max"] = values.min(axis=0).tolist(), values.max(axis=0).tolist()
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1


def _primitive(out: _Buffer, V, N, F, carried: dict) -> dict:
    """A primitive of triangles F (k,3) on V with normals N and {(name, width): (k,3,width) corner values}:
    a glTF vertex per distinct (vertex, values), in the order the triangles first use them."""
    columns = [F.reshape(-1, 1).astype(np.float64)]
    columns += [values.reshape(-1, width).astype("<f4").astype(np.float64) for (_, width), values in carried.items()]
    table = np.hstack(columns)  # one row per corner: its vertex, then its values as float32 holds them
    _, first, inverse = np.unique(table, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    rows = table[first[order]]
    vertex = rows[:, 0].astype(np.int64)
    attributes = {"POSITION": out.accessor(V[vertex].astype("<f4"), bounds=True),
                  "NORMAL": out.accessor(N[vertex].astype("<f4"))}
    col = 1
    for name, width in carried:
        attributes[name] = out.accessor(rows[:, col:col + width].astype("<f4"))
        col += width
    return {"attributes": attributes, "indices": out.accessor(rank[np.asarray(inverse).ravel()].astype("<u4"))}


def _images(source: GltfSource, out: _Buffer, path: Path) -> list:
    """The input's images, in order: those in buffer views copied byte for byte into ``out``, external
    files copied beside ``path``, data: URIs kept."""
    images = copy.deepcopy(source.document.get("images") or [])
    for image in images:
        if "bufferView" in image:
            v = source.document["bufferViews"][image["bufferView"]]
            start = int(v.get("byteOffset", 0))
            image["bufferView"] = out.view(source.buffers[v["buffer"]][start:start + int(v["byteLength"])])
        elif image.get("uri") is not None and not image["uri"].startswith("data:"):
            image["uri"] = copy_beside(image["uri"], source.path.parent, path.parent)
    return images


def _extension_names(node) -> set:
    """The names of every ``extensions`` object's members under ``node`` (dicts and lists)."""
    if isinstance(node, dict):
        return set(node.get("extensions") or {}).union(*map(_extension_names, node.values()))
    return set().union(*map(_extension_names, node)) if isinstance(node, list) else set()


def _write_container(path: Path, doc: dict, blob: bytes) -> None:
    """``doc`` with ``blob`` as buffer 0: one GLB, or a .gltf with ``<stem>.bin`` beside it."""
    doc["buffers"] = [{"byteLength": len(blob)}]
    if path.suffix.lower() != ".glb":
        doc["buffers"][0]["uri"] = free_name(doc, f"{path.stem}.bin")
        atomic_write_bytes(path.parent / doc["buffers"][0]["uri"], blob)
        atomic_write_bytes(path, (json.dumps(doc, ensure_ascii=False, indent=2) + "\n").encode("utf-8"))
        return
    body = json.dumps(doc, ensure_ascii=False, separators=(",", ":")).encode("utf-8")
    body += b" " * (-len(body) % 4)
    data = blob + b"\0" * (-len(blob) % 4)
    chunks = struct.pack("<II", len(body), GLB_JSON) + body + struct.pack("<II", len(data), GLB_BIN) + data
    atomic_write_bytes(path, GLB_MAGIC + struct.pack("<II", 2, 12 + len(chunks)) + chunks)
