"""Losses: values on hand-made embeddings, token sampling."""
import numpy as np
import pytest
import torch

from mideform.guidance.clip.losses import (
    clip_loss,
    DELTA_EPS,
    delta_clip_loss,
    nearest_tokens,
    view_consistency_loss,
)
from mideform.optimize.losses import identity_loss


def test_clip_loss_is_minus_cosine():
    text = torch.tensor([1.0, 0.0])
    imgs = torch.tensor([[2.0, 0.0], [0.0, 3.0]])  # cos 1 and 0
    assert clip_loss(imgs, text).item() == pytest.approx(-0.5)


def test_delta_clip_loss_direction():
    base, target = torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.0, 1.0, 0.0])
    src = torch.tensor([[2.0, 0.0, 0.0]])  # looks like the base text
    towards = torch.tensor([[0.0, 3.0, 0.0]])  # moved all the way to the target text
    # raw embeddings (the reference's order): d = (-2, 3, 0), d_txt = (-1, 1, 0)/sqrt 2, softening 0.1·|src| = 0.2
    d = torch.tensor([-2.0, 3.0, 0.0])
    expected = -float(d @ torch.tensor([-1.0, 1.0, 0.0]) / 2**0.5 / (d.square().sum() + (DELTA_EPS * 2) ** 2) ** 0.5)
    assert delta_clip_loss(towards, src, target, base).item() == pytest.approx(expected, abs=1e-6)
    assert delta_clip_loss(towards, src, target, base, eps=0.0).item() == pytest.approx(-5 / 26**0.5, abs=1e-6)
    sideways = torch.tensor([[2.0, 0.0, 1.0]])  # changed, but not in the text's direction
    assert -0.1 < delta_clip_loss(sideways, src, target, base).item() < 0.5


def test_delta_clip_gradient_at_the_start_is_bounded_whatever_the_embedding_norm():
    """No change yet (or at float rounding): loss 0, and a gradient bounded by 1/(eps·|E(source)|),
    not 1/|d| — for raw embeddings of norm ~12 (the bundled model's) as for unit ones."""
    gen = torch.Generator().manual_seed(0)
    base, target = torch.randn(8, generator=gen) * 12 / 8**0.5, torch.randn(8, generator=gen) * 12 / 8**0.5
    src = torch.randn(1, 8, generator=gen) * 12 / 8**0.5
    for nudge in (0.0, 1e-6):
        x = (src + nudge * torch.ones(1, 8)).requires_grad_(True)
        loss = delta_clip_loss(x, src, target, base)
        loss.backward()
        assert abs(loss.item()) < 1e-4 and torch.isfinite(x.grad).all()
        bound = 1.0 / (DELTA_EPS * float(src.norm()))
        assert float(x.grad.norm()) <= bound * 1.01
    # a step of 10 % of |E(source)| along the text direction: |d| equals the softening
    d_txt = torch.nn.functional.normalize(target - base, dim=-1)
    step = src + 0.1 * float(src.norm()) * d_txt
    raw = delta_clip_loss(step, src, target, base).item()
    assert raw == pytest.approx(-1 / 2**0.5, abs=1e-5)  # |d| equals the softening: cos / sqrt 2


def test_identity_loss_is_the_mean_over_all_nine_entries_of_every_face():
    I = torch.eye(3).expand(4, 3, 3)
    assert identity_loss(I.clone()).item() == 0.0
    J = I.clone()
    J[0, 0, 0] += 2.0
    assert identity_loss(J).item() == pytest.approx(4.0 / (9 * 4))  # the reference's ((J - I)**2).mean()
    # the source's rank-2 Jacobians I - nn^T cost 1/9 per face (the normal column)
    n = torch.tensor([0.0, 0.0, 1.0])
    tangent = (torch.eye(3) - torch.outer(n, n)).expand(4, 3, 3)
    assert identity_loss(tangent).item() == pytest.approx(1.0 / 9)


def test_nearest_tokens_take_each_points_nearest_patch_centre_row_major():
    patch, stride, size = 32, 8, 224  # ViT-B/32 at stride 8: a 25 × 25 grid, centres at 8k + 16
    grid = (25, 25)
    # image 448 px resized to 224: uv / 2 in the encoder input
    uv = torch.tensor([[2 * (8 * 3 + 16.0), 2 * (8 * 2 + 16.0)],  # on the centre of (row 2, col 3)
                       [2 * (8 * 3 + 16 + 3.9), 2 * (8 * 2 + 16 - 3.9)],  # 3.9 px off: still (2, 3)
                       [2 * (8 * 3 + 16 + 4.1), 2 * (8 * 2 + 16)],  # 4.1 px right: (2, 4)
                       [0.0, 0.0], [447.0, 300.0]])  # clamped to the grid: (0, 0); (row 17, col 24)
    index = nearest_tokens(uv, 448, patch, stride, size, grid).tolist()
    assert index == [2 * 25 + 3, 2 * 25 + 3, 2 * 25 + 4, 0, round((150 - 16) / 8) * 25 + 24]
    # pixels near the right edge go to patches 22, 23 and 24 in turn (the reference's clamp sends all to 24)
    edge = torch.tensor([[2.0 * x, 2.0 * 16] for x in (192.5, 199.5, 200.5, 207.5, 212.5)])
    assert [i % 25 for i in nearest_tokens(edge, 448, patch, stride, size, grid).tolist()] == [22, 23, 23, 24, 24]


def test_the_references_bins_truncate_to_a_pixel_index_first():
    """The reference bins trunc(u − ½), then rounds (p − 15.5)/8: a point in the left half of a pixel
    goes one pixel left. The boundary between tokens 0 and 1 is at u = 20 (continuous) and 20.5 (binned)."""
    patch, stride, size, grid = 32, 8, 224, (25, 25)
    uv = torch.tensor([[20.3, 16.0], [20.7, 16.0], [19.9, 16.0]])
    exact = nearest_tokens(uv, 224, patch, stride, size, grid).tolist()
    ref = nearest_tokens(uv, 224, patch, stride, size, grid, bins="reference").tolist()
    assert exact == [1, 1, 0] and ref == [0, 1, 0]
    with pytest.raises(ValueError, match="bins"):
        nearest_tokens(uv, 224, patch, stride, size, grid, bins="nope")


def _grid(values):
    """A (1, 1, len, c) token grid from rows of values."""
    return torch.tensor(values, dtype=torch.float32)[None, None]


def test_view_consistency_is_one_mean_over_every_vertex_and_pair():
    # three views on a 1 × 3 grid of 2-d tokens; by hand:
    tokens = torch.cat([_grid([[1, 0], [0, 1], [1, 1]]), _grid([[1, 0], [1, 0], [0, 1]]), _grid([[3, 4], [0, 1], [1, 0]])])
    index = torch.tensor([[0, 1, 2, 2], [0, 1, 2, 0], [0, 0, 1, 2]])  # each vertex's token per view
    visible = torch.tensor([[True, True, True, False], [True, True, True, True], [True, False, True, False]])
    # pair (0,1): vertices 0, 1, 2 visible in both, cosines 1, 0, cos((1,1),(0,1)) = 1/√2
    # pair (1,2): vertices 0 and 2: cos((1,0),(3,4)) = 0.6, cos((0,1),(0,1)) = 1
    cosines = [1.0, 0.0, 2 ** -0.5, 0.6, 1.0]
    loss = view_consistency_loss(tokens, index, visible, [(0, 1), (1, 2)])
    assert loss.item() == pytest.approx(1 - np.mean(cosines), abs=1e-6)  # pooled: 5 entries, not 2 pair means
    assert loss.item() != pytest.approx(1 - np.mean([np.mean(cosines[:3]), np.mean(cosines[3:])]), abs=1e-3)
    hidden = torch.zeros_like(visible)
    assert view_consistency_loss(tokens, index, hidden, [(0, 1)]).item() == 0.0  # no vertex seen twice


def test_view_consistency_counts_vertices_that_share_a_token_pair():
    tokens = torch.cat([_grid([[1, 0], [0, 1]]), _grid([[1, 1], [1, 0]])])
    index = torch.tensor([[0, 0, 0, 1], [0, 0, 0, 1]])  # three vertices on token pair (0, 0), one on (1, 1)
    visible = torch.ones(2, 4, dtype=torch.bool)
    loss = view_consistency_loss(tokens, index, visible, [(0, 1)])
    assert loss.item() == pytest.approx(1 - (3 * 2 ** -0.5 + 0.0) / 4, abs=1e-6)


def test_view_consistency_compares_a_fixed_random_subset_of_at_most_vc_max_vertices(monkeypatch):
    """A mesh with more vertices than --vc-max-vertices: the same subset of that many, drawn from the
    run's seed, in every view of every iteration; a mesh with fewer uses all of them."""
    from mideform.config import resolve_config
    from mideform.geometry.shapes import icosphere
    from mideform.guidance.clip.encoders import load_encoder
    from mideform.render.renderer import Renderer
    from mideform.run.assemble import assemble, prepare_guidance

    V, F = icosphere(2)  # 162 vertices
    import mideform.guidance.clip.guidance as clip_guidance

    asked = []  # the vertices each view-consistency view compares: the renderer reports each vertex's index as its uv
    real = Renderer.visibility

    def visibility(self, Vx, cam, vertices=None):
        visible, uv = real(self, Vx, cam, vertices)
        return torch.ones_like(visible), torch.arange(len(uv), dtype=uv.dtype)[:, None].repeat(1, 2)

    real_tokens = clip_guidance.nearest_tokens
    monkeypatch.setattr(Renderer, "visibility", visibility)
    monkeypatch.setattr(clip_guidance, "nearest_tokens",
                        lambda uv, *a, **k: (asked.append(uv[:, 0].long().clone()), real_tokens(uv, *a, **k))[1])
    cfg = resolve_config("tiny", prompt=("a cube",), vc_max_vertices=50, views=3, vc_views=0)
    d = assemble(V, F, cfg, prepare_guidance(cfg, encoder=load_encoder("tiny")))
    keep = d.guidance.vc_vertices
    assert len(keep) == 50 and torch.equal(keep, keep.unique()) and int(keep.max()) < len(V)
    for t in range(2):
        d.step(t)
    assert len(asked) >= 4 and all(torch.equal(a, keep) for a in asked)
    again = assemble(V, F, cfg, prepare_guidance(cfg, encoder=load_encoder("tiny"))).guidance.vc_vertices
    seeded = resolve_config("tiny", prompt=("a cube",), vc_max_vertices=50, seed=1)
    other = assemble(V, F, seeded, prepare_guidance(seeded, encoder=load_encoder("tiny")))
    assert torch.equal(again, keep) and not torch.equal(other.guidance.vc_vertices, keep)
    for cap in (0, 500):  # 0: every vertex; more than the mesh has: every vertex
        capped = resolve_config("tiny", prompt=("a cube",), vc_max_vertices=cap)
        full = assemble(V, F, capped, prepare_guidance(capped, encoder=load_encoder("tiny")))
        assert torch.equal(full.guidance.vc_vertices, torch.arange(len(V)))
