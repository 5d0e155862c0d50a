"""Score distillation's pure maths, without a model: the gradient and the cascade's condition against a
hand computation (a stand-in noise predictor in the UNet's place), both CFG forms, the timestep bounds,
the loss, the stage weights' schedule strings and the view words.

These import only ``score_distillation``, ``options.schedule`` and ``guidance.view_suffix``, none of
which imports diffusers or transformers, so they run without the [diffusion] extra;
``test_the_maths_passes_without_the_diffusion_extra`` runs this file where it cannot be imported.
The model tests (the tiny IF and Stable Diffusion pipelines) are in test_score_distillation.py."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from mideform.guidance.diffusion.guidance import view_suffix
from mideform.guidance.diffusion.score_distillation import (CFG_FORMS, cascaded_condition, guided_noise, sds_gradient,
                                                            sds_loss, timestep_bounds)
from mideform.options import schedule

ALPHAS_CUMPROD = torch.cumprod(1 - torch.linspace(1e-4, 0.02, 1000), 0)  # DDPM's linear schedule


def add_noise(x0, noise, t):
    ab = ALPHAS_CUMPROD[t].view(-1, 1, 1, 1)
    return ab.sqrt() * x0 + (1 - ab).sqrt() * noise


class StandIn:
    """A noise predictor in the UNet's place: a fixed function of everything it is given, with three
    channels more than x₀ (as IF's learned variance), recording its calls."""

    def __init__(self, channels: int):
        self.C, self.calls = channels, []

    def __call__(self, x, t, emb, labels=None):
        self.calls.append((x.clone(), t.clone(), emb.clone(), None if labels is None else labels.clone()))
        shift = (emb.mean((1, 2)) + t / 1000 + (0 if labels is None else labels / 300)).view(-1, 1, 1, 1)
        eps = torch.tanh(x[:, :self.C] * 0.7 + x[:, self.C:].sum(1, keepdim=True) * 0.3 + shift)
        return torch.cat([eps, torch.full_like(eps, 5.0)], 1)


@pytest.mark.parametrize("form", CFG_FORMS)
def test_the_gradient_is_w_t_times_the_guided_noise_less_the_noise(form):
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(2, 3, 8, 8, generator=g) * 2 - 1
    noise = torch.randn(2, 3, 8, 8, generator=g)
    t = torch.tensor([30, 700])
    text, uncond = torch.randn(2, 5, 6, generator=g), torch.randn(2, 5, 6, generator=g)
    predict = StandIn(3)
    got = sds_gradient(predict, x0, t, noise, ALPHAS_CUMPROD, add_noise, text, uncond, 7.5, form)
    # the predictor saw one batch: x_t twice, t twice, the prompt's embeddings then the negative's, no labels
    (x_in, t_in, emb_in, labels_in), = predict.calls
    ab = ALPHAS_CUMPROD[t].view(-1, 1, 1, 1)
    x_t = ab.sqrt() * x0 + (1 - ab).sqrt() * noise
    torch.testing.assert_close(x_in, torch.cat([x_t, x_t]))
    assert t_in.tolist() == [30, 700, 30, 700] and labels_in is None
    torch.testing.assert_close(emb_in, torch.cat([text, uncond]))
    # by hand: both predictions separately (their noise channels only), the guidance, w(t) = 1 − ᾱ_t
    e_y, e_0 = predict(x_t, t, text)[:, :3], predict(x_t, t, uncond)[:, :3]
    e_hat = e_0 + 7.5 * (e_y - e_0) if form == "standard" else e_y + 7.5 * (e_y - e_0)
    torch.testing.assert_close(got, (1 - ab) * (e_hat - noise))
    assert got.abs().max() > 0
    clipped = sds_gradient(predict, x0, t, noise, ALPHAS_CUMPROD, add_noise, text, uncond, 7.5, form, clip=0.1)
    torch.testing.assert_close(clipped, got.clamp(-0.1, 0.1))


def test_the_gradient_is_finite_where_the_prediction_is_not():
    x0, noise, t = torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 4), torch.tensor([500])
    bad = lambda x, t, emb, labels: torch.full((2, 3, 4, 4), float("nan"))  # noqa: E731
    got = sds_gradient(bad, x0, t, noise, ALPHAS_CUMPROD, add_noise, torch.zeros(1, 2, 2), torch.zeros(1, 2, 2), 1.0)
    assert torch.isfinite(got).all()


def test_the_cascaded_stage_two_takes_the_upsampled_image_noised_at_s():
    g = torch.Generator().manual_seed(1)
    z0 = torch.rand(1, 3, 8, 8, generator=g) * 2 - 1
    x0 = torch.rand(1, 3, 32, 32, generator=g) * 2 - 1
    t, s = torch.tensor([500]), torch.tensor([100])
    noise_t, noise_s = torch.randn(1, 3, 32, 32, generator=g), torch.randn(1, 3, 32, 32, generator=g)
    text, uncond = torch.randn(1, 5, 6, generator=g), torch.randn(1, 5, 6, generator=g)
    cond = cascaded_condition(z0, s, noise_s, add_noise, 32)
    ab_s = ALPHAS_CUMPROD[s].view(-1, 1, 1, 1)
    up = F.interpolate(z0, (32, 32), mode="bilinear", align_corners=False)
    torch.testing.assert_close(cond, ab_s.sqrt() * up + (1 - ab_s).sqrt() * noise_s)
    predict = StandIn(3)
    got = sds_gradient(predict, x0, t, noise_t, ALPHAS_CUMPROD, add_noise, text, uncond, 4.0, "gis",
                       condition=cond, class_labels=s)
    # the model's input: x_t with the condition stacked on the channels; s as the labels of both halves
    ab = ALPHAS_CUMPROD[t].view(-1, 1, 1, 1)
    inp = torch.cat([ab.sqrt() * x0 + (1 - ab).sqrt() * noise_t, cond], 1)
    (x_in, _, _, labels_in), = predict.calls
    torch.testing.assert_close(x_in, torch.cat([inp, inp]))
    assert labels_in.tolist() == [100, 100]
    e_y, e_0 = predict(inp, t, text, s)[:, :3], predict(inp, t, uncond, s)[:, :3]
    torch.testing.assert_close(got, (1 - ab) * (e_y + 4.0 * (e_y - e_0) - noise_t))  # against x₀'s noise only
    other = sds_gradient(predict, x0, t, noise_t, ALPHAS_CUMPROD, add_noise, text, uncond, 4.0, "gis",
                         condition=cond, class_labels=torch.tensor([900]))
    assert (other - got).abs().max() > 1e-6  # the labels reach the model


def test_the_two_cfg_forms_differ_by_one_in_the_scale():
    a, b = torch.randn(3, 3), torch.randn(3, 3)
    torch.testing.assert_close(guided_noise(a, b, 100.0, "gis"), guided_noise(a, b, 101.0, "standard"))
    torch.testing.assert_close(guided_noise(a, b, 1.0, "standard"), a)  # scale 1: the prompt's own prediction
    with pytest.raises(ValueError):
        guided_noise(a, b, 1.0, "other")


def test_the_loss_gradient_is_g_over_b_and_clipping_clamps():
    x = torch.randn(4, 3, 8, 8, requires_grad=True)
    g = torch.randn(4, 3, 8, 8)
    sds_loss(x, g).backward()
    torch.testing.assert_close(x.grad, g / 4)
    assert timestep_bounds(1000, 0.02, 0.98) == (20, 980)
    assert timestep_bounds(1000, 1.0, 1.0) == (999, 999)  # never an empty range
    with pytest.raises(ValueError):
        timestep_bounds(1000, 0.5, 0.2)


def test_view_words():
    assert view_suffix(10, 0) == ", front view" and view_suffix(10, 180) == ", back view"
    assert view_suffix(10, 90) == ", side view" and view_suffix(70, 0) == ", overhead view"
    assert view_suffix(10, -40) == ", front view" and view_suffix(10, 400) == ", front view"


def test_the_stage_two_schedule():
    w = schedule("0.0>0.2:1000; 0.2>0.3:750")
    assert w(0) == 0.0 and w(999) == pytest.approx(0.2) and w(1749) == pytest.approx(0.3) and w(5000) == 0.3
    assert w(499) == pytest.approx(0.2 * 499 / 999)
    assert schedule(0.25)(123) == 0.25 and schedule("0.3")(7) == 0.3
    for bad in ("0.1>0.2", "x", "0.1:0"):
        with pytest.raises(ValueError):
            schedule(bad)


# --- without the [diffusion] extra ----------------------------------------------------------------------
EXTRA = ("diffusers", "transformers", "accelerate", "sentencepiece", "google.protobuf")  # pyproject's [diffusion]

# a fresh interpreter in which the extra's packages cannot be imported (ModuleNotFoundError, as where
# they are not installed: pytest.importorskip would skip), running this file's other tests
BLOCKED_RUN = """
import json, sys
BLOCKED = {extra!r}

class NotInstalled:
    def find_spec(self, name, path=None, target=None):
        if any(name == b or name.startswith(b + ".") for b in BLOCKED):
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)

sys.meta_path.insert(0, NotInstalled())
for b in BLOCKED:
    try:
        __import__(b)
    except ImportError:
        pass
    else:
        raise SystemExit(f"{{b}} imported despite the block")
import pytest

class Outcomes:
    def __init__(self):
        self.seen = {{}}

    def pytest_runtest_logreport(self, report):
        if report.when == "call" or report.outcome != "passed":
            self.seen.setdefault(report.outcome, []).append(report.nodeid)

    def pytest_collectreport(self, report):
        if report.failed:
            self.seen.setdefault("failed", []).append(report.nodeid)

outcomes = Outcomes()
code = pytest.main([{path!r}, "-q", "-p", "no:cacheprovider", "--deselect", {this!r}], plugins=[outcomes])
print("OUTCOMES " + json.dumps(dict(outcomes.seen, code=int(code),
                                    loaded=sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED))))
"""


def test_the_maths_passes_without_the_diffusion_extra():
    """Every other test of this file passes, none skipped, in an interpreter where the [diffusion]
    extra cannot be imported."""
    if os.environ.get("MIDEFORM_MATHS_BLOCKED"):  # never from inside the run below
        pytest.skip("already inside the blocked run")
    here = Path(__file__).resolve()
    root = here.parents[1]
    this = f"{here.relative_to(root).as_posix()}::test_the_maths_passes_without_the_diffusion_extra"
    code = BLOCKED_RUN.format(extra=EXTRA, path=str(here.relative_to(root)), this=this)
    env = dict(os.environ, MIDEFORM_MATHS_BLOCKED="1", PYTEST_DISABLE_PLUGIN_AUTOLOAD="1")
    run = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True, timeout=300)
    line = [ln for ln in run.stdout.splitlines() if ln.startswith("OUTCOMES ")]
    assert run.returncode == 0 and line, run.stdout[-3000:] + run.stderr[-3000:]
    got = json.loads(line[-1][len("OUTCOMES "):])
    expected = {item.split("::")[-1] for item in _this_files_tests()} - {"test_the_maths_passes_without_the_diffusion_extra"}
    assert got["code"] == 0 and not got.get("failed") and not got.get("skipped"), got
    assert {nodeid.split("::")[-1] for nodeid in got["passed"]} == expected, got
    assert got["loaded"] == []


def _this_files_tests() -> list[str]:
    """The node names of this module's tests (parametrised ones with their ids)."""
    names = []
    for name, obj in globals().items():
        if not name.startswith("test_") or not callable(obj):
            continue
        marks = [m for m in getattr(obj, "pytestmark", []) if m.name == "parametrize"]
        if marks:
            names += [f"{name}[{v}]" for v in marks[0].args[1]]
        else:
            names.append(name)
    return names
