"""``mideform`` command line: inspect, render, deform, apply, metrics, sweep, bench, demo.

Parsing and dispatch only: each command calls one library function. The ``deform`` and
``bench`` flags come from ``DeformConfig``'s declarations (``flags.add_config_flags``).
Bad input ends in one line on stderr (``mideform: error: …``) and exit status 2; Ctrl-C during
``deform`` writes a checkpoint and the outputs so far and exits with 130.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from .config import PRESETS, ConfigError
from .flags import add_config_flags, config_overrides

__all__ = ["main", "parser"]


def _user_errors():
    """Exception types whose message is meant for the user (imported lazily: they pull in heavy modules)."""
    from .evaluate.sweep import ManifestError
    from .geometry.isotropic_remeshing import RemeshError
    from .geometry.normals import NormalsError
    from .geometry.selection import SelectionError
    from .geometry.symmetry import SymmetryError
    from .guidance.guidance import GUIDANCES
    from .io import MeshError
    from .io.atomic import WriteError
    from .render.backend import BackendError
    from .render.scenes import SceneError
    from .run import RunError

    own = tuple(e for kind in GUIDANCES.entries() if kind.errors is not None for e in kind.errors())
    return (MeshError, ConfigError, SceneError, RunError, BackendError, ManifestError, WriteError,
            SelectionError, SymmetryError, NormalsError, RemeshError, *own)


DEMO_PROMPT = "a tall sphere"


class _Help(argparse.HelpFormatter):
    """Help wrapped at spaces only: a name such as geometry-in-style stays in one piece."""

    def _split_lines(self, text, width):
        import textwrap

        return textwrap.wrap(self._whitespace_matcher.sub(" ", text).strip(), width, break_on_hyphens=False)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``mideform: error: …``) and exit status 2,
    with help wrapped at spaces only."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)

    def error(self, message):
        command = self.prog.split()[-1]
        raise ConfigError(message if command == "mideform" else f"{command}: {message}")


def _preset_flag(parser, default="cpu") -> None:
    parser.add_argument("--preset", default=default, choices=tuple(PRESETS),
                        help=f"named settings under the flags: {', '.join(PRESETS)} (default: {default})")


def _up_flag(parser) -> None:
    add_config_flags(parser, only=("up",), defaults={"up": "+y"})


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mideform", description="Text-guided mesh deformation (TextDeformer) on Mitsuba 3.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("inspect", help="print a JSON report of a mesh (defects, Poisson stretch error)")
    s.add_argument("mesh")
    _up_flag(s)

    s = sub.add_parser("render", help="PNG previews of a mesh from fixed views")
    s.add_argument("mesh")
    s.add_argument("--views", type=int, help="not deform's random views: N previews evenly spaced in azimuth "
                                             "(default: front, side, back, top)")
    add_config_flags(s, only=("scene", "res", "spp", "up"), defaults={"res": 256, "spp": 16, "up": "+y"})
    s.add_argument("--out", required=True)

    s = sub.add_parser("deform", help="deform a mesh towards a text prompt")
    s.add_argument("mesh", help="OBJ/PLY/OFF/glTF/GLB file, or a scene XML whose shape id='mesh' names one")
    _preset_flag(s)
    add_config_flags(s, skip=("preset",))
    s.add_argument("--config", help="JSON or TOML file of settings (between the preset and the flags)")
    s.add_argument("--out", default="out/deform", help="output folder (default: out/deform)")
    s.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    s.add_argument("--no-images", action="store_true", help="skip PNG renders of the result")
    s.add_argument("--exr", action="store_true", help="also write renders/*.exr: linear radiance, alpha and depth")
    s.add_argument("--quiet", action="store_true", help="no progress bar")

    s = sub.add_parser("apply", help="a finished run's deformation at another strength (0: source, 1: result), "
                                     "or a Geometry in Style saved deformation (.npz)")
    s.add_argument("run_dir", help="the --out folder of a deform run, or a Geometry in Style .npz")
    s.add_argument("--strength", help="S, or S1,S2,… for one mesh each and a strip picture (1 by default with "
                                      "--lambda or a .npz)")
    s.add_argument("--out", required=True, help="mesh file to write: .obj, or .glb/.gltf for a glTF input; .obj or "
                                                ".ply for a .npz (several strengths: <stem>_s<S><suffix> beside it)")
    s.add_argument("--no-images", action="store_true", help="no strip picture")
    s.add_argument("--lambda", dest="lam", type=float, metavar="L",
                   help="a --param normals run or a .npz solved again at this λ, in Geometry in Style's units "
                        "(its own: the run's --normals-lambda, the file's lamb)")
    s.add_argument("--normals-local-step", choices=("gis", "minimiser"),
                   help="the local step to solve a normals run or a .npz with (its own: the run's; gis for a .npz)")
    add_config_flags(s, only=("allow_intersections",), defaults={"allow_intersections": False},
                     notes={"allow_intersections": "for each strength"})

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
    s.add_argument("--timed-iters", "--iters", dest="timed_iters", type=int, default=6,
                   help="iterations timed after one warm-up (default: 6)")
    s.add_argument("--subdivisions", type=int, default=4,
                   help="subdivision level: sphere 4 gives 5,120 faces, 6 81,920; cube 7 196,608")
    s.add_argument("--shape", default="sphere", choices=("sphere", "cube"),
                   help="procedural mesh to time (sphere: an icosphere)")
    s.add_argument("--compare-vc", action="store_true", help="run with and without view consistency")
    _preset_flag(s)
    add_config_flags(s, skip=("preset", "prompt", "base_prompt", "iters", "snapshot_every", "checkpoint_every",
                              "image_prompt", "base_image", "prompt_weights", "region", "anchors", "symmetry"),
                     defaults={"encoder": "random:ViT-B-32"})

    s = sub.add_parser("demo", help="the README's main job: deform a procedural sphere into 'a tall sphere' "
                                           "(or --mesh PATH into --prompt), offline")
    s.add_argument("--out", default="out/demo")
    s.add_argument("--shape", default="sphere", help="procedural source mesh (sphere: 1,280 faces; cube: 768)")
    s.add_argument("--mesh", metavar="PATH",
                   help="deform this mesh file (OBJ/PLY/OFF/glTF/GLB) instead of a procedural shape, e.g. spot.obj "
                        "with --prompt 'a tall cow' --base-prompt 'a cow'")
    add_config_flags(s, only=("prompt", "base_prompt", "iters", "views", "seed", "up", "deterministic"),
                     defaults={"prompt": DEMO_PROMPT, "base_prompt": "a sphere", "seed": 0, "up": "+y"},
                     notes={"views": "12 makes attribute edits of a --mesh hold from seed to seed, in about twice "
                                     "the time"})
    s.add_argument("--quiet", action="store_true")
    return p


def _stop_like_ctrl_c(signum, frame):
    """SIGTERM stops a run as Ctrl-C does: checkpoint and outputs first."""
    raise KeyboardInterrupt


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _stop_like_ctrl_c)
    try:
        return _dispatch(parser().parse_args(argv))
    except SystemExit:  # --help, or argparse's own exit: before _user_errors() imports torch
        raise
    except _user_errors() as exc:
        print(f"mideform: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        msg = str(exc) or "interrupted"
        print(f"mideform: {msg}", file=sys.stderr)
        return 130


def _dispatch(args) -> int:
    if args.command == "inspect":
        from .geometry.inspection import inspect_mesh

        print(json.dumps(inspect_mesh(args.mesh, up=args.up), indent=2))
        return 0
    if args.command == "render":
        from .render.previews import render_previews

        if args.views is not None and args.views < 1:
            raise ConfigError(f"--views {args.views}: must be >= 1")
        for path in render_previews(args.mesh, args.out, args.scene, args.views, args.res, args.spp, up=args.up):
            print(path)
        print(f"up axis: {args.up} (shown up in the previews; --up to change)")
        return 0
    if args.command == "deform":
        from .run import deform

        settings = config_overrides(args)
        prompt, base_prompt = settings.pop("prompt", None), settings.pop("base_prompt", None)
        summary = deform(args.mesh, prompt, base_prompt, args.out, preset=args.preset, config_file=args.config,
                         resume=args.resume, progress=not args.quiet, figures=not args.no_images, exr=args.exr,
                         **settings)
        print(json.dumps({k: summary[k] for k in ("iterations_done", "wall_time_s", "final_losses", "outputs")}, indent=2))
        return 0
    if args.command == "apply":
        from .run.outputs import backoff_note
        from .run import apply_run, parse_strengths

        saved = Path(args.run_dir).suffix.lower() == ".npz"
        if args.strength is None and not (saved or args.lam is not None):
            raise ConfigError("apply: give --strength S (or S1,S2,…); 1 is the default only with --lambda or a .npz")
        strengths = parse_strengths("1" if args.strength is None else args.strength)
        if saved:
            from .run.saved_deformation import apply_saved_deformation

            result = apply_saved_deformation(args.run_dir, strengths, args.out, lam=args.lam,
                                             local_step=args.normals_local_step or "gis",
                                             allow_intersections=args.allow_intersections)
        else:
            result = apply_run(args.run_dir, strengths, args.out, figures=not args.no_images,
                               allow_intersections=args.allow_intersections, lam=args.lam,
                               local_step=args.normals_local_step)
        at = f" at λ {result['parameterization']['lambda']:g}" if "lambda" in result["parameterization"] else ""
        for path, s, w, rec, t in zip(result["outputs"], result["strengths"], result["written"], result["intersections"],
                                      result["solve_s"]):
            note = backoff_note(rec, f"strength {s:g}") if rec else None
            note = f"; {note}" if note else ""
            print(f"strength {s:g}{at}: {path} (solve {1000 * t:.1f} ms{note})")
        if result["strip"]:
            print(f"strip: {result['strip']}")
        return 0
    if args.command == "metrics":
        from .evaluate.metrics import metrics_report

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

        run_bench(config_overrides(args), preset=args.preset, iters=args.timed_iters, subdivisions=args.subdivisions,
                  compare_vc=args.compare_vc, shape=args.shape)
        return 0
    if args.command == "demo":
        from .geometry.shapes import make_shape
        from .run import deform

        if args.mesh is not None:
            mesh = args.mesh  # read by deform, as `mideform deform` reads it (bad files: one line)
        else:
            try:
                mesh = make_shape(args.shape, 3)
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
        # --preset demo with the bundled encoder; a second call finds the finished run and only
        # rewrites its outputs (resume), so the demo can be run again into the same folder.
        summary = deform(mesh, args.prompt or DEMO_PROMPT, args.base_prompt, args.out, preset="demo", resume=True,
                         progress=not args.quiet, iters=args.iters, views=args.views, seed=args.seed, up=args.up,
                         deterministic=args.deterministic or None)
        print(json.dumps(summary, indent=2))
        print(f"result: {summary['outputs']['result']}; pictures: {Path(args.out) / 'figures'}")
        return 0
    raise AssertionError(args.command)


if __name__ == "__main__":
    sys.exit(main())
