"""Score distillation's cost on this machine: a full-size Stable Diffusion 1.5 UNet and VAE, random weights.

    python benchmarks/sds_speed.py [--views 1] [--res 512] [--iters 3] [--json benchmarks/results/sds_speed_cpu.json]
    python benchmarks/sds_speed.py --device cuda --preset geometry-in-style --iters 20 --json out/sds_cuda.json

With ``--preset`` (default cpu) its settings hold, but for the model (Stable Diffusion's random
architecture; the preset's IF stages I and II are not built) and, unless given, --views and --res.

The UNet is diffusers' ``UNet2DConditionModel`` with its default configuration and
``cross_attention_dim=768`` (Stable Diffusion 1.5's: 859.5 M parameters), the VAE an
``AutoencoderKL`` with Stable Diffusion's configuration (83.7 M), both randomly initialised in
fp32 (the CPU's dtype), with a DDPMScheduler of SD's schedule and random prompt embeddings
(1, 77, 768): no weights are needed, and the arithmetic is the real models'. Each iteration is a
real ``Deformation.step`` of ``--guidance sds`` on ``icosphere(3)``: the render at ``--res``, the
resize to 512², the VAE's encoder (differentiable, one view at a time), the UNet at batch 2·views
(classifier-free guidance), the gradient, the VAE's backward (recomputing its forward per view),
Mitsuba's adjoint and the solve. Prints and writes seconds per iteration after one warm-up, where
they go (render, VAE forward, UNet, backward: the VAE's and the renderer's, solve, other) and the
peak memory of the process (max RSS).

IF's full-size configurations are published only on the gated Hub; this benchmark times Stable
Diffusion alone (docs/performance.md says so).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from mideform import __version__
from mideform.config import DeformConfig, resolve_config
from mideform.geometry.shapes import icosphere
from mideform.guidance.diffusion.score_model import ScoreModel
from mideform.guidance.diffusion.guidance import DiffusionParts
from mideform.render.backend import peak_memory_mib
from mideform.run.assemble import assemble

SD_VAE = dict(in_channels=3, out_channels=3, latent_channels=4, layers_per_block=2, sample_size=512,
              block_out_channels=(128, 256, 512, 512), down_block_types=("DownEncoderBlock2D",) * 4,
              up_block_types=("UpDecoderBlock2D",) * 4)
SD_SCHEDULE = dict(num_train_timesteps=1000, beta_start=0.00085, beta_end=0.012, beta_schedule="scaled_linear")


def sd_parts(device: str = "cpu") -> tuple[DiffusionParts, dict]:
    from diffusers import AutoencoderKL, DDPMScheduler, UNet2DConditionModel

    torch.manual_seed(0)
    dtype = torch.float16 if device == "cuda" else torch.float32  # as load_score_model loads them
    unet = UNet2DConditionModel(cross_attention_dim=768).eval().requires_grad_(False).to(device, dtype)
    vae = AutoencoderKL(**SD_VAE).eval().requires_grad_(False).to(device, dtype)
    sizes = {"unet_parameters": sum(p.numel() for p in unet.parameters()),
             "vae_parameters": sum(p.numel() for p in vae.parameters())}
    model = ScoreModel("sd", unet, DDPMScheduler(**SD_SCHEDULE), vae, "(random SD 1.5 architecture)", dtype,
                       torch.device(device), 512)
    emb = torch.randn(1, 77, 768)
    return DiffusionParts(model, None, {"a cube": emb}, torch.randn(1, 77, 768), {}), sizes


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--views", type=int, help="views per iteration (default 1, or the preset's)")
    p.add_argument("--res", type=int, help="render size (default 512, or the preset's)")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    p.add_argument("--preset", default="cpu")
    p.add_argument("--iters", type=int, default=3, help="timed iterations after one warm-up")
    p.add_argument("--json", default="benchmarks/results/sds_speed_cpu.json")
    a = p.parse_args(argv)
    parts, sizes = sd_parts(a.device)
    unet_time = []
    predict = parts.stage1.predict

    def timed_predict(*args, **kw):
        t0 = time.perf_counter()
        out = predict(*args, **kw)
        unet_time.append(time.perf_counter() - t0)
        return out

    parts.stage1.predict = timed_predict
    plain = a.preset == "cpu"
    views, res = a.views or (1 if plain else None), a.res or (512 if plain else None)
    cfg = resolve_config(a.preset, prompt="a cube", guidance="sds", views=views, res=res, spp=1 if plain else None,
                         iters=a.iters + 1, encoder="tiny", device=a.device)
    cfg = DeformConfig(**dict(cfg.to_dict(), diffusion="sd:(random)", diffusion_stage2=None))
    V, F = icosphere(3)
    if a.device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    d = assemble(V, F, cfg, {"sds": parts}, device=a.device)
    rows = []
    for t in range(a.iters + 1):
        unet_time.clear()
        t0 = time.perf_counter()
        step = d.step(t)
        wall = time.perf_counter() - t0
        if t > 0:
            times = dict(step.times)
            unet = sum(unet_time)
            times["guidance_fwd"] = times.get("guidance_fwd", 0.0) - unet  # the VAE's forward and the resizes
            rows.append({"wall_s": wall, "unet_s": unet, **times})
        print(f"iteration {t}{' (warm-up)' if t == 0 else ''}: {wall:.2f} s (UNet {sum(unet_time):.2f} s)", flush=True)
    mean = {k: float(np.mean([r.get(k, 0.0) for r in rows])) for k in rows[0]}
    peak = peak_memory_mib(a.device)
    result = {"benchmark": "sds_speed", "mideform_version": __version__,
              "command": "python benchmarks/sds_speed.py " + " ".join(argv or sys.argv[1:]),
              "model": "Stable Diffusion 1.5 architecture (UNet2DConditionModel(cross_attention_dim=768), AutoencoderKL), "
                       "random weights", "dtype": str(parts.stage1.dtype).replace("torch.", ""), **sizes, "device": a.device,
              "preset": a.preset, "views": cfg.views, "res": cfg.res, "param": cfg.param, "passes": cfg.sds_passes,
              "iters": a.iters, "torch_threads": torch.get_num_threads(), "mean": mean, "peak_rss_mib": peak["rss"],
              "peak_gpu_mib": peak.get("cuda"), "rows": rows}
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=1))
    Path(a.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
