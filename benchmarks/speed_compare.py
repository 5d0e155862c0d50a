"""Old against new in one run: ``mideform bench`` of an earlier commit and of this checkout, alternated.

    python benchmarks/speed_compare.py --old a160511 [--rounds 2] [--subdivisions 4 6] [-- bench flags]

The old commit is checked out in a temporary git worktree and run with the same Python
environment; each round runs old then new for every mesh size, so that a slow spell of the
machine falls on both. Prints the mean seconds per stage of each, the ratio new / old, and the
peak memory (max RSS). Flags after ``--`` go to both ``mideform bench`` calls.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGE = re.compile(r"^\s+(\w+)\s+([\d.]+) ms")
TOTAL = re.compile(r"^all losses: ([\d.]+) s per iteration")
PEAK = re.compile(r"^peak memory \(max RSS\): (\d+) MiB")
# a commit from before the stages were named for stages prints these: read as today's
# (view consistency's visibility and token lookup, once a stage of its own, count as the guidance's)
OLD_STAGES = {"poisson": "solve", "encoder_fwd": "guidance_fwd", "encoder_bwd": "guidance_bwd", "vc_features": "guidance_fwd"}


def bench(code: Path, subdivisions: int, iters: int, extra: list[str]) -> dict:
    """One ``mideform bench`` in a fresh process with ``code`` first on the path: {stage: s, total, peak_mib}."""
    env = dict(os.environ, PYTHONPATH=str(code))
    cmd = [sys.executable, "-c", "from mideform.cli import main; main()", "bench", "--subdivisions", str(subdivisions),
           "--timed-iters", str(iters), *extra]
    out = subprocess.run(cmd, cwd=code, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"bench failed in {code}: {out.stderr.strip().splitlines()[-1] if out.stderr.strip() else out.returncode}")
    times, section = {}, None
    for line in out.stdout.splitlines():
        if m := TOTAL.match(line):
            times["total"], section = float(m.group(1)), "all"
        elif section == "all" and (m := STAGE.match(line)):
            stage = OLD_STAGES.get(m.group(1), m.group(1))
            times[stage] = times.get(stage, 0.0) + float(m.group(2)) / 1e3
        elif m := PEAK.match(line):
            times["peak_mib"] = float(m.group(1))
        elif not line.strip():
            section = None if "total" in times else section
    return times


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--old", required=True, help="the commit to compare against")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--iters", type=int, default=5, help="timed iterations per bench")
    p.add_argument("--subdivisions", type=int, nargs="+", default=[4])
    p.add_argument("extra", nargs="*", help="flags for mideform bench (after --)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="mideform-old-") as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.old], check=True,
                       capture_output=True)
        try:
            results = {(who, s): [] for who in ("old", "new") for s in args.subdivisions}
            for r in range(args.rounds):
                for s in args.subdivisions:
                    for who, code in (("old", old), ("new", ROOT)):
                        results[who, s].append(bench(code, s, args.iters, args.extra))
                        print(f"round {r + 1} icosphere({s}) {who}: {results[who, s][-1]['total']:.3f} s", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], capture_output=True)
    new_rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = " (+ uncommitted changes)" if subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                                                         capture_output=True, text=True).stdout.strip() else ""
    print(f"\nold {args.old}, new {new_rev}{dirty}; means of {args.rounds} rounds of {args.iters} iterations; "
          f"bench flags: {' '.join(args.extra) or '(none: the cpu preset)'}")
    for s in args.subdivisions:
        o, n = (results[w, s] for w in ("old", "new"))
        keys = list(dict.fromkeys(k for x in (*o, *n) for k in x if k != "peak_mib"))
        print(f"\nicosphere({s}) ({20 * 4 ** s:,} faces)")
        print(f"  {'stage':<12} {'old s':>8} {'new s':>8} {'new/old':>8}")
        for k in keys:
            a, b = (sum(x.get(k, 0.0) for x in xs) / len(xs) for xs in (o, n))
            print(f"  {k:<12} {a:8.3f} {b:8.3f} {b / a if a else float('nan'):8.2f}")
        a, b = (max(x.get("peak_mib", 0) for x in xs) for xs in (o, n))
        print(f"  {'peak MiB':<12} {a:8.0f} {b:8.0f} {b / a if a else float('nan'):8.2f}")


if __name__ == "__main__":
    main()
