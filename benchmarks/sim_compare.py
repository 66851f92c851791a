"""Methods side by side on the same simulated trials: success, flicker, 95 % intervals, sign tests.

Every method runs every (scenario, seed) trial with the same noise (a trial's noise comes
from its seed and scenario, never the method: ``gazesel.sim.streams``), so the outcomes pair
up and two methods are compared by the exact sign test on the trials where exactly one of
them succeeded.

    nice -n 5 .venv/bin/python benchmarks/sim_compare.py --methods paper,gazesel --noise paper \\
        --seeds 7000:7050 --jsonl /tmp/new.jsonl

``--methods`` takes preset names or method files (``gazesel.methods.load_method``).
``--scenarios random`` runs ``gazesel.sim.world.random_scenario(seed)`` (one random well-posed scene per
seed) instead of the paper's a-f. Beside success and flicker it prints the time to the first
correct selection (median and 90th percentile over the trials that had one).
``--jsonl`` writes one line per trial; ``--against FILE.jsonl [LABEL]`` pairs the trials with
those of an earlier run (e.g. of an older tree, run with ``PYTHONPATH=<that tree>`` and this
script, which only uses ``gazesel.sim.run`` with a method name and ``paper_scenarios``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any


def _one(spec: tuple[str, str, int, str]) -> dict[str, Any]:
    from gazesel.sim import paper_scenarios, run

    method, key, seed, noise = spec
    if key == "random":
        from gazesel.sim.world import random_scenario

        scenario = random_scenario(seed)
    else:
        scenario = paper_scenarios()[key]
    o = run(scenario, seed=seed, noise=noise, method=method, record=False)
    return {"method": o.method, "spec": method, "scenario": key, "seed": seed, "noise": noise,
            "success": bool(o.success), "strict": bool(o.strict_success), "flicker": int(o.flicker),
            "first_correct": o.time_to_first_correct, "approach": o.time_to_approach}


def run_trials(one: Any, specs: list[Any], jobs: int, jsonl: str | None = None) -> tuple[list[Any], float]:
    """``[one(spec) for spec in specs]`` in ``jobs`` spawned processes (in this one for 1), each
    row written as a JSON line to ``jsonl`` when given; returns the rows and the wall seconds."""
    t0 = time.perf_counter()
    if jobs > 1:
        import multiprocessing

        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            rows = list(pool.map(one, specs, chunksize=4))
    else:
        rows = [one(s) for s in specs]
    elapsed = time.perf_counter() - t0
    if jsonl:
        with open(jsonl, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    return rows, elapsed


def _seeds(text: str) -> list[int]:
    a, _, b = text.partition(":")
    lo, hi = int(a), int(b)
    if not 0 <= lo < hi:
        raise SystemExit(f"--seeds: expected A:B with 0 <= A < B, got {text!r}")
    return list(range(lo, hi))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", default="paper,gazesel")
    ap.add_argument("--noise", default="paper", choices=("paper", "measured"))
    ap.add_argument("--seeds", default="7000:7050", metavar="A:B")
    ap.add_argument("--scenarios", default="abcdef")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--jsonl", metavar="OUT", help="write one JSON line per trial")
    ap.add_argument("--against", nargs="+", metavar="FILE [LABEL [METHOD]]",
                    help="pair with the trials of METHOD (default gazesel) in an earlier --jsonl, called LABEL")
    args = ap.parse_args(argv)
    from gazesel.sim.stats import format_rate, paired_sign_test

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    seeds = _seeds(args.seeds)
    keys_of = ["random"] if args.scenarios == "random" else list(args.scenarios)
    specs = [(m, k, s, args.noise) for k in keys_of for s in seeds for m in methods]
    rows, elapsed = run_trials(_one, specs, args.jobs, args.jsonl)
    by: dict[str, dict[tuple[str, int], dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(r["spec"], {})[(r["scenario"], r["seed"])] = r
    if args.against:
        label = args.against[1] if len(args.against) > 1 else "earlier"
        wanted = args.against[2] if len(args.against) > 2 else "gazesel"
        with open(args.against[0]) as f:
            old = [json.loads(line) for line in f if line.strip()]
        keys = set(next(iter(by.values())))
        by[label] = {(r["scenario"], r["seed"]): r for r in old if (r["scenario"], r["seed"]) in keys
                     and r["noise"] == args.noise and r["method"] == wanted}
        if set(by[label]) != keys:
            raise SystemExit(f"--against: {args.against[0]} lacks {len(keys - set(by[label]))} of these trials")
    keys = sorted(next(iter(by.values())))
    load = os.getloadavg()[0]
    print(f"{len(keys)} trials (scenarios {args.scenarios} x seeds {args.seeds}), {args.noise} noise, "
          f"{elapsed:.0f} s on {args.jobs} process(es), load {load:.1f}")
    print(f"{'method':<22} {'success (95% CI)':<26} {'strict':<26} {'trials with flicker':<26} "
          f"first correct median / p90 (n)")
    for name, res in by.items():
        n = len(keys)
        ok = sum(res[k]["success"] for k in keys)
        strict = sum(res[k]["strict"] for k in keys)
        fl = sum(res[k]["flicker"] > 0 for k in keys)
        first = sorted(res[k]["first_correct"] for k in keys if res[k]["first_correct"] is not None)
        p90 = first[max(0, math.ceil(0.9 * len(first)) - 1)] if first else 0.0  # nearest rank
        times = f"{statistics.median(first):.1f} / {p90:.1f} s ({len(first)})" if first else "-"
        print(f"{name:<22} {format_rate(ok, n):<26} {format_rate(strict, n):<26} {format_rate(fl, n):<26} {times}")
        if len(keys_of) > 1:
            per = " ".join(f"{s}:{sum(res[k]['success'] for k in keys if k[0] == s)}/"
                           f"{sum(1 for k in keys if k[0] == s)}" for s in keys_of)
            print(f"{'':<22} per scenario {per}")
    names = list(by)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            test = paired_sign_test([by[a][k]["success"] for k in keys], [by[b][k]["success"] for k in keys])
            print(f"  success {a} vs {b}: {test.describe(a, b)}")
            test = paired_sign_test([by[a][k]["flicker"] == 0 for k in keys], [by[b][k]["flicker"] == 0 for k in keys])
            print(f"  no flicker {a} vs {b}: {test.describe(a, b)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
