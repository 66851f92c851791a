"""The time a real perception takes to report a face that came into view: the simulated sensor's delay.

On a real robot a face that comes into view is not reported at once: the full-frame search
finds it some frames later ("found": the first output with its track), and its first
identity observation (an embedding) comes later still; only then do the tracker's votes
accumulate. :class:`NamingDelay` holds that delay as an empirical distribution in seconds,
measured on a live 30 fps camera clock by ``benchmarks/time_to_name.py`` (docs/performance.md,
"Time to a named face on a live camera"), and :class:`~gazesel.sim.sensor.SensorModel` draws
from it once per *sighting*:

* A sighting of a person by a robot starts at the first frame in which the sensor detects
  them after they went undetected (out of view, turned away, or missed) for at least
  ``forget_after`` consecutive frames of that robot: the tracker's ``remove_after``, after
  which a real robot's track for them is gone and its search has to find them anew. (The
  first detection of a run starts a sighting too.) A shorter gap keeps the sighting: the
  track survives it on a real robot.
* One measured face is drawn for the sighting (the two times of one face stay paired):
  ``found_s`` after the sighting's start the face is first reported; until then it is left
  out of the observations, as a miss. From then on it is reported with a box and a pose but
  without an identity observation (``Observation.observed`` false: no observation, not an
  "unknown" vote, so the tracker's identity window is not filled) until ``first_embedding_s``
  after it was found; from then on it carries votes as without a delay.

The tracker's own part (``confirm_after``, the votes over its window) then runs as on a real
robot, so the simulated time to a confirmed and to a named face is the found delay plus the
tracker's part, as ``benchmarks/time_to_name.py`` decomposes it.

The delay belongs to the perception, not to the noise: :func:`delay_for` gives a method whose
perception is the paper's (:data:`gazesel.methods.PAPER`'s ``perception``: a full-frame
detection and an embedding of every face every frame) :data:`PAPER_DELAY`, and every other
method (:data:`~gazesel.methods.GAZESEL`, a user's method file on gazesel's base, or any
changed perception) :data:`GAZESEL_DELAY`, the default method's. :func:`gazesel.sim.run`
uses it unless given ``delay``; :data:`NO_DELAY` is the old, instant sensor.

Updating the presets after a change to the vision layer is one command each::

    nice -n 5 .venv/bin/python benchmarks/time_to_name.py --faces 3 --sizes 90 --loads idle \\
        --methods workers paper --frames 1500 --json /tmp/ttn.json
    .venv/bin/python benchmarks/sim_delay.py --table /tmp/ttn.json   # prints the new MEASURED table

and the printed ``MEASURED = {...}`` replaces the one below.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "NamingDelay",
    "NO_DELAY",
    "GAZESEL_DELAY",
    "PAPER_DELAY",
    "DELAY_PRESETS",
    "MEASURED",
    "get_delay",
    "delay_for",
]


def _samples(value: Any, name: str) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ValueError(f"{name}: expected a sequence of seconds, got {type(value).__name__}")
    out: list[float] = []
    for i, v in enumerate(value):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name}[{i}]: expected a number of seconds, got {v!r}"[:160])
        x = float(v)
        if not math.isfinite(x) or x < 0.0:
            raise ValueError(f"{name}[{i}]: expected a finite number of seconds >= 0, got {x!r}")
        out.append(x)
    if not out:
        raise ValueError(f"{name}: expected at least one sample (seconds), got none")
    return tuple(out)


@dataclass(frozen=True)
class NamingDelay:
    """An empirical distribution of the delay before a face that came into view is reported.

    ``found_s[i]`` and ``first_embedding_s[i]`` are one measured face's times (seconds,
    finite, >= 0): from its appearance to the first output with its track, and from then to
    the first output whose track has an identity observation. A draw takes one face ``i``
    uniformly, so the two stay paired; both sequences must be equally long and not empty
    (a ``ValueError`` names the field otherwise). ``name`` labels it (outcomes, reports);
    ``source`` says where the numbers come from.
    """

    name: str
    found_s: tuple[float, ...]
    first_embedding_s: tuple[float, ...]
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}"[:160])
        found = _samples(self.found_s, "found_s")
        first = _samples(self.first_embedding_s, "first_embedding_s")
        if len(found) != len(first):
            raise ValueError(f"first_embedding_s: expected one sample per found_s sample ({len(found)}, paired by "
                             f"face), got {len(first)}")
        object.__setattr__(self, "found_s", found)
        object.__setattr__(self, "first_embedding_s", first)

    @classmethod
    def from_frames(cls, name: str, found: Sequence[float], first_embedding: Sequence[float], *, fps: float,
                    source: str = "") -> NamingDelay:
        """From per-face counts of frames of an ``fps`` camera clock (``benchmarks/time_to_name.py``)."""
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps: expected a positive frame rate (Hz), got {fps!r}")
        return cls(name, tuple(float(f) / fps for f in _samples(found, "found")),
                   tuple(float(f) / fps for f in _samples(first_embedding, "first_embedding")), source)

    @property
    def is_zero(self) -> bool:
        """No delay at all (every sample 0): the sensor reports a face in the frame it becomes visible."""
        return not any(self.found_s) and not any(self.first_embedding_s)

    def draw(self, rng: np.random.Generator) -> tuple[float, float]:
        """One sighting's ``(found, first embedding)`` seconds: one measured face, drawn uniformly."""
        i = int(rng.integers(len(self.found_s)))
        return self.found_s[i], self.first_embedding_s[i]

    def quantile(self, q: float, part: str = "found_s") -> float:
        """The ``q`` quantile (nearest rank) of ``found_s``, ``first_embedding_s`` or ``"first_observation_s"``
        (their sum per face: appearance to the first identity observation), seconds."""
        if part == "first_observation_s":
            v = sorted(a + b for a, b in zip(self.found_s, self.first_embedding_s, strict=True))
        elif part in ("found_s", "first_embedding_s"):
            v = sorted(getattr(self, part))
        else:
            raise ValueError(f"part: expected 'found_s', 'first_embedding_s' or 'first_observation_s', got {part!r}")
        return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]


NO_DELAY = NamingDelay("none", (0.0,), (0.0,), source="instant: every visible face is reported with a vote at once")
"""No delay: the simulated sensor as before issue 29 (a face is reported with its vote in the
frame it becomes visible). Tests that pin instant observation use it explicitly."""

# ------------------------------------------------------------------------- the measured table
# Frames of the 30 fps live clock from each face's appearance (3 faces 90 px wide, idle, both cores),
# printed by `python benchmarks/sim_delay.py --table /tmp/ttn.json` (main() below) from
#   nice -n 5 .venv/bin/python benchmarks/time_to_name.py --faces 3 --sizes 90 --loads idle \
#       --methods workers paper --frames 1500 --json /tmp/ttn.json
# found: appearance -> first output with the face's track; first_embedding: found -> first output
# whose track has an identity observation; confirmed / named: appearance -> (kept for comparison).
# This table: 2026-12-25 07:32 UTC, commit 2e439a6 (the quick searches on a free embedding
# worker, scheduler.QUICK_EVERY), the shared 2-core VM at load 1.4-2.1 (docs/experiments/sim-delay.md:
# the a-f runs there used the table of 6ce202a, found 0.27 s and first embedding 0.50 s median).
MEASURED: dict[str, dict[str, Any]] = {
    "gazesel": {
        "fps": 30.0,
        "source": 'time_to_name.py workers, idle, 3 faces 90 px: 30 faces (0 never found or embedded)',
        "found": (5, 5, 5, 3, 3, 4, 5, 2, 2, 2, 3, 4, 5, 5, 5, 4, 5, 4, 3, 5, 5, 4, 3, 3, 5, 5, 5, 3, 4, 3),
        "first_embedding": (4, 4, 4, 4, 5, 5, 5, 4, 6, 5, 5, 3, 4, 4, 3, 5, 6, 5, 6, 4, 6, 4, 4, 6, 4, 4, 4, 3,
            4, 4),
        "confirmed": (9, 9, 9, 7, 7, 8, 9, 6, 6, 6, 7, 7, 9, 9, 8, 8, 9, 8, 7, 9, 9, 8, 7, 7, 9, 9, 9, 6, 8, 7),
        "named": (9, 9, 9, 7, 8, 9, 10, 6, 8, 7, 8, 7, 9, 9, 8, 9, 11, 9, 9, 9, 11, 8, 7, 9, 9, 9, 9, 6, 8, 7),
    },
    "paper": {
        "fps": 30.0,
        "source": 'time_to_name.py paper, idle, 3 faces 90 px: 30 faces (0 never found or embedded)',
        "found": (12, 15, 21, 7, 10, 13, 8, 11, 17, 9, 15, 18, 12, 13, 21, 9, 12, 21, 11, 13, 20, 7, 11, 17, 8,
            16, 12, 10, 14, 26),
        "first_embedding": (0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
            0, 0),
        "confirmed": (51, 56, 61, 33, 49, 55, 34, 52, 60, 38, 54, 60, 51, 64, 78, 51, 63, 75, 50, 55, 60, 34,
            63, 80, 42, 58, 54, 56, 73, 80),
        "named": (51, 56, 61, 33, 49, 55, 34, 52, 60, 38, 54, 60, 51, 64, 78, 51, 63, 75, 50, 55, 60, 34, 63,
            80, 42, 58, 54, 56, 73, 80),
    },
}
"""Per method family (``"gazesel"``: the default method's workers; ``"paper"``), the live camera's
per-face frames (``fps``) from appearance: ``found``, ``first_embedding`` (from found), and
``confirmed`` / ``named`` (from appearance; for comparison, not drawn). See the comment above."""


def _preset(key: str) -> NamingDelay:
    m = MEASURED[key]
    return NamingDelay.from_frames(key, m["found"], m["first_embedding"], fps=m["fps"], source=m["source"])


GAZESEL_DELAY = _preset("gazesel")
"""The default method's delay (worker processes), measured by ``benchmarks/time_to_name.py``."""

PAPER_DELAY = _preset("paper")
"""The paper's method's delay (a full-frame detection and embeddings every frame, in process)."""

DELAY_PRESETS: dict[str, NamingDelay] = {"none": NO_DELAY, "gazesel": GAZESEL_DELAY, "paper": PAPER_DELAY}
"""The delays by name (what :func:`get_delay` accepts)."""


def delay_for(method: Any) -> NamingDelay:
    """The delay of ``method``'s perception: :data:`PAPER_DELAY` when its ``perception`` is the
    paper's (:data:`gazesel.methods.PAPER`'s, e.g. a method file on ``"base": "paper"`` that
    changes other parts), otherwise :data:`GAZESEL_DELAY` (gazesel's, a user's method, any
    changed perception: the default method's pipeline is what runs)."""
    from ..methods import PAPER, Method

    if not isinstance(method, Method):
        raise TypeError(f"method: expected a gazesel.methods.Method, got {type(method).__name__}")
    return PAPER_DELAY if method.perception == PAPER.perception else GAZESEL_DELAY


def get_delay(delay: str | NamingDelay | None, method: Any = None) -> NamingDelay:
    """``delay`` as a :class:`NamingDelay`: one as is, a preset by name (``"none"``, ``"gazesel"``,
    ``"paper"``), or ``None`` / ``"method"``: :func:`delay_for` ``method``."""
    if isinstance(delay, NamingDelay):
        return delay
    if delay is None or delay == "method":
        if method is None:
            raise ValueError("delay: 'method' (or None) needs the method whose perception it is")
        return delay_for(method)
    if isinstance(delay, str) and delay in DELAY_PRESETS:
        return DELAY_PRESETS[delay]
    raise ValueError(f"delay: expected one of {sorted(DELAY_PRESETS)}, 'method' or a NamingDelay, got {delay!r}"[:200])


# ------------------------------------------------------------------------- updating the table

_METHOD_KEYS = {"workers": "gazesel", "paper": "paper"}


def _frames(row: dict[str, Any], key: str) -> float:
    return math.inf if row[key] is None else float(row[key])


def table_from_json(doc: dict[str, Any], *, load: str = "idle", faces: int = 3, px: int = 90) -> dict[str, Any]:
    """The :data:`MEASURED` table from ``benchmarks/time_to_name.py --json``'s output: per method
    family, the per-face frames of the configuration ``load`` / ``faces`` / ``px``. Faces never
    found, or never given an identity observation, while in view are left out (their count is in
    ``source``); a face never confirmed or named counts as never (``inf``) in those lists."""
    fps = float(doc["fps"])
    out: dict[str, Any] = {}
    for cfg in doc["configs"]:
        key = _METHOD_KEYS.get(cfg["method"])
        if key is None or (cfg["load"], cfg["faces"], cfg["px"]) != (load, faces, px):
            continue
        rows = cfg["per_face"]
        ok = [r for r in rows if r["found"] is not None and r["first_embedding"] is not None]

        out[key] = {
            "fps": fps,
            "source": (f"time_to_name.py {cfg['method']}, {load}, {faces} faces {px} px: "
                       f"{len(ok)} faces ({len(rows) - len(ok)} never found or embedded)"),
            "found": tuple(_frames(r, "found") for r in ok),
            "first_embedding": tuple(_frames(r, "first_embedding") - _frames(r, "found") for r in ok),
            "confirmed": tuple(_frames(r, "confirmed") for r in rows),
            "named": tuple(_frames(r, "named") for r in rows if r["identity"] is not None),
        }
    return out


def _fmt_table(table: dict[str, Any]) -> str:
    def nums(key: str, v: Sequence[float]) -> list[str]:
        items = ["math.inf" if math.isinf(x) else f"{x:g}" for x in v]
        rows, cur = [], f'        "{key}": ('
        for i, it in enumerate(items):
            piece = it + ("," if i < len(items) - 1 or len(items) == 1 else "")
            if len(cur) + len(piece) + 1 > 112:
                rows.append(cur.rstrip())
                cur = "            "
            cur += piece + " "
        rows.append(cur.rstrip() + "),")
        return rows

    lines = ["MEASURED: dict[str, dict[str, Any]] = {"]
    for key, m in table.items():
        lines.append(f'    "{key}": {{')
        lines.append(f'        "fps": {m["fps"]!r},')
        lines.append(f'        "source": {m["source"]!r},')
        for k in ("found", "first_embedding", "confirmed", "named"):
            lines.extend(nums(k, m[k]))
        lines.append("    },")
    lines.append("}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the :data:`MEASURED` table for this module from ``benchmarks/time_to_name.py --json``'s
    output (``benchmarks/sim_delay.py --table OUT.json``)."""
    import argparse

    ap = argparse.ArgumentParser(prog="benchmarks/sim_delay.py --table", description=main.__doc__)
    ap.add_argument("json", type=Path, help="the output of benchmarks/time_to_name.py --json")
    ap.add_argument("--load", default="idle")
    ap.add_argument("--faces", type=int, default=3)
    ap.add_argument("--px", type=int, default=90)
    args = ap.parse_args(argv)
    table = table_from_json(json.loads(args.json.read_text()), load=args.load, faces=args.faces, px=args.px)
    missing = sorted(set(_METHOD_KEYS.values()) - set(table))
    if missing:
        print(f"{args.json}: no {args.load} {args.faces}x{args.px} configuration for {missing}", file=sys.stderr)
        return 1
    print(_fmt_table(table))
    for key in table:
        d = NamingDelay.from_frames(key, table[key]["found"], table[key]["first_embedding"], fps=table[key]["fps"])
        print(f"# {key}: found median {d.quantile(0.5):.3f} s p90 {d.quantile(0.9):.3f} s; first embedding "
              f"median {d.quantile(0.5, 'first_embedding_s'):.3f} s p90 {d.quantile(0.9, 'first_embedding_s'):.3f} s")
    return 0


