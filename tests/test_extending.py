"""docs/extending.md's promise: a third guidance, defined here and registered, drives a run with no
package file changed; and a registered kind is what --guidance and --param choose from."""
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image

from mideform import deform
from mideform.config import ConfigError, resolve_config
from mideform.geometry.shapes import make_shape
from mideform.guidance import GUIDANCES, GuidanceKind, LossTerm, register_guidance
from mideform.guidance.clip.targets import read_image
from mideform.parameterization import PARAMETERIZATIONS


class ImageMse:
    """Pulls every view towards one target picture: mean((render − target)²)."""

    passes = 1

    def __init__(self, target: torch.Tensor):
        self.target = target  # (3,H,W) in [0, 1]

    def terms(self, rendered, clock):
        with clock("guidance_fwd"):
            x = rendered.renders
            target = F.interpolate(self.target[None], size=x.shape[-2:], mode="bilinear", align_corners=False)
            return {"image_mse": (x - target).square().mean()}

    def describe(self):
        return {"kind": "image-mse", "target": list(self.target.shape)}


def _prepare(cfg, device, given):
    return read_image(cfg.image_prompt[0])


def _build(target, cfg, n_verts, device, precision):
    return ImageMse(target.to(device))


@pytest.fixture
def image_mse():
    kind = register_guidance(GuidanceKind(
        name="image-mse", help="mean squared error to a target picture", prepare=_prepare, build=_build,
        terms=(LossTerm("image_mse", 50.0, "mean squared error of the views to the target picture"),)))
    yield kind
    GUIDANCES.unregister(kind.name)


def test_a_third_guidance_registered_in_a_test_drives_a_run(tmp_path, image_mse):
    picture = tmp_path / "target.png"
    Image.fromarray(np.full((32, 32, 3), 20, np.uint8)).save(picture)  # a dark picture: the mesh should fill it
    V, Fc = make_shape("sphere", 2)
    summary = deform((V, Fc), None, None, tmp_path / "run", preset="tiny", progress=False, figures=False,
                     guidance="image-mse", image_prompt=str(picture), iters=6, lr=0.05, background="white")
    rows = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert len(rows) == 6 and all(np.isfinite(r["image_mse"]) for r in rows)
    assert "clip" not in rows[0]  # CLIP's terms do not join unless weighted
    assert summary["guidance"] == {"kind": "image-mse", "target": [3, 32, 32]}
    assert summary["encoder"] is None and set(summary["final_losses"]) == {"image_mse", "identity", "total"}
    result = np.loadtxt([ln[2:] for ln in (tmp_path / "run" / "result.obj").read_text().splitlines()
                         if ln.startswith("v ")])
    moved = np.abs(result - V).max()
    assert moved > 1e-3  # the term's gradient reached the parameter through Mitsuba and the solve


def test_the_registries_are_the_choices(image_mse):
    assert "image-mse" in GUIDANCES and list(PARAMETERIZATIONS) == ["jacobians", "vertices", "normals", "normals-scale"]
    assert resolve_config("tiny", guidance="image-mse", image_prompt="x.png").guidance == "image-mse"
    GUIDANCES.unregister("image-mse")
    with pytest.raises(ConfigError, match="guidance='image-mse': must be one of 'clip', 'sds'"):
        resolve_config("tiny", guidance="image-mse")


def test_a_name_is_registered_once(image_mse):
    with pytest.raises(ValueError, match="already registered"):
        register_guidance(image_mse)


def test_settings_declared_after_the_config_was_collected_are_refused():
    from dataclasses import dataclass

    from mideform.options import option

    @dataclass(frozen=True)
    class Late:
        late_weight: float = option(1.0, "a weight nothing could set")

    kind = GuidanceKind(name="late", help="", prepare=_prepare, build=_build, settings=Late,
                        terms=(LossTerm("late", "late_weight", ""),))
    with pytest.raises(ValueError, match="declares settings, but DeformConfig was collected already"):
        register_guidance(kind)
    assert "late" not in GUIDANCES
