"""The normals' two local steps on the quality tasks: Geometry in Style's (``gis``) and the minimiser.

    python benchmarks/local_steps.py [--seeds 0 1 2] [--minimiser-seeds 0] [--iters N] [--out out/local_steps]
                                     [--json PATH] [--resume]

``--param normals`` with ``--preset demo`` and the bundled encoder on ``benchmarks/quality.py``'s
1,280-face sphere and tasks ("a cube": Chamfer reduction; "a tall sphere" / "a flat sphere":
height/width), per seed:
- ``--normals-local-step gis --normals-lambda 8``: their step at their λ;
- ``--normals-local-step minimiser --normals-lambda 16``: the minimiser at the λ that
  ``quality_demo.json``'s normals rows ran at (8 in libigl's weights, ½(cot α + cot β), is 16 in
  theirs), on ``--minimiser-seeds`` only, to check that those rows still stand.
Each run is also measured as Geometry in Style measures (area ratio, volume ratio) and for its
self-intersections. Writes ``benchmarks/results/local_steps.json`` (rows as ``quality.py``'s),
which ``scripts/docs_tables.py`` renders in ``docs/quality.md``.
"""
from __future__ import annotations

import argparse
import datetime
import shlex
import sys
import time
from pathlib import Path

import mideform
from mideform.run.outputs import write_json

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quality import TASKS, _measured, _task_row, _task_value, run  # noqa: E402  (the same tasks and measures)

DEFAULT_JSON = Path(__file__).resolve().parent / "results" / "local_steps.json"
STEPS = (("gis λ 8", {"param": "normals", "normals_local_step": "gis", "normals_lambda": 8.0}),
         ("minimiser λ 16", {"param": "normals", "normals_local_step": "minimiser", "normals_lambda": 16.0}))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--minimiser-seeds", type=int, nargs="*", default=[0])
    p.add_argument("--iters", type=int)
    p.add_argument("--out", default="out/local_steps")
    p.add_argument("--json", default=str(DEFAULT_JSON), metavar="PATH")
    p.add_argument("--resume", action="store_true", help="finished runs in --out are read, not run again")
    args = p.parse_args(argv)
    started, t0 = datetime.datetime.now().isoformat(timespec="seconds"), time.perf_counter()
    settings = dict(resume=args.resume, **({"iters": args.iters} if args.iters else {}))
    rows = []
    for variant, extra in STEPS:
        seeds = args.seeds if extra["normals_local_step"] == "gis" else args.minimiser_seeds
        if not seeds:
            continue
        for task in TASKS:
            name = f"{task}_{extra['normals_local_step']}"
            runs = [_measured(rec, _task_value(task, rec["V"]))
                    for rec in (run(TASKS[task], Path(args.out) / f"{name}_s{s}", s, **extra, **settings) for s in seeds)]
            rows.append(_task_row("local_step", task, variant, extra, runs))
            print(f"{variant} {task}: {rows[-1]['mean']:.4g} ± {rows[-1]['std'] or 0:.2g}", flush=True)
    write_json(args.json, {"benchmark": "local_steps", "mideform_version": mideform.__version__,
                           "command": "python benchmarks/local_steps.py " + shlex.join(argv or sys.argv[1:]),
                           "started": started, "wall_time_s": time.perf_counter() - t0, "rows": rows})


if __name__ == "__main__":
    main()
