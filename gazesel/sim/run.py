"""One simulated experiment: only the camera is simulated, everything else is gazesel's.

Every simulated robot is the :class:`~gazesel.robot.loop.RobotLoop` that ``gazesel
robot`` runs, composed by the same :class:`~gazesel.methods.Method`, with one seam: its
perception is a :class:`~gazesel.sim.perception.SensorPerception`, which takes the sensor
model's observations (face boxes, identity votes, head poses with the noise of
:class:`~gazesel.sim.sensor.NoiseModel`) where a real robot's
:class:`~gazesel.vision.pipeline.Perception` takes camera frames. After that seam it is one
code path: ego-motion, the tracker and its smoothing, the
:class:`~gazesel.robot.reporter.ScoreReporter`, a real :class:`~gazesel.fleet.nodes.RobotNode`
on a real transport (in-process, or Zenoh on 127.0.0.1), the selection feedback and the
:class:`~gazesel.hw.approach.ApproachController` driving a :class:`~gazesel.hw.twin.SimRobot`.
A real :class:`~gazesel.fleet.server.SelectionServer` behind a
:class:`~gazesel.fleet.nodes.ServerNode` (clock = simulated time) averages and selects.

Per frame (simulated time, ``1 / fps`` seconds a frame, no sleeps): every robot steps (its
camera sees the people; it reports, takes the selection that has reached it and drives),
then the server takes this frame's reports and sends its selections, which reach the robots
before their next frame (one frame of latency, as over a network), then the world moves.

A robot that cannot see the person who selected it turns toward that person's world
position (Eq 7) as the fleet knows it: each robot puts the world positions of the
identities it tracks into its report, and the server sends each selected robot the mean for
the person who selected it (``Assignment.position``). Only the robots' own estimates go in,
no ground truth.

The outcome follows the paper's count (IV-E): a trial succeeds when every robot ended at
the right person for the final intent (a person's gaze may change over time:
:class:`~gazesel.sim.world.GazeChange`): each selected robot within ``stop_distance + success_tolerance`` of the
person who looks at it and facing them (within ``facing_tolerance``), and each robot nobody
looks at approaching nobody (not within that reach of anyone, nor more than half-way to
anyone). ``strict_success`` also asks that those robots did not move from their start.

How the selection behaved over time is measured by two pure functions of the trace of
``(time, selection)`` and the intents (:meth:`~gazesel.sim.world.Scenario.intents`):
:func:`count_flicker` (selection changes that no change of intent explains) and
:func:`switch_latency` (from the last change of intent to the selection first matching it).
"""

from __future__ import annotations

import math
import socket
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from ..geometry import bearing
from ..methods import GAZESEL, Method, resolve_method
from .delay import NamingDelay, get_delay
from .perception import SensorPerception
from .sensor import NoiseModel, SensorModel, get_noise
from .streams import trial_seed
from .world import Scenario

__all__ = ["Trace", "Outcome", "run", "count_flicker", "switch_latency"]


@dataclass(frozen=True, eq=False)
class Trace:
    """What happened, frame by frame (for plots): ``T`` frames, ``R`` robots, ``P`` people.

    ``times`` ``(T,)`` s; ``robots`` ``(T, R, 3)`` poses; ``people`` ``(T, P, 3)`` face poses;
    ``selection`` ``(T, R)`` the index of the person who selected each robot on the server
    (``-1`` none); ``states`` ``(T, R)`` the approach controllers' state names; ``intent``
    ``(T, R)`` the correct selection at each frame, coded as ``selection`` (the scenario's
    :meth:`~gazesel.sim.world.Scenario.expected` at that time).
    """

    times: NDArray[np.float64]
    robots: NDArray[np.float64]
    people: NDArray[np.float64]
    selection: NDArray[np.int64]
    states: tuple[tuple[str, ...], ...]
    intent: NDArray[np.int64] | None = None


@dataclass(frozen=True, eq=False)
class Outcome:
    """The result of one :func:`run`.

    * ``success`` — every robot ended at the right person for the final intent (the
      paper's count, IV-E, against the correct selection at the end); ``robot_ok`` per robot.
    * ``selection`` / ``expected`` — the server's final selection and the correct one at the
      end (the final intent), ``{robot name: identity or None}``.
    * ``time_to_first_correct`` — seconds from the start of gazing (t = 0) to the first
      frame in which the server's selection was entirely correct (for the intent of that
      time; ``None``: never).
    * ``time_to_approach`` — seconds until the success condition held for good (``None``:
      not at the end), the analogue of Table IX's times.
    * ``selection_changes`` — how often the server's selection changed (the first
      selection counts).
    * ``flicker`` — the number of frames in which the server's selection changed in a way
      that no change of intent explains (:func:`count_flicker`, whose docstring has the
      rule): until the selection is first entirely correct every change is explained; after
      that, a change counts unless it is a robot *switching* after a change of intent moving
      toward the new intent (taking the person who now looks at it, or letting go of one who
      no longer does), until the selection is entirely correct again. In a world without
      changes: how often the selection changed after first being entirely correct.
    * ``switch_latency`` — seconds from the last change of intent to the first frame in
      which the server's selection equals the final intent (:func:`switch_latency`;
      ``None`` without a change of intent, or when it never does).
    * ``duration`` — simulated seconds run; ``frames`` — frames run.
    * ``final_distances`` — each selected robot's final distance to its person (``None``
      for robots nobody looks at); ``idle_moved`` — the farthest a robot nobody looks at
      ended from its start (m), and ``strict_success`` — ``success`` with every such robot
      within ``success_tolerance`` of its start (no twitching toward anyone).
    * ``delay`` — the name of the sensor's :class:`~gazesel.sim.delay.NamingDelay`
      (``"none"``: instant).
    """

    scenario: str
    method: str
    noise: str
    seed: int
    success: bool
    robot_ok: tuple[bool, ...]
    selection: dict[str, str | None]
    expected: dict[str, str | None]
    time_to_first_correct: float | None
    time_to_approach: float | None
    selection_changes: int
    flicker: int
    duration: float
    frames: int
    final_distances: tuple[float | None, ...]
    idle_moved: float = 0.0
    strict_success: bool = False
    switch_latency: float | None = None
    delay: str = "none"
    trace: Trace | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able summary (no trace)."""
        return {
            "scenario": self.scenario, "method": self.method, "noise": self.noise, "seed": self.seed,
            "success": self.success, "robot_ok": list(self.robot_ok), "selection": dict(self.selection),
            "expected": dict(self.expected), "time_to_first_correct": self.time_to_first_correct,
            "time_to_approach": self.time_to_approach, "selection_changes": self.selection_changes,
            "flicker": self.flicker, "duration": self.duration, "frames": self.frames,
            "final_distances": list(self.final_distances), "idle_moved": self.idle_moved,
            "strict_success": self.strict_success, "switch_latency": self.switch_latency, "delay": self.delay,
        }


# ---------------------------------------------------------------------------- measures over time

_K = TypeVar("_K", bound=Hashable)
_V = TypeVar("_V", bound=Hashable)
Selection = Mapping[Any, Any]
"""A selection or an intent: ``{robot: person or None}`` for every robot."""


def _check_timeline(seq: Any, name: str, keys: frozenset[Hashable] | None) -> list[tuple[float, Selection]]:
    if isinstance(seq, (str, bytes)) or not isinstance(seq, Sequence):
        raise ValueError(f"{name}: expected a sequence of (time, {{robot: person or None}}), got "
                         f"{type(seq).__name__}")
    out: list[tuple[float, Selection]] = []
    prev = -math.inf
    for i, item in enumerate(seq):
        if not isinstance(item, (tuple, list)) or len(item) != 2 or not isinstance(item[1], Mapping):
            raise ValueError(f"{name}[{i}]: expected a pair (time, {{robot: person or None}}), got {item!r}"[:200])
        t, m = item
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not math.isfinite(t):
            raise ValueError(f"{name}[{i}][0]: expected a finite time (seconds), got {t!r}"[:200])
        if t <= prev:
            raise ValueError(f"{name}[{i}][0]: expected a time after {name}[{i - 1}][0] = {prev!r} "
                             f"(strictly increasing), got {t!r}")
        if keys is not None and frozenset(m) != keys:
            raise ValueError(f"{name}[{i}][1]: expected the robots {sorted(map(str, keys))}, got "
                             f"{sorted(map(str, m))}"[:200])
        prev = float(t)
        out.append((float(t), m))
    return out


def _timelines(trace: Any, intents: Any) -> tuple[list[tuple[float, Selection]], list[tuple[float, Selection]]]:
    ints = _check_timeline(intents, "intents", None)
    if not ints:
        raise ValueError("intents: expected at least one (time, intent), the intent from the start, got none")
    keys = frozenset(ints[0][1])
    ints = _check_timeline(intents, "intents", keys)
    tr = _check_timeline(trace, "trace", keys)
    if tr and tr[0][0] < ints[0][0]:
        raise ValueError(f"intents[0][0]: expected a time <= the trace's first time {tr[0][0]!r}, "
                         f"got {ints[0][0]!r}")
    return tr, ints


def count_flicker(trace: Sequence[tuple[float, Mapping[_K, _V | None]]],
                  intents: Sequence[tuple[float, Mapping[_K, _V | None]]]) -> int:
    """The number of frames in which the selection changed in a way no change of intent explains.

    ``trace`` is the server's selection frame by frame, ``(time, {robot: person or None})``
    with strictly increasing times; ``intents`` the correct selection over time,
    ``(time, {robot: person or None})`` with strictly increasing times, each holding from its
    time until the next, the first at or before the trace's start (what
    :meth:`~gazesel.sim.world.Scenario.intents` gives). Both name the same robots.

    The rule. A frame's selection *changed* when it differs from the previous frame's (the
    first frame: from "nobody selected"). Every change is explained until the first frame in
    which the selection equals the intent (the decision being made: its cost is the time to
    the first correct selection, as it always was). A change of intent (the intent at a
    frame differs from the one at the previous frame's time, or changed and changed back in
    between) makes the robots whose correct person it changes *switching* until the next
    frame in which the selection equals the intent. A change of a switching robot's selection
    is explained when it moves toward the intent: the robot takes the person who now looks at
    it, or it lets go of a person who does not (selects nobody where it had someone other than
    its intended person). Every other change of a robot's selection is unexplained, and a
    frame with at least one unexplained change counts as one flicker. So a robot that goes
    back to someone who looked away, a release or a swap of a robot whose intent did not
    change, or a robot taken by a wrong person while switching, all count.

    With a single intent (a world without changes) this is exactly the number of frames in
    which the selection changed after it was first entirely correct.
    """
    tr, ints = _timelines(trace, intents)
    robots = list(ints[0][1])
    prev: Selection = {r: None for r in robots}
    initial = True
    switching: set[Hashable] = set()
    j = 0
    flicker = 0
    for t, sel in tr:
        while j + 1 < len(ints) and ints[j + 1][0] <= t:
            old, new = ints[j][1], ints[j + 1][1]
            switching.update(r for r in robots if old[r] != new[r])
            j += 1
        want = ints[j][1]
        if not initial:
            for r in robots:
                if sel[r] == prev[r]:
                    continue
                toward = sel[r] == want[r] or (sel[r] is None and prev[r] != want[r])
                if r not in switching or not toward:
                    flicker += 1
                    break
        if all(sel[r] == want[r] for r in robots):
            initial = False
            switching.clear()
        prev = sel
    return flicker


def switch_latency(trace: Sequence[tuple[float, Mapping[_K, _V | None]]],
                   intents: Sequence[tuple[float, Mapping[_K, _V | None]]]) -> float | None:
    """Seconds from the last change of intent to the first frame at or after it whose
    selection equals the final intent; ``None`` when the intent never changed or the selection
    never matched it after its last change. ``trace`` and ``intents`` are as in
    :func:`count_flicker`; intents after the trace's last frame do not count (they never
    happened in it), and an entry equal to the one before it is no change."""
    tr, ints = _timelines(trace, intents)
    if tr:
        ints = [e for e in ints if e[0] <= tr[-1][0]] or ints[:1]
    changes = [ints[k][0] for k in range(1, len(ints)) if dict(ints[k][1]) != dict(ints[k - 1][1])]
    if not changes:
        return None
    last, final = changes[-1], ints[-1][1]
    robots = list(final)
    for t, sel in tr:
        if t >= last and all(sel[r] == final[r] for r in robots):
            return t - last
    return None


# ---------------------------------------------------------------------------- transports


class _SimClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Fleet:
    """The server node and the robot nodes on one transport, stepped in lock-step."""

    def __init__(self, kind: str, fleet: str, robots: Sequence[str], server: Any, clock: _SimClock,
                 timeout: float) -> None:
        from ..fleet.nodes import RobotNode, ServerNode

        self.kind = kind
        self.timeout = timeout
        self._closers: list[Any] = []
        server_ep: Any
        robot_eps: list[Any]
        if kind == "inproc":
            from ..fleet.transport import InProcessBus

            bus = InProcessBus()
            self._closers.append(bus)
            server_ep = bus.server(fleet)
            robot_eps = [bus.robot(fleet, r) for r in robots]
        elif kind == "zenoh":
            from ..fleet.transport.zenoh_transport import ZenohConfig, ZenohTransport

            port = _free_loopback_port()
            st = ZenohTransport(ZenohConfig.for_server(f"tcp/127.0.0.1:{port}"))
            st.open(wait=5.0)
            self._closers.append(st)
            server_ep = st.server(fleet)
            robot_eps = []
            for r in robots:
                rt = ZenohTransport(ZenohConfig.for_robot(f"tcp/127.0.0.1:{port}"))
                rt.open(wait=5.0)
                self._closers.append(rt)
                robot_eps.append(rt.robot(fleet, r))
        else:
            raise ValueError(f"transport: expected 'inproc' or 'zenoh', got {kind!r}")
        # republish=None: a lost message cannot happen in lock-step; the change messages suffice
        self.server_node = ServerNode(server, server_ep, republish=None)
        self.server_node.open()
        self.nodes = [RobotNode(r, ep, fleet=fleet, clock=clock, epoch=i + 1)
                      for i, (r, ep) in enumerate(zip(robots, robot_eps, strict=True))]
        for n in self.nodes:
            n.open()
        self.server = server
        self._goal = 0
        if kind == "zenoh":
            self._wait(lambda: len(server.tokens) >= len(robots), "the robots' liveliness tokens")

    def _wait(self, cond: Callable[[], bool], what: str) -> None:
        import time

        deadline = time.monotonic() + self.timeout
        while not cond():
            if time.monotonic() > deadline:
                raise TimeoutError(f"zenoh transport: {what} did not arrive within {self.timeout:g} s on 127.0.0.1")
            self.server_node.step(0.01)

    def expect(self, sent: int) -> None:
        """Call before the robots send ``sent`` reports of a frame."""
        self._goal = self.server.counters.received + sent

    def exchange(self) -> None:
        """Deliver this frame's reports to the server and its answers to the robots."""
        if self.kind == "inproc":
            self.server_node.step(0.0)  # the answers wait in each robot's inbox for its next step
            return
        import time

        deadline = time.monotonic() + self.timeout
        # Lock-step: hand the server all of this frame's reports before it computes, as the
        # in-process bus does (ServerNode.step would compute after whatever has arrived), and
        # wait until its answers have reached every robot, so a run does not depend on timing.
        ep = self.server_node.endpoint
        while self.server.counters.received < self._goal:
            ev = ep.recv(0.005)
            if ev is not None:
                self.server_node.handle(ev)
            elif time.monotonic() > deadline:
                raise TimeoutError(f"zenoh transport: reports did not arrive within {self.timeout:g} s on 127.0.0.1")
        self.server_node.step(0.0)
        cur = self.server.selection
        for n in self.nodes:
            want = cur.identity_of(n.robot)
            n.poll(0.0)
            while (None if n.assignment is None else n.assignment.identity) != want:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"zenoh transport: the selection did not reach {n.robot} "
                                       f"within {self.timeout:g} s")
                n.poll(0.005)

    def close(self) -> None:
        for n in self.nodes:
            n.close()
        self.server_node.close()
        for c in reversed(self._closers):
            c.close()


# ---------------------------------------------------------------------------- the run


def _robot_ok(pose: NDArray[np.float64], start: NDArray[np.float64], target: NDArray[np.float64] | None,
              people: NDArray[np.float64], reach: float, facing: float) -> bool:
    """The paper's count for one robot: at its person and facing them, or approaching nobody.

    A robot nobody looks at "approached" a person when it is within ``reach`` of them or has
    closed more than half of its starting distance to them.
    """
    d_all = np.hypot(people[:, 0] - pose[0], people[:, 1] - pose[1])
    if target is None:
        d0 = np.hypot(people[:, 0] - start[0], people[:, 1] - start[1])
        return bool(np.all(d_all > reach) and np.all(d_all > 0.5 * d0))
    d = math.hypot(target[0] - pose[0], target[1] - pose[1])
    return bool(d <= reach and abs(float(bearing(pose, target))) <= facing)


def run(
    scenario: Scenario,
    seed: int = 0,
    noise: str | NoiseModel = "paper",
    method: str | Method = GAZESEL,
    *,
    transport: str = "inproc",
    fps: float = 10.0,
    duration: float | None = None,
    settle: float = 2.0,
    success_tolerance: float = 0.25,
    facing_tolerance: float = math.radians(30.0),
    record: bool = True,
    fleet: str = "sim",
    timeout: float = 5.0,
    on_frame: Callable[[dict[str, Any]], None] | None = None,
    on_server: Callable[[Any], None] | None = None,
    robot_collisions: bool = False,
    delay: str | NamingDelay | None = None,
) -> Outcome:
    """Run one experiment of ``scenario`` and return its :class:`Outcome`.

    ``seed`` and the scenario's name fix every random draw
    (:func:`~gazesel.sim.streams.trial_seed`: the same seed and scenario give the same
    outcome, also over Zenoh; the same seed in two scenarios gives independent noise; the
    method is not part of the key, so two methods run on one trial see the same noise);
    ``noise`` is a preset name (``"paper"``, ``"measured"``) or a
    :class:`~gazesel.sim.sensor.NoiseModel`; ``method`` is a :class:`~gazesel.methods.Method`,
    a preset name (``"paper"``, ``"gazesel"``) or a method file (default
    :data:`~gazesel.methods.GAZESEL`), used as is under every noise level. ``transport`` is
    ``"inproc"`` or ``"zenoh"`` (real Zenoh sessions on 127.0.0.1; ``timeout`` bounds each
    wait, in wall-clock seconds). ``fps`` is the camera and control rate. The run lasts
    ``duration`` simulated seconds (default the scenario's) or ends early once every robot
    has been settled (arrived or idle, and the selection unchanged) for ``settle`` seconds.
    A scenario whose people change their gaze (:class:`~gazesel.sim.world.GazeChange`) does
    not end early before its last change of intent. ``record`` keeps a :class:`Trace`.
    People are obstacles for the robots' bumpers (a bump stops a robot's approach, as the
    real controller does). Robots pass through each other unless ``robot_collisions`` is true:
    the paper drives straight at the person and leaves navigation to future work (section VI),
    so crossings are not held against the selection.
    ``on_frame(info)`` is called after every frame with a dict of the frame's ``t``, the
    ``server``, the ``trackers``, the ``robots`` (``SimRobot``), the ``selection``, the
    controllers' ``commands``, the robots' ``poses``, the true ``faces``, each robot's sensor
    ``observations`` and its :class:`~gazesel.robot.loop.RobotStep` (``steps``), for
    studies and debugging; it must not change them. ``on_server(server)`` is called once with
    the trial's :class:`~gazesel.fleet.server.SelectionServer` as soon as it is built, before any
    robot reports (to attach a recorder or a view to it: ``gazesel demo --record``, ``--foxglove``).
    ``delay`` is the simulated camera's time to report a face that came into view
    (:mod:`gazesel.sim.delay`): ``None`` (default) or ``"method"`` the method's
    (:func:`~gazesel.sim.delay.delay_for`: the paper's perception gets the paper's measured
    delay, every other method gazesel's), ``"none"`` the instant sensor, ``"gazesel"`` /
    ``"paper"`` a preset, or a :class:`~gazesel.sim.delay.NamingDelay`. It is drawn from the
    trial's own streams, so it does not change the seeding rules.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a gazesel.sim.Scenario, got {type(scenario).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    nz = get_noise(noise)
    m = resolve_method(method)
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (0 < fps <= 1000):
        raise ValueError(f"fps: expected a frame rate in (0, 1000] Hz, got {fps!r}")
    total = scenario.duration if duration is None else float(duration)
    if not (total > 0 and math.isfinite(total)):
        raise ValueError(f"duration: expected a positive number of seconds, got {duration!r}")
    if transport not in ("inproc", "zenoh"):
        raise ValueError(f"transport: expected 'inproc' or 'zenoh', got {transport!r}")
    dl = get_delay(delay, m)
    trial = _Trial(scenario, int(seed), nz, m, fps=float(fps), total=total, fleet=fleet,
                   success_tolerance=success_tolerance, facing_tolerance=facing_tolerance, record=record,
                   robot_collisions=robot_collisions, delay=dl)
    if on_server is not None:
        on_server(trial.server)
    net = _Fleet(transport, fleet, trial.names, trial.server, trial.clock, timeout)
    try:
        loops = trial.robot_loops(net.nodes)
        for k in range(trial.n_frames):
            if trial.frame(k, loops, net, on_frame, settle):
                break
    finally:
        net.close()
        for b in trial.bots:
            b.close()
    return trial.outcome()


class _Trial:
    """One experiment of :func:`run`: the world, the robots and the server, and what is measured
    frame by frame (the ground truth is used only to evaluate, never fed back)."""

    def __init__(self, sc: Scenario, seed: int, nz: NoiseModel, m: Method, *, fps: float, total: float, fleet: str,
                 success_tolerance: float, facing_tolerance: float, record: bool, robot_collisions: bool,
                 delay: NamingDelay) -> None:
        from ..hw.pose import SimPoseSource
        from ..hw.twin import SimRobot

        self.sc, self.seed, self.nz, self.m = sc, seed, nz, m
        self.n_r, self.n_p = sc.n_robots, len(sc.people)
        self.names = list(sc.robot_names or ())  # a Scenario always fills them in
        self.ids = list(sc.identities)
        self.dt = 1.0 / fps
        # the noise depends on the trial (seed and scenario), never on the method: see streams.py
        # the delay is the method's perception's, and a sighting ends when its tracker drops the track
        self.sensor = SensorModel(nz, self.n_r, self.n_p, fov=sc.fov, detection_range=sc.detection_range,
                                  seed=trial_seed(sc, seed), delay=delay, forget_after=m.tracker.remove_after)
        self.obstacles = [(p.position[0], p.position[1], p.radius) for p in sc.people]
        self.bots = [SimRobot(sc.robots[i], name=self.names[i], obstacles=self.obstacles,
                              max_substep=min(0.02, self.dt)) for i in range(self.n_r)]
        self.clock = _SimClock()
        self.server = m.build_server(fleet, clock=self.clock, liveliness=True, epoch=seed + 1)
        self.n_frames = int(math.floor(total * fps + 1e-9)) + 1
        # the intent over the run: (time, {robot index: person index or None}), one entry per change
        self.intents_idx = sc.intents(until=(self.n_frames - 1) * self.dt + 1e-9)
        self.last_change = self.intents_idx[-1][0]
        self.intents = [(t_i, self._named(e)) for t_i, e in self.intents_idx]
        self.starts = np.array([b.pose_array() for b in self.bots])
        self.reach = m.approach.stop_distance + success_tolerance
        self.success_tolerance, self.facing_tolerance = success_tolerance, facing_tolerance
        self.record, self.robot_collisions = record, robot_collisions
        self.times: list[float] = []
        self.robot_tr: list[NDArray[np.float64]] = []
        self.people_tr: list[NDArray[np.float64]] = []
        self.sel_tr: list[list[int]] = []
        self.state_tr: list[tuple[str, ...]] = []
        self.intent_tr: list[list[int]] = []
        self.sel_frames: list[tuple[float, dict[str, str | None]]] = []  # for count_flicker / switch_latency
        self.cur_intent = 0
        self.id_index = {h: j for j, h in enumerate(self.ids)}
        self.first_correct: float | None = None
        self.ok_since: float | None = None
        self.changes = 0
        self.last_sel: dict[str, str | None] | None = None
        self.settled_since: float | None = None
        self.prev_sel: dict[str, str | None] | None = None
        self.frames = 0
        self.final_ok: list[bool] = [False] * self.n_r
        self.known = SimPoseSource(dict(zip(self.names, self.bots, strict=True)))  # every robot knows every pose
        for b in self.bots:
            b.connect()

    def _named(self, e: Mapping[int, int | None]) -> dict[str, str | None]:
        return {self.names[r]: (None if j is None else self.ids[j]) for r, j in e.items()}

    def robot_loops(self, nodes: Sequence[Any]) -> list[Any]:
        """Every robot's :class:`~gazesel.robot.RobotLoop`, composed by the method as on a real robot."""
        from ..hw.feedback import Speaker

        speaker = Speaker("silent")
        return [self.m.build_robot_loop(nodes[i], SensorPerception(self.sensor, self.ids, self.m), self.known,
                                        robot=self.bots[i], speaker=speaker, robots=self.names, clock=self.clock)
                for i in range(self.n_r)]

    def frame(self, k: int, loops: Sequence[Any], net: Any, on_frame: Callable[[dict[str, Any]], None] | None,
              settle: float) -> bool:
        """Run frame ``k``: every robot's step, the server's answer, the evaluation; true when settled."""
        from ..hw.approach import ApproachState

        t = k * self.dt
        self.clock.now = t
        # the intent changes at the frame where the people's gaze does (Person.target_at(t))
        while self.cur_intent + 1 < len(self.intents) and self.intents[self.cur_intent + 1][0] <= t:
            self.cur_intent += 1
        expected = self.intents[self.cur_intent][1]
        poses = np.array([b.pose_array() for b in self.bots])
        faces = self.sc.people_poses(poses, t)
        seen = []
        steps = []
        net.expect(self.n_r)
        for i in range(self.n_r):
            obs = self.sensor.observe(i, poses[i], faces, t)
            seen.append(obs)
            steps.append(loops[i].step(obs))
        net.exchange()

        cur = self.server.selection
        sel = {r: cur.identity_of(r) for r in self.names}
        if sel != self.last_sel and (self.last_sel is not None or any(v is not None for v in sel.values())):
            self.changes += 1
        self.last_sel = sel
        self.sel_frames.append((t, sel))
        if self.first_correct is None and sel == expected:
            self.first_correct = t
        cmds = [st.feedback.approach for st in steps]
        states = [c.state.value for c in cmds]
        self._evaluate(t, poses, faces, sel, states)
        self.frames = k + 1
        if on_frame is not None:
            on_frame({"t": t, "server": self.server, "trackers": [lp.perception.tracker for lp in loops],
                      "robots": self.bots, "selection": sel, "commands": cmds, "poses": poses, "faces": faces,
                      "observations": seen, "steps": steps})
        done = (ApproachState.ARRIVED.value, ApproachState.IDLE.value, ApproachState.BUMPED.value)
        quiet = self.changes > 0 and sel == self.prev_sel and all(s in done for s in states) and t >= self.last_change
        self.settled_since = (t if self.settled_since is None else self.settled_since) if quiet else None
        self.prev_sel = sel
        if self.settled_since is not None and t - self.settled_since >= settle:
            return True
        for i, b in enumerate(self.bots):  # people (and, if asked, the other robots) are obstacles
            if self.robot_collisions:
                b.obstacles = self.obstacles + [(poses[j, 0], poses[j, 1], self.bots[j].radius)
                                                for j in range(self.n_r) if j != i]
            b.step(self.dt)
        return False

    def _evaluate(self, t: float, poses: NDArray[np.float64], faces: NDArray[np.float64],
                  sel: dict[str, str | None], states: list[str]) -> None:
        """Score the frame against the ground truth (never fed back) and keep the trace."""
        expected_idx = self.intents_idx[self.cur_intent][1]
        pp = self.sc.people_positions(t)
        oks = [
            _robot_ok(poses[i], self.starts[i], None if expected_idx[i] is None else pp[expected_idx[i]], pp,
                      self.reach, self.facing_tolerance)
            for i in range(self.n_r)
        ]
        self.final_ok = oks
        self.ok_since = (t if self.ok_since is None else self.ok_since) if all(oks) else None
        if self.record:
            self.times.append(t)
            self.robot_tr.append(poses)
            self.people_tr.append(faces)
            self.sel_tr.append([-1 if (h := sel[r]) is None else self.id_index[h] for r in self.names])
            self.state_tr.append(tuple(states))
            self.intent_tr.append([-1 if (e := expected_idx[i]) is None else e for i in range(self.n_r)])

    def outcome(self) -> Outcome:
        """The :class:`Outcome` of the frames run."""
        n_r, dt, frames = self.n_r, self.dt, self.frames
        final_pose = np.array([b.pose_array() for b in self.bots])
        # the final intent: the run reached the last change of intent (it does not end early before it)
        expected_idx, expected = self.intents_idx[self.cur_intent][1], self.intents[self.cur_intent][1]
        intents_at = self.intents[:self.cur_intent + 1]
        pp = self.sc.people_positions((frames - 1) * dt)
        dists = tuple(
            None if expected_idx[i] is None else float(math.hypot(*(pp[expected_idx[i]] - final_pose[i, :2])))
            for i in range(n_r)
        )
        success = bool(all(self.final_ok))
        moved = [float(math.hypot(*(final_pose[i, :2] - self.starts[i, :2]))) for i in range(n_r)
                 if expected_idx[i] is None]
        idle_moved = max(moved) if moved else 0.0
        trace = None
        if self.record:
            trace = Trace(
                times=np.array(self.times), robots=np.array(self.robot_tr).reshape(-1, n_r, 3),
                people=np.array(self.people_tr).reshape(-1, self.n_p, 3),
                selection=np.array(self.sel_tr, dtype=np.int64).reshape(-1, n_r),
                states=tuple(self.state_tr), intent=np.array(self.intent_tr, dtype=np.int64).reshape(-1, n_r),
            )
        sel_frames = self.sel_frames
        return Outcome(
            scenario=self.sc.name, method=self.m.name, noise=self.nz.name, seed=self.seed, success=success,
            robot_ok=tuple(self.final_ok), selection=dict(self.last_sel or {r: None for r in self.names}),
            expected=expected, time_to_first_correct=self.first_correct,
            time_to_approach=self.ok_since if success else None, selection_changes=self.changes,
            flicker=count_flicker(sel_frames, intents_at), duration=(frames - 1) * dt, frames=frames,
            final_distances=dists, idle_moved=idle_moved,
            strict_success=success and idle_moved <= self.success_tolerance,
            switch_latency=switch_latency(sel_frames, intents_at), delay=self.sensor.delay.name, trace=trace,
        )
