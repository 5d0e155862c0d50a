"""The whole chain J → V → image → loss: a float64 finite-difference check of J → V → losses,
the render op's adjoint against seed-averaged finite differences, and one backward pass through
render_views and the Poisson solve."""
import numpy as np
import pytest
from conftest import adjoint
import torch

from mideform.geometry.poisson import PoissonSolver
from mideform.geometry.shapes import icosphere
from mideform.guidance.clip.losses import clip_loss, delta_clip_loss, view_consistency_loss
from mideform.optimize.losses import identity_loss
from mideform.render.backgrounds import random_background
from mideform.render.cameras import Camera
from mideform.render.differentiable import render_views
from mideform.render.renderer import Renderer

CAMS = (Camera(15.0, 30.0, 3.0, 45.0, light_dir=(-0.3, -0.3, -0.9)),
        Camera(25.0, 200.0, 3.2, 50.0, light_dir=(0.3, -0.4, 0.8)))
RES = 32


def test_jacobians_to_losses_match_finite_differences_in_float64():
    """J → Poisson → V → (a smooth stand-in for render + encoder) → all four losses, by gradcheck."""
    V, F = icosphere(1)
    solver = PoissonSolver(V, F)
    gen = torch.Generator().manual_seed(0)
    n, d = len(V), 16
    to_emb = torch.randn(2, 3 * n, d, generator=gen, dtype=torch.float64) / np.sqrt(3 * n)  # 2 "views"
    to_tok = torch.randn(3 * n, 4 * 4 * 8, generator=gen, dtype=torch.float64) / np.sqrt(3 * n)
    text, base = torch.randn(d, generator=gen, dtype=torch.float64), torch.randn(d, generator=gen, dtype=torch.float64)
    J0 = torch.as_tensor(solver.J0)
    src = torch.einsum("k,vkd->vd", torch.as_tensor(V).reshape(-1), to_emb)
    index = torch.randint(0, 16, (2, n), generator=gen)  # each vertex's token in the two views
    visible = torch.stack([torch.ones(n, dtype=torch.bool), torch.arange(n) % 3 > 0])

    def losses(J):
        Vj = solver.solve(J)
        emb = torch.einsum("k,vkd->vd", Vj.reshape(-1), to_emb)
        tokens = torch.tanh(Vj.reshape(-1) @ to_tok).reshape(4, 4, 8)
        views = torch.stack([tokens, 1.5 * tokens + 0.1])
        return (clip_loss(emb, text) + delta_clip_loss(emb, src, text, base) + 0.5 * identity_loss(J)
                + 0.5 * view_consistency_loss(views, index, visible, [(0, 1)]))

    J = (J0 + 0.05 * torch.randn(J0.shape, generator=gen, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(losses, (J,), eps=1e-6, atol=1e-6, rtol=1e-4)


@pytest.fixture(scope="module")
def sphere():
    return icosphere(2)


def test_render_views_backward_is_the_sum_of_each_views_adjoint(sphere):
    V, F = sphere
    r = Renderer(V, F, res=RES, spp=8)
    rng = np.random.default_rng(2)
    bgs = [random_background(rng, "noise") for _ in CAMS]
    W = torch.rand(len(CAMS), RES, RES, 3, generator=torch.Generator().manual_seed(1))
    Vt = torch.tensor(V, dtype=torch.float32, requires_grad=True)
    times = {}
    images = render_views(r, Vt, CAMS, bgs, (5, 9), times)
    assert images.shape == (2, RES, RES, 3) and images.requires_grad
    (images * W).sum().backward()
    expected = sum(adjoint(r, V, [(c, bgs[i], s)], W[i : i + 1]) for i, (c, s) in enumerate(zip(CAMS, (5, 9))))
    assert expected.abs().max() > 0
    torch.testing.assert_close(Vt.grad, expected)
    assert times["render_fwd"] > 0 and times["render_bwd"] > 0
    with torch.no_grad():  # the same images as rendering each view on its own
        one = r.render(torch.tensor(V, dtype=torch.float32), CAMS[1], bgs[1], seed=9)
    torch.testing.assert_close(images[1].detach(), one)


def test_one_backward_reaches_the_jacobians_through_render_and_poisson(sphere):
    """loss.backward() from the image to J equals the hand-written chain: adjoint, then Poisson's adjoint."""
    V, F = sphere
    solver, r = PoissonSolver(V, F), Renderer(V, F, res=RES, spp=8)
    bg = random_background(np.random.default_rng(3), "checker")
    W = torch.rand(1, RES, RES, 3, generator=torch.Generator().manual_seed(2))
    J = (solver.source_jacobians() * 1.1).requires_grad_(True)
    (render_views(r, solver.solve(J), CAMS[:1], [bg], [4]) * W).sum().backward()
    V1 = solver.solve(J.detach())
    by_hand = solver.adjoint_numpy(adjoint(r, V1, [(CAMS[0], bg, 4)], W).double().numpy())
    assert np.abs(by_hand).max() > 0
    np.testing.assert_allclose(J.grad.double().numpy(), by_hand, rtol=1e-4, atol=1e-5 * np.abs(by_hand).max())


def test_render_adjoint_matches_seed_averaged_finite_differences(sphere):
    """The renderer's gradient, statistically.

    Mitsuba 3.9 has no double-precision variant here, and with one seed a finite difference jumps
    where the silhouette crosses a pixel sample. Averaged over 32 seeds at spp 16 the finite
    difference agrees with the adjoint to within 20–30 % in general (measured 8 % here, with a
    standard error of 3 %), so the tolerance is 20 %. The same check with the plain ``direct``
    integrator, whose gradient lacks the silhouette term, is 35 % off and fails.
    """
    V, F = sphere
    r = Renderer(V, F, res=RES, spp=16, sppp=16)
    bg = np.full((64, 128, 3), 0.3, np.float32)  # darker than the lit sphere: the silhouette matters
    yy, xx = np.mgrid[0:RES, 0:RES] / RES
    W = torch.tensor(np.stack([xx, yy, 1 - xx], -1), dtype=torch.float32)
    D = torch.tensor(V * [0.3, 0.0, 0.0] + [0.0, 0.1, 0.0], dtype=torch.float32)
    V0 = torch.tensor(V, dtype=torch.float32)
    h, seeds = 0.02, range(32)

    def loss(Vx, s):
        return (render_views(r, Vx, CAMS[:1], [bg], [s])[0] * W).double().sum()

    ad, fd = [], []
    for s in seeds:
        Vt = V0.clone().requires_grad_(True)
        loss(Vt, s).backward()
        ad.append(float((Vt.grad.double() * D.double()).sum()))
        with torch.no_grad():
            fd.append(float(loss(V0 + h * D, s) - loss(V0 - h * D, s)) / (2 * h))
    ad, fd = float(np.mean(ad)), float(np.mean(fd))
    assert fd > 10  # the image really changes along D
    assert abs(ad - fd) <= 0.2 * abs(fd), (ad, fd)
