"""The live view's cost: the server's step at 100 robots x 30 Hz with the Foxglove view off and on.

    .venv/bin/python benchmarks/viz.py                  # about 2 min: 3 rounds of off / on, 8 s each
    .venv/bin/python benchmarks/viz.py --quick          # about 30 s: 1 round
    .venv/bin/python benchmarks/viz.py --moving         # the robots move too (no primitive is reused)
    .venv/bin/python benchmarks/viz.py --budget 0.1     # the view may take 10 % of a core (more scenes)
    .venv/bin/python benchmarks/viz.py --loads 5,100    # and every robot reporting every person (80 KB a report)
    .venv/bin/python benchmarks/viz.py --zenoh          # and the end-to-end rows over Zenoh (3 processes)

Main rows (*in process*): a fixed amount of work, as ``gazesel serve`` does it, in one process:
a ``ServerNode`` over the in-process transport (every report encoded by its robot, decoded and
admitted by the server), 100 robots reporting at 30 Hz each (every 1/300 s of the server's
clock ten of them report, then one server step, then, with the view *on*, one
``ServerView.step``), for ``--seconds`` of the server's clock, paced to wall-clock time when the
machine keeps up (``wall / clock`` > 1: it did not, the work stays the same). Each report
scores 100 robots for the 5 people around the robot's index (*5 tracked*: a real robot sees a
few faces) with the robot's pose and the people's positions, which carry a few cm of fresh noise
in every report (so the fused positions move in every scene); the robots stand still unless
``--moving``. With the view on: a live Foxglove WebSocket server (port 0, its own context;
scenes of 100 robots and 100 people at up to 10 a second within the view's CPU budget, ``/tf``,
the scores table, the selection, the log) and one client in its own process (``websockets``)
subscribed to every channel and reading everything. Rounds alternate off / on.

*Server CPU*: this process's CPU time (every thread, foxglove-sdk's Rust threads included)
minus the robots' report building (their thread time), per second of the server's clock: the
share of a core the server needs at this load. *Step*: the wall time of one server step (plus
the view's step when on). *Scenes*: the view steps that published, per second of the clock.
The client's process is not counted.

``--zenoh`` rows: the server (``ServerNode`` on a Zenoh peer, ``node.step(0.05)`` then the
view's step) and the robots (one Zenoh client session, constant reports) and the client in
three processes, in real time: on a shared 2-core machine the three compete for the cores, so
these rows measure the machine as much as the view.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import os
import platform
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gazesel.fleet.messages import ScoreReport, _trusted, encode_report  # noqa: E402
from gazesel.fleet.nodes import ServerNode  # noqa: E402
from gazesel.fleet.server import SelectionServer  # noqa: E402

FLEET = "bench"
WARMUP_S = 1.0


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


def stats(seconds_list) -> dict:
    ms = np.array(seconds_list) * 1e3
    if not ms.size:
        return {"n": 0}
    return {"n": int(ms.size), "mean_ms": float(ms.mean()), "median_ms": float(np.median(ms)),
            "p99_ms": pct(ms, 99), "max_ms": float(ms.max())}


def scenario(n: int, tracked: int):
    robots = tuple(f"r{i:03d}" for i in range(n))
    ids = tuple(f"h{j:03d}" for j in range(n))
    scores = np.full((n, n), 10.0)
    np.fill_diagonal(scores, 90.0)
    poses = [(float(i % 10), float(i // 10), 0.0) for i in range(n)]
    where = {h: (float(j % 10) + 0.5, float(j // 10) + 0.5) for j, h in enumerate(ids)}
    cols = [sorted({(i + d - tracked // 2) % n for d in range(tracked)}) for i in range(n)]
    return robots, ids, scores, poses, where, cols


# ---------------------------------------------------------------------------- roles
def role_server(port: int, view: bool) -> None:
    from gazesel.fleet.transport import ZenohConfig, ZenohTransport

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    srv = SelectionServer(FLEET, liveliness=True, max_age=float("inf"))
    transport = ZenohTransport(ZenohConfig.for_server(f"tcp/127.0.0.1:{port}"))
    transport.open()
    node = ServerNode(srv, transport.server(FLEET))
    node.open()
    sview = live = None
    if view:
        from gazesel.viz.foxglove import FoxgloveView, LiveSink, ServerView

        live = LiveSink("127.0.0.1", 0)
        live.open()
        sview = ServerView(srv, FoxgloveView([live]))
        print(f"foxglove {live.port}", flush=True)
    print("ready", flush=True)
    t_measure = float(sys.stdin.readline())  # wall clock: the end of the warm-up
    steps: list[float] = []
    scenes: list[float] = []
    cpu0 = wall0 = None
    acc0 = 0
    while not stop.is_set():
        if cpu0 is None and time.time() >= t_measure:
            cpu0, wall0, acc0 = time.process_time(), time.perf_counter(), srv.counters.accepted
            steps, scenes = [], []
        before = srv.counters.received
        t = time.perf_counter()
        node.step(0.05)
        t1 = time.perf_counter()
        published = sview.step() if sview is not None else False
        t2 = time.perf_counter()
        if srv.counters.received > before:
            steps.append(t2 - t1 + (t1 - t) if published else t1 - t)
        if published:
            scenes.append(t2 - t1)
    cpu = time.process_time() - (cpu0 or 0.0)
    wall = time.perf_counter() - (wall0 or time.perf_counter())
    if live is not None:
        live.close()
    transport.close()
    print(json.dumps({"cpu_pct": 100.0 * cpu / wall if wall else float("nan"), "wall_s": wall,
                      "accepted_per_s": (srv.counters.accepted - acc0) / wall if wall else 0.0,
                      "superseded": srv.counters.superseded,
                      "step": stats(steps), "scene": stats(scenes)}), flush=True)


def role_load(port: int, n: int, rate: float, seconds: float, tracked: int) -> None:
    """The robots, like other machines: each report built once, then sent with a new seq and stamp."""
    from gazesel.fleet.transport import ZenohConfig, ZenohTransport

    robots, ids, scores, poses, where, cols = scenario(n, tracked)
    transport = ZenohTransport(ZenohConfig.for_robot(f"tcp/127.0.0.1:{port}"))
    transport.open(wait=10)
    eps, views = [], []
    for i, r in enumerate(robots):
        ep = transport.robot(FLEET, r)
        ep.open()
        eps.append(ep)
        c = cols[i]
        views.append(ScoreReport(FLEET, r, 1, time.time(), robots, tuple(ids[j] for j in c), scores[:, c],
                                 pose=poses[i], epoch=1, positions={ids[j]: where[ids[j]] for j in c}))
    print("ready", flush=True)
    t0 = float(sys.stdin.readline())
    seqs: collections.Counter[int] = collections.Counter()
    sent, k = 0, 0
    while True:
        due = t0 + k * (1.0 / rate) / n
        if due - t0 > seconds:
            break
        i = k % n
        k += 1
        wait = due - time.time()
        if wait > 0:
            time.sleep(wait)
        seqs[i] += 1
        v = views[i]
        rep = _trusted(ScoreReport, fleet=FLEET, robot=v.robot, seq=seqs[i], stamp=time.time(), robots=v.robots,
                       identities=v.identities, scores=v.scores, pose=v.pose, epoch=1, positions=v.positions)
        eps[i].send_report(encode_report(rep))
        sent += 1
    transport.close()
    print(json.dumps({"sent": sent, "late_s": max(0.0, time.time() - (t0 + seconds))}), flush=True)


def role_client(port: int) -> None:
    """Subscribe to every channel of ws://127.0.0.1:port and read until SIGTERM; print the counts."""
    import websockets

    counts = {"messages": 0, "bytes": 0}

    async def run() -> None:
        stop = asyncio.Event()
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],  # type: ignore[list-item]
                                      max_size=None) as ws:
            subs = 0
            print("connected", flush=True)
            while not stop.is_set():
                try:
                    raw = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    break
                if isinstance(raw, str):
                    msg = json.loads(raw)
                    if msg.get("op") == "advertise":
                        new = []
                        for c in msg["channels"]:
                            subs += 1
                            new.append({"id": subs, "channelId": c["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    continue
                counts["messages"] += 1
                counts["bytes"] += len(raw)

    asyncio.run(run())
    print(json.dumps(counts), flush=True)


# ---------------------------------------------------------------------------- one run
def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, bufsize=1)


def _line(p: subprocess.Popen, prefix: str) -> str:
    assert p.stdout is not None
    while True:
        line = p.stdout.readline()
        if not line:
            raise RuntimeError(f"a benchmark process ended before printing {prefix!r}")
        if line.startswith(prefix):
            return line.strip()


def run_once(view: bool, n: int, rate: float, seconds: float, tracked: int) -> dict:
    port = free_port()
    server = _start("--role", "server", "--port", str(port), *(["--view"] if view else []))
    procs = [server]
    try:
        client = None
        if view:
            fport = int(_line(server, "foxglove ").split()[1])
        _line(server, "ready")
        if view:
            client = _start("--role", "client", "--port", str(fport))
            procs.append(client)
            _line(client, "connected")
        load = _start("--role", "load", "--port", str(port), "--n", str(n), "--rate", str(rate),
                      "--seconds", str(seconds + WARMUP_S), "--tracked", str(tracked))
        procs.append(load)
        _line(load, "ready")
        time.sleep(1.0)  # the robots' sessions and tokens are up
        t0 = time.time() + 0.2
        for p, text in ((server, t0 + WARMUP_S), (load, t0)):
            assert p.stdin is not None
            p.stdin.write(f"{text}\n")
            p.stdin.flush()
        sent = json.loads(_line(load, "{"))
        got = {}
        if client is not None:
            client.send_signal(signal.SIGTERM)
            got = json.loads(_line(client, "{"))
        server.send_signal(signal.SIGTERM)
        out = json.loads(_line(server, "{"))
        return {"view": "on" if view else "off", "tracked": tracked, "transport": "Zenoh", **out, "sent": sent["sent"],
                "load_late_s": sent["late_s"], "client": got}
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(10)


# ---------------------------------------------------------------------------- in process, real time
def run_inprocess(view: bool, n: int, rate: float, seconds: float, tracked: int, moving: bool = False,
                  budget: float | None = None) -> dict:
    """The server and the robots in this process over the in-process transport, a fixed amount of
    work: ``seconds`` of the server's clock at ``rate`` reports a second from each robot (every
    1/(10 rate) s of that clock ten robots report, encoded, decoded and admitted by
    ``node.step(0)``, then the view steps), paced to wall-clock time when the machine keeps up
    (the run only takes longer when it does not; the work stays the same). CPU: the process's
    (every thread: foxglove-sdk's too) minus the robots' report building (their thread time),
    per second of the server's clock: the share of a core the server needs at this load."""
    from gazesel.fleet.nodes import RobotNode
    from gazesel.fleet.transport import InProcessBus

    robots, ids, scores, poses, where, cols = scenario(n, tracked)
    rng = np.random.default_rng(5)
    sim = [1000.0]
    bus = InProcessBus()
    srv = SelectionServer(FLEET, liveliness=True, max_age=float("inf"), clock=lambda: sim[0])
    node = ServerNode(srv, bus.server(FLEET))
    node.open()
    nodes = [RobotNode(r, bus.robot(FLEET, r), fleet=FLEET, clock=lambda: sim[0]) for r in robots]
    for nd in nodes:
        nd.open()
    args = [(robots, tuple(ids[j] for j in c), scores[:, c], poses[i], {ids[j]: where[ids[j]] for j in c})
            for i, c in enumerate(cols)]
    sview = live = client = None
    if view:
        from gazesel.viz.foxglove import FoxgloveView, LiveSink, ServerView

        live = LiveSink("127.0.0.1", 0)
        live.open()
        sview = ServerView(srv, FoxgloveView([live]), **({} if budget is None else {"budget": budget}))
        client = _start("--role", "client", "--port", str(live.port))
        _line(client, "connected")
        time.sleep(0.5)  # advertised and subscribed
    bursts = 10
    per = max(1, n // bursts)
    dt = 1.0 / (rate * bursts)
    total = int(round((WARMUP_S + seconds) / dt))
    warm = int(round(WARMUP_S / dt))
    steps: list[float] = []
    scenes: list[float] = []
    robot_cpu = 0.0
    cpu0 = wall0 = acc0 = 0.0
    w_start = time.monotonic()
    for k in range(total):
        if k == warm:
            cpu0, wall0, robot_cpu, acc0 = time.process_time(), time.monotonic(), 0.0, srv.counters.accepted
            steps, scenes = [], []
        sim[0] = 1000.0 + k * dt
        b = k % bursts
        r0 = time.thread_time()
        for i in range(b * per, min(n, (b + 1) * per)):
            a = args[i]
            # each robot's estimate of where the people are carries noise (a few cm), so the fused
            # positions move in every scene; the robots stand still unless --moving
            jitter = rng.uniform(-0.05, 0.05, (len(a[4]), 2)).tolist()
            where_i = {h: (xy[0] + d[0], xy[1] + d[1]) for (h, xy), d in zip(a[4].items(), jitter, strict=True)}
            pose = a[3] if not moving else (a[3][0] + jitter[0][0], a[3][1] + jitter[0][1], a[3][2] + jitter[1][0])
            nodes[i].report(a[0], a[1], a[2], pose=pose, positions=where_i)
        robot_cpu += time.thread_time() - r0
        t0 = time.perf_counter()
        node.step(0.0)
        t1 = time.perf_counter()
        if sview is not None and sview.step():
            scenes.append(time.perf_counter() - t1)
        steps.append(time.perf_counter() - t0)
        r0 = time.thread_time()
        for i in range(b * per, min(n, (b + 1) * per)):
            nodes[i].poll()
        robot_cpu += time.thread_time() - r0
        ahead = w_start + (k + 1) * dt - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
    wall = time.monotonic() - wall0
    cpu = time.process_time() - cpu0 - robot_cpu
    got = {}
    if client is not None:
        client.send_signal(signal.SIGTERM)
        got = json.loads(_line(client, "{"))
        client.wait(10)
    if live is not None:
        live.close()
    return {"view": "on" if view else "off", "tracked": tracked, "transport": "in process", "moving": moving,
            "cpu_pct": 100.0 * cpu / seconds, "wall_s": wall,
            "accepted_per_s": (srv.counters.accepted - acc0) / seconds,
            "slowdown": wall / seconds, "superseded": srv.counters.superseded, "step": stats(steps),
            "scene": stats(scenes), "client": got}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--role", choices=("bench", "server", "load", "client"), default="bench")
    ap.add_argument("--port", type=int)
    ap.add_argument("--view", action="store_true")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--tracked", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--loads", default="5", help="comma-separated tracked identities per report, one row each "
                                                 "(100: every robot reports every person, 80 KB a report)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--moving", action="store_true", help="the robots' poses change in every report too")
    ap.add_argument("--budget", type=float, default=None,
                    help="the view's CPU budget (ServerView(budget=...); default: gazesel.viz.foxglove.DEFAULT_BUDGET)")
    ap.add_argument("--zenoh", action="store_true",
                    help="also the end-to-end rows: server, robots and client in their own processes over Zenoh")
    args = ap.parse_args()
    if args.role == "server":
        return role_server(args.port, args.view)
    if args.role == "load":
        return role_load(args.port, args.n, args.rate, args.seconds, args.tracked)
    if args.role == "client":
        return role_client(args.port)
    rounds = 1 if args.quick else args.rounds
    loads = [int(x) for x in args.loads.split(",")]
    load_avg = os.getloadavg()[0]
    print(f"# {args.n} robots x {args.rate:g} Hz, tracked per report {loads}, {rounds} round(s) of off / on, "
          f"moving {args.moving}, budget {args.budget or 'default'}, "
          f"{args.seconds:g} s each (+{WARMUP_S:g} s warm-up); {platform.machine()}, {os.cpu_count()} CPUs, "
          f"load {load_avg:.1f}, Python {platform.python_version()}", flush=True)
    rows = []
    runners = [run_inprocess] + ([run_once] if args.zenoh else [])
    for runner in runners:
        for tracked in loads:
            for _ in range(rounds):
                for view in (False, True):
                    if runner is run_inprocess:
                        r = run_inprocess(view, args.n, args.rate, args.seconds, tracked, args.moving, args.budget)
                    else:
                        r = run_once(view, args.n, args.rate, args.seconds, tracked)
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    print("\n| transport | tracked / report | view | server CPU % | wall / clock | step mean ms | median | p99 | max "
          "| steps | accepted/s | scenes: rate, median / p99 ms | client got |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        s, sc = r["step"], r["scene"]
        c = r["client"]
        got = f"{c.get('messages', 0)} msgs, {c.get('bytes', 0) / 1e6:.1f} MB" if c else "-"
        secs = r["wall_s"] / r.get("slowdown", 1.0)  # seconds of the server's clock
        scene = f"{sc['n'] / secs:.1f}/s, {sc['median_ms']:.2f} / {sc['p99_ms']:.2f}" if sc.get("n") else "-"
        print(f"| {r['transport']} | {r['tracked']} | {r['view']} | {r['cpu_pct']:.1f} | "
              f"{r.get('slowdown', 1.0):.2f} | "
              f"{s['mean_ms']:.3f} | "
              f"{s['median_ms']:.3f} | "
              f"{s['p99_ms']:.2f} | {s['max_ms']:.2f} | {s['n']} | {r['accepted_per_s']:.0f} "
              f"| {scene} | {got} |")
    print()
    for tp in sorted({r["transport"] for r in rows}):
        for tracked in loads:
            sel = [r for r in rows if r["tracked"] == tracked and r["transport"] == tp]
            off = np.mean([r["cpu_pct"] for r in sel if r["view"] == "off"])
            on = np.mean([r["cpu_pct"] for r in sel if r["view"] == "on"])
            per_off = np.mean([r["cpu_pct"] / r["accepted_per_s"] for r in sel if r["view"] == "off"]) * 10
            per_on = np.mean([r["cpu_pct"] / r["accepted_per_s"] for r in sel if r["view"] == "on"]) * 10
            print(f"{tp}, {tracked} tracked: server CPU, mean of the rounds: off {off:.1f} %, on {on:.1f} % "
                  f"({100 * (on / off - 1):+.1f} %; target at most +10 %); per report: off {per_off:.3f} ms, "
                  f"on {per_on:.3f} ms ({100 * (per_on / per_off - 1):+.1f} %)")


if __name__ == "__main__":
    main()
