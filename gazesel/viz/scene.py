"""The fleet as a scene in space: plain values that a viewer draws (no viewer imported here).

A :class:`Scene` holds, at one time and in one world frame, the robots (:class:`RobotView`:
pose, whether alive, who selected it, its camera's field of view), the people
(:class:`PersonView`: position, gaze direction, the robot they selected) and the selected
pairs (:class:`SelectionLine`, with the pair's score). It is built by hand (a simulation draws
its true world with it) or from a running :class:`~gazesel.fleet.server.SelectionServer` by
:func:`scene_from_server`, from what the server already holds and through its public
accessors only (the server knows nothing of any viewer):

* a robot's pose is the pose of its latest stored report (``ScoreReport.pose``);
* a person's position is the server's fused position: the mean of the positions that the live
  robots' reports give for them (``ScoreAggregator.positions``, what a selection carries);
* a person's gaze direction is *derived*: the reports carry scores, not directions, and a
  score is ``100 - |theta deg|`` (theta: the angle between the person's gaze and the ray to the
  robot), so the best-scoring robot is the one the person looks at most directly. The gaze yaw
  is the bearing from the person's fused position to the live robot with the highest mean score
  for them (none when that robot has no pose); its error is that robot's theta, whose sign the
  scores do not carry. ``gaze_score`` is that mean score (how directly they look);
* what has no position in the server's state (a robot whose reports carry no pose, a person no
  report gives a position for) is still in the scene, with ``placed=False``, laid out on a
  roster line beside the placed ones (:data:`ROSTER_GAP` metres to the left of them), so that a
  viewer can name it without pretending to know where it is.

:func:`selection_json` and :func:`scores_json` are the selection (as ``gazesel serve --json``
prints it) and the aggregated person x robot table as JSON-ready dicts. Units are SI and
frames follow REP-103 (metres, radians, yaw counter-clockwise from x).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import check_real

__all__ = ["DEFAULT_FOV_RAD", "DEFAULT_RANGE_M", "PersonView", "ROSTER_GAP", "RobotView", "Scene", "SelectionLine",
           "WORLD_FRAME", "scene_from_server", "scores_json", "selection_json"]

WORLD_FRAME = "world"
"""The frame every scene is drawn in (the robots' reported poses are in it)."""

DEFAULT_FOV_RAD = math.radians(60.0)
"""A robot camera's horizontal field of view drawn when nothing else is known (``gazesel robot``'s
``--hfov-deg`` default, 60 degrees)."""

DEFAULT_RANGE_M = 3.0
"""How far a robot's field of view is drawn, metres (where the paper's faces are still detected)."""

ROSTER_GAP = 1.5
"""Metres between the placed things and the roster line of those with no known position."""


def _name(value: Any, what: str) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"{what}: expected a non-empty string, got {value!r}")
    return value


def _opt_name(value: Any, what: str) -> str | None:
    return None if value is None else _name(value, what)


@dataclass(frozen=True)
class RobotView:
    """One robot: ``name``, pose ``(x, y, yaw)`` in metres and radians, ``alive`` (its report is
    counted), ``selected_by`` (the identity that selected it, or ``None``), its camera's field of
    view ``fov_rad`` (radians, in (0, 2 pi]) drawn to ``range_m`` metres. ``placed=False``: the pose
    is not known, ``(x, y, yaw)`` is a spot on the roster line."""

    name: str
    x: float
    y: float
    yaw: float = 0.0
    alive: bool = True
    selected_by: str | None = None
    fov_rad: float = DEFAULT_FOV_RAD
    range_m: float = DEFAULT_RANGE_M
    placed: bool = True

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "name", _name(self.name, "name"))
        for k in ("x", "y", "yaw"):
            s(self, k, check_real(getattr(self, k), k))
        s(self, "selected_by", _opt_name(self.selected_by, "selected_by"))
        fov = check_real(self.fov_rad, "fov_rad", unit="radians")
        if not 0.0 < fov <= 2 * math.pi:
            raise ValueError(f"fov_rad: expected radians in (0, 2 pi], got {fov}")
        s(self, "fov_rad", fov)
        rng = check_real(self.range_m, "range_m", unit="metres")
        if not rng > 0.0:
            raise ValueError(f"range_m: expected a positive number of metres, got {rng}")
        s(self, "range_m", rng)


@dataclass(frozen=True)
class PersonView:
    """One person: ``identity``, position ``(x, y)`` in metres, ``gaze_yaw`` (radians, the direction
    they look, or ``None`` when unknown), ``gaze_score`` (0..100, how directly they look that way;
    ``None``: unknown), ``selected`` (the robot they selected, or ``None``). ``placed=False``: the
    position is not known, ``(x, y)`` is a spot on the roster line."""

    identity: str
    x: float
    y: float
    gaze_yaw: float | None = None
    selected: str | None = None
    gaze_score: float | None = None
    placed: bool = True

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "identity", _name(self.identity, "identity"))
        s(self, "x", check_real(self.x, "x"))
        s(self, "y", check_real(self.y, "y"))
        if self.gaze_yaw is not None:
            s(self, "gaze_yaw", check_real(self.gaze_yaw, "gaze_yaw", unit="radians"))
        if self.gaze_score is not None:
            s(self, "gaze_score", _score(self.gaze_score, "gaze_score"))
        s(self, "selected", _opt_name(self.selected, "selected"))


def _score(value: Any, what: str) -> float:
    v = check_real(value, what)
    if not 0.0 <= v <= 100.0:
        raise ValueError(f"{what}: expected a score in [0, 100], got {v}")
    return v


@dataclass(frozen=True)
class SelectionLine:
    """A selected pair: ``robot`` selected by ``identity``, with the pair's ``score`` (0..100; the
    server's mean for it)."""

    robot: str
    identity: str
    score: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "robot", _name(self.robot, "robot"))
        object.__setattr__(self, "identity", _name(self.identity, "identity"))
        object.__setattr__(self, "score", _score(self.score, "score"))


@dataclass(frozen=True)
class Scene:
    """The fleet at ``time`` (seconds, the server's clock) in frame ``frame_id``: its ``robots``,
    ``people`` and ``selections``. ``layer`` names what the scene shows (``"server"``: the
    server's belief; a simulation may add ``"truth"``, its true world), so that a viewer keeps
    layers apart. Names are unique within robots and within people."""

    time: float
    robots: tuple[RobotView, ...] = ()
    people: tuple[PersonView, ...] = ()
    selections: tuple[SelectionLine, ...] = ()
    frame_id: str = WORLD_FRAME
    layer: str = "server"
    _index: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "time", check_real(self.time, "time", unit="seconds"))
        s(self, "robots", _items(self.robots, RobotView, "robots"))
        s(self, "people", _items(self.people, PersonView, "people"))
        s(self, "selections", _items(self.selections, SelectionLine, "selections"))
        s(self, "frame_id", _name(self.frame_id, "frame_id"))
        s(self, "layer", _name(self.layer, "layer"))
        for what, names in (("robots", [r.name for r in self.robots]), ("people", [p.identity for p in self.people])):
            if len(set(names)) != len(names):
                dup = sorted({n for n in names if names.count(n) > 1})
                raise ValueError(f"{what}: expected unique names, got {dup} more than once")

    def robot(self, name: str) -> RobotView | None:
        """The robot called ``name``, or ``None``."""
        if "robots" not in self._index:
            self._index["robots"] = {r.name: r for r in self.robots}
        out: RobotView | None = self._index["robots"].get(name)
        return out

    def person(self, identity: str) -> PersonView | None:
        """The person ``identity``, or ``None``."""
        if "people" not in self._index:
            self._index["people"] = {p.identity: p for p in self.people}
        out: PersonView | None = self._index["people"].get(identity)
        return out


def _items(values: Iterable[Any], kind: type, what: str) -> tuple[Any, ...]:
    out = tuple(values)
    for i, v in enumerate(out):
        if not isinstance(v, kind):
            raise TypeError(f"{what}[{i}]: expected a {kind.__name__}, got {type(v).__name__}")
    return out


# ---------------------------------------------------------------------- from a server
def selection_json(update: Any) -> dict[str, Any]:
    """A :class:`~gazesel.fleet.messages.SelectionUpdate` as ``gazesel serve --json`` prints it:
    ``{"seq", "selection": [{"robot", "identity", "score"}] (the selected robots), "alive"}``."""
    return {
        "seq": update.seq,
        "selection": [{"robot": e.robot, "identity": e.identity, "score": e.score}
                      for e in update.entries if e.identity],
        "alive": list(update.alive),
    }


def scores_json(robots: list[str], identities: list[str], mean: Any, now: float) -> dict[str, Any]:
    """The server's aggregated table (:meth:`SelectionServer.aggregated`: ``mean[robot, identity]``,
    negative where no live report tracks the pair) as JSON at ``time`` (the server's clock, s):
    ``robots``, ``identities`` and ``rows``, one object per robot with the score (rounded to 0.001)
    of each identity it is scored for, under the identity's name (what a table panel shows; a
    pair no live report tracks is left out)."""
    m = np.round(np.asarray(mean, dtype=float), 3)
    rows = []
    for i, r in enumerate(robots):
        row: dict[str, Any] = {"robot": r}
        (cols,) = np.nonzero(m[i] >= 0.0)
        row.update(zip([identities[j] for j in cols.tolist()], m[i, cols].tolist(), strict=True))
        rows.append(row)
    return {"time": now, "robots": list(robots), "identities": list(identities), "rows": rows}


def _roster(things: list[str], xs: list[float], ys: list[float], column: float) -> dict[str, tuple[float, float]]:
    """Spots on the roster line for ``things`` (no known position): ``column`` metres left of the
    placed ones' smallest x, one metre apart in y from their smallest y."""
    x0 = (min(xs) if xs else 0.0) - column
    y0 = min(ys) if ys else 0.0
    return {t: (x0, y0 + float(k)) for k, t in enumerate(things)}


def _trusted(cls: type, **values: Any) -> Any:
    """A view of values the server holds (already checked by it): built without checking again."""
    obj: Any = object.__new__(cls)
    obj.__dict__.update(values)
    return obj


def scene_from_server(server: Any, now: float | None = None, *, fov_rad: float = DEFAULT_FOV_RAD,
                      range_m: float = DEFAULT_RANGE_M) -> Scene:
    """The scene of what ``server`` (a :class:`~gazesel.fleet.server.SelectionServer`) holds at
    ``now`` (its clock when ``None``): every robot with a stored live report or a liveliness token,
    every identity that a live report tracks, the current selection (see the module docstring for
    where each value comes from). Reads only; cheap (no selection is computed: the current one
    is read). Every robot is drawn with the field of view ``fov_rad`` to ``range_m`` metres (the
    reports do not carry the cameras')."""
    t = server.now(now)
    fov_rad, range_m = RobotView("fov", 0.0, 0.0, fov_rad=fov_rad, range_m=range_m).fov_rad, float(range_m)  # checked
    alive = server.alive(t)
    agg = server.aggregator
    live = set(alive)
    names = sorted(live | set(server.tokens))
    sel = server.selection
    by_robot = {e.robot: e for e in sel.entries if e.identity and e.robot in live}
    selected = {e.identity: e.robot for e in by_robot.values()}
    poses: dict[str, tuple[float, float, float]] = {}
    for r in names:
        rep = agg.report(r)
        if rep is not None and rep.pose is not None:
            poses[r] = rep.pose
    _robots, listed, table = server.aggregated(t)
    keep = [j for j, col in enumerate((table >= 0.0).any(axis=0).tolist()) if col] if len(_robots) else []
    identities = [listed[j] for j in keep]  # the identities a live report tracks
    mean = table[:, keep]
    where = agg.positions(set(identities), alive) if agg.has_positions else {}
    xs = [p[0] for p in poses.values()] + [w[0] for w in where.values()]
    ys = [p[1] for p in poses.values()] + [w[1] for w in where.values()]
    spots = _roster([r for r in names if r not in poses], xs, ys, ROSTER_GAP)
    spots.update(_roster([h for h in identities if h not in where], xs, ys, 2 * ROSTER_GAP))
    robots = []
    for r in names:
        x, y, yaw = poses.get(r, (*spots.get(r, (0.0, 0.0)), 0.0))
        e = by_robot.get(r)
        robots.append(_trusted(RobotView, name=r, x=float(x), y=float(y), yaw=float(yaw), alive=r in live,
                               selected_by=e.identity if e else None, fov_rad=fov_rad, range_m=range_m,
                               placed=r in poses))
    best_robot: list[str] = []
    best_mean: list[float] = []
    if identities:  # the live robot with the highest mean score for each person
        best_robot = [_robots[i] for i in mean.argmax(axis=0).tolist()]
        best_mean = mean.max(axis=0).tolist()
    people = []
    for j, h in enumerate(identities):
        x, y = where.get(h) or spots[h]
        gaze = None
        score = float(min(best_mean[j], 100.0))
        best = poses.get(best_robot[j])
        if h in where and best is not None:  # toward the best robot, when both have a position
            bx, by_, byaw = best
            gaze = math.atan2(by_ - y, bx - x) if (bx, by_) != (x, y) else math.atan2(-math.sin(byaw), -math.cos(byaw))
        people.append(_trusted(PersonView, identity=h, x=float(x), y=float(y), gaze_yaw=gaze, selected=selected.get(h),
                               gaze_score=score, placed=h in where))
    lines = [SelectionLine(r, e.identity, min(max(e.score or 0.0, 0.0), 100.0)) for r, e in sorted(by_robot.items())]
    return Scene(t, tuple(robots), tuple(people), tuple(lines))
