"""The step is generic: a guidance is given the source's renders and the vertices' visibility only
when it asks for them, and its stage times are the step's stages."""
import torch

from mideform.config import resolve_config
from mideform.geometry.shapes import icosphere
from mideform.optimize.deformation import STAGES
from mideform.run.assemble import assemble, prepare_guidance


class Probe:
    """Records what the step hands it; its one term is the renders' mean."""

    passes = 1

    def __init__(self, uses_source: bool, uses_visibility: bool):
        self.uses_source, self.uses_visibility, self.seen = uses_source, uses_visibility, []

    def terms(self, rendered, clock):
        self.seen.append(rendered)
        with clock("guidance_fwd"):
            return {"clip": rendered.renders.mean()}  # a declared term name, so it has a weight

    def describe(self):
        return {"kind": "probe"}


def _step(probe, **settings):
    V, F = icosphere(1)
    cfg = resolve_config("tiny", prompt=("a cube",), vc_every=1, **settings)
    d = assemble(V, F, cfg, prepare_guidance(cfg))
    d.guidance = probe  # the step's own guidance, in place of the one assembled
    return d.step(0)


def test_a_guidance_that_asks_for_nothing_gets_only_the_views():
    probe = Probe(False, False)
    result = _step(probe)
    rendered = probe.seen[0]
    assert rendered.source_renders is None and rendered.visibility == ()
    assert rendered.renders.shape[:2] == (2, 3) and rendered.renders.requires_grad
    assert set(result.times) <= set(STAGES) and result.times["guidance_fwd"] > 0
    assert result.similarities == [] and torch.isfinite(torch.tensor(result.losses["total"]))


def test_the_source_and_the_visibility_are_rendered_when_asked_for():
    probe = Probe(True, True)
    _step(probe)
    rendered = probe.seen[0]
    assert rendered.source_renders is not None and rendered.source_renders.shape == rendered.renders.shape
    assert not rendered.source_renders.requires_grad
    assert len(rendered.visibility) == len(rendered.views.vc_views) >= 2
    visible, uv = rendered.visibility[0]
    assert visible.dtype == torch.bool and uv.shape == (len(visible), 2) and visible.any()
