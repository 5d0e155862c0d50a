"""RADmesh's normals with a scale per vertex (--param normals-scale): the clamp, the identity, growth."""
import numpy as np
import pytest
import torch

from mideform.geometry import normalize
from mideform.geometry.shapes import icosphere
from mideform.parameterization import build_parameterization
from mideform.parameterization.normals_scale import softcap

# RADmesh's own softcap and leaky clamps (radmesh/deformations.py, run outside this repository on
# these inputs): min 0.005, max 10, softcap_k 12, their localised example's
S = [-1, 0, 0.001, 0.005, 0.5, 1, 2, 5, 9, 10, 11, 20, 100]
THEIRS = [0.005, 0.005, 0.005, 0.005, 0.5, 1, 2, 5, 9, 9.6749927202, 9.89983476607, 9.99999793601, 10]


def test_the_clamp_is_radmeshs_softcap():
    assert np.allclose(softcap(np.array(S, float), 0.005, 10.0, 12.0), THEIRS, rtol=0, atol=1e-9)
    t = torch.tensor(S, dtype=torch.float64, requires_grad=True)
    out = softcap(t, 0.005, 10.0, 12.0)
    assert np.allclose(out.detach().numpy(), THEIRS, atol=1e-9)
    out.sum().backward()
    assert t.grad[5] == 1.0 and 0 < t.grad[9] < 1 and t.grad[0] == 0  # the line below the knee, flat at the floor


@pytest.fixture
def sphere():
    V, F = icosphere(2)
    return normalize(V)[0], F


def test_at_its_identity_it_is_the_normals_and_the_source(sphere):
    V, F = sphere
    scaled = build_parameterization("normals-scale", V, F, normals_local_step="minimiser")
    plain = build_parameterization("normals", V, F, normals_local_step="minimiser")
    assert scaled.parameter.shape == (len(V), 6) and torch.equal(scaled.parameter[:, 3:], torch.ones(len(V), 3))
    with torch.no_grad():
        assert torch.allclose(scaled.vertices(), plain.vertices(), atol=1e-6)
        assert np.abs(scaled.vertices().numpy() - V).max() < 1e-5
    assert np.array_equal(scaled.vertices_at(scaled.parameter, 0.0), V)


def test_a_scale_grows_what_arap_alone_keeps(sphere):
    """Every scale 2 at the source's normals: the mesh doubled about its centroid, which the
    normals alone (edge lengths kept) cannot do."""
    V, F = sphere
    p = build_parameterization("normals-scale", V, F, normals_local_step="minimiser")
    with torch.no_grad():
        p.parameter[:, 3:] = 2.0
        grown = p.vertices().double().numpy()
    c = V.mean(axis=0)
    assert np.abs(grown - (c + 2 * (V - c))).max() < 1e-4
    half = p.vertices_at(p.parameter, 0.5)  # strength: diag(s^0.5): ×√2
    assert np.abs(half - (c + np.sqrt(2) * (V - c))).max() < 1e-4
    assert np.abs(p.vertices_at(p.parameter, 1.0) - grown).max() < 1e-5


def test_the_scales_identity_term_is_their_det_mode(sphere):
    V, F = sphere
    p = build_parameterization("normals-scale", V, F)
    assert float(p.terms()["scale_identity"].detach()) == 0.0
    with torch.no_grad():
        p.parameter[:, 3] = 2.0  # s_x s_y s_z = 2: (2 − 1)² at every vertex, unclamped
        p.parameter[:3, 4] = 30.0
    expected = (np.r_[np.full(3, 59.0), np.ones(len(V) - 3)] ** 2).mean()
    assert float(p.terms()["scale_identity"].detach()) == pytest.approx(expected)


def test_symmetry_is_refused_with_the_scales():
    from mideform.config import ConfigError, DeformConfig

    with pytest.raises(ConfigError, match="normals-scale"):
        DeformConfig(param="normals-scale", symmetry="x").validate()
