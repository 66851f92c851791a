"""Decisions over time: people who look away, change their mind, swap robots or look late.

Runs N seeds of each family of scenarios whose people change their gaze
(``gazesel.sim.world``: :func:`glance_away` for 0.5, 1 and 2 s mid-approach,
:func:`change_of_target`, :func:`swap_targets`, :func:`late_look`) for one method and one
noise, and prints per family:

* success — the final intent served (the paper's count against the final intent), with its
  95 % Wilson interval;
* flicker — the share of trials whose ``Outcome.flicker`` (selection changes no change of
  intent explains, ``gazesel.sim.run.count_flicker``) is not zero, with its interval;
* followed — the trials in which the server's selection came to equal the final intent after
  its last change (``switch_latency`` not None), and the median of ``switch_latency``;
* for glance-away: the approach delay, ``time_to_approach`` minus that of the same seed
  without the glance (``Scenario.without_changes``: the same name, hence the same noise),
  median and max over the seeds where both succeeded (``time_to_approach`` is the time from
  which every robot was at its person for good), how many trials succeeded with the glance,
  and how many succeeded and how many flickered without it. The issue's target (measured
  noise, 1 s): the robot arrives in every trial, median delay <= 1.5 s.

    nice -n 5 .venv/bin/python benchmarks/sim_changes.py --method gazesel --noise measured \\
        --trials 20 --seed 24000

``--method`` takes ``paper``, ``gazesel`` or a method file (``gazesel.methods.resolve_method``),
``--noise`` ``paper`` or ``measured`` (as ``gazesel demo``). Trials run in ``--jobs`` processes
(at most 2). ``--jsonl`` writes one line per trial; ``--table FILE`` reprints the table of an
earlier ``--jsonl FILE``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from collections.abc import Callable
from typing import Any

FAMILIES = ("glance-0.5s", "glance-1s", "glance-2s", "change-of-target", "swap", "late-look")


def build(family: str, baseline: bool = False, glance_offset: float = 60.0) -> Any:
    """The scenario of ``family`` (one of :data:`FAMILIES`); ``baseline``: without its changes;
    ``glance_offset``: how far (degrees) the glance turns from the robot."""
    import math

    from gazesel.sim.world import change_of_target, glance_away, late_look, swap_targets

    off = math.radians(glance_offset)
    makers: dict[str, Callable[[], Any]] = {
        "glance-0.5s": lambda: glance_away(0.5, offset=off), "glance-1s": lambda: glance_away(1.0, offset=off),
        "glance-2s": lambda: glance_away(2.0, offset=off), "change-of-target": change_of_target, "swap": swap_targets,
        "late-look": late_look,
    }
    sc = makers[family]()
    return sc.without_changes() if baseline else sc


def _one(spec: tuple[str, str, bool, int, str, float]) -> dict[str, Any]:
    from gazesel.sim import run

    method, family, baseline, seed, noise, offset = spec
    o = run(build(family, baseline, offset), seed=seed, noise=noise, method=method, record=False)
    return {"method": o.method, "spec": method, "family": family, "baseline": baseline, "scenario": o.scenario,
            "seed": seed, "noise": noise, "success": bool(o.success), "flicker": int(o.flicker),
            "changes": int(o.selection_changes), "first_correct": o.time_to_first_correct,
            "approach": o.time_to_approach, "robot_ok": list(o.robot_ok), "switch_latency": o.switch_latency,
            "duration": o.duration}


def _median(xs: list[float]) -> str:
    return f"{statistics.median(xs):.1f}" if xs else "-"


def table(rows: list[dict[str, Any]]) -> list[str]:
    """The printed table (one line per family) from the rows of :func:`_one`."""
    from gazesel.sim.stats import format_rate

    head = (f"{'family':<17} {'success (95% CI)':<30} {'trials with flicker':<30} {'followed':<8} "
            f"{'latency med':<11} {'glance: approach delay med / max (pairs), ok, without the glance: ok, flicker':<}")
    out = [head]
    for fam in FAMILIES:
        rs = [r for r in rows if r["family"] == fam and not r["baseline"]]
        if not rs:
            continue
        n = len(rs)
        ok = sum(r["success"] for r in rs)
        fl = sum(r["flicker"] > 0 for r in rs)
        lat = [r["switch_latency"] for r in rs if r["switch_latency"] is not None]
        delay = "-"
        if fam.startswith("glance"):
            base = {r["seed"]: r for r in rows if r["family"] == fam and r["baseline"]}
            ds = [r["approach"] - base[r["seed"]]["approach"] for r in rs
                  if r["approach"] is not None and r["seed"] in base and base[r["seed"]]["approach"] is not None]
            arrived = sum(r["approach"] is not None for r in rs)
            without = sum(b["approach"] is not None for b in base.values())
            flick = sum(b["flicker"] > 0 for b in base.values())
            worst = f"{max(ds):.1f}" if ds else "-"
            delay = f"{_median(ds)} / {worst} s ({len(ds)}), {arrived}/{n}, {without}/{len(base)}, {flick}/{len(base)}"
        out.append(f"{fam:<17} {format_rate(ok, n):<30} {format_rate(fl, n):<30} {f'{len(lat)}/{n}':<8} "
                   f"{_median(lat) + ' s':<11} {delay}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", default="gazesel", help="paper, gazesel or a method file (default %(default)s)")
    ap.add_argument("--noise", default="paper", choices=("paper", "measured"))
    ap.add_argument("--trials", type=int, default=20, help="seeds per family (default %(default)s)")
    ap.add_argument("--seed", type=int, default=24000, help="the first seed (default %(default)s)")
    ap.add_argument("--families", default=",".join(FAMILIES), help="comma-separated (default all)")
    ap.add_argument("--jobs", type=int, default=2, help="processes, 1 or 2 (default %(default)s)")
    ap.add_argument("--glance-offset", type=float, default=60.0, metavar="DEG",
                    help="how far the glance turns from the robot (default %(default)s, the paper scenarios' "
                         "'no robot'; 90 and more: a profile the detector misses)")
    ap.add_argument("--jsonl", metavar="OUT", help="write one JSON line per trial")
    ap.add_argument("--table", metavar="IN", help="only print the table of an earlier --jsonl file")
    args = ap.parse_args(argv)
    if args.table:
        with open(args.table) as f:
            for line in table([json.loads(x) for x in f if x.strip()]):
                print(line)
        return 0
    if args.trials < 1:
        raise SystemExit(f"--trials: expected a count >= 1, got {args.trials}")
    if args.seed < 0:
        raise SystemExit(f"--seed: expected an integer >= 0, got {args.seed}")
    if args.jobs not in (1, 2):
        raise SystemExit(f"--jobs: expected 1 or 2 (two shared cores), got {args.jobs}")
    fams = [f.strip() for f in args.families.split(",") if f.strip()]
    bad = [f for f in fams if f not in FAMILIES]
    if bad or not fams:
        raise SystemExit(f"--families: expected some of {', '.join(FAMILIES)}, got {args.families!r}")
    from gazesel.methods import resolve_method

    try:
        name = resolve_method(args.method).name
    except (ValueError, TypeError) as e:
        raise SystemExit(f"--method: {e}") from None
    seeds = range(args.seed, args.seed + args.trials)
    if not 0.0 < args.glance_offset <= 180.0:
        raise SystemExit(f"--glance-offset: expected degrees in (0, 180], got {args.glance_offset}")
    specs = [(args.method, f, b, s, args.noise, args.glance_offset)
             for f in fams for b in ((False, True) if f.startswith("glance") else (False,)) for s in seeds]
    from sim_compare import run_trials  # beside this script

    rows, elapsed = run_trials(_one, specs, args.jobs, args.jsonl)
    print(f"method {name} ({args.method}), {args.noise} noise, glances {args.glance_offset:g} deg, "
          f"seeds {args.seed}-{args.seed + args.trials - 1} per family; {len(rows)} runs in {elapsed:.0f} s "
          f"on {args.jobs} process(es), load {os.getloadavg()[0]:.1f}")
    for line in table(rows):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
