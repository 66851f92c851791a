"""A hostile Zenoh peer, run as its own process by tests/test_hostile_peers.py.

It speaks to a fleet on a loopback endpoint the way any peer on the network can: it declares
liveliness tokens under any name, publishes well-formed but unsigned reports from made-up
robots, and captures and re-publishes (or forges) selection frames on a robot's key. It prints
one JSON line per milestone on stdout (``{"event": ...}``) and stops by itself: every loop is
bounded by ``--seconds``.

    python tests/hostile_peer.py tokens  --connect tcp/127.0.0.1:PORT --fleet lab --names=-evil,.x
    python tests/hostile_peer.py flood   --connect ... --robots 60 --identities 5000 [--churn]
    python tests/hostile_peer.py capture --connect ... --robot robot_0 --out frames.bin
    python tests/hostile_peer.py replay  --connect ... --robot robot_0 --frames frames.bin
    python tests/hostile_peer.py forge   --connect ... --robot robot_0 --jump 1000 --identity Mallory
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time
from typing import Any

import numpy as np

from gazesel.fleet.messages import (
    Assignment,
    ScoreReport,
    SelectionUpdate,
    decode_selection,
    encode_report,
    encode_selection,
)
from gazesel.fleet.transport import ZenohConfig, ZenohTransport


def say(event: str, **kw: object) -> None:
    print(json.dumps({"event": event, **kw}), flush=True)


def session(args: argparse.Namespace) -> tuple[ZenohTransport, Any]:
    """The transport and its Zenoh session (zenoh has no type information: Any)."""
    t = ZenohTransport(ZenohConfig.for_robot(args.connect))
    t.open(wait=10)
    return t, t.session


def tokens(args: argparse.Namespace) -> None:
    t, s = session(args)
    names = [n for n in args.names.split(",") if n]
    held = [s.liveliness().declare_token(f"gazesel/{args.fleet}/alive/{n}") for n in names]
    say("tokens", names=names)
    time.sleep(args.seconds)
    for tok in held:
        tok.undeclare()
    t.close()


def flood(args: argparse.Namespace) -> None:
    """``--robots`` made-up robots, each holding a token and sending valid unsigned reports that
    name ``--identities`` identities of its own (new ones on every report with ``--churn``)."""
    t, s = session(args)
    names = [f"ghost_{i:03d}" for i in range(args.robots)]
    held = [s.liveliness().declare_token(f"gazesel/{args.fleet}/alive/{n}") for n in names]
    pubs = [s.declare_publisher(f"gazesel/{args.fleet}/robot/{n}/scores") for n in names]
    say("flooding", robots=len(names), identities=args.identities)
    deadline = time.monotonic() + args.seconds
    seq = 0
    sent = 0
    while time.monotonic() < deadline:
        seq += 1
        for k, (n, pub) in enumerate(zip(names, pubs, strict=True)):
            tag = seq if args.churn else 0
            ids = tuple(f"p{k}_{tag}_{j}" for j in range(args.identities))
            rep = ScoreReport(args.fleet, n, seq, time.time(), (n,), ids, np.full((1, len(ids)), 95.0), epoch=7)
            pub.put(encode_report(rep))
            sent += 1
            if time.monotonic() >= deadline:
                break
        time.sleep(args.period)
    say("flooded", reports=sent)
    for obj in (*pubs, *held):
        obj.undeclare()
    t.close()


def junk(args: argparse.Namespace) -> None:
    """Frames of ``--size`` bytes (not msgpack) from ``--robots`` made-up robots, as fast as they go."""
    t, s = session(args)
    pubs = [s.declare_publisher(f"gazesel/{args.fleet}/robot/junk_{i:03d}/scores") for i in range(args.robots)]
    payload = b"\x00" * args.size
    deadline = time.monotonic() + args.seconds
    sent = 0
    while time.monotonic() < deadline:
        for pub in pubs:
            pub.put(payload)
            sent += 1
    say("junked", frames=sent)
    for pub in pubs:
        pub.undeclare()
    t.close()


def capture(args: argparse.Namespace) -> None:
    """Record every selection frame sent to ``--robot`` (length-prefixed) until ``--seconds``."""
    t, s = session(args)
    frames: list[bytes] = []
    lock = threading.Lock()

    def keep(sample: object) -> None:
        with lock:
            frames.append(sample.payload.to_bytes())  # type: ignore[attr-defined]  # a zenoh.Sample (zenoh has no stubs)

    sub = s.declare_subscriber(f"gazesel/{args.fleet}/robot/{args.robot}/selection", keep)
    say("capturing")
    time.sleep(args.seconds)
    sub.undeclare()
    with lock, open(args.out, "wb") as fh:
        for f in frames:
            fh.write(struct.pack("<I", len(f)) + f)
    say("captured", frames=len(frames))
    t.close()


def _frames(path: str) -> list[bytes]:
    out = []
    with open(path, "rb") as fh:
        data = fh.read()
    i = 0
    while i < len(data):
        (n,) = struct.unpack_from("<I", data, i)
        out.append(data[i + 4:i + 4 + n])
        i += 4 + n
    return out


def replay(args: argparse.Namespace) -> None:
    """Re-publish captured frames on the robot's selection key, over and over."""
    t, s = session(args)
    frames = _frames(args.frames)
    pub = s.declare_publisher(f"gazesel/{args.fleet}/robot/{args.robot}/selection")
    say("replaying", frames=len(frames))
    deadline = time.monotonic() + args.seconds
    sent = 0
    while time.monotonic() < deadline and frames:
        for f in frames:
            pub.put(f)
            sent += 1
        time.sleep(args.period)
    say("replayed", frames=sent)
    pub.undeclare()
    t.close()


def forge(args: argparse.Namespace) -> None:
    """Learn the server's epoch, seq and the robot's ack from one re-send, then publish one forged
    (unsigned) frame: the same epoch, ``seq + --jump``, ``--identity`` selecting the robot."""
    t, s = session(args)
    got: list[SelectionUpdate] = []
    ready = threading.Event()

    def learn(sample: object) -> None:
        if not ready.is_set():
            got.append(decode_selection(sample.payload.to_bytes()))  # type: ignore[attr-defined]  # a zenoh.Sample
            ready.set()

    key = f"gazesel/{args.fleet}/robot/{args.robot}/selection"
    sub = s.declare_subscriber(key, learn)
    if not ready.wait(args.seconds):
        say("nothing to learn")
        sys.exit(1)
    sub.undeclare()
    real = got[0]
    seq = min(real.seq + args.jump, (1 << 64) - 1)
    fake = SelectionUpdate(args.fleet, seq, real.stamp, (Assignment(args.robot, args.identity, 99.0),), (),
                           real.epoch, real.ack)
    pub = s.declare_publisher(key)
    time.sleep(0.2)  # let the publisher's declaration reach the robot's session
    pub.put(encode_selection(fake))
    say("forged", epoch=real.epoch, real_seq=real.seq, seq=seq)
    time.sleep(0.5)
    pub.undeclare()
    t.close()


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=("tokens", "flood", "junk", "capture", "replay", "forge"))
    p.add_argument("--size", type=int, default=1 << 20)
    p.add_argument("--connect", required=True)
    p.add_argument("--fleet", default="lab")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--period", type=float, default=0.2)
    p.add_argument("--names", default="", help="comma-separated token names")
    p.add_argument("--robots", type=int, default=60)
    p.add_argument("--identities", type=int, default=5000)
    p.add_argument("--churn", action="store_true")
    p.add_argument("--robot", default="robot_0")
    p.add_argument("--out")
    p.add_argument("--frames")
    p.add_argument("--jump", type=int, default=(1 << 64))
    p.add_argument("--identity", default="Mallory")
    args = p.parse_args()
    modes = {"tokens": tokens, "flood": flood, "junk": junk, "capture": capture, "replay": replay, "forge": forge}
    modes[args.mode](args)


if __name__ == "__main__":
    main()
