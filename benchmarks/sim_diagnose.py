"""Diagnose the simulated experiments: why a trial fails and why a selection changes after correct.

Runs ``gazesel.sim.run`` on the paper's scenarios a-f x ``--seeds`` seeds (default 15: the
90 trials of docs/experiments/simulation.md) for one method (``--method paper|gazesel|FILE`` plus
``--set part.field=value`` overrides of its :class:`gazesel.methods.Method`, e.g.
``--set server.hysteresis=5``) and classifies, from each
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

how a ``lost`` trial lost it (``loss`` in ``--json``, counted in ``lost_how``): the change
after its last correct frame, per robot whose pair changed: dropout / swap / wrong /
idle_selected, its approach state (arrived before or not), its distance to its person, how
many robots saw that person at the start, and whether a tracker's identity error touched
that person in that frame (their name on another face: ``foreign``; another name on their
face: ``relabelled``).

``--settle S`` is :func:`gazesel.sim.run`'s ``settle`` (default 2 s: a run ends once
everything has been settled that long); ``--settle inf`` runs every trial for its full
duration, so that a success cannot come from the trial ending early.

Usage (heavy: run niced)::

    nice -n 10 .venv/bin/python benchmarks/sim_diagnose.py --method gazesel --jobs 2
    nice -n 10 .venv/bin/python benchmarks/sim_diagnose.py --method gazesel --set server.hysteresis=5 --json out.json

Prints the summary (successes per scenario with their 95 % Wilson intervals, the dispersion of
the per-seed success counts against independent scenarios (``gazesel.sim.stats.dispersion``),
first correct median/max, trials with flicker, changes after correct, class and event counts);
``--json`` also writes every trial, and ``--compare FILE`` (another run's ``--json``) adds the
exact sign test against that run's trials, paired by scenario and seed. Every trial's noise
comes from its seed and scenario (``gazesel.sim.streams``), not from the method, so two runs
of different methods on the same seeds are paired trials with the same noise.
"""

from __future__ import annotations

import argparse
import ast
import json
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
    """The method ``name`` (a preset or a file) with ``part.field`` overrides."""
    from gazesel.methods import Method, resolve_method

    m = resolve_method(name)
    if not sets:
        return m
    d = m.to_dict()
    for key, value in sets.items():
        part, _, fld = key.partition(".")
        if not fld or not isinstance(d.get(part), dict):
            raise ValueError(f"--set: expected part.field=value (e.g. server.hysteresis=5), got {key!r}")
        d[part][fld] = value
    d["name"] = m.name + "+" + ",".join(f"{k}={v}" for k, v in sets.items())
    return Method.from_dict(d, "--set")


def trial(args: tuple[str, int, str, str, dict[str, Any]]) -> dict[str, Any]:
    """One trial, classified (runs in a worker process)."""
    from gazesel.sim import paper_scenarios, run

    key, seed, noise, method, sets = args[:5]
    settle = args[5] if len(args) > 5 else 2.0
    if key.startswith("random:"):  # gazesel.sim.world.random_scenario(int(...)), run with seed 0 (its
        # noise streams are keyed by its name, random-<i>, so each random scenario has its own)
        from gazesel.sim.world import random_scenario

        sc = random_scenario(int(key.split(":", 1)[1]))
    else:
        sc = paper_scenarios()[key]
    m = _method(method, sets)
    ids = list(sc.identities)
    id_err: list[bool] = []
    mislabelled: list[set[int]] = []  # per frame: people in an identity error (their label on
    # another face, or another label on their face), by some robot's confirmed track
    kinds: list[tuple[set[int], set[int]]] = []  # per frame: (foreign labels, relabelled faces)

    def on_frame(info: dict[str, Any]) -> None:
        faces = info["faces"][:, :2]
        bad: set[int] = set()
        foreign: set[int] = set()  # identities put on another person's face
        relabelled: set[int] = set()  # people whose face carries another identity
        for tr in info["trackers"]:
            for t in tr.tracks:
                if not t.confirmed or t.identity is None or t.pose is None:
                    continue
                d = np.hypot(*(faces - t.pose[:2]).T)
                j = int(np.argmin(d))
                if d[j] <= ID_RADIUS and ids[j] != t.identity:
                    bad.update((ids.index(t.identity), j))
                    foreign.add(ids.index(t.identity))
                    relabelled.add(j)
        id_err.append(bool(bad))
        mislabelled.append(bad)
        kinds.append((foreign, relabelled))

    t0 = time.perf_counter()
    o = run(sc, seed=seed, noise=noise, method=m, on_frame=on_frame, settle=settle)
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
    loss = _loss(sc, tr, want, correct, mislabelled, kinds) if cls == "lost" else None
    return {
        "scenario": key, "seed": seed, "success": o.success, "class": cls, "loss": loss,
        "robot_ok": list(o.robot_ok), "duration": o.duration, "full_duration": sc.duration,
        "first_correct": o.time_to_first_correct, "changes": o.selection_changes, "flicker": o.flicker,
        "events": events, "identity_error_frames": int(sum(id_err)), "frames": o.frames, "wall_s": wall,
    }


def _loss(sc: Any, tr: Any, want: Any, correct: Any, mislabelled: list[set[int]],
          kinds: list[tuple[set[int], set[int]]]) -> dict[str, Any]:
    """How a correct selection went away for good: the change after its last correct frame.

    For every robot whose pair changed in that frame: ``kind`` (``dropout``: it lost its
    person to nobody; ``swap``: it got a person who selects another robot; ``wrong``: it got
    someone else (a person looking at nobody); ``idle_selected``: a robot nobody looks at got
    a person), its approach ``state`` and its ``distance`` (m) to its person (or, for an idle
    robot, to the one it got) in the last correct frame, whether it had ``arrived``
    at any frame before, whether it had ``moved`` (> 0.15 m), how many robots saw its person
    at the start (``seen_by``) and whether it saw them itself (``sees``), and whether in that
    frame some robot's confirmed track put its person's identity on another face, or another
    identity on its person's face (``mislabelled``: a tracker's identity error, feeding the
    server a score for the wrong face or none for the right one; ``foreign``: the first
    kind for its person, ``relabelled``: the second).
    """
    sel = tr.selection
    last = int(np.flatnonzero(correct)[-1])
    k = last + 1
    vis = sc.visibility()
    robots = []
    for r in range(sel.shape[1]):
        if sel[k, r] == sel[last, r]:
            continue
        w, c = int(want[r]), int(sel[k, r])
        if w >= 0 and c < 0:
            kind = "dropout"
        elif w < 0:
            kind = "idle_selected"
        elif c in [int(x) for x in want]:
            kind = "swap"
        else:
            kind = "wrong"
        person = w if w >= 0 else c
        robots.append({
            "robot": r, "kind": kind, "state": tr.states[last][r],
            "arrived": any(tr.states[j][r] == "arrived" for j in range(last + 1)),
            "moved": bool(np.hypot(*(tr.robots[last, r, :2] - tr.robots[0, r, :2])) > MOVED),
            "seen_by": int(vis[:, person].sum()), "sees": bool(vis[r, person]),
            "mislabelled": person in mislabelled[k] or (c >= 0 and c in mislabelled[k]),
            "foreign": person in kinds[k][0], "relabelled": person in kinds[k][1],
            "distance": float(np.hypot(*(sc.people_positions(float(tr.times[last]))[person] - tr.robots[last, r, :2]))),
        })
    final = [r for r in range(sel.shape[1]) if sel[-1, r] != want[r]]
    return {"t": float(tr.times[k]), "t_end": float(tr.times[-1]), "robots": robots,
            "final_wrong": [{"robot": r, "got": int(sel[-1, r]), "want": int(want[r])} for r in final],
            "recovered_before": int(np.sum(np.diff(correct.astype(int)) == 1))}


def _dispersion(rows: list[dict[str, Any]], keys: list[str]) -> dict[str, Any] | None:
    """gazesel.sim.stats.dispersion over the seeds that every scenario in ``keys`` ran."""
    from gazesel.sim.stats import dispersion

    by = {(r["scenario"], r["seed"]): bool(r["success"]) for r in rows}
    seeds = sorted({s for (_, s) in by})
    seeds = [s for s in seeds if all((k, s) in by for k in keys)]
    if len(keys) < 2 or len(seeds) < 2:
        return None
    try:
        d = dispersion(np.array([[by[(k, s)] for k in keys] for s in seeds]))
    except ValueError:  # every scenario always succeeded or always failed
        return None
    return {"seeds": len(seeds), "scenarios": "".join(keys), **d.to_dict()}


def compare(rows: list[dict[str, Any]], other: list[dict[str, Any]]) -> dict[str, Any]:
    """The exact sign test of these trials against ``other``'s, paired by scenario and seed."""
    from gazesel.sim.stats import paired_sign_test

    theirs = {(r["scenario"], r["seed"]): bool(r["success"]) for r in other}
    pairs = [(bool(r["success"]), theirs[(r["scenario"], r["seed"])]) for r in rows if (r["scenario"], r["seed"]) in theirs]
    if not pairs:
        raise ValueError("--compare: no trial of that file has this run's scenario and seed")
    test = paired_sign_test([a for a, _ in pairs], [b for _, b in pairs])
    return {"paired_trials": len(pairs), "this_only": test.a_only, "other_only": test.b_only, "both": test.both,
            "neither": test.neither, "p_value": test.p_value, "beyond_noise": test.beyond_noise(0.05)}


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    from gazesel.sim.stats import wilson_interval

    keys = sorted({r["scenario"] for r in rows if not r["scenario"].startswith("random:")})
    per = {k: sum(r["success"] for r in rows if r["scenario"] == k) for k in keys}
    per_n = {k: sum(1 for r in rows if r["scenario"] == k) for k in keys}
    fc = [r["first_correct"] for r in rows if r["first_correct"] is not None]
    ev = Counter(e for r in rows for e in r["events"])
    n_ok = sum(r["success"] for r in rows)
    return {
        "trials": len(rows), "success": n_ok, "per_scenario": per,
        "success_interval": list(wilson_interval(n_ok, len(rows))) if rows else None,
        "per_scenario_interval": {k: list(wilson_interval(per[k], per_n[k])) for k in keys},
        "dispersion": _dispersion(rows, keys),
        "first_correct_median": statistics.median(fc) if fc else None, "first_correct_max": max(fc) if fc else None,
        "first_correct_over_1s": sum(1 for v in fc if v > 1.0 + 1e-9), "never_correct": len(rows) - len(fc),
        "trials_with_flicker": sum(1 for r in rows if r["flicker"] > 0),
        "changes_after_correct": sum(r["flicker"] for r in rows),
        "classes": dict(Counter(r["class"] for r in rows)), "events": dict(ev),
        "lost_how": dict(Counter(
            f"{x['kind']}/{'arrived' if x['state'] == 'arrived' else ('was_arrived' if x['arrived'] else 'not_arrived')}"
            f"/seen_by_{min(x['seen_by'], 2)}{'' if x['sees'] else '_not_self'}{'/mislabelled' if x['mislabelled'] else ''}"
            for r in rows if r.get("loss") for x in r["loss"]["robots"])),
        "lost_table": _lost_table(rows),
    }


def _lost_table(rows: list[dict[str, Any]]) -> dict[str, int]:
    """The counts of docs/experiments/simulation.md section 6a over the robots that lost a selection."""
    lost = [r for r in rows if r.get("loss")]
    xs = [x for r in lost for x in r["loss"]["robots"]]
    with_person = [x for x in xs if x["kind"] != "idle_selected"]
    after = sum(1 for x in with_person if x["state"] in ("arrived", "holding") or x["arrived"])
    return {
        "trials": len(lost), "robots": len(xs), "before_arrival": len(with_person) - after, "after_arrival": after,
        "within_0.15m_before_arrival": sum(1 for x in with_person if not (x["state"] in ("arrived", "holding") or x["arrived"])
                                           and x["distance"] <= 0.35 + 0.15),
        "dropout": sum(1 for x in xs if x["kind"] == "dropout"),
        "swap_or_wrong": sum(1 for x in xs if x["kind"] in ("swap", "wrong")),
        "idle_selected": sum(1 for x in xs if x["kind"] == "idle_selected"),
        "id_error_foreign": sum(1 for x in xs if x["foreign"]),
        "id_error_relabelled_only": sum(1 for x in xs if x["relabelled"] and not x["foreign"]),
        "no_id_error": sum(1 for x in xs if not x["foreign"] and not x["relabelled"]),
        "seen_by_1": sum(1 for x in xs if x["seen_by"] == 1),
        "ended_early": sum(1 for r in lost if r["duration"] < r["full_duration"] - 1e-6),
    }


def _value(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _pairs(items: list[str], flag: str, ap: argparse.ArgumentParser) -> list[tuple[str, Any]]:
    """``FIELD=VALUE`` strings as ``(field, Python literal)`` pairs."""
    out = []
    for s in items:
        if "=" not in s:
            ap.error(f"{flag}: expected FIELD=VALUE, got {s!r}")
        k, v = s.split("=", 1)
        out.append((k.strip(), _value(v.strip())))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--method", default="gazesel", help="paper, gazesel or a method file (gazesel.methods)")
    ap.add_argument("--set", action="append", default=[], metavar="PART.FIELD=VALUE",
                    help="override a field of the method's part (Python literal), e.g. server.hysteresis=5; repeatable")
    ap.add_argument("--noise", default="paper", choices=["paper", "measured"])
    ap.add_argument("--noise-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a field of the noise preset (gazesel.sim.sensor.NoiseModel; radians), repeatable")
    ap.add_argument("--seeds", type=int, default=15, help="seeds 0..N-1 per scenario (default 15: 90 trials)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--scenarios", default="abcdef")
    ap.add_argument("--random", type=int, default=0, metavar="N",
                    help="instead of a-f: random_scenario(0..N-1) of gazesel.sim.world, one trial each (seed 0)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (at most 2 on the shared machine)")
    ap.add_argument("--settle", type=float, default=2.0,
                    help="end a run once settled this long (gazesel.sim.run's settle; inf: always run the full duration)")
    ap.add_argument("--json", default=None, help="write the summary and every trial here")
    ap.add_argument("--label", default=None)
    ap.add_argument("--compare", default=None, metavar="FILE",
                    help="a --json file of another run: add the exact sign test against its trials (paired by scenario and seed)")
    a = ap.parse_args(argv)
    other = None
    if a.compare:
        try:
            with open(a.compare, encoding="utf-8") as f:
                other = json.load(f)["trials"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            ap.error(f"--compare: expected a --json file of sim_diagnose.py, could not read {a.compare}: {exc}")
    sets = dict(_pairs(a.set, "--set", ap))
    try:
        _method(a.method, sets)  # validate before forking
    except (ValueError, OSError) as exc:
        ap.error(str(exc))
    noise: Any = a.noise
    if a.noise_set:
        from gazesel.sim.sensor import get_noise

        changes = dict(_pairs(a.noise_set, "--noise-set", ap))
        noise = get_noise(a.noise).with_(name=a.noise + "+" + ",".join(f"{k}={v}" for k, v in changes.items()), **changes)
    if a.random:
        jobs = [(f"random:{i}", 0, noise, a.method, sets, a.settle) for i in range(a.first_seed, a.first_seed + a.random)]
    else:
        jobs = [(k, s, noise, a.method, sets, a.settle) for k in a.scenarios
                for s in range(a.first_seed, a.first_seed + a.seeds)]
    t0 = time.perf_counter()
    if a.jobs > 1:
        with ProcessPoolExecutor(max_workers=a.jobs) as ex:
            rows = list(ex.map(trial, jobs, chunksize=1))
    else:
        rows = [trial(j) for j in jobs]
    summ = summarise(rows)
    summ.update({"method": a.method, "set": sets, "noise": getattr(noise, "name", noise), "settle": a.settle, "wall_s": time.perf_counter() - t0,
                 "label": a.label or " ".join(a.set) or a.method})
    if other is not None:
        try:
            summ["compare"] = {"file": a.compare, **compare(rows, other)}
        except ValueError as exc:
            ap.error(str(exc))
    print(json.dumps(summ, indent=None, default=str))
    if a.json:
        with open(a.json, "w", encoding="utf-8") as f:
            json.dump({"summary": summ, "trials": rows}, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
