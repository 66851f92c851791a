"""The simulated 2-D world: robots with cameras, people with gaze targets (paper IV-E).

Everything is in the world frame of REP-103 (metres, radians, x forward, y left, yaw
counter-clockwise). A :class:`Scenario` holds the robots' start poses, the people, and
the cameras' field of view and detection range. A :class:`Person` looks at a robot
(their heading follows that robot as it moves) or at no robot (then an explicit
``heading`` is required); they may walk at a constant ``velocity``. Their gaze may change
over time: a :class:`GazeChange` in ``Person.changes`` gives a new target from its time
``at`` on (:meth:`Person.target_at`), and :meth:`Scenario.expected` / :meth:`Scenario.intents`
give the correct selection over time (the *intent*).

:func:`paper_scenarios` builds the six scenarios a-f of section IV-E. Fig. 16 is not in
our copy of the paper, so the geometry is derived from the text (see the function's
docstring): robots at ``x = 0``, ``y in {+0.45, 0, -0.45}``, people 1.6 m in front of them.
:func:`glance_away`, :func:`change_of_target`, :func:`swap_targets` and :func:`late_look` build
worlds that change over time from the same geometry.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from numbers import Real
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import (
    as_real_array,
    check_finite,
    check_fraction,
    check_int,
    check_number,
    check_point,
    check_pose,
    check_real,
)
from ..geometry import wrap_angle

__all__ = [
    "GazeChange",
    "Person",
    "Scenario",
    "paper_scenarios",
    "visible",
    "PAPER_FOV",
    "PAPER_DETECTION_RANGE",
    "NOT_LOOKING_OFFSET",
    "random_scenario",
    "random_scenarios",
    "RANDOM_NAMES",
    "with_gaze_changes",
    "glance_away",
    "change_of_target",
    "swap_targets",
    "late_look",
]

PAPER_FOV = math.radians(60.0)
"""The paper's camera field of view (section V): 60 degrees, in radians."""

PAPER_DETECTION_RANGE = 2.0
"""The working distance of dlib's face detector (section III-A): about 2 m."""

NOT_LOOKING_OFFSET = math.radians(60.0)
"""How far (rad) a person who "does not look at any robot" in :func:`paper_scenarios`
turns away from the nearest robot: 60 degrees, i.e. a face score of 40 for it, 20 points
below the default threshold (about 1.3 sigma of the paper's angle noise)."""


def _view(fov: Any, detection_range: Any) -> tuple[float, float]:
    """A camera's field of view (radians, in (0, 2 pi)) and detection range (metres, > 0)."""
    f = check_real(fov, "fov")
    if not 0.0 < f < 2.0 * math.pi:
        raise ValueError(f"fov: expected a field of view in (0, 2 pi) radians, got {fov!r}")
    return f, check_number(detection_range, "detection_range", unit="metres")


def _point(value: Any, name: str) -> tuple[float, float]:
    arr = check_finite(as_real_array(value, name), name)
    if arr.shape != (2,):
        raise ValueError(f"{name}: expected one point (x, y) in metres, got shape {arr.shape}")
    return float(arr[0]), float(arr[1])


def _robot_index(value: Any, field: str) -> int:
    """A robot index >= 0 (its upper end is checked by the :class:`Scenario`, which knows the count)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{field}: expected a robot index or None, got {value!r}")
    if value < 0:
        raise ValueError(f"{field}: expected a robot index >= 0 or None, got {value}")
    return int(value)


@dataclass(frozen=True)
class GazeChange:
    """From time ``at`` (s, finite, >= 0) on, a person gazes at robot ``looks_at`` (an index),
    or, with ``looks_at=None``, in the world direction ``heading`` (rad, wrapped to
    ``(-pi, pi]``): exactly one of the two, as in :class:`Person`. Its place in
    :attr:`Person.changes` says whose gaze changes; the robot index is checked against the
    robot count by the :class:`Scenario`.
    """

    at: float
    looks_at: int | None = None
    heading: float | None = None

    def __post_init__(self) -> None:
        if type(self.at) is not float and (isinstance(self.at, (bool, np.bool_)) or not isinstance(self.at, Real)):
            raise ValueError(f"GazeChange.at: expected a finite time >= 0 (seconds), got {self.at!r}"[:200])
        at = float(self.at)
        if not (math.isfinite(at) and at >= 0.0):
            raise ValueError(f"GazeChange.at: expected a finite time >= 0 (seconds), got {self.at!r}")
        object.__setattr__(self, "at", at)
        if self.looks_at is not None:
            if self.heading is not None:
                raise ValueError(f"GazeChange: expected exactly one of looks_at (a robot index) or heading "
                                 f"(radians), got both (looks_at={self.looks_at!r}, heading={self.heading!r})"[:200])
            object.__setattr__(self, "looks_at", _robot_index(self.looks_at, "GazeChange.looks_at"))
        else:
            if self.heading is None:
                raise ValueError("GazeChange: expected exactly one of looks_at (a robot index) or heading (radians), "
                                 "got neither")
            object.__setattr__(self, "heading", float(wrap_angle(check_real(self.heading, "GazeChange.heading"))))


@dataclass(frozen=True)
class Person:
    """A person in the world.

    * ``name`` — the identity label (what the face classifier recognises).
    * ``position`` — ``(x, y)`` in metres at time 0.
    * ``looks_at`` — index of the robot they gaze at, or ``None`` for no robot. While
      gazing at a robot, their heading is the direction from them to that robot's current
      position (it follows the robot as it moves).
    * ``heading`` — the gaze direction (rad, world frame) when ``looks_at`` is ``None``;
      required then, and must be ``None`` otherwise.
    * ``velocity`` — ``(vx, vy)`` in m/s, a constant walk (default standing still).
    * ``radius`` — the body radius (m) robots bump into.
    * ``changes`` — :class:`GazeChange` values with strictly increasing ``at`` (the first
      after 0): ``looks_at`` / ``heading`` hold from time 0 until the first change's ``at``,
      each change's target from its ``at`` (included) until the next one's.
      :meth:`target_at` is the one place that reads them.
    """

    name: str
    position: tuple[float, float]
    looks_at: int | None = None
    heading: float | None = None
    velocity: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.15
    changes: Sequence[GazeChange] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"name: expected a non-empty string, got {self.name!r}")
        object.__setattr__(self, "position", _point(self.position, f"{self.name}: position"))
        object.__setattr__(self, "velocity", _point(self.velocity, f"{self.name}: velocity"))
        if self.looks_at is not None:
            object.__setattr__(self, "looks_at", _robot_index(self.looks_at, f"{self.name}: looks_at"))
            if self.heading is not None:
                raise ValueError(
                    f"{self.name}: heading: a person who looks at robot {self.looks_at} faces it; "
                    "give heading only with looks_at=None"
                )
        else:
            if self.heading is None:
                raise ValueError(
                    f"{self.name}: heading: a person who looks at no robot needs an explicit heading (radians)"
                )
            object.__setattr__(self, "heading", float(wrap_angle(check_real(self.heading, f"{self.name}: heading"))))
        object.__setattr__(self, "radius", check_number(self.radius, f"{self.name}: radius", allow_zero=True,
                                                        unit="metres"))
        object.__setattr__(self, "changes", self._checked_changes(self.changes))

    def _checked_changes(self, changes: Any) -> tuple[GazeChange, ...]:
        where = f"{self.name}: changes"
        if isinstance(changes, (GazeChange, str, bytes, Mapping)) or not isinstance(changes, Sequence):
            raise ValueError(f"{where}: expected a sequence of GazeChange (e.g. a tuple), got "
                             f"{type(changes).__name__} {changes!r}"[:200])
        out = tuple(changes)
        prev = 0.0
        for i, c in enumerate(out):
            if not isinstance(c, GazeChange):
                raise ValueError(f"{where}[{i}]: expected a GazeChange, got {type(c).__name__} {c!r}"[:200])
            if c.at <= prev:
                if i == 0:
                    raise ValueError(f"{where}[0].at: expected a time > 0 s (looks_at/heading hold from 0 until the "
                                     f"first change), got {c.at!r}")
                raise ValueError(f"{where}[{i}].at: expected a time after {where}[{i - 1}].at = {prev!r} s "
                                 f"(strictly increasing), got {c.at!r}")
            prev = c.at
        return out

    def target_at(self, t: float) -> tuple[int | None, float | None]:
        """``(looks_at, heading)`` at simulated time ``t`` (s): the initial target before the
        first change's ``at``, then the target of the last change whose ``at <= t``. Exactly
        one of the two is ``None``."""
        k = bisect_right([c.at for c in self.changes], t)
        if k == 0:
            return self.looks_at, self.heading
        c = self.changes[k - 1]
        return c.looks_at, c.heading

    @property
    def change_times(self) -> tuple[float, ...]:
        """The ``at`` of every change, in order."""
        return tuple(c.at for c in self.changes)

    def position_at(self, t: float) -> NDArray[np.float64]:
        """``(x, y)`` at simulated time ``t`` seconds."""
        return np.array(self.position) + t * np.array(self.velocity)


@dataclass(frozen=True)
class Scenario:
    """Robots, people and cameras: one experiment of the simulation.

    ``robots`` are start poses ``(x, y, yaw)`` (m, m, rad), one per robot; ``people`` a
    sequence of :class:`Person`. ``fov`` (rad) is each camera's full horizontal field of view
    and ``detection_range`` (m) the distance up to which the face detector works; the camera
    looks along the robot's heading. ``duration`` (s) is the longest a run lasts.

    A robot may be looked at by at most one person at any time (people's
    :attr:`Person.changes` included), so the correct selection is well defined at every time
    (:meth:`expected`, :meth:`intents`).
    """

    robots: Any
    people: Sequence[Person]
    fov: float = PAPER_FOV
    detection_range: float = PAPER_DETECTION_RANGE
    name: str = "custom"
    description: str = ""
    duration: float = 30.0
    robot_names: Sequence[str] | None = None

    def __post_init__(self) -> None:
        poses = check_pose(self.robots, "robots")
        if poses.ndim != 2 or poses.shape[0] == 0:
            raise ValueError("robots: expected a list of poses (x, y, yaw), shape (R, 3) with R >= 1, "
                             f"got {poses.shape}")
        poses = poses.copy()
        poses[:, 2] = wrap_angle(poses[:, 2])
        poses.setflags(write=False)
        object.__setattr__(self, "robots", poses)
        people = tuple(self.people)
        if not people:
            raise ValueError("people: expected at least one Person")
        for i, p in enumerate(people):
            if not isinstance(p, Person):
                raise TypeError(f"people[{i}]: expected a Person, got {type(p).__name__}")
        names = [p.name for p in people]
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise ValueError(f"people: names must be distinct, {dup!r} appears more than once")
        n_r = poses.shape[0]
        for p in people:
            if p.looks_at is not None and p.looks_at >= n_r:
                raise ValueError(f"{p.name}: looks_at: expected a robot index in [0, {n_r - 1}], got {p.looks_at}")
            for i, c in enumerate(p.changes):
                if c.looks_at is not None and c.looks_at >= n_r:
                    raise ValueError(f"{p.name}: changes[{i}].looks_at: expected a robot index in [0, {n_r - 1}], "
                                     f"got {c.looks_at}")
        for t in sorted({0.0, *(at for p in people for at in p.change_times)}):
            targets: dict[int, str] = {}
            for p in people:
                r, _ = p.target_at(t)
                if r is None:
                    continue
                if r in targets:
                    when = "" if t == 0.0 else f" from t = {t:g} s"
                    raise ValueError(
                        f"people: {targets[r]!r} and {p.name!r} both look at robot {r}{when}; "
                        "the correct selection would be ambiguous"
                    )
                targets[r] = p.name
        object.__setattr__(self, "people", people)
        fov, rng = _view(self.fov, self.detection_range)
        object.__setattr__(self, "fov", fov)
        object.__setattr__(self, "detection_range", rng)
        object.__setattr__(self, "duration", check_number(self.duration, "duration", unit="seconds"))
        if self.robot_names is None:
            rn = tuple(f"robot_{i}" for i in range(n_r))
        else:
            rn = tuple(self.robot_names)
            if len(rn) != n_r or len(set(rn)) != n_r or not all(isinstance(x, str) and x for x in rn):
                raise ValueError(f"robot_names: expected {n_r} distinct non-empty strings, got {rn!r}"[:200])
        object.__setattr__(self, "robot_names", rn)

    # ------------------------------------------------------------------ queries
    @property
    def n_robots(self) -> int:
        return int(self.robots.shape[0])

    @property
    def identities(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.people)

    def expected(self, t: float = 0.0) -> dict[int, int | None]:
        """The correct selection at time ``t`` (s; default the start), the *intent*:
        ``{robot index: person index or None}`` for every robot."""
        out: dict[int, int | None] = {r: None for r in range(self.n_robots)}
        for j, p in enumerate(self.people):
            r, _ = p.target_at(t)
            if r is not None:
                out[r] = j
        return out

    def intents(self, until: float = math.inf) -> tuple[tuple[float, dict[int, int | None]], ...]:
        """The intent over time: ``((0.0, expected(0)), (t1, expected(t1)), ...)``, one entry per
        change of intent up to ``until`` (s, included), each holding from its time until the
        next. A change of intent is a time at which :meth:`expected` changes; a
        :class:`GazeChange` that leaves it as it was (a new heading at no robot, the same robot
        again) is none. A world without changes has the one entry at 0."""
        out = [(0.0, self.expected(0.0))]
        for t in sorted({at for p in self.people for at in p.change_times}):
            if t > until:
                break
            e = self.expected(t)
            if e != out[-1][1]:
                out.append((t, e))
        return tuple(out)

    @property
    def has_changes(self) -> bool:
        """Whether any person's gaze changes over time."""
        return any(p.changes for p in self.people)

    def without_changes(self) -> Scenario:
        """The same scenario (the same name, hence the same noise in a trial,
        :func:`~gazesel.sim.streams.trial_seed`) with every person's gaze fixed at its start."""
        return replace(self, people=[replace(p, changes=()) for p in self.people])

    def people_positions(self, t: float = 0.0) -> NDArray[np.float64]:
        """``(P, 2)`` positions at time ``t``."""
        return np.stack([p.position_at(t) for p in self.people])

    def people_headings(self, robot_poses: Any, t: float = 0.0) -> NDArray[np.float64]:
        """``(P,)`` gaze directions (rad) at time ``t`` given the robots' current poses."""
        r = check_pose(robot_poses, "robot_poses")
        pos = self.people_positions(t)
        out = np.empty(len(self.people))
        for j, p in enumerate(self.people):
            looks_at, heading = p.target_at(t)
            if looks_at is None:
                assert heading is not None  # a Person always has one of the two
                out[j] = heading
            else:
                d = r[looks_at, :2] - pos[j]
                out[j] = math.atan2(d[1], d[0]) if np.any(d != 0.0) else 0.0
        return out

    def people_poses(self, robot_poses: Any, t: float = 0.0) -> NDArray[np.float64]:
        """``(P, 3)`` face poses ``(x, y, gaze direction)`` at time ``t``."""
        return np.column_stack([self.people_positions(t), self.people_headings(robot_poses, t)])

    def visibility(self, robot_poses: Any | None = None, t: float = 0.0) -> NDArray[np.bool_]:
        """``(R, P)``: which people lie in which robot's field of view and detection range."""
        poses = self.robots if robot_poses is None else robot_poses
        return visible(poses, self.people_positions(t), self.fov, self.detection_range)

    def unseen_targets(self) -> list[tuple[int, int]]:
        """``(robot, person)`` pairs where the person selects the robot but it cannot see them (at the start)."""
        vis = self.visibility()
        return [(r, j) for r, j in self.expected().items() if j is not None and not vis[r, j]]


def visible(robot_poses: Any, points: Any, fov: float, detection_range: float) -> NDArray[np.bool_]:
    """``(R, P)`` bool: point ``p`` is within robot ``r``'s camera cone.

    Inside means ``|bearing| <= fov / 2`` (Eq 7, both edges included) and distance
    ``<= detection_range`` (included) and not at the camera itself.
    """
    r = check_pose(robot_poses, "robot_poses").reshape(-1, 3)
    q = check_point(points, "points").reshape(-1, 2)
    fov, rng = _view(fov, detection_range)
    d = q[None, :, :] - r[:, None, :2]
    dist = np.hypot(d[..., 0], d[..., 1])
    ang = np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - r[:, None, 2]))
    # a hair of slack so a point placed exactly on the edge by construction counts as inside
    return (dist > 0.0) & (dist <= rng + 1e-12) & (ang <= fov / 2.0 + 1e-12)


# ---------------------------------------------------------------------------- paper


ROBOT_Y = (0.45, 0.0, -0.45)
PEOPLE_X = 1.6
PEOPLE_NAMES = ("Mary", "Andy", "Bill")
TURNED_AWAY = (math.pi / 2.0, 0.0, -math.pi / 2.0)
"""Yaw of a robot that "can not see anyone" in d-f: turned 90 degrees outward."""


def _away(person_xy: tuple[float, float], robot_xy: tuple[float, float], side: float) -> float:
    """A heading ``NOT_LOOKING_OFFSET`` from the direction to *robot_xy*, turned to *side* (+1 left, -1 right)."""
    d = math.atan2(robot_xy[1] - person_xy[1], robot_xy[0] - person_xy[0])
    return float(wrap_angle(d + side * NOT_LOOKING_OFFSET))


def paper_scenarios(duration: float = 20.0) -> dict[str, Scenario]:
    """The six scenarios a-f of section IV-E (three people, three robots).

    Geometry (derived from the text; Fig. 16 is not in our copy): ``robot_0..2`` at
    ``(0, +0.45)``, ``(0, 0)``, ``(0, -0.45)`` facing +x; Mary, Andy and Bill at ``x = 1.6``,
    ``y = +0.45, 0, -0.45``, so person ``i`` is "in front of" robot ``i``. With a 60 degree
    field of view and a 2 m range every robot then sees every person (the outer robot sees
    the opposite outer person at 29.4 degrees and 1.84 m). A robot that "can not see anyone"
    is turned 90 degrees outward (``robot_0`` to +y, ``robot_2`` to -y, ``robot_1`` never is).
    A person who "does not look at any robot" faces ``NOT_LOOKING_OFFSET`` (60 degrees) away
    from the robot in front of them, turned outward.

    * a: each person looks at the robot in front of them.
    * b: Mary -> robot_1, Andy -> robot_2 (not in front); Bill looks at no robot.
    * c: Mary -> robot_0 (in front), Andy -> robot_2 (not in front); Bill looks at no robot.
    * d: as a, with robot_2 turned away: it sees nobody and is selected by Bill through the others.
    * e: as a, with robot_0 and robot_2 turned away: only robot_1 sees anyone.
    * f: as b (Mary -> robot_1, Andy -> robot_2, Bill at no robot), with robot_0 and robot_2
      turned away: only robot_1 sees anyone, and robot_2 is selected by Andy, whom it cannot see.

    The targets of b and f are chosen so that no two robots' paths cross, so the scenarios
    also work with ``run(..., robot_collisions=True)`` (robots bump into each other, and a
    bump stops the approach for good).
    """
    front = [(0.0, y, 0.0) for y in ROBOT_Y]
    xy = [(PEOPLE_X, y) for y in ROBOT_Y]
    rxy = [(0.0, y) for y in ROBOT_Y]

    def people(targets: Sequence[int | None]) -> list[Person]:
        out = []
        for j, (name, tgt) in enumerate(zip(PEOPLE_NAMES, targets, strict=True)):
            if tgt is None:
                # outward: Mary (y > 0) turns toward +y (clockwise from -x), Bill and Andy toward -y
                heading = _away(xy[j], rxy[j], -1.0 if xy[j][1] > 0 else 1.0)
                out.append(Person(name, xy[j], looks_at=None, heading=heading))
            else:
                out.append(Person(name, xy[j], looks_at=tgt))
        return out

    def turned(which: Sequence[int]) -> list[tuple[float, float, float]]:
        return [(x, y, TURNED_AWAY[i] if i in which else yaw) for i, (x, y, yaw) in enumerate(front)]

    spec: Mapping[str, tuple[list[tuple[float, float, float]], list[int | None], str]] = {
        "a": (front, [0, 1, 2], "humans gaze at the robots directly in front of them"),
        "b": (front, [1, 2, None], "two humans gaze at robots not in front of them, one looks at no robot"),
        "c": (front, [0, 2, None], "one gazes at the robot in front, one at a robot not in front, one at no robot"),
        "d": (turned([2]), [0, 1, 2], "as a; robot_2 is turned away and sees nobody"),
        "e": (turned([0, 2]), [0, 1, 2], "as a; robot_0 and robot_2 are turned away, only robot_1 sees anyone"),
        "f": (turned([0, 2]), [1, 2, None], "as b; robot_0 and robot_2 are turned away, only robot_1 sees anyone"),
    }
    return {
        key: Scenario(robots=r, people=people(t), name=key, description=desc, duration=duration)
        for key, (r, t, desc) in spec.items()
    }


# ---------------------------------------------------------------------------- changes over time


def with_gaze_changes(scenario: Scenario, changes: Mapping[str, Sequence[GazeChange]], *, name: str | None = None,
                      description: str | None = None, duration: float | None = None) -> Scenario:
    """``scenario`` with the gaze of the people named in ``changes`` changing over time
    (``{person name: (GazeChange, ...)}``, replacing their changes); ``name``,
    ``description`` and ``duration`` replace the scenario's when given. A new name gives new
    noise in a trial (:func:`~gazesel.sim.streams.trial_seed`); keep the name to pair the
    trials with the unchanged scenario's."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a gazesel.sim.Scenario, got {type(scenario).__name__}")
    if not isinstance(changes, Mapping):
        raise ValueError(f"changes: expected a mapping {{person name: (GazeChange, ...)}}, got "
                         f"{type(changes).__name__}")
    known = scenario.identities
    for k in changes:
        if k not in known:
            raise ValueError(f"changes: expected the names of people in scenario {scenario.name!r} "
                             f"({', '.join(known)}), got {k!r}"[:200])
    people = [replace(p, changes=tuple(changes[p.name])) if p.name in changes else p for p in scenario.people]
    return replace(scenario, people=people, name=scenario.name if name is None else name,
                   description=scenario.description if description is None else description,
                   duration=scenario.duration if duration is None else duration)


def _looking_away(scenario: Scenario, person: str, offset: float = NOT_LOOKING_OFFSET) -> tuple[int, float]:
    """The person's index and the heading ``offset`` (rad) outward (away from the middle
    ``y = 0``) from the start position of the robot they look at first."""
    j = scenario.identities.index(person)
    p = scenario.people[j]
    if p.looks_at is None:
        raise ValueError(f"person: expected someone who looks at a robot at the start, {person!r} looks at none")
    rxy = (float(scenario.robots[p.looks_at, 0]), float(scenario.robots[p.looks_at, 1]))
    d = math.atan2(rxy[1] - p.position[1], rxy[0] - p.position[0])
    return j, float(wrap_angle(d + (-1.0 if p.position[1] > 0 else 1.0) * offset))


def glance_away(away: float = 1.0, at: float = 2.0, *, person: str = "Mary", offset: float = NOT_LOOKING_OFFSET,
                duration: float = 20.0) -> Scenario:
    """Paper scenario a in which ``person`` (looking at the robot in front of them) looks
    away for ``away`` seconds from time ``at`` (by default mid-approach: without noise their
    robot drives from 0.5 s to 4 s), then back at their robot.

    Looking away is facing ``offset`` (rad; default ``NOT_LOOKING_OFFSET``, 60 degrees)
    outward from that robot, as a person who looks at no robot does in
    :func:`paper_scenarios`: the face stays in view and scores 40 for it. At 90 degrees and
    more the cameras see a profile or the back of the head, which the sensor model's detector
    misses (``NoiseModel.max_face_angle``), so the tracks are lost. Named ``glance-<away>s``
    (``glance-<away>s-<offset in degrees>deg`` with another offset); its
    :meth:`Scenario.without_changes` is the same trial without the glance.
    """
    a = paper_scenarios(duration)["a"]
    away = check_number(away, "away", unit="seconds")
    off = check_real(offset, "offset")
    if not 0.0 < off <= math.pi:
        raise ValueError(f"offset: expected radians in (0, pi], got {offset!r}")
    j, heading = _looking_away(a, person, off)
    back = a.people[j].looks_at
    return with_gaze_changes(
        a, {person: (GazeChange(at, heading=heading), GazeChange(at + away, looks_at=back))},
        name=f"glance-{away:g}s" if off == NOT_LOOKING_OFFSET else f"glance-{away:g}s-{math.degrees(off):g}deg",
        description=f"as a; {person} looks away for {away:g} s from t = {at:g} s, then back at robot_{back}",
    )


def change_of_target(at: float = 2.0, *, duration: float = 20.0) -> Scenario:
    """Paper scenario b (Mary -> robot_1, Andy -> robot_2, Bill at no robot) in which Mary
    changes her mind at ``at`` (s) and looks at robot_0, the free robot in front of her,
    from then on: robot_1 must let her go and robot_0 come to her."""
    b = paper_scenarios(duration)["b"]
    return with_gaze_changes(
        b, {"Mary": (GazeChange(at, looks_at=0),)}, name="change-of-target",
        description=f"as b; Mary switches from robot_1 to robot_0 at t = {at:g} s",
    )


def swap_targets(at: float = 2.0, *, duration: float = 20.0) -> Scenario:
    """Paper scenario a in which Mary and Andy swap robots at ``at`` (s): Mary looks at
    robot_1 and Andy at robot_0 from then on (their robots' paths cross; robots pass
    through each other unless ``run(..., robot_collisions=True)``)."""
    a = paper_scenarios(duration)["a"]
    return with_gaze_changes(
        a, {"Mary": (GazeChange(at, looks_at=1),), "Andy": (GazeChange(at, looks_at=0),)}, name="swap",
        description=f"as a; Mary and Andy swap robots (0 <-> 1) at t = {at:g} s",
    )


def late_look(at: float = 3.0, *, duration: float = 20.0) -> Scenario:
    """Paper scenario a in which Bill starts looking late: until ``at`` (s) he looks at no
    robot (``NOT_LOOKING_OFFSET`` outward from robot_2, as in b), from then on at robot_2."""
    a = paper_scenarios(duration)["a"]
    j, heading = _looking_away(a, "Bill")
    bill = replace(a.people[j], looks_at=None, heading=heading, changes=(GazeChange(at, looks_at=2),))
    people = [bill if k == j else p for k, p in enumerate(a.people)]
    return replace(a, people=people, name="late-look",
                   description=f"as a; Bill looks at no robot until t = {at:g} s, then at robot_2")


# ---------------------------------------------------------------------------- random


def _bearing_from(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Directions (rad) from point ``p`` (2,) to each of the points ``q`` (n, 2)."""
    d = q - p
    return np.arctan2(d[:, 1], d[:, 0])


def _segment_distance(a: NDArray[np.float64], b: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distances of the points ``q`` (n, 2) from the segment ``a``-``b``."""
    ab = b - a
    t = np.clip(((q - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.hypot(*(q - (a + t[:, None] * ab)).T)


RANDOM_NAMES = ("Ada", "Ben", "Cleo", "Dev", "Eva", "Finn", "Gus", "Hana", "Ivo", "Jun", "Kim", "Lea")
"""The identity labels :func:`random_scenario` gives its people, in order."""


def random_scenario(
    seed: int,
    n_robots: int | None = None,
    n_people: int | None = None,
    *,
    fov: float = PAPER_FOV,
    detection_range: float = PAPER_DETECTION_RANGE,
    p_turned: float = 0.3,
    p_not_looking: float = 0.2,
    min_separation: float = math.radians(15.0),
    min_single_view: int = 1,
    path_clearance: float = 0.45,
    duration: float = 25.0,
    max_attempts: int = 5000,
) -> Scenario:
    """A random, well-posed scenario: 3-6 robots and people, some seen by one robot only.

    The same ``seed`` always gives the same scenario. ``n_robots`` and ``n_people``
    default to a random count in 3..6 each (drawn from the seed). Robots stand in a loose
    row across ``y`` (0.4-0.7 m apart, ``x`` jittered by up to 0.3 m) and face the people
    (+x, give or take 20 degrees); each is turned away (a random yaw at least 60 degrees off
    +x) with probability ``p_turned``, as in the paper's d-f. People stand 1.0-1.9 m in front
    of the row, at least 0.5 m apart and 0.6 m from every robot. Each person looks at a
    distinct robot, or (probability ``p_not_looking``, and always once the robots are used
    up) at no robot, facing 60-90 degrees away from the nearest robot so that their face is
    still seen but scores below the threshold (:data:`NOT_LOOKING_OFFSET`).

    A draw is kept only if the problem is well posed for *any* method: every person is in
    the view (field of view and range, at the start) of at least one robot, at least
    ``min_single_view`` people are in the view of exactly one robot ("unseen by every
    robot but one"), at least one person looks at a robot, and from every gazing person
    every other robot is at least ``min_separation`` (rad) away from the robot they look at
    (closer robots could not be told apart even without noise), and no other person stands
    within ``path_clearance`` (m; default a person's 0.15 m, a Create's 0.17 m and a margin)
    of the straight line from a looked-at robot to its person (the paper's robots drive
    straight at the person and stop at a bump; navigation is its future work). Raises ``RuntimeError``
    if ``max_attempts`` draws all fail (constraints that cannot be met together).
    """
    rng = np.random.default_rng([check_int(seed, "seed", low=0), 0x6A7E5E1])
    n_r = int(rng.integers(3, 7)) if n_robots is None else check_int(n_robots, "n_robots", 1, 12)
    n_p = int(rng.integers(3, 7)) if n_people is None else check_int(n_people, "n_people", 1, len(RANDOM_NAMES))
    fov, det = _view(fov, detection_range)
    p_turned = check_fraction(p_turned, "p_turned")
    p_not_looking = check_fraction(p_not_looking, "p_not_looking")
    sep = check_real(min_separation, "min_separation")
    if not 0.0 <= sep < math.pi:
        raise ValueError(f"min_separation: expected radians in [0, pi), got {min_separation!r}")
    single = check_int(min_single_view, "min_single_view", 0, n_p)
    attempts = check_int(max_attempts, "max_attempts", 1, 10**7)
    clear = check_number(path_clearance, "path_clearance", allow_zero=True, unit="metres")

    for _ in range(attempts):
        drawn = _draw_robots(rng, n_r, p_turned)
        if drawn is None:
            continue
        robots, turned = drawn
        people_xy = _draw_people(rng, robots, n_p)
        if people_xy is None:
            continue
        vis = visible(robots, people_xy, fov, det)
        seen_by = vis.sum(axis=0)
        if np.any(seen_by == 0) or int(np.sum(seen_by == 1)) < single:
            continue
        free = list(rng.permutation(n_r))
        targets: list[int | None] = []
        for _ in range(n_p):
            if not free or rng.random() < p_not_looking:
                targets.append(None)
            else:
                targets.append(int(free.pop()))
        if all(t is None for t in targets):
            continue
        people: list[Person] = []
        for j, tgt in enumerate(targets):
            person = _random_person(rng, j, tgt, robots, people_xy, sep, clear)
            if person is None:
                break
            people.append(person)
        if len(people) < n_p:
            continue
        looks = ", ".join(f"{p.name}->{'none' if p.looks_at is None else f'robot_{p.looks_at}'}" for p in people)
        return Scenario(
            robots=robots, people=people, fov=fov, detection_range=det, name=f"random-{int(seed)}",
            description=f"{n_r} robots ({int(turned.sum())} turned away), {n_p} people: {looks}", duration=duration,
        )
    raise RuntimeError(
        f"random_scenario: no well-posed scenario with {n_r} robots and {n_p} people in {attempts} draws "
        f"(seed {seed}); relax min_separation, min_single_view or p_turned"
    )


def _draw_robots(rng: np.random.Generator, n_r: int,
                 p_turned: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]] | None:
    """A loose row of robots facing +x, some turned away (``None``: all turned, draw again)."""
    gaps = rng.uniform(0.4, 0.7, n_r - 1)
    ys = np.concatenate([[0.0], np.cumsum(gaps)])
    ys -= ys.mean()
    xs = rng.uniform(-0.15, 0.15, n_r)
    yaws = rng.uniform(-math.radians(20.0), math.radians(20.0), n_r)
    turned = rng.random(n_r) < p_turned
    if turned.all():
        return None
    for i in np.flatnonzero(turned):
        off = rng.uniform(math.radians(60.0), math.radians(150.0))
        yaws[i] = off if rng.random() < 0.5 else -off
    return np.column_stack([xs, ys, yaws]), turned


def _draw_people(rng: np.random.Generator, robots: NDArray[np.float64], n_p: int) -> NDArray[np.float64] | None:
    """``n_p`` people 1.0-1.9 m in front of the row, apart from each other and the robots (``None``:
    not placed in 200 tries)."""
    ys = robots[:, 1]
    half = 0.5 * (ys.max() - ys.min()) + 0.4
    people_xy = np.empty((n_p, 2))
    placed = 0
    for _try in range(200):
        if placed == n_p:
            break
        p = np.array([rng.uniform(1.0, 1.9), rng.uniform(-half, half)])
        if np.any(np.hypot(*(robots[:, :2] - p).T) < 0.6):
            continue
        if placed and np.any(np.hypot(*(people_xy[:placed] - p).T) < 0.5):
            continue
        people_xy[placed] = p
        placed += 1
    return people_xy if placed == n_p else None


def _random_person(rng: np.random.Generator, j: int, tgt: int | None, robots: NDArray[np.float64],
                   people_xy: NDArray[np.float64], sep: float, clear: float) -> Person | None:
    """Person ``j`` looking at robot ``tgt`` (or at none), or ``None`` when that is not well posed."""
    dirs = _bearing_from(people_xy[j], robots[:, :2])
    name = RANDOM_NAMES[j]
    xy = (float(people_xy[j, 0]), float(people_xy[j, 1]))
    if tgt is None:
        nearest = dirs[int(np.argmin(np.hypot(*(robots[:, :2] - people_xy[j]).T)))]
        for _h in range(50):
            side = rng.choice([-1.0, 1.0])  # drawn before the offset, as the seeded scenarios were
            cand = float(nearest + side * rng.uniform(NOT_LOOKING_OFFSET, math.radians(90.0)))
            if np.all(np.abs(wrap_angle(dirs - cand)) >= NOT_LOOKING_OFFSET - 1e-9):
                return Person(name, xy, looks_at=None, heading=cand)
        return None
    others = np.delete(dirs, tgt)
    if others.size and np.min(np.abs(wrap_angle(others - dirs[tgt]))) < sep:
        return None
    bystanders = np.delete(people_xy, j, 0)
    if len(people_xy) > 1 and np.min(_segment_distance(robots[tgt, :2], people_xy[j], bystanders)) < clear:
        return None  # another person stands in the robot's straight path (the paper has no path planner)
    return Person(name, xy, looks_at=tgt)


def random_scenarios(count: int, seed: int = 0, **options: Any) -> list[Scenario]:
    """``count`` scenarios of :func:`random_scenario` with seeds ``seed, seed + 1, ...``."""
    n = check_int(count, "count", 0, 10**6)
    seed = check_int(seed, "seed", low=0)
    return [random_scenario(seed + k, **options) for k in range(n)]
