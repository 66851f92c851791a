"""The paper's simulated experiments with and without the camera's delay to a named face (issue 29).

Every method runs every (scenario, seed) trial twice, with the same noise: once with the
instant sensor (``delay="none"``, the simulation before issue 29) and once with the method's
measured delay (``delay=None``: ``gazesel.sim.delay.delay_for(method)``; the paper's
perception gets the paper's, gazesel's the default method's; ``gazesel.sim.delay``'s
``MEASURED`` table, from ``benchmarks/time_to_name.py``). It prints, per method and delay, the
success per scenario and overall (95 % Wilson interval), the trials with flicker, the time to
the first correct selection (median and p90 over the trials that had one, and per scenario),
and the exact sign test of each method with against without the delay on the paired trials.

First (``--faces N``, default 300 seeds; 0: skip) it times one person who steps into a robot's view
at the simulation's frame rate (``--fps``, the sim's 10 by default), with the sensor's noise but
no false positives, through the robot's real tracker (``SensorPerception``): seconds from the
appearance to the first output with the track (found), to its first identity observation, to
confirmed and to confirmed with the right name, median / p90, per method with and without its
delay, beside the live camera's numbers from the table (``MEASURED``). ``--no-trials`` stops there.

    nice -n 5 .venv/bin/python benchmarks/sim_delay.py --noise paper --seeds 9000:9050 --jsonl /tmp/delay.jsonl

``--jsonl`` writes one line per trial.

``--table OUT.json`` instead prints the new ``MEASURED`` table of ``gazesel/sim/delay.py`` from
``benchmarks/time_to_name.py --json OUT.json`` (the command is in that module's doc).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sim_compare import _seeds, run_trials  # noqa: E402 - the benchmarks folder is not a package

DELAYS = ("none", "method")


def _one(spec: tuple[str, str, int, str, str]) -> dict[str, Any]:
    from gazesel.sim import paper_scenarios, run

    method, key, seed, noise, delay = spec
    o = run(paper_scenarios()[key], seed=seed, noise=noise, method=method, record=False,
            delay=None if delay == "method" else delay)
    return {"method": o.method, "spec": method, "scenario": key, "seed": seed, "noise": noise,
            "delay": o.delay, "delay_spec": delay, "success": bool(o.success), "flicker": int(o.flicker),
            "first_correct": o.time_to_first_correct, "approach": o.time_to_approach}


def face_times(method: Any, delay: Any, noise: Any, seed: int, fps: float, seconds: float = 6.0) -> dict[str, float]:
    """Seconds from one person's appearance (frame 0, 1.5 m ahead, facing the camera) to found,
    first identity observation, confirmed and named (``inf``: not within ``seconds``)."""
    import numpy as np

    from gazesel.sim import SensorModel, SensorPerception, get_delay, get_noise

    nz = get_noise(noise).with_(false_positive_rate=0.0)
    s = SensorModel(nz, 1, 1, fov=math.radians(60.0), detection_range=3.0, seed=seed,
                    delay=get_delay(delay, method), forget_after=method.tracker.remove_after)
    p = SensorPerception(s, ["alice"], method)
    out = dict.fromkeys(("found", "first_obs", "confirmed", "named"), math.inf)
    robot, face = np.zeros(3), np.array([[1.5, 0.0, math.pi]])
    for k in range(int(seconds * fps)):
        f = p.process(s.observe(0, robot, face, k / fps), timestamp=k / fps)
        for x in f.faces:
            tr = f.update.track(x.track)
            for key, ok in (("found", True), ("first_obs", tr.observations > 0), ("confirmed", x.confirmed),
                            ("named", x.confirmed and x.identity == "alice")):
                if ok and math.isinf(out[key]):
                    out[key] = k / fps
    return out


def _faces_table(methods: list[str], noise: str, seeds: int, fps: float) -> None:
    from gazesel.methods import resolve_method
    from gazesel.sim.delay import MEASURED, delay_for

    def mp(v: list[float]) -> str:
        return f"{statistics.median(v):.2f} / {_q(v, 0.9):.2f}"

    print(f"One person steps into view: seconds to found / first identity observation / confirmed / named, "
          f"median / p90 ({seeds} seeds, {noise} noise without false positives, {fps:g} fps)")
    print(f"{'method':<10}{'delay':<9}{'found':>14}{'1st obs':>14}{'confirmed':>14}{'named':>14}")
    for spec in methods:
        m = resolve_method(spec)
        for dl in DELAYS:
            rows = [face_times(m, None if dl == "method" else dl, noise, s, fps) for s in range(seeds)]
            cells = "".join(f"{mp([r[k] for r in rows]):>14}" for k in ("found", "first_obs", "confirmed", "named"))
            print(f"{spec:<10}{delay_for(m).name if dl == 'method' else dl:<9}{cells}")
        t = MEASURED[delay_for(m).name]
        live = {"found": [f / t["fps"] for f in t["found"]],
                "first_obs": [(a + b) / t["fps"] for a, b in zip(t["found"], t["first_embedding"], strict=True)],
                "confirmed": [f / t["fps"] for f in t["confirmed"]], "named": [f / t["fps"] for f in t["named"]]}
        cells = "".join(f"{mp(live[k]):>14}" for k in ("found", "first_obs", "confirmed", "named"))
        print(f"{'':<10}{'live cam':<9}{cells}   (MEASURED[{delay_for(m).name!r}], 30 fps, 3 faces 90 px)")
    print()


def _q(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", default="paper,gazesel")
    ap.add_argument("--noise", default="paper", choices=("paper", "measured"))
    ap.add_argument("--seeds", default="9000:9050", metavar="A:B")
    ap.add_argument("--scenarios", default="abcdef")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--jsonl", metavar="OUT", help="write one JSON line per trial")
    ap.add_argument("--faces", type=int, default=300, metavar="N", help="seeds of the one-person timing (0: skip)")
    ap.add_argument("--fps", type=float, default=10.0, help="frame rate of the one-person timing (the sim's: 10)")
    ap.add_argument("--no-trials", action="store_true", help="only the one-person timing")
    ap.add_argument("--table", metavar="TTN_JSON", help="print gazesel.sim.delay's MEASURED table from "
                    "benchmarks/time_to_name.py --json TTN_JSON, and stop")
    args = ap.parse_args(argv)
    if args.table:
        from gazesel.sim.delay import main as table_main

        return table_main([args.table])
    from gazesel.methods import resolve_method
    from gazesel.sim.delay import delay_for
    from gazesel.sim.stats import format_rate, paired_sign_test

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if args.faces > 0:
        _faces_table(methods, args.noise, args.faces, args.fps)
    if args.no_trials:
        return 0
    seeds = _seeds(args.seeds)
    keys_of = list(args.scenarios)
    specs = [(m, k, s, args.noise, d) for k in keys_of for s in seeds for m in methods for d in DELAYS]
    rows, elapsed = run_trials(_one, specs, args.jobs, args.jsonl)
    by: dict[tuple[str, str], dict[tuple[str, int], dict[str, Any]]] = {}
    for r in rows:
        by.setdefault((r["spec"], r["delay_spec"]), {})[(r["scenario"], r["seed"])] = r
    keys = sorted(next(iter(by.values())))
    print(f"{len(keys)} trials per row (scenarios {args.scenarios} x seeds {args.seeds}), {args.noise} noise, "
          f"{elapsed:.0f} s on {args.jobs} process(es), load {os.getloadavg()[0]:.1f}")
    for m in methods:
        d = delay_for(resolve_method(m))
        print(f"  {m}: delay {d.name!r}: found median {d.quantile(0.5):.2f} s (p90 {d.quantile(0.9):.2f}), "
              f"first identity observation median {d.quantile(0.5, 'first_observation_s'):.2f} s "
              f"(p90 {d.quantile(0.9, 'first_observation_s'):.2f})")
    print(f"\n{'method':<10}{'delay':<9}{' '.join(f'{s:>2}' for s in keys_of)}  {'success (95% CI)':<30}"
          f"{'trials with flicker':<30}first correct median / p90 (n); per scenario median")
    for (m, _dl), res in by.items():
        n = len(keys)
        per = " ".join(f"{sum(res[k]['success'] for k in keys if k[0] == s):>2}" for s in keys_of)
        ok = sum(res[k]["success"] for k in keys)
        fl = sum(res[k]["flicker"] > 0 for k in keys)
        first = [res[k]["first_correct"] for k in keys if res[k]["first_correct"] is not None]
        times = f"{statistics.median(first):.1f} / {_q(first, 0.9):.1f} s ({len(first)})" if first else "-"
        per_t = " ".join(
            f"{statistics.median(v):.1f}" if (v := [res[k]["first_correct"] for k in keys if k[0] == s
                                                    and res[k]["first_correct"] is not None]) else "-"
            for s in keys_of)
        name = res[keys[0]]["delay"]
        print(f"{m:<10}{name:<9}{per}  {format_rate(ok, n):<30}{format_rate(fl, n):<30}{times}; {per_t}")
    for m in methods:
        a, b = by[(m, "none")], by[(m, "method")]
        test = paired_sign_test([b[k]["success"] for k in keys], [a[k]["success"] for k in keys])
        print(f"  {m}: success with vs without the delay: {test.describe('delay', 'none')}")
        shift = [b[k]["first_correct"] - a[k]["first_correct"] for k in keys
                 if a[k]["first_correct"] is not None and b[k]["first_correct"] is not None]
        if shift:
            print(f"  {m}: first correct, with minus without, paired: median {statistics.median(shift):+.1f} s, "
                  f"mean {statistics.fmean(shift):+.2f} s, p10/p90 {_q(shift, 0.1):+.1f} / {_q(shift, 0.9):+.1f} s "
                  f"({len(shift)} trials)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
