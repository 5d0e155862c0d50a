"""Metrics: hand-made intersections and flips, distortion of known maps, Geometry in Style's ratios
of known maps, Chamfer, volume, the CLI."""
import json

import numpy as np
import pytest

from mideform.cli import main
from mideform.io import write_obj
from mideform.evaluate.metrics import (aspect_ratio, chamfer, chamfer_to_cube, distortion, face_orientation,
                                       geometry_in_style, geometry_in_style_ratios, mesh_metrics, pool_area_ratios,
                                       pool_geometry_in_style, self_intersections, signed_volume, volume)
from mideform.geometry.shapes import cube, icosphere

# a hexagonal fan in the plane z=0: the centre (vertex 0), then the unit ring counter-clockwise; faces face +z
RING = np.c_[np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3), np.zeros(6)]
FAN_F = np.array([[0, 1 + i, 1 + (i + 1) % 6] for i in range(6)])
# a unit square split along its diagonal A-C: faces ABC and ACD
SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
SQUARE_F = np.array([[0, 1, 2], [0, 2, 3]])


def fan(centre):
    return np.vstack([centre, RING])


def fan_under_a_sheet(centre):
    """The fan with its centre at ``centre``, a large triangle over it at z=1 and a small one far away: 8 faces."""
    V = np.vstack([fan(centre), [[-3, -2, 1], [3, -2, 1], [0, 3, 1]], [[10, 0, 0], [11, 0, 0], [10, 1, 0]]])
    return V, np.vstack([FAN_F, [[7, 8, 9], [10, 11, 12]]])


# fan_under_a_sheet([0, 0, 2]): the centre pushed up through the sheet. The fan, now a cone from the ring
# (z=0) to the apex (z=2), meets z=1 in a hexagon of radius 1/2 inside the sheet: each of its 6 faces
# crosses the sheet once (7 faces involved), the far triangle nothing
PUSHED_THROUGH = {"pairs": 6, "faces_involved": 7, "face_ratio": 7 / 8, "pairs_per_face": 6 / 8}


def test_two_crossing_triangles_intersect_once():
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0.5, 0.5, -1], [0.5, 0.5, 1], [1.5, 1.5, 0.0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    si = self_intersections(V, F)
    assert si == {"pairs": 1, "faces_involved": 2, "face_ratio": 1.0, "pairs_per_face": 0.5}


def test_clean_sphere_and_a_pushed_through_vertex():
    V, F = icosphere(3)
    assert self_intersections(V, F)["pairs"] == 0  # neighbouring faces meet at edges and vertices only
    assert face_orientation(V, F, V) == {"degenerate_faces": 0, "flipped_faces": 0}
    flat, F = fan_under_a_sheet([0, 0, 0])
    assert self_intersections(flat, F)["pairs"] == 0
    pushed, _ = fan_under_a_sheet([0, 0, 2])
    assert self_intersections(pushed, F) == PUSHED_THROUGH
    assert face_orientation(pushed, F, flat) == {"degenerate_faces": 0, "flipped_faces": 0}  # still facing up


def test_flipped_and_degenerate_faces_of_a_fan():
    source = fan([0, 0, 0])
    # the centre moved in the plane: face i flips once the centre is past the line of its ring edge
    # (at the apothem √3/2). 1.2× that edge's midpoint is past face 0's line only; 3× is also past the
    # lines of the two neighbouring edges (3 · √3/2 · cos 60° > √3/2), not of the other three
    mid = (RING[0] + RING[1]) / 2
    assert face_orientation(fan(0.9 * mid), FAN_F, source)["flipped_faces"] == 0
    assert face_orientation(fan(1.2 * mid), FAN_F, source)["flipped_faces"] == 1
    assert face_orientation(fan(3.0 * mid), FAN_F, source)["flipped_faces"] == 3
    assert face_orientation(source * [-1, 1, 1], FAN_F, source)["flipped_faces"] == 6  # a mirror image
    # the centre on a ring vertex collapses the two faces there; a little short of it, none
    assert face_orientation(fan(RING[0]), FAN_F) == {"degenerate_faces": 2}
    assert face_orientation(fan(0.999 * RING[0]), FAN_F) == {"degenerate_faces": 0}
    # degenerate is relative to the mesh's size: a fan a micrometre across (areas ~1e-13) is fine
    assert face_orientation(1e-6 * fan([0, 0, 0]), FAN_F) == {"degenerate_faces": 0}


def test_distortion_of_known_maps():
    V, F = icosphere(2)
    same = distortion(V, 3.0 * V, F)  # uniform scale: no distortion after area normalisation
    assert same["conformal"]["max"] == pytest.approx(1.0, abs=1e-9)
    assert same["area_ratio"]["max"] == pytest.approx(1.0, abs=1e-9)
    assert same["log_area_ratio_std"] == pytest.approx(0.0, abs=1e-9)
    stretched = distortion(V, V * [1, 2, 1], F)
    assert stretched["conformal"]["max"] == pytest.approx(2.0, rel=1e-6)
    assert 1.0 < stretched["conformal"]["mean"] < 2.0
    # the square with B moved from (1,0) to (2,0): ABC's area doubles, ACD's stays; total 1.5 against 1
    moved = SQUARE.copy()
    moved[1] = [2, 0, 0]
    d = distortion(SQUARE, moved, SQUARE_F)
    assert d["area_ratio"]["max"] == pytest.approx(4 / 3) and d["area_ratio"]["min"] == pytest.approx(2 / 3)
    assert d["log_area_ratio_std"] == pytest.approx(np.log(2) / 2)
    # ABC's Jacobian is [[2, -1], [0, 1]] (JᵀJ has eigenvalues 3 ± √5, so σ₁/σ₂ = (3 + √5)/2); ACD's is I
    assert d["conformal"]["max"] == pytest.approx((3 + 5 ** 0.5) / 2) and d["conformal"]["min"] == pytest.approx(1.0)


def test_chamfer_volume_proportions():
    V, F = icosphere(3)
    C, CF = cube(3)
    assert chamfer(V, F, V, F) < 0.03  # sampling noise only
    # a unit sphere and its copy moved by 0.5: for p uniform on a sphere cos θ is uniform on [-1, 1]
    # (Archimedes), p's distance to the other sphere is |√(1.25 − cos θ) − 1|, its mean 0.25; both ways 0.5
    assert chamfer(V, F, V + [0.5, 0, 0], F) == pytest.approx(0.5, rel=0.02)
    # a square and its copy 0.25 along the normal: every point is 0.25 from the other, both ways 0.5
    assert chamfer(SQUARE, SQUARE_F, SQUARE + [0, 0, 0.25], SQUARE_F) == pytest.approx(0.5, rel=1e-9)
    assert volume(C, CF) == pytest.approx(8.0, rel=1e-9)
    assert volume(V, F) == pytest.approx(4 / 3 * np.pi, rel=0.02)
    assert aspect_ratio(V * [1, 3, 1]) == pytest.approx(3.0)
    assert chamfer_to_cube(C * 0.7, CF) < 0.01 < 0.1 < chamfer_to_cube(V, F)
    # size-free: growing a sphere does not bring it closer to (or further from) a cube
    assert chamfer_to_cube(3 * V, F) == pytest.approx(chamfer_to_cube(V, F), rel=0.05)


def test_metrics_cli(tmp_path, capsys):
    V, F = icosphere(2)
    write_obj(tmp_path / "a.obj", V, F)
    write_obj(tmp_path / "b.obj", V * [1, 2, 1], F)
    assert main(["metrics", str(tmp_path / "b.obj"), "--source", str(tmp_path / "a.obj")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["self_intersections"]["pairs"] == 0 and report["flipped_faces"] == 0
    assert report["distortion"]["conformal"]["max"] == pytest.approx(2.0, rel=1e-6)
    # the map from --source to the mesh, not back (its area ratios differ)
    assert report["distortion"]["area_ratio"] == pytest.approx(distortion(V, V * [1, 2, 1], F)["area_ratio"])
    assert report["chamfer_to_source"] > 0.1
    gis = report["geometry_in_style"]
    assert set(gis) == {"area_ratio_mean", "area_ratio_std", "faces", "excluded_source_faces", "volume_ratio",
                        "source_volume", "result_volume", "scale"}
    assert gis == pytest.approx(geometry_in_style(V, V * [1, 2, 1], F))
    assert report["new_self_intersections"] == {"pairs": 0, "faces_involved": 0, "intersections": 0,
                                                "intersection_pairs": 0, "moved_source_intersections": 0,
                                                "moved_source_pairs": 0}
    write_obj(tmp_path / "c.obj", *icosphere(1))
    assert main(["metrics", str(tmp_path / "b.obj"), "--source", str(tmp_path / "c.obj")]) == 2
    assert "same connectivity" in capsys.readouterr().err


def test_mesh_metrics_of_the_mesh_and_of_the_map_from_its_source():
    flat, F = fan_under_a_sheet([0, 0, 0])
    pushed, _ = fan_under_a_sheet([0, 0, 2])
    assert mesh_metrics(pushed, F) == {"vertices": 13, "faces": 8, "self_intersections": PUSHED_THROUGH,
                                       "degenerate_faces": 0}  # nothing about a map without a source
    m = mesh_metrics(pushed, F, flat)
    assert m["self_intersections"] == PUSHED_THROUGH and m["flipped_faces"] == 0  # the mesh's, not the flat source's
    assert m["distortion"] == distortion(flat, pushed, F)
    assert m["new_self_intersections"] == {"pairs": 6, "faces_involved": 7, "intersections": 1,  # the flat source has none
                                           "intersection_pairs": 6, "moved_source_intersections": 0,
                                           "moved_source_pairs": 0}
    assert m["self_intersections"] == mesh_metrics(pushed, F, pushed)["self_intersections"]
    assert mesh_metrics(pushed, F, pushed)["new_self_intersections"] == {"pairs": 0, "faces_involved": 0,
                                                                         "intersections": 0, "intersection_pairs": 0,
                                                                         "moved_source_intersections": 1,
                                                                         "moved_source_pairs": 6}
    assert m["chamfer_to_source"] == chamfer(flat, F, pushed, F)


def test_twist_measures_the_turn_from_bottom_to_top_and_ignores_the_rest():
    from mideform.evaluate.metrics import twist

    V, _ = icosphere(3)
    V = V * [0.5, 1.0, 0.3]  # not round, so a turn shows
    x, y, z = V.T
    for k in (0.5, 2.0):
        a = k * (y - y.min()) / np.ptp(y)
        W = np.c_[x * np.cos(a) - z * np.sin(a), y, x * np.sin(a) + z * np.cos(a)]
        assert abs(twist(V, W) - np.degrees(k)) < 0.05 * np.degrees(k)
    R = np.array([[np.cos(1.0), 0, np.sin(1.0)], [0, 1, 0], [-np.sin(1.0), 0, np.cos(1.0)]])
    assert twist(V, V @ R.T * 2.0 + [1.0, 2.0, 3.0]) < 1e-9  # a turn, scale and shift of the whole
    assert twist(V, V * [1.0, 2.5, 1.0]) < 1e-9  # taller
    with pytest.raises(ValueError, match="same vertices"):
        twist(V, V[:-1])


# the corner tetrahedron O, A, B, C of the unit cube, faces outward: OBA (-z), OAC (-y), OCB (-x), ABC
TET = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_signed_volume_of_the_corner_tetrahedron():
    assert signed_volume(TET, TET_F) == pytest.approx(1 / 6)
    assert signed_volume(TET, TET_F[:, ::-1]) == pytest.approx(-1 / 6)  # turned inside out: no abs()
    assert signed_volume(TET + [3, -1, 2], TET_F) == pytest.approx(1 / 6)  # closed: the origin does not matter
    C, CF = cube(3)
    assert signed_volume(C, CF) == pytest.approx(8.0) == volume(C, CF)


def test_geometry_in_style_of_a_uniform_scale_is_one():
    for V0, F in (icosphere(2), cube(3), (TET, TET_F)):
        g = geometry_in_style(V0, 2.7 * V0 + [1.0, -4.0, 0.5], F)  # size and place are normalised away
        assert g["area_ratio_mean"] == pytest.approx(1.0, abs=1e-12)
        assert g["area_ratio_std"] == pytest.approx(0.0, abs=1e-12)
        assert g["volume_ratio"] == pytest.approx(1.0, abs=1e-12)
        assert g["faces"] == len(F) and g["excluded_source_faces"] == 0
        # a mirror image keeps every area and turns the faces inside out: the signed volume's ratio is -1
        g = geometry_in_style(V0, V0 * [-1, 1, 1], F)
        assert g["area_ratio_mean"] == pytest.approx(1.0) and g["volume_ratio"] == pytest.approx(-1.0)


def test_geometry_in_style_of_a_stretch_by_hand():
    """The tetrahedron stretched ×3 in y, computed by hand.

    Source, normalised: box [0,1]³ -> centre ½, longest side 1 -> ×2: the tetrahedron of legs 2 with
    O at (-1,-1,-1). Its right-angled faces have area 2, ABC (equilateral, side 2√2) 2√3; volume 8/6 = 4/3;
    box diagonal 2√3.
    Result: O, A, (0,3,0), C, box 1×3×1 (diagonal √11), scaled by 2√3/√11 (areas ×12/11, volumes
    ×(12/11)^1.5). Areas before scaling: OBA 3/2, OAC 1/2, OCB 3/2,
    ABC |(−1,3,0)×(−1,0,1)|/2 = |(3,1,3)|/2 = √19/2; volume 3/6 = 1/2. Ratios: OBA (3/2)(12/11)/2 = 9/11, OAC 3/11, OCB 9/11, ABC (√19/2)(12/11)/(2√3) = √57/11;
    volume (1/2)(12/11)^1.5 / (4/3) = (3/8)(12/11)^1.5.
    """
    k = (12 / 11) ** 1.5
    expected = np.array([9 / 11, 3 / 11, 9 / 11, 57 ** 0.5 / 11])
    r = geometry_in_style_ratios(TET, TET * [1, 3, 1], TET_F)
    assert r["area_ratios"] == pytest.approx(expected, rel=1e-12)
    assert r["volume_ratio"] == pytest.approx(3 / 8 * k, rel=1e-12)
    assert r["scale"] == pytest.approx(2 * 3 ** 0.5 / 11 ** 0.5)
    assert r["source_volume"] == pytest.approx(4 / 3)
    g = geometry_in_style(TET, TET * [1, 3, 1], TET_F)
    assert g["area_ratio_mean"] == pytest.approx(expected.mean())
    assert g["area_ratio_std"] == pytest.approx(expected.std())  # ddof=0
    # the size is the box diagonal's, not the longest side's (which would scale the result by 2/3:
    # OBA's ratio (3/2)(4/9)/2 = 1/3), and neither the result's place nor the source's size matter
    assert r["area_ratios"][0] != pytest.approx(1 / 3)
    moved = geometry_in_style_ratios(5 * TET - 2, TET * [1, 3, 1] + [5, -2, 7], TET_F)
    assert moved["area_ratios"] == pytest.approx(expected) and moved["volume_ratio"] == pytest.approx(3 / 8 * k)


def test_geometry_in_style_volume_of_an_open_mesh_depends_on_the_protocols_origins():
    """The tetrahedron without ABC: the signed volume is taken about the source's box centre and the
    result's vertex mean, as in the original, so an open mesh's ratio depends on them.

    Source about its box centre (the origin of the normalised frame): the closed 4/3 minus ABC's tetrahedron
    to the origin, A·(B×C)/6 = (1,-1,-1)·(0,2,2)/6 = -2/3 (the origin is outside ABC): 2.
    Result about its vertex mean m = (¼,¾,¼), before scaling: ABC's plane is 3x+y+3z = 3, m is 3/4 inside
    it, ABC's tetrahedron to m is (1/3)(√19/2)(3/4)/√19 = 1/8: 1/2 − 1/8 = 3/8, then ×(12/11)^1.5.
    About its box centre (½,3/2,½) instead, 3/2 outside the plane: 1/2 + 1/4 = 3/4, twice as much.
    """
    k = (12 / 11) ** 1.5
    g = geometry_in_style(TET, TET * [1, 3, 1], TET_F[:3])
    assert g["source_volume"] == pytest.approx(2.0)
    assert g["volume_ratio"] == pytest.approx(3 / 8 * k / 2, rel=1e-12)
    assert g["volume_ratio"] != pytest.approx(3 / 4 * k / 2)  # what centring on the box would give
    assert g["area_ratio_mean"] == pytest.approx(np.mean([9 / 11, 3 / 11, 9 / 11]))  # areas do not care


def test_geometry_in_style_guards_degenerate_sources():
    # a zero-area source face (C on the segment O-A) is left out and counted; the rest are kept
    V0 = np.vstack([TET, [[0.5, 0, 0]]])
    F = np.vstack([TET_F, [[0, 1, 4]]])
    r = geometry_in_style_ratios(V0, V0 * [1, 3, 1], F)
    assert r["excluded_source_faces"] == 1 and len(r["area_ratios"]) == 4 and np.isfinite(r["area_ratios"]).all()
    # a flat source (the square in z = 0) has zero volume: no volume ratio, the area ratios as ever
    # (source 2×2, faces 2 each; result 2×1, diagonal √5, scaled to 2√2: areas ×8/5, faces 8/5 each)
    g = geometry_in_style(SQUARE, SQUARE * [2, 1, 1], SQUARE_F)
    assert g["volume_ratio"] is None and g["area_ratio_mean"] == pytest.approx(0.8) and g["area_ratio_std"] < 1e-12
    with pytest.raises(ValueError, match="zero size"):
        geometry_in_style(SQUARE, np.zeros_like(SQUARE), SQUARE_F)


def test_pooling_weighs_faces_not_rows():
    # 2 faces of ratios 1, 3 (mean 2) and 6 faces of ratio 5: pooled mean 34/8, the mean of means 3.5
    a, b = np.array([1.0, 3.0]), np.full(6, 5.0)
    mean, std = pool_area_ratios([2, 6], [a.mean(), b.mean()], [a.std(), b.std()])
    both = np.concatenate([a, b])
    assert mean == pytest.approx(34 / 8) and mean != pytest.approx(3.5)
    assert std == pytest.approx(both.std(), rel=1e-12)
    # two real rows, 4 and 80 faces: the pooled row is np.mean/np.std of the concatenated ratios
    V1, F1 = icosphere(1)
    rows = [(TET, TET * [1, 3, 1], TET_F), (V1, V1 * [1.0, 1.0, 0.4] + 0.1 * V1 ** 2, F1)]
    ratios = np.concatenate([geometry_in_style_ratios(*r)["area_ratios"] for r in rows])
    summaries = [geometry_in_style(*r) for r in rows]
    pooled = pool_geometry_in_style(summaries)
    assert pooled["faces"] == 84 and pooled["rows"] == 2
    assert pooled["area_ratio_mean"] == pytest.approx(ratios.mean(), rel=1e-12)
    assert pooled["area_ratio_std"] == pytest.approx(ratios.std(), rel=1e-12)
    assert pooled["area_ratio_mean"] != pytest.approx(np.mean([s["area_ratio_mean"] for s in summaries]))
    vols = [s["volume_ratio"] for s in summaries]  # one per row, population std
    assert pooled["volume_ratio_mean"] == pytest.approx(np.mean(vols))
    assert pooled["volume_ratio_std"] == pytest.approx(np.std(vols))
    # a zero-volume row is left out of the volume's statistics only
    flat = geometry_in_style(SQUARE, SQUARE * [2, 1, 1], SQUARE_F)
    pooled3 = pool_geometry_in_style([*summaries, flat])
    assert pooled3["faces"] == 86 and pooled3["volume_rows"] == 2
    assert pooled3["volume_ratio_mean"] == pooled["volume_ratio_mean"]
    with pytest.raises(ValueError, match="one entry per row"):
        pool_area_ratios([2, 6], [1.0], [0.0, 0.0])
