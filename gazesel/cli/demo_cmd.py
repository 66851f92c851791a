"""``gazesel demo``: the paper's experiments (IV-E, Tables IX and X) end to end in simulation."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Iterator
from typing import Any

from ._common import CommandError, add_command, format_table

SCENARIO_KEYS = "abcdef"
_CI = "  95% interval"


SUMMARY = "run the paper's six multi-human multi-robot experiments in simulation"
"""``gazesel --help``: the command in one line."""

DESCRIPTION = """\
Run the paper's scenarios a-f (section IV-E) with a simulated camera and gazesel's real tracker,
scoring, fleet transport, selection server and approach controller; compare the paper's method with
gazesel's settings in the same run and print Table IX/X analogues beside the paper's numbers.
With --foxglove the trials play one after another, live in Foxglove (the server's belief and the
true world as two layers); with --record each trial is written to its own MCAP file, which
gazesel replay reads.
"""
"""``gazesel demo --help``: what the command does."""


def register(sub: Any) -> None:
    p = add_command(sub, "demo", SUMMARY, DESCRIPTION)
    p.add_argument("--trials", type=int, default=5, metavar="N",
                   help="trials per scenario and method (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the first trial; trial t uses S + t (default: %(default)s)")
    p.add_argument("--noise", choices=("paper", "measured"), default="paper",
                   help="sensor noise: the paper's measured accuracy, or gazesel's own (docs/accuracy.md)")
    p.add_argument("--transport", choices=("inproc", "zenoh"), default="inproc",
                   help="in-process (default) or real Zenoh sessions on 127.0.0.1")
    p.add_argument("--scenarios", default=SCENARIO_KEYS, metavar="KEYS",
                   help="which scenarios, e.g. 'ad' (default: all of abcdef)")
    p.add_argument("--methods", default="paper,gazesel", metavar="M,M",
                   help="comma-separated methods to compare: paper, gazesel or method files (.json, .toml; "
                        "gazesel.methods.load_method), with distinct names (default: paper,gazesel)")
    p.add_argument("--print-method", action="store_true",
                   help="print the last method of --methods (the one compared with the others; by default "
                        "gazesel's) as one JSON object and exit")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.add_argument("--out", metavar="DIR", help="write a top-down PNG per scenario and a summary plot here")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: 2 or the number of CPUs if fewer; 1 with --transport zenoh, "
                        "--foxglove or --record, which take no other)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--foxglove", metavar="[HOST:]PORT",
                   help="play the trials live, one after another (one job), to Foxglove over WebSocket: the "
                        "server's belief on /gazesel/scene (as gazesel serve --foxglove draws it) and the true "
                        "world on /gazesel/truth/scene (host default 127.0.0.1; port 0: any free port, printed "
                        "on stderr; the 'viz' extra; see docs/visualisation.md)")
    p.add_argument("--speed", type=float, default=None, metavar="X",
                   help="with --foxglove: play at X times wall-clock speed (default 1)")
    p.add_argument("--record", metavar="RUN.mcap",
                   help="record each trial (one job) to RUN-<scenario>-<method>-<seed>.mcap: the server's "
                        "channels, which gazesel replay reads, and with the 'viz' extra both scene layers")
    p.set_defaults(func=run)


def _fmt_time(v: float | None) -> str:
    return "fail" if v is None else f"{v:.1f}s"


def run(args: argparse.Namespace) -> int:
    from ..methods import print_method

    keys, resolved = _checked(args)
    if args.print_method:
        print_method(list(resolved.values())[-1])
        return 0
    methods = list(resolved)
    out_dir = _out_dir(args)
    recordings: list[str] = []
    with _viewer(args, resolved, keys) as viewer:
        results, elapsed = _run_trials(args, resolved, keys, record_first=out_dir is not None, viewer=viewer)
        if viewer is not None:
            recordings = viewer.recordings
    pictures = [] if out_dir is None else _plot(args, results, keys, methods, out_dir)
    summary = _summary(results, keys)
    comparisons = _comparisons(results, keys, methods)
    steady = _comparisons(results, keys, methods, lambda o: o.flicker == 0)
    if args.json:
        from ..sim.plot import PAPER_SUCCESS, PAPER_TIMES

        print(json.dumps({
            "noise": args.noise, "transport": args.transport, "trials": args.trials, "seed": args.seed,
            "elapsed_s": elapsed, "summary": summary,
            "comparisons": [{k: v for k, v in c.items() if k != "line"} for c in comparisons],
            "comparisons_no_flicker": [{k: v for k, v in c.items() if k != "line"} for c in steady],
            "paper": {"success": {k: PAPER_SUCCESS[k] for k in keys}, "times": {k: PAPER_TIMES[k] for k in keys}},
            "runs": [o.to_dict() for m in methods for k in keys for o in results[m][k]],
            "pictures": pictures,
            **({"recordings": recordings} if args.record else {}),
        }))
        return 0
    print(f"gazesel demo: scenarios {''.join(keys)} x {args.trials} trial(s), {args.noise} noise, "
          f"{args.transport} transport, {elapsed:.1f} s wall clock")
    print()
    _print_times(results, keys, methods, args.trials)
    _print_success(summary, keys, methods, comparisons)
    _print_quality(summary, methods, steady)
    if pictures:
        print()
        print(f"wrote {len(pictures)} PNG file(s) to {out_dir}")
    if recordings:
        print()
        print(f"recorded {len(recordings)} trial(s), one MCAP file each (gazesel replay FILE; Foxglove opens them):")
        for path in recordings:
            print(f"  {path}")
    return 0


@contextlib.contextmanager
def _viewer(args: argparse.Namespace, resolved: dict[str, Any], keys: list[str]) -> Iterator[Any]:
    """The :class:`~gazesel.cli.demo_view.DemoViewer` of ``--foxglove`` / ``--record`` (its live
    viewer open, stopped on the way out), or ``None`` without either; every option checked first."""
    speed = args.speed
    if speed is not None and args.foxglove is None:
        raise CommandError("--speed: needs --foxglove (without a viewer the demo runs as fast as it can)")
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise CommandError(f"--speed: expected a positive finite factor of wall-clock time, got {speed}")
    if args.foxglove is None and not args.record:
        yield None
        return
    flag = "--foxglove" if args.foxglove is not None else "--record"
    if args.jobs is not None and args.jobs != 1:
        raise CommandError(f"--jobs: {flag} plays the trials one after another in this process (one job), "
                           f"got {args.jobs}")
    from .demo_view import DemoViewer, interrupted_by_sigterm, trial_path
    from .serve_cmd import foxglove_sink, open_foxglove, viz_module

    if args.record:
        paths = [trial_path(args.record, k, m, args.seed + t)
                 for k in keys for t in range(args.trials) for m in resolved]
        dup = next((p for i, p in enumerate(paths) if p in paths[:i]), None)
        if dup is not None:
            raise CommandError(f"--record: two methods' names give the same file name, {dup}; rename one")
    live = foxglove_sink(args)
    fox = viz_module("--foxglove" if live is not None else None)
    try:
        open_foxglove(live, "demo")
        with interrupted_by_sigterm():
            yield DemoViewer(fox, live, args.record, speed or 1.0)
    finally:
        if live is not None:
            live.close()


def _checked(args: argparse.Namespace) -> tuple[list[str], dict[str, Any]]:
    """The scenario letters and the methods by name, each checked (exit 2 on bad input)."""
    from ..methods import resolve_method

    if args.trials < 1 or args.trials > 1000:
        raise CommandError(f"--trials: expected a number of trials in [1, 1000], got {args.trials}")
    if args.seed < 0:
        raise CommandError(f"--seed: expected an integer >= 0, got {args.seed}")
    keys = [k for k in args.scenarios]
    bad = [k for k in keys if k not in SCENARIO_KEYS]
    if not keys or bad or len(set(keys)) != len(keys):
        raise CommandError(f"--scenarios: expected distinct letters of {SCENARIO_KEYS!r}, got {args.scenarios!r}")
    specs_m = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not specs_m:
        raise CommandError(f"--methods: expected paper, gazesel or method files, comma-separated, got {args.methods!r}")
    resolved: dict[str, Any] = {}
    for spec in specs_m:
        try:
            chosen = resolve_method(spec)
        except (ValueError, OSError) as exc:
            raise CommandError(f"--methods: {exc}") from None
        if chosen.name in resolved:
            raise CommandError(f"--methods: expected methods with distinct names, got {chosen.name!r} twice")
        resolved[chosen.name] = chosen
    return keys, resolved


def _out_dir(args: argparse.Namespace) -> str | None:
    """``--out`` made and checked (matplotlib installed), or ``None`` without it."""
    out_dir = None
    if args.out:
        out_dir = os.path.abspath(args.out)
        try:
            os.makedirs(out_dir, exist_ok=True)
        except OSError as exc:
            raise CommandError(f"--out: cannot create {args.out}: {exc.strerror or exc}", 1) from None
        try:
            import matplotlib  # noqa: F401  imported only to check that the sim extra is installed
        except ImportError:
            raise CommandError("--out: plots need matplotlib: pip install 'gazesel[sim]'", 1) from None

    return out_dir


def _run_trials(args: argparse.Namespace, resolved: dict[str, Any], keys: list[str],
                record_first: bool, viewer: Any = None) -> tuple[dict[str, dict[str, list[Any]]], float]:
    """Every (method, scenario, trial), in one process or a pool (``viewer``: in this process, one
    after another, drawn and recorded by it); the outcomes by method and scenario in trial order,
    and the wall-clock seconds taken."""
    methods = list(resolved)
    jobs_n = args.jobs if args.jobs is not None else (1 if args.transport == "zenoh" else min(2, os.cpu_count() or 1))
    if viewer is not None:
        jobs_n = 1
    if jobs_n < 1 or jobs_n > 64:
        raise CommandError(f"--jobs: expected a number of processes in [1, 64], got {jobs_n}")
    jobs = [(m, k, t) for k in keys for t in range(args.trials) for m in methods]
    results: dict[str, dict[str, list[Any]]] = {m: {k: [] for k in keys} for m in methods}
    started = time.perf_counter()
    bar = None
    if not args.no_progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=len(jobs), desc="gazesel demo", unit="run", file=sys.stderr, leave=False)
        except ImportError:  # pragma: no cover - tqdm is in the vision extra
            bar = None
    specs = [(resolved[m], k, args.seed + t, args.noise, args.transport, record_first and t == 0)
             for m, k, t in jobs]
    try:
        if viewer is not None:
            from ..sim import paper_scenarios

            scenarios = paper_scenarios()
            done = (viewer.run(spec, scenarios, len(specs)) for spec in specs)
        else:
            done = (_one(spec) for spec in specs)
        if jobs_n == 1:
            for (spec_m, k, *_), o in zip(specs, done, strict=True):
                results[spec_m.name][k].append(o)
                if bar is not None:
                    bar.update(1)
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            # spawn, not fork: forking a process that holds threads (Zenoh, BLAS) can deadlock
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs_n, mp_context=ctx) as pool:
                futures = [pool.submit(_one, spec) for spec in specs]
                outs = []
                for f in futures:  # in submission order: results do not depend on the workers
                    outs.append(f.result())
                    if bar is not None:
                        bar.update(1)
            for (spec_m, k, *_), o in zip(specs, outs, strict=True):
                results[spec_m.name][k].append(o)
    except ImportError as exc:
        raise CommandError(str(exc), 1) from None
    except (TimeoutError, ConnectionError) as exc:
        raise CommandError(f"--transport {args.transport}: {exc}", 1) from None
    finally:
        if bar is not None:
            bar.close()
    return results, time.perf_counter() - started


def _plot(args: argparse.Namespace, results: dict[str, dict[str, list[Any]]], keys: list[str], methods: list[str],
          out_dir: str) -> list[str]:
    """The first trial of each scenario and method, and the summary, as PNG files; their paths."""
    from ..sim import paper_scenarios
    from ..sim.plot import plot_run, plot_summary

    scenarios = paper_scenarios()
    pictures: list[str] = []
    for k in keys:
        for m in methods:
            o = results[m][k][0]
            p = os.path.join(out_dir, f"scenario_{k}_{m}.png")
            plot_run(scenarios[k], o, p)
            pictures.append(p)
    p = os.path.join(out_dir, "summary.png")
    plot_summary(results, p, noise=args.noise)
    pictures.append(p)
    return pictures


def _print_times(results: dict[str, dict[str, list[Any]]], keys: list[str], methods: list[str], n: int) -> None:
    from ..sim.plot import PAPER_TIMES

    print("Table IX analogue: time to approach per trial (simulated seconds; the paper's in wall-clock seconds)")
    header = ["exp.", "method"] + [str(i + 1) for i in range(max(n, 5))]
    rows = []
    for k in keys:
        rows.append([k, "paper (real robots)"] + ["fail" if v is None else f"{v}s" for v in PAPER_TIMES[k]]
                    + [""] * (max(n, 5) - 5))
        for m in methods:
            rows.append(["", f"{m} (sim)"] + [_fmt_time(o.time_to_approach) for o in results[m][k]]
                        + [""] * (max(n, 5) - n))
    print(format_table(header, rows, align_right_from=2))
    print()


def _print_success(summary: dict[str, Any], keys: list[str], methods: list[str],
                   comparisons: list[dict[str, Any]]) -> None:
    from ..sim.plot import PAPER_SUCCESS, PAPER_TIMES
    from ..sim.stats import format_interval

    print("Table X analogue: success rate (95% Wilson interval under each count) and average time to approach "
          "of the successes")
    header = ["", "method"] + list(keys) + ["all"]
    rows = []
    paper_ok = sum(PAPER_SUCCESS[k] for k in keys)
    rows.append(["success", "paper (real robots)"] + [f"{PAPER_SUCCESS[k]}/5" for k in keys]
                + [f"{paper_ok}/{5 * len(keys)}"])
    rows.append(["", _CI] + [format_interval(PAPER_SUCCESS[k], 5) for k in keys]
                + [format_interval(paper_ok, 5 * len(keys))])
    for field, label in (("successes", ""), ("strict_successes", "strict *")):
        for mi, m in enumerate(methods):
            s = summary[m]
            per = s["scenarios"]
            rows.append([label if mi == 0 else "", f"{m} (sim)"] + [f"{per[k][field]}/{per[k]['trials']}" for k in keys]
                        + [f"{s[field]}/{s['trials']}"])
            rows.append(["", _CI] + [format_interval(per[k][field], per[k]["trials"]) for k in keys]
                        + [format_interval(s[field], s["trials"])])
    rows.append(["avg time", "paper (real robots)"] + [
        f"{sum(v for v in PAPER_TIMES[k] if v) / sum(1 for v in PAPER_TIMES[k] if v):.0f}s" for k in keys] + [""])
    for m in methods:
        s = summary[m]
        times = [s["scenarios"][k]["mean_time_to_approach"] for k in keys]
        rows.append(["", f"{m} (sim)"] + [_fmt_time(t) if t is not None else "-" for t in times] + [""])
    print(format_table(header, rows, align_right_from=2))
    print("* strict: also every robot nobody looks at ended within 0.25 m of its start")
    if comparisons:
        print("paired trials (the same scenario and seed, so the same noise), exact sign test on those "
              "that one method alone succeeded in:")
        for c in comparisons:
            print(f"  {c['a']} vs {c['b']}: {c['line']}")
    print()


def _print_quality(summary: dict[str, Any], methods: list[str], steady: list[dict[str, Any]]) -> None:
    print("Selection quality (server side): first correct selection after the start of gazing, and changes after it")
    header = ["method", "first correct: median", "max", "never", "flicker: trials with any", "total changes"]
    rows = []
    for m in methods:
        s = summary[m]
        rows.append([m, _fmt_time(s["first_correct_median"]) if s["first_correct_median"] is not None else "-",
                     _fmt_time(s["first_correct_max"]) if s["first_correct_max"] is not None else "-",
                     str(s["never_correct"]), f"{s['trials_with_flicker']}/{s['trials']}", str(s["flicker_total"])])
    print(format_table(header, rows, align_right_from=1))
    if steady:
        print("paired trials, exact sign test on those that one method alone went through without flicker:")
        for c in steady:
            print(f"  no flicker, {c['a']} vs {c['b']}: {c['line']}")


def _one(spec: tuple[Any, str, int, str, str, bool]) -> Any:
    """One trial (runs in a worker process with ``--jobs`` > 1)."""
    from ..sim import paper_scenarios
    from ..sim import run as run_sim

    method, key, seed, noise, transport, record = spec
    return run_sim(paper_scenarios()[key], seed=seed, noise=noise, method=method, transport=transport, record=record)


def _median(v: list[float]) -> float | None:
    if not v:
        return None
    s = sorted(v)
    mid = len(s) // 2
    return s[mid] if len(s) % 2 else 0.5 * (s[mid - 1] + s[mid])


def _summary(results: dict[str, dict[str, list[Any]]], keys: list[str]) -> dict[str, Any]:
    from ..sim.stats import wilson_interval

    out: dict[str, Any] = {}
    for m, per in results.items():
        allo = [o for k in keys for o in per[k]]
        firsts = [o.time_to_first_correct for o in allo if o.time_to_first_correct is not None]
        scen = {}
        for k in keys:
            times = [o.time_to_approach for o in per[k] if o.time_to_approach is not None]
            scen[k] = {
                "successes": sum(o.success for o in per[k]),
                "strict_successes": sum(o.strict_success for o in per[k]),
                "trials": len(per[k]),
                "success_interval": list(wilson_interval(sum(o.success for o in per[k]), len(per[k]))),
                "mean_time_to_approach": (sum(times) / len(times)) if times else None,
                "times_to_approach": [o.time_to_approach for o in per[k]],
            }
        out[m] = {
            "successes": sum(o.success for o in allo),
            "strict_successes": sum(o.strict_success for o in allo),
            "trials": len(allo),
            "success_interval": list(wilson_interval(sum(o.success for o in allo), len(allo))),
            "strict_interval": list(wilson_interval(sum(o.strict_success for o in allo), len(allo))),
            "first_correct_median": _median(firsts),
            "first_correct_max": max(firsts) if firsts else None,
            "never_correct": sum(o.time_to_first_correct is None for o in allo),
            "trials_with_flicker": sum(o.flicker > 0 for o in allo),
            "flicker_total": sum(o.flicker for o in allo),
            "scenarios": scen,
        }
    return out


def _comparisons(results: dict[str, dict[str, list[Any]]], keys: list[str], methods: list[str],
                 measure: Any = None) -> list[dict[str, Any]]:
    """The exact sign test of every later method against every earlier one, on paired trials,
    of ``measure`` (a function of an outcome; default its ``success``).

    Trial ``t`` of scenario ``k`` ran every method with the same seed, hence the same noise
    (``gazesel.sim.streams``), so the outcomes pair up; only the trials where one method
    succeeded and the other failed count.
    """
    from ..sim.stats import paired_sign_test

    out = []
    for i, b in enumerate(methods):
        for a in methods[i + 1:]:
            good = measure or (lambda o: o.success)
            pairs = [(bool(good(oa)), bool(good(ob)))
                     for k in keys for oa, ob in zip(results[a][k], results[b][k], strict=True)]
            test = paired_sign_test([x for x, _ in pairs], [y for _, y in pairs])
            out.append({"a": a, "b": b, **test.to_dict(), "line": test.describe(a, b)})
    return out


if __name__ == "__main__":  # pragma: no cover
    from . import main

    sys.exit(main(["demo"] + sys.argv[1:]))
