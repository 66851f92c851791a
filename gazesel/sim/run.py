"""One simulated experiment: only the camera is simulated, everything else is gazesel's.

Per frame (simulated time, ``1 / fps`` seconds a frame, no sleeps):

1. each robot's camera (:class:`~gazesel.sim.sensor.SensorModel`) sees the people;
2. the robot turns each detection into a world face pose (Eqs 1-3,
   :func:`gazesel.geometry.face_world_pose`), feeds its real
   :class:`~gazesel.tracking.FaceTracker`, turns its confirmed, identified tracks into
   scores for every robot and positions (Eqs 4-6, the real
   :class:`~gazesel.fleet.reporter.ScoreReporter` that :class:`~gazesel.fleet.robot_loop.RobotLoop` also runs)
   and sends a real
   :class:`~gazesel.fleet.messages.ScoreReport` through a real transport (in-process, or Zenoh
   on 127.0.0.1) with a :class:`~gazesel.fleet.nodes.RobotNode`;
3. a real :class:`~gazesel.fleet.server.SelectionServer` behind a
   :class:`~gazesel.fleet.nodes.ServerNode` (clock = simulated time) averages and selects, and
   sends each robot its selection;
4. each robot's real :class:`~gazesel.hw.approach.ApproachController` drives its real
   :class:`~gazesel.hw.twin.SimRobot`: toward the face when it sees the person who selected
   it, else toward that person's world position (Eq 7) as the fleet knows it.

**Where the position of an unseen person comes from.** Each robot puts the world
positions of the identities it tracks into its report (``ScoreReport.positions``); the
server sends each selected robot the mean for the person who selected it
(``Assignment.position``), and a robot that cannot see that person turns toward it (Eq 7).
Only the robots' own estimates go in, no ground truth.

The outcome follows the paper's count (IV-E): a trial succeeds when every robot ended at
the right person: each selected robot within ``stop_distance + success_tolerance`` of the
person who looks at it and facing them (within ``facing_tolerance``), and each robot nobody
looks at approaching nobody (not within that reach of anyone, nor more than half-way to
anyone). ``strict_success`` also asks that those robots did not move from their start.
"""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from ..assign import DEFAULT_THRESHOLD
from ..geometry import bearing, face_world_pose, relative_position, wrap_angle
from ..hw.approach import GAZESEL_APPROACH
from ..fleet.reporter import GAZESEL_REPORTING, ReportingConfig, ScoreReporter
from .sensor import NoiseModel, SensorModel, get_noise
from .streams import trial_seed
from .world import Scenario

__all__ = ["Method", "PAPER_METHOD", "GAZESEL_METHOD", "METHODS", "Trace", "Outcome", "run"]


@dataclass(frozen=True)
class Method:
    """The settings of the selection pipeline that the comparison varies.

    ``order`` and ``threshold`` go to the server's :func:`~gazesel.assign.select`;
    ``server_hysteresis`` (score points) to :class:`~gazesel.fleet.server.SelectionServer`;
    ``smoothing`` puts a :class:`~gazesel.tracking.KalmanFilterFactory` on each track's pose
    and theta (``angular_acceleration_std``, rad/s^2, its process noise on angles);
    ``identity_hysteresis``, ``min_identity_confidence``, ``remove_after``, ``confirm_after``
    and ``identity_window`` (frames; the paper's 3, 5 and 5) go to the
    :class:`~gazesel.tracking.FaceTracker`. ``max_turn_rate`` (rad/s) caps the approach
    controller's turn rate (``None``: :class:`~gazesel.hw.approach.ApproachConfig`'s default).
    ``hold_missed``, ``max_jump`` (m) and ``pose_average`` (s, 0: off) are the robots'
    :class:`~gazesel.fleet.reporter.ReportingConfig` (:attr:`reporting`; the same
    :class:`~gazesel.fleet.reporter.ScoreReporter` real robots run in
    :class:`gazesel.fleet.robot_loop.RobotLoop`): a missed track reports its pose at its last detection,
    a jump of more than ``max_jump`` between detections is ignored for up to 3 detections,
    and each identity's face pose is averaged with time constant ``pose_average``.
    ``ego_motion``: before each frame, every track's box is moved by the image shift of the
    robot's own yaw change since the last frame (the camera model is known:
    :meth:`~gazesel.sim.sensor.SensorModel.rotate_boxes`, fed to
    :meth:`~gazesel.tracking.FaceTracker.move_boxes`), so a robot turning fast keeps its tracks.
    ``return_home``: a robot whose selection is withdrawn after it moved drives back to where
    it was selected (:class:`~gazesel.hw.approach.ApproachConfig` ``return_home``) instead of
    stopping next to whoever it was driving to.
    ``engage_hold`` (s, 0: off): a robot that has arrived at the person who selected it
    stays engaged with them and follows a change of its selection only once the change
    has lasted this long (:class:`~gazesel.hw.approach.ApproachConfig` ``engage_hold``;
    ``switch_hold``, its ``switch_hold``: the hold for a change to another person;
    ``engage_margin`` (m), its ``engage_margin``: engaged already within that distance of the
    stopping distance).
    """

    name: str
    order: str = "mask"
    threshold: float = DEFAULT_THRESHOLD
    smoothing: bool = False
    server_hysteresis: float = 0.0
    identity_hysteresis: float = 0.0
    min_identity_confidence: float = 0.0
    remove_after: int = 3
    identity_window: int = 5
    confirm_after: int = 5
    max_size_ratio: float = math.inf
    angular_acceleration_std: float = 8.0
    max_turn_rate: float | None = None
    hold_missed: bool = False
    max_jump: float = math.inf
    ego_motion: bool = False
    pose_average: float = 0.0
    return_home: bool = False
    engage_hold: float = 0.0
    switch_hold: float | None = None
    engage_margin: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"name: expected a non-empty string, got {self.name!r}")
        if self.order not in ("mask", "paper"):
            raise ValueError(f"order: expected 'mask' or 'paper', got {self.order!r}")
        for n in ("pose_average", "engage_hold", "engage_margin"):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0.0):
                unit = "metres" if n == "engage_margin" else "seconds"
                raise ValueError(f"{n}: expected a finite number of {unit} >= 0 (0: off), got {v!r}")
        if not isinstance(self.ego_motion, bool):
            raise TypeError(f"ego_motion: expected a bool, got {type(self.ego_motion).__name__}")
        if not isinstance(self.return_home, bool):
            raise TypeError(f"return_home: expected a bool, got {type(self.return_home).__name__}")
        if self.switch_hold is not None:
            v = self.switch_hold
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"switch_hold: expected a finite number of seconds >= 0 or None, got {v!r}")
        self.reporting  # validates hold_missed, max_jump and pose_average

    @property
    def reporting(self) -> ReportingConfig:
        """The robots' :class:`~gazesel.fleet.reporter.ReportingConfig` (``hold_missed``,
        ``max_jump``, ``pose_average``; a jump must hold 3 detections)."""
        return ReportingConfig(hold_missed=self.hold_missed, max_jump=self.max_jump, jump_frames=3,
                               pose_average=self.pose_average)


PAPER_METHOD = Method("paper", order="paper", smoothing=False)
"""The paper's method: no smoothing, solve then reject, memory-less server and tracker."""

GAZESEL_METHOD = Method(
    "gazesel", order="mask", threshold=80.0, smoothing=True, angular_acceleration_std=0.3,
    server_hysteresis=10.0, identity_hysteresis=5.0, identity_window=15, remove_after=10,
    max_size_ratio=2.0, min_identity_confidence=2.0,
    hold_missed=GAZESEL_REPORTING.hold_missed, max_jump=GAZESEL_REPORTING.max_jump,
    pose_average=GAZESEL_REPORTING.pose_average, ego_motion=True,
    return_home=GAZESEL_APPROACH.return_home, engage_hold=GAZESEL_APPROACH.engage_hold,
    switch_hold=GAZESEL_APPROACH.switch_hold, engage_margin=GAZESEL_APPROACH.engage_margin,
)
"""gazesel's settings: the threshold masked before solving (the library default) at 80
points (chosen with this simulation: the paper's geometry puts a robot next to the one
looked at at 84 points and the others near 70), a Kalman filter on each track's pose and
gaze with a slow angular process noise (0.3 rad/s^2: a gaze held for seconds), identity
windows of 15 frames with 5 votes of hysteresis, tracks kept through 10 missed frames
(reporting their pose at their last detection meanwhile, and ignoring for up to 3 frames a
jump of more than 0.6 m in one frame, the mark of a false positive taking over the track),
a size gate in the association (a detection continues a track only within a factor 2 of its
width, so a false positive inside a near face's box cannot swap with the face), an identity
only on 3 votes of the window (a lasting false positive's random votes rarely name it),
10 points of selection hysteresis on the server (library options, off by default), each
track's box moved by the robot's own turn before association (``ego_motion``), each
identity's face pose averaged over about 3 s on the robot (``pose_average``), and the
approach behaviour :data:`~gazesel.hw.approach.GAZESEL_APPROACH` (a deselected robot goes
back after 2 s; one that reached its person stays with them through 8 s of withdrawal).
``pose_average`` raised the successes on 90 trials of the paper's noise from 65 to 71 and
cut the trials with flicker from 68 to 35; the approach behaviour and the size gate together
from 136 to 147 of 180 fresh a-f trials and from 75 to 81 of 120 random scenarios, equal
with the measured noise; the 3 votes from 136 to 139 and from 80 to 89 on further fresh sets,
and with the measured noise from 42 to 14 trials with flicker of 300 (docs/experiments/simulation.md
sections 3 and 7; what else was tried, none of it better: the rest of that page)."""

METHODS = {"paper": PAPER_METHOD, "gazesel": GAZESEL_METHOD}


def _method(method: "str | Method") -> Method:
    if isinstance(method, Method):
        return method
    if isinstance(method, str) and method in METHODS:
        return METHODS[method]
    raise ValueError(f"method: expected one of {sorted(METHODS)} or a Method, got {method!r}"[:200])


@dataclass(frozen=True, eq=False)
class Trace:
    """What happened, frame by frame (for plots): ``T`` frames, ``R`` robots, ``P`` people.

    ``times`` ``(T,)`` s; ``robots`` ``(T, R, 3)`` poses; ``people`` ``(T, P, 3)`` face poses;
    ``selection`` ``(T, R)`` the index of the person who selected each robot on the server
    (``-1`` none); ``states`` ``(T, R)`` the approach controllers' state names.
    """

    times: NDArray[np.float64]
    robots: NDArray[np.float64]
    people: NDArray[np.float64]
    selection: NDArray[np.int64]
    states: tuple[tuple[str, ...], ...]


@dataclass(frozen=True, eq=False)
class Outcome:
    """The result of one :func:`run`.

    * ``success`` — every robot ended at the right person (the paper's count, IV-E);
      ``robot_ok`` per robot.
    * ``selection`` / ``expected`` — the server's final selection and the correct one,
      ``{robot name: identity or None}``.
    * ``time_to_first_correct`` — seconds from the start of gazing (t = 0) to the first
      frame in which the server's selection was entirely correct (``None``: never).
    * ``time_to_approach`` — seconds until the success condition held for good (``None``:
      not at the end), the analogue of Table IX's times.
    * ``selection_changes`` — how often the server's selection changed (the first
      selection counts); ``flicker`` — how often it changed after first being correct.
    * ``duration`` — simulated seconds run; ``frames`` — frames run.
    * ``final_distances`` — each selected robot's final distance to its person (``None``
      for robots nobody looks at); ``idle_moved`` — the farthest a robot nobody looks at
      ended from its start (m), and ``strict_success`` — ``success`` with every such robot
      within ``success_tolerance`` of its start (no twitching toward anyone).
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
            "strict_success": self.strict_success,
        }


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
        self.nodes = [RobotNode(r, ep, fleet=fleet, clock=clock, epoch=i + 1) for i, (r, ep) in enumerate(zip(robots, robot_eps))]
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
            self.server_node.step(0.0)
            for n in self.nodes:
                n.poll(0.0)
            return
        import time

        deadline = time.monotonic() + self.timeout
        # Lock-step: hand the server all of this frame's reports before it computes, as the
        # in-process bus does (ServerNode.step would compute after whatever has arrived).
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
                    raise TimeoutError(f"zenoh transport: the selection did not reach {n.robot} within {self.timeout:g} s")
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
    noise: "str | NoiseModel" = "paper",
    method: "str | Method" = GAZESEL_METHOD,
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
    robot_collisions: bool = False,
) -> Outcome:
    """Run one experiment of ``scenario`` and return its :class:`Outcome`.

    ``seed`` and the scenario's name fix every random draw
    (:func:`~gazesel.sim.streams.trial_seed`: the same seed and scenario give the same
    outcome, also over Zenoh; the same seed in two scenarios gives independent noise; the
    method is not part of the key, so two methods run on one trial see the same noise);
    ``noise`` is a preset name (``"paper"``, ``"measured"``) or a
    :class:`~gazesel.sim.sensor.NoiseModel`; ``method`` is ``"paper"``, ``"gazesel"`` or a
    :class:`Method`. ``transport`` is ``"inproc"`` or ``"zenoh"`` (real Zenoh sessions on
    127.0.0.1; ``timeout`` bounds each wait, in wall-clock seconds). ``fps`` is the
    camera and control rate. The run lasts ``duration`` simulated seconds (default the
    scenario's) or ends early once every robot has been settled (arrived or idle, and
    the selection unchanged) for ``settle`` seconds. ``record`` keeps a :class:`Trace`.
    People are obstacles for the robots' bumpers (a bump stops a robot's approach, as the
    real controller does). Robots pass through each other unless ``robot_collisions`` is
    true: the paper drives straight at the person and leaves navigation to future work
    (section VI), so crossings are not held against the selection.
    ``on_frame(info)`` is called after every frame with a dict of the frame's ``t``, the
    ``server``, the ``trackers``, the ``robots`` (``SimRobot``), the ``selection``, the
    controllers' ``commands``, the robots' ``poses``, the true ``faces`` and each robot's
    sensor ``observations`` (for studies and debugging; it must not change them).
    """
    from ..hw.approach import ApproachConfig, ApproachController, ApproachState
    from ..hw.twin import SimRobot
    from ..fleet.server import SelectionServer
    from ..tracking import FaceTracker, KalmanFilterFactory

    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a gazesel.sim.Scenario, got {type(scenario).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    nz = get_noise(noise)
    m = _method(method)
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (0 < fps <= 1000):
        raise ValueError(f"fps: expected a frame rate in (0, 1000] Hz, got {fps!r}")
    total = scenario.duration if duration is None else float(duration)
    if not (total > 0 and math.isfinite(total)):
        raise ValueError(f"duration: expected a positive number of seconds, got {duration!r}")
    if transport not in ("inproc", "zenoh"):
        raise ValueError(f"transport: expected 'inproc' or 'zenoh', got {transport!r}")

    sc = scenario
    n_r, n_p = sc.n_robots, len(sc.people)
    names = list(sc.robot_names)
    ids = list(sc.identities)
    dt = 1.0 / float(fps)
    # the noise depends on the trial (seed and scenario), never on the method: see streams.py
    sensor = SensorModel(nz, n_r, n_p, fov=sc.fov, detection_range=sc.detection_range, seed=trial_seed(sc, seed))
    obstacles = [(p.position[0], p.position[1], p.radius) for p in sc.people]
    bots = [SimRobot(sc.robots[i], name=names[i], obstacles=obstacles, max_substep=min(0.02, dt)) for i in range(n_r)]
    factory = KalmanFilterFactory(position_std=max(nz.location_error, 0.01), angle_std=max(nz.angle_error, 0.01), dt=dt,
                                  angular_acceleration_std=m.angular_acceleration_std) if m.smoothing else None
    trackers = [
        FaceTracker(ids, filter_factory=factory, identity_hysteresis=m.identity_hysteresis,
                    max_size_ratio=m.max_size_ratio, min_identity_confidence=m.min_identity_confidence, remove_after=m.remove_after,
                    window=m.identity_window, confirm_after=m.confirm_after)
        for _ in range(n_r)
    ]
    reporters = [ScoreReporter(ids, m.reporting) for _ in range(n_r)]
    approach = ApproachConfig(return_home=m.return_home, engage_hold=m.engage_hold, switch_hold=m.switch_hold,
                              engage_margin=m.engage_margin,
                              **({} if m.max_turn_rate is None else {"max_omega": m.max_turn_rate}))
    controllers = [ApproachController(approach) for _ in range(n_r)]
    clock = _SimClock()
    server = SelectionServer(fleet, threshold=m.threshold, order=m.order, hysteresis=m.server_hysteresis,
                             clock=clock, liveliness=True, epoch=seed + 1)

    expected_idx = sc.expected()
    expected = {names[r]: (None if j is None else ids[j]) for r, j in expected_idx.items()}
    starts = np.array([b.pose_array() for b in bots])
    reach = controllers[0].config.stop_distance + success_tolerance

    n_frames = int(math.floor(total * fps + 1e-9)) + 1
    times: list[float] = []
    robot_tr: list[NDArray[np.float64]] = []
    people_tr: list[NDArray[np.float64]] = []
    sel_tr: list[list[int]] = []
    state_tr: list[tuple[str, ...]] = []
    id_index = {h: j for j, h in enumerate(ids)}

    first_correct: float | None = None
    ok_since: float | None = None
    changes = flicker = 0
    last_sel: dict[str, str | None] | None = None
    settled_since: float | None = None
    prev_sel: dict[str, str | None] | None = None
    frames = 0
    final_ok: list[bool] = [False] * n_r
    prev_poses: NDArray[np.float64] | None = None
    for b in bots:
        b.connect()
    net = _Fleet(transport, fleet, names, server, clock, timeout)
    try:
        for k in range(n_frames):
            t = k * dt
            clock.now = t
            poses = np.array([b.pose_array() for b in bots])
            faces = sc.people_poses(poses, t)
            own: list[dict[str, NDArray[np.float64]]] = []
            seen = []
            frame_reports: list[tuple[NDArray[np.float64], dict[str, tuple[float, float]]]] = []
            net.expect(n_r)
            for i in range(n_r):
                if m.ego_motion and prev_poses is not None:
                    dyaw = float(wrap_angle(poses[i, 2] - prev_poses[i, 2]))
                    if dyaw != 0.0:
                        trackers[i].move_boxes(lambda b, d=dyaw: sensor.rotate_boxes(b, d))
                obs = sensor.observe(i, poses[i], faces, t)
                seen.append(obs)
                world = face_world_pose(poses[i], obs.dx, obs.dy, obs.theta) if len(obs) else np.zeros((0, 3))
                upd = trackers[i].update(obs.boxes, votes=obs.votes, poses=world, thetas=obs.theta, timestamp=t)
                rep = reporters[i].update(upd, poses, t)
                scores = rep.scores
                mine = {str(h): p for h, p in rep.poses.items()}
                own.append(mine)
                frame_reports.append((scores, rep.positions))
            for i, (scores, reported) in enumerate(frame_reports):
                net.nodes[i].report(names, ids, scores, pose=poses[i], stamp=t, positions=reported)
            net.exchange()

            cur = server.selection
            sel = {r: cur.identity_of(r) for r in names}
            if sel != last_sel and (last_sel is not None or any(v is not None for v in sel.values())):
                changes += 1
                if first_correct is not None:
                    flicker += 1
            last_sel = sel
            if first_correct is None and sel == expected:
                first_correct = t

            states = []
            cmds = []
            for i, b in enumerate(bots):
                a = net.nodes[i].assignment
                h = None if a is None else a.identity
                face = person = None
                if h is not None:
                    if h in own[i]:
                        fx, fy = relative_position(poses[i], own[i][h])
                        if float(fx) != 0.0 or float(fy) != 0.0:
                            face = (float(fx), float(fy))
                    xy = getattr(a, "position", None)
                    person = None if xy is None else (float(xy[0]), float(xy[1]))
                cmd = controllers[i].update(poses[i], face=face, person=person, selected=h is not None,
                                            identity=h, now=t, bumped=b.read_sensors().bumped)
                b.drive(cmd.v, cmd.omega)
                states.append(cmd.state.value)
                cmds.append(cmd)

            # evaluation (ground truth; never fed back)
            pp = sc.people_positions(t)
            oks = [
                _robot_ok(poses[i], starts[i], None if expected_idx[i] is None else pp[expected_idx[i]], pp,
                          reach, facing_tolerance)
                for i in range(n_r)
            ]
            final_ok = oks
            if all(oks):
                ok_since = t if ok_since is None else ok_since
            else:
                ok_since = None
            if record:
                times.append(t)
                robot_tr.append(poses)
                people_tr.append(faces)
                sel_tr.append([-1 if sel[r] is None else id_index[sel[r]] for r in names])
                state_tr.append(tuple(states))
            frames = k + 1
            prev_poses = poses
            if on_frame is not None:
                on_frame({"t": t, "server": server, "trackers": trackers, "robots": bots, "selection": sel,
                          "commands": cmds, "poses": poses, "faces": faces, "observations": seen})
            quiet = changes > 0 and sel == prev_sel and all(
                s in (ApproachState.ARRIVED.value, ApproachState.IDLE.value, ApproachState.BUMPED.value) for s in states)
            settled_since = (t if settled_since is None else settled_since) if quiet else None
            prev_sel = sel
            if settled_since is not None and t - settled_since >= settle:
                break
            for i, b in enumerate(bots):  # people (and, if asked, the other robots) are obstacles
                if robot_collisions:
                    b.obstacles = obstacles + [(poses[j, 0], poses[j, 1], bots[j].radius) for j in range(n_r) if j != i]
                b.step(dt)
    finally:
        net.close()
        for b in bots:
            b.close()

    final_pose = np.array([b.pose_array() for b in bots])
    pp = sc.people_positions((frames - 1) * dt)
    dists = tuple(
        None if expected_idx[i] is None else float(math.hypot(*(pp[expected_idx[i]] - final_pose[i, :2])))
        for i in range(n_r)
    )
    success = bool(all(final_ok))
    moved = [float(math.hypot(*(final_pose[i, :2] - starts[i, :2]))) for i in range(n_r) if expected_idx[i] is None]
    idle_moved = max(moved) if moved else 0.0
    trace = None
    if record:
        trace = Trace(
            times=np.array(times), robots=np.array(robot_tr).reshape(-1, n_r, 3),
            people=np.array(people_tr).reshape(-1, n_p, 3), selection=np.array(sel_tr, dtype=np.int64).reshape(-1, n_r),
            states=tuple(state_tr),
        )
    return Outcome(
        scenario=sc.name, method=m.name, noise=nz.name, seed=int(seed), success=success, robot_ok=tuple(final_ok),
        selection=dict(last_sel or {r: None for r in names}), expected=expected,
        time_to_first_correct=first_correct, time_to_approach=ok_since if success else None,
        selection_changes=changes, flicker=flicker, duration=(frames - 1) * dt, frames=frames,
        final_distances=dists, idle_moved=idle_moved,
        strict_success=success and idle_moved <= success_tolerance, trace=trace,
    )
