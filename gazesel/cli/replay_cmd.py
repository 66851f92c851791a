"""``gazesel replay RUN.mcap``: recompute a recorded run's selections offline."""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
from typing import Any

from ._common import CommandError, add_command, argument_error

_MCAP_MAGIC = b"\x89MCAP0\r\n"


SUMMARY = "recompute the selections of a recorded run (gazesel serve --record) and report differences"
"""``gazesel --help``: the command in one line."""

DESCRIPTION = """\
Feed the accepted reports and liveliness changes of an MCAP recording, at their recorded times, to a
fresh server with the recorded settings (or the ones given here) and compare its selections with the
recorded ones. Exit status: 0 if identical, 1 if not, 2 if the file is not a readable recording (or
an option is bad), 3 if parts of it were damaged and skipped (each is named on stderr; the rest was
compared). A recording cut short (its server was killed) is compared up to the break, with a
warning.
"""
"""``gazesel replay --help``: what the command does."""


def register(sub: Any) -> None:
    from ..fleet.server import DECISIONS
    from .serve_cmd import add_foxglove_argument

    p = add_command(sub, "replay", SUMMARY, DESCRIPTION)
    p.add_argument("recording", metavar="RUN.mcap", help="a recording of gazesel serve --record")
    p.add_argument("--decision", choices=DECISIONS, default=None, help="override the recorded decision")
    p.add_argument("--level", type=float, default=None, metavar="P", help="override the recorded belief level")
    p.add_argument("--threshold", type=float, default=None, metavar="T", help="override the recorded threshold")
    p.add_argument("--order", choices=("mask", "paper"), default=None, help="override the recorded order")
    p.add_argument("--hysteresis", type=float, default=None, metavar="H", help="override the recorded hysteresis")
    p.add_argument("--ttl", type=float, default=None, metavar="S", help="override the recorded TTL")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_foxglove_argument(p)
    p.add_argument("--speed", type=float, default=None, metavar="X",
                   help="with --foxglove: play the recording at X times its recorded clock "
                        "(default 1: wall-clock speed)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..fleet.recording import replay

    overrides = {k: getattr(args, k) for k in ("decision", "level", "threshold", "order", "hysteresis", "ttl")
                 if getattr(args, k) is not None}
    _check_mcap(args.recording)
    live = pacer = None
    if args.speed is not None and args.foxglove is None:
        raise CommandError("--speed: needs --foxglove (without a viewer the replay runs as fast as it can)")
    if args.speed is not None and not (math.isfinite(args.speed) and args.speed > 0):
        raise CommandError(f"--speed: expected a positive finite factor of the recorded clock, got {args.speed}")
    from .serve_cmd import foxglove_sink, open_foxglove

    live = foxglove_sink(args)
    try:
        if live is not None:
            from ..viz.foxglove import FoxgloveView, ReplayView

            open_foxglove(live, "replay")
            pacer = ReplayView(FoxgloveView([live]), speed=args.speed or 1.0)
        res = _replay(args, overrides, replay, pacer)
        if pacer is not None:
            pacer.finish()
    finally:
        if live is not None:
            live.close()
    return _report(args, res)


def _replay(args: argparse.Namespace, overrides: dict[str, Any], replay: Any, pacer: Any) -> Any:
    from ..fleet.recording import RecordingError

    try:
        return replay(args.recording, observe=pacer, **overrides)
    except RecordingError as exc:
        raise CommandError(str(exc), 2) from None
    except (TypeError, ValueError) as exc:
        name = str(exc).split(":", 1)[0]
        if name in overrides:  # an override given here: name its flag
            raise argument_error(f"--{name}", exc) from None
        raise CommandError(_cut(f"recorded settings: {exc}"), 2) from None
    except (OSError, struct.error, EOFError) as exc:  # the MCAP reader on a damaged file
        raise CommandError(
            f"{args.recording}: not a readable MCAP recording ({type(exc).__name__}: {exc})", 2) from None


def _report(args: argparse.Namespace, res: Any) -> int:
    truncated = bool(getattr(res, "truncated", False))
    note = str(getattr(res, "note", "") or "")
    damaged = list(getattr(res, "damaged", []))
    for line in damaged:  # one line per damaged part that was skipped
        print(f"gazesel replay: error: {line}", file=sys.stderr)
    if truncated:  # a recording cut short: say so, whatever the comparison found
        print(f"gazesel replay: warning: {note or 'the recording is cut short'}", file=sys.stderr)
    count = max(res.difference_count, len(res.differences))
    if args.json:
        print(json.dumps({
            "reports": res.reports, "recorded_updates": res.recorded_updates,
            "replayed_updates": res.replayed_updates, "identical": res.ok, "differences": res.differences,
            "difference_count": count, "truncated": truncated, "note": note, "damaged": damaged,
            "messages": res.messages,
        }))
    else:
        print(f"{res.messages} messages read: {res.reports} reports, {res.recorded_updates} recorded updates; "
              f"{res.replayed_updates} updates recomputed")
        upto = " up to the break" if truncated else ""
        if damaged:
            upto += " in the parts that could be read"
        if res.ok and res.recorded_updates == 0:
            print(f"nothing to compare: no selection was recorded{upto}")
        elif res.ok:
            print(f"identical{upto}: every recorded selection was reproduced")
        else:
            print(f"{count} difference(s){upto}:")
            for d in res.differences[:50]:
                print(f"  {d}")
            if count > 50:
                print(f"  ... and {count - 50} more")
    if damaged:
        return 3
    return 0 if res.ok else 1


def _cut(text: str, limit: int = 300) -> str:
    """An error line with any long value in it cut (a recorded setting can be 100 KB)."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _check_mcap(path: str) -> None:
    """One clear line for what is not an MCAP file at all (the reader would fail obscurely)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(_MCAP_MAGIC))
    except OSError:
        return  # replay() reports unreadable paths with their reason
    if head != _MCAP_MAGIC:
        what = "it is empty" if not head else f"it starts with {head!r}"
        raise CommandError(f"{path}: not an MCAP recording ({what}; expected one written by gazesel serve --record)", 2)
