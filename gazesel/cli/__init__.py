"""The ``gazesel`` command line: a thin front end over the library.

Each sub-command lives in its own module ``gazesel.cli.<name>`` that defines
``register(subparsers)``; heavy libraries are imported inside the command, never here,
so ``gazesel --help`` stays fast and works without the optional extras.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence

from ._common import CommandError

__all__ = ["main", "build_parser", "COMMANDS", "CommandError"]

COMMANDS = ("select", "faces", "enroll", "track", "serve", "robot", "replay", "demo")
"""Sub-command modules, in the order ``--help`` lists them (missing ones are skipped)."""


def build_parser() -> argparse.ArgumentParser:
    """The ``gazesel`` argument parser with one sub-command per module of :data:`COMMANDS`."""
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="gazesel",
        description="Select one of several robots by looking at it (multi-human multi-robot gaze selection).",
    )
    parser.add_argument("--version", action="version", version=f"gazesel {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        modname = f"{__name__}.{name}_cmd"
        if importlib.util.find_spec(modname) is None:
            continue
        importlib.import_module(modname).register(sub)
    parser.set_defaults(_subparsers=sub.choices)
    return parser


def _parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """``parse_args``, but an unknown option is reported by the sub-command's own parser.

    Plain argparse reports ``gazesel select --bogus`` with the top-level usage and
    ``gazesel: error``, which does not say which command rejected it nor show its usage.
    """
    args, extra = parser.parse_known_args(argv)
    if extra:
        sub = getattr(args, "_subparsers", {}).get(getattr(args, "command", None))
        (sub or parser).error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 failure, 2 bad input or usage)."""
    parser = build_parser()
    args = _parse(parser, argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as exc:
        print(f"gazesel {args.command}: error: {exc}", file=sys.stderr)
        return exc.status
    except ImportError as exc:  # an optional extra is not installed; the message names it
        print(f"gazesel {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gazesel {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `gazesel select ... | head`
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
