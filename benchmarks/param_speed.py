"""Seconds per iteration of each parameterisation, measured in one run: Jacobians, normals, vertices.

    python benchmarks/param_speed.py [--rounds 2] [--iters 5] [--subdivisions 3 5] [-- bench flags]

Runs ``mideform bench --preset demo --param P`` in a fresh process per (round, mesh, P), the
parameterisations alternated within each round so that a slow spell of the machine falls on all
of them. Prints and writes (``--json``) each one's mean seconds per iteration, its ``solve``
stage (the solve from the parameter: the Poisson solve, the rotations and ARAP solve, or none),
and the ratio to the Jacobians'.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as a script or imported
from speed_compare import bench  # noqa: E402

from mideform import __version__  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ("jacobians", "normals", "vertices")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--iters", type=int, default=5, help="timed iterations per bench")
    p.add_argument("--subdivisions", type=int, nargs="+", default=[3, 5])
    p.add_argument("--json", default="benchmarks/results/param_speed.json", help="the results file")
    p.add_argument("extra", nargs="*", help="flags for mideform bench (after --)")
    args = p.parse_args()
    runs = {(s, k): [] for s in args.subdivisions for k in PARAMS}
    for r in range(args.rounds):
        for s in args.subdivisions:
            for k in PARAMS:
                runs[s, k].append(bench(ROOT, s, args.iters, ["--preset", "demo", "--param", k, *args.extra]))
                print(f"round {r + 1} icosphere({s}) {k}: {runs[s, k][-1]['total']:.3f} s", flush=True)
    rows = []
    for s in args.subdivisions:
        base = sum(t["total"] for t in runs[s, "jacobians"]) / args.rounds
        for k in PARAMS:
            total = sum(t["total"] for t in runs[s, k]) / args.rounds
            solve = sum(t.get("solve", 0.0) for t in runs[s, k]) / args.rounds
            rows.append({"faces": 20 * 4 ** s, "param": k, "s_per_iteration": total, "solve_s": solve,
                         "ratio_to_jacobians": total / base, "peak_mib": max(t["peak_mib"] for t in runs[s, k])})
            print(f"{20 * 4 ** s:,} faces, {k}: {total:.3f} s per iteration (solve {solve:.3f} s), "
                  f"× {total / base:.2f} the Jacobians'", flush=True)
    Path(args.json).write_text(json.dumps({
        "benchmark": "param_speed", "mideform_version": __version__,
        "command": "python benchmarks/param_speed.py " + " ".join(sys.argv[1:]),
        "rounds": args.rounds, "iters": args.iters, "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
