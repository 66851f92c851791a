"""Figures of the simulated experiments (matplotlib, the ``sim`` extra).

Figures are built with :class:`matplotlib.figure.Figure` and the Agg canvas directly, so
nothing here touches pyplot's global state or needs a display; matplotlib is imported
when a function is called, never at import.

* :func:`plot_run` — a top-down view of one run: robots with their field-of-view wedges
  (at the start), their paths and final poses, people with gaze rays, and the final
  selection as lines from each selected robot to the person who selected it.
* :func:`plot_summary` — success per scenario and method beside the paper's Table X, and
  the times to approach beside the paper's Table IX.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["plot_run", "plot_summary", "PAPER_SUCCESS", "PAPER_TIMES"]

PAPER_SUCCESS = {"a": 5, "b": 4, "c": 4, "d": 4, "e": 5, "f": 3}
"""Table X: successes out of 5 trials per scenario."""

PAPER_TIMES: dict[str, list[int | None]] = {
    "a": [35, 32, 37, 38, 33],
    "b": [36, None, 45, 40, 43],
    "c": [34, 36, None, 31, 48],
    "d": [34, 47, None, 36, 49],
    "e": [56, 45, 44, 55, 60],
    "f": [34, None, 34, None, 43],
}
"""Table IX: seconds per trial (``None`` = fail)."""

_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")


def _mpl() -> Any:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Wedge
    except ImportError:  # pragma: no cover - depends on the installation
        raise ImportError("gazesel.sim.plot needs matplotlib: pip install 'gazesel[sim]'") from None
    return Figure, FigureCanvasAgg, Wedge


def _save(fig: Any, canvas_cls: Any, path: str | os.PathLike[str] | None) -> None:
    canvas_cls(fig)
    if path is not None:
        fig.savefig(os.fspath(path), dpi=110)


def plot_run(scenario: Any, outcome: Any, path: str | os.PathLike[str] | None = None, *,
             title: str | None = None) -> Any:
    """A top-down figure of one run; saved as PNG to ``path`` when given. Returns the Figure.

    ``outcome`` must carry a trace (``run(..., record=True)``, the default).
    """
    Figure, Canvas, Wedge = _mpl()
    tr = getattr(outcome, "trace", None)
    if tr is None:
        raise ValueError("outcome: has no trace; run the experiment with record=True")
    fig = Figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(1, 1, 1)
    fov_deg = math.degrees(scenario.fov)
    rng = scenario.detection_range
    names = list(scenario.robot_names)
    for i, start in enumerate(scenario.robots):
        c = _COLOURS[i % len(_COLOURS)]
        yaw_deg = math.degrees(start[2])
        ax.add_patch(Wedge((start[0], start[1]), rng, yaw_deg - fov_deg / 2, yaw_deg + fov_deg / 2,
                           alpha=0.08, color=c, lw=0))
        path_xy = tr.robots[:, i, :2]
        ax.plot(path_xy[:, 0], path_xy[:, 1], "-", color=c, lw=1.2)
        end = tr.robots[-1, i]
        ax.plot(start[0], start[1], "s", color=c, ms=7, mfc="none")
        ax.plot(end[0], end[1], "o", color=c, ms=9)
        ax.annotate("", xy=(end[0] + 0.18 * math.cos(end[2]), end[1] + 0.18 * math.sin(end[2])),
                    xytext=(end[0], end[1]), arrowprops={"arrowstyle": "->", "color": c, "lw": 1.5})
        ax.text(start[0] - 0.05, start[1] + 0.06, names[i], fontsize=8, color=c, ha="right")
    people = tr.people[-1]
    for j, p in enumerate(scenario.people):
        x, y, h = people[j]
        ax.plot(x, y, "k^", ms=9)
        ray = 0.6 if p.looks_at is not None else 0.4
        ax.plot([x, x + ray * math.cos(h)], [y, y + ray * math.sin(h)], "k--" if p.looks_at is None else "k-", lw=1)
        ax.text(x + 0.06, y + 0.06, p.name + ("" if p.looks_at is not None else " (no robot)"), fontsize=8)
    final = tr.selection[-1]
    for i, j in enumerate(final.tolist()):
        if j >= 0:
            ax.plot([tr.robots[-1, i, 0], people[j, 0]], [tr.robots[-1, i, 1], people[j, 1]], ":",
                    color=_COLOURS[i % len(_COLOURS)], lw=2)
    ok = "success" if outcome.success else "FAIL"
    ttf = outcome.time_to_first_correct
    ax.set_title(title or (
        f"scenario {scenario.name} ({outcome.method}, {outcome.noise} noise, seed {outcome.seed}): {ok}; "
        f"first correct {'-' if ttf is None else f'{ttf:.1f} s'}"
    ), fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    xs = np.concatenate([tr.robots[:, :, 0].ravel(), tr.people[:, :, 0].ravel()])
    ys = np.concatenate([tr.robots[:, :, 1].ravel(), tr.people[:, :, 1].ravel()])
    ax.set_xlim(xs.min() - 0.5, xs.max() + 0.7)
    ax.set_ylim(ys.min() - 0.6, ys.max() + 0.6)
    _save(fig, Canvas, path)
    return fig


def plot_summary(results: Mapping[str, Mapping[str, Sequence[Any]]], path: str | os.PathLike[str] | None = None,
                 *, noise: str = "") -> Any:
    """Success rate and time to approach per scenario: each method beside the paper.

    ``results[method][scenario]`` is the list of :class:`~gazesel.sim.run.Outcome` of the
    trials. Returns the Figure; saved as PNG to ``path`` when given.
    """
    Figure, Canvas, _ = _mpl()
    methods = list(results)
    scen = sorted({k for m in methods for k in results[m]})
    fig = Figure(figsize=(9.0, 3.8))
    ax1 = fig.add_subplot(1, 2, 1)
    ax2 = fig.add_subplot(1, 2, 2)
    width = 0.8 / (len(methods) + 1)
    x = np.arange(len(scen))
    paper = [PAPER_SUCCESS.get(k, np.nan) / 5.0 for k in scen]
    ax1.bar(x, paper, width, label="paper (Table X)", color="0.6")
    for mi, m in enumerate(methods):
        rates = [np.mean([o.success for o in results[m][k]]) if results[m].get(k) else np.nan for k in scen]
        ax1.bar(x + (mi + 1) * width, rates, width, label=m, color=_COLOURS[mi % len(_COLOURS)])
    ax1.set_xticks(x + width * len(methods) / 2, scen)
    ax1.set_ylim(0, 1.05)
    ax1.set_ylabel("success rate")
    ax1.set_title(f"success per scenario{f' ({noise} noise)' if noise else ''}", fontsize=9)
    ax1.legend(fontsize=7, loc="lower left")
    ptimes = [np.mean([t for t in PAPER_TIMES[k] if t is not None]) if k in PAPER_TIMES else np.nan
              for k in scen]
    ax2.bar(x, ptimes, width, label="paper (Table IX)", color="0.6")
    for mi, m in enumerate(methods):
        times = []
        for k in scen:
            v = [o.time_to_approach for o in results[m].get(k, []) if o.time_to_approach is not None]
            times.append(np.mean(v) if v else np.nan)
        ax2.bar(x + (mi + 1) * width, times, width, label=m, color=_COLOURS[mi % len(_COLOURS)])
    ax2.set_xticks(x + width * len(methods) / 2, scen)
    ax2.set_ylabel("mean time to approach (s), successes")
    ax2.set_title("time to approach", fontsize=9)
    fig.tight_layout()
    _save(fig, Canvas, path)
    return fig
