"""``mideform`` command line: inspect, render, deform, metrics, sweep, bench, demo.

Bad input ends in one line on stderr (``mideform: error: …``) and exit status 2; Ctrl-C during
``deform`` writes a checkpoint and the outputs so far and exits with 130.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _user_errors():
    """Exception types whose message is meant for the user (imported lazily: they pull in heavy modules)."""
    from .render.backend import BackendError
    from .config import ConfigError
    from .guidance.encoders import EncoderError
    from .geometry.mesh import MeshError
    from .render.renderer import SceneError
    from .run import RunError
    from .evaluate.sweep import ManifestError

    return (MeshError, ConfigError, EncoderError, SceneError, RunError, BackendError, ManifestError)


# --- inspect -----------------------------------------------------------------------------------
def inspect_mesh(path) -> dict:
    """The ``mideform inspect`` report of a mesh file (a dict, printed as JSON)."""
    from .geometry.mesh import load_mesh, normalize
    from .geometry.poisson import PoissonSolver

    m = load_mesh(path)
    V, _ = normalize(m.V)
    solver = PoissonSolver(V, m.F)
    X = solver.forward_numpy(solver.J0)
    r = m.report
    return {
        "path": str(path),
        "vertices": m.n_file_verts,
        "faces": int(len(m.F_file)),
        "components": r["components"],
        "unreferenced_vertices": r["unreferenced_vertices"],
        "duplicate_vertices": r["duplicate_vertices"],
        "degenerate_faces": r["degenerate_faces"],
        "non_manifold_edges": r["non_manifold_edges"],
        "boundary_edges": r["boundary_edges"],
        "triangulated_polygons": r.get("triangulated_polygons", 0),
        "bbox_min": r["bbox_min"],
        "bbox_max": r["bbox_max"],
        "poisson_round_trip_error": float(np.linalg.norm(X - V) / np.linalg.norm(V - V.mean(0))),
    }


# --- metrics -----------------------------------------------------------------------------------
def metrics_report(mesh, source=None) -> dict:
    """The ``mideform metrics`` report: mesh_metrics of a file, with a source of the same connectivity."""
    from .geometry.mesh import MeshError, load_mesh
    from .evaluate.metrics import mesh_metrics

    m = load_mesh(mesh)
    V_src = None
    if source is not None:
        s = load_mesh(source)
        if s.n_file_verts != m.n_file_verts or not np.array_equal(s.F_file, m.F_file):
            raise MeshError(f"{source}: not the same connectivity as {mesh} ({s.n_file_verts} vs {m.n_file_verts} "
                            "vertices or other faces); --source must be the mesh that was deformed")
        V_src = s.V_file
    out = {"path": str(mesh), **mesh_metrics(m.V_file, m.F_file, V_src)}
    if source is not None:
        out["source"] = str(source)
    return out


# --- render ------------------------------------------------------------------------------------
def render_previews(mesh, out, scene=None, views=None, res=256, spp=16) -> list[Path]:
    """PNG previews of a mesh (file path or (V, F)) from fixed views; returns the written paths.

    views : None for front, side, back, top; or a number N of views evenly spaced in azimuth.
    """
    from .render.cameras import Camera, fixed_cameras, with_key_light
    from .geometry.mesh import load_mesh, normalize
    from .outputs import preview_images, save_png
    from .render.renderer import Renderer

    if isinstance(mesh, (tuple, list)):
        V, F = mesh
    else:
        m = load_mesh(mesh)
        V, F = m.V, m.F
    V, _ = normalize(V)
    if views is not None and views < 1:
        from .config import ConfigError

        raise ConfigError(f"--views {views}: must be >= 1")
    r = Renderer(V, F, scene=scene, res=res, spp=spp)
    cameras = None
    if views is not None:
        base = fixed_cameras(("three_quarter",))[0]
        cameras = {f"azimuth_{int(round(a)):03d}": with_key_light(Camera(base.elevation, float(a), base.distance, base.fov))
                   for a in np.linspace(0, 360, views, endpoint=False)}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    imgs = preview_images(r, V, cameras=cameras)
    paths = []
    for name, img in imgs.items():
        save_png(out / f"{name}.png", img)
        paths.append(out / f"{name}.png")
    save_png(out / "preview.png", np.concatenate(list(imgs.values()), axis=1))
    return paths + [out / "preview.png"]


# --- parser ------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mideform", description="Text-guided mesh deformation (TextDeformer) on Mitsuba 3.")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("inspect", help="print a JSON report of a mesh (defects, Poisson round trip)")
    s.add_argument("mesh")

    s = sub.add_parser("render", help="PNG previews of a mesh from fixed views")
    s.add_argument("mesh")
    s.add_argument("--scene", help="Mitsuba scene XML (default scenes/default.xml)")
    s.add_argument("--views", type=int, help="N views evenly spaced in azimuth (default: front, side, back, top)")
    s.add_argument("--res", type=int, default=256)
    s.add_argument("--spp", type=int, default=16)
    s.add_argument("--out", required=True)

    s = sub.add_parser("deform", help="deform a mesh towards a text prompt")
    s.add_argument("mesh", help="OBJ/PLY/OFF file, or a scene XML whose shape id='mesh' names one")
    s.add_argument("--prompt", required=True)
    s.add_argument("--base-prompt", help="text describing the source mesh (turns on the directional loss)")
    s.add_argument("--encoder", help="e.g. ViT-B-32 (default), ViT-B-16:laion2b_s34b_b79k, ViT-B-32:/path.safetensors, tiny")
    s.add_argument("--preset", default="cpu", help="cpu (default), paper, tiny")
    s.add_argument("--iters", type=int)
    s.add_argument("--views", type=int)
    s.add_argument("--res", type=int)
    s.add_argument("--spp", type=int)
    s.add_argument("--alpha", type=float, help="weight of the identity regulariser")
    s.add_argument("--beta", type=float, help="weight of the view-consistency loss")
    s.add_argument("--lr", type=float)
    s.add_argument("--lr-decay", type=float, help="fraction of the run, at its end, over which the step size falls to 0")
    s.add_argument("--param", choices=("jacobians", "vertices"))
    s.add_argument("--cameras", choices=("reference", "framed"),
                   help="random views at the reference's distances, or framed to the mesh (demo preset)")
    s.add_argument("--elev-beta", type=float,
                   help="view elevations Beta(1, B)·60°: 5 as the reference (10° on average), 2: 20°")
    s.add_argument("--flip-views", type=float, metavar="F",
                   help="share of views from below, turned upside down so that the underside is seen as a top "
                        "(0: the reference's, all from above; demo preset 0.5)")
    s.add_argument("--no-vc", action="store_true", help="turn the view-consistency loss off")
    s.add_argument("--vc-stride", type=int)
    s.add_argument("--vc-views", type=int)
    s.add_argument("--scene", help="Mitsuba scene XML to render with")
    s.add_argument("--seed", type=int)
    s.add_argument("--config", help="JSON or TOML file of settings")
    s.add_argument("--out", default="out/deform")
    s.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    s.add_argument("--no-images", action="store_true", help="skip PNG renders of the result")
    s.add_argument("--quiet", action="store_true", help="no progress bar")

    s = sub.add_parser("metrics", help="JSON: self-intersections, flipped/degenerate faces, distortion, Chamfer")
    s.add_argument("mesh")
    s.add_argument("--source", help="the source mesh (same connectivity) for distortion and Chamfer")

    s = sub.add_parser("sweep", help="run a manifest of (mesh, prompt, base prompt, options) rows; tables and plots")
    s.add_argument("manifest", help="YAML list of rows, or CSV with columns mesh, prompt, base_prompt, options")
    s.add_argument("--out", required=True)
    s.add_argument("--workers", type=int, default=1, help="local worker processes")
    s.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786")
    s.add_argument("--eval-encoder", default="auto", help="encoder for CLIP R-precision (paper: ViT-L-14)")

    s = sub.add_parser("bench", help="time each stage of an iteration (random ViT-B/32 weights)")
    s.add_argument("--iters", type=int, default=6)
    s.add_argument("--views", type=int, default=8)
    s.add_argument("--res", type=int, default=224)
    s.add_argument("--encoder", default="random:ViT-B-32")
    s.add_argument("--subdivisions", type=int, default=4, help="icosphere level: 4 gives 5,120 faces")
    s.add_argument("--spp", type=int)
    s.add_argument("--no-vc", action="store_true")
    s.add_argument("--vc-stride", type=int)
    s.add_argument("--vc-views", type=int)
    s.add_argument("--compare-vc", action="store_true", help="run with and without view consistency")

    s = sub.add_parser("demo", help="the README's main job: deform a procedural sphere into 'a tall sphere', offline")
    s.add_argument("--out", default="out/demo")
    s.add_argument("--shape", default="sphere", help="procedural source mesh (sphere: 1,280 faces; cube: 768)")
    s.add_argument("--prompt", default="a tall sphere")
    s.add_argument("--base-prompt", default="a sphere")
    s.add_argument("--iters", type=int)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--quiet", action="store_true")
    return p


def _stop_like_ctrl_c(signum, frame):
    """SIGTERM stops a run as Ctrl-C does: checkpoint and outputs first."""
    raise KeyboardInterrupt


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _stop_like_ctrl_c)
    try:
        return _dispatch(args)
    except _user_errors() as exc:
        print(f"mideform: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        msg = str(exc) or "interrupted"
        print(f"mideform: {msg}", file=sys.stderr)
        return 130


def _dispatch(args) -> int:
    if args.command == "inspect":
        print(json.dumps(inspect_mesh(args.mesh), indent=2))
        return 0
    if args.command == "render":
        for path in render_previews(args.mesh, args.out, args.scene, args.views, args.res, args.spp):
            print(path)
        return 0
    if args.command == "deform":
        from .run import deform

        settings = dict(iters=args.iters, views=args.views, res=args.res, spp=args.spp, alpha=args.alpha,
                        beta=args.beta, lr=args.lr, lr_decay=args.lr_decay, param=args.param, cameras=args.cameras,
                        elev_beta=args.elev_beta, flip_views=args.flip_views, vc_stride=args.vc_stride,
                        vc_views=args.vc_views, scene=args.scene, seed=args.seed, encoder=args.encoder)
        if args.no_vc:
            settings["vc"] = False
        summary = deform(args.mesh, args.prompt, args.base_prompt, args.out, preset=args.preset,
                         config_file=args.config, resume=args.resume, progress=not args.quiet,
                         images=not args.no_images, **settings)
        print(json.dumps({k: summary[k] for k in ("iterations_done", "wall_time_s", "final_losses", "outputs")}, indent=2))
        return 0
    if args.command == "metrics":
        print(json.dumps(metrics_report(args.mesh, args.source), indent=2))
        return 0
    if args.command == "sweep":
        from .evaluate.sweep import sweep

        result = sweep(args.manifest, args.out, workers=args.workers, scheduler=args.scheduler,
                       eval_encoder=args.eval_encoder, log=lambda m: print(m, file=sys.stderr))
        print((Path(args.out) / "variants.md").read_text() if result["variants"] else "no row finished")
        return 0
    if args.command == "bench":
        from .evaluate.bench import run_bench

        run_bench(args)
        return 0
    if args.command == "demo":
        from .run import deform
        from .geometry.shapes import make_shape

        try:
            V, F = make_shape(args.shape, 3)
        except ValueError as exc:
            from .config import ConfigError

            raise ConfigError(str(exc)) from None
        # --preset demo with the bundled encoder; a second call finds the finished run and only
        # rewrites its outputs (resume), so the demo can be run again into the same folder.
        summary = deform((V, F), args.prompt, args.base_prompt, args.out, preset="demo", resume=True,
                         progress=not args.quiet, iters=args.iters, seed=args.seed)
        print(json.dumps(summary, indent=2))
        print(f"result: {Path(args.out) / 'result.obj'}; pictures: {Path(args.out) / 'figures'}")
        return 0
    raise AssertionError(args.command)


if __name__ == "__main__":
    sys.exit(main())
