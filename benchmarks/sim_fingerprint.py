"""The simulation's outcomes on fixed seeds, in full, for comparing two trees of gazesel.

A refactoring must not change what the simulation does. This writes one JSON line per trial, every
field of :class:`gazesel.sim.Outcome` including its trace (the robots' poses, the selection and the
approach states of every frame), for the paper's scenarios a-f with both methods and both noise
presets, and for a change of target, a glance away and a random scene with both methods, so that
two runs can be compared byte for byte::

    PYTHONPATH=/tmp/before .venv/bin/python benchmarks/sim_fingerprint.py /tmp/before.jsonl --seeds 500:504
    .venv/bin/python benchmarks/sim_fingerprint.py /tmp/after.jsonl --seeds 500:504
    cmp /tmp/before.jsonl /tmp/after.jsonl && echo identical

(``/tmp/before`` a ``git worktree`` of the older commit, with the compiled ``.so`` files copied in.)
It takes about 80 s for four seeds on one core.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

from gazesel.sim import paper_scenarios, run
from gazesel.sim.world import change_of_target, glance_away, random_scenario


def _plain(x: Any) -> Any:
    return x.tolist() if hasattr(x, "tolist") else repr(x)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the JSON-lines file to write")
    ap.add_argument("--seeds", default="500:504", metavar="A:B", help="seeds A..B-1 (default: %(default)s)")
    args = ap.parse_args()
    a, b = (int(v) for v in args.seeds.split(":"))
    with open(args.out, "w") as out:
        def write(outcome: Any) -> None:
            out.write(json.dumps(dataclasses.asdict(outcome), default=_plain, sort_keys=True) + "\n")

        for seed in range(a, b):
            for scenario in paper_scenarios().values():
                for method in ("gazesel", "paper"):
                    for noise in ("paper", "measured"):
                        write(run(scenario, seed=seed, noise=noise, method=method))
        for seed in range(a, b):
            for scenario in (change_of_target(), glance_away(), random_scenario(seed)):
                for method in ("gazesel", "paper"):
                    write(run(scenario, seed=seed, noise="paper", method=method))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
