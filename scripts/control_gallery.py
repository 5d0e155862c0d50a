"""docs/control.md's pictures and numbers: anchors, a region, strength, a picture target, two prompts, symmetry.

    python scripts/control_gallery.py [--out out/control] [--iters N] [--gallery docs/gallery] [--json PATH]

Every run is ``--preset demo`` (bundled encoder) on the 1,280-face sphere, seed 0. The pictures,
``docs/gallery/control_*.png``, are source | result from two sides in correspondence colours, one
camera for both (so what a constraint holds stays put in the picture), and ``mideform apply``'s
strip. Finished runs in ``--out`` are reused. The numbers go to ``--json``
(``benchmarks/results/control_gallery.json``), from which ``scripts/docs_tables.py`` writes the captions.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from mideform import __version__
from mideform.evaluate.metrics import aspect_ratio, chamfer_to_cube
from mideform.run.figures import color_renderer, side_by_side
from mideform.io import load_mesh, write_obj
from mideform.geometry.shapes import cube, icosphere
from mideform.render.cameras import Camera, framing_distance, with_key_light
from mideform.render.previews import preview_images, save_png
from mideform.render.renderer import Renderer
from mideform.run import apply_run, deform


def asymmetry(V, axis=0):
    M = V.copy()
    M[:, axis] = V[:, axis].min() + V[:, axis].max() - V[:, axis]
    return float(cKDTree(V).query(M)[0].max() / np.linalg.norm(V.max(0) - V.min(0)))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="out/control")
    p.add_argument("--iters", type=int)
    p.add_argument("--gallery", default="docs/gallery")
    p.add_argument("--json", default="benchmarks/results/control_gallery.json")
    a = p.parse_args()
    out, gallery = Path(a.out), Path(a.gallery)
    out.mkdir(parents=True, exist_ok=True)
    gallery.mkdir(parents=True, exist_ok=True)
    V0, F = icosphere(3)
    ball = out / "sphere.obj"
    write_obj(ball, V0, F)
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    settings = dict(preset="demo", seed=0, progress=False, resume=True, **({"iters": a.iters} if a.iters else {}))
    numbers = {}

    colours = color_renderer(V0, F, res=256)

    def run(name, prompt, base="a sphere", **options):
        summary = deform(ball, prompt, base, out / name, **settings, **options)
        V = load_mesh(out / name / "result.obj").V
        # one camera for source and result, so that what a constraint holds is seen to stay
        save_png(gallery / f"control_{name}.png", side_by_side(colours, V0, V, azimuths=(30.0, 120.0), same_frame=True))
        return V, summary

    V, _ = run("anchors", "a tall sphere", anchors="box:-2,-2,-2,2,-0.6,2")
    held = V0[:, 1] <= -0.6
    numbers["anchors"] = {"held_vertices": int(held.sum()), "held_max_move_of_diagonal": float(
        np.abs(V - V0)[held].max() / diag), "height_over_width": [aspect_ratio(V0), aspect_ratio(V)]}

    V, s = run("region", "a cube", region="box:-2,0,-2,2,2,2")
    fixed = np.ones(len(V0), bool)
    inside = (V0[F][:, :, 1] >= 0).all(axis=1)
    fixed[F[inside].ravel()] = False
    fixed[F[~inside].ravel()] = True
    numbers["region"] = {"free_faces": s["constraints"]["free_faces"], "outside_max_move_of_diagonal": float(
        np.abs(V - V0)[fixed].max() / diag), "inside_max_move_of_diagonal": float(np.abs(V - V0)[~fixed].max() / diag)}

    r = apply_run(out / "anchors", [0.0, 0.5, 1.0, 1.5], out / "strength" / "tall.obj")
    shutil.copy(r["strip"], gallery / "control_strength_strip.png")
    numbers["strength"] = {"solve_ms": [round(1000 * t, 2) for t in r["solve_s"]], "height_over_width": [
        aspect_ratio(load_mesh(path).V) for path in r["outputs"]]}
    V4, F4 = icosphere(4)
    write_obj(out / "sphere4.obj", V4, F4)
    deform(out / "sphere4.obj", "a tall sphere", "a sphere", out / "anchors_5k", **dict(settings, iters=2),
           anchors="box:-2,-2,-2,2,-0.6,2", figures=False)
    r5 = apply_run(out / "anchors_5k", [0.0, 0.5, 1.0, 1.5, 2.0], out / "strength" / "tall5k.obj", figures=False)
    numbers["strength_5120_faces"] = {"solve_ms": [round(1000 * t, 2) for t in r5["solve_s"]]}

    Vc, Fc = cube(3)
    view = with_key_light(Camera(25.0, 35.0, framing_distance(1.0, 40.0, margin=1.5), 40.0))  # a three-quarter view
    picture = preview_images(Renderer(Vc, Fc, res=224, spp=16), Vc, cameras={"cube": view})["cube"]
    save_png(out / "cube.png", picture)
    shutil.copy(out / "cube.png", gallery / "control_cube_picture.png")
    V, _ = run("image", None, None, image_prompt=str(out / "cube.png"))
    numbers["image"] = {"chamfer_to_cube": [chamfer_to_cube(V0, F), chamfer_to_cube(V, F)]}

    V, s = run("two_prompts", ["a tall sphere", "a cube"], prompt_weights=(1, 1))
    numbers["two_prompts"] = {"height_over_width": aspect_ratio(V), "chamfer_to_cube": chamfer_to_cube(V, F),
                              "targets": s["targets"]}

    V, _ = run("symmetry", "a cube", symmetry="x")
    plain = load_mesh(out / "two_prompts" / "result.obj").V  # an unconstrained run, for comparison
    numbers["symmetry"] = {"asymmetry_of_diagonal": asymmetry(V), "without_symmetry": asymmetry(plain),
                           "chamfer_to_cube": chamfer_to_cube(V, F)}
    print(json.dumps(numbers, indent=2))
    Path(a.json).write_text(json.dumps({"benchmark": "control_gallery", "mideform_version": __version__,
                                        "command": "python scripts/control_gallery.py " + " ".join(sys.argv[1:]),
                                        "numbers": numbers}, indent=2) + "\n")


if __name__ == "__main__":
    main()
