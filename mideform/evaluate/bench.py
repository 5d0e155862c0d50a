"""``mideform bench``: the mean time of each stage of an iteration, and peak memory.

Runs the real loop (``Deformation.step``) on a procedural sphere with the run's guidance (for
CLIP's, a ViT encoder with random weights by default: timing does not depend on them), skipping
the first iteration (kernel compilation). With ``--compare-vc`` it also runs without view consistency and prints the ratio.
"""
from __future__ import annotations

import time

import numpy as np

from ..config import resolve_config
from ..guidance.precision import guidance_precision
from ..optimize.deformation import STAGES
from ..run.assemble import assemble, prepare_guidance
from ..optimize.views import vc_active
from ..render.backend import VARIANTS, peak_memory_mib, resolve_device

__all__ = ["run_bench", "time_iterations"]


def time_iterations(V, F, cfg, prepared: dict, iters: int, device: str = "cpu") -> dict:
    """Mean seconds per stage over ``iters`` iterations after one warm-up: {stage: s, 'total': s,
    'uploads': vertex uploads to the scene per iteration}. prepared : as ``assemble``'s."""
    d = assemble(V, F, cfg, prepared, device=device)
    d.step(0)
    sums = dict.fromkeys(STAGES, 0.0)
    with_vc = []
    t0 = time.perf_counter()
    for t in range(1, iters + 1):
        times = d.step(t).times
        for k, v in times.items():
            sums[k] = sums.get(k, 0.0) + v  # a guidance's own stage name, too
        if vc_active(cfg, t):
            with_vc.append(sum(times.values()))
    wall = (time.perf_counter() - t0) / iters
    uploads = (d.imaging.uploads + d.source_imaging.uploads) / (iters + 1)
    out = {k: v / iters for k, v in sums.items()}
    out["uploads"] = uploads
    out["other"] += max(wall - sum(out.values()), 0.0)  # loop overhead outside the timed stages
    out["total"] = wall
    out["with_vc"] = float(np.mean(with_vc)) if with_vc else None
    return out


def _print(label, times):
    total = times["total"]
    print(f"\n{label}: {total:.3f} s per iteration")
    for k in STAGES:
        print(f"  {k:<12} {times[k]*1e3:9.1f} ms  {100*times[k]/total:5.1f} %")
    core = times["render_fwd"] + times["render_bwd"] + times["guidance_fwd"] + times["guidance_bwd"]
    print(f"  outside render + guidance: {100*(total-core)/total:.1f} %")
    print(f"  vertex uploads to the scenes per iteration: {times['uploads']:.1f}")
    if times.get("with_vc"):
        print(f"  iterations that compute view consistency: {times['with_vc']:.3f} s each")


def run_bench(settings: dict, preset: str = "cpu", iters: int = 6, subdivisions: int = 4,
              compare_vc: bool = False, shape: str = "sphere") -> dict:
    """Time ``iters`` iterations on the procedural ``shape`` (sphere: an icosphere) at ``subdivisions`` with ``settings`` (DeformConfig fields over
    the preset); with ``compare_vc`` also without view consistency. Prints and returns the times."""
    from ..geometry.shapes import make_shape

    V, F = make_shape(shape, subdivisions)
    over = dict(dict(prompt="a cube", base_prompt="a sphere", encoder="random:ViT-B-32"), **settings)
    cfg = resolve_config(preset, **over)
    device, why = resolve_device(cfg.device)
    prepared = prepare_guidance(cfg, device)
    print(f"device: {device} (Mitsuba {VARIANTS[device]}, torch {device}{'; ' + why if why else ''}); encoder "
          f"precision {guidance_precision(cfg.precision, device)}")
    print(f"mesh: {shape}({subdivisions}) {len(V)} vertices, {len(F)} faces; guidance {cfg.guidance}; "
          f"{cfg.views} views at {cfg.res}², spp {cfg.spp}, sppp {cfg.sppp}; "
          f"vc stride {cfg.vc_stride} on {cfg.vc_views or 'all'} views; {iters} iterations")
    results = {}
    if cfg.vc:
        results["all losses"] = time_iterations(V, F, cfg, prepared, iters, device)
        _print("all losses", results["all losses"])
    if not cfg.vc or compare_vc:
        cfg_novc = resolve_config(preset, **dict(over, vc=False))
        results["no view consistency"] = time_iterations(V, F, cfg_novc, prepared, iters, device)
        _print("no view consistency", results["no view consistency"])
    if len(results) == 2:
        a, b = results["all losses"]["total"], results["no view consistency"]["total"]
        print(f"\nview consistency adds {100*(a/b-1):.1f} % to an iteration ({a:.3f} s vs {b:.3f} s)")
    peak = peak_memory_mib(device)
    print(f"peak memory (max RSS): {peak['rss']:.0f} MiB")
    if "cuda" in peak:
        print(f"peak CUDA memory (torch): {peak['cuda']:.0f} MiB")
    results["device"] = {"device": device, "variant": VARIANTS[device], "encoder_precision": guidance_precision(cfg.precision, device)}
    return results
