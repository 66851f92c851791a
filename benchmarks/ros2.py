"""ROS 2 benchmark: how long a ``cmd_vel`` command takes to reach a ROS 2 base on loopback.

    .venv/bin/python benchmarks/ros2.py            # about 40 s
    .venv/bin/python benchmarks/ros2.py --quick    # about 10 s

The base is ``tests/ros2_peer.py`` in its own process (cyclonedds and rosbags only, no gazesel):
it waits on a DDS wait-set, decodes each command with rosbags and logs its arrival time
(``time.time()`` of the same host) while it publishes ``/odom`` at 20 Hz. Cyclone DDS runs on
``lo`` only, without multicast. Each command carries its index in ``linear.x``; the latency is
from just before the sender's call to the peer's arrival time stamp, so it includes building
and encoding the message, DDS, the wake-up and the decoding in the peer.

Rows, side by side in one run: ``Ros2Base.drive`` with ``Twist`` and with ``TwistStamped``,
and the peer row, a bare ``cyclonedds`` ``DataWriter.write`` of the same ``Twist`` (no gazesel
driver code). Commands go at ``--rate`` Hz. Mean and p99 and max first, the median beside
them (ms). The target is p99 < 10 ms. The machine is shared and noisy: compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PEER = REPO / "tests" / "ros2_peer.py"
sys.path.insert(0, str(REPO))

from gazesel.ros2.dds import loopback_config  # noqa: E402

STEP = 1e-4  # m/s per index: index i is sent as linear.x = i * STEP (within the limits for i < 3000)


def _start_peer(log: Path, domain: int, env: dict, stamped: bool) -> subprocess.Popen:
    args = [sys.executable, str(PEER), "--log", str(log), "--domain", str(domain), "--rate", "20"]
    if stamped:
        args.append("--stamped")
    p = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, text=True)
    ok = threading.Event()
    threading.Thread(target=lambda: p.stdout.readline().strip() == "ready" and ok.set(), daemon=True).start()
    if not ok.wait(30):
        p.kill()
        raise SystemExit("benchmarks/ros2.py: the peer did not start within 30 s")
    return p


def _arrivals(log: Path) -> dict[int, float]:
    out = {}
    for line in log.read_text().splitlines():
        r = json.loads(line)
        if "v" in r and r["v"] > 0:
            out[int(round(r["v"] / STEP))] = r["t"]
    return out


def _run(kind: str, n: int, rate: float, domain: int, env: dict) -> dict:
    from gazesel.hw import Limits, Ros2Base
    from gazesel.ros2 import msgs

    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "peer.log"
        peer = _start_peer(log, domain, env, stamped=(kind == "Ros2Base.drive, TwistStamped"))
        sent: dict[int, float] = {}
        try:
            if kind.startswith("Ros2Base"):
                base = Ros2Base(stamped=kind.endswith("TwistStamped"), limits=Limits(max_v=1.0, max_omega=1.0),
                                watchdog_timeout=None, domain_id=domain)
                base.connect()
                send = lambda i: base.drive(i * STEP, 0.0)  # noqa: E731
                close = base.close
            else:
                from cyclonedds.domain import DomainParticipant
                from cyclonedds.pub import DataWriter
                from cyclonedds.topic import Topic

                from gazesel.ros2.qos import DEFAULT

                dp = DomainParticipant(domain)
                topic = Topic(dp, "rt/cmd_vel", msgs.Twist, qos=DEFAULT.to_dds())
                writer = DataWriter(dp, topic, qos=DEFAULT.to_dds())
                deadline = time.monotonic() + 10
                while not writer.get_matched_subscriptions() and time.monotonic() < deadline:
                    time.sleep(0.01)
                send = lambda i: writer.write(msgs.Twist(msgs.Vector3(i * STEP, 0.0, 0.0)))  # noqa: E731
                close = lambda: None  # noqa: E731
            time.sleep(0.3)
            period = 1.0 / rate
            next_t = time.monotonic()
            for i in range(1, n + 1):
                while time.monotonic() < next_t:
                    time.sleep(max(0.0, min(0.001, next_t - time.monotonic())))
                sent[i] = time.time()
                send(i)
                next_t += period
            time.sleep(0.5)
            close()
            time.sleep(0.2)
        finally:
            peer.terminate()
            peer.wait(10)
        got = _arrivals(log)
    lat = np.array([got[i] - sent[i] for i in sent if i in got]) * 1e3
    return {"row": kind, "sent": len(sent), "received": len(lat), "mean": float(lat.mean()),
            "p99": float(np.percentile(lat, 99)), "max": float(lat.max()), "median": float(np.median(lat))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="300 commands a row instead of 1500")
    ap.add_argument("--rate", type=float, default=100.0, help="commands per second (default %(default)g)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON too")
    args = ap.parse_args()
    n = 300 if args.quick else 1500
    domain = 200 + os.getpid() % 30
    env = dict(os.environ, CYCLONEDDS_URI=loopback_config(), ROS_DOMAIN_ID=str(domain))
    os.environ.update(CYCLONEDDS_URI=env["CYCLONEDDS_URI"], ROS_DOMAIN_ID=str(domain))
    rows = [_run(kind, n, args.rate, domain, env) for kind in
            ("Ros2Base.drive, Twist", "Ros2Base.drive, TwistStamped", "cyclonedds DataWriter.write, Twist (peer)")]
    print(f"cmd_vel latency on loopback (Cyclone DDS on lo, no multicast), {n} commands a row at {args.rate:g} Hz, ms")
    print(f"{'sender':44s} {'recv':>9s} {'mean':>7s} {'p99':>7s} {'max':>7s} {'median':>7s}")
    for r in rows:
        print(f"{r['row']:44s} {r['received']:>4d}/{r['sent']:<4d} {r['mean']:7.3f} {r['p99']:7.3f} "
              f"{r['max']:7.3f} {r['median']:7.3f}")
    worst = max(r["p99"] for r in rows[:2])
    print(f"target: p99 < 10 ms for Ros2Base.drive -> {'met' if worst < 10 else 'MISSED'} (worst p99 {worst:.3f} ms)")
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
