"""Self-intersections: pairs, the new ones, and the search back along the line from the source,
on hand-made meshes whose contact strengths are computed by hand."""
import numpy as np
import pytest

from mideform.geometry.source_crossings import find_intersections, source_crossings
from mideform.geometry.intersections import (intersecting_pairs, new_pairs, obj_written,
                                             pairs_not_in, welded_faces)
from mideform.geometry.line_search import backtrack
from mideform.geometry.shapes import cube, icosphere
from mideform.io import load_mesh, write_obj
from mideform.io.obj_template import write_obj_like

TOL = 1 / 64

# a large triangle in the plane z = 0 (face 0) and an upright one over it (face 1), whose lowest
# corner is at height ``z`` above (0.2, 0.2), inside the large one's footprint
PLATE = np.array([[-1, -1, 0], [2, -1, 0], [-1, 2, 0]], float)
UPRIGHT = np.array([[0.2, 0.2, 0], [0.4, 0.2, 0.5], [0.3, 0.3, 1.0]], float)
TWO_F = np.array([[0, 1, 2], [3, 4, 5]])


def plate_and_upright(z):
    return np.vstack([PLATE, UPRIGHT + [0, 0, z]])


def line(V0, V1):
    return lambda s: V0 + s * (V1 - V0)


def n_new(V_source, V, F):
    return len(new_pairs(V_source, V, F))


def test_pairs_are_sorted_unique_and_sets_are_compared():
    V = plate_and_upright(-0.5)
    F = TWO_F[::-1]  # igl sees (1, 0); reported sorted
    assert intersecting_pairs(V, F).tolist() == [[0, 1]]
    assert intersecting_pairs(plate_and_upright(0.5), F).shape == (0, 2)
    assert intersecting_pairs(*icosphere(2)).shape == (0, 2)  # neighbours meet at shared edges only
    assert pairs_not_in(np.array([[0, 1], [0, 2], [3, 5]]), np.array([[0, 2]])).tolist() == [[0, 1], [3, 5]]
    assert pairs_not_in(np.array([[0, 1]]), np.zeros((0, 2))).tolist() == [[0, 1]]


def test_vertices_at_one_position_are_one_vertex():
    V = np.array([[0.0, 0, 0], [-0.0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0]])  # -0.0 is 0.0; 2 and 3 coincide
    assert welded_faces(V, np.array([[0, 2, 4], [1, 3, 4]])).tolist() == [[0, 2, 4], [0, 2, 4]]
    # two triangles on one edge, its vertices twice (an unwelded seam): they touch there and do not cross
    seam = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [1, 0, 0], [0, -1, 0.5]])
    assert intersecting_pairs(seam, np.array([[0, 1, 2], [3, 4, 5]])).shape == (0, 2)


def test_a_triangle_pushed_through_another_backs_off_to_before_the_contact():
    """The upright's lowest corner goes from 0.7 above the plate to 0.5 below: z(s) = 0.7 − 1.2 s,
    contact (the corner on the plate, which already counts) at s* = 7/12."""
    V0, V1 = plate_and_upright(0.7), plate_and_upright(-0.5)
    s_star = 7 / 12
    found = backtrack(line(V0, V1), TWO_F, V0)
    assert not found.clean and found.new_pairs_before == 1 and found.new_pairs_after == 0
    assert found.pairs_before.tolist() == [[0, 1]]
    assert s_star - TOL <= found.s < s_star <= found.s_dirty <= found.s + TOL
    assert n_new(V0, line(V0, V1)(found.s), TWO_F) == 0 and n_new(V0, line(V0, V1)(found.s_dirty), TWO_F) == 1
    assert found.checked[0] == (1.0, 1)  # the result first
    assert all((c == 0) == (s < s_star) for s, c in found.checked)
    assert len(found.checked) <= 8 + 3 + 1


def box_through_plates(z_centre):
    """A box of side 0.2 centred over (0, 0) at height z_centre, and two 2×2 plates at z = -0.5 and z = -2."""
    B, BF = cube(1, size=0.2)
    plate = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    plate_f = np.array([[0, 1, 2], [0, 2, 3]])
    V = np.vstack([B + [0, 0, z_centre], plate + [0, 0, -0.5], plate + [0, 0, -2]])
    F = np.vstack([BF, plate_f + len(B), plate_f + len(B) + 4])
    return V, F


def test_intersections_that_come_and_go_along_the_line():
    """The box falls from z = 1 to z = -2, z(s) = 1 − 3 s. It crosses the first plate while
    |z + 0.5| <= 0.1, s in [0.4667, 0.5333] (dirty in the middle), is clean again, and crosses the
    second while |z + 2| <= 0.1, s >= 2.9/3 = 0.9667: dirty at s = 1."""
    V0, F = box_through_plates(1.0)
    V1, _ = box_through_plates(-2.0)
    dirty = [(1.4 / 3, 1.6 / 3), (2.9 / 3, 1.0)]

    def inside_dirty(s):
        return any(a <= s <= b for a, b in dirty)

    at = line(V0, V1)
    for s in (0.0, 0.45, 0.5, 0.55, 0.95, 0.98, 1.0):  # the hand computation, checked
        assert (n_new(V0, at(s), F) > 0) == inside_dirty(s), s
    found = backtrack(at, F, V0)
    # the highest clean stretch: just under the second plate, not under the first
    assert dirty[1][0] - TOL <= found.s < dirty[1][0] <= found.s_dirty <= found.s + TOL
    assert n_new(V0, at(found.s), F) == 0 and n_new(V0, at(found.s_dirty), F) > 0
    assert all((c == 0) == (not inside_dirty(s)) for s, c in found.checked)  # no verdict the hand contradicts
    # plain bisection (one coarse step) meets the middle interval at s = ½ and stops under it: it
    # still returns a mesh checked clean, a mesh at most tol further along being dirty
    bisected = backtrack(at, F, V0, coarse=1)
    assert dirty[0][0] - TOL <= bisected.s < dirty[0][0] <= bisected.s_dirty <= bisected.s + TOL
    assert not inside_dirty(bisected.s) and n_new(V0, at(bisected.s), F) == 0


def test_the_sources_own_intersections_are_not_new():
    """A third triangle crosses the plate in the source and the result alike (pair (0, 2))."""
    third = np.array([[-0.5, -0.5, -0.3], [-0.3, -0.5, 0.3], [-0.4, -0.4, 0.3]])
    F = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    V0 = np.vstack([plate_and_upright(0.7), third])
    V1 = np.vstack([plate_and_upright(0.2), third])  # the upright comes down but does not reach
    assert intersecting_pairs(V1, F).tolist() == [[0, 2]] and n_new(V0, V1, F) == 0
    found = backtrack(line(V0, V1), F, V0)
    assert found.clean and found.s == 1.0 and found.source_pairs == 1 and found.new_pairs_before == 0
    # through the same plate: a new pair (0, 1) on the plate face that crosses in the source, but
    # the upright is no part of the source's crossing (nowhere near the third triangle): new
    V1 = np.vstack([plate_and_upright(-0.5), third])
    assert new_pairs(V0, V1, F).tolist() == [[0, 1]]
    assert find_intersections(V1, F, source_crossings(V0, F)).new_count == 1
    assert not backtrack(line(V0, V1), F, V0).clean
    # through a second plate of its own (face 3, far from the crossing faces): new; s* = 0.7/1.2
    F4 = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11]])
    V0 = np.vstack([PLATE, UPRIGHT + [0, 0, 0.7], third + [10, 0, 0], PLATE + [10, 0, 0]])
    V1 = np.vstack([PLATE, UPRIGHT + [0, 0, -0.5], third + [10, 0, 0], PLATE + [10, 0, 0]])
    assert intersecting_pairs(V0, F4).tolist() == [[2, 3]]
    found = backtrack(line(V0, V1), F4, V0)
    assert found.new_pairs_before == 1 and 7 / 12 - TOL <= found.s < 7 / 12 and found.source_pairs == 1


def test_a_clean_result_is_kept_without_a_search():
    V0, F = icosphere(2)
    found = backtrack(line(V0, V0 * [1, 1.5, 1]), F, V0)
    assert found.clean and found.s == 1.0 and found.s_dirty is None
    assert found.checked == [(1.0, 0)] and found.new_pairs_before == found.new_pairs_after == 0
    assert found.summary()["s"] == 1.0 and found.summary()["pairs_before"] == []


def test_an_exaggerated_strength_is_searched_to_tol_of_its_length():
    """apply --strength 2: the line goes on past the result; contact at s* = 7/6 (z(s) = 0.7 − 0.6 s)."""
    V0, V1 = plate_and_upright(0.7), plate_and_upright(0.1)  # the result itself is clean
    found = backtrack(line(V0, V1), TWO_F, V0, s_max=2.0)
    assert found.s_max == 2.0 and found.checked[0] == (2.0, 1)
    assert 7 / 6 - 2 * TOL <= found.s < 7 / 6 <= found.s_dirty
    assert found.s_dirty - found.s == 2 * TOL  # tol is a fraction of s_max
    assert backtrack(line(V0, V1), TWO_F, V0, s_max=1.0).clean


def test_the_check_runs_on_the_coordinates_as_written():
    """The upright's corner 1e-7 above a plate at z = 1: clean in float64, touching once written with
    6 significant digits (1.0000001 -> 1.00000); the default, 17 digits, is what the file holds."""
    V = np.vstack([PLATE + [0, 0, 1], UPRIGHT + [0, 0, 1.0000001]])
    source = np.vstack([PLATE + [0, 0, 1], UPRIGHT + [0, 0, 2]])
    at = line(source, V)
    assert backtrack(at, TWO_F, source).clean
    rounded = backtrack(at, TWO_F, source, as_written=lambda X: obj_written(X, digits=6))
    assert not rounded.clean and rounded.s < 1.0
    assert backtrack(at, TWO_F, source, as_written=obj_written).clean


def test_obj_written_is_what_the_writers_hold(tmp_path):
    V = np.random.default_rng(0).standard_normal((40, 3)) * [1e-3, 1.0, 1e4]
    F = np.array([[i, i + 1, i + 2] for i in range(38)])
    write_obj(tmp_path / "a.obj", V, F)
    assert np.array_equal(load_mesh(tmp_path / "a.obj").V_file, obj_written(V))
    write_obj_like(tmp_path / "b.obj", tmp_path / "a.obj", V[::-1], F)  # a user's OBJ rewritten
    assert np.array_equal(load_mesh(tmp_path / "b.obj").V_file, obj_written(V[::-1]))
    assert obj_written([[1.23456789, 0, -2e-7]], digits=3).tolist() == [[1.23, 0.0, -2e-7]]
    with pytest.raises(ValueError, match="1..17"):
        obj_written(V, digits=18)


def test_bad_arguments_are_refused():
    V0 = plate_and_upright(0.7)
    with pytest.raises(ValueError, match="s_max"):
        backtrack(line(V0, V0), TWO_F, V0, s_max=0.0)
    with pytest.raises(ValueError, match="tol"):
        backtrack(line(V0, V0), TWO_F, V0, tol=0.0)
    with pytest.raises(ValueError, match="shape"):
        backtrack(lambda s: V0[:-1], TWO_F, V0)
