"""``gazesel serve``: the central selection server on Zenoh."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from typing import Any

from ._common import CommandError, add_command, argument_error, format_number

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def add_zenoh_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--zenoh-config", metavar="FILE",
                   help="a full Zenoh JSON5 configuration (e.g. TLS); the options here override it")
    p.add_argument("--lease-ms", type=int, default=1000, metavar="MS",
                   help="Zenoh link lease: a silent peer is dropped after this long (default: %(default)s)")
    p.add_argument("--multicast", action="store_true", help="enable Zenoh multicast scouting (off by default)")


def load_secret_arg(path: str | None) -> bytes | None:
    if path is None:
        return None
    from ..fleet.messages import load_secret

    try:
        return load_secret(path)
    except ValueError as exc:
        raise CommandError(f"--secret-file: {exc}") from None


def install_stop_handlers(stop: threading.Event) -> Any:
    """SIGINT and SIGTERM set ``stop``; returns a function that restores the previous handlers."""
    def handler(signum: int, frame: Any) -> None:
        stop.set()

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for sig, h in old.items():
            signal.signal(sig, h)

    return restore


SUMMARY = "run the central selection server (Zenoh)"
"""``gazesel --help``: the command in one line."""

DESCRIPTION = """\
Receive the robots' score reports over Zenoh, average them, select robots by identities (Hungarian
algorithm with a threshold) and tell each robot who selected it. Prints each change of the selection
and a counters summary at exit (SIGINT/SIGTERM).
"""
"""``gazesel serve --help``: what the command does."""


def register(sub: Any) -> None:
    from ..fleet.server import DECISIONS, DEFAULT_MAX_IDENTITIES, DEFAULT_MAX_ROBOTS, DEFAULT_TTL
    from .method_options import add_method_arguments

    p = add_command(sub, "serve", SUMMARY, DESCRIPTION)
    p.add_argument("--fleet", default="default", help="fleet id (default: %(default)s)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"Zenoh endpoint to listen on, repeatable (default: {DEFAULT_LISTEN})")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to (e.g. a router)")
    p.add_argument("--ttl", type=float, default=None, metavar="S",
                   help=f"a robot's report expires after S seconds (default: the method's server.ttl, {DEFAULT_TTL:g})")
    add_method_arguments(p)
    p.add_argument("--decision", choices=DECISIONS, default=None,
                   help="belief: accumulate each person's evidence over time and select at --level; score: "
                        "select on each step's mean score and --threshold (default: the method's; gazesel: "
                        "belief, paper: score)")
    p.add_argument("--level", type=float, default=None, metavar="P",
                   help="with --decision belief: the probability, in (0.5, 1), at which a pair is selected "
                        "(default: the method's)")
    p.add_argument("--threshold", type=float, default=None, metavar="T",
                   help="with --decision score: minimum score of a selected pair, 0..100 (default: the method's, 80)")
    p.add_argument("--order", choices=("mask", "paper"), default=None,
                   help="with --decision score: mask: drop sub-threshold pairs before solving; paper: solve, "
                        "then reject (default: the method's; gazesel: mask, paper: paper)")
    p.add_argument("--hysteresis", type=float, default=None, metavar="H",
                   help="with --decision score: favour the current selection by H score points, 0: off "
                        "(default: the method's; gazesel: 10, paper: 0)")
    p.add_argument("--max-age", type=float, default=None, metavar="S",
                   help="reject reports whose stamp is more than S s from the server clock "
                        "(default: the method's server.max_age, by default the TTL; 'inf' = off)")
    p.add_argument("--secret-file", metavar="K", help="shared secret: only reports with a valid HMAC tag are accepted")
    p.add_argument("--record", metavar="RUN.mcap", help="record accepted reports and selections to an MCAP file")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: run until a signal)")
    p.add_argument("--json", action="store_true", help="print one JSON line per change")
    p.add_argument("--stats", type=float, default=5.0, metavar="S",
                   help="with --json, print the counters (rejections by reason) as a 'stats' line every S seconds "
                        "(default: %(default)g; 0: only at exit)")
    p.add_argument("--max-identities", type=int, default=DEFAULT_MAX_IDENTITIES, metavar="N",
                   help="reject reports that list more than N identities (default: %(default)s)")
    p.add_argument("--max-robots", type=int, default=DEFAULT_MAX_ROBOTS, metavar="N",
                   help="reject reports that score more than N robots, and new robots or liveliness tokens "
                        "while N are held (default: %(default)s)")
    p.add_argument("--ros2", action="store_true",
                   help="also publish every selection on /gazesel/selection and each robot's own entry on "
                        "/<robot>/gazesel/assignment (ROS 2, reliable and transient-local; the 'ros2' extra; "
                        "see docs/ros2.md)")
    p.add_argument("--ros-domain", type=int, default=None, metavar="N",
                   help="DDS domain of --ros2 (default: ROS_DOMAIN_ID, else 0; the network from CYCLONEDDS_URI)")
    p.add_argument("--ros-frame", default="map", metavar="FRAME",
                   help="the world frame named in the --ros2 messages' headers (default %(default)s)")
    add_foxglove_argument(p)
    add_zenoh_arguments(p)
    p.set_defaults(func=run)


def add_foxglove_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--foxglove", metavar="[HOST:]PORT",
                   help="also serve the fleet as a 3D scene to Foxglove over WebSocket (host default 127.0.0.1; "
                        "port 0: any free port, printed on stderr; the 'viz' extra; see docs/visualisation.md)")


def viz_module(flag: str | None) -> Any:
    """:mod:`gazesel.viz.foxglove`, or ``None`` without the ``viz`` extra; with ``flag`` (the option that
    needs it) its absence ends the command with one line naming the extra."""
    try:
        from ..viz import foxglove as fox
    except ImportError:
        if flag is None:
            return None
        raise CommandError(f"{flag}: needs the 'viz' extra (foxglove-sdk): pip install 'gazesel[viz]'") from None
    return fox


def foxglove_sink(args: argparse.Namespace) -> Any:
    """The checked ``--foxglove`` live sink (not open yet), or ``None`` without the flag."""
    text = getattr(args, "foxglove", None)
    if text is None:
        return None
    from ..viz.endpoint import parse_endpoint

    try:
        host, port = parse_endpoint(text)
    except ValueError as exc:
        raise CommandError(f"--foxglove: {exc}") from None
    fox = viz_module("--foxglove")
    return fox.LiveSink(host, port)


def open_foxglove(sink: Any, command: str) -> None:
    """Start the live sink: a port in use or a host that cannot be bound is one line, exit 2."""
    if sink is None:
        return
    from ..viz.foxglove import VizError

    try:
        sink.open()
    except VizError as exc:
        raise CommandError(f"--foxglove: {exc}") from None
    print(f"gazesel {command}: foxglove on ws://{sink.host}:{sink.port}", file=sys.stderr, flush=True)


def stats_json(server: Any, now: float) -> str:
    """The periodic ``--json`` line: ``{"stats": counters, "time": unix seconds}``."""
    return json.dumps({"stats": server.counters.as_dict(), "time": round(now, 3)})


def _ros2_domain(args: argparse.Namespace) -> int | None:
    """The DDS domain of ``--ros2`` (``None`` without it); one-line errors naming the flag or the extra."""
    if not getattr(args, "ros2", False):
        return None
    from ..ros2.dds import domain_id, require_cyclonedds

    try:
        require_cyclonedds()
    except ImportError as exc:
        raise CommandError(f"--ros2: {exc}") from None
    frame = args.ros_frame
    if not isinstance(frame, str) or not frame or frame.startswith("/") or any(c.isspace() for c in frame):
        raise CommandError(f"--ros-frame: expected a tf frame name (no leading '/', no spaces), got {frame!r}")
    try:
        return domain_id(args.ros_domain)
    except ValueError as exc:
        if args.ros_domain is None:
            raise CommandError(str(exc)) from None
        raise CommandError(f"--ros-domain: {str(exc).split(': ', 1)[1]}") from None


def format_update(upd: Any) -> str:
    pairs = ", ".join(f"{e.robot} <- {e.identity} ({format_number(e.score)})" for e in upd.entries if e.identity)
    return f"seq {upd.seq}: {pairs or 'no robot is selected'}; alive: {', '.join(upd.alive) or '-'}"


def update_json(upd: Any) -> str:
    from ..viz.scene import selection_json

    return json.dumps(selection_json(upd))


def effective_method(args: argparse.Namespace) -> Any:
    """``--method`` with ``--decision``, ``--level``, ``--order``, ``--threshold``, ``--hysteresis``,
    ``--ttl`` and ``--max-age`` applied (so ``--print-method`` shows them)."""
    from .method_options import method_from_args

    method = method_from_args(args)
    flags = ("decision", "level", "order", "threshold", "hysteresis", "ttl", "max_age")
    changes = {k: v for k in flags if (v := getattr(args, k, None)) is not None}
    try:
        return method.replace(server=changes) if changes else method
    except (TypeError, ValueError) as exc:  # the message starts with the field: name its flag
        field = str(exc).split(":", 1)[0].removeprefix("server.")
        raise argument_error(f"--{field.replace('_', '-')}", exc, name=f"server.{field}") from None


def run(args: argparse.Namespace) -> int:
    from ..fleet.messages import check_name
    from ..fleet.nodes import ServerNode
    from ..fleet.recording import Recorder, RecordingError
    from ..fleet.server import SelectionServer
    from ..fleet.transport.base import NotConnected
    from ..fleet.transport.zenoh_transport import ZenohConfig, ZenohTransport
    from .method_options import print_and_exit

    method = effective_method(args)
    if print_and_exit(args, method):
        return 0
    secret = load_secret_arg(args.secret_file)
    ros_domain = _ros2_domain(args)
    for flag, n in (("--max-identities", args.max_identities), ("--max-robots", args.max_robots)):
        if n < 1:
            raise CommandError(f"{flag}: expected a positive integer, got {n}")
    selection = method.server
    try:
        check_name(args.fleet, "--fleet")
        server = SelectionServer(
            args.fleet, selection, liveliness=True,
            max_identities=args.max_identities, max_robots=args.max_robots,
        )
        config = ZenohConfig(mode="peer", listen=tuple(args.listen or [DEFAULT_LISTEN]), connect=tuple(args.connect),
                             multicast_scouting=args.multicast, lease_ms=args.lease_ms, config_file=args.zenoh_config)
        config.to_zenoh()  # the configuration file and every key are checked before anything starts
    except (TypeError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    if args.duration is not None and not args.duration > 0:
        raise CommandError(f"--duration: expected a positive number of seconds, got {args.duration}")
    if not (math.isfinite(args.stats) and args.stats >= 0.0):
        raise CommandError(f"--stats: expected a finite number of seconds >= 0 (0: only at exit), got {args.stats}")
    live = foxglove_sink(args)
    fox = viz_module("--foxglove" if live is not None else None) if live is not None or args.record else None

    ros_dp = sel_pub = None
    stop = threading.Event()
    restore = install_stop_handlers(stop)
    transport = ZenohTransport(config)
    recorder = Recorder(args.record, server) if args.record else None
    sview = None
    try:
        open_foxglove(live, "serve")
        try:
            transport.open(wait=5.0)
        except (NotConnected, ValueError) as exc:
            raise CommandError(str(exc), 1) from None
        if recorder is not None:
            try:
                recorder.open()
            except RecordingError as exc:
                raise CommandError(f"--record: {exc}", 1) from None
        if fox is not None:  # the scene to the viewer and into the recording (the same messages)
            sinks = ([live] if live is not None else []) + ([fox.RecorderSink(recorder)] if recorder else [])
            sview = fox.ServerView(server, fox.FoxgloveView(sinks))
        if ros_domain is not None:
            from ..ros2 import Ros2Participant
            from ..ros2.selection import SelectionPublisher

            ros_dp = Ros2Participant(ros_domain)
            try:
                ros_dp.open()
            except ConnectionError as exc:
                raise CommandError(f"--ros2: {exc}", 1) from None
            sel_pub = SelectionPublisher(ros_dp, frame_id=args.ros_frame)
            sel_pub.open()
        node = ServerNode(server, transport.server(args.fleet), secret=secret)
        node.open()
        print(f"gazesel serve: fleet {args.fleet!r} listening on {', '.join(config.listen)}",
              file=sys.stderr, flush=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        every = args.stats if args.json and args.stats > 0 else math.inf
        next_stats = time.monotonic() + every
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            try:
                updates = node.step(0.05)
            except RecordingError as exc:  # e.g. the disk is full: what is recorded stays readable
                raise CommandError(f"--record: {exc}", 1) from None
            for upd in updates:
                print(update_json(upd) if args.json else format_update(upd), flush=True)
                if sel_pub is not None:
                    sel_pub.publish(upd)
            if sview is not None:
                try:
                    sview.step()
                except RecordingError as exc:
                    raise CommandError(f"--record: {exc}", 1) from None
            if time.monotonic() >= next_stats:
                next_stats = time.monotonic() + every
                print(stats_json(server, time.time()), flush=True)
    finally:
        if sel_pub is not None:
            sel_pub.close()
        if ros_dp is not None:
            ros_dp.close()
        transport.close()
        if live is not None:
            live.close()
        if recorder is not None:
            recorder.close()
        restore()
    summary = server.counters.as_dict()
    if args.json:
        print(json.dumps({"counters": summary}), flush=True)
    else:
        rej = ", ".join(f"{k} {v}" for k, v in summary["rejected"].items() if v) or "none"
        print(f"received {summary['received']}, accepted {summary['accepted']}, rejected: {rej}; "
              f"updates {summary['updates']}; compute median {summary['compute_median_ms']:.3f} ms, "
              f"max {summary['compute_max_ms']:.3f} ms over {summary['computes']}", flush=True)
    return 0
