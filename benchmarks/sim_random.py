"""End-to-end success on random scenarios, the paper's method beside gazesel's, in one run.

    .venv/bin/python benchmarks/sim_random.py                    # 30 scenarios, paper noise
    .venv/bin/python benchmarks/sim_random.py --noise measured --count 60 --json

Scenario ``k`` is :func:`gazesel.sim.world.random_scenario` with seed ``start + k`` (3-6
robots and people, some seen by one robot only, robots turned away as in the paper's d-f;
every draw is well posed: see its docstring) and the run uses the same seed, so both methods
see the same layouts and the same sensor noise draws where their code paths allow. Prints
the success count by method and by size, the strict count (robots nobody looks at stayed
within 0.25 m of their start), the time to the first correct selection (median / max, and
how many never), and the trials whose selection changed after it was first correct
(flicker). A benchmark of the method, not a test: the numbers go to docs/simulation.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any


def _one(job: tuple[int, str, str]) -> dict[str, Any]:
    from gazesel.sim import run
    from gazesel.sim.world import random_scenario

    seed, method, noise = job
    sc = random_scenario(seed)
    t = time.perf_counter()
    o = run(sc, seed=seed, noise=noise, method=method, record=False)
    return {
        "seed": seed, "method": method, "robots": sc.n_robots, "people": len(sc.people),
        "unseen_targets": len(sc.unseen_targets()), "success": o.success, "strict": o.strict_success,
        "first_correct": o.time_to_first_correct, "flicker": o.flicker, "changes": o.selection_changes,
        "wall_s": time.perf_counter() - t,
    }


def summarise(rows: list[dict[str, Any]], method: str) -> dict[str, Any]:
    mine = [r for r in rows if r["method"] == method]
    fc = [r["first_correct"] for r in mine if r["first_correct"] is not None]
    return {
        "method": method, "trials": len(mine), "success": sum(r["success"] for r in mine),
        "strict": sum(r["strict"] for r in mine),
        "with_unseen_target": f"{sum(r['success'] for r in mine if r['unseen_targets'])}/"
                              f"{sum(1 for r in mine if r['unseen_targets'])}",
        "first_correct_median_s": statistics.median(fc) if fc else None, "first_correct_max_s": max(fc) if fc else None,
        "never_correct": sum(1 for r in mine if r["first_correct"] is None),
        "flicker_trials": sum(1 for r in mine if r["flicker"] > 0), "flicker_changes": sum(r["flicker"] for r in mine),
        "by_robots": {n: f"{sum(r['success'] for r in mine if r['robots'] == n)}/{sum(1 for r in mine if r['robots'] == n)}"
                      for n in sorted({r["robots"] for r in mine})},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=30, help="random scenarios (default: %(default)s)")
    ap.add_argument("--start", type=int, default=0, help="seed of the first scenario (default: %(default)s)")
    ap.add_argument("--noise", choices=("paper", "measured"), default="paper")
    ap.add_argument("--methods", default="paper,gazesel")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--json", action="store_true", help="print one JSON object (rows and summaries)")
    args = ap.parse_args(argv)
    if not 1 <= args.count <= 10_000:
        ap.error(f"--count: expected 1..10000 scenarios, got {args.count}")
    if args.start < 0:
        ap.error(f"--start: expected a seed >= 0, got {args.start}")
    if args.jobs < 1:
        ap.error(f"--jobs: expected >= 1, got {args.jobs}")
    methods = [m for m in args.methods.split(",") if m]
    jobs = [(args.start + k, m, args.noise) for k in range(args.count) for m in methods]
    t0 = time.perf_counter()
    if args.jobs == 1:
        rows = [_one(j) for j in jobs]
    else:
        with ProcessPoolExecutor(args.jobs) as ex:
            rows = list(ex.map(_one, jobs, chunksize=2))
    wall = time.perf_counter() - t0
    sums = [summarise(rows, m) for m in methods]
    if args.json:
        print(json.dumps({"noise": args.noise, "count": args.count, "start": args.start, "wall_s": wall,
                          "summary": sums, "rows": rows}, indent=1))
        return 0
    print(f"# random scenarios {args.start}..{args.start + args.count - 1}, noise {args.noise}, "
          f"{platform.node()} ({os.cpu_count()} CPUs), {time.strftime('%Y-%m-%d %H:%M')} UTC, {wall:.0f} s")
    print()
    print("| method | success | strict | with an unseen target | first correct median / max | never correct "
          "| trials with flicker (changes) | by robots |")
    print("|---|---|---|---|---|---|---|---|")
    for s in sums:
        fcm = "-" if s["first_correct_median_s"] is None else f"{s['first_correct_median_s']:.1f} s / {s['first_correct_max_s']:.1f} s"
        by = ", ".join(f"{n}: {v}" for n, v in s["by_robots"].items())
        print(f"| {s['method']} | {s['success']}/{s['trials']} | {s['strict']}/{s['trials']} | {s['with_unseen_target']} "
              f"| {fcm} | {s['never_correct']} | {s['flicker_trials']} ({s['flicker_changes']}) | {by} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
