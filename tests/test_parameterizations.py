"""The parameterisations through their registry: each kind built the same way, at strength 0 the
source, at strength 1 its own mesh, and its strength domain the one backoff is given."""
import numpy as np
import pytest
import torch

from mideform.config import resolve_config
from mideform.geometry.shapes import icosphere
from mideform.geometry.strength_domain import PER_FACE, PER_VERTEX
from mideform.parameterization import PARAMETERIZATIONS, build_parameterization, settings_of


@pytest.fixture(scope="module")
def ball():
    return icosphere(1)


@pytest.mark.parametrize("kind", ["jacobians", "vertices", "normals"])
def test_every_kind_starts_at_the_source_and_replays_its_own_mesh(ball, kind):
    V, F = ball
    p = build_parameterization(kind, V, F)
    with torch.no_grad():
        assert np.abs(p.vertices().numpy() - V).max() < 1e-3  # iteration 0 is the source (to float32 and gis' turn)
        p.parameter.add_(0.05 * torch.randn(p.parameter.shape, generator=torch.Generator().manual_seed(0)))
        moved = p.vertices().double().numpy()
    if kind.startswith("normals"):  # every rotation the identity: the source itself, not its solve
        assert np.array_equal(p.vertices_at(p.parameter, 0.0), np.asarray(V, dtype=np.float64))
    assert np.abs(p.vertices_at(p.parameter, 0.0) - V).max() < 1e-6
    assert np.abs(p.vertices_at(p.parameter, 1.0) - moved).max() < 1e-4
    n = len(F) if p.strength_domain is PER_FACE else len(V)
    half = p.vertices_at(p.parameter, np.full(n, 0.5))  # one strength per element of its domain
    assert half.shape == V.shape and 0 < np.abs(half - V).max() < np.abs(moved - V).max()
    assert p.report()["kind"] == kind


def test_the_domains_are_the_kinds_own():
    domains = {k: build_parameterization(k, *icosphere(0)).strength_domain for k in PARAMETERIZATIONS}
    assert domains == {"jacobians": PER_FACE, "vertices": PER_VERTEX, "normals": PER_VERTEX, "normals-scale": PER_VERTEX}


def test_a_kinds_settings_come_from_the_config_and_others_are_refused(ball):
    V, F = ball
    cfg = resolve_config("tiny", prompt=("a cube",), param="normals", normals_lambda=16.0)
    assert settings_of("normals", cfg) == {"normals_lambda": 16.0, "normals_local_step": "gis",
                                           "normals_centring": "centroid"}
    assert settings_of("jacobians", cfg) == {}
    assert build_parameterization("normals", V, F, **settings_of("normals", cfg)).solver.lam == 16.0
    with pytest.raises(TypeError, match="no settings"):
        build_parameterization("jacobians", V, F, normals_lambda=2.0)
