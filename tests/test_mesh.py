"""mideform.geometry: hand cases, bad input, repair, reports, normalisation, writers, shared meshes."""
from __future__ import annotations

import dataclasses
import json
import os
import zlib
from pathlib import Path

import igl
import numpy as np
import pytest
from conftest import shared_mesh_paths

from mideform.geometry import NormalizeTransform, normalize
from mideform.io import MeshError, correspondence_colors, face_components, load_mesh, mesh_report, write_obj, write_ply

DATA = Path(__file__).parent / "data" / "mesh"
GOOD, BAD = DATA / "good", DATA / "bad"

TETRAHEDRON_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
TETRAHEDRON_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
TRIANGLE_V = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0]], dtype=float)


# ---------------------------------------------------------------------------------------------
# helpers


def binary_ply(V, faces, order: str = "<") -> bytes:
    """A binary PLY with float positions and one ``list uchar int`` row per face (any size)."""
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    header = (
        f"ply\nformat {fmt} 1.0\nelement vertex {len(V)}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\n"
        "end_header\n"
    ).encode()
    rows = [np.uint8(len(f)).tobytes() + np.asarray(f, order + "i4").tobytes() for f in faces]
    return header + np.asarray(V, order + "f4").tobytes() + b"".join(rows)


def png_bytes() -> bytes:
    """A valid 2x2 PNG image."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return len(data).to_bytes(4, "big") + body + zlib.crc32(body).to_bytes(4, "big")

    ihdr = (2).to_bytes(4, "big") * 2 + bytes([8, 2, 0, 0, 0])
    idat = zlib.compress(b"\0" * 14)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def read_ply_vertices(path: Path) -> np.ndarray:
    """The vertex element of a binary little-endian PLY as a structured array (our own parse)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    fields, n_verts, in_vertex = [], 0, False
    for line in data[:end].decode("ascii").splitlines():
        t = line.split()
        if t[0] == "format":
            assert t[1] == "binary_little_endian"
        if t[0] == "element":
            in_vertex = t[1] == "vertex"
            n_verts = int(t[2]) if in_vertex else n_verts
        if t[0] == "property" and in_vertex:
            fields.append((t[2], {"double": "<f8", "float": "<f4", "uchar": "u1"}[t[1]]))
    return np.frombuffer(data, np.dtype(fields), n_verts, end)


def random_mesh(seed: int = 0, n_verts: int = 30, n_faces: int = 40):
    rng = np.random.default_rng(seed)
    V = rng.normal(size=(n_verts, 3)) * [3.0, 0.5, 1.0] + [10.0, -4.0, 2.0]
    F = np.array([rng.choice(n_verts, 3, replace=False) for _ in range(n_faces)])
    return V, F


# ---------------------------------------------------------------------------------------------
# hand cases


def test_tetrahedron_by_hand():
    m = load_mesh(GOOD / "tetrahedron.obj")
    np.testing.assert_array_equal(m.V, TETRAHEDRON_V)
    np.testing.assert_array_equal(m.F, TETRAHEDRON_F)
    assert m.V.dtype == np.float64 and m.F.dtype == np.int64
    assert m.n_file_verts == 4
    np.testing.assert_array_equal(m.vertex_map, np.arange(4))
    assert m.report == {
        "vertices": 4,
        "faces": 4,
        "components": 1,
        "duplicate_vertices": 0,
        "degenerate_faces": 0,
        "non_manifold_edges": 0,
        "boundary_edges": 0,
        "bbox_min": [0.0, 0.0, 0.0],
        "bbox_max": [1.0, 1.0, 1.0],
        "unreferenced_vertices": 0,
        "triangulated_polygons": 0,
    }


TRIANGLE_FILES = [
    "triangle.obj", "triangle.off", "triangle_ascii.ply", "negative_indices.obj", "textured.obj"
]


@pytest.mark.parametrize("name", TRIANGLE_FILES)
def test_one_triangle_in_every_format(name):
    m = load_mesh(GOOD / name)
    np.testing.assert_array_equal(m.V, TRIANGLE_V)
    np.testing.assert_array_equal(m.F, [[0, 1, 2]])
    assert m.report["boundary_edges"] == 3


@pytest.mark.parametrize("order", ["<", ">"])
def test_binary_ply_both_byte_orders(tmp_path, order):
    path = tmp_path / "triangle.ply"
    path.write_bytes(binary_ply(TRIANGLE_V, [[0, 1, 2]], order))
    m = load_mesh(path)
    np.testing.assert_array_equal(m.V, TRIANGLE_V)
    np.testing.assert_array_equal(m.F, [[0, 1, 2]])


@pytest.mark.parametrize("name", ["quad.obj", "quad.off"])
def test_quads_are_fan_triangulated_and_reported(name):
    m = load_mesh(GOOD / name)
    np.testing.assert_array_equal(m.F, [[0, 1, 2], [0, 2, 3]])
    assert m.report["triangulated_polygons"] == 1
    assert m.report["faces"] == 2


def test_mixed_polygon_ply_does_not_crash(tmp_path):
    # libigl 2.6.3 aborts the Python process on both of these
    expected = [[1, 4, 2], [0, 1, 2], [0, 2, 3]]
    m = load_mesh(GOOD / "mixed_polygons.ply")
    np.testing.assert_array_equal(m.F, expected)
    assert m.report["triangulated_polygons"] == 1
    path = tmp_path / "mixed_binary.ply"
    path.write_bytes(binary_ply(m.V_file, [[1, 4, 2], [0, 1, 2, 3]]))
    m2 = load_mesh(path)
    np.testing.assert_array_equal(m2.F, expected)
    np.testing.assert_array_equal(m2.V, m.V)


def test_libigl_chatter_is_silenced(capfd):
    # libigl prints "ignored non-comment line ... o triangle" (OBJ) and "Error: bad line" (OFF)
    load_mesh(GOOD / "textured.obj")
    load_mesh(GOOD / "comments.off")
    out, err = capfd.readouterr()
    assert (out, err) == ("", "")


# ---------------------------------------------------------------------------------------------
# bad input: one MeshError line naming the file, the file left as it was

BAD_FILES = [
    ("empty.obj", "the file is empty"),
    ("no_faces.obj", "3 vertices but no faces"),
    ("no_faces.off", "3 vertices but no faces"),
    ("no_faces.ply", "3 vertices but no faces"),
    ("out_of_range.obj", "2 faces have an index out of range (OBJ indices run 1..3 or -1..-3; "
     "first on line 5)"),
    ("zero_index.obj", "1 face has an index out of range"),
    ("negative_out_of_range.obj", "1 face has an index out of range"),
    ("polygon_out_of_range.obj", "1 face has an index out of range"),
    ("out_of_range.off", "1 face has an index out of range ([0, 3); first on line 6)"),
    ("out_of_range.ply", "1 face has an index out of range [0, 3)"),
    ("nan.obj", "1 vertex has NaN or Inf coordinates (first on line 2)"),
    ("inf.off", "1 vertex has NaN or Inf coordinates (first on line 4)"),
    ("nan.ply", "1 vertex has NaN or Inf coordinates"),
    ("two_corner_face.obj", "1 face has fewer than 3 vertices (first on line 5)"),
    ("two_corner_face.off", "1 face has fewer than 3 vertices (first on line 7)"),
    ("short_face_list.off", "line 6: the face says it has 3 vertices but lists 2"),
    ("not_a_number.obj", "line 2: vertex coordinate 'zero' is not a number"),
    ("face_not_integer.obj", "line 4: face index 'two' is not an integer"),
    ("two_coordinates.obj", "line 1: a vertex needs 3 coordinates"),
    ("mixed_corner_formats.obj", "libigl cannot read it (Error: readOBJ() face on line 6 has "
     "invalid format)"),
    ("truncated.off", "the file ends early (its header promises 4 vertices and 2 faces)"),
    ("not_off.off", "not an OFF file"),
    ("truncated.ply", "the file ends early (its header promises 4 'vertex', 2 'face')"),
    ("no_end_header.ply", "no 'end_header' line"),
    ("non_numeric.ply", "non-numeric value 'one'"),
    ("unknown_header_line.ply", "PLY header line 7 ('property quaternion w') is not understood"),
    ("triangle.stl", "unsupported extension '.stl': convert the mesh to .obj, .ply, .off, .glb or .gltf"),
]


def assert_mesh_error(path: Path, fragment: str) -> None:
    before = path.read_bytes() if path.is_file() else None
    with pytest.raises(MeshError) as info:
        load_mesh(path)
    message = str(info.value)
    assert fragment in message
    assert message.startswith(f"{path}: ")
    assert "\n" not in message
    assert message.count(": ") >= 2  # "<file>: <what is wrong>: <what to do>"
    if before is not None:
        assert path.read_bytes() == before


@pytest.mark.parametrize("name, fragment", BAD_FILES, ids=[n for n, _ in BAD_FILES])
def test_bad_file(name, fragment):
    assert_mesh_error(BAD / name, fragment)


def test_every_bad_file_is_tested():
    assert sorted(p.name for p in BAD.iterdir()) == sorted(n for n, _ in BAD_FILES)


BAD_GENERATED = [
    ("image.obj", png_bytes(), "contains binary data, not a text OBJ file"),
    ("image.off", png_bytes(), "contains binary data, not a text OFF file"),
    ("image.ply", png_bytes(), "not a PLY file (it does not start with 'ply')"),
    ("noise.obj", np.random.default_rng(0).bytes(4096), "contains binary data"),
    ("noise.ply", np.random.default_rng(1).bytes(4096), "not a PLY file"),
    ("text.obj", b"hello\nworld\n", "no vertices found"),
    ("blank.ply", b"\n \n", "the file is empty"),
    ("truncated_binary.ply", binary_ply(TRIANGLE_V, [[0, 1, 2]])[:-5], "the file ends early"),
    ("short_binary.ply", binary_ply(TRIANGLE_V, [[0, 1]]), "1 face has fewer than 3 vertices"),
]


@pytest.mark.parametrize(
    "name, content, fragment", BAD_GENERATED, ids=[g[0] for g in BAD_GENERATED]
)
def test_bad_generated_file(tmp_path, name, content, fragment):
    path = tmp_path / name
    path.write_bytes(content)
    assert_mesh_error(path, fragment)


@pytest.mark.parametrize("name", ["tetrahedron.obj", "quad.off", "mixed_polygons.ply", "bin.ply"])
def test_every_truncation_loads_or_raises_mesh_error(tmp_path, name):
    if name == "bin.ply":
        colors = correspondence_colors(TETRAHEDRON_V)
        write_ply(tmp_path / name, TETRAHEDRON_V, TETRAHEDRON_F, colors)
        data = (tmp_path / name).read_bytes()
    else:
        data = (GOOD / name).read_bytes()
    path = tmp_path / f"prefix{Path(name).suffix}"
    outcomes = set()
    for end in range(len(data) + 1):
        path.write_bytes(data[:end])
        try:
            load_mesh(path)
            outcomes.add("loaded")
        except MeshError:
            outcomes.add("MeshError")
    assert outcomes == {"loaded", "MeshError"}  # nothing else escaped, nothing crashed


def test_ply_utf8_comment_loads(tmp_path):
    # plyfile decodes headers as ASCII; the reader hands it the header with such bytes replaced
    path = tmp_path / "accents.ply"
    text = (GOOD / "triangle_ascii.ply").read_text().replace("comment one triangle", "comment créé par Müller")
    path.write_bytes(text.encode("utf-8"))
    np.testing.assert_array_equal(load_mesh(path).V, TRIANGLE_V)
    binary = binary_ply(TRIANGLE_V, [[0, 1, 2]]).replace(b"ply\n", "ply\ncomment café\n".encode(), 1)
    path.write_bytes(binary)
    np.testing.assert_array_equal(load_mesh(path).F, [[0, 1, 2]])


@pytest.mark.parametrize(
    "old, new, fragment",
    [
        ("2 0 0\n", "2\n0 0\n", "line 12 (row 1 of element 'vertex') has fewer values than the header lists"),
        ("2 0 0\n", "2 0 0 7\n", "line 12 (row 1 of element 'vertex') has more values than the header lists"),
        ("3 0 1 2", "3 0 1.5 2", "line 14: value '1.5' does not fit property 'vertex_indices' of element 'face'"),
        ("3 0 1 2", "300 0 1 2", "a value in the PLY body does not fit its type"),
        ("property float x", "obj_info late\nproperty float x",
         "PLY header line 5 ('obj_info late') is not understood"),
    ],
)
def test_ply_plyfile_refuses(tmp_path, old, new, fragment):
    path = tmp_path / "bad.ply"
    path.write_text((GOOD / "triangle_ascii.ply").read_text().replace(old, new, 1))
    assert_mesh_error(path, fragment)


@pytest.mark.parametrize("order", ["<", ">"])
def test_ply_vertex_properties_in_file_order_and_native_byte_order(tmp_path, order):
    from mideform.io.ply import ply_vertex_properties

    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    header = (f"ply\nformat {fmt} 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty float s\nproperty list uchar int extra\nelement face 1\n"
              "property list uchar int vertex_indices\nend_header\n").encode()
    rows = b"".join(np.asarray(v, order + "f4").tobytes() + bytes([10 * i]) + np.asarray([i / 4], order + "f4")
                    .tobytes() + b"\x01" + np.asarray([7], order + "i4").tobytes() for i, v in enumerate(TRIANGLE_V))
    path = tmp_path / "props.ply"
    path.write_bytes(header + rows + b"\x03" + np.asarray([0, 1, 2], order + "i4").tobytes())
    props = ply_vertex_properties(path)
    assert list(props) == ["red", "s"]  # lists are left out
    np.testing.assert_array_equal(props["red"], [0, 10, 20])
    assert props["red"].dtype == np.uint8 and props["s"].dtype == np.dtype("=f4")
    np.testing.assert_array_equal(props["s"], [0, 0.25, 0.5])
    np.testing.assert_array_equal(load_mesh(path).V, TRIANGLE_V)


def test_ply_face_element_without_index_list(tmp_path):
    path = tmp_path / "scalar.ply"
    text = (GOOD / "triangle_ascii.ply").read_text()
    text = text.replace("property list uchar int", "property int").replace("3 0 1 2", "7")
    path.write_text(text)
    assert_mesh_error(path, "the PLY face element has no 'vertex_indices' list")


def test_binary_ply_with_no_faces(tmp_path):
    path = tmp_path / "points.ply"
    path.write_bytes(binary_ply(TRIANGLE_V, []))
    assert_mesh_error(path, "3 vertices but no faces")


def test_missing_file_and_folder(tmp_path):
    assert_mesh_error(tmp_path / "nowhere.obj", "no such file: check the path")
    (tmp_path / "folder.obj").mkdir()
    assert_mesh_error(tmp_path / "folder.obj", "is a folder")


# ---------------------------------------------------------------------------------------------
# repair: unreferenced vertices


def test_unreferenced_vertices_are_dropped():
    m = load_mesh(GOOD / "unreferenced.obj")
    assert m.n_file_verts == 6 and m.V_file.shape == (6, 3)
    np.testing.assert_array_equal(m.vertex_map, [0, 2, 3, 4])
    np.testing.assert_array_equal(m.V, m.V_file[m.vertex_map])
    np.testing.assert_array_equal(m.V[m.F], m.V_file[m.F_file])
    np.testing.assert_array_equal(m.F_file, [[0, 2, 3], [2, 4, 3]])
    assert m.report["unreferenced_vertices"] == 2
    assert m.report["vertices"] == 4
    assert m.report["components"] == 1


def test_to_file_order(tmp_path):
    m = load_mesh(GOOD / "unreferenced.obj")
    V_new = m.V * 2 + 1
    out = m.to_file_order(V_new)
    assert out.shape == (6, 3)
    np.testing.assert_array_equal(out[m.vertex_map], V_new)
    np.testing.assert_array_equal(out[[1, 5]], [[9, 9, 9], [-9, -9, -9]])  # dropped: as in the file
    np.testing.assert_array_equal(m.to_file_order(m.V), m.V_file)
    with pytest.raises(MeshError, match=r"expected \(4, 3\)"):
        m.to_file_order(m.V_file)
    # written back in file order, it loads as the same mesh with the same vertex map
    write_obj(tmp_path / "out.obj", out, m.F_file)
    again = load_mesh(tmp_path / "out.obj")
    np.testing.assert_array_equal(again.V_file, out)
    np.testing.assert_array_equal(again.vertex_map, m.vertex_map)
    np.testing.assert_array_equal(again.V, V_new)


# ---------------------------------------------------------------------------------------------
# reports and components


def test_report_two_components():
    V = np.vstack([TRIANGLE_V, TRIANGLE_V + [5, 0, 0]])
    r = mesh_report(V, [[0, 1, 2], [3, 4, 5]])
    assert r["components"] == 2
    assert r["boundary_edges"] == 6
    assert r["bbox_min"] == [0.0, 0.0, 0.0] and r["bbox_max"] == [7.0, 1.0, 0.0]


def test_report_duplicate_vertex():
    V = np.vstack([TETRAHEDRON_V, TETRAHEDRON_V[2]])  # vertex 4 sits on vertex 2
    F = np.vstack([TETRAHEDRON_F[:3], [[1, 4, 3]]])
    r = mesh_report(V, F)
    assert r["duplicate_vertices"] == 1
    assert r["components"] == 1
    assert r["boundary_edges"] == 4  # edges 1-2, 2-3 on one side of the seam, 1-4, 4-3 on the other
    assert mesh_report(TETRAHEDRON_V, TETRAHEDRON_F)["duplicate_vertices"] == 0


def test_report_degenerate_faces():
    # bounding box 2 x 1 x 0: threshold 1e-12 * diagonal² = 5e-12
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [0.5, 1e-7, 0], [0.5, 1e-4, 0]])
    F = [
        [0, 1, 2],  # area 0.5
        [0, 1, 3],  # collinear: area 0
        [0, 0, 2],  # repeated index
        [0, 3, 4],  # area 1e-7: kept
        [0, 1, 5],  # area 5e-5: kept
    ]
    assert mesh_report(V, F)["degenerate_faces"] == 2
    V[4, 1] = 1e-12  # face [0, 3, 4] now has area 1e-12 <= 5e-12
    assert mesh_report(V, F)["degenerate_faces"] == 3


def test_report_non_manifold_edge():
    # three triangles on the edge (0, 1)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], dtype=float)
    F = [[0, 1, 2], [1, 0, 3], [0, 1, 4]]
    r = mesh_report(V, F)
    assert r["non_manifold_edges"] == 1
    assert r["boundary_edges"] == 6
    assert r["components"] == 1
    assert mesh_report(V, F[:2])["non_manifold_edges"] == 0


def test_report_is_plain_json():
    V, F = random_mesh()
    r = mesh_report(V, F)
    assert json.loads(json.dumps(r)) == r
    assert all(type(v) in (int, list) for k, v in r.items())
    assert all(type(x) is float for x in r["bbox_min"] + r["bbox_max"])
    np.testing.assert_array_equal(r["bbox_min"], V.min(axis=0))


def test_face_components_label_every_vertex():
    # a triangle, a second triangle, and two vertices no face uses
    F = [[0, 1, 2], [4, 5, 3]]
    n, labels = face_components(F, 8)
    assert n == 4
    assert labels.shape == (8,) and labels.dtype == np.int64
    assert len(set(labels[:3])) == 1 and len(set(labels[3:6])) == 1
    assert len({labels[0], labels[3], labels[6], labels[7]}) == 4
    assert mesh_report(np.zeros((8, 3)), F)["components"] == 4
    with pytest.raises(MeshError, match=r"out of range \[0, 5\)"):
        face_components(F, 5)


# ---------------------------------------------------------------------------------------------
# normalisation and colours


def test_normalize_by_hand():
    V_unit, t = normalize([[0, 0, 0], [4, 2, 0], [1, 1, 1]])
    np.testing.assert_array_equal(t.center, [2, 1, 0.5])
    assert t.scale == 0.5
    np.testing.assert_array_equal(V_unit, [[-1, -0.5, -0.25], [1, 0.5, -0.25], [-0.5, 0, 0.25]])


def test_normalize_round_trip_and_longest_side_two():
    V, _ = random_mesh(seed=3)
    V_unit, t = normalize(V)
    lo, hi = V_unit.min(axis=0), V_unit.max(axis=0)
    assert np.max(hi - lo) == pytest.approx(2.0, abs=1e-12)
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-12)
    np.testing.assert_allclose(t.invert(V_unit), V, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(t.apply(V), V_unit)


def test_normalize_transform_is_frozen():
    _, t = normalize(TETRAHEDRON_V)
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.scale = 3.0
    with pytest.raises(ValueError):
        t.center[0] = 1.0
    assert isinstance(t, NormalizeTransform)


@pytest.mark.parametrize(
    "V, fragment",
    [
        (np.ones((4, 3)), "all vertices are at the same position"),
        ([[0, 0, 0], [np.nan, 0, 0]], "NaN/Inf"),
        (np.zeros((0, 3)), "empty"),
        (np.zeros((3, 2)), "expected (n,3)"),
    ],
)
def test_normalize_rejects(V, fragment):
    with pytest.raises(MeshError) as info:
        normalize(V)
    assert fragment in str(info.value)


def test_correspondence_colors():
    colors = correspondence_colors([[0, 0, 0], [2, 1, 0], [1, 0.5, 0]])
    np.testing.assert_array_equal(colors, [[0, 0, 0.5], [1, 1, 0.5], [0.5, 0.5, 0.5]])
    V, _ = random_mesh(seed=4)
    colors = correspondence_colors(V)
    np.testing.assert_array_equal(colors.min(axis=0), 0.0)
    np.testing.assert_array_equal(colors.max(axis=0), 1.0)
    np.testing.assert_allclose(correspondence_colors(normalize(V)[0]), colors, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# writers


def test_write_obj_round_trip(tmp_path):
    V, F = random_mesh(seed=5, n_verts=20, n_faces=25)
    F = F[:, :3]
    used = np.unique(F)
    V, F = V[used], np.searchsorted(used, F)  # no unreferenced vertices
    write_obj(tmp_path / "m.obj", V, F)
    m = load_mesh(tmp_path / "m.obj")
    np.testing.assert_array_equal(m.V, V)  # 17 significant digits: exact
    np.testing.assert_array_equal(m.F, F)
    assert sorted(os.listdir(tmp_path)) == ["m.obj"]


@pytest.mark.parametrize("kind", ["none", "float", "uint8"])
def test_write_ply_round_trip_with_colors(tmp_path, kind):
    m = load_mesh(GOOD / "tetrahedron.obj")
    V = m.V + np.array([0.1, 0.2, 0.3]) / 7  # not exactly representable as float32
    float_colors = correspondence_colors(V)
    uint8_colors = np.round(float_colors * 255).astype(np.uint8)
    colors = {"none": None, "float": float_colors, "uint8": uint8_colors}[kind]
    path = tmp_path / "m.ply"
    write_ply(path, V, m.F, colors)
    again = load_mesh(path)
    np.testing.assert_array_equal(again.V, V)
    np.testing.assert_array_equal(again.F, m.F)
    V_igl, F_igl = igl.read_triangle_mesh(str(path))  # a second reader agrees
    np.testing.assert_array_equal(V_igl, V)
    np.testing.assert_array_equal(F_igl, m.F)
    vertices = read_ply_vertices(path)
    if kind == "none":
        assert vertices.dtype.names == ("x", "y", "z")
    else:
        rgb = np.column_stack([vertices["red"], vertices["green"], vertices["blue"]])
        np.testing.assert_array_equal(rgb, [[0, 0, 0], [255, 0, 0], [0, 255, 0], [0, 0, 255]])


def test_writes_are_atomic(tmp_path, monkeypatch):
    path = tmp_path / "m.obj"
    write_obj(path, TETRAHEDRON_V, TETRAHEDRON_F)
    before = path.read_bytes()

    def crash_half_way(filename, V, F):
        Path(filename).write_text("v 0 0 0\nv 1")
        raise RuntimeError("disk full")

    monkeypatch.setattr(igl, "writeOBJ", crash_half_way)
    with pytest.raises(MeshError, match="libigl could not write it"):
        write_obj(path, TRIANGLE_V, [[0, 1, 2]])
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["m.obj"]  # no temporary file left behind


def test_written_file_permissions_follow_umask(tmp_path):
    umask = os.umask(0o022)
    try:
        write_ply(tmp_path / "m.ply", TETRAHEDRON_V, TETRAHEDRON_F)
        write_obj(tmp_path / "m.obj", TETRAHEDRON_V, TETRAHEDRON_F)
    finally:
        os.umask(umask)
    assert (tmp_path / "m.ply").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "m.obj").stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize(
    "V, F, colors, fragment",
    [
        (TETRAHEDRON_V, TETRAHEDRON_F, np.full((4, 3), 1.5), "colors must be floats in [0, 1]"),
        (TETRAHEDRON_V, TETRAHEDRON_F, np.zeros((3, 3)), "expected (4, 3)"),
        (TETRAHEDRON_V, TETRAHEDRON_F + 1, None, "3 faces have an index out of range [0, 4)"),
        (TETRAHEDRON_V * np.nan, TETRAHEDRON_F, None, "NaN/Inf"),
        (TETRAHEDRON_V, TETRAHEDRON_F * 0.5, None, "expected (m,3) integer triangles"),
    ],
)
def test_writers_reject_bad_arrays(tmp_path, V, F, colors, fragment):
    with pytest.raises(MeshError) as info:
        write_ply(tmp_path / "m.ply", V, F, colors)
    assert fragment in str(info.value)
    assert os.listdir(tmp_path) == []


def test_write_into_missing_folder_creates_it_with_plain_permissions(tmp_path):
    path = tmp_path / "no" / "m.obj"
    write_obj(path, TETRAHEDRON_V, TETRAHEDRON_F)
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # as a plain open() would give
    assert os.listdir(path.parent) == ["m.obj"]  # no temporary file left


def test_write_where_a_folder_cannot_be_made(tmp_path):
    from mideform.io.atomic import WriteError

    (tmp_path / "file").write_text("x")
    with pytest.raises(WriteError, match="cannot create folder"):
        write_obj(tmp_path / "file" / "m.obj", TETRAHEDRON_V, TETRAHEDRON_F)


# ---------------------------------------------------------------------------------------------
# the shared test meshes

EXPECTED_SHARED = json.loads((DATA / "shared_meshes.json").read_text())


def test_all_shared_meshes_are_there(shared_meshes):
    expected = sorted(name for name in EXPECTED_SHARED if name != "_about")
    assert [p.name for p in shared_mesh_paths()] == expected


SHARED_PATHS = shared_mesh_paths() or [
    pytest.param(None, marks=pytest.mark.skip(reason="shared test meshes absent (a user's clone)"))
]


@pytest.mark.parametrize("path", SHARED_PATHS, ids=lambda p: p.name if p else "absent")
def test_shared_mesh_loads(path):
    expected = EXPECTED_SHARED[path.name]
    m = load_mesh(path)
    assert m.n_file_verts == expected["vertices"]
    assert len(m.F) == expected["faces"]
    assert m.report["unreferenced_vertices"] == expected["unreferenced"]
    assert len(m.V) == expected["vertices"] - expected["unreferenced"]
    np.testing.assert_array_equal(m.V, m.V_file[m.vertex_map])
    np.testing.assert_array_equal(m.to_file_order(m.V), m.V_file)
    assert m.report["degenerate_faces"] == 0 and m.report["non_manifold_edges"] == 0


def test_spot(shared_meshes):
    m = load_mesh(shared_meshes / "spot.obj")
    assert (len(m.V), len(m.F)) == (2930, 5856)
    assert m.report["components"] == 1 and m.report["boundary_edges"] == 0


def test_shoe2_drops_two_vertices(shared_meshes):
    m = load_mesh(shared_meshes / "shoe2.obj")
    assert m.n_file_verts == 8466 and len(m.V) == 8464
    dropped = np.setdiff1d(np.arange(8466), m.vertex_map)
    assert len(dropped) == 2
    assert not np.isin(dropped, m.F_file).any()
    V_unit, t = normalize(m.V)  # coordinates in the thousands
    assert np.ptp(V_unit, axis=0).max() == pytest.approx(2.0)
    np.testing.assert_allclose(t.invert(V_unit), m.V, rtol=1e-12)


@pytest.mark.parametrize("up", ["+y", "-y", "+z", "-z", "+x", "-x"])
def test_normalize_turns_the_up_axis_onto_y_and_back(up):
    from mideform.geometry.normalization import UP_AXES, up_rotation

    axis = {"x": 0, "y": 1, "z": 2}[up[1]]
    V = np.random.default_rng(0).normal(size=(50, 3)) * [1.0, 1.0, 1.0]
    V[:, axis] *= 3.0  # tallest along the up axis
    V[:, axis] += 5.0 if up[0] == "+" else -5.0
    V[0, axis] = 40.0 if up[0] == "+" else -40.0  # one point far 'up'
    U, transform = normalize(V, up=up)
    assert np.abs(U).max() <= 1.0 + 1e-12
    assert np.argmax(U[:, 1]) == 0  # the far-up point is the highest in the unit frame
    R = up_rotation(up)
    assert np.allclose(R @ np.eye(3)[axis] * (1 if up[0] == "+" else -1), [0, 1, 0])
    assert np.linalg.det(R) == pytest.approx(1.0)  # a rotation, not a mirror: faces keep their orientation
    np.testing.assert_allclose(transform.invert(U), V, atol=1e-12)
    np.testing.assert_allclose(transform.apply(transform.invert(U)), U, atol=1e-12)
    assert set(UP_AXES) == {"+y", "-y", "+z", "-z", "+x", "-x"}


def test_an_unknown_up_axis_is_one_clear_error():
    with pytest.raises(MeshError, match="up='z': choose one of"):
        normalize(TETRAHEDRON_V, up="z")
