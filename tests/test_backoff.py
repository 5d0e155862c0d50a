"""Moving a result back only where it adds self-intersections, on hand-made meshes: cubes that
already cross in the source (their crossing slides, grows a little, or grows beyond the source's
crossing), cubes pushed into each other far from them, and a sphere with a rod through it
crumpled by random offsets."""
import numpy as np
import pytest
import torch
from conftest import vertex_run

from mideform.cli import main
from mideform.geometry import normalize
from mideform.geometry.backoff import back_off, site_weights, strength_field
from mideform.geometry.intersections import group_pairs, intersecting_pairs, new_pairs
from mideform.geometry.source_crossings import NEAR_RADIUS, find_intersections, source_crossings
from mideform.geometry.jacobians import jacobians
from mideform.geometry.shapes import cube, icosphere
from mideform.geometry.strength_domain import PER_FACE, PER_VERTEX
from mideform.io import load_mesh
from mideform.parameterization.parameterization import build_parameterization
from mideform.run import apply_run

CUBE_V, CUBE_F = cube(2, size=1.0)  # each face a 4×4 grid: 98 vertices, 192 faces
N = len(CUBE_V)


BAR = CUBE_V * [4, 1, 1]  # a 4×1×1 bar


def scene(slide=0.0, push=0.0, deeper=0.0):
    """Cubes A and B of side 1 cross in the source (A 0.3 into B); 4 away, the bar C ends 0.5
    before cube D. ``slide`` / ``deeper`` move A along x (its crossing slides / grows), ``push``
    moves C towards D (it enters D from 0.5 on)."""
    parts = [CUBE_V + [-0.35 + slide + deeper, 0.1, 0.1], CUBE_V + [0.35, 0, 0],
             BAR + [-2.25 + push, 0, 4], CUBE_V + [0.75, 0.1, 4.1]]
    return np.vstack(parts), np.vstack([CUBE_F + k * N for k in range(4)])


def line(V0, V1):
    return lambda t: V0 + np.reshape(t, (-1, 1)) * (V1 - V0)


def faces_of(part):
    return np.arange(part * len(CUBE_F), (part + 1) * len(CUBE_F))


def test_pairs_along_one_crossing_are_one_intersection():
    V0, F = scene()
    labels, count = group_pairs(intersecting_pairs(V0, F), F)
    assert count == 1 and len(labels) > 20  # A's face through B's, dozens of pairs, one curve
    V1, _ = scene(push=0.8)
    found = find_intersections(V1, F, source_crossings(V0, F))
    assert found.count == 2 and found.new_count == 1  # A–B (the source's) and C–D (new)
    assert set(np.unique(found.new_pairs()) // len(CUBE_F)) == {2, 3}


def test_a_crossing_that_slides_is_not_moved_back():
    V0, F = scene()
    V1, _ = scene(slide=0.05)
    assert len(new_pairs(V0, V1, F)) > 0  # as sets of face pairs it looks new: the curve slid
    found = back_off(line(V0, V1), F, V0, PER_VERTEX)
    assert found.mode == "clean" and found.s == 1.0 and found.kept == 1.0 and found.full == 1.0
    np.testing.assert_array_equal(found.V, V1)
    assert found.summary()["new_intersections"]["moved_source_intersections"] == 1


def test_a_crossing_that_grows_a_little_is_the_sources():
    V0, F = scene()
    V1, _ = scene(deeper=0.1)  # A 0.4 into B: its crossing curve moves 0.1 along A's sides
    assert 0.1 < NEAR_RADIUS * np.linalg.norm(np.ptp(V0, axis=0))  # within the radius
    assert len(intersecting_pairs(V1, F)) > len(intersecting_pairs(V0, F))
    found = back_off(line(V0, V1), F, V0, PER_VERTEX)
    assert found.mode == "clean" and found.before.new_count == 0 and found.before.count == 1
    assert found.summary()["new_intersections"]["moved_source_intersections"] == 1


def bars(push=0.0, lift=0.0):
    """Bar A (4 × 0.5 × 0.5) 0.3 into the end of bar B (3 × 1 × 1); cube C (side 0.5) 2.5 to the
    side. ``push`` moves A along x, further into B; ``lift`` moves C away from both."""
    parts = [CUBE_V * [4, 0.5, 0.5] + [-3.2, 0.1, 0.1], CUBE_V * [3, 1, 1], CUBE_V * 0.5 + [0, 2.5 + lift, 0]]
    if push:
        parts[0] = parts[0] + [push, 0, 0]
    return np.vstack(parts), np.vstack([CUBE_F + k * N for k in range(3)])


def test_a_crossing_that_grows_beyond_the_radius_is_new_where_it_grows():
    """A pushed 3.2 further: it runs through B and out of B's far end, 3 from B's crossing faces
    along B and beyond the radius; C moves too, clear of both."""
    V0, F = bars()
    V1, _ = bars(push=3.2, lift=0.2)
    radius = NEAR_RADIUS * np.linalg.norm(np.ptp(V0, axis=0))
    assert radius < 2.0  # B's far end is 3 from its crossing faces
    found = back_off(line(V0, V1), F, V0, PER_VERTEX)
    assert found.before.new_count >= 1
    assert set(np.unique(found.before.new_pairs()) // len(CUBE_F)) == {0, 1}  # new where A grows through B
    assert found.mode == "local"
    assert find_intersections(found.V, F, source_crossings(V0, F)).new_count == 0
    s_v = found.strength
    assert s_v[:N].min() < 1.0  # A held back
    assert np.all(s_v[2 * N:] == 1.0)  # C, away from it: the edit at full strength
    np.testing.assert_array_equal(found.V[2 * N:], V1[2 * N:])
    # pushed less (0.8: the crossing slides onto A's next faces, within the radius), the source's own
    V2, _ = bars(push=0.8)
    assert len(new_pairs(V0, V2, F)) > 0 and back_off(line(V0, V2), F, V0, PER_VERTEX).mode == "clean"


def test_a_source_crossing_that_slides_on_a_finer_mesh_is_still_the_sources():
    """A crossing slides on cubes of 16×16 faces a side: rings are a quarter as wide, the radius is not."""
    fine_V, fine_F = cube(4, size=1.0)
    n = len(fine_V)
    parts = [fine_V + [-0.35, 0.1, 0.1], fine_V + [0.35, 0, 0]]
    V0, F = np.vstack(parts), np.vstack([fine_F, fine_F + n])
    V1 = V0.copy()
    V1[:n] += [0.0, 0.0, 0.1]  # A slides 0.1 along B's face: more than one of its rings (edges 1/16)
    assert len(new_pairs(V0, V1, F)) > 0
    found = find_intersections(V1, F, source_crossings(V0, F))
    assert found.new_count == 0 and found.count == 1


def test_a_new_crossing_far_away_is_moved_back_there_and_only_there():
    V0, F = scene()
    V1, _ = scene(slide=0.05, push=0.8)  # A slides in B; C goes 0.3 into D
    found = back_off(line(V0, V1), F, V0, PER_VERTEX)
    assert found.mode == "local" and found.before.new_count == 1
    # clean as written, and a little further along the contact it would not be
    assert find_intersections(found.V, F, source_crossings(V0, F)).new_count == 0
    s_v = found.strength
    assert np.all(s_v[: 2 * N] == 1.0)  # A and B, far from the new crossing: full strength, as made
    np.testing.assert_array_equal(found.V[: 2 * N], V1[: 2 * N])
    s_C = s_v[2 * N: 3 * N]
    near = BAR[:, 0] > 1.99  # C's face towards D: held back before it touches (at 0.5 of 0.8)
    assert 0.5 / 0.8 - 8 / 64 <= s_C[near].min() < 0.5 / 0.8
    far = BAR[:, 0] < -1.99  # C's far end, 4 from the contact: full strength
    assert np.all(s_C[far] == 1.0)
    assert 0 < found.full < 1 and 0.5 < found.kept < 1
    assert found.s == pytest.approx(s_v.min()) and found.s_dirty > found.s


def test_strength_field_is_one_away_from_the_sites_and_sigma_at_them():
    V0, F = scene()
    seeds = [np.arange(2 * N, 2 * N + 5)]
    (idx, w), = site_weights(V0, F, seeds, radius=0.3)
    assert set(seeds[0]) <= set(idx) and np.all(w[np.isin(idx, seeds[0])] == 1.0) and np.all((0 < w) & (w <= 1))
    assert not np.isin(idx, np.arange(2 * N)).any()  # other parts are not reached along the edges
    sites = [(idx, w)]
    s = strength_field(sites, [0.25], F, PER_VERTEX, s_max=2.0)
    assert np.all(s[seeds[0]] == 0.5) and np.all(s[: 2 * N] == 2.0) and np.all((0.5 <= s) & (s <= 2.0))
    s_f = strength_field(sites, [0.25], F, PER_FACE, s_max=2.0)
    assert s_f.shape == (len(F),) and np.all(s_f[faces_of(0)] == 2.0)
    np.testing.assert_allclose(s_f, s[F].mean(axis=1))  # a face: the mean of its corners' strengths
    with pytest.raises(ValueError, match="radius"):
        site_weights(V0, F, seeds, radius=0.0)


def test_an_edge_two_faces_use_is_counted_once_in_the_distances():
    """Two triangles on one edge, one turned against the other: the edge (0, 1) is walked the same
    way by both, and must still be one edge of length 1, not two summed."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0]])
    F = np.array([[0, 1, 2], [0, 1, 3]])
    (idx, w), = site_weights(V, F, [np.array([0])], radius=2.0)
    x = 1 / 2.0
    assert w[list(idx).index(1)] == pytest.approx(1 - x * x * (3 - 2 * x))


def test_a_seam_of_an_unwelded_file_is_not_an_intersection_and_hides_no_new_one():
    """A plate made of two halves whose shared edge has its vertices twice (a seam), and a triangle
    pushed through it next to the seam: the seam's faces touch but do not cross, so the source has
    no intersection and the crossing is new, moved back as for a welded plate."""
    plate = np.array([[-1, -1, 0], [0, -1, 0], [0, 1, 0], [-1, 1, 0],    # left half
                      [0, -1, 0], [1, -1, 0], [1, 1, 0], [0, 1, 0]], float)  # right half, its own seam copies
    PF = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    tri = np.array([[0.2, 0.1, 0.3], [0.4, 0.1, 0.8], [0.3, 0.3, 0.8]])
    V0 = np.vstack([plate, tri])
    F = np.vstack([PF, [[8, 9, 10]]])
    assert intersecting_pairs(V0, F).shape == (0, 2)  # the seam's faces share the edge's positions
    V1 = V0.copy()
    V1[8:, 2] -= 0.6  # the triangle's lowest corner 0.3 below the plate
    found = back_off(line(V0, V1), F, V0, PER_VERTEX)
    assert found.before.new_count == 1 and found.mode in ("local", "global")
    assert len(intersecting_pairs(found.V, F)) == 0 and found.s < 0.5


def bumped(V, F):
    """The scene with C's end towards D bulging 0.8 into the gap at its centre (a Jacobian
    edit: a shape change, not a translation)."""
    V = V.copy()
    C = slice(2 * N, 3 * N)
    P = V[C] - [-2.25, 0, 4]
    bulge = np.clip(1 - 4 * (P[:, 1] ** 2 + P[:, 2] ** 2), 0, None) * (P[:, 0] > 1.99)
    V[C, 0] += 0.8 * bulge
    return V


def test_jacobians_are_lowered_per_face_and_solved_again():
    V0, F = scene()
    field = build_parameterization("jacobians", V0, F)
    J = torch.from_numpy(jacobians(field.solver.G, bumped(V0, F)))
    raw = field.vertices_at(J, 1.0)
    assert find_intersections(raw, F, source_crossings(V0, F)).new_count == 1  # the bulge enters D
    found = back_off(lambda s: field.vertices_at(J, s), F, V0, PER_FACE)
    assert found.mode == "local"
    assert find_intersections(found.V, F, source_crossings(V0, F)).new_count == 0
    s_f = found.strength
    assert np.all(s_f[np.r_[faces_of(0), faces_of(1)]] == 1.0)  # A and B keep their faces at full strength
    assert s_f[faces_of(2)].min() < 1.0 and 0 < found.full < 1


def run_made(tmp_path, V0, F, V1):
    """A vertex-offset run of (V0, F) in tmp_path/run whose result is V1 (the input's frame)."""
    path, ckpt = vertex_run(tmp_path, V0, F)
    V_unit, transform = normalize(load_mesh(path).V)  # the offsets are in the unit frame
    ckpt["state"]["parameter"] = torch.from_numpy(transform.apply(V1) - V_unit).float()
    torch.save(ckpt, tmp_path / "run" / "checkpoint.pt")


def test_apply_uses_the_same_rule(tmp_path, capsys):
    V0, F = scene()
    V1, _ = scene(slide=0.05, push=0.8)
    run_made(tmp_path, V0, F, V1)
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "run"), "--strength", "1", "--out", str(tmp_path / "s.obj"),
                 "--no-images"]) == 0
    out = capsys.readouterr().out
    assert "moved back locally" in out
    written = load_mesh(tmp_path / "s.obj").V_file
    assert find_intersections(written, F, source_crossings(V0, F)).new_count == 0
    np.testing.assert_allclose(written[: 2 * N], V1[: 2 * N], atol=1e-6)  # A slid as made; B as it was
    assert np.abs(written[2 * N: 3 * N] - V1[2 * N: 3 * N]).max() > 0.1  # C held back where it enters D


def pinned_sphere():
    """A 1,280-face sphere with a 0.16×0.16×2.6 rod through it along z: two crossings."""
    V, F = icosphere(3)
    R, RF = cube(2, size=1.0)
    return np.vstack([V, R * [0.16, 0.16, 2.6] + [0.1, 0.2, 0.0]]), np.vstack([F, RF + len(V)])


def test_random_offsets_at_strength_6_write_at_most_twice_the_sources_pairs(tmp_path, capsys):
    V0, F = pinned_sphere()
    source = len(intersecting_pairs(V0, F))
    path, ckpt = vertex_run(tmp_path, V0, F)
    V_unit, _ = normalize(load_mesh(path).V)
    offsets = np.random.default_rng(0).normal(scale=0.01, size=V_unit.shape)
    ckpt["state"]["parameter"] = torch.from_numpy(offsets).float()
    torch.save(ckpt, tmp_path / "run" / "checkpoint.pt")
    raw, written = tmp_path / "raw.obj", tmp_path / "s6.obj"
    assert main(["apply", str(tmp_path / "run"), "--strength", "6", "--out", str(raw), "--no-images",
                 "--allow-intersections"]) == 0
    as_made = load_mesh(raw).V_file
    assert len(intersecting_pairs(as_made, F)) > 10 * source  # crumpled nearly everywhere
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "run"), "--strength", "6", "--out", str(written), "--no-images"]) == 0
    line = capsys.readouterr().out
    assert "moved back" in line or "written as the source" in line or "written at strength" in line
    V = load_mesh(written).V_file
    assert len(intersecting_pairs(V, F)) <= 2 * source
    assert find_intersections(V, F, source_crossings(V0, F)).new_count == 0


def test_the_record_counts_flipped_faces_and_a_moved_source_crossing_is_said(tmp_path, capsys):
    V0, F = scene()
    V1, _ = scene(slide=0.05)
    V1[3 * N:] = V1[3 * N:] * [-1, 1, 1] + [2 * 0.75 + 0.1, 0, 0]  # D mirrored in x, in place
    turned = 4 * len(CUBE_F) // 6  # the four sides whose normals lie across x point the other way; ±x do not
    run_made(tmp_path, V0, F, V1)
    capsys.readouterr()
    assert main(["apply", str(tmp_path / "run"), "--strength", "1", "--out", str(tmp_path / "s.obj"),
                 "--no-images"]) == 0
    said = capsys.readouterr().out
    record = apply_run(tmp_path / "run", [1.0], tmp_path / "again.obj", figures=False)["intersections"][0]
    assert record["mode"] == "clean" and record["flipped_faces"] == turned
    assert record["result_pairs"] == len(intersecting_pairs(load_mesh(tmp_path / "s.obj").V_file, F))
    assert record["result_pairs"] != record["source_pairs"] > 0  # the crossing slid: other pairs
    assert (f"the source's own crossings moved with the edit: {record['source_pairs']} crossing face pairs in the "
            f"source, {record['result_pairs']} in the result") in said
    assert f"{turned} faces turned over against the source's" in said
