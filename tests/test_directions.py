"""The direction loss's parts (``training/directions.py``) and the paired renders it trains on."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from training.directions import (contrast_image_loss, contrast_loss, direction_loss, direction_retrieval, growth_loss, hand_loss, hold_off_loss,
                                 opposite_loss, plain_index, text_directions)
from training.families import caption


def _combo(fam, size=None, mod=None):
    return (fam, size, mod, caption(fam, size, mod))


def test_plain_index_points_each_attributed_caption_at_its_family_plain_one():
    combos = [_combo("box"), _combo("box", "tall"), _combo("sphere", None, "twisted"), _combo("sphere"),
              _combo("cone", "flat")]
    assert plain_index(combos).tolist() == [-1, 0, 3, -1, -1]  # the cone has no plain caption here


def test_text_directions_are_unit_caption_changes():
    emb = torch.tensor([[1.0, 0.0], [1.0, 3.0], [5.0, 3.0]])
    ids, d = text_directions(emb, np.array([-1, 0, 0]))
    assert ids.tolist() == [1, 2]
    assert torch.allclose(d, torch.tensor([[0.0, 1.0], [0.8, 0.6]]))


def test_retrieval_ranks_an_image_change_by_its_direction_not_its_length():
    dirs = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    change = torch.tensor([[10.0, 1.0], [0.1, 0.2], [0.0, -5.0]])  # nearest: 0, 2, none (opposite of 1)
    r = direction_retrieval(change, dirs, torch.tensor([0, 2, 1]))
    assert r["change_to_text_change_R@1"] == pytest.approx(2 / 3) and r["change_to_text_change_R@5"] == 1.0
    # the loss falls as the changes turn towards their own directions
    far = direction_loss(change, dirs, torch.tensor([0, 2, 1]), torch.tensor(10.0))
    near = direction_loss(torch.tensor([[1.0, 0.0], [0.6, 0.8], [0.0, 1.0]]), dirs, torch.tensor([0, 2, 1]),
                          torch.tensor(10.0))
    assert near < far


def test_hand_loss_is_lowest_when_a_mirrored_change_points_against_its_own_direction():
    dirs = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    targets = torch.tensor([0, 1])
    against = hand_loss(torch.tensor([[-3.0, 0.0], [0.0, -0.5]]), dirs, targets)
    along = hand_loss(torch.tensor([[3.0, 0.0], [0.0, 0.5]]), dirs, targets)
    across = hand_loss(torch.tensor([[0.0, 2.0], [2.0, 0.0]]), dirs, targets)  # each along the other's direction
    assert against.item() == pytest.approx(-1.0) and along.item() == pytest.approx(1.0)
    assert across.item() == pytest.approx(0.0, abs=1e-6)
    # a kept change (a mirrored stretch) is held on its own direction: along it is the low loss
    keep = torch.tensor([False, True])
    assert hand_loss(torch.tensor([[-3.0, 0.0], [0.0, 0.5]]), dirs, targets, keep).item() == pytest.approx(-1.0)
    assert hand_loss(torch.tensor([[-3.0, 0.0], [0.0, -0.5]]), dirs, targets, keep).item() == pytest.approx(0.0)


def test_hand_loss_with_the_own_change_is_half_the_mirrored_cosine_minus_the_own_one():
    """``own_change``: the unmirrored twist is pulled along its text change as the mirrored one is
    pushed against it; the other hand alone can no longer meet the loss."""
    dirs = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    targets = torch.tensor([0, 1])
    mirrored = torch.tensor([[-3.0, 0.0], [0.0, -0.5]])  # cosines −1, −1
    assert hand_loss(mirrored, dirs, targets, own_change=torch.tensor([[2.0, 0.0], [0.0, 4.0]])).item() \
        == pytest.approx(-1.0)
    # the own changes across their directions (cosine 0): only the mirrored half counts
    assert hand_loss(mirrored, dirs, targets, own_change=torch.tensor([[0.0, 2.0], [1.0, 0.0]])).item() \
        == pytest.approx(-0.5)
    # an own change that points against its direction costs as much as a mirrored one along it
    assert hand_loss(mirrored, dirs, targets, own_change=torch.tensor([[-2.0, 0.0], [0.0, -4.0]])).item() \
        == pytest.approx(0.0, abs=1e-6)
    own = torch.tensor([[1.0, 1.0], [1.0, 1.0]], requires_grad=True)
    hand_loss(mirrored, dirs, targets, own_change=own).backward()
    assert own.grad[0, 0] < 0 and own.grad[1, 1] < 0  # descending raises each own cosine


def test_hold_off_loss_is_the_mean_squared_cosine_to_the_direction_held_off():
    dirs = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    rows = torch.tensor([1, 1])
    assert hold_off_loss(torch.tensor([[3.0, 0.0], [-2.0, 0.0]]), dirs, rows).item() == pytest.approx(0.0)
    # along it or against it costs alike: a stretch must not point against the twist either
    assert hold_off_loss(torch.tensor([[0.0, 3.0], [0.0, -1.0]]), dirs, rows).item() == pytest.approx(1.0)
    assert hold_off_loss(torch.tensor([[1.0, 1.0], [0.0, 2.0]]), dirs, rows).item() == pytest.approx(0.75)


def test_opposite_loss_is_zero_once_opposite_text_changes_are_margin_apart():
    s = 0.5 ** 0.5
    dirs = torch.tensor([[1.0, 0.0], [s, s], [-1.0, 0.0], [0.0, 1.0]])
    first, second = torch.tensor([0, 0]), torch.tensor([1, 2])
    # cosines 0.71 and −1 at margin 0.5: (0.71 + 0.5)² and nothing
    assert opposite_loss(dirs, first, second, 0.5).item() == pytest.approx((s + 0.5) ** 2 / 2)
    assert opposite_loss(dirs, torch.tensor([0, 2]), torch.tensor([2, 0]), 0.5).item() == 0.0
    # orthogonal changes are not yet apart: cosine 0 costs the margin squared
    assert opposite_loss(dirs, torch.tensor([0]), torch.tensor([3]), 0.5).item() == pytest.approx(0.25)
    d = dirs.clone().requires_grad_(True)
    opposite_loss(d, torch.tensor([0]), torch.tensor([1]), 0.5).backward()
    assert d.grad[1, 0] > 0  # descending turns the second change away from the first


def test_contrast_loss_asks_each_text_change_for_its_own_change_of_the_same_object():
    twist, size = torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 1.0]])
    scale = torch.tensor(10.0)
    # a flattening that scores on the twist's direction as much as the twist does: log 2 from that side
    alike = contrast_loss(torch.tensor([[1.0, 1.0]]), torch.tensor([[1.0, 1.0]]), twist, size, scale).item()
    assert alike == pytest.approx(np.log(2.0))
    # each change on its own direction only: cosines 1 and 0 each way, so softplus(−10) from both sides
    apart = contrast_loss(torch.tensor([[2.0, 0.0]]), torch.tensor([[0.0, 3.0]]), twist, size, scale).item()
    assert apart == pytest.approx(np.log1p(np.exp(-10.0)), rel=1e-2)  # float32
    swapped = contrast_loss(torch.tensor([[0.0, 3.0]]), torch.tensor([[2.0, 0.0]]), twist, size, scale).item()
    assert swapped == pytest.approx(10.0 + np.log1p(np.exp(-10.0)))
    change = torch.tensor([[1.0, 1.0]], requires_grad=True)
    contrast_loss(change, torch.tensor([[0.0, 1.0]]), twist, size, scale).backward()
    assert change.grad[0, 0] < 0 < change.grad[0, 1]  # descending turns the twist's change towards the twist


def test_a_one_sided_contrast_asks_the_twists_text_change_for_the_twist_over_a_warp():
    """``second_dirs`` None (``--contrast-warps``: a warp has no caption): only the twist's text change
    is scored, on the twist's change against the warp's."""
    twist, scale = torch.tensor([[1.0, 0.0]]), torch.tensor(10.0)
    alike = contrast_loss(torch.tensor([[1.0, 1.0]]), torch.tensor([[1.0, 1.0]]), twist, None, scale).item()
    assert alike == pytest.approx(np.log(2.0))
    apart = contrast_loss(torch.tensor([[2.0, 0.0]]), torch.tensor([[0.0, 3.0]]), twist, None, scale).item()
    assert apart == pytest.approx(np.log1p(np.exp(-10.0)), rel=1e-2)
    warp_wins = contrast_loss(torch.tensor([[0.0, 3.0]]), torch.tensor([[2.0, 0.0]]), twist, None, scale).item()
    assert warp_wins == pytest.approx(10.0 + np.log1p(np.exp(-10.0)))
    warp = torch.tensor([[1.0, 1.0]], requires_grad=True)
    contrast_loss(torch.tensor([[1.0, 1.0]]), warp, twist, None, scale).backward()
    assert warp.grad[0, 0] > 0  # descending turns the warp's change away from the twist's direction


def test_contrast_image_loss_asks_each_caption_for_its_own_image_of_the_object():
    e = torch.eye(3)
    plain, twisted, flat = e[[0]], e[[1]], e[[2]]
    scale = torch.tensor(10.0)
    # each caption on its own image only: the other two images score 0, so log(1 + 2e^-10) both ways
    right = contrast_image_loss(plain, twisted, flat, e[[1]], e[[2]], scale).item()
    assert right == pytest.approx(np.log1p(2 * np.exp(-10.0)), rel=1e-2)  # float32
    # "twisted" scoring the flattened image as high as the twisted one: log 2 + … on that side
    tie = contrast_image_loss(plain, twisted, flat, F.normalize(e[1] + e[2], dim=0)[None], e[[2]], scale).item()
    assert tie == pytest.approx(0.5 * (np.log(2 + np.exp(-10 / 2 ** 0.5)) + np.log1p(2 * np.exp(-10.0))), rel=1e-3)
    swapped = contrast_image_loss(plain, flat, twisted, e[[1]], e[[2]], scale).item()
    assert swapped == pytest.approx(10.0, abs=1e-3)  # each caption's image is the other one's


def test_fixed_plain_directions_move_the_attributed_captions_only():
    emb = torch.tensor([[1.0, 0.0], [1.0, 3.0], [5.0, 3.0]], requires_grad=True)
    _, d = text_directions(emb, np.array([-1, 0, 0]), fixed_plain=True)
    (d * torch.tensor([[0.3, 1.0], [1.0, 0.2]])).sum().backward()
    assert emb.grad[0].abs().sum() == 0 and emb.grad[1:].abs().sum() > 0
    assert torch.allclose(d, text_directions(emb, np.array([-1, 0, 0]))[1])  # the same directions


def test_hand_loss_with_fixed_text_moves_the_image_changes_only():
    targets = torch.tensor([0, 1])
    for fixed, text_moves in ((False, True), (True, False)):
        dirs = torch.tensor([[1.0, 0.2], [0.3, 1.0]], requires_grad=True)
        change = torch.tensor([[1.0, 1.0], [2.0, -1.0]], requires_grad=True)
        hand_loss(change, dirs, targets, fixed_text=fixed).backward()
        assert change.grad.abs().sum() > 0
        assert (dirs.grad is not None and dirs.grad.abs().sum() > 0) == text_moves


@pytest.mark.parametrize("family", ["box", "torus", "chair", "cow"])
def test_a_pair_is_one_shape_plain_and_stretched_the_same_way_round(family):
    """The tall twin of a pair is its plain shape stretched along y: the same base draw and turn, so
    that the pair's image change is the attribute's alone."""
    from training.train_bundled import ShapeRenderer

    sr = ShapeRenderer(32, 1)
    for seed in range(3):
        Vp, Va, _ = sr.pair_meshes(_combo(family, "tall"), np.random.default_rng(seed))
        assert Vp.shape == Va.shape
        assert np.ptp(Va[:, 1]) / np.ptp(Va[:, [0, 2]], axis=0).max() > 1.5 * np.ptp(Vp[:, 1]) / np.ptp(Vp[:, [0, 2]], axis=0).max()
        k = np.linalg.lstsq(Vp[:, [0, 2]].reshape(-1, 1), Va[:, [0, 2]].reshape(-1), rcond=None)[0][0]
        assert np.abs(k * Vp[:, [0, 2]] - Va[:, [0, 2]]).max() < 1e-6  # the sections agree up to one scale


@pytest.mark.parametrize("family", ["box", "cone"])
def test_a_family_change_moves_the_sphere_towards_the_family_and_a_mild_one_part_way(family):
    """``sphere_to``: fully, the sphere's points lie on the family's surface; mildly, between the two."""
    from training.families import CHANGE_MILD, _base, sphere_to
    from mideform.geometry.shapes import icosphere

    P, _ = icosphere(4)
    full, F = sphere_to(family, np.random.default_rng(0), mild=0.0, turn=0.0, rounded=0.0)
    mild, _ = sphere_to(family, np.random.default_rng(0), mild=1.0, turn=0.0, rounded=0.0)
    target = _base(family, P)
    norm = lambda V: (V - (V.min(0) + V.max(0)) / 2) * (2 / np.ptp(V, 0).max())  # noqa: E731
    assert F.shape[1] == 3 and full.shape == P.shape
    assert np.abs(full - norm(target)).max() < 1e-9
    # part of the way: the normalised blend (1 − t)·sphere + t·surface for one share t in CHANGE_MILD
    ts = np.linspace(0, 1, 1001)
    err = [np.abs(mild - norm((1 - t) * P + t * target)).max() for t in ts]
    t = ts[int(np.argmin(err))]
    assert min(err) < 1e-3 and CHANGE_MILD[0] <= t <= CHANGE_MILD[1]
    with pytest.raises(ValueError, match="sphere changes into one of"):
        sphere_to("torus", np.random.default_rng(0))


def test_a_pair_is_seen_from_the_same_view():
    from training.train_bundled import ShapeRenderer

    plain, tall = ShapeRenderer(48, 2).render_pair(_combo("sphere", "tall"), np.random.default_rng(0), 2)
    for p, t in zip(plain, tall):
        p, t = p.astype(int), t.astype(int)
        assert (p[:3, :3] == t[:3, :3]).all()  # the same background behind both
        assert (np.abs(p - t).sum(-1) > 30).mean() > 0.05  # and a different shape in front
    assert not (plain[0][:3, :3] == plain[1][:3, :3]).all()  # the two views are two draws


def test_a_growth_pair_is_one_shape_smaller_and_at_full_size_from_the_same_view():
    from training.train_bundled import GROWTH, ShapeRenderer

    sr = ShapeRenderer(48, 2)
    seen = []
    render_both = sr._render_both
    sr._render_both = lambda Vp, Va, r, rng, n: seen.append((Vp, Va)) or render_both(Vp, Va, r, rng, n)
    factors = []
    for seed in range(6):
        small, full = sr.render_growth(_combo("box", "tall", "twisted"), np.random.default_rng(seed), 1)
        Vp, Va = seen[-1]
        g = np.abs(Va).sum() / np.abs(Vp).sum()
        assert np.allclose(Va, g * Vp) and GROWTH[0] <= g <= GROWTH[1]  # the same shape, grown about its centre
        factors.append(g)
        p, f = small[0].astype(int), full[0].astype(int)
        assert (p[:3, :3] == f[:3, :3]).all() and (np.abs(p - f).sum(-1) > 30).mean() > 0.02
    assert min(factors) < 1 < max(factors)  # it grows and shrinks


def test_growth_loss_is_the_growth_changes_size_against_the_attribute_changes():
    growth = torch.tensor([[3.0, 4.0], [0.0, 0.0]], requires_grad=True)  # squared norms 25 and 0
    attrs = torch.tensor([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]], requires_grad=True)  # 1, 4, 2
    loss = growth_loss(growth, attrs)
    assert float(loss.detach()) == pytest.approx(12.5 / (7 / 3))
    loss.backward()
    assert attrs.grad is None or not attrs.grad.any()  # the attribute changes are the yardstick, not moved
    assert growth.grad[0].norm() > 0 and float(growth_loss(torch.zeros(2, 2), attrs)) == 0.0


def test_the_loss_asks_a_text_change_to_prefer_its_own_image_change():
    """A flattened shape's change that scores as high on "tall"'s direction as the stretched one's is
    penalised: the text→image half sees it as a rival in the batch."""
    dirs = torch.tensor([[1.0, 0.0], [0.0, 1.0]])  # "tall", "flat"
    targets = torch.tensor([0, 1])
    own_only = torch.tensor([[1.0, 0.0], [0.9, 0.44]])  # the flat change leans on "tall" nearly as the tall one does
    apart = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    scale = torch.tensor(10.0)
    assert direction_loss(apart, dirs, targets, scale, both=True) < direction_loss(own_only, dirs, targets, scale, both=True)
    # the text→image half (both = its mean with image→text) penalises the rival of its own
    t2i = lambda x: 2 * direction_loss(x, dirs, targets, scale, True) - direction_loss(x, dirs, targets, scale)  # noqa: E731
    assert t2i(own_only) > t2i(apart) + 0.1


def test_pair_batches_hold_two_pairs_of_one_family():
    from training.directions import pair_batch

    fam = np.array(["box"] * 50 + ["sphere"] * 30 + ["chair"] * 20)
    b = pair_batch(fam, 16, np.random.default_rng(0))
    assert len(b) == 16 and b.max() < 100
    assert (fam[b[:8]] == fam[b[8:]]).all()
