"""``gazesel select REPORT.json...``: aggregate robots' score reports and select."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ._common import CommandError, add_command, argument_error, format_number, format_table

SUMMARY = "aggregate score reports (one per robot) and make the optimal selection"
"""``gazesel --help``: the command in one line."""

DESCRIPTION = """\
Read one score report per robot, average the non-negative scores of each (robot, identity) pair as
the paper's server does, and select robots by identities with the Hungarian algorithm and a
threshold.
"""
"""``gazesel select --help``: what the command does."""


def register(sub: Any) -> None:
    p = add_command(sub, "select", SUMMARY, DESCRIPTION)
    p.add_argument("reports", nargs="+", metavar="REPORT.json", help="score report files, one per robot")
    from ..assign import DEFAULT_THRESHOLD

    p.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD, metavar="T",
                   help="minimum score of a selected pair, 0..100 (default: %(default)g)")
    p.add_argument("--order", choices=("mask", "paper"), default="mask",
                   help="mask: drop sub-threshold pairs before solving (default); paper: solve, then reject")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..assign import select
    from ..fleet.report_files import ReportError, combine_reports, load_report
    from ..scoring import aggregate

    threshold = args.threshold
    try:
        reports = [load_report(path) for path in args.reports]
        robots, identities, stack = combine_reports(reports)
    except ReportError as exc:
        raise CommandError(str(exc)) from None
    try:
        agg = aggregate(stack)
        sel = select(agg, threshold=threshold, order=args.order, robots=robots, identities=identities)
    except ValueError as exc:  # the threshold
        raise argument_error("--threshold", exc) from None

    if args.json:
        out = {
            "aggregate": {"robots": robots, "identities": identities, "scores": agg.tolist()},
            "selection": [{"robot": p.robot, "identity": p.identity, "score": p.score} for p in sel.pairs],
            "unselected_robots": list(sel.unselected_robots),
            "unselected_identities": list(sel.unselected_identities),
            "threshold": sel.threshold,
            "order": sel.order,
        }
        print(json.dumps(out))
        return 0

    print(f"Aggregated scores from {len(reports)} report(s): mean of the non-negative scores, - = not tracked")
    rows = [[r] + [format_number(v) for v in agg[i]] for i, r in enumerate(robots)]
    print(format_table(["robot"] + identities, rows))
    print()
    print(f"Selection (threshold {format_number(sel.threshold)}, order {sel.order})")
    if sel.pairs:
        print(format_table(["robot", "identity", "score"],
                           [[p.robot, p.identity, format_number(p.score)] for p in sel.pairs], align_right_from=2))
    else:
        print("no robot is selected")
    print(f"unselected robots: {', '.join(map(str, sel.unselected_robots)) or '-'}")
    print(f"unselected identities: {', '.join(map(str, sel.unselected_identities)) or '-'}")
    return 0
