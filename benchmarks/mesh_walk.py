"""The mesh's walk through ``deform``: which modules it passes, in order, and how often it climbs back.

    python benchmarks/mesh_walk.py [--json benchmarks/results/mesh_walk.json]

Traces a tiny ``deform`` run (``sys.setprofile``) from its start until the first iteration's loss
terms exist, and keeps each call into a mideform module, outside the run stage itself, that is
handed the mesh (an argument of shape (n, 3) with n the mesh's vertex or face count: its
positions, faces, displacements or normals, in numpy or torch) by a caller in another stage. Each
module has its place in the pipeline,

    mesh → parameterisation → solve → render → guidance → losses → optimiser

Consecutive calls in one place are one *stay*; the modules entered are the *rooms*; a *climb* is a
stay in a place earlier than the one before it: a stage that reaches back up.
Writes the counts and the walk to ``--json``; ``scripts/docs_tables.py`` renders it.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
from pathlib import Path

import numpy as np

PLACES = [  # (module prefix, place in the pipeline), the first prefix that matches wins
    ("mideform.io", "mesh"), ("mideform.geometry.normalization", "mesh"), ("mideform.geometry.selection", "mesh"),
    ("mideform.geometry.symmetry", "mesh"), ("mideform.geometry.orientation", "mesh"),
    ("mideform.geometry.shapes", "mesh"), ("mideform.optimize.constraints", "parameterisation"),
    ("mideform.optimize.parameterization", "parameterisation"), ("mideform.geometry", "solve"),
    ("mideform.render", "render"), ("mideform.optimize.views", "render"), ("mideform.guidance.losses", "losses"),
    ("mideform.guidance", "guidance"), ("mideform.optimize", "optimiser"),
]
ORDER = ["mesh", "parameterisation", "solve", "render", "guidance", "losses", "optimiser"]


def place(module: str) -> str | None:
    return next((p for prefix, p in PLACES if module == prefix or module.startswith(prefix + ".")), None)


def _is_mesh(x, counts) -> bool:
    shape = getattr(x, "shape", None)
    return shape is not None and len(shape) == 2 and shape[1] == 3 and shape[0] in counts


def walk(mesh_V, mesh_F) -> list[str]:
    """The modules the mesh is handed to, call by call, during a tiny deform's set-up and first losses."""
    import mideform.optimize.deformation as deformation
    from mideform.run import deform

    counts = {len(mesh_V), len(mesh_F)}
    calls, done = [], []

    def profile(frame, event, arg):
        if done:
            return
        module = frame.f_globals.get("__name__", "")
        if event == "return" and module == deformation.__name__ and frame.f_code.co_name == "losses":
            done.append(True)
            return
        if event != "call" or not module.startswith("mideform.") or module.startswith("mideform.run"):
            return
        caller = frame.f_back.f_globals.get("__name__", "") if frame.f_back is not None else ""
        if place(module) is None or place(caller) == place(module):
            return
        code = frame.f_code
        args = [frame.f_locals.get(n) for n in code.co_varnames[: code.co_argcount + code.co_kwonlyargcount]]
        if any(_is_mesh(a, counts) for a in args):
            calls.append(module)

    with tempfile.TemporaryDirectory() as tmp:
        sys.setprofile(profile)
        try:
            deform((mesh_V, mesh_F), "a cube", "a sphere", Path(tmp) / "run", preset="tiny", iters=1, progress=False,
                   images=False)
        finally:
            sys.setprofile(None)
    return calls


def stays(calls: list[str]) -> list[list[str]]:
    """The calls grouped into stays: consecutive calls in one place, each stay its modules in order."""
    out = []
    for m in calls:
        if out and place(out[-1][0]) == place(m):
            if m not in out[-1]:
                out[-1].append(m)
        else:
            out.append([m])
    return out


def climbs(walked: list[list[str]]) -> int:
    ranks = [ORDER.index(place(s[0])) for s in walked]
    return sum(b < a for a, b in zip(ranks, ranks[1:]))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=str(Path(__file__).resolve().parent / "results" / "mesh_walk.json"))
    a = p.parse_args(argv)
    from mideform.geometry.shapes import icosphere

    V, F = icosphere(2)
    calls = walk(np.asarray(V), np.asarray(F))
    walked = stays(calls)
    result = {"benchmark": "mesh_walk", "command": "python benchmarks/mesh_walk.py " + shlex.join(argv or sys.argv[1:]),
              "stays": len(walked), "rooms": len(set(calls)), "climbs": climbs(walked),
              "walk": [{"place": place(s[0]), "modules": [m.removeprefix("mideform.") for m in s]} for s in walked]}
    print(json.dumps(result, indent=2))
    Path(a.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
