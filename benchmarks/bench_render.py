"""Renderer cost per view: forward and backward, `direct` vs `direct_projective`.

    python benchmarks/bench_render.py [--repeats 5]

For 2.5k- and 10k-vertex spheres, 128² and 224², spp 4 and 8 (sppp 1), prints the mean
forward and backward time of one view and the price of silhouette gradients
(direct_projective / direct, forward+backward).
"""
from __future__ import annotations

import argparse
import itertools
import time

import numpy as np
import torch

from mideform.render.cameras import sample_cameras
from mideform.render.renderer import Renderer
from mideform.geometry.shapes import icosphere


def time_view(renderer, V, cams, bgs, repeats):
    Vt = torch.tensor(V, dtype=torch.float32, requires_grad=True)
    W = torch.rand(renderer.res, renderer.res, 3)
    fwd = bwd = 0.0
    for i in range(repeats + 1):  # first is a warm-up (kernel compilation)
        t0 = time.perf_counter()
        img = renderer.render(Vt, cams[i], bgs[i], seed=i)
        t1 = time.perf_counter()
        (img * W).sum().backward()
        t2 = time.perf_counter()
        if i:
            fwd, bwd = fwd + t1 - t0, bwd + t2 - t1
    return fwd / repeats, bwd / repeats


def bench(repeats=5, subdivisions=(4, 5), resolutions=(128, 224), spps=(4, 8)):
    rng = np.random.default_rng(0)
    cams = sample_cameras(rng, repeats + 1)
    rows = []
    for s, res, spp in itertools.product(subdivisions, resolutions, spps):
        V, F = icosphere(s)
        r = None
        out = {}
        for integ in ("direct", "direct_projective"):
            r = Renderer(V, F, res=res, spp=spp, sppp=1, integrator=integ)
            bgs = [r.random_background(rng) for _ in cams]
            out[integ] = time_view(r, V, cams, bgs, repeats)
        rows.append((len(V), res, spp, out["direct"], out["direct_projective"]))
    print(f"{'verts':>6} {'res':>4} {'spp':>3} | {'direct fwd':>10} {'bwd':>7} | {'projective fwd':>14} {'bwd':>7} | {'proj/direct':>11}")
    for n, res, spp, (df, db), (pf, pb) in rows:
        print(f"{n:6d} {res:4d} {spp:3d} | {df*1e3:8.1f}ms {db*1e3:5.1f}ms | {pf*1e3:12.1f}ms {pb*1e3:5.1f}ms | {(pf+pb)/(df+db):11.2f}")
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    bench(repeats=p.parse_args().repeats)


if __name__ == "__main__":
    main()
