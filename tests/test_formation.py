"""Image formation as the reference forms it (the paper preset): light, tone, screen backgrounds
composited over the mesh's coverage with their silhouette gradients, the cubic resize, the fov."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from mideform.config import resolve_config
from mideform.geometry.shapes import icosphere
from mideform.optimize.views import iteration_views
from mideform.render.backgrounds import KINDS, keys_cubic_resize, screen_background
from mideform.render.cameras import Camera, reference_fov, sample_cameras
from mideform.render.formation import ImageFormation

RES = 32
CAM = Camera(0.0, 0.0, 3.0, 45.0, light_dir=(0.0, 0.0, -1.0))  # on +z, the light from behind it


def plane(half=2.0):
    """A square facing +z, larger than the view at distance 3, fov 45°: it covers every pixel... """
    V = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], float)
    return V, np.array([[0, 1, 2], [0, 2, 3]])


def paper(V, F, res=RES, spp=4, sppp=4):
    cfg = resolve_config("paper")
    return ImageFormation(V, F, scene=cfg.scene, res=res, spp=spp, sppp=sppp, background=cfg.background, tone=cfg.tone)


def test_a_plane_facing_the_light_reads_the_references_0_80():
    # the reference: 0.5 albedo · light power 5 · cos / π = 0.796, linear, into the encoder
    f = paper(*plane(0.5))
    bg = screen_background(np.random.default_rng(0), RES, "solid")
    img = f.images(torch.tensor(plane(0.5)[0], dtype=torch.float32), [CAM], [bg], [1])[0]
    centre = img[RES // 2 - 2: RES // 2 + 2, RES // 2 - 2: RES // 2 + 2]
    assert centre.numpy() == pytest.approx(2.5 / np.pi, abs=0.02)
    assert f.encoder_input(img[None])[0, :, RES // 2, RES // 2].numpy() == pytest.approx(2.5 / np.pi, abs=0.02)
    # turned 60° from the light: cos 60° of it
    tilted = Camera(0.0, 0.0, 3.0, 45.0, light_dir=(np.sin(np.radians(60)), 0.0, -np.cos(np.radians(60))))
    img = f.images(torch.tensor(plane(0.5)[0], dtype=torch.float32), [tilted], [bg], [1])[0]
    assert float(img[RES // 2, RES // 2, 0]) == pytest.approx(0.5 * 2.5 / np.pi, abs=0.02)


def test_a_new_background_changes_no_pixel_the_mesh_fully_covers():
    V, F = icosphere(3)
    f = paper(V, F)
    Vt = torch.tensor(V, dtype=torch.float32)
    rng = np.random.default_rng(3)
    a, b = (f.images(Vt, [CAM], [screen_background(rng, RES, kind)], [7])[0] for kind in ("noise", "checker"))
    coverage = f.coverage.render_current(CAM, seed=7)  # the same samples as the images' pass
    full, none = coverage[..., 0] == 1.0, coverage[..., 0] == 0.0
    assert full.sum() > 100 and none.sum() > 100
    assert torch.equal(a[full], b[full])  # covered: the mesh's shading only
    assert (a[none] - b[none]).abs().max() > 0.1  # uncovered: the backgrounds


def test_screen_backgrounds_light_nothing():
    """The mesh's own pixels are the same on a black and on a white background."""
    V, F = icosphere(3)
    f = paper(V, F)
    Vt = torch.tensor(V, dtype=torch.float32)
    black, white = np.zeros((RES, RES, 3), np.float32), np.ones((RES, RES, 3), np.float32)
    a = f.images(Vt, [CAM], [black], [2])[0]
    b = f.images(Vt, [CAM], [white], [2])[0]
    coverage = f.coverage.render_current(CAM, seed=2)
    full = coverage[..., 0] == 1.0
    assert torch.equal(a[full], b[full])
    torch.testing.assert_close(b - a, 1.0 - coverage)  # the background enters as (1 − coverage)·B


def test_the_composite_has_the_backgrounds_side_of_each_silhouette_gradient():
    """A dark mesh moving over a bright background: the image's derivative is mostly the
    background's side of the edge, which a composite over alpha would lose (d alpha/dV = 0)."""
    V, F = icosphere(2)
    f = paper(V, F, spp=64, sppp=64)
    bg = np.full((RES, RES, 3), 0.9, np.float32)
    yy, xx = np.mgrid[0:RES, 0:RES] / RES
    W = torch.tensor(np.stack([xx, yy, 1 - xx], -1), dtype=torch.float32)
    D = torch.tensor(V * [0.3, 0, 0] + [0, 0.1, 0], dtype=torch.float32)
    cam = Camera(15.0, 30.0, 3.0, 45.0, light_dir=(0.3, 0.3, 0.9))  # the light from behind: a dark mesh
    V0 = torch.tensor(V, dtype=torch.float32)

    def loss(Vx, seed):
        return (f.images(Vx, [cam], [bg], [seed])[0].double() * W).sum()

    ads, fds, h = [], [], 0.02
    for seed in range(4):
        Vt = V0.clone().requires_grad_(True)
        loss(Vt, seed).backward()
        ads.append(float((Vt.grad.double() * D.double()).sum()))
        with torch.no_grad():
            fds.append(float(loss(V0 + h * D, seed) - loss(V0 - h * D, seed)) / (2 * h))
    ad, fd = np.mean(ads), np.mean(fds)
    assert abs(fd) > 5  # the image really changes along D
    assert ad == pytest.approx(fd, rel=0.15)


@pytest.mark.parametrize("kind", KINDS)
def test_screen_backgrounds_are_the_references_kinds_at_render_size(kind):
    rng = np.random.default_rng(0)
    b = screen_background(rng, 64, kind)
    assert b.shape == (64, 64, 3) and b.dtype == np.float32
    if kind == "solid":
        assert (b == b[0, 0]).all() and 0 <= b.min() and b.max() < 1
    elif kind == "noise":  # normalised to [0, 1] over all channels before the blur
        assert 0 <= b.min() < 0.3 and 0.7 < b.max() <= 1 and np.abs(np.diff(b, axis=0)).mean() < 0.3
    else:  # a cubic-resized checker: soft cells, a little below 0 in places, none above 1
        assert b.max() <= 1.0 and len(np.unique(b.round(3))) > 100


def test_a_checker_resized_by_the_cubic_overshoots_and_darkens_its_border():
    grid = np.zeros((7, 7, 1))
    grid[::2, ::2] = grid[1::2, 1::2] = 1.0
    up = keys_cubic_resize(grid, 512)[..., 0]
    assert up.min() == pytest.approx(-0.074, abs=0.005) and up.max() == pytest.approx(1.0, abs=1e-3)
    assert up[0].max() < 0.6 < up[256 - 36: 256 + 36, 256 - 36: 256 + 36].max()  # the zero padding at the border


def test_the_encoders_bicubic_resize_is_resize_rights_cubic_away_from_the_border():
    rng = np.random.default_rng(1)
    img = 0.5 * screen_background(rng, 512, "noise") + 0.5 * screen_background(rng, 512, "checker")
    theirs = keys_cubic_resize(img, 224)
    ours = F.interpolate(torch.tensor(img, dtype=torch.float64).permute(2, 0, 1)[None], size=(224, 224),
                         mode="bicubic", antialias=True, align_corners=False)[0].permute(1, 2, 0).numpy()
    assert np.abs(ours - theirs)[5:-5, 5:-5].max() < 1e-9
    # at the border resize_right pads with zeros: its outermost pixels are 7 % darker
    assert (theirs[0, 5:-5] / ours[0, 5:-5]).mean() == pytest.approx(0.93, abs=0.01)
    bilinear = F.interpolate(torch.tensor(img, dtype=torch.float64).permute(2, 0, 1)[None], size=(224, 224),
                             mode="bilinear", antialias=True, align_corners=False)[0].permute(1, 2, 0).numpy()
    assert np.abs(bilinear - theirs)[5:-5, 5:-5].max() > 1e-3  # the filter the test tells apart


def test_the_reference_fov_takes_three_values_with_the_references_odds():
    rng = np.random.default_rng(0)
    fovs = np.array([reference_fov(f) for f in rng.uniform(30, 90, 20000)])
    values, counts = np.unique(fovs.round(2), return_counts=True)
    assert values.tolist() == [36.87, 53.13, 90.0]
    assert (counts / len(fovs)) == pytest.approx([0.1145, 0.2710, 0.6145], abs=0.01)
    cams = iteration_views(resolve_config("paper"), 0, 1.0).cameras
    assert {round(c.fov, 2) for c in cams} <= {36.87, 53.13, 90.0}


def test_the_cosine_light_follows_the_location_offset():
    """With the location augmentation the light is drawn around the moved camera's position, as
    the reference's cosine_sample(campos): on average it travels along −campos."""
    rng = np.random.default_rng(0)
    cams = sample_cameras(rng, 4000, light="cosine", location_limit=1.0)
    off_axis = [c for c in cams if np.linalg.norm(c.target) > 0.5]
    align_moved = np.mean([np.dot(c.light_dir, -c.origin / np.linalg.norm(c.origin)) for c in off_axis])
    assert align_moved == pytest.approx(2 / 3, abs=0.02)  # E[cos θ] of a cosine-weighted hemisphere
    # the same draws without the offset are the lights of the unmoved views (the other presets' lights)
    plain = sample_cameras(np.random.default_rng(5), 3, light="cosine")
    again = sample_cameras(np.random.default_rng(5), 3, light="cosine", fov_rounding=False)
    assert [c.light_dir for c in plain] == [c.light_dir for c in again]


def test_recentred_runs_show_the_cameras_the_vertex_mean_at_the_origin(monkeypatch):
    from mideform.guidance.clip.encoders import load_encoder
    from mideform.run.assemble import assemble, prepare_guidance

    V, F = icosphere(2)
    V[:, 1] = np.where(V[:, 1] > 0, V[:, 1] * 3, V[:, 1])  # a long top: the vertex mean off the box centre
    V = (V - (V.max(0) + V.min(0)) / 2) / (V.max(0) - V.min(0)).max() * 2
    assert abs(float(V.mean(0)[1])) > 0.05
    real, seen = ImageFormation.images, []
    monkeypatch.setattr(ImageFormation, "images", lambda self, Vx, *a, **k: (seen.append(Vx.detach()), real(self, Vx, *a, **k))[1])
    for recentre in (True, False):
        seen.clear()
        cfg = resolve_config("tiny", prompt="a cube", base_prompt="a sphere", recentre=recentre, vc=False)
        assemble(V, F, cfg, prepare_guidance(cfg, encoder=load_encoder("tiny"))).step(0)
        assert len(seen) == 2  # the mesh and its source, for the directional loss
        for Vx in seen:
            expected = V - V.mean(0) if recentre else V
            np.testing.assert_allclose(Vx.numpy(), expected, atol=1e-6)
