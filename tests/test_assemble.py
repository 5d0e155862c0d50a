"""Assembly: the run's guidance is its own kind, with CLIP's terms joining only where weighted."""
from mideform.config import resolve_config
from mideform.guidance.guidance import guidance_parts


def test_clip_joins_score_distillation_only_when_weighted():
    sds = resolve_config("tiny", prompt=("a cube",), guidance="sds", diffusion="if:/nowhere")
    assert [k.name for k in guidance_parts(sds)] == ["sds"] and (sds.w_clip, sds.w_delta, sds.beta) == (0, 0, 0)
    both = resolve_config("tiny", prompt=("a cube",), guidance="sds", diffusion="if:/nowhere", w_clip=0.5)
    assert [k.name for k in guidance_parts(both)] == ["sds", "clip"] and both.w_delta == 0.0


def test_a_clip_run_has_clip_alone():
    cfg = resolve_config("tiny", prompt=("a cube",))
    assert [k.name for k in guidance_parts(cfg)] == ["clip"] and cfg.w_sds == 1.0
