"""Helpers shared by the sub-commands: errors that end a command, table printing."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["CommandError", "argument_error", "format_number", "format_table"]


class CommandError(Exception):
    """Ends a command with one line on stderr (no traceback) and exit ``status``."""

    def __init__(self, message: str, status: int = 2) -> None:
        super().__init__(message)
        self.status = status


def argument_error(flag: str, exc: BaseException, name: str | None = None, status: int = 2) -> CommandError:
    """``CommandError("--flag: <message>")`` from a library error about parameter ``name``.

    Library errors start with the parameter's name (``"threshold: expected ..."``); on the
    command line the flag names it already, so the duplicate prefix is dropped:
    ``--threshold: expected a number in [0, 100], got -5.0``.
    """
    message = str(exc)
    prefix = f"{name if name is not None else flag.lstrip('-').replace('-', '_')}: "
    if message.startswith(prefix):
        message = message[len(prefix):]
    return CommandError(f"{flag}: {message}", status)


def format_number(value: float, digits: int = 2) -> str:
    """``94.0`` -> ``94``, ``71.456`` -> ``71.46``; negatives (not tracked) -> ``-``."""
    if value < 0:
        return "-"
    if not math.isfinite(value):
        return str(value)
    text = f"{value:.{digits}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def format_table(header: Sequence[Any], rows: Sequence[Sequence[Any]], align_right_from: int = 1) -> str:
    """An aligned plain-text table: first ``align_right_from`` columns left, the rest right."""
    cells = [[str(c) for c in header]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = []
    for r in cells:
        parts = [
            c.ljust(w) if i < align_right_from else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        lines.append("  ".join(parts).rstrip())
    return "\n".join(lines)


def add_command(sub: Any, name: str, summary: str, description: str) -> Any:
    """Add the sub-command ``name`` to ``sub`` (argparse's sub-parsers): ``summary`` is its line in
    ``gazesel --help``, ``description`` (a module's ``DESCRIPTION``, any line breaks) its
    ``gazesel NAME --help`` text, wrapped by argparse. Returns the new parser."""
    return sub.add_parser(name, help=summary, description=" ".join(description.split()))
