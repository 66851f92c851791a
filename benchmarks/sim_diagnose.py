"""Diagnose the simulated experiments: why a trial fails and why a selection changes after correct.

Runs ``gazesel.sim.run`` on the paper's scenarios a-f x ``--seeds`` seeds (default 15: the
90 trials of docs/simulation.md) for one method (``--method paper|gazesel`` plus
``--set field=value`` overrides of :class:`gazesel.sim.Method`) and classifies, from each
trial's trace and the ground truth (evaluation only):

trial classes (each failing trial gets exactly one):
* ``never_correct`` — the server's selection was never entirely correct; split by its first
  non-empty selection: ``first_wrong`` (some robot got a wrong person first) or
  ``first_incomplete`` (only right pairs, but some selected robot never got its person);
* ``lost`` — correct at some point, wrong at the end;
* ``approach`` — the final selection is correct but a robot did not end at its person
  (approach / geometry failure).

events (each change of the selection after the first correct one):
* ``dropout`` — a robot that had its right person loses it to nobody (a flip through
  "none": a report dropout, an expired TTL, a score dipping under the threshold);
* ``wrong_moved`` / ``wrong_static`` — some robot gets a wrong person, and the robot that
  got it had (not) moved more than 0.15 m from its start (a robot driving into the gaze
  lines changes the geometry toward its own mistake);
* ``identity`` — tagged on top when, in that frame, some robot held a confirmed track whose
  identity is not the person nearest to its pose (an identity error of a tracker);
* ``recover`` — back to the correct selection.

Usage (heavy: run niced)::

    nice -n 10 .venv/bin/python benchmarks/sim_diagnose.py --method gazesel --jobs 2
    nice -n 10 .venv/bin/python benchmarks/sim_diagnose.py --method gazesel --set server_dwell=1.0 --json out.json

Prints the summary (successes per scenario, first correct median/max, trials with flicker,
changes after correct, class and event counts); ``--json`` also writes every trial.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
import statistics
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

MOVED = 0.15  # m from the start: the robot has started an approach
ID_RADIUS = 0.6  # m: a confirmed track this close to a person is that person's face


def _method(name: str, sets: dict[str, Any]) -> Any:
    from gazesel.sim import METHODS

    m = METHODS[name]
    return dataclasses.replace(m, **sets) if sets else m


def trial(args: tuple[str, int, str, str, dict[str, Any]]) -> dict[str, Any]:
    """One trial, classified (runs in a worker process)."""
    from gazesel.sim import paper_scenarios, run

    key, seed, noise, method, sets = args
    if key.startswith("random:"):  # gazesel.sim.world.random_scenario(int(...)), run with seed 0
        from gazesel.sim.world import random_scenario

        sc = random_scenario(int(key.split(":", 1)[1]))
    else:
        sc = paper_scenarios()[key]
    m = _method(method, sets)
    ids = list(sc.identities)
    id_err: list[bool] = []

    def on_frame(info: dict[str, Any]) -> None:
        faces = info["faces"][:, :2]
        bad = False
        for tr in info["trackers"]:
            for t in tr.tracks:
                if not t.confirmed or t.identity is None or t.pose is None:
                    continue
                d = np.hypot(*(faces - t.pose[:2]).T)
                j = int(np.argmin(d))
                if d[j] <= ID_RADIUS and ids[j] != t.identity:
                    bad = True
        id_err.append(bad)

    t0 = time.perf_counter()
    o = run(sc, seed=seed, noise=noise, method=m, on_frame=on_frame)
    wall = time.perf_counter() - t0
    tr = o.trace
    assert tr is not None
    exp = sc.expected()
    want = np.array([-1 if exp[i] is None else exp[i] for i in range(sc.n_robots)])
    sel = tr.selection
    correct = np.all(sel == want[None, :], axis=1)
    first = int(np.argmax(correct)) if correct.any() else None
    events: list[str] = []
    starts = tr.robots[0, :, :2]
    if first is not None:
        for k in range(first + 1, sel.shape[0]):
            if np.array_equal(sel[k], sel[k - 1]):
                continue
            prev, cur = sel[k - 1], sel[k]
            tags: list[str] = []
            if correct[k]:
                tags.append("recover")
            else:
                wrong = [r for r in range(len(cur)) if cur[r] >= 0 and cur[r] != want[r] and cur[r] != prev[r]]
                if wrong:
                    moved = any(float(np.hypot(*(tr.robots[k, r, :2] - starts[r]))) > MOVED for r in wrong)
                    tags.append("wrong_moved" if moved else "wrong_static")
                if any(prev[r] == want[r] >= 0 and cur[r] < 0 for r in range(len(cur))):
                    tags.append("dropout")
                if not tags:
                    tags.append("other")
            if id_err[k]:
                tags.append("identity")
            events.extend(tags)
    final_ok = bool(correct[-1])
    if o.success:
        cls = "success"
    elif first is None:
        nonempty = [k for k in range(sel.shape[0]) if np.any(sel[k] >= 0)]
        if nonempty and any(sel[nonempty[0], r] >= 0 and sel[nonempty[0], r] != want[r] for r in range(sel.shape[1])):
            cls = "never_correct/first_wrong"
        else:
            cls = "never_correct/first_incomplete"
    elif not final_ok:
        cls = "lost"
    else:
        cls = "approach"
    return {
        "scenario": key, "seed": seed, "success": o.success, "class": cls,
        "first_correct": o.time_to_first_correct, "changes": o.selection_changes, "flicker": o.flicker,
        "events": events, "identity_error_frames": int(sum(id_err)), "frames": o.frames, "wall_s": wall,
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    keys = sorted({r["scenario"] for r in rows if not r["scenario"].startswith("random:")})
    per = {k: sum(r["success"] for r in rows if r["scenario"] == k) for k in keys}
    fc = [r["first_correct"] for r in rows if r["first_correct"] is not None]
    ev = Counter(e for r in rows for e in r["events"])
    return {
        "trials": len(rows), "success": sum(r["success"] for r in rows), "per_scenario": per,
        "first_correct_median": statistics.median(fc) if fc else None, "first_correct_max": max(fc) if fc else None,
        "first_correct_over_1s": sum(1 for v in fc if v > 1.0 + 1e-9), "never_correct": len(rows) - len(fc),
        "trials_with_flicker": sum(1 for r in rows if r["flicker"] > 0),
        "changes_after_correct": sum(r["flicker"] for r in rows),
        "classes": dict(Counter(r["class"] for r in rows)), "events": dict(ev),
    }


def _value(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--method", default="gazesel", choices=["paper", "gazesel"])
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a gazesel.sim.Method field (Python literal), repeatable")
    ap.add_argument("--noise", default="paper", choices=["paper", "measured"])
    ap.add_argument("--seeds", type=int, default=15, help="seeds 0..N-1 per scenario (default 15: 90 trials)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--scenarios", default="abcdef")
    ap.add_argument("--random", type=int, default=0, metavar="N",
                    help="instead of a-f: random_scenario(0..N-1) of gazesel.sim.world, one trial each (seed 0)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (at most 2 on the shared machine)")
    ap.add_argument("--json", default=None, help="write the summary and every trial here")
    ap.add_argument("--label", default=None)
    a = ap.parse_args(argv)
    sets = {}
    for s in a.set:
        if "=" not in s:
            ap.error(f"--set: expected FIELD=VALUE, got {s!r}")
        k, v = s.split("=", 1)
        sets[k.strip()] = _value(v.strip())
    _method(a.method, sets)  # validate before forking
    if a.random:
        jobs = [(f"random:{i}", 0, a.noise, a.method, sets) for i in range(a.first_seed, a.first_seed + a.random)]
    else:
        jobs = [(k, s, a.noise, a.method, sets) for k in a.scenarios
                for s in range(a.first_seed, a.first_seed + a.seeds)]
    t0 = time.perf_counter()
    if a.jobs > 1:
        with ProcessPoolExecutor(max_workers=a.jobs) as ex:
            rows = list(ex.map(trial, jobs, chunksize=1))
    else:
        rows = [trial(j) for j in jobs]
    summ = summarise(rows)
    summ.update({"method": a.method, "set": sets, "noise": a.noise, "wall_s": time.perf_counter() - t0,
                 "label": a.label or " ".join(a.set) or a.method})
    print(json.dumps(summ, indent=None, default=str))
    if a.json:
        with open(a.json, "w", encoding="utf-8") as f:
            json.dump({"summary": summ, "trials": rows}, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
