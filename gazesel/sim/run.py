"""One simulated experiment: only the camera is simulated, everything else is gazesel's.

Every simulated robot is the :class:`~gazesel.fleet.robot_loop.RobotLoop` that ``gazesel
robot`` runs, composed by the same :class:`~gazesel.methods.Method`, with one seam: its
perception is a :class:`~gazesel.sim.perception.SensorPerception`, which takes the sensor
model's observations (face boxes, identity votes, head poses with the noise of
:class:`~gazesel.sim.sensor.NoiseModel`) where a real robot's
:class:`~gazesel.vision.pipeline.Perception` takes camera frames. After that seam it is one
code path: ego-motion, the tracker and its smoothing, the
:class:`~gazesel.fleet.reporter.ScoreReporter`, a real :class:`~gazesel.fleet.nodes.RobotNode`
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
the right person: each selected robot within ``stop_distance + success_tolerance`` of the
person who looks at it and facing them (within ``facing_tolerance``), and each robot nobody
looks at approaching nobody (not within that reach of anyone, nor more than half-way to
anyone). ``strict_success`` also asks that those robots did not move from their start.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..geometry import bearing
from ..methods import GAZESEL, Method, resolve_method
from .perception import SensorPerception
from .sensor import NoiseModel, SensorModel, get_noise
from .streams import trial_seed
from .world import Scenario

__all__ = ["Trace", "Outcome", "run"]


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
    robot_collisions: bool = False,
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
    ``record`` keeps a :class:`Trace`. People are obstacles for the robots' bumpers (a bump
    stops a robot's approach, as the real controller does). Robots pass through each other
    unless ``robot_collisions`` is true: the paper drives straight at the person and leaves
    navigation to future work (section VI), so crossings are not held against the selection.
    ``on_frame(info)`` is called after every frame with a dict of the frame's ``t``, the
    ``server``, the ``trackers``, the ``robots`` (``SimRobot``), the ``selection``, the
    controllers' ``commands``, the robots' ``poses``, the true ``faces``, each robot's sensor
    ``observations`` and its :class:`~gazesel.fleet.robot_loop.RobotStep` (``steps``), for
    studies and debugging; it must not change them.
    """
    from ..hw.approach import ApproachState
    from ..hw.feedback import Speaker
    from ..hw.pose import SimPoseSource
    from ..hw.twin import SimRobot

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

    sc = scenario
    n_r, n_p = sc.n_robots, len(sc.people)
    names = list(sc.robot_names or ())  # a Scenario always fills them in
    ids = list(sc.identities)
    dt = 1.0 / float(fps)
    # the noise depends on the trial (seed and scenario), never on the method: see streams.py
    sensor = SensorModel(nz, n_r, n_p, fov=sc.fov, detection_range=sc.detection_range, seed=trial_seed(sc, seed))
    obstacles = [(p.position[0], p.position[1], p.radius) for p in sc.people]
    bots = [SimRobot(sc.robots[i], name=names[i], obstacles=obstacles, max_substep=min(0.02, dt)) for i in range(n_r)]
    clock = _SimClock()
    server = m.build_server(fleet, clock=clock, liveliness=True, epoch=seed + 1)

    expected_idx = sc.expected()
    expected = {names[r]: (None if j is None else ids[j]) for r, j in expected_idx.items()}
    starts = np.array([b.pose_array() for b in bots])
    reach = m.approach.stop_distance + success_tolerance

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
    known = SimPoseSource(dict(zip(names, bots, strict=True)))  # the paper: every robot knows every pose
    for b in bots:
        b.connect()
    net = _Fleet(transport, fleet, names, server, clock, timeout)
    try:
        speaker = Speaker("silent")
        loops = [
            m.build_robot_loop(net.nodes[i], SensorPerception(sensor, ids, m), known,
                               robot=bots[i], speaker=speaker, robots=names, clock=clock)
            for i in range(n_r)
        ]
        for k in range(n_frames):
            t = k * dt
            clock.now = t
            poses = np.array([b.pose_array() for b in bots])
            faces = sc.people_poses(poses, t)
            seen = []
            steps = []
            net.expect(n_r)
            for i in range(n_r):
                obs = sensor.observe(i, poses[i], faces, t)
                seen.append(obs)
                steps.append(loops[i].step(obs))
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
            cmds = [st.feedback.approach for st in steps]
            states = [c.state.value for c in cmds]

            # evaluation (ground truth; never fed back)
            pp = sc.people_positions(t)
            oks = [
                _robot_ok(poses[i], starts[i], None if expected_idx[i] is None else pp[expected_idx[i]], pp,
                          reach, facing_tolerance)
                for i in range(n_r)
            ]
            final_ok = oks
            ok_since = (t if ok_since is None else ok_since) if all(oks) else None
            if record:
                times.append(t)
                robot_tr.append(poses)
                people_tr.append(faces)
                sel_tr.append([-1 if sel[r] is None else id_index[sel[r]] for r in names])
                state_tr.append(tuple(states))
            frames = k + 1
            if on_frame is not None:
                on_frame({"t": t, "server": server, "trackers": [lp.perception.tracker for lp in loops],
                          "robots": bots, "selection": sel, "commands": cmds, "poses": poses, "faces": faces,
                          "observations": seen, "steps": steps})
            done = (ApproachState.ARRIVED.value, ApproachState.IDLE.value, ApproachState.BUMPED.value)
            quiet = changes > 0 and sel == prev_sel and all(s in done for s in states)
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
