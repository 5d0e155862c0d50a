"""Renderer: images, silhouette and shading gradients against finite differences, visibility."""
from pathlib import Path

import numpy as np
import pytest
from conftest import adjoint
import torch

from mideform.render.backgrounds import random_background
from mideform.render.cameras import Camera, scaled
from mideform.render.renderer import Renderer, SceneError
from mideform.geometry.shapes import icosphere

DATA = Path(__file__).parent / "data"
SILHOUETTE = DATA / "silhouette.xml"
CAM = Camera(15.0, 30.0, 3.0, 45.0, light_dir=(-0.3, -0.3, -0.9))
RES = 32


def weights(res=RES):
    yy, xx = np.mgrid[0:res, 0:res] / res
    return torch.tensor(np.stack([xx, yy, 1 - xx], -1), dtype=torch.float32)


def directional_derivatives(renderer, V, D, background=None, h=0.02, seed=3):
    """(AD, central FD) derivative of Σ w·image along the vertex displacement D."""
    W = weights(renderer.res)
    Vt = torch.tensor(V, dtype=torch.float32, requires_grad=True)
    (renderer.render(Vt, CAM, background, seed=seed) * W).sum().backward()
    ad = float((Vt.grad.double() * D.double()).sum())
    V0 = torch.tensor(V, dtype=torch.float32)
    plus = (renderer.render(V0 + h * D, CAM, background, seed=seed).double() * W).sum()
    minus = (renderer.render(V0 - h * D, CAM, background, seed=seed).double() * W).sum()
    return ad, float(plus - minus) / (2 * h)


@pytest.fixture(scope="module")
def sphere():
    return icosphere(2)


def test_silhouette_gradients_match_finite_differences(sphere):
    V, F = sphere
    r = Renderer(V, F, scene=SILHOUETTE, res=RES, spp=64, sppp=64)
    D = torch.tensor(V * [0.3, 0, 0] + [0, 0.1, 0], dtype=torch.float32)
    ad, fd = directional_derivatives(r, V, D)
    assert abs(fd) > 10  # the image really changes along D
    assert ad == pytest.approx(fd, rel=0.1)


def test_plain_direct_integrator_misses_silhouette_gradients(sphere):
    # documents why direct_projective is used: without it the silhouette term is lost
    V, F = sphere
    r = Renderer(V, F, scene=SILHOUETTE, res=RES, spp=16, sppp=16, integrator="direct")
    D = torch.tensor(V * [0.3, 0, 0] + [0, 0.1, 0], dtype=torch.float32)
    ad, fd = directional_derivatives(r, V, D)
    assert abs(ad) < 0.05 * abs(fd)


def test_lit_gradients_match_finite_differences(sphere):
    # shading by the environment is estimated by BSDF sampling, so one seed is noisy (±20 %):
    # compare means over seeds
    V, F = sphere
    r = Renderer(V, F, res=RES, spp=256, sppp=256)
    bg = random_background(np.random.default_rng(1), "solid")
    D = torch.tensor(V * [0.3, 0, 0] + [0, 0.1, 0], dtype=torch.float32)
    ad, fd = np.mean([directional_derivatives(r, V, D, background=bg, seed=s) for s in range(8)], axis=0)
    assert abs(fd) > 3  # the image really changes along D (grey mesh, albedo 0.5)
    assert ad == pytest.approx(fd, rel=0.1)


def test_render_is_deterministic_and_shows_background(sphere):
    V, F = sphere
    r = Renderer(V, F, res=RES, spp=4)
    Vt = torch.tensor(V, dtype=torch.float32)
    bg = np.zeros((64, 128, 3), np.float32)
    bg[..., 1] = 1.0  # pure green background
    a = r.render(Vt, CAM, bg, seed=5)
    b = r.render(Vt, CAM, bg, seed=5)
    assert a.shape == (RES, RES, 3) and a.dtype == torch.float32
    assert torch.equal(a, b)
    corner = a[0, 0]
    assert corner[1] > 0.9 and corner[0] < 0.05 and corner[2] < 0.05
    centre = a[RES // 2, RES // 2]
    assert abs(float(centre[0]) - float(centre[2])) < 0.05 and float(centre.mean()) > 0.1  # grey mesh


def test_a_scaled_camera_sees_a_mesh_as_the_camera_sees_it_shrunk(sphere):
    V, F = sphere
    r = Renderer(V, F, res=RES, spp=4)
    bg = random_background(np.random.default_rng(0), None, (64, 128))
    cam = Camera(20.0, 40.0, 3.0, 45.0, light_dir=(-0.3, -0.3, -0.9), target=(0.1, -0.2, 0.0))
    Vt = torch.tensor(V, dtype=torch.float32)
    big = r.render(1.5 * Vt, scaled(cam, 1.5), bg, seed=2)
    assert scaled(cam, 1.5).distance == 4.5 and scaled(cam, 1.5).target == (0.15000000000000002, -0.30000000000000004, 0.0)
    assert float((big - r.render(Vt, cam, bg, seed=2)).abs().max()) < 1e-3
    assert float((big - r.render(1.5 * Vt, cam, bg, seed=2)).abs().mean()) > 0.02  # unscaled, it looks bigger


def test_visibility_and_projection(sphere):
    V, F = sphere
    r = Renderer(V, F, scene=SILHOUETTE, res=64, spp=4)
    cam = Camera(0.0, 0.0, 3.0, 45.0)  # looking down -z from +z
    visible, uv = (x.numpy() for x in r.visibility(V, cam))
    # a vertex is visible iff it faces the camera (convex), up to grazing ones
    facing = (V * (cam.origin - V)).sum(1) > 0.05
    back = (V * (cam.origin - V)).sum(1) < -0.3  # facets lie inside the sphere: grazing ones can be seen
    assert visible[facing].all() and not visible[back].any()
    # projected pixels of visible vertices land on the rendered silhouette
    img = r.render(torch.tensor(V, dtype=torch.float32), cam).numpy()
    px = np.clip(np.floor(uv).astype(int), 0, 63)
    cover = img[px[:, 1], px[:, 0], 0]
    near = np.max([img[np.clip(px[:, 1] + dy, 0, 63), np.clip(px[:, 0] + dx, 0, 63), 0]
                   for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    assert (near[visible] > 0).all()  # silhouette vertices sit next to covered pixels
    assert (cover[V[:, 2] > 0.8] > 0.99).all()  # near the view axis: fully covered
    # x right / y down: the vertex with largest x is on the right half of the image
    i = np.argmax(np.where(visible, V[:, 0], -np.inf))
    j = np.argmax(np.where(visible, V[:, 1], -np.inf))
    assert uv[i, 0] > 32 and uv[j, 1] < 32


@pytest.mark.parametrize(
    "text, message",
    [
        ("<scene version='3.0.0'><shape", "not valid XML"),
        ("<notascene/>", "expected <scene>"),
        ("<scene version='3.0.0'><sensor id='sensor' type='perspective'/></scene>", "id=\"mesh\""),
    ],
)
def test_bad_scene_xml_is_one_clear_error(tmp_path, sphere, text, message):
    path = tmp_path / "scene.xml"
    path.write_text(text)
    with pytest.raises(SceneError, match=message) as info:
        Renderer(*sphere, scene=path, res=8)
    assert "\n" not in str(info.value)
    assert path.read_text() == text


def test_missing_scene_file(sphere, tmp_path):
    with pytest.raises(SceneError, match="not found"):
        Renderer(*sphere, scene=tmp_path / "nope.xml")


def test_a_views_adjoint_is_taken_with_its_own_light_and_background(sphere):
    """Mitsuba's backward pass re-renders the current scene: the gradient of view 0 taken beside
    a view with another camera, light and background (rendered after it) is view 0's own."""
    V, F = sphere
    r = Renderer(V, F, res=RES, spp=8)
    views = _two_views()
    W = torch.rand(2, RES, RES, 3, generator=torch.Generator().manual_seed(1))
    W[1] = 0.0  # only view 0 counts; view 1 is rendered last and leaves its state in the scene
    both = adjoint(r, V, views, W)
    alone = adjoint(r, V, views[:1], W[:1])
    assert alone.abs().max() > 0
    torch.testing.assert_close(both, alone, rtol=1e-5, atol=1e-5 * float(alone.abs().max()))


@pytest.mark.parametrize("scene", ["default.xml", "white.xml", "colored.xml"])
def test_an_open_sheet_seen_from_behind_is_shaded_like_its_front(scene):
    """Back faces shade as front faces do (two-sided, as the reference's rasteriser): an open mesh's
    inside, a fold or a thin sheet's underside is not black."""
    from mideform.render.scenes import SCENES_DIR

    n = 8
    xs = np.linspace(-0.8, 0.8, n)
    V = np.array([[x, y, 0.0] for y in xs for x in xs])  # a flat square facing +z
    F = np.array([[i * n + j, i * n + j + 1, (i + 1) * n + j] for i in range(n - 1) for j in range(n - 1)]
                 + [[i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j] for i in range(n - 1) for j in range(n - 1)])
    r = Renderer(V, F, scene=SCENES_DIR / scene, res=RES, spp=16)
    bg = np.zeros((64, 128, 3), np.float32)
    Vt = torch.tensor(V, dtype=torch.float32)
    front = r.render(Vt, Camera(0.0, 0.0, 3.0, 45.0, light_dir=(0.0, 0.0, -1.0)), bg).mean(-1).numpy()
    back = r.render(Vt, Camera(0.0, 180.0, 3.0, 45.0, light_dir=(0.0, 0.0, 1.0)), bg).mean(-1).numpy()
    inside = front > 0.5 * np.median(front[front > 0.01])
    inside[[0, -1], :] = inside[:, [0, -1]] = False
    assert inside.sum() > 0.2 * RES * RES  # the sheet fills the middle of the view
    assert back[inside].min() > 0.5 * np.median(front[inside])  # no dark pixel inside the silhouette


def test_a_users_own_environment_map_is_kept_in_every_view(tmp_path, sphere):
    """Random backgrounds replace the envmap only where the scene asks for them ($background)."""
    import mitsuba as mi

    from mideform.render.scenes import DEFAULT_SCENE

    env = tmp_path / "sky.exr"
    mi.Bitmap(np.tile(np.array([0.8, 0.1, 0.1], np.float32), (16, 32, 1))).write(str(env))
    scene = tmp_path / "mine.xml"
    scene.write_text(DEFAULT_SCENE.read_text().replace('value="$background"', f'value="{env}"'))
    random_bg = random_background(np.random.default_rng(0), "noise")
    corner = lambda img: img[:3, :3].reshape(-1, 3).mean(0).numpy()  # noqa: E731 - background pixels
    mine = Renderer(*sphere, scene=scene, res=RES, spp=4)
    img = mine.render(torch.tensor(sphere[0], dtype=torch.float32), CAM, random_bg)
    np.testing.assert_allclose(corner(img), [0.8, 0.1, 0.1], atol=0.02)  # the user's red sky
    ours = Renderer(*sphere, res=RES, spp=4)
    img = ours.render(torch.tensor(sphere[0], dtype=torch.float32), CAM, random_bg)
    assert np.abs(corner(img) - [0.8, 0.1, 0.1]).max() > 0.1  # the default scene takes the random one


def test_an_inward_facing_mesh_gets_correct_silhouette_gradients(sphere):
    """Faces turned inwards (a negative volume) render the same image; the projective integrator's
    silhouette gradient depends on the orientation, so the renderer turns them outwards first."""
    V, F = sphere
    inward = F[:, ::-1].copy()
    r = Renderer(V, inward, scene=SILHOUETTE, res=RES, spp=64, sppp=64)
    D = torch.tensor(V * [0.3, 0, 0] + [0, 0.1, 0], dtype=torch.float32)
    ad, fd = directional_derivatives(r, V, D)
    assert ad == pytest.approx(fd, rel=0.1)
    outward = Renderer(V, F, scene=SILHOUETTE, res=RES, spp=16, sppp=16)
    inner = Renderer(V, inward, scene=SILHOUETTE, res=RES, spp=16, sppp=16)
    Vt, g = torch.tensor(V, dtype=torch.float32), weights()
    np.testing.assert_allclose(adjoint(inner, Vt, [(CAM, None, 2)], g[None]).numpy(), adjoint(outward, Vt, [(CAM, None, 2)], g[None]).numpy(),
                               rtol=1e-5, atol=1e-3)


def _two_views():
    rng = np.random.default_rng(2)
    cams = [CAM, Camera(20.0, 70.0, 3.0, 45.0, light_dir=(0.3, -0.3, -0.9))]
    return [(c, random_background(rng, "noise"), s) for c, s in zip(cams, (5, 9))]


def test_one_upload_serves_every_views_adjoint(sphere):
    """The adjoints of several views of one upload sum to the adjoints taken one upload each,
    with the scene's projective integrator and with a plain one."""
    V, F = sphere
    views = _two_views()
    W = torch.rand(2, RES, RES, 3, generator=torch.Generator().manual_seed(1))
    for integrator in (None, "direct"):
        r = Renderer(V, F, res=RES, spp=8, integrator=integrator)
        alone = sum(adjoint(r, V, [view], W[i : i + 1]) for i, view in enumerate(views))
        uploads = r.uploads
        together = adjoint(r, V, views, W)
        assert r.uploads - uploads == 1
        assert alone.abs().max() > 0
        torch.testing.assert_close(together, alone, rtol=1e-4, atol=1e-4 * float(alone.abs().max()))


def test_silhouette_weights_scale_the_silhouette_part_only(sphere):
    V, F = sphere
    views = _two_views()
    W = torch.rand(2, RES, RES, 3, generator=torch.Generator().manual_seed(1))
    r = Renderer(V, F, res=RES, spp=4)
    full = adjoint(r, V, views, W)
    # the interior and silhouette passes apart, both weight 1: the same estimate, same samples
    split = adjoint(r, V, views, W, [1.0, 1.0 + 1e-9])
    torch.testing.assert_close(split, full, rtol=1e-5, atol=1e-5 * float(full.abs().max()))
    interior = adjoint(r, V, views, W, [0.0, 0.0])
    no_sil = Renderer(V, F, res=RES, spp=4, sppp=0)
    torch.testing.assert_close(interior, adjoint(no_sil, V, views, W), rtol=1e-5, atol=1e-5 * float(interior.abs().max()))
    one = adjoint(r, V, views, W, [1.0, 0.0]) - interior
    three = adjoint(r, V, views, W, [3.0, 0.0]) - interior
    assert one.abs().max() > 1e-3 * full.abs().max()  # view 0 has a silhouette term
    torch.testing.assert_close(three, 3.0 * one, rtol=1e-4, atol=1e-4 * float(three.abs().max()))
