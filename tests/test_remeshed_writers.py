"""mideform.io.remeshed_writers: a remeshed result in its input's format, UVs and materials carried.

Each input is built here by hand: an OBJ with two materials, a UV seam, a quad, negative indices and
``vt`` text that a writer would not produce itself; a PLY with colours; the textured glTF box of
``test_gltf``. Outputs are read back with ``load_mesh`` and, for UVs, with a reader written here
(OBJ) or pygltflib (glTF).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import pygltflib as g
from test_gltf import Builder, png_bytes, read_back, textured_box, view_bytes

from mideform.io import MeshError, load_mesh
from mideform.io.ply import ply_vertex_properties
from mideform.io.remeshed_writers import write_remeshed_mesh
from mideform.io.writers import write_ply_like

# a 2×1 strip: a red left square (two triangles, one with negative indices) and a blue right quad,
# whose UV islands meet at the seam x = 1 (vertices 2 and 5: vt 2, 3 on the left, vt 5, 8 on the right);
# the grid's (x, y) are placed in space by an affine map with unround numbers, so that a point moved
# from one face to another by least squares would not come out exact
GRID = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]], dtype=float)


def embed(xy) -> np.ndarray:
    """(k,3) points in space of grid points (k,2)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.array([0.123, -4.56, 7.89]) + xy[:, :1] * [0.31, 0.17, -0.83] + xy[:, 1:] * [-0.29, 0.91, 0.13]


STRIP_OBJ = """\
# hand-made
mtllib strip.mtl
""" + "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in embed(GRID).tolist()) + """\
vt 0 0
vt 0.50 0
vt 5e-1 1.0
vt 0 1
vt 0.6000 0
vt 1 0
vt 1 1
vt 0.6 1
vn 0 0 1
g left
usemtl red
s 1
f 1/1/1 2/2/1 5/3/1
f -6/-8/-1 -2/-6/-1 -3/-5/-1
g right
usemtl blue
f 2/5/1 3/6/1 6/7/1 5/8/1
"""
STRIP_MTL = "newmtl red\nKd 1 0 0\nnewmtl blue\nKd 0 0 1\n"


def strip(tmp_path: Path):
    (tmp_path / "strip.mtl").write_text(STRIP_MTL)
    path = tmp_path / "strip.obj"
    path.write_text(STRIP_OBJ)
    return load_mesh(path)


def obj_corners(path: Path):
    """(vt lines, (m,3) the vt line text at each triangle corner (None: no vt), (m,) material,
    mtllib lines) of an OBJ, its polygons fanned from their first corner."""
    vt, corners, materials, mtllib, material = [], [], [], [], None
    for line in path.read_text().splitlines():
        parts = line.split()
        if parts[:1] == ["vt"]:
            vt.append(line)
        elif parts[:1] == ["mtllib"]:
            mtllib.append(line)
        elif parts[:1] == ["usemtl"]:
            material = parts[1]
        elif parts[:1] == ["f"]:
            def text(corner):
                fields = corner.split("/")
                if len(fields) < 2 or not fields[1]:
                    return None
                i = int(fields[1])
                return vt[i - 1 if i > 0 else len(vt) + i]
            t = [text(c) for c in parts[1:]]
            for j in range(1, len(t) - 1):
                corners.append((t[0], t[j], t[j + 1]))
                materials.append(material)
    return vt, corners, materials, mtllib


def uv_of(text: str) -> tuple[float, float]:
    return tuple(float(x) for x in text.split()[1:3])


def one_hot(loaded) -> tuple[np.ndarray, np.ndarray]:
    """face (n,) and bary (n,3) putting each file vertex at a corner of the last face that uses it."""
    n = len(loaded.V_file)
    face, bary = np.zeros(n, dtype=np.int64), np.zeros((n, 3))
    for f, row in enumerate(loaded.F_file):
        for c, v in enumerate(row):
            face[v], bary[v] = f, np.eye(3)[c]
    return face, bary


def point_on(loaded, vertices, weights) -> tuple[int, np.ndarray]:
    """(face, bary): the point Σ weights·V[vertices] on the last source face holding all ``vertices``."""
    for f in range(len(loaded.F_file) - 1, -1, -1):
        row = list(loaded.F_file[f])
        if all(v in row for v in vertices):
            bary = np.zeros(3)
            for v, w in zip(vertices, weights):
                bary[row.index(v)] = w
            return f, bary
    raise AssertionError(f"no source face holds {vertices}")


def subdivided(loaded, targets, faces_of_midpoints=None):
    """The source with faces ``targets`` split 1-to-4 at shared edge midpoints: V, F, face, bary,
    parent, kept; a midpoint's source point lies on the last face holding its edge unless
    ``faces_of_midpoints`` {edge: face} says which."""
    V, F = loaded.V_file.copy(), loaded.F_file
    face, bary = one_hot(loaded)
    faces_of_midpoints = faces_of_midpoints or {}
    new_V, new_face, new_bary, mid = list(V), list(face), list(bary), {}

    def midpoint(a, b):
        edge = (min(a, b), max(a, b))
        if edge not in mid:
            f, w = point_on(loaded, edge, (0.5, 0.5))
            if edge in faces_of_midpoints:
                f = faces_of_midpoints[edge]
                row = list(F[f])
                w = np.zeros(3)
                w[row.index(a)] = w[row.index(b)] = 0.5
            mid[edge] = len(new_V)
            new_V.append((V[a] + V[b]) / 2)
            new_face.append(f)
            new_bary.append(w)
        return mid[edge]

    out_F, parent, kept = [], [], []
    for f, (a, b, c) in enumerate(F):
        if f not in targets:
            out_F.append((a, b, c)), parent.append(f), kept.append(f)
            continue
        ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
        for tri in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)):
            out_F.append(tri), parent.append(f), kept.append(-1)
    return (np.array(new_V), np.array(out_F), np.array(new_face), np.array(new_bary), np.array(parent),
            np.array(kept), mid)


# ---------------------------------------------------------------------------------------------
# OBJ


@pytest.mark.parametrize("parent", ["given", "unknown"])
def test_obj_identity_keeps_positions_faces_vt_text_and_materials(tmp_path, parent):
    loaded = strip(tmp_path)
    face, bary = one_hot(loaded)  # vertices 2 and 5 (the seam) put on the blue side
    m = len(loaded.F_file)
    parents = np.arange(m) if parent == "given" else np.full(m, -1)  # kept faces need no parent
    out = tmp_path / "out" / "result.obj"
    write_remeshed_mesh(out, loaded, loaded.V_file, loaded.F_file, face, bary, parents, np.arange(m))
    back = load_mesh(out)
    np.testing.assert_array_equal(back.V_file, loaded.V_file)
    np.testing.assert_array_equal(back.F_file, loaded.F_file)
    vt_in, corners_in, materials_in, mtllib_in = obj_corners(loaded.path)
    vt_out, corners_out, materials_out, mtllib_out = obj_corners(out)
    assert vt_out == vt_in  # byte-identical vt lines, in the source's order
    assert corners_out == corners_in and materials_out == materials_in == ["red"] * 2 + ["blue"] * 2
    assert mtllib_out == mtllib_in == ["mtllib strip.mtl"]
    assert out.read_text().count("\nvn ") == len(loaded.V_file)  # the input had normals: one per vertex


def test_obj_midpoints_average_their_parents_uvs_and_seams_take_their_faces_side(tmp_path):
    loaded = strip(tmp_path)
    # faces 0 = (0,1,4) red and 3 = (1,5,4) blue share the seam edge (1,4); its midpoint's source point
    # is put on the blue face, so the red children must still take the red side
    V, F, face, bary, parent, kept, mid = subdivided(loaded, {0, 3}, {(1, 4): 3})
    out = tmp_path / "result.obj"
    write_remeshed_mesh(out, loaded, V, F, face, bary, parent, kept)
    back = load_mesh(out)
    np.testing.assert_array_equal(back.V_file, V)
    np.testing.assert_array_equal(back.F_file, F)
    vt_in, corners_in, _, _ = obj_corners(loaded.path)
    _, corners, materials, _ = obj_corners(out)
    red_uv = {0: (0, 0), 1: (0.5, 0), 4: (0.5, 1)}
    blue_uv = {1: (0.6, 0), 5: (1, 1), 4: (0.6, 1)}
    for k, (tri, p) in enumerate(zip(F, parent)):
        assert materials[k] == ("red" if p in (0, 1) else "blue")
        if kept[k] >= 0:
            assert corners[k] == corners_in[kept[k]]  # the same vt text as the source's
            continue
        uv_map = red_uv if p == 0 else blue_uv
        for v, text in zip(tri, corners[k]):
            edge = next((e for e, i in mid.items() if i == v), None)
            if edge is None:  # a source vertex: the source's own vt line, verbatim
                assert text in vt_in and uv_of(text) == pytest.approx(uv_map[v], abs=0)
            else:
                expected = np.mean([uv_map[edge[0]], uv_map[edge[1]]], axis=0)
                assert uv_of(text) == tuple(expected)  # exact: moved onto the parent's corners, not projected
    seam = mid[(1, 4)]
    sides = {tuple(np.round(uv_of(t), 12)) for k, tri in enumerate(F) for v, t in zip(tri, corners[k]) if v == seam}
    assert sides == {(0.5, 0.5), (0.6, 0.5)}  # one vertex, a UV on each side of the seam


def test_obj_corner_off_its_parent_face_extrapolates_the_parents_uv_map(tmp_path):
    loaded = strip(tmp_path)
    # the grid point (0.25, 0.75) in face 1 = (0,4,3); a new face (0,1,p) of parent 0 = (0,1,4) takes face
    # 0's affine UV map (u = x/2, v = y on the red island) at it
    V = np.vstack([loaded.V_file, embed([[0.25, 0.75]])])
    face, bary = one_hot(loaded)
    face, bary = np.append(face, 1), np.vstack([bary, [0.25, 0.25, 0.5]])
    F = np.vstack([loaded.F_file[1:], [[0, 1, 6]]])
    out = tmp_path / "result.obj"
    write_remeshed_mesh(out, loaded, V, F, face, bary, np.array([1, 2, 3, 0]), np.array([1, 2, 3, -1]))
    _, corners, materials, _ = obj_corners(out)
    assert materials[-1] == "red"
    assert uv_of(corners[-1][2]) == pytest.approx((0.125, 0.75), abs=1e-12)


def test_plain_inputs_give_plain_obj(tmp_path):
    src = tmp_path / "tri.off"
    src.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n")
    bare = tmp_path / "bare.obj"
    bare.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n")
    for path in (src, bare):
        loaded = load_mesh(path)
        face, bary = one_hot(loaded)
        out = tmp_path / f"{path.stem}_result.obj"
        write_remeshed_mesh(out, loaded, loaded.V_file + 1, loaded.F_file, face, bary, np.full(2, -1))
        back = load_mesh(out)
        np.testing.assert_array_equal(back.V_file, loaded.V_file + 1)
        np.testing.assert_array_equal(back.F_file, loaded.F_file)
        assert "vt" not in out.read_text() and "usemtl" not in out.read_text()


# ---------------------------------------------------------------------------------------------
# PLY


def test_ply_properties_are_interpolated_rounded_and_clipped(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    F = np.array([[0, 1, 2], [1, 3, 2]])
    properties = {"red": np.array([200, 100, 0, 255], np.uint8), "green": np.array([0, 255, 10, 20], np.uint8),
                  "quality": np.array([1.0, 2.0, 4.0, 8.0], np.float32), "temp": np.array([-5, 5, 0, 0], np.int16)}
    write_ply_like(tmp_path / "c.ply", V, F, properties)
    loaded = load_mesh(tmp_path / "c.ply")
    face, bary = one_hot(loaded)
    out = tmp_path / "result.obj"
    write_remeshed_mesh(out, loaded, loaded.V_file, loaded.F_file, face, bary, np.arange(2), np.arange(2))
    same = ply_vertex_properties(tmp_path / "result.ply")
    assert list(same) == list(properties)
    for name, values in properties.items():
        assert same[name].dtype == values.dtype and (same[name] == values).all()
    # a midpoint of edge (0,1) and a point extrapolated past vertex 0: bary (1.5, -0.5, 0) on face 0
    V2 = np.vstack([V, [[0.5, 0, 0], [-0.5, 0, 0]]])
    face2, bary2 = np.append(face, [0, 0]), np.vstack([bary, [0.5, 0.5, 0], [1.5, -0.5, 0]])
    F2 = np.array([[0, 4, 2], [4, 1, 2], [1, 3, 2], [5, 0, 2]])
    write_remeshed_mesh(out, loaded, V2, F2, face2, bary2, np.array([0, 0, 1, 0]))
    got = ply_vertex_properties(tmp_path / "result.ply")
    assert load_mesh(out).V_file.shape == (6, 3)
    assert (list(got["red"][4:]), list(got["green"][4:])) == ([150, 250], [128, 0])  # 127.5 to even; -127.5 clips
    assert got["quality"][4:] == pytest.approx([1.5, 0.5]) and list(got["temp"][4:]) == [0, -10]


# ---------------------------------------------------------------------------------------------
# glTF


def source_corners(path: Path):
    """(m,3,3) positions and (m,3,2) UVs at the corners of the box's triangles, read with pygltflib."""
    doc, _, accessor = read_back(path)
    prim = doc.meshes[0].primitives[0]
    idx = accessor(prim.indices)[:, 0].reshape(-1, 3)
    return accessor(prim.attributes.POSITION)[idx], accessor(prim.attributes.TEXCOORD_0)[idx]


def output_corners(path: Path):
    """The same for a written result (one primitive), and its document and buffer."""
    doc, blob, accessor = read_back(path)
    assert len(doc.meshes) == 1 and len(doc.meshes[0].primitives) == 1 and doc.nodes[0].matrix is None
    prim = doc.meshes[0].primitives[0]
    idx = accessor(prim.indices)[:, 0].reshape(-1, 3)
    N = accessor(prim.attributes.NORMAL)
    assert np.allclose(np.linalg.norm(N, axis=1), 1, atol=1e-6)
    return accessor(prim.attributes.POSITION)[idx], accessor(prim.attributes.TEXCOORD_0)[idx], doc, blob


# a node turned 30° about (1, 2, 3), scaled and moved: positions in the scene's frame are not round numbers
TURNED = dict(rotation=[0.0691723, 0.1383446, 0.2075169, 0.9659258], scale=[1.3, 0.7, 2.1], translation=[0.1, -2, 3])


@pytest.mark.parametrize("suffix, node", [(".glb", {}), (".gltf", {}), (".glb", TURNED)])
def test_gltf_identity_keeps_uvs_exactly_and_the_image_bytes(tmp_path, suffix, node):
    src = textured_box(tmp_path / "box.glb", **node)
    loaded = load_mesh(src)
    face, bary = one_hot(loaded)
    m = len(loaded.F_file)
    out = tmp_path / "out" / f"result{suffix}"
    write_remeshed_mesh(out, loaded, loaded.V_file, loaded.F_file, face, bary, np.full(m, -1), np.arange(m))
    P_in, UV_in = source_corners(src)
    P_out, UV_out, doc, blob = output_corners(out)
    np.testing.assert_array_equal(P_out, loaded.V_file[loaded.F_file].astype("f4"))  # in the scene's frame
    np.testing.assert_array_equal(UV_out, UV_in)  # every seam's sides, float32 for float32
    assert view_bytes(doc, blob, doc.images[0].bufferView) == png_bytes()
    assert doc.materials[0].name == "checker" and doc.meshes[0].primitives[0].material == 0
    back = load_mesh(out)
    np.testing.assert_array_equal(back.V_file, loaded.V_file.astype("f4"))  # a glTF holds float32
    np.testing.assert_array_equal(back.F_file, loaded.F_file)


def test_gltf_midpoints_on_seams_take_their_faces_side(tmp_path):
    src = textured_box(tmp_path / "box.glb")
    loaded = load_mesh(src)
    # every edge of the box's face 0 but its diagonal is a seam; its midpoints' source points lie on
    # the last face holding the edge, a neighbouring side for the seams
    V, F, face, bary, parent, kept, mid = subdivided(loaded, {0})
    assert any(face[i] != 0 for i in mid.values())
    out = tmp_path / "result.glb"
    write_remeshed_mesh(out, loaded, V, F, face, bary, parent, kept)
    P_in, UV_in = source_corners(src)
    P_out, UV_out, doc, blob = output_corners(out)
    np.testing.assert_array_equal(P_out, V[F].astype("f4"))  # corners in F's order
    uv_at = dict(zip(loaded.F_file[0], UV_in[0]))  # face 0's own UV at each of its vertices
    edge_of = {i: e for e, i in mid.items()}
    for k in np.flatnonzero(kept < 0):
        for v, uv in zip(F[k], UV_out[k]):
            if v in uv_at:
                np.testing.assert_array_equal(uv, uv_at[v])
            else:  # a midpoint: the mean of face 0's UVs at its edge's ends, whichever face its point is on
                a, b = edge_of[v]
                np.testing.assert_allclose(uv, (uv_at[a] + uv_at[b]) / 2, atol=1e-7)
    for k in np.flatnonzero(kept >= 0):
        np.testing.assert_array_equal(UV_out[k], UV_in[kept[k]])
    assert view_bytes(doc, blob, doc.images[0].bufferView) == png_bytes()


def test_gltf_one_primitive_per_material_external_image_and_its_extensions(tmp_path):
    b = Builder()
    b.node(mesh=b.box_mesh())
    b.node(mesh=b.box_mesh("plain", textured=False), translation=[3, 0, 0])
    b.doc.images[0] = g.Image(uri="tex.png")  # an external image instead of the one in the blob
    (tmp_path / "tex.png").write_bytes(png_bytes(4))
    b.doc.materials[0].pbrMetallicRoughness.baseColorTexture.extensions = {
        "KHR_texture_transform": {"scale": [2, 2]}}
    b.doc.extensionsUsed = ["KHR_lights_punctual", "KHR_texture_transform"]
    loaded = load_mesh(b.gltf(tmp_path / "two.gltf"))
    face, bary = one_hot(loaded)
    m = len(loaded.F_file)
    out = tmp_path / "out" / "result.glb"
    write_remeshed_mesh(out, loaded, loaded.V_file, loaded.F_file, face, bary, np.arange(m), np.arange(m))
    doc, _, accessor = read_back(out)
    textured, plain = sorted(doc.meshes[0].primitives, key=lambda p: p.material is None)
    assert textured.material == 0 and textured.attributes.TEXCOORD_0 is not None
    assert plain.material is None and plain.attributes.TEXCOORD_0 is None
    assert len(accessor(textured.indices)) == len(accessor(plain.indices)) == 36  # 12 triangles each
    assert doc.images[0].uri == "tex.png" and (out.parent / "tex.png").read_bytes() == png_bytes(4)
    assert doc.extensionsUsed == ["KHR_texture_transform"]  # the light extension went with the scene
    back = load_mesh(out)
    assert sorted(map(tuple, back.V_file)) == sorted(map(tuple, loaded.V_file))


# ---------------------------------------------------------------------------------------------
# bad arguments


def arguments(loaded):
    face, bary = one_hot(loaded)
    m = len(loaded.F_file)
    return dict(V=loaded.V_file, F=loaded.F_file, face=face, bary=bary, parent=np.arange(m), kept=np.arange(m))


@pytest.mark.parametrize("change, fragment", [
    (lambda a: dict(a, V=a["V"][:, :2]), "V has shape"),
    (lambda a: dict(a, F=a["F"] + 10), "out of range"),
    (lambda a: dict(a, F=a["F"][:0]), "no faces"),
    (lambda a: dict(a, face=a["face"][:-1]), "face has shape"),
    (lambda a: dict(a, face=a["face"] + 100), "face has values outside"),
    (lambda a: dict(a, bary=a["bary"][:, :2]), "bary has shape"),
    (lambda a: dict(a, bary=a["bary"] * 2), "not summing to 1"),
    (lambda a: dict(a, parent=a["parent"][:-1]), "parent has shape"),
    (lambda a: dict(a, parent=a["parent"] - 5), "parent has values outside"),
    (lambda a: dict(a, kept=a["kept"].astype(float)), "kept has shape"),
])
def test_bad_arguments_are_one_line_mesh_errors(tmp_path, change, fragment):
    loaded = strip(tmp_path)
    out = tmp_path / "result.obj"
    with pytest.raises(MeshError) as info:
        write_remeshed_mesh(out, loaded, **change(arguments(loaded)))
    message = str(info.value)
    assert fragment in message and "\n" not in message and ": " in message
    assert not out.exists()
