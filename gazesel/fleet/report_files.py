"""Score reports as JSON files: one robot's scores for every robot and identity.

The format (used by ``gazesel select`` and for replays)::

    {"robot": "robot_0",
     "robots": ["robot_0", "robot_1", "robot_2"],
     "identities": ["Mary", "Andy", "Bill"],
     "scores": [[95, 20, -1], [72, 48, -1], [15, 90, -1]]}

``scores`` has one row per entry of ``robots`` and one column per entry of
``identities``; values lie in ``[0, 100]`` and negative means "not tracked". Reports
from different robots may list robots and identities in different orders and subsets:
:func:`combine_reports` matches them by name.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_identity, check_robot_id
from ..scoring import MAX_SCORE, NOT_TRACKED

__all__ = ["ReportError", "JsonReport", "parse_report", "load_report", "combine_reports"]


_FLOAT_MAX = sys.float_info.max


class ReportError(ValueError):
    """A report that does not follow the format; the message names the source and the fault."""


@dataclass(frozen=True)
class JsonReport:
    """One robot's score report file (the format above): ``scores[robot, identity]`` by name."""

    robot: str
    robots: tuple[str, ...]
    identities: tuple[str, ...]
    scores: NDArray[np.float64]  # (len(robots), len(identities))
    source: str = "<report>"

    def to_json(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "robots": list(self.robots),
            "identities": list(self.identities),
            "scores": self.scores.tolist(),
        }

    @classmethod
    def from_frame(cls, frame: Any, robot: str) -> JsonReport:
        """One frame's report as ``robot``'s report file: ``frame`` is what a robot's reporter made of
        it (a :class:`gazesel.robot.ReportFrame`, ``RobotStep.report``, or any value with ``robots``,
        ``identities`` and ``scores``)."""
        if getattr(frame, "scores", None) is None:
            raise ValueError("from_frame: expected a report frame with scores (gazesel.robot.ReportFrame), "
                             f"got {type(frame).__name__}")
        return cls(robot, tuple(str(r) for r in frame.robots), tuple(str(i) for i in frame.identities),
                   np.array(frame.scores, dtype=np.float64))


def _names(obj: dict[str, Any], key: str, source: str) -> tuple[str, ...]:
    if key not in obj:
        raise ReportError(f"{source}: missing key {key!r}")
    value = obj[key]
    if not isinstance(value, list):
        raise ReportError(f"{source}: {key!r} must be a list of names, got {json.dumps(value)[:80]}")
    check = check_robot_id if key == "robots" else check_identity
    try:
        for i, x in enumerate(value):
            check(x, f"{key}[{i}]")
    except (TypeError, ValueError) as exc:
        raise ReportError(f"{source}: {exc}") from None
    seen: set[str] = set()
    for x in value:
        if x in seen:
            raise ReportError(f"{source}: {key!r} lists {x!r} more than once")
        seen.add(x)
    return tuple(value)


def parse_report(obj: Any, source: str = "<report>") -> JsonReport:
    """Validate a decoded JSON object as a report; ``ReportError`` names *source* and the fault."""
    if not isinstance(obj, dict):
        raise ReportError(f"{source}: expected a JSON object, got {type(obj).__name__}")
    unknown = sorted(set(obj) - {"robot", "robots", "identities", "scores"})
    if unknown:
        raise ReportError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))}")
    try:
        robot = check_robot_id(obj.get("robot"), "robot")
    except (TypeError, ValueError) as exc:
        raise ReportError(f"{source}: {exc}") from None
    robots = _names(obj, "robots", source)
    identities = _names(obj, "identities", source)
    if "scores" not in obj:
        raise ReportError(f"{source}: missing key 'scores'")
    rows = obj["scores"]
    if not isinstance(rows, list) or len(rows) != len(robots):
        got = f"{len(rows)} rows" if isinstance(rows, list) else type(rows).__name__
        raise ReportError(f"{source}: 'scores' must have one row per robot ({len(robots)}), got {got}")
    out = np.empty((len(robots), len(identities)), dtype=np.float64)
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != len(identities):
            got = f"{len(row)} values" if isinstance(row, list) else type(row).__name__
            raise ReportError(
                f"{source}: scores row {i} ({robots[i]}) must have one value per identity "
                f"({len(identities)}), got {got}"
            )
        for j, v in enumerate(row):
            # compared, not converted: an int beyond the float range is refused, not an OverflowError
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not -_FLOAT_MAX <= v <= _FLOAT_MAX:
                got = json.dumps(v)
                got = got if len(got) <= 60 else f"{got[:40]}... ({len(got)} characters)"
                raise ReportError(f"{source}: scores[{i}][{j}] must be a finite number, got {got}")
            if v > MAX_SCORE:
                raise ReportError(
                    f"{source}: scores[{i}][{j}] ({robots[i]}, {identities[j]}) is {v:g}, "
                    f"above the maximum {MAX_SCORE:g}"
                )
            out[i, j] = v
    return JsonReport(robot, robots, identities, out, source)


def load_report(path: str | os.PathLike[str]) -> JsonReport:
    """Read and validate one report file (JSON decoded by :func:`gazesel._json.read_json_file`)."""
    from .._json import read_json_file

    obj = read_json_file(path, ReportError, max_bytes=16 * 1024 * 1024, what="score report")
    return parse_report(obj, os.fspath(path))


def combine_reports(
    reports: Sequence[JsonReport],
) -> tuple[list[str], list[str], NDArray[np.float64]]:
    """Stack reports by name: ``(robots, identities, matrices (K, R, H))``.

    Robots and identities are the union over all reports, in order of first appearance;
    a pair a report does not mention is ``NOT_TRACKED`` in that report's layer. Two reports
    from the same robot are an error.
    """
    robots: dict[str, int] = {}
    identities: dict[str, int] = {}
    seen: dict[str, str] = {}
    for rep in reports:
        if rep.robot in seen:
            raise ReportError(f"{rep.source}: a second report from robot {rep.robot!r} (first in {seen[rep.robot]})")
        seen[rep.robot] = rep.source
        for r in rep.robots:
            robots.setdefault(r, len(robots))
        for h in rep.identities:
            identities.setdefault(h, len(identities))
    stack = np.full((len(reports), len(robots), len(identities)), NOT_TRACKED, dtype=np.float64)
    for k, rep in enumerate(reports):
        ri = np.array([robots[r] for r in rep.robots], dtype=np.intp)
        hi = np.array([identities[h] for h in rep.identities], dtype=np.intp)
        if ri.size and hi.size:
            stack[k][np.ix_(ri, hi)] = rep.scores
    return list(robots), list(identities), stack
