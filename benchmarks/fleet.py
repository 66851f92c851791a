"""Fleet benchmark: report -> selection latency over Zenoh on loopback, and the server's compute.

    .venv/bin/python benchmarks/fleet.py            # about 80 s
    .venv/bin/python benchmarks/fleet.py --quick    # about 35 s

Latency: the server runs in its own process (``ServerNode`` on a Zenoh peer session listening
on 127.0.0.1), the probe robots in this process and the other robots in a load process,
each process on one Zenoh client session, each robot sending a full ``robots x identities``
score matrix (or, in the last row, only the 5 identities it tracks) at ``--rate`` Hz, phases
spread evenly over the period.
*Probe* robots (all of them with 3 robots, 10 of 100) toggle their own row on every report
between "identity p looks at me (95)" and "nobody does (0)" - rows only they report - so each
probe report changes the selection; the latency is from just before the probe builds and sends
its report to the arrival (time-stamped in the Zenoh callback) of the selection message that
shows the change. The in-process transport, with the same server code and no network, is
the peer row. Compute: the server's aggregation + selection per update, measured in process
for the incremental sums (default), an exact rebuild per update, and a from-scratch
reference (``combine_reports`` + ``aggregate`` + ``select``). Medians and p99 over the run;
the machine is shared and noisy, so compare rows of one run.

The 100 x 100 x 30 Hz row runs unpinned and with the server process on CPU 0 and the robots'
processes on CPU 1 (``--pin``: the stand-in for robots that are other machines), side by
side. Statistics are of the steady state: samples sent in the first second (robots joining)
are counted apart, and the load robots go on after the probes' last report so that no
sample sees 90 robots leave at once. ``GAZESEL_BENCH_TRACE=FILE`` makes the server process
write its GC pauses, computations, steps and idle sleeps (perf_counter seconds; the run's
``t_start`` in the printed JSON is on the same clock). The background robots' matrices are
constant unless ``--vary`` (and in the full run's last row): then every report's tracked
scores carry fresh noise, so no two reports of a robot are alike (the selection stays).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gazesel.assign import select  # noqa: E402
from gazesel.fleet.messages import ScoreReport, _trusted, decode_selection, encode_report  # noqa: E402
from gazesel.fleet.report_files import JsonReport, combine_reports  # noqa: E402
from gazesel.scoring import aggregate  # noqa: E402
from gazesel.fleet.server import SelectionServer  # noqa: E402
from gazesel.fleet.nodes import ReportGate, ServerNode

FLEET = "bench"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scenario(n: int, probes: int):
    """Names, the background matrix (probe rows not tracked) and each probe's two matrices."""
    robots = tuple(f"r{i:03d}" for i in range(n))
    ids = tuple(f"h{j:03d}" for j in range(n))
    base = np.full((n, n), 10.0)
    np.fill_diagonal(base, 80.0)
    background = base.copy()
    background[:probes] = -1.0  # only a probe reports its own row
    probe_mats = {}
    for p in range(probes):
        on, off = background.copy(), background.copy()
        on[p] = 10.0
        on[p, p] = 95.0
        off[p] = 10.0
        off[p, p] = 0.0
        probe_mats[p] = (on, off)
    return robots, ids, background, probe_mats


def columns(i: int, n: int, tracked: int | None) -> list[int]:
    """The identities robot ``i`` reports: all, or the ``tracked`` ones around its own."""
    return list(range(n)) if tracked is None else sorted({(i + d) % n for d in range(tracked)})


def cpu_seconds() -> tuple[float, float]:
    """``(this thread, whole process)`` CPU time in seconds (user + system)."""
    return time.thread_time(), time.process_time()


def pin(cpus: set[int] | None) -> None:
    """Run this process (and the threads it starts from now on) on ``cpus``; ``None``: leave it."""
    if cpus is not None:
        os.sched_setaffinity(0, cpus)


def parse_cpus(text: str | None) -> set[int] | None:
    return None if not text else {int(c) for c in text.split(",")}


def pct(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


# ---------------------------------------------------------------------------- server process


def role_server(port: int, cpus: set[int] | None = None) -> None:
    from gazesel.fleet.transport import ZenohConfig, ZenohTransport

    pin(cpus)  # before Zenoh starts its threads: they inherit it

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    srv = SelectionServer(FLEET, liveliness=True, max_age=float("inf"))
    transport = ZenohTransport(ZenohConfig.for_server(f"tcp/127.0.0.1:{port}"))
    transport.open()
    ep = transport.server(FLEET)
    node = ServerNode(srv, ep)
    node.open()
    admit = collections.deque(maxlen=100_000)
    receive = node.gate.receive

    def timed_receive(*a, **kw):
        t = time.perf_counter()
        try:
            return receive(*a, **kw)
        finally:
            admit.append(time.perf_counter() - t)

    node.gate.receive = timed_receive  # type: ignore[method-assign]
    trace = os.environ.get("GAZESEL_BENCH_TRACE")
    events: list = []
    if trace:
        import gc

        gc_t0 = {}

        def on_gc(phase, info):
            if phase == "start":
                gc_t0["t"] = time.perf_counter()
            else:
                events.append(("gc", gc_t0.get("t", 0.0), time.perf_counter() - gc_t0.get("t", 0.0), info["generation"]))

        gc.callbacks.append(on_gc)
        recompute = srv._recompute

        def timed_recompute(*a, **kw):
            t = time.perf_counter()
            try:
                return recompute(*a, **kw)
            finally:
                events.append(("compute", t, time.perf_counter() - t, 0))

        srv._recompute = timed_recompute  # type: ignore[method-assign]
        import gazesel.fleet.transport.zenoh_transport as zt

        class _CountingTime:  # the endpoint's idle polls: how often and how long it sleeps
            monotonic = staticmethod(time.monotonic)

            @staticmethod
            def sleep(s: float) -> None:
                t = time.perf_counter()
                time.sleep(s)
                events.append(("sleep", t, time.perf_counter() - t, s))

        zt.time = _CountingTime  # type: ignore[assignment]
    print("ready", flush=True)
    cpu0 = cpu_seconds()
    wall0 = time.perf_counter()
    batches = []
    while not stop.is_set():
        before = srv.counters.received
        t = time.perf_counter()
        node.step(0.05)
        if srv.counters.received > before:
            batches.append(srv.counters.received - before)
            if trace:
                events.append(("step", t, time.perf_counter() - t, srv.counters.received - before))
    if trace:
        Path(trace).write_text(json.dumps(events))
    cpu_main, cpu_all = cpu_seconds()
    wall = time.perf_counter() - wall0
    transport.close()
    c = srv.counters
    times = np.array(c.compute_recent_s) * 1e3
    print(json.dumps({
        "cpu_main_s": cpu_main - cpu0[0], "cpu_total_s": cpu_all - cpu0[1], "wall_s": wall,
        **c.as_dict(), "compute_p99_ms": pct(times, 99), "queue_dropped": ep._inbox.dropped,
        "reports_per_computation": float(np.mean(batches)) if batches else 0.0,
        "admit_median_ms": pct(np.array(admit) * 1e3, 50), "admit_p99_ms": pct(np.array(admit) * 1e3, 99),
    }), flush=True)


# ---------------------------------------------------------------------------- robots over Zenoh


def role_load(port: int, n: int, rate: float, seconds: float, tracked: int | None = None,
              cpus: set[int] | None = None, vary: bool = False) -> None:
    """The background robots (all but the probes) in their own process, like other machines.

    Their matrices never change, so each robot's report is validated once and every frame
    reuses it with a new ``seq`` and ``stamp`` (``_trusted``: no re-validation) before it
    is encoded and sent: the load process spends its CPU on what the network sees (encoding
    and Zenoh), not on re-checking constants. A real robot validates each report on its own
    machine; the probes, whose reports are timed, do the full construction every time.
    With ``vary`` every frame's tracked scores are the constant ones plus fresh uniform noise
    in [0, 5) (clipped at 100): scores that change with every report, as a real robot's do,
    while the selection stays the same (every background pair stays at or above 80).
    """
    from gazesel.fleet.transport import ZenohConfig, ZenohTransport

    pin(cpus)

    probes = min(n, 10)
    robots, ids, background, _ = scenario(n, probes)
    transport = ZenohTransport(ZenohConfig.for_robot(f"tcp/127.0.0.1:{port}"))
    transport.open(wait=10)
    eps, views = {}, {}
    for i in range(probes, n):
        eps[i] = transport.robot(FLEET, robots[i])
        eps[i].open()
        cols = columns(i, n, tracked)
        views[i] = ScoreReport(FLEET, robots[i], 1, time.time(), robots, tuple(ids[j] for j in cols),
                               background[:, cols], epoch=1)  # validated once
    rng = np.random.default_rng(7)
    print("ready", flush=True)
    t0 = float(sys.stdin.readline())  # the common start, wall clock
    cpu0 = time.process_time()
    seqs = collections.Counter()
    sent = 0
    cpu = None
    k = 0
    while True:
        due = t0 + k * (1.0 / rate) / n
        if due - t0 > seconds + TAIL_S:
            break
        if cpu is None and due - t0 > seconds:
            cpu = time.process_time() - cpu0  # the window the probes measure in
        i = k % n
        k += 1
        if i < probes:
            continue
        wait = due - time.time()
        if wait > 0:
            time.sleep(wait)
        seqs[i] += 1
        v = views[i]
        scores = v.scores
        if vary:  # the tracked cells only: -1 stays "not tracked"
            scores = np.where(scores >= 0.0, np.minimum(scores + rng.uniform(0.0, 5.0, scores.shape), 100.0), scores)
        rep = _trusted(ScoreReport, fleet=FLEET, robot=v.robot, seq=seqs[i], stamp=time.time(), robots=v.robots,
                       identities=v.identities, scores=scores, pose=None, epoch=1, positions=None)
        eps[i].send_report(encode_report(rep))
        sent += due - t0 <= seconds
    transport.close()
    print(json.dumps({"sent": sent, "cpu_s": cpu}), flush=True)


WARMUP_S = 1.0
"""Samples sent in the first second (robots joining, the server indexing their first
reports) are counted apart: the statistics are of the steady state."""

TAIL_S = 1.2
"""The load robots go on this long after the probes' last report (longer than the probes
wait for their last answers), so no sample is taken while 90 robots leave the fleet at
once (their tokens going, the server recomputing): that burst is teardown, not load."""


def run_zenoh(n: int, rate: float, seconds: float, tracked: int | None = None, pinned: bool = False,
              vary: bool = False) -> dict:
    """One latency run. ``pinned``: the server process on CPU 0, the robots (load and probe
    processes) on CPU 1 - as if the robots were other machines; otherwise the scheduler
    places all three processes on both CPUs."""
    from gazesel.fleet.transport import ZenohConfig, ZenohTransport

    probes = min(n, 10)
    robots, ids, background, probe_mats = scenario(n, probes)
    port = free_port()
    server_cpus, robot_cpus = ("0", "1") if pinned else ("", "")
    server = subprocess.Popen([sys.executable, __file__, "--role", "server", "--port", str(port),
                               "--cpus", server_cpus], stdout=subprocess.PIPE, text=True)
    load = None
    own_cpus = os.sched_getaffinity(0)
    pin(parse_cpus(robot_cpus))
    transport = ZenohTransport(ZenohConfig.for_robot(f"tcp/127.0.0.1:{port}"))
    try:
        assert server.stdout.readline().strip() == "ready"
        if n > probes:
            load = subprocess.Popen([sys.executable, __file__, "--role", "load", "--port", str(port), "--n", str(n),
                                     "--rate", str(rate), "--seconds", str(seconds), "--cpus", robot_cpus]
                                    + ([] if tracked is None else ["--tracked", str(tracked)])
                                    + (["--vary"] if vary else []),
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            assert load.stdout.readline().strip() == "ready"
        transport.open(wait=10)
        arrivals: collections.deque = collections.deque()
        eps = []
        pviews = {}
        for i in range(probes):
            cols = columns(i, n, tracked)
            pviews[i] = (tuple(ids[j] for j in cols), [m[:, cols] for m in probe_mats[i]])
            ep = transport.robot(FLEET, robots[i])
            ep.open()
            ep._inbox.put = (lambda ev, i=i: arrivals.append((time.perf_counter(), i, ev)))  # time-stamp
            eps.append(ep)
        time.sleep(0.5)  # tokens propagate
        t0_wall = time.time() + 0.2
        if load is not None:
            load.stdin.write(f"{t0_wall!r}\n")
            load.stdin.flush()
        seqs = [0] * probes
        epoch = 1
        pending: dict[int, list[tuple[float, str | None]]] = {p: [] for p in range(probes)}  # unanswered
        last_seq = [0] * probes
        lat, superseded = [], 0
        sent_at: list[float] = []  # seconds since the start, of each sample's report
        t_start = time.perf_counter()
        cpu0 = time.process_time()
        period = 1.0 / rate
        k = 0  # slot counter: robot i sends in slots k with k % n == i (the load process has the rest)
        sent = 0

        def drain() -> None:
            """Match each new selection message to the newest probe report it reflects."""
            nonlocal superseded
            while arrivals:
                t, p, ev = arrivals.popleft()
                upd = decode_selection(ev.payload)
                if upd.seq <= last_seq[p]:
                    continue  # a republished (heartbeat) copy
                last_seq[p] = upd.seq
                got = upd.identity_of(robots[p])
                waiting = pending[p]
                hits = [j for j, (ts, want) in enumerate(waiting) if ts <= t and want == got]
                if hits:
                    j = hits[-1]
                    lat.append((t - waiting[j][0]) * 1e3)
                    sent_at.append(waiting[j][0] - t_start)
                    superseded += j  # earlier toggles never showed: a later report overtook them
                    del waiting[: j + 1]

        while True:
            i = k % n
            due = t0_wall + k * period / n
            if due - t0_wall > seconds:
                break
            if i >= probes:
                k += 1
                continue
            wait = due - time.time()
            if wait > 0:  # arrivals are time-stamped in the Zenoh callback: matching them can wait
                drain()
                wait = due - time.time()
                if wait > 0:
                    time.sleep(wait)
            seqs[i] += 1
            t_send = time.perf_counter()
            on = seqs[i] % 2 == 1
            pending[i].append((t_send, ids[i] if on else None))
            rep = ScoreReport(FLEET, robots[i], seqs[i], time.time(), robots, pviews[i][0],
                              pviews[i][1][0 if on else 1], epoch=epoch)
            eps[i].send_report(encode_report(rep))
            sent += 1
            k += 1
        elapsed = seconds
        deadline = time.perf_counter() + 1.0
        while any(pending.values()) and time.perf_counter() < deadline:
            drain()
            time.sleep(0.001)
        drain()
        unanswered = sum(len(v) for v in pending.values())
        cpu_probe = time.process_time() - cpu0
        cpu_load = float("nan")
        if load is not None:
            out, _ = load.communicate(timeout=30)
            done = json.loads(out.strip().splitlines()[-1])
            sent += done["sent"]
            cpu_load = done["cpu_s"]
    finally:
        if load is not None and load.poll() is None:
            load.kill()
        transport.close()
        os.sched_setaffinity(0, own_cpus)
        server.send_signal(signal.SIGTERM)
        try:
            out, _ = server.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            out = "{}"
    counters = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    warm = [b for a, b in zip(sent_at, lat) if a < WARMUP_S]
    samples_ms = [[round(a, 4), round(b, 3)] for a, b in zip(sent_at, lat)]
    lat = [b for a, b in zip(sent_at, lat) if a >= WARMUP_S]
    return {"pinned": pinned, "warmup_samples": len(warm), "warmup_max_ms": max(warm) if warm else float("nan"),
            "transport": ("zenoh" if tracked is None else f"zenoh, {tracked} tracked ids per report")
            + (", server on its own CPU" if pinned else "") + (", scores vary per report" if vary else ""),
            "vary": vary,
            "robots": n, "identities": n, "rate": rate, "sent_per_s": sent / elapsed,
            # the server also hears the load robots' tail (the probes are silent then: ~1 % low)
            "accepted_per_s": counters.get("accepted", 0) / (elapsed + (TAIL_S if n > probes else 0.0)), "samples": len(lat), "superseded": superseded,
            "unanswered": unanswered, "median_ms": pct(lat, 50), "p90_ms": pct(lat, 90), "p99_ms": pct(lat, 99),
            "over_10ms": float(np.mean(np.array(lat) > 10.0)) if lat else float("nan"),
            "samples_ms": samples_ms,
            "max_ms": max(lat) if lat else float("nan"), "t_start": t_start,
            # the server's over its whole life (start-up and the load's tail included: a little low)
            "cpu_share": {"server": counters.get("cpu_total_s", float("nan")) / counters.get("wall_s", float("nan")),
                          "server_main_thread": counters.get("cpu_main_s", float("nan")) / counters.get("wall_s",
                                                                                                          float("nan")),
                          "load": cpu_load / elapsed, "probe": cpu_probe / elapsed},
            "server": counters}


# ---------------------------------------------------------------------------- in-process peer


def run_inprocess(n: int, reports: int) -> dict:
    from gazesel.fleet.nodes import RobotNode
    from gazesel.fleet.transport import InProcessBus

    probes = min(n, 10)
    robots, ids, background, probe_mats = scenario(n, probes)
    bus = InProcessBus()
    srv = SelectionServer(FLEET, liveliness=True, max_age=float("inf"))
    node = ServerNode(srv, bus.server(FLEET))
    node.open()
    nodes = [RobotNode(r, bus.robot(FLEET, r), fleet=FLEET) for r in robots]
    for nd in nodes:
        nd.open()
    for i, nd in enumerate(nodes):
        nd.report(robots, ids, background if i >= probes else probe_mats[i][1])
    node.step(0)
    lat = []
    for k in range(reports):
        i = k % n
        t = time.perf_counter()
        if i < probes:
            nodes[i].report(robots, ids, probe_mats[i][k // n % 2])
            node.step(0)
            nodes[i].poll()
            lat.append((time.perf_counter() - t) * 1e3)
        else:
            nodes[i].report(robots, ids, background)
            node.step(0)
    times = np.array(srv.counters.compute_recent_s) * 1e3
    return {"transport": "in-process", "robots": n, "identities": n, "rate": float("nan"), "sent_per_s": float("nan"),
            "accepted_per_s": float("nan"), "samples": len(lat), "superseded": 0, "unanswered": 0,
            "median_ms": pct(lat, 50),
            "p99_ms": pct(lat, 99), "max_ms": max(lat), "server": {"compute_median_ms": pct(times, 50),
                                                                    "compute_p99_ms": pct(times, 99)}}


# ---------------------------------------------------------------------------- compute per update


def compute_table(n: int, updates: int) -> list[dict]:
    probes = min(n, 10)
    robots, ids, background, probe_mats = scenario(n, probes)
    rows = []
    frames = {}
    rng = np.random.default_rng(7)
    for label, kw, vary in (("incremental (default)", {}, False), ("incremental, scores vary", {}, True),
                            ("incremental, numpy reference", {"compiled": False}, False),
                            ("exact rebuild", {"resync_every": 1}, False)):
        srv = SelectionServer(FLEET, max_age=float("inf"), **kw)
        gate = ReportGate(srv)
        seq = collections.Counter()

        def rep(i, mat):
            seq[i] += 1
            return ScoreReport(FLEET, robots[i], seq[i], 0.0, robots, ids, mat)

        for i in range(n):
            srv.submit(rep(i, background if i >= probes else probe_mats[i][1]))
        srv.counters.compute_recent_s.clear()
        admit = []
        for k in range(updates):
            i = k % n
            mat = probe_mats[i][k // n % 2] if i < probes else background
            if vary and i >= probes:  # as the load robots' --vary: fresh noise on every tracked score
                mat = np.where(mat >= 0.0, np.minimum(mat + rng.uniform(0.0, 5.0, mat.shape), 100.0), mat)
            frame = encode_report(rep(i, mat))
            frames[i] = frame
            t = time.perf_counter()
            gate.receive(frame, defer=True)
            admit.append((time.perf_counter() - t) * 1e3)
            srv.flush()
        ct = np.array(srv.counters.compute_recent_s) * 1e3
        rows.append({"method": label, "n": n, "compute_median_ms": pct(ct, 50), "compute_p99_ms": pct(ct, 99),
                     "admit_median_ms": pct(admit, 50), "admit_p99_ms": pct(admit, 99)})
    # from scratch: the foundation's functions over all current reports
    mats = {i: (background if i >= probes else probe_mats[i][1]) for i in range(n)}
    ct = []
    for k in range(min(updates, 200)):
        i = k % n
        mats[i] = probe_mats[i][k // n % 2] if i < probes else background
        t = time.perf_counter()
        rs, hs, stack = combine_reports([JsonReport(robots[j], robots, ids, mats[j]) for j in range(n)])
        select(aggregate(stack), robots=rs, identities=hs)
        ct.append((time.perf_counter() - t) * 1e3)
    rows.append({"method": "from scratch (combine+aggregate+select)", "n": n, "compute_median_ms": pct(ct, 50),
                 "compute_p99_ms": pct(ct, 99), "admit_median_ms": float("nan"), "admit_p99_ms": float("nan")})
    return rows


def decision_table(n_robots: int = 100, n_people: int = 30, steps: int = 400) -> list[dict]:
    """The two decisions' cost on one fleet: ``n_robots`` robots each reporting every robot x
    ``n_people`` (each person seen by 10 robots, looking at one): the belief's step (every
    BELIEF_STEP of the clock, whatever the report rate) and the score decision's computation per
    report, side by side in one process. Each row: throughput (mean), p99, max, median (ms)."""
    from gazesel.fleet.server import BELIEF_STEP, ServerConfig

    robots = tuple(f"r{i:03d}" for i in range(n_robots))
    ids = tuple(f"p{j:02d}" for j in range(n_people))
    rng = np.random.default_rng(3)
    mats = []
    for i in range(n_robots):
        m = np.full((n_robots, n_people), -1.0)
        seen = [j for j in range(n_people) if (j * 7 + i) % n_robots < 10]  # 10 robots see each person
        for j in seen:
            m[:, j] = np.clip(rng.normal(40.0, 20.0, n_robots), 0.0, 100.0)
            m[(j * 3) % n_robots, j] = 90.0 + rng.uniform(0, 5)
        mats.append(m)
    rows = []
    for label, cfg in (("belief: one step", ServerConfig()),
                       ("score: one computation", ServerConfig(decision="score"))):
        t = [1000.0]
        srv = SelectionServer(FLEET, cfg, clock=lambda t=t: t[0], max_age=float("inf"), ttl=1e9)
        for i in range(n_robots):
            srv.submit(ScoreReport(FLEET, robots[i], 1, 0.0, robots, ids, mats[i]))
        times = []
        for k in range(steps):
            i = k % n_robots
            if cfg.decision == "belief":
                t[0] += BELIEF_STEP
                t0 = time.perf_counter()
                srv.tick()
            else:
                rep = ScoreReport(FLEET, robots[i], 2 + k, 0.0, robots, ids, mats[i])
                srv.submit(rep, defer=True)
                t0 = time.perf_counter()
                srv.flush()
            times.append((time.perf_counter() - t0) * 1e3)
        a = np.array(times)
        rows.append({"decision": label, "robots": n_robots, "people": n_people, "mean_ms": float(a.mean()),
                     "p99_ms": pct(a, 99), "max_ms": float(a.max()), "median_ms": pct(a, 50)})
    return rows


def fmt(v, d=3):
    return "-" if v != v else f"{v:.{d}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--role", choices=("bench", "server", "load"), default="bench")
    ap.add_argument("--port", type=int)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--tracked", type=int, default=None)
    ap.add_argument("--vary", action="store_true",
                    help="the load robots' scores change with every report (noise in [0, 5) on each tracked score); "
                         "with --only zenoh100 the varying rows are run after the constant ones, interleaved")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--only", choices=("latency", "compute", "zenoh100", "decision"), help="run one part")
    ap.add_argument("--dump", help="with --only zenoh100: write [[send time s, latency ms], ...] to this JSON file "
                                   "(with --pin both: FILE.unpinned.json and FILE.pinned.json)")
    ap.add_argument("--pin", choices=("off", "on", "both"), default="both",
                    help="100-robot rows: unpinned (the scheduler places the server and the robots' processes), "
                         "pinned (server on CPU 0, robots on CPU 1, as if the robots were other machines), or both "
                         "side by side (default)")
    ap.add_argument("--repeat", type=int, default=1, help="with --only zenoh100: this many runs of each configuration, "
                                                          "interleaved")
    ap.add_argument("--cpus", default="", help=argparse.SUPPRESS)  # roles: CPUs to run on, e.g. "0"
    args = ap.parse_args()
    if args.role == "server":
        role_server(args.port, parse_cpus(args.cpus))
        return
    if args.role == "load":
        role_load(args.port, args.n, args.rate, args.seconds, args.tracked, parse_cpus(args.cpus), args.vary)
        return
    if args.pin != "off" and (not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2):
        ap.error("--pin on/both needs two CPUs this process may use (os.sched_setaffinity)")
    pins = {"off": (False,), "on": (True,), "both": (False, True)}[args.pin]
    secs_small, secs_big = (2.0, 4.0) if args.quick else (5.0, 10.0)
    print(f"# gazesel fleet benchmark - {os.cpu_count()} CPUs, {time.strftime('%Y-%m-%d %H:%M:%S')}")
    if args.only == "decision":
        print("\n## The decision's cost, in process: 100 robots x 30 people (ms)")
        print("| decision | robots x people | mean | p99 | max | median | ratio of means |")
        print("|---|---|---|---|---|---|---|")
        rows = decision_table()
        base = rows[-1]["mean_ms"]
        for r in rows:
            print(f"| {r['decision']} | {r['robots']} x {r['people']} | {fmt(r['mean_ms'])} | {fmt(r['p99_ms'])} | "
                  f"{fmt(r['max_ms'])} | {fmt(r['median_ms'])} | {r['mean_ms'] / base:.1f}x |")
        return
    print("\n## Report -> selection latency (probe reports; ms)")
    if args.only == "zenoh100":
        rows = []
        varies = (False, True) if args.vary else (False,)
        for k in range(args.repeat):
            for vary in varies:
                for pinned in pins:
                    print(f"# run {k + 1}, {'pinned' if pinned else 'unpinned'}{', scores vary' if vary else ''}, "
                          f"load average {os.getloadavg()[0]:.2f}", flush=True)
                    r = run_zenoh(100, args.rate, secs_big, args.tracked, pinned=pinned, vary=vary)
                    samples = r.pop("samples_ms")
                    if args.dump:
                        name = (args.dump if len(pins) == 1 and not args.vary else
                                f"{args.dump}.{'pinned' if pinned else 'unpinned'}{'.vary' if vary else ''}.json")
                        Path(name).write_text(json.dumps(samples))
                    print(json.dumps(r), flush=True)
                    rows.append((k + 1, r))
        print("\n| run | server | median | p90 | p99 | max | samples | share > 10 ms | accepted/s | "
              "compute median / max | admit median | reports per computation | frames shed | "
              "CPU: server / load / probe | warm-up samples (max) |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for k, r in rows:
            s_, c_ = r["server"], r["cpu_share"]
            print(f"| {k} | {'own CPU' if r['pinned'] else 'unpinned'}{', scores vary' if r['vary'] else ''} | "
                  f"{fmt(r['median_ms'], 2)} | {fmt(r['p90_ms'], 1)} | "
                  f"{fmt(r['p99_ms'], 1)} | {fmt(r['max_ms'], 1)} | {r['samples']} | {fmt(100 * r['over_10ms'], 1)} % | "
                  f"{fmt(r['accepted_per_s'], 0)} | {fmt(s_.get('compute_median_ms', float('nan')), 2)} / "
                  f"{fmt(s_.get('compute_max_ms', float('nan')), 1)} | {fmt(s_.get('admit_median_ms', float('nan')), 3)} | "
                  f"{fmt(s_.get('reports_per_computation', float('nan')), 1)} | {s_.get('superseded', 0)} | "
                  f"{fmt(c_['server'], 2)} / {fmt(c_['load'], 2)} / {fmt(c_['probe'], 2)} | "
                  f"{r['warmup_samples']} ({fmt(r['warmup_max_ms'], 1)}) |")
        return
    results = [] if args.only == "compute" else [
        run_inprocess(3, 600), run_zenoh(3, args.rate, secs_small),
        run_inprocess(100, 3000), *[run_zenoh(100, args.rate, secs_big, pinned=p) for p in pins],
        run_zenoh(100, args.rate / 3, secs_big),  # where the knee is: a third of the load
        run_zenoh(100, args.rate, secs_big, tracked=5),  # realistic: a robot tracks a few faces
        run_zenoh(100, args.rate, secs_big, vary=True),  # real robots' scores change with every frame
    ]
    print("| transport | robots x ids | rate/robot (Hz) | reports/s sent | accepted/s | samples | superseded | "
          "unanswered | median | p90 | p99 | max | share > 10 ms | server compute median / p99 | "
          "server admit median / p99 | reports per computation | frames shed |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        s = r["server"]
        print(f"| {r['transport']} | {r['robots']} x {r['identities']} | {fmt(r['rate'], 0)} | {fmt(r['sent_per_s'], 0)} | "
              f"{fmt(r['accepted_per_s'], 0)} | {r['samples']} | {r['superseded']} | {r['unanswered']} | {fmt(r['median_ms'])} | "
              f"{fmt(r.get('p90_ms', float('nan')))} | {fmt(r['p99_ms'])} | {fmt(r['max_ms'])} | "
              f"{fmt(100 * r.get('over_10ms', float('nan')), 1)} % | {fmt(s.get('compute_median_ms', float('nan')))} / "
              f"{fmt(s.get('compute_p99_ms', float('nan')))} | {fmt(s.get('admit_median_ms', float('nan')))} / "
              f"{fmt(s.get('admit_p99_ms', float('nan')))} | {fmt(s.get('reports_per_computation', float('nan')), 1)} | "
              f"{s.get('superseded', 0)} |")
    if args.only == "latency":
        return
    print("\n## Server compute per update, in process (ms)")
    print("| method | robots x ids (reports) | compute median | compute p99 | admit one report median | admit p99 |")
    print("|---|---|---|---|---|---|")
    for n in (3, 100):
        for r in compute_table(n, 300 if args.quick else 1000):
            print(f"| {r['method']} | {n} x {n} ({n}) | {fmt(r['compute_median_ms'])} | {fmt(r['compute_p99_ms'])} | "
                  f"{fmt(r['admit_median_ms'])} | {fmt(r['admit_p99_ms'])} |")


if __name__ == "__main__":
    main()
