"""Cast shadows, measured: how much Mitsuba's directional light darkens mideform's renders against an
unshadowed Lambert image of the same views (nvdiffmodeling, which Geometry in Style and TextDeformer
render with, casts no shadows).

    python benchmarks/shadows.py [--views 8] [--res 256] [--spp 4] [--seed 0] [--json benchmarks/results/shadows.json]

The views are the ``geometry-in-style`` preset's (``iteration_views`` of its config at iteration 0:
elevation U(0°, 60°), azimuth U(0°, 360°), distance U(2.5, 3.0)·half size, fov 60° rounded to 90° as
the reference's integer projection matrix rounds it, the light cosine-weighted around the camera),
of the mesh as a run sees it (``normalize``, then re-centred on its vertex mean), in
``scenes/reference.xml`` (0.5 grey two-sided diffuse, a directional light of irradiance 5 and
nothing else). For each view:

(a) shadowed: the scene's own integrator (``direct_projective``, direct lighting with shadow rays),
    through ``Renderer.set_view`` as a run renders it, at --spp samples per pixel;
(b) Lambert: Mitsuba's ``aov`` integrator gives the shading normal and position per pixel (same
    --spp and seed), and the image is albedo/π · E · max(0, n·(−d)), n turned towards the camera
    (the BSDF is two-sided), with d the direction the light travels (the emitter's local +z in world
    space) and albedo, E read from the loaded scene.

Mesh pixels are those the mesh covers fully, they and their 8 neighbours: ``direct_projective``
writes alpha 1 everywhere, so the coverage is the aov render's, whose nested ``direct`` integrator
takes the same samples as (a) and reproduces its pixels exactly (``same_samples_max_difference``);
the outline goes, where a grazing ray can hit a face turned away from the camera and (b) would light
it through the mesh. Per mesh, over all views: the share of mesh pixels in a cast shadow (shadowed
< 50 % of Lambert where Lambert > 0.05), the mean |shadowed − Lambert| over the mean Lambert value,
and the mean and 95th percentile of the darkening (1 − shadowed/Lambert) on lit pixels. The check:
the same on an icosphere (convex: no cast shadows), where (a) and (b) should agree to within noise
on every lit pixel (``max_abs_difference_lit``, ``mean_abs_difference_lit``). Meshes: the CC0 cow
(``training/data/spot.obj``) and ``../shared/meshes/chair1.obj`` where that folder exists (skipped,
with the reason printed, where not).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from mideform import __version__
from mideform.config import resolve_config
from mideform.geometry.normalization import normalize
from mideform.geometry.shapes import icosphere
from mideform.io import load_mesh
from mideform.optimize.views import iteration_views
from mideform.render.cameras import framed
from mideform.render.renderer import Renderer

ROOT = Path(__file__).resolve().parents[1]
SPOT = ROOT / "training" / "data" / "spot.obj"
SHARED = ROOT.parent / "shared" / "meshes"
PRESET = "geometry-in-style"
SHADOW = 0.5  # a pixel is in a cast shadow below this share of its Lambert value ...
LIT = 0.05  # ... where its Lambert value is above this


def _views(cfg, V):
    extent = float(np.ptp(V, axis=0).max()) / 2.0  # as deformation._half_size
    return iteration_views(cfg, 0, extent)


def render_pair(r: Renderer, camera, seed: int, spp: int):
    """(shadowed (res,res), Lambert (res,res), mask (res,res) bool, light direction (3,), the largest
    difference between (a) and the aov render's own direct lighting: 0 when they take the same samples)
    of one view."""
    mi, dr = r.mi, r.dr
    r.set_view(camera)
    with dr.suspend_grad():
        a = np.array(r.integrator_in_use().render(r.scene, sensor=0, seed=int(seed), spp=0))  # RGBA
        if not hasattr(r, "_shadows_aov"):
            # the nested "direct" gives the alpha of the aov samples themselves
            r._shadows_aov = mi.load_dict({"type": "aov", "aovs": "nn:sh_normal,pp:position",
                                           "inner": {"type": "direct"}})
        b = np.array(mi.render(r.scene, r.params, integrator=r._shadows_aov, seed=int(seed), spp=int(spp)))
    n, p = b[..., 4:7].astype(np.float64), b[..., 7:10].astype(np.float64)
    to_world = np.array(r.params["light.to_world"].matrix, dtype=np.float64).reshape(4, 4)
    d = to_world[:3, 2] / np.linalg.norm(to_world[:3, 2])  # Mitsuba's directional light travels along local +z
    facing = np.sign(((camera.origin - p) * n).sum(-1, keepdims=True))
    albedo = float(np.array(r.params["mesh.bsdf.brdf_0.reflectance.value"]).ravel()[0])
    E = float(np.array(r.params["light.irradiance.value"]).ravel()[0])
    lambert = albedo / np.pi * E * np.maximum(0.0, (facing * n) @ -d)
    # direct_projective writes alpha 1 everywhere: the coverage is the aov samples' (the same samples:
    # its nested direct's RGB is (a)'s), less the pixels beside uncovered ones, where a grazing ray can
    # hit a face turned away from the camera (a numerical back face, lit through the mesh)
    covered = np.pad(b[..., 3] > 1 - 1e-5, 1)
    mask = np.ones(covered.shape, bool)[1:-1, 1:-1]
    for dy in range(3):
        for dx in range(3):
            mask &= covered[dy:dy + mask.shape[0], dx:dx + mask.shape[1]]
    same = float(np.abs(a[..., :3] - b[..., :3]).max())
    return a[..., :3].mean(-1).astype(np.float64), lambert, mask, d, same


def measure(V, F, cfg, spp: int) -> dict:
    """The shadowed-against-Lambert numbers of one mesh (V already as a run frames it)."""
    views = _views(cfg, V)
    r = Renderer(V, F, scene=cfg.scene, res=cfg.res, spp=spp, device="cpu")
    r.set_positions(torch.as_tensor(V, dtype=torch.float32))
    S, L, light_err, same = [], [], 0.0, 0.0
    for cam, seed in zip(views.cameras, views.seeds):
        s, lam, m, d, diff = render_pair(r, cam, seed, spp)
        same = max(same, diff)
        light_err = max(light_err, float(np.abs(d - np.asarray(cam.light_dir) / np.linalg.norm(cam.light_dir)).max()))
        S.append(s[m])
        L.append(lam[m])
    S, L = np.concatenate(S), np.concatenate(L)
    lit = L > LIT
    shadowed = lit & (S < SHADOW * L)
    dark = np.clip((L - S)[lit] / L[lit], 0, None)
    return {"views": len(views.cameras), "mesh_pixels": int(len(S)), "lit_pixels": int(lit.sum()),
            "shadowed_pixel_share": float(shadowed.mean()),
            "shadowed_share_of_lit_pixels": float(shadowed.sum() / max(1, lit.sum())),
            "mean_abs_difference_of_mean": float(np.abs(S - L).mean() / L.mean()),
            "mean_shadowed": float(S.mean()), "mean_lambert": float(L.mean()),
            "mean_darkening_lit": float(dark.mean()), "p95_darkening_lit": float(np.percentile(dark, 95)),
            "max_abs_difference_lit": float(np.abs(S - L)[lit].max()),
            "mean_abs_difference_lit": float(np.abs(S - L)[lit].mean()),
            "light_direction_max_error": light_err, "same_samples_max_difference": same}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--views", type=int, default=8)
    p.add_argument("--res", type=int, default=256)
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "shadows.json"))
    a = p.parse_args(argv)
    start = time.perf_counter()
    cfg = resolve_config(PRESET, views=a.views, res=a.res, spp=a.spp, seed=a.seed)
    meshes = {"spot": SPOT}
    if SHARED.is_dir():
        meshes["chair1"] = SHARED / "chair1.obj"
    else:
        print(f"chair1: skipped, {SHARED} is absent (the shared meshes are not in this checkout)")
    result = {"benchmark": "shadows", "mideform_version": __version__,
              "command": "python benchmarks/shadows.py " + " ".join(
                  f"--{k} {v}" for k, v in (("views", a.views), ("res", a.res), ("spp", a.spp), ("seed", a.seed))),
              "preset": PRESET, "scene": str(Path(cfg.scene).name if cfg.scene else "default"),
              "device": "cpu", "shadow_rule": f"shadowed < {SHADOW} x Lambert where Lambert > {LIT}",
              "meshes": {}}
    for name, path in meshes.items():
        m = load_mesh(path)
        V = framed(normalize(m.V, up=cfg.up)[0], cfg.recentre)
        t = time.perf_counter()
        shown = str(path.relative_to(ROOT)) if name == "spot" else f"../{path.relative_to(ROOT.parent)}"
        result["meshes"][name] = {"file": shown, "faces": int(len(m.F)), **measure(V, m.F, cfg, a.spp),
                                  "wall_time_s": time.perf_counter() - t}
        print(name, json.dumps(result["meshes"][name]))
    V, F = icosphere(4)
    result["convex_check"] = {"mesh": "icosphere(4)", "faces": int(len(F)), **measure(V, F, cfg, a.spp)}
    print("convex_check", json.dumps(result["convex_check"]))
    result["wall_time_s"] = time.perf_counter() - start
    Path(a.json).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {a.json} ({result['wall_time_s']:.1f} s)")


if __name__ == "__main__":
    main()
