"""mideform.io.gltf: glTF and GLB read as one welded mesh in the scene's frame, written back into the
input's own file, and one line for each file it refuses.

Every file is built here with pygltflib and numpy (a second implementation: results are read back
with it too); the texture is an 8×8 PNG made with zlib.
"""
from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pygltflib as g
import pytest
from test_mesh import assert_mesh_error

from mideform.geometry import normalize
from mideform.io import MeshError, load_mesh
from mideform.run.outputs import result_name, write_mesh_outputs, write_result_mesh

# a unit box as glTF stores it: 4 vertices per side (24), split at every edge by normals and UVs
CORNERS = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float64)
SIDES = [(0, 1, 3, 2, [-1, 0, 0]), (4, 6, 7, 5, [1, 0, 0]), (0, 4, 5, 1, [0, -1, 0]),
         (2, 3, 7, 6, [0, 1, 0]), (0, 2, 6, 4, [0, 0, -1]), (1, 5, 7, 3, [0, 0, 1])]


def png_bytes(size: int = 8) -> bytes:
    """An RGB checker PNG, size × size."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return len(data).to_bytes(4, "big") + kind + data + zlib.crc32(kind + data).to_bytes(4, "big")

    pixels = (np.indices((size, size)).sum(0) % 2 * 255).astype(np.uint8)
    rows = b"".join(b"\0" + bytes(np.repeat(row, 3)) for row in pixels)
    ihdr = size.to_bytes(4, "big") * 2 + bytes([8, 2, 0, 0, 0])
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b"")


def box_arrays():
    """(24,3) positions, (24,3) normals, (24,2) UVs, (24,4) tangents (float32), (36,) uint16 indices."""
    P, N, UV, I = [], [], [], []
    for a, b, c, d, n in SIDES:
        base = len(P)
        P += [CORNERS[i] for i in (a, b, c, d)]
        N += [n] * 4
        UV += [[0, 0], [1, 0], [1, 1], [0, 1]]
        I += [base, base + 1, base + 2, base, base + 2, base + 3]
    T = np.tile([1, 0, 0, 1], (24, 1))
    return (np.array(P, "f4"), np.array(N, "f4"), np.array(UV, "f4"), T.astype("f4"), np.array(I, "u2"))


class Builder:
    """A pygltflib document over one binary blob: ``add`` appends data as an accessor."""

    def __init__(self):
        self.doc = g.GLTF2(scene=0, scenes=[g.Scene(nodes=[])], asset=g.Asset(generator="mideform tests"))
        self.blob = bytearray()

    def view(self, data: bytes) -> int:
        self.blob += b"\0" * (-len(self.blob) % 4)
        self.doc.bufferViews.append(g.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=len(data)))
        self.blob += data
        return len(self.doc.bufferViews) - 1

    def add(self, array, type_: str, **fields) -> int:
        array = np.ascontiguousarray(array)
        component = {"f4": 5126, "u2": 5123, "u4": 5125, "u1": 5121, "i2": 5122}[array.dtype.str[1:]]
        acc = g.Accessor(bufferView=self.view(array.tobytes()), componentType=component, count=len(array),
                         type=type_, **fields)
        if type_ == "VEC3" and "min" not in fields:
            acc.min, acc.max = array.min(0).tolist(), array.max(0).tolist()
        self.doc.accessors.append(acc)
        return len(self.doc.accessors) - 1

    def box_mesh(self, name: str = "box", textured: bool = True) -> int:
        P, N, UV, T, I = box_arrays()
        attributes = g.Attributes(POSITION=self.add(P, "VEC3"), NORMAL=self.add(N, "VEC3"))
        material = None
        if textured:
            attributes.TEXCOORD_0 = self.add(UV, "VEC2")
            attributes.TANGENT = self.add(T, "VEC4")
            self.doc.images.append(g.Image(bufferView=self.view(png_bytes()), mimeType="image/png"))
            self.doc.samplers.append(g.Sampler(magFilter=9728, minFilter=9728))
            self.doc.textures.append(g.Texture(source=len(self.doc.images) - 1, sampler=0))
            self.doc.materials.append(g.Material(name="checker", pbrMetallicRoughness=g.PbrMetallicRoughness(
                baseColorTexture=g.TextureInfo(index=len(self.doc.textures) - 1), metallicFactor=0)))
            material = len(self.doc.materials) - 1
        prim = g.Primitive(attributes=attributes, indices=self.add(I, "SCALAR"), material=material)
        self.doc.meshes.append(g.Mesh(name=name, primitives=[prim]))
        return len(self.doc.meshes) - 1

    def node(self, root: bool = True, **fields) -> int:
        self.doc.nodes.append(g.Node(**fields))
        if root:
            self.doc.scenes[0].nodes.append(len(self.doc.nodes) - 1)
        return len(self.doc.nodes) - 1

    def glb(self, path: Path) -> Path:
        self.doc.buffers = [g.Buffer(byteLength=len(self.blob))]
        self.doc.set_binary_blob(bytes(self.blob))
        path.write_bytes(b"".join(self.doc.save_to_bytes()))
        return path

    def gltf(self, path: Path) -> Path:
        """A .gltf with its buffer in ``<stem>.bin`` beside it."""
        self.doc.buffers = [g.Buffer(byteLength=len(self.blob), uri=f"{path.stem}.bin")]
        (path.parent / f"{path.stem}.bin").write_bytes(bytes(self.blob))
        path.write_text(self.doc.gltf_to_json())
        return path


def textured_box(path: Path, **node) -> Path:
    b = Builder()
    b.node(mesh=b.box_mesh(), **node)
    return b.glb(path)


def read_back(path: Path):
    """(pygltflib document, its buffer 0 bytes, accessor reader) of a written GLB or glTF."""
    doc = g.GLTF2.load(str(path))
    blob = doc.binary_blob() if path.suffix == ".glb" else (path.parent / doc.buffers[0].uri).read_bytes()

    def accessor(i: int) -> np.ndarray:
        a = doc.accessors[i]
        v = doc.bufferViews[a.bufferView]
        dtype = np.dtype({5126: "<f4", 5123: "<u2", 5125: "<u4"}[a.componentType])
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[a.type]
        stride = v.byteStride or dtype.itemsize * width
        return np.ndarray((a.count, width), dtype, blob, (v.byteOffset or 0) + (a.byteOffset or 0),
                          (stride, dtype.itemsize)).copy()

    return doc, blob, accessor


def view_bytes(doc, blob: bytes, view: int) -> bytes:
    v = doc.bufferViews[view]
    return bytes(blob[(v.byteOffset or 0) : (v.byteOffset or 0) + v.byteLength])


def glb_json(path: Path) -> dict:
    data = path.read_bytes()
    (size,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20 : 20 + size])


def world_positions(path: Path) -> list[np.ndarray]:
    """Each drawn primitive's POSITION in the scene's frame, read with pygltflib (not mideform)."""
    doc, _, accessor = read_back(path)
    out = []

    def visit(i, parent):
        n = doc.nodes[i]
        if n.matrix:
            M = np.array(n.matrix, float).reshape(4, 4).T
        else:
            M = np.eye(4)
            x, y, z, w = n.rotation or [0, 0, 0, 1]
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            M[:3, :3] = R * (n.scale or [1, 1, 1])
            M[:3, 3] = n.translation or [0, 0, 0]
        M = parent @ M
        if n.mesh is not None:
            for p in doc.meshes[n.mesh].primitives:
                local = accessor(p.attributes.POSITION).astype(float)
                out.append(local @ M[:3, :3].T + M[:3, 3])
        for c in n.children or []:
            visit(c, M)

    for r in doc.scenes[doc.scene or 0].nodes:
        visit(r, np.eye(4))
    return out


# ---------------------------------------------------------------------------------------------
# reading


def test_box_is_welded_to_its_eight_corners(tmp_path):
    m = load_mesh(textured_box(tmp_path / "box.glb"))
    assert (m.format, m.n_file_verts, len(m.V), len(m.F)) == ("glb", 8, 8, 12)
    assert sorted(map(tuple, m.V)) == sorted(map(tuple, CORNERS))
    np.testing.assert_array_equal(m.V[0], CORNERS[0])  # in the order the file first uses them
    r = m.report
    assert (r["file_vertices"], r["welded_vertices"], r["components"], r["boundary_edges"]) == (24, 16, 1, 0)
    assert r["duplicate_vertices"] == 0 and r["non_manifold_edges"] == 0
    assert m.gltf.n_split == 24 and (m.gltf.V_split == m.V_file[m.gltf.split_to_file]).all()
    igl_volume = np.einsum("ij,ij->i", m.V[m.F[:, 0]], np.cross(m.V[m.F[:, 1]], m.V[m.F[:, 2]])).sum() / 6
    assert igl_volume == pytest.approx(1.0)  # faces turn outwards
    assert load_mesh(Path(__file__).parent / "data" / "mesh" / "good" / "triangle.obj").gltf is None


def two_nodes(tmp_path: Path, name: str = "two.glb") -> tuple[Path, list[np.ndarray]]:
    """A box under a rotated, scaled, moved node and a second box under a child node with a matrix;
    returns the file and the boxes' 24 positions in the scene's frame, worked out by hand."""
    b = Builder()
    P = box_arrays()[0].astype(float)
    # rotation 180° about z (quaternion 0 0 1 0), scale 2, then translation (1, 2, 3)
    b.node(mesh=b.box_mesh("a"), rotation=[0, 0, 1, 0], scale=[2, 2, 2], translation=[1, 2, 3])
    world_a = P * [-2, -2, 2] + [1, 2, 3]
    # parent: translation (0, 0, -4); child matrix: 90° about x, then translation (8, 0, 0)
    child = b.node(root=False, mesh=b.box_mesh("b", textured=False),
                   matrix=[1, 0, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0, 8, 0, 0, 1])
    b.node(translation=[0, 0, -4], children=[child])
    world_b = np.column_stack([P[:, 0] + 8, -P[:, 2], P[:, 1] - 4])
    return b.glb(tmp_path / name), [world_a, world_b]


def test_two_meshes_are_one_mesh_in_the_scene_frame(tmp_path):
    path, (world_a, world_b) = two_nodes(tmp_path)
    m = load_mesh(path)
    np.testing.assert_array_equal(m.gltf.V_split, np.vstack([world_a, world_b]))
    assert (len(m.V), len(m.F), m.report["components"]) == (16, 24, 2)
    for part in world_positions(path):  # pygltflib's reading and ours agree on the scene's frame
        assert {tuple(p) for p in part} <= {tuple(p) for p in m.V}


def test_instances_are_parts_and_are_written_as_copies(tmp_path):
    b = Builder()
    mesh = b.box_mesh()
    b.node(mesh=mesh)
    b.node(mesh=mesh, translation=[5, 0, 0])
    m = load_mesh(b.glb(tmp_path / "twice.glb"))
    assert (len(m.V), m.report["components"], m.report["file_vertices"]) == (16, 2, 48)
    V_new = m.V * [1, 3, 1]
    write_result_mesh(tmp_path / "out.glb", m, m.to_file_order(V_new))
    doc = glb_json(tmp_path / "out.glb")
    assert [n["mesh"] for n in doc["nodes"]] == [0, 1] and len(doc["meshes"]) == 2
    a, c = doc["meshes"][0]["primitives"][0], doc["meshes"][1]["primitives"][0]
    assert a["indices"] == c["indices"] and a["material"] == c["material"]  # the copy shares all but positions
    assert a["attributes"]["TEXCOORD_0"] == c["attributes"]["TEXCOORD_0"]
    assert a["attributes"]["POSITION"] != c["attributes"]["POSITION"]
    np.testing.assert_array_equal(load_mesh(tmp_path / "out.glb").V, V_new)


def test_strips_and_fans_are_triangles_facing_the_same_way(tmp_path):
    b = Builder()
    quad = b.add(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "f4"), "VEC3")
    strip = g.Primitive(attributes=g.Attributes(POSITION=quad), mode=5)  # (0 1 2), (1 3 2) as the spec writes strips
    fan = g.Primitive(attributes=g.Attributes(POSITION=quad), indices=b.add(np.array([0, 1, 3, 2], "u2"), "SCALAR"),
                      mode=6)
    b.doc.meshes.append(g.Mesh(primitives=[strip, fan]))
    b.node(mesh=0)
    m = load_mesh(b.glb(tmp_path / "strips.glb"))
    np.testing.assert_array_equal(m.F_file, [[0, 1, 2], [1, 3, 2], [1, 3, 0], [3, 2, 0]])
    V, F = m.V_file, m.F_file
    assert (np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])[:, 2] > 0).all()


def test_sparse_and_quantised_positions_and_a_mirror(tmp_path):
    b = Builder()
    P = box_arrays()[0]
    base = b.add((P * 32767).astype("i2"), "VEC3", normalized=True)  # KHR_mesh_quantization
    b.doc.extensionsUsed = b.doc.extensionsRequired = ["KHR_mesh_quantization"]
    values = np.arange(12, dtype="f4").reshape(4, 3) + 1
    rows = b.view(np.array([0, 5, 6, 23], "u2").tobytes())
    sparse = g.Accessor(componentType=5126, count=24, type="VEC3", sparse=g.Sparse(  # zeros but 4 rows
        count=4, indices=g.AccessorSparseIndices(bufferView=rows, componentType=5123),
        values=g.AccessorSparseValues(bufferView=b.view(values.tobytes()))))
    b.doc.accessors.append(sparse)
    sparse = len(b.doc.accessors) - 1
    indices = b.add(box_arrays()[4], "SCALAR")
    b.doc.meshes += [g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=a), indices=indices)])
                     for a in (base, sparse)]
    b.node(mesh=0, scale=[-1, 1, 1])  # a mirror: its triangles are turned to face outwards
    b.node(mesh=1, translation=[3, 0, 0])
    m = load_mesh(b.glb(tmp_path / "packed.glb"))
    np.testing.assert_array_equal(m.gltf.V_split[:24], P * [-1, 1, 1])
    expected = np.zeros((24, 3))
    expected[[0, 5, 6, 23]] = values
    np.testing.assert_array_equal(m.gltf.V_split[24:], expected + [3, 0, 0])
    V, F = m.gltf.V_split, m.gltf.F_split[:12]
    assert np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6 == pytest.approx(1.0)
    write_result_mesh(tmp_path / "out.glb", m, m.to_file_order(m.V * 2))  # quantised and sparse written as floats
    np.testing.assert_array_equal(load_mesh(tmp_path / "out.glb").gltf.V_split, m.gltf.V_split * 2)


# ---------------------------------------------------------------------------------------------
# writing


def test_textured_box_round_trip_keeps_uvs_images_and_materials(tmp_path):
    path = textured_box(tmp_path / "box.glb")
    m = load_mesh(path)
    V_new = m.V * [1.0, 2.0, 1.0] + [0.5, 0.0, 0.0]  # a tall box, exactly representable
    V_unit, transform = normalize(m.V)
    paths = write_mesh_outputs(tmp_path / "run", m, transform, V_unit, transform.apply(V_new))
    assert result_name(m) == "result.glb" and paths["result"] == tmp_path / "run" / "result.glb"
    assert all(p.is_file() for p in paths.values())
    before, b_blob, b_acc = read_back(path)
    after, a_blob, a_acc = read_back(paths["result"])
    old, new = before.meshes[0].primitives[0], after.meshes[0].primitives[0]
    np.testing.assert_array_equal(a_acc(new.attributes.TEXCOORD_0), b_acc(old.attributes.TEXCOORD_0))
    assert view_bytes(after, a_blob, after.accessors[new.attributes.TEXCOORD_0].bufferView) == \
        view_bytes(before, b_blob, before.accessors[old.attributes.TEXCOORD_0].bufferView)
    image_before = view_bytes(before, b_blob, before.images[0].bufferView)
    assert view_bytes(after, a_blob, after.images[0].bufferView) == image_before == png_bytes()
    assert view_bytes(after, a_blob, after.accessors[new.indices].bufferView) == \
        view_bytes(before, b_blob, before.accessors[old.indices].bufferView)
    raw_before, raw_after = glb_json(path), glb_json(paths["result"])
    for key in ("materials", "textures", "samplers", "images", "nodes", "scenes", "asset"):
        assert raw_after[key] == raw_before[key], key
    assert new.attributes.TANGENT is None and new.attributes.POSITION == old.attributes.POSITION  # in place
    positions = a_acc(new.attributes.POSITION)
    np.testing.assert_array_equal(positions, box_arrays()[0] * [1, 2, 1] + [0.5, 0, 0])
    assert after.accessors[new.attributes.POSITION].min == [0.5, 0.0, 0.0]
    assert after.accessors[new.attributes.POSITION].max == [1.5, 2.0, 1.0]
    np.testing.assert_array_equal(a_acc(new.attributes.NORMAL), box_arrays()[1])  # still flat, still outwards
    again = load_mesh(paths["result"])
    np.testing.assert_array_equal(again.V, V_new)
    np.testing.assert_array_equal(again.F, m.F)
    np.testing.assert_array_equal(load_mesh(paths["source_ply"]).V_file, m.V_file)  # the welded mesh


def test_two_nodes_move_as_one_object_in_their_frames(tmp_path):
    path, _ = two_nodes(tmp_path)
    m = load_mesh(path)
    A, t = np.diag([0.5, 2.0, 1.0]), np.array([0.25, -1.0, 4.0])  # exact in float32 through these transforms
    write_result_mesh(tmp_path / "out.glb", m, m.to_file_order(m.V @ A.T + t))
    again = load_mesh(tmp_path / "out.glb")
    np.testing.assert_array_equal(again.V, m.V @ A.T + t)
    assert glb_json(tmp_path / "out.glb")["nodes"] == glb_json(path)["nodes"]  # transforms stay
    _, _, accessor = read_back(tmp_path / "out.glb")
    P = box_arrays()[0].astype(float)
    # node a (x -> R·2x + (1,2,3), R = diag(-1,-1,1)): local' = inv(node)(A·node(P) + t)
    expected_a = ((P * [-2, -2, 2] + [1, 2, 3]) @ A.T + t - [1, 2, 3]) / [-2, -2, 2]
    np.testing.assert_array_equal(accessor(0), expected_a)
    parts = world_positions(tmp_path / "out.glb")
    np.testing.assert_array_equal(np.vstack(parts), m.gltf.V_split @ A.T + t)


@pytest.mark.parametrize("seam", ["smooth", "hard"])
def test_normals_keep_smooth_seams_smooth_and_hard_edges_hard(tmp_path, seam):
    # two triangles folded along the edge (0,0,0)-(1,0,0), which is split: a UV seam or a hard edge
    P = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [1, 0, 0], [0, 0, 0], [0.5, -1, 1]], "f4")
    cross_a, cross_b = np.array([0, 0, 1.0]), np.array([0, 1.0, 1])  # the faces' (p1-p0)×(p2-p0)
    face_a, face_b = cross_a, cross_b / np.sqrt(2)
    smooth = (cross_a + cross_b) / np.sqrt(5)  # area-weighted: the cross products summed
    N = np.array([face_a, face_a, face_a, face_b, face_b, face_b], "f4")
    if seam == "smooth":
        N[[0, 1, 3, 4]] = smooth
    b = Builder()
    prim = g.Primitive(attributes=g.Attributes(POSITION=b.add(P, "VEC3"), NORMAL=b.add(N, "VEC3")))
    b.doc.meshes.append(g.Mesh(primitives=[prim]))
    b.node(mesh=0, scale=[1, 1, -1])  # a mirror, too: normals go back to the node's frame
    m = load_mesh(b.glb(tmp_path / "fold.glb"))
    assert len(m.V) == 4
    write_result_mesh(tmp_path / "out.glb", m, m.V_file)
    written = read_back(tmp_path / "out.glb")[2](1)
    np.testing.assert_allclose(written, N, atol=1e-6)  # the same shape: the file's own normals again


def test_split_copies_keep_one_position(tmp_path):
    path, _ = two_nodes(tmp_path)
    m = load_mesh(path)
    V_new = m.V + np.random.default_rng(0).normal(size=m.V.shape)
    write_result_mesh(tmp_path / "out.glb", m, m.to_file_order(V_new))
    written = np.vstack(world_positions(tmp_path / "out.glb"))
    for k in range(len(m.V)):
        copies = written[m.gltf.split_to_file == k]
        assert len(copies) == 3 and (np.ptp(copies, axis=0) <= 1e-12 * (1 + np.abs(copies).max())).all()
    in_file = read_back(tmp_path / "out.glb")[2](0)  # one node: its copies are bit-identical in the file
    for k in np.unique(m.gltf.split_to_file[:24]):
        assert len(np.unique(in_file[m.gltf.split_to_file[:24] == k], axis=0)) == 1


def test_gltf_with_external_buffer_and_image(tmp_path):
    b = Builder()
    b.node(mesh=b.box_mesh())
    b.doc.images[0] = g.Image(uri="tex/checker%20one.png")
    (tmp_path / "in" / "tex").mkdir(parents=True)
    (tmp_path / "in" / "tex" / "checker one.png").write_bytes(png_bytes())
    path = b.gltf(tmp_path / "in" / "box.gltf")
    m = load_mesh(path)
    assert (m.format, len(m.V)) == ("gltf", 8)
    V_unit, transform = normalize(m.V)
    paths = write_mesh_outputs(tmp_path / "run", m, transform, V_unit, transform.apply(m.V * [1, 2, 1]))
    out = tmp_path / "run" / "result.gltf"
    assert paths["result"] == out and (tmp_path / "run" / "result.bin").is_file()
    assert (tmp_path / "run" / "tex" / "checker one.png").read_bytes() == png_bytes()
    doc = json.loads(out.read_text())
    assert doc["buffers"][0]["uri"] == "result.bin" and doc["images"] == [{"uri": "tex/checker%20one.png"}]
    np.testing.assert_array_equal(load_mesh(out).V, m.V * [1, 2, 1])
    write_result_mesh(tmp_path / "as.glb", m, m.V_file)  # a .gltf input written as GLB: one file, the image beside
    assert load_mesh(tmp_path / "as.glb").V.tolist() == m.V.tolist() and "uri" not in glb_json(tmp_path / "as.glb")[
        "buffers"][0]


# ---------------------------------------------------------------------------------------------
# refusals: one MeshError line naming the file, the file left as it was


def edited(tmp_path: Path, edit, name: str = "bad.glb") -> Path:
    """The textured box with ``edit(doc: dict)`` applied to its JSON (the GLB rebuilt around it)."""
    path = textured_box(tmp_path / "ok.glb")
    data = path.read_bytes()
    doc = glb_json(path)
    edit(doc)
    (size,) = struct.unpack_from("<I", data, 12)
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    rest = data[20 + size :]
    out = tmp_path / name
    header = b"glTF" + struct.pack("<II", 2, 20 + len(body) + len(rest))
    out.write_bytes(header + struct.pack("<II", len(body), 0x4E4F534A) + body + rest)
    return out


def _prim(doc):
    return doc["meshes"][0]["primitives"][0]


REFUSED = {
    "draco": (lambda d: d.update(extensionsUsed=["KHR_draco_mesh_compression"]),
              "its meshes are Draco-compressed (KHR_draco_mesh_compression)"),
    "meshopt": (lambda d: d.update(extensionsRequired=["EXT_meshopt_compression"]),
                "meshopt-compressed (EXT_meshopt_compression)"),
    "khr meshopt": (lambda d: d.update(extensionsUsed=["KHR_meshopt_compression"]), "meshopt-compressed"),
    "skin": (lambda d: (d["nodes"][0].update(skin=0), d.update(skins=[{"joints": [0]}])), "node 0 is skinned"),
    "morph targets": (lambda d: _prim(d).update(targets=[{"POSITION": 0}]), "primitive 0 of mesh 0 ('box') has "
                      "morph targets"),
    "lines": (lambda d: d["meshes"][0]["primitives"].append(dict(_prim(d), mode=1)),
              "primitive 1 of mesh 0 ('box') draws lines (mode 1), not triangles"),
    "point cloud": (lambda d: _prim(d).update(mode=0), "no triangles, its primitives draw points: mideform needs a "
                    "triangle mesh, not a point cloud"),
    "gpu instancing": (lambda d: d["nodes"][0].update(extensions={"EXT_mesh_gpu_instancing": {}}),
                       "EXT_mesh_gpu_instancing"),
    "index out of range": (lambda d: [d["accessors"][i].update(count=4) for i in range(4)],
                           "indices of primitive 0 of mesh 0 ('box') out of range [0, 4)"),
    "view past buffer": (lambda d: d["bufferViews"][0].update(byteLength=10**6), "bufferView 0 runs past the end"),
    "accessor past view": (lambda d: d["accessors"][1].update(byteOffset=8), "runs past the end of its bufferView 1"),
    "glTF 1": (lambda d: d["asset"].update(version="1.0"), "glTF version 1.0: mideform reads glTF 2.0"),
    "empty scene": (lambda d: d["scenes"][0].update(nodes=[]), "its scene draws no mesh"),
    "malformed": (lambda d: d["accessors"][0].pop("count"), "its glTF JSON is malformed (KeyError 'count')"),
    "no such mesh": (lambda d: d["nodes"][0].update(mesh=7), "it refers to mesh 7 but has 1"),
    "zero scale": (lambda d: d["nodes"][0].update(scale=[1, 0, 1]), "transform flattens its mesh"),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_refused(tmp_path, case):
    edit, fragment = REFUSED[case]
    assert_mesh_error(edited(tmp_path, edit), fragment)


def test_broken_containers_and_buffers(tmp_path):
    good = textured_box(tmp_path / "good.glb").read_bytes()
    cases = {
        "truncated.glb": (good[:-100], f"its GLB header says {len(good)} bytes but the file has {len(good) - 100}"),
        "magic.glb": (b"glTF"[::-1] + good[4:], "not a GLB file (it does not start with 'glTF')"),
        "version.glb": (good[:4] + struct.pack("<I", 1) + good[8:], "GLB version 1: mideform reads glTF 2.0"),
        "chunk.glb": (good[:8] + struct.pack("<I", len(good) - 100) + good[12:-100], "runs past the end of the file"),
        "header.glb": (good[:12], "less than a GLB header"),
        "json.glb": (good[:20] + b"?" + good[21:], "its JSON is broken (line 1 column 1: Expecting value)"),
        "nobin.glb": (None, "buffer 0 has no uri and the file has no GLB BIN chunk"),
    }
    doc = glb_json(tmp_path / "good.glb")
    body = json.dumps(doc).encode() + b" " * (-len(json.dumps(doc)) % 4)
    cases["nobin.glb"] = (b"glTF" + struct.pack("<II", 2, 20 + len(body)) + struct.pack("<II", len(body), 0x4E4F534A)
                          + body, cases["nobin.glb"][1])
    for name, (data, fragment) in cases.items():
        (tmp_path / name).write_bytes(data)
        assert_mesh_error(tmp_path / name, fragment)
    b = Builder()
    b.node(mesh=b.box_mesh(textured=False))
    path = b.gltf(tmp_path / "ext.gltf")
    (tmp_path / "ext.bin").write_bytes((tmp_path / "ext.bin").read_bytes()[:-4])
    assert_mesh_error(path, f"its buffer file 'ext.bin' has {len(b.blob) - 4} bytes but buffer 0 says {len(b.blob)}")
    (tmp_path / "ext.bin").unlink()
    assert_mesh_error(path, f"its buffer file 'ext.bin' is missing (looked for {tmp_path / 'ext.bin'})")
    (tmp_path / "bad.gltf").write_text('{"asset": {"version": "2.0"}, ')
    assert_mesh_error(tmp_path / "bad.gltf", "its JSON is broken")
    (tmp_path / "notgltf.gltf").write_text('{"hello": 1}')
    assert_mesh_error(tmp_path / "notgltf.gltf", "its JSON has no glTF 'asset'")


def test_every_truncation_loads_or_raises_mesh_error(tmp_path):
    data = textured_box(tmp_path / "box.glb").read_bytes()
    outcomes = set()
    for end in range(0, len(data), 7):  # every strict prefix (a seventh of them)
        (tmp_path / "cut.glb").write_bytes(data[:end])
        try:
            load_mesh(tmp_path / "cut.glb")
            outcomes.add("loaded")
        except MeshError:
            outcomes.add("MeshError")
    assert outcomes == {"MeshError"}  # the header's length catches every cut
    rng = np.random.default_rng(0)
    for _ in range(300):  # and a flipped byte is a mesh or one MeshError, nothing else
        flipped = bytearray(data)
        flipped[rng.integers(0, len(data))] = rng.integers(0, 256)
        (tmp_path / "flip.glb").write_bytes(bytes(flipped))
        try:
            load_mesh(tmp_path / "flip.glb")
        except MeshError:
            pass


# ---------------------------------------------------------------------------------------------
# the command line and a run


@pytest.mark.parametrize("command", ["inspect", "metrics", "render"])
def test_cli_reads_glb(capsys, tmp_path, command):
    from mideform.cli import main

    path = textured_box(tmp_path / "box.glb")
    extra = {"inspect": [], "metrics": ["--source", str(path)],
             "render": ["--out", str(tmp_path / "r"), "--res", "16", "--spp", "1"]}[command]
    assert main([command, str(path), *extra]) == 0
    out = capsys.readouterr().out
    if command == "inspect":
        report = json.loads(out)
        assert (report["vertices"], report["faces"], report["boundary_edges"]) == (8, 12, 0)
        assert report["poisson_stretch_error"] < 1e-10
    elif command == "metrics":
        report = json.loads(out)  # welded: the box's seams are no self-intersections
        assert report["vertices"] == 8 and report["self_intersections"]["pairs"] == 0
        assert report["chamfer_to_source"] < 1e-12
    else:
        assert (tmp_path / "r" / "front.png").is_file()


def test_cli_refuses_a_draco_glb_in_one_line(capsys, tmp_path):
    from mideform.cli import main

    path = edited(tmp_path, lambda d: d.update(extensionsRequired=["KHR_draco_mesh_compression"]))
    assert main(["inspect", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mideform: error: ") and "Draco" in err[0]


@pytest.mark.slow
def test_a_tiny_run_on_a_textured_glb_does_not_tear(tmp_path):
    import mideform

    path, _ = two_nodes(tmp_path)
    m = load_mesh(path)
    summary = mideform.deform(path, "a tall box", out=tmp_path / "run", preset="tiny", iters=2, figures=False,
                              progress=False)
    result = Path(summary["outputs"]["result"])
    assert result.name == "result.glb" and summary["outputs"]["best_total"].endswith("best_total.obj")
    assert (summary["mesh"]["format"], summary["mesh"]["vertices"], summary["mesh"]["file_vertices"]) == ("glb", 16, 48)
    written = np.vstack(world_positions(result))
    for k in range(len(m.V)):  # every set of split copies at one position
        copies = written[m.gltf.split_to_file == k]
        assert (np.ptp(copies, axis=0) <= 1e-6 * (1 + np.abs(copies).max())).all()
    again = load_mesh(result)
    assert again.n_file_verts == m.n_file_verts and np.array_equal(again.F_file, m.F_file)
    assert not np.array_equal(again.V, m.V)
    before, b_blob, _ = read_back(path)
    after, a_blob, _ = read_back(result)
    assert view_bytes(after, a_blob, after.images[0].bufferView) == png_bytes()
    assert glb_json(result)["materials"] == glb_json(path)["materials"]
    replay = mideform.apply(tmp_path / "run", [0.0, 1.0], tmp_path / "apply" / "box.glb", figures=False)
    assert [Path(p).name for p in replay["outputs"]] == ["box_s0.glb", "box_s1.glb"]
    np.testing.assert_allclose(load_mesh(replay["outputs"][0]).V, m.V, atol=1e-6)  # strength 0: the source
    np.testing.assert_allclose(load_mesh(replay["outputs"][1]).V, again.V, atol=1e-5)  # strength 1: the result
