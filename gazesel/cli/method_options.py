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

__all__ = ["add_method_arguments", "add_perception_arguments", "apply_perception_arguments", "perception_runtime",
           "method_from_args", "print_and_exit"]


def add_method_arguments(parser: Any) -> None:
    """Add ``--method`` and ``--print-method`` to ``parser`` (an argparse parser or group)."""
    parser.add_argument("--method", default="gazesel", metavar="paper|gazesel|FILE",
                        help="the selection method: gazesel's (default), the paper's, or a method file "
                             "(.json/.toml, see gazesel.methods); the flags below override its fields")
    parser.add_argument("--print-method", action="store_true",
                        help="print the effective method (after the flags) as one JSON object and exit")


def add_perception_arguments(parser: Any) -> None:
    """Add ``--detect-every``, ``--workers`` and ``--follow`` (the perception's run-time choices)."""
    parser.add_argument("--detect-every", type=int, default=None, metavar="N",
                        help="with --workers 0: a full-frame detection every N frames (default: the method's, 10 "
                             "for gazesel's, 1 for the paper's); with workers the search runs whenever its worker is "
                             "free")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes for the full-frame search and the embeddings, so that no frame waits "
                             "for them (default: 2; 0 for a method with a full-frame detection every frame, such as "
                             "the paper's); 0: everything in this process, in order, each frame holding its own "
                             "search and embeddings (deterministic; for frame-exact offline runs, see "
                             "docs/performance.md)")
    parser.add_argument("--follow", choices=("detect", "refit"), default=None,
                        help="follow a face between searches by refitting its landmarks (gazesel's) or by "
                             "re-detecting it in its region every frame (default: the method's)")


def _workers(args: argparse.Namespace) -> int | None:
    """``--workers`` checked against the range of ``PerceptionRuntime.workers`` (``None``: not given)."""
    from .._validate import field_range
    from ..vision.runtime import PerceptionRuntime

    value = getattr(args, "workers", None)
    if value is None:
        return None
    try:
        checked: int = field_range(PerceptionRuntime, "workers").check(value, "--workers")
    except (TypeError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    return checked


def apply_perception_arguments(args: argparse.Namespace, method: Any) -> Any:
    """``method`` with ``--detect-every`` and ``--follow`` applied (clear errors for bad values);
    ``--workers`` is checked here too, and taken by :func:`perception_runtime`."""
    from dataclasses import replace

    from .._validate import field_range
    from ..vision.config import PerceptionConfig

    _workers(args)
    changes: dict[str, Any] = {}
    if args.detect_every is not None:  # the field's own range (the one the constructor and method files check)
        try:
            changes["detect_every"] = field_range(PerceptionConfig, "detect_every").check(args.detect_every,
                                                                                         "--detect-every")
        except (TypeError, ValueError) as exc:
            raise CommandError(str(exc)) from None
    if args.follow is not None:
        changes["follow"] = args.follow
    return method.replace(perception=replace(method.perception, **changes)) if changes else method


def perception_runtime(args: argparse.Namespace, method: Any, *, from_file: bool = False) -> Any:
    """The :class:`~gazesel.vision.runtime.PerceptionRuntime` that ``--workers`` asks for (default:
    :meth:`~gazesel.vision.runtime.PerceptionRuntime.default_for` ``method``'s perception), for frames
    read from a file faster than a camera gives them when ``from_file`` (its ``for_file()``)."""
    from dataclasses import replace

    from ..vision.runtime import PerceptionRuntime

    runtime = PerceptionRuntime.default_for(method.perception)
    workers = _workers(args)
    if workers is not None:
        runtime = replace(runtime, workers=workers)
    return runtime.for_file() if from_file else runtime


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
