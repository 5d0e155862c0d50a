"""Metrics: hand-made intersections, distortion of known maps, Chamfer, volume, the CLI."""
import json

import numpy as np
import pytest

from mideform.cli import main
from mideform.geometry.mesh import write_obj
from mideform.evaluate.metrics import (aspect_ratio, chamfer, chamfer_to_cube, distortion, face_orientation, mesh_metrics,
                              self_intersections, volume)
from mideform.geometry.shapes import cube, icosphere


def test_two_crossing_triangles_intersect_once():
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0.5, 0.5, -1], [0.5, 0.5, 1], [1.5, 1.5, 0.0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    si = self_intersections(V, F)
    assert si == {"pairs": 1, "faces_involved": 2, "face_ratio": 1.0, "pairs_per_face": 0.5}


def test_clean_sphere_and_a_pushed_through_vertex():
    V, F = icosphere(3)
    assert self_intersections(V, F)["pairs"] == 0
    V2 = V.copy()
    V2[0] = -1.5 * V2[0]  # pulled through the sphere to the other side
    assert self_intersections(V2, F)["pairs"] > 0
    assert face_orientation(V2, F, V)["flipped_faces"] > 0
    assert face_orientation(V, F, V) == {"degenerate_faces": 0, "flipped_faces": 0}


def test_distortion_of_known_maps():
    V, F = icosphere(2)
    same = distortion(V, 3.0 * V, F)  # uniform scale: no distortion after area normalisation
    assert same["conformal"]["max"] == pytest.approx(1.0, abs=1e-9)
    assert same["area_ratio"]["max"] == pytest.approx(1.0, abs=1e-9)
    stretched = distortion(V, V * [1, 2, 1], F)
    assert stretched["conformal"]["max"] == pytest.approx(2.0, rel=1e-6)
    assert 1.0 < stretched["conformal"]["mean"] < 2.0


def test_chamfer_volume_proportions():
    V, F = icosphere(3)
    C, CF = cube(3)
    assert chamfer(V, F, V, F) < 0.03  # sampling noise only
    assert chamfer(V, F, V + [0.5, 0, 0], F) > 0.3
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
    assert report["chamfer_to_source"] > 0.1
    write_obj(tmp_path / "c.obj", *icosphere(1))
    assert main(["metrics", str(tmp_path / "b.obj"), "--source", str(tmp_path / "c.obj")]) == 2
    assert "same connectivity" in capsys.readouterr().err
    assert mesh_metrics(V, F)["faces"] == len(F)
