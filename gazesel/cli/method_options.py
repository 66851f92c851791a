"""``--method`` and ``--print-method``: one definition for every command that runs the method.

``gazesel robot``, ``serve`` and ``track`` take ``--method paper|gazesel|FILE`` (default
``gazesel``; a FILE is a method saved with :meth:`gazesel.methods.Method.to_dict`, JSON or
TOML) and ``--print-method``, which prints the effective method (after the command's own
flags, e.g. ``--hysteresis`` or ``--detect-every``, are applied) as one JSON object and exits 0.
"""

from __future__ import annotations

import argparse
from typing import Any

from ._common import CommandError

__all__ = ["add_method_arguments", "method_from_args", "print_and_exit"]


def add_method_arguments(parser: Any) -> None:
    """Add ``--method`` and ``--print-method`` to ``parser`` (an argparse parser or group)."""
    parser.add_argument("--method", default="gazesel", metavar="paper|gazesel|FILE",
                        help="the selection method: gazesel's (default), the paper's, or a method file "
                             "(.json/.toml, see gazesel.methods); the flags below override its fields")
    parser.add_argument("--print-method", action="store_true",
                        help="print the effective method (after the flags) as one JSON object and exit")


def method_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~gazesel.methods.Method` that ``--method`` names (a clear error otherwise)."""
    from ..methods import resolve_method

    try:
        return resolve_method(args.method)
    except (ValueError, OSError, TypeError) as exc:
        raise CommandError(f"--method: {exc}") from None


def print_and_exit(args: argparse.Namespace, method: Any) -> bool:
    """With ``--print-method``: print ``method`` and return ``True`` (the command returns 0)."""
    if not getattr(args, "print_method", False):
        return False
    from ..methods import print_method

    print_method(method)
    return True
