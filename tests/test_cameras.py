"""Cameras: the random views' distribution (elevation, distance, field of view, lights, views from
below), the fixed views, and which views count as close (view consistency's pairs)."""
import numpy as np
import pytest

from mideform.render.backgrounds import KINDS, random_background
from mideform.render.cameras import Camera, close_view_pairs, fixed_cameras, framed, sample_cameras


def test_close_view_pairs_wraps_azimuth():
    pairs = close_view_pairs([0, 5, 0, 50], [355, 10, 180, 0])
    assert (0, 1) in pairs  # 355° and 10° are 15° apart
    assert (0, 2) not in pairs and (1, 2) not in pairs
    assert (0, 3) not in pairs  # elevation differs by 50°


def test_close_view_pairs_use_the_references_thresholds():
    # |Δazimuth| < 20° and |Δelevation| < 30°, both strict, as in the reference
    assert close_view_pairs([0, 0], [0, 19.9]) == [(0, 1)]
    assert close_view_pairs([0, 0], [0, 20.0]) == [] and close_view_pairs([0, 0], [0, 30.0]) == []
    assert close_view_pairs([0, 29.9], [0, 0]) == [(0, 1)] and close_view_pairs([0, 30.0], [0, 0]) == []


def test_random_cameras_follow_the_reference_distribution():
    cams = sample_cameras(np.random.default_rng(0), 400, extent=2.0)
    el = np.array([c.elevation for c in cams])
    assert 0 <= el.min() and el.max() <= 60 and 8 < el.mean() < 12  # Beta(1,5)·60 has mean 10
    assert all(5.0 <= c.distance <= 7.0 for c in cams)
    assert all(30 <= c.fov <= 90 for c in cams)
    assert np.ptp([c.azimuth for c in cams]) > 300
    for c in cams[:20]:
        to_cam = c.origin / np.linalg.norm(c.origin)
        assert np.dot(-np.asarray(c.light_dir), to_cam) >= np.cos(np.radians(30.001))  # from near the camera
    again = sample_cameras(np.random.default_rng(0), 400, extent=2.0)
    assert again == cams
    higher = np.array([c.elevation for c in sample_cameras(np.random.default_rng(0), 400, elev_beta=2.0)])
    assert 0 <= higher.min() and higher.max() <= 60 and 18 < higher.mean() < 22  # Beta(1,2)·60: mean 20


def test_flipped_views_come_from_below_and_show_the_underside_as_a_top():
    assert sample_cameras(np.random.default_rng(3), 50, flip=0.0) == sample_cameras(np.random.default_rng(3), 50)
    cams = sample_cameras(np.random.default_rng(0), 400, flip=0.5)
    flipped = [c for c in cams if c.upside_down]
    assert 0.4 < len(flipped) / len(cams) < 0.6
    assert all(c.elevation <= 0 and c.origin[1] <= 0 for c in flipped)
    assert all(c.elevation >= 0 for c in cams if not c.upside_down)
    for c in flipped[:20]:  # the light still comes from near the camera
        to_cam = c.origin / np.linalg.norm(c.origin)
        assert np.dot(-np.asarray(c.light_dir), to_cam) >= np.cos(np.radians(30.001))
    # the bottom of a shape (y = -1) is at the top of a flipped view's image, its top at the bottom
    top_bottom = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    up = Camera(-20.0, 30.0, 4.0, 45.0)
    turned = Camera(-20.0, 30.0, 4.0, 45.0, upside_down=True)
    assert up.project(top_bottom, 64)[0][0, 1] < up.project(top_bottom, 64)[0][1, 1]
    assert turned.project(top_bottom, 64)[0][0, 1] > turned.project(top_bottom, 64)[0][1, 1]
    np.testing.assert_allclose(turned.origin, up.origin)


def test_cosine_lights_cover_the_hemisphere_as_the_reference():
    view = lambda c: -c.origin / np.linalg.norm(c.origin)  # noqa: E731
    cams = sample_cameras(np.random.default_rng(0), 4000, light="cosine")
    cos = np.array([np.dot(c.light_dir, view(c)) for c in cams])
    assert cos.min() >= -1e-9 and cos.max() <= 1 + 1e-9  # the hemisphere around the view
    np.testing.assert_allclose(np.linalg.norm([c.light_dir for c in cams], axis=1), 1.0, atol=1e-9)
    # cosine-weighted: cos θ = sqrt(U), so cos² θ is uniform: mean 1/2, and E[cos θ] = 2/3
    assert np.mean(cos**2) == pytest.approx(0.5, abs=0.02) and np.mean(cos) == pytest.approx(2 / 3, abs=0.02)
    cap = sample_cameras(np.random.default_rng(0), 2000)
    assert min(np.dot(c.light_dir, view(c)) for c in cap) >= np.cos(np.radians(30)) - 1e-9


def test_fixed_cameras_and_backgrounds():
    names = [c.azimuth for c in fixed_cameras(("front", "side", "back"))]
    assert names == [0.0, 90.0, 180.0]
    with pytest.raises(ValueError, match="unknown view"):
        fixed_cameras(("nadir",))
    rng = np.random.default_rng(0)
    for kind in KINDS:
        img = random_background(rng, kind, (16, 32))
        assert img.shape == (16, 32, 3) and img.dtype == np.float32
        assert 0 <= img.min() and img.max() <= 1
    assert np.array_equal(random_background(np.random.default_rng(3)), random_background(np.random.default_rng(3)))



def test_framed_recentres_on_the_vertex_mean_only_when_asked():
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 4, 0]])
    assert framed(V, False) is V
    np.testing.assert_allclose(framed(V, True).mean(0), 0.0, atol=1e-12)
    np.testing.assert_allclose(framed(V, True) - framed(V, True)[0], V - V[0])
