"""Benchmark of gazesel's assignment solver against its peers, side by side in one run.

    .venv/bin/python benchmarks/assign.py                  # peers from benchmarks/.peers/
    .venv/bin/python benchmarks/assign.py --install-peers  # first time: pip-install them there
    .venv/bin/python benchmarks/assign.py --quick          # fewer rounds, no n = 2000
    .venv/bin/python benchmarks/assign.py --kinds uniform,int --sizes 1000,2000   # a subset

Peers: scipy ``linear_sum_assignment``, ``lapjv`` (as called by default, and with
``force_doubles=True``: by default lapjv 1.3.29 rounds float64 costs to float32 and solves
that problem), ``lap``, ``lapx`` and ``munkres`` 3. Every peer is installed into its own
folder ``benchmarks/.peers/<name>`` (git-ignored). ``lap`` and ``lapx`` both install a
module named ``lap``, so the solvers run in two processes: group A = gazesel, scipy, lapjv,
lapx, munkres; group B = gazesel, lap. Each folder is added to ``sys.path`` after the
environment's own packages, so every process uses the same numpy.

Each size has several instances (different seeds). Within a process the solvers are
interleaved: round after round, for every instance, every solver is timed once on it (one
call, or a block of calls lasting >= ~2 ms for fast cases), the order rotating each round,
so that the load of a shared machine falls on all of them alike. A sample is the CPU time
of the process per call (time lost to other processes is not counted; the wall clock is
kept too); each cell gives the mean and the p99 over all samples of all instances and rounds,
the median beside them, and the ratio columns compare gazesel with lapjv (and with the best
peer) measured in the same process. Every solver gets the same matrices and each result is
checked against scipy's optimal total before it is timed. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import timeit
from pathlib import Path
from typing import Any, Callable

import numpy as np

HERE = Path(__file__).resolve().parent
PEERS_DIR = HERE / ".peers"
PEER_PACKAGES = {"lapjv": "lapjv==1.3.29", "lap": "lap", "lapx": "lapx", "munkres": "munkres>=3"}
SIZES = (3, 10, 100, 1000, 2000)
KINDS = ("uniform", "int", "rect")  # uniform floats n x n, integers 0..100 n x n, uniform n x 2n
BATCH = ((10_000, 3), (10_000, 10))
SPARSE = (10_000, 10_000, 3)  # robots, people, admissible pairs per person

# ------------------------------------------------------------------------------------------
# Problems (identical in every worker)


def dense_problem(kind: str, n: int, instance: int = 0) -> np.ndarray:
    rng = np.random.default_rng([1000 * n + KINDS.index(kind), instance])
    if kind == "uniform":
        return rng.random((n, n))
    if kind == "int":
        return rng.integers(0, 101, (n, n)).astype(np.float64)
    return rng.random((n, 2 * n))


def batch_problem(b: int, n: int, instance: int = 0) -> np.ndarray:
    return np.random.default_rng([7 + n, instance]).random((b, n, n))


def sparse_problem(n_robots: int, n_people: int, per_person: int):
    """Scores of a fleet: each person has about ``per_person`` admissible robots.

    The robots are drawn uniformly (1 + Poisson(per_person - 1) of them per person), the
    worst case for splitting into components: the graph has a giant component.
    Scores are uniform in [60, 100]. Returns (rows=robot, cols=person, scores), no
    repeated pair.
    """
    rng = np.random.default_rng(2026)
    k = rng.poisson(per_person - 1, n_people) + 1
    people = np.repeat(np.arange(n_people), k)
    robots = rng.integers(0, n_robots, people.size)
    key = np.unique(robots.astype(np.int64) * n_people + people)
    rows, cols = key // n_people, key % n_people
    scores = rng.uniform(60.0, 100.0, rows.size)
    return rows, cols, scores


# ------------------------------------------------------------------------------------------
# Solvers: name -> {"single": f(cost) -> (rows, cols), "batch": ..., "sparse": ...}


def _pairs_from_x(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x)[:n]
    ok = x >= 0
    return np.flatnonzero(ok), x[ok]


def load_solvers(name: str) -> dict[str, Callable[..., Any]]:
    if name == "gazesel":
        import gazesel.assign as ga

        assert ga.BACKEND == "native", f"gazesel backend is {ga.BACKEND}, not native"
        select_sparse = getattr(ga, "select_sparse", None)
        return {
            "single": ga.linear_sum_assignment,
            "batch": ga.linear_sum_assignment_batch,
            "sparse": None if select_sparse is None else (
                lambda r, c, s, shape: select_sparse(r, c, s, shape=shape, threshold=60.0)),
        }
    if name == "gazesel-scipy":  # the fallback backend's selection, for the sparse case
        from gazesel.assign import load_backend, max_weight_matching

        fallback = load_backend("scipy")

        def sparse_fallback(r, c, s, shape):
            e = max_weight_matching(shape[0], shape[1], r, c, s, backend=fallback)
            return r[e], c[e]

        return {"sparse": sparse_fallback}
    if name == "scipy":
        from scipy.optimize import linear_sum_assignment
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import min_weight_full_bipartite_matching

        def sparse(r, c, s, shape):
            # the same max-weight matching: a private "unmatched" column per robot
            n_r, n_h = shape
            rr = np.concatenate([r, np.arange(n_r)])
            cc = np.concatenate([c, n_h + np.arange(n_r)])
            ww = np.concatenate([101.0 - s, np.full(n_r, 101.0)])
            return min_weight_full_bipartite_matching(csr_matrix((ww, (rr, cc)), shape=(n_r, n_h + n_r)))

        return {
            "single": linear_sum_assignment,
            "batch": lambda st: [linear_sum_assignment(c) for c in st],
            "sparse": sparse,
        }
    if name == "lapjv":
        from lapjv import lapjv

        def single(c):
            if c.shape[0] != c.shape[1]:
                raise NotImplementedError("square matrices only")
            x, _, _ = lapjv(c)
            return np.arange(c.shape[0]), x

        return {"single": single, "batch": lambda st: [single(c) for c in st]}
    if name == "lapjv-f64":  # lapjv solving the float64 problem itself
        from lapjv import lapjv

        def single64(c):
            if c.shape[0] != c.shape[1]:
                raise NotImplementedError("square matrices only")
            x, _, _ = lapjv(c, force_doubles=True)
            return np.arange(c.shape[0]), x

        return {"single": single64}
    if name == "lap":
        import lap

        def single(c):
            _, x, _ = lap.lapjv(c, extend_cost=c.shape[0] != c.shape[1])
            return _pairs_from_x(x, c.shape[0])

        return {"single": single, "batch": lambda st: [single(c) for c in st]}
    if name == "lapx":
        import lap

        def single(c):
            return lap.lapjvx(c, extend_cost=c.shape[0] != c.shape[1], return_cost=False)

        return {
            "single": single,
            # lapx's own batch solver, on one thread (gazesel's batch uses one)
            "batch": lambda st: lap.lapjvx_batch(st, return_cost=False, n_threads=1),
        }
    if name == "munkres":
        import munkres

        return {
            "single": munkres.linear_sum_assignment,
            "batch": lambda st: munkres.solve_batch(st),
            "sparse": None,
        }
    raise ValueError(name)




# ------------------------------------------------------------------------------------------
# Timing


def block_time(f: Callable[[], Any], number: int) -> tuple[float, float]:
    """(CPU, wall) seconds per call of one block of ``number`` calls."""
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(number):
        f()
    return (time.process_time() - c0) / number, (time.perf_counter() - w0) / number


def summary(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples, dtype=float)
    return {"mean": float(a.mean()), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
            "median": float(np.median(a)), "n": int(a.size)}


def interleaved(calls: list[dict[str, Callable[[], Any]]], rounds: int) -> dict[str, dict[str, Any]]:
    """Time every solver on every instance, in turns.

    ``calls[k][name]`` solves instance k. Each round visits the instances in order and, on
    each, times every solver once (a block of calls of >= ~2 ms; one call for slow cases),
    the solvers' order rotating from round to round. Returns, per solver, the summaries of
    the per-call CPU and wall times over all samples, and the CPU samples themselves.
    """
    names = sorted({name for inst in calls for name in inst}, key=lambda x: (x != "gazesel", x))
    numbers: list[dict[str, int]] = []
    for inst in calls:
        nb = {}
        for name, f in inst.items():
            t0 = time.perf_counter()
            f()  # warm-up, and the size of the block
            once = time.perf_counter() - t0
            nb[name] = max(1, int(2e-3 / max(once, 1e-9)))
        numbers.append(nb)
    cpu: dict[str, list[float]] = {k: [] for k in names}
    wall: dict[str, list[float]] = {k: [] for k in names}
    for r in range(rounds):
        for k, inst in enumerate(calls):
            order = [x for x in names if x in inst]
            shift = (r + k) % max(1, len(order))
            for name in order[shift:] + order[:shift]:
                c, w = block_time(inst[name], numbers[k][name])
                cpu[name].append(c)
                wall[name].append(w)
    return {k: {"cpu": summary(cpu[k]), "wall": summary(wall[k]), "samples": cpu[k]} for k in names if cpu[k]}


GROUPS = {"A": ("gazesel", "gazesel-scipy", "scipy", "lapjv", "lapjv-f64", "lapx", "munkres"), "B": ("gazesel", "lap")}


def plan(n: int, quick: bool) -> tuple[int, int]:
    """(instances, rounds) of a dense case of size n."""
    if n <= 100:
        inst, rounds = 4, 8
    elif n <= 1000:
        inst, rounds = 5, 5
    else:
        inst, rounds = 4, 3
    return (max(2, inst // 2), max(3, rounds // 2)) if quick else (inst, rounds)


def worker(group: str, quick: bool, kinds: tuple[str, ...] = KINDS, sizes: tuple[int, ...] = SIZES,
           extras: bool = True) -> dict[str, Any]:
    from scipy.optimize import linear_sum_assignment as reference

    solvers: dict[str, dict[str, Any]] = {}
    missing: dict[str, str] = {}
    for name in GROUPS[group]:
        try:
            solvers[name] = load_solvers(name)
        except ImportError as exc:
            missing[name] = str(exc)
    out: dict[str, Any] = {"missing": missing, "cases": {}}
    sizes = tuple(n for n in sizes if not (quick and n > 1000))

    for kind in kinds:
        for n in sizes:
            n_inst, rounds = plan(n, quick)
            calls: list[dict[str, Callable[[], Any]]] = []
            notes: dict[str, str] = {}
            for k in range(n_inst):
                c = dense_problem(kind, n, k)
                r0, c0 = reference(c)
                want = float(c[r0, c0].sum())
                inst = {}
                for name, sv in solvers.items():
                    f = sv.get("single")
                    if f is None or name in notes:
                        continue
                    try:
                        r, col = f(c)
                    except NotImplementedError as exc:
                        notes[name] = str(exc)
                        continue
                    got = float(c[r, col].sum())
                    if len(r) != len(r0) or not np.isclose(got, want, rtol=1e-9, atol=1e-9):
                        notes[name] = f"wrong total {got} vs {want} (instance {k})"
                        continue
                    inst[name] = (lambda f=f, c=c: f(c))
                calls.append(inst)
            for inst in calls:  # a solver wrong on one instance is timed on none
                for name in notes:
                    inst.pop(name, None)
            times = interleaved(calls, rounds)
            out["cases"][f"{kind}:{n}"] = {"times": times, "notes": notes, "instances": n_inst, "rounds": rounds}
    if not extras:
        return out
    for b, n in BATCH:
        calls, notes = [], {}
        for k in range(2):
            st = batch_problem(b, n, k)
            ref = np.array([c[reference(c)].sum() for c in st[:200]])
            inst = {}
            for name, sv in solvers.items():
                f = sv.get("batch")
                if f is None or name in notes:
                    continue
                if not np.allclose(_batch_totals(st, f(st))[:200], ref, rtol=1e-9):
                    notes[name] = "wrong totals"
                    continue
                inst[name] = (lambda f=f, st=st: f(st))
            calls.append(inst)
        times = interleaved(calls, 3 if quick else 5)
        for t in times.values():
            for clock in ("cpu", "wall"):
                t[clock] = {k: (v / b if k != "n" else v) for k, v in t[clock].items()}
            t["samples"] = [x / b for x in t["samples"]]
        out["cases"][f"batch:{n}"] = {"times": times, "notes": notes, "instances": 2, "rounds": 3 if quick else 5}
    rows, cols, scores = sparse_problem(*SPARSE)
    shape = SPARSE[:2]
    calls1, totals = {}, {}
    for name, sv in solvers.items():
        f = sv.get("sparse")
        if f is None:
            continue
        totals[name] = _sparse_total(f(rows, cols, scores, shape), rows, cols, scores, shape)
        calls1[name] = (lambda f=f: f(rows, cols, scores, shape))
    times = interleaved([calls1], 5 if quick else 9)
    for name in times:
        times[name]["total"] = totals[name]
    out["cases"]["sparse"] = {"times": times, "notes": {}, "edges": int(rows.size)}
    return out


def _batch_totals(st: np.ndarray, res: Any) -> np.ndarray:
    if isinstance(res, tuple) and len(res) == 2 and isinstance(res[0], np.ndarray) and res[0].ndim == 2:
        r, c = res
        return np.take_along_axis(st.reshape(len(st), -1), r * st.shape[2] + c, axis=1).sum(axis=1)
    if hasattr(res, "col_ind"):  # munkres BatchResult: col_ind (B, n), rows 0..n-1
        c = np.asarray(res.col_ind)
        r = np.broadcast_to(np.arange(c.shape[1]), c.shape)
        return np.take_along_axis(st.reshape(len(st), -1), r * st.shape[2] + c, axis=1).sum(axis=1)
    if isinstance(res, tuple) and len(res) == 2:  # lists of arrays
        return np.array([st[i][np.asarray(r), np.asarray(c)].sum() for i, (r, c) in enumerate(zip(*res))])
    return np.array([st[i][r, c].sum() for i, (r, c) in enumerate(res)])


def _sparse_total(res: Any, rows, cols, scores, shape) -> float:
    lookup = {(int(r), int(c)): float(s) for r, c, s in zip(rows, cols, scores)}
    if hasattr(res, "pairs"):
        return float(sum(p.score for p in res.pairs))
    r, c = res
    return float(sum(lookup.get((int(a), int(b)), 0.0) for a, b in zip(r, c)))


# ------------------------------------------------------------------------------------------
# Driver


def install_peers() -> None:
    PEERS_DIR.mkdir(exist_ok=True)
    for name, spec in PEER_PACKAGES.items():
        target = PEERS_DIR / name
        print(f"installing {spec} into {target}", flush=True)
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--upgrade", "--target", str(target), spec],
                       check=True)


def run_worker(group: str, quick: bool, kinds: tuple[str, ...], sizes: tuple[int, ...], extras: bool) -> dict[str, Any]:
    env = dict(os.environ)
    env.pop("GAZESEL_ASSIGN_BACKEND", None)
    env["OPENBLAS_NUM_THREADS"] = env["OMP_NUM_THREADS"] = "1"  # no idle BLAS threads in the CPU time
    folders = [str(PEERS_DIR / n) for n in GROUPS[group] if (PEERS_DIR / n).is_dir()]
    code = (
        "import sys, json; sys.path.extend(sys.argv[5:]); sys.path.insert(0, sys.argv[1]);"
        "import assign as b; a = json.loads(sys.argv[4]);"
        "print(json.dumps(b.worker(sys.argv[2], sys.argv[3] == '1', tuple(a['kinds']), tuple(a['sizes']), a['extras'])))"
    )
    spec = json.dumps({"kinds": list(kinds), "sizes": list(sizes), "extras": extras})
    proc = subprocess.run([sys.executable, "-c", code, str(HERE), group, "1" if quick else "0", spec, *folders],
                          capture_output=True, text=True, env=env, cwd=str(HERE.parent))
    if proc.returncode != 0:
        raise RuntimeError(f"group {group} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def fmt(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    if seconds < 1e-6:
        return f"{seconds * 1e9:.0f} ns"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.2f} µs"
    if seconds < 1:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def machine() -> str:
    model = platform.processor() or "?"
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}, load average {load:.2f} at start"


PEER_ORDER = ("lapjv", "lapjv-f64", "scipy", "lap", "lapx", "munkres")


def cell(t: dict[str, float] | None) -> str:
    if not t:
        return "-"
    return f"{fmt(t['mean'])} / {fmt(t['p99'])} ({fmt(t['median'])})"


def print_table(groups: dict[str, dict[str, Any]], clock: str) -> None:
    keys = [f"{k}:{n}" for k in KINDS for n in SIZES] + [f"batch:{n}" for _, n in BATCH]
    labels = {f"{k}:{n}": f"{k} {n}x{2 * n if k == 'rect' else n}" for k in KINDS for n in SIZES}
    labels.update({f"batch:{n}": f"batch {b} x {n}x{n}, per problem" for b, n in BATCH})
    head = ["case", "samples", "gazesel", *PEER_ORDER, "÷ lapjv: mean, p99", "÷ best peer (mean)"]
    rows = []
    for key in keys:
        per = {g: res["cases"].get(key, {}).get("times", {}) for g, res in groups.items()}
        if not any(per.values()):
            continue
        gz = per.get("A", {}).get("gazesel") or per.get("B", {}).get("gazesel")
        case = groups.get("A", groups.get("B", {}))["cases"].get(key, {})
        samples = f"{case.get('instances', '?')} x {case.get('rounds', '?')}"
        cells = [cell(gz[clock]) if gz else "-"]
        ratios = []
        vs_lapjv = "-"
        for peer in PEER_ORDER:
            g = "B" if peer == "lap" else "A"
            t = per.get(g, {}).get(peer)
            mine = per.get(g, {}).get("gazesel")
            c = cell(t[clock]) if t else "-"
            if t and mine and g == "B":  # gazesel as measured next to it, in its process
                c += f" (gazesel {fmt(mine[clock]['mean'])})"
            cells.append(c)
            if t and mine:
                ratios.append(mine[clock]["mean"] / t[clock]["mean"])  # both measured in the same process
                if peer == "lapjv":
                    vs_lapjv = f"{mine[clock]['mean'] / t[clock]['mean']:.2f}, {mine[clock]['p99'] / t[clock]['p99']:.2f}"
        rows.append([labels[key], samples, *cells, vs_lapjv, f"{max(ratios):.2f}" if ratios else "-"])
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(head, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print("| " + " | ".join(str(c).ljust(w) for c, w in zip(r, widths)) + " |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--install-peers", action="store_true", help="pip-install the peers into benchmarks/.peers/")
    ap.add_argument("--quick", action="store_true", help="fewer instances and rounds, no n = 2000")
    ap.add_argument("--kinds", default=",".join(KINDS), help=f"dense cases to run (default {','.join(KINDS)})")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="dense sizes n to run (default all)")
    ap.add_argument("--dense-only", action="store_true", help="skip the batch and sparse cases and group B (lap)")
    ap.add_argument("--json", type=Path, default=None, help="also write the raw results here")
    ap.add_argument("--load", type=Path, default=None, help="print the tables of a saved --json file, run nothing")
    args = ap.parse_args(argv)
    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        ap.error(f"--kinds: expected names from {','.join(KINDS)}, got {','.join(bad)}")
    try:
        sizes = tuple(int(x) for x in args.sizes.split(",") if x.strip())
    except ValueError:
        ap.error(f"--sizes: expected comma-separated integers, got {args.sizes!r}")
    if not sizes or any(n < 1 for n in sizes):
        ap.error(f"--sizes: expected positive integers, got {args.sizes!r}")
    if args.load:
        saved = json.loads(args.load.read_text())
        print(f"machine: {saved['machine']}")
        groups = saved["groups"]
    else:
        if args.install_peers:
            install_peers()
        where = machine()
        print(f"machine: {where}")
        groups = {}
        for g in GROUPS:
            if args.dense_only and g == "B":
                continue
            print(f"running group {g}: {', '.join(GROUPS[g])} ...", file=sys.stderr, flush=True)
            groups[g] = run_worker(g, args.quick, kinds, sizes, not args.dense_only)
        end = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"load average at the end: {end:.2f}")
        if args.json:
            args.json.write_text(json.dumps({"machine": where, "groups": groups}, indent=1))
    for g in groups:
        for name, why in groups[g]["missing"].items():
            print(f"note: {name} not available ({why})")
    for clock, title in (("cpu", "CPU time of the process per call: mean / p99 (median), interleaved rounds"),
                         ("wall", "wall clock per call: mean / p99 (median), interleaved rounds")):
        print()
        print(f"{title}:")
        print_table(groups, clock)
    print()
    print("samples = instances x rounds; a sample of a fast case is the mean of a block of calls (>= 2 ms),")
    print("so its p99 is over blocks. lapjv: lapjv(c) as called by default (float64 rounded to float32);")
    print("lapjv-f64: lapjv(c, force_doubles=True).")
    sp = groups["A"]["cases"].get("sparse")
    if sp:
        print()
        print(f"sparse selection, {SPARSE[0]} robots x {SPARSE[1]} people, {sp['edges']} admissible pairs "
              f"(about {SPARSE[2]} per person, robots drawn uniformly):")
        for name, t in sp["times"].items():
            print(f"  {name:14s} CPU {cell(t['cpu']):>34s}   wall {cell(t['wall']):>34s}   "
                  f"total score {t['total']:.4f}")
    for g, res in groups.items():
        for key, case in res["cases"].items():
            for name, why in case.get("notes", {}).items():
                if g == "A" or name != "gazesel":
                    print(f"note: {name} {key}: {why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
