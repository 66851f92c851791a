"""Where each robot is: static, simulated and network pose sources.

In the paper a Vicon motion capture system gives every robot's world pose ``(x0, y0,
yaw0)``; any localisation system can take its place. A :class:`PoseSource` answers
:meth:`PoseSource.get` with a :class:`StampedPose` or raises:
:class:`PoseUnavailableError` (nothing known about that robot) or
:class:`StalePoseError` (the newest pose is older than ``max_age`` seconds).

Every pose a robot uses passes one boundary, :func:`bounded_pose`: three finite numbers whose
``|x|`` and ``|y|`` are at most :data:`MAX_POSE_COORDINATE` (100 km). A pose beyond it
(e.g. a hostile ``/odom`` publisher's ``1.7e308``, finite but meaningless) raises
:class:`InvalidPoseError`, a :class:`PoseUnavailableError`: the robot is treated as one whose
pose is not known in that step, never as a place in the world.

Sources:

* :class:`StaticPoseSource` - fixed poses (a robot that does not move, tests);
* :class:`SimPoseSource` - the truth of :class:`~gazesel.hw.twin.SimRobot` objects plus
  Gaussian noise from a seeded generator (per instance), stamped in simulated time;
* :class:`ZenohPoseSource` - poses published on Zenoh, one key per robot:
  ``gazesel/<fleet>/pose/<robot>`` (:func:`pose_key`); :class:`ZenohPosePublisher` is
  the publishing side (a motion capture bridge, or a robot's own localisation).

Network payload (UTF-8 JSON object, one per sample)::

    {"x": 1.25, "y": -0.40, "yaw": 1.5708, "stamp": 1718000000.125}

``x``, ``y`` in metres and ``yaw`` in radians (REP-103 world frame); ``stamp`` is the
publisher's time of the measurement in seconds (optional; informational). Staleness is
judged by the *receiving* side's monotonic clock at arrival, so clocks of different
machines need not agree. :func:`encode_pose_payload` / :func:`decode_pose_payload`
implement the format and reject missing keys, non-numbers and non-finite values, and any
payload over :data:`MAX_POSE_PAYLOAD` bytes.

With a fleet secret (``secret=``; ``gazesel robot --secret-file``) a payload is signed: the
JSON object (``stamp`` then required), a newline, and the lowercase hex HMAC-SHA256 of
``b"gazesel/pose\x00" + robot + b"\x00" + <the JSON bytes>``. A receiver with the secret
drops unsigned or wrongly signed payloads and a ``stamp`` not newer than the last one taken of
that robot (a replayed pose); a motion-capture bridge signs the bytes it sends, nothing more.

Zenoh sessions made here use :func:`loopback_config` unless given a config: peer mode,
multicast scouting and gossip off, explicit endpoints only. Nothing opens at
construction; :meth:`ZenohPoseSource.open` does.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import math
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from .._validate import (
    check_count,
    check_number,
    check_pose,
    check_real,
    check_robot_id,
    check_secret,
    robot_ids_ok,
)
from .._zenoh import error_text
from ..geometry import Pose2D, wrap_angle

__all__ = [
    "StampedPose",
    "PoseUnavailableError",
    "StalePoseError",
    "InvalidPoseError",
    "MAX_POSE_COORDINATE",
    "bounded_pose",
    "PoseSource",
    "StaticPoseSource",
    "SimPoseSource",
    "ZenohPoseSource",
    "ZenohPosePublisher",
    "pose_key",
    "encode_pose_payload",
    "decode_pose_payload",
    "loopback_config",
]


@dataclass(frozen=True)
class StampedPose:
    """A pose with its time: ``stamp`` (the source's clock, s) and ``age`` (s, when read)."""

    pose: Pose2D
    stamp: float | None
    age: float

    def as_array(self) -> np.ndarray:
        """The pose as a new ``(3,)`` array ``(x, y, yaw)`` (m, m, rad)."""
        return self.pose.as_array()


class PoseUnavailableError(LookupError):
    """No pose is known for the robot."""


class StalePoseError(PoseUnavailableError):
    """The newest pose of the robot is older than the source's ``max_age``."""


class InvalidPoseError(PoseUnavailableError, ValueError):
    """A pose came, but it is no usable world pose: not three finite numbers, or ``|x|`` or
    ``|y|`` beyond the bound (:func:`bounded_pose`). Also a ``ValueError``, as bad input is."""


MAX_POSE_COORDINATE = 1e5
"""The default bound (m) on ``|x|`` and ``|y|`` of a world or odometry pose: 100 km, far past
any room or campus a fleet shares, and small enough that the face and score arithmetic built
on a pose (squares, rotations, Kalman innovations) stays finite."""


def bounded_pose(pose: Any, name: str, limit: float = MAX_POSE_COORDINATE) -> Pose2D:
    """``pose`` (a :class:`~gazesel.geometry.Pose2D`, a :class:`StampedPose` or three numbers
    ``(x, y, yaw)``) as a :class:`~gazesel.geometry.Pose2D` (``yaw`` as given).

    Raises :class:`InvalidPoseError` naming ``name``, the bound and the value when it is not
    three finite numbers or ``|x|`` or ``|y|`` exceeds ``limit`` (m)."""
    if isinstance(pose, StampedPose):
        pose = pose.pose
    try:
        if isinstance(pose, Pose2D):
            x, y, yaw = pose.x, pose.y, pose.yaw
        else:
            arr = np.asarray(pose.as_array() if hasattr(pose, "as_array") else pose, dtype=np.float64).reshape(-1)
            if arr.shape != (3,):
                raise InvalidPoseError(f"{name}: expected one pose (x, y, yaw), got shape {arr.shape}")
            x, y, yaw = (float(v) for v in arr)
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, InvalidPoseError):
            raise
        raise InvalidPoseError(f"{name}: expected three numbers (x, y, yaw), got {pose!r}"[:200]) from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
        raise InvalidPoseError(f"{name}: expected finite numbers (x, y, yaw), got ({x!r}, {y!r}, {yaw!r})")
    if abs(x) > limit or abs(y) > limit:
        raise InvalidPoseError(f"{name}: expected |x| and |y| at most {limit:g} m, got ({x:.6g}, {y:.6g})")
    return Pose2D(x, y, yaw)


def _as_pose2d(pose: Any, name: str) -> Pose2D:
    if isinstance(pose, Pose2D):
        return bounded_pose(pose, name)
    p = check_pose(pose, name)
    if p.shape != (3,):
        raise ValueError(f"{name}: expected one pose (x, y, yaw), got shape {p.shape}")
    return bounded_pose(p, name)


class PoseSource(ABC):
    """World poses of robots by name."""

    def open(self) -> None:  # noqa: B027  a deliberate no-op default: only network sources override it
        """Start receiving (network sources); a no-op for local sources."""

    def close(self) -> None:  # noqa: B027  a deliberate no-op default: only network sources override it
        """Stop receiving; idempotent."""

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @abstractmethod
    def get(self, robot: str) -> StampedPose:
        """The newest pose of *robot*; raises PoseUnavailableError or StalePoseError."""

    def pose(self, robot: str) -> Pose2D:
        """Shortcut for ``get(robot).pose``."""
        return self.get(robot).pose


class StaticPoseSource(PoseSource):
    """Fixed poses, never stale: ``StaticPoseSource({"r1": (0, 0, 0)})``."""

    def __init__(self, poses: Mapping[str, Any]) -> None:
        if not isinstance(poses, Mapping):
            raise TypeError(f"poses: expected a mapping robot -> (x, y, yaw), got {type(poses).__name__}")
        self._poses = {str(k): _as_pose2d(v, f"poses[{k!r}]") for k, v in poses.items()}

    def set(self, robot: str, pose: Any) -> None:
        """Set (or move) ``robot``'s fixed pose ``(x, y, yaw)`` (m, m, rad) or :class:`Pose2D`."""
        self._poses[str(robot)] = _as_pose2d(pose, "pose")

    def get(self, robot: str) -> StampedPose:
        try:
            return StampedPose(self._poses[robot], None, 0.0)
        except KeyError:
            raise PoseUnavailableError(f"no pose for robot {robot!r} (known: {sorted(self._poses)})") from None


class SimPoseSource(PoseSource):
    """Simulated localisation: each robot's true pose plus zero-mean Gaussian noise.

    ``robots`` maps names to objects with ``pose_array()`` and ``time`` (a
    :class:`~gazesel.hw.twin.SimRobot`). ``noise_xy`` (m) and ``noise_yaw`` (rad) are
    standard deviations; ``seed`` makes the noise reproducible. ``stamp`` is the robot's
    simulated time, and a pose is never stale (the truth is always current).
    """

    def __init__(self, robots: Mapping[str, Any], noise_xy: float = 0.0, noise_yaw: float = 0.0,
                 seed: int | None = None) -> None:
        if not isinstance(robots, Mapping):
            raise TypeError(f"robots: expected a mapping name -> SimRobot, got {type(robots).__name__}")
        for name, r in robots.items():
            if not hasattr(r, "pose_array"):
                raise TypeError(f"robots[{name!r}]: expected a SimRobot (with pose_array()), got {type(r).__name__}")
        self._robots = dict(robots)
        self.noise_xy = check_number(noise_xy, "noise_xy", allow_zero=True, unit="metres")
        self.noise_yaw = check_number(noise_yaw, "noise_yaw", allow_zero=True, unit="radians")
        self._rng = np.random.default_rng(seed)

    def get(self, robot: str) -> StampedPose:
        try:
            r = self._robots[robot]
        except KeyError:
            raise PoseUnavailableError(f"no simulated robot {robot!r} (known: {sorted(self._robots)})") from None
        p = np.asarray(r.pose_array(), dtype=np.float64)
        noise = self._rng.normal(0.0, 1.0, 3) * np.array([self.noise_xy, self.noise_xy, self.noise_yaw])
        x, y, yaw = p + noise
        yaw = float(wrap_angle(yaw))
        return StampedPose(Pose2D(float(x), float(y), yaw), float(getattr(r, "time", 0.0)), 0.0)


# -- the network source --------------------------------------------------------------


def pose_key(fleet: str, robot: str) -> str:
    """The Zenoh key of a robot's pose: ``gazesel/<fleet>/pose/<robot>``."""
    return f"gazesel/{check_robot_id(fleet, 'fleet')}/pose/{check_robot_id(robot, 'robot')}"


MAX_POSE_PAYLOAD = 4096
"""Largest pose payload accepted, in bytes (a pose takes under 150)."""


def _pose_tag(secret: bytes, robot: str, body: bytes) -> bytes:
    message = b"gazesel/pose\x00" + robot.encode("utf-8") + b"\x00" + body
    return hmac.new(secret, message, hashlib.sha256).hexdigest().encode()


def encode_pose_payload(pose: Any, stamp: float | None = None, *, secret: bytes | None = None,
                        robot: str | None = None) -> bytes:
    """The JSON payload of one pose sample (see the module docstring); signed for ``robot``
    with ``secret`` when one is given (then ``stamp`` is needed)."""
    p = _as_pose2d(pose, "pose")
    obj: dict[str, float] = {"x": p.x, "y": p.y, "yaw": p.yaw}
    if stamp is not None:
        obj["stamp"] = check_real(stamp, "stamp")
    body = json.dumps(obj, allow_nan=False).encode("utf-8")
    if secret is None:
        return body
    if stamp is None:
        raise ValueError("stamp: a signed pose needs the publisher's stamp (seconds)")
    return body + b"\n" + _pose_tag(secret, check_robot_id(robot, "robot"), body)


def decode_pose_payload(payload: bytes, *, secret: bytes | None = None,
                        robot: str | None = None) -> tuple[Pose2D, float | None]:
    """Parse a pose payload (signed for ``robot`` when ``secret`` is given); raises
    ``ValueError`` naming what is wrong."""
    from .._json import parse_json

    payload = bytes(payload)
    if len(payload) > MAX_POSE_PAYLOAD:
        raise ValueError(f"pose payload: expected at most {MAX_POSE_PAYLOAD} bytes, got {len(payload)}")
    if secret is not None:
        body, _nl, tag = payload.rpartition(b"\n")
        if not _nl or not hmac.compare_digest(tag, _pose_tag(secret, check_robot_id(robot, "robot"), body)):
            raise ValueError("pose payload: unauthenticated (no valid HMAC tag for the fleet secret)")
        payload = body
    obj = parse_json(payload, "pose payload")
    if not isinstance(obj, dict):
        raise ValueError(f"pose payload: expected a JSON object with x, y, yaw, got {type(obj).__name__}")
    vals = []
    for k in ("x", "y", "yaw"):
        if k not in obj:
            raise ValueError(f"pose payload: missing key {k!r} (have {sorted(obj)})")
        v = obj[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"pose payload: {k} must be a finite number, got {v!r}")
        vals.append(float(v))
    stamp = obj.get("stamp")
    if stamp is not None and (isinstance(stamp, bool) or not isinstance(stamp, (int, float))
                              or not math.isfinite(stamp)):
        raise ValueError(f"pose payload: stamp must be a finite number of seconds, got {stamp!r}")
    if stamp is None and secret is not None:
        raise ValueError("pose payload: a signed pose must carry its stamp")
    return bounded_pose(vals, "pose payload"), None if stamp is None else float(stamp)


def loopback_config(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> Any:
    """A Zenoh config for explicit endpoints only: peer mode, no multicast scouting.

    ``listen`` / ``connect`` are endpoints such as ``"tcp/127.0.0.1:7447"``.
    """
    zenoh = _zenoh()
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf


def _zenoh() -> Any:
    try:
        import zenoh
    except ImportError as exc:  # pragma: no cover - zenoh is in the fleet extra
        raise ImportError("network pose sources need eclipse-zenoh: pip install 'gazesel[fleet]'") from exc
    return zenoh


class _ZenohUser:
    def __init__(self, session: Any, config: Any) -> None:
        self._given_session = session
        self._config = config
        self._session: Any = None
        self._own_session = False

    def _open_session(self) -> Any:
        if self._given_session is not None:
            return self._given_session
        zenoh = _zenoh()
        try:
            session = zenoh.open(self._config if self._config is not None else loopback_config())
        except zenoh.ZError as exc:
            raise ConnectionError(f"cannot open a Zenoh session for the poses: {error_text(exc)}") from None
        self._own_session = True
        return session

    def _close_session(self) -> None:
        if self._session is not None and self._own_session:
            with contextlib.suppress(Exception):
                self._session.close()
        self._session = None
        self._own_session = False


class ZenohPoseSource(_ZenohUser, PoseSource):
    """Poses received on ``gazesel/<fleet>/pose/<robot>`` (all robots, or ``robots``).

    ``max_age`` (s): a pose received longer ago than this is stale (default 0.5 s; the
    paper's loop runs above 6 Hz). ``session`` reuses an open Zenoh session (not closed
    here); otherwise :meth:`open` makes one from ``config`` (default
    :func:`loopback_config`). ``clock`` is the monotonic clock used for ages (tests pass
    a fake one). With ``secret`` only payloads signed with it, each newer than the last one
    taken of its robot, are taken (module docstring). Listening to all robots, at most
    ``max_robots`` are held. Malformed, unsigned, replayed and over-limit samples and keys
    whose robot id breaks the id rule are counted in ``rejected`` and never stored.
    """

    def __init__(self, fleet: str, robots: Iterable[str] | None = None, *, max_age: float = 0.5,
                 session: Any = None, config: Any = None, clock: Callable[[], float] = time.monotonic,
                 secret: bytes | None = None, max_robots: int = 1024) -> None:
        super().__init__(session, config)
        self.fleet = check_robot_id(fleet, "fleet")
        self.robots = None if robots is None else [check_robot_id(r, "robots[]") for r in robots]
        self._secret = check_secret(secret)
        self.max_robots = check_count(max_robots, "max_robots")
        self.max_age = check_number(max_age, "max_age", allow_inf=True, unit="seconds")
        self._clock = clock
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[Pose2D, float | None, float]] = {}
        self._subs: list[Any] = []
        self.rejected = 0
        self.last_error: str | None = None

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._session is not None

    def open(self) -> None:
        """Open the Zenoh session (or use the one given) and declare the key; idempotent."""
        if self._session is not None:
            return
        self._session = self._open_session()
        keys = [pose_key(self.fleet, r) for r in self.robots] if self.robots else [f"gazesel/{self.fleet}/pose/*"]
        try:
            self._subs = [self._session.declare_subscriber(k, self._on_sample) for k in keys]
        except Exception:
            self._close_session()
            raise

    def close(self) -> None:
        """Undeclare the subscriptions and close a session this source opened; idempotent."""
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        self._subs = []
        self._close_session()

    def _on_sample(self, sample: Any) -> None:
        """Zenoh's callback (its thread): never raises; what it refuses it counts."""
        key = str(sample.key_expr)
        try:
            self._take(key.rsplit("/", 1)[-1], sample.payload)
        except ValueError as exc:
            with self._lock:
                self.rejected += 1
                self.last_error = f"{key}: {exc}"

    def _take(self, robot: str, payload: Any) -> None:
        if not robot_ids_ok((robot,)):
            check_robot_id(robot, "robot")  # raises, naming the rule
        if len(payload) > MAX_POSE_PAYLOAD:  # before any copy
            raise ValueError(f"pose payload: expected at most {MAX_POSE_PAYLOAD} bytes, got {len(payload)}")
        data = payload.to_bytes() if hasattr(payload, "to_bytes") else bytes(payload)
        pose, stamp = decode_pose_payload(data, secret=self._secret, robot=robot)
        now = self._clock()
        with self._lock:
            last = self._latest.get(robot)
            if last is None and len(self._latest) >= self.max_robots:
                raise ValueError(f"pose of robot {robot!r}: already holding the poses of {self.max_robots} robots")
            if self._secret is not None and last is not None and stamp is not None and last[1] is not None \
                    and not stamp > last[1]:
                raise ValueError(f"pose of robot {robot!r}: stamp {stamp} is not newer than the last one taken "
                                 f"({last[1]}): a replayed pose")
            self._latest[robot] = (pose, stamp, now)

    def feed(self, robot: str, payload: bytes) -> None:
        """Store a payload as if received now (for bridges that get poses another way);
        ``ValueError`` when the payload would be refused from the network."""
        self._take(robot, bytes(payload))

    def known_robots(self) -> list[str]:
        """The robots a pose has been received from so far (sorted), stale or not."""
        with self._lock:
            return sorted(self._latest)

    def get(self, robot: str) -> StampedPose:
        with self._lock:
            entry = self._latest.get(robot)
        if entry is None:
            raise PoseUnavailableError(f"no pose received for robot {robot!r} on {pose_key(self.fleet, robot)}")
        pose, stamp, received = entry
        age = self._clock() - received
        if age > self.max_age:
            raise StalePoseError(f"pose of robot {robot!r} is {age:.3f} s old (max_age {self.max_age:g} s)")
        return StampedPose(pose, stamp, age)


class ZenohPosePublisher(_ZenohUser):
    """Publishes one robot's poses on ``gazesel/<fleet>/pose/<robot>``."""

    def __init__(self, fleet: str, robot: str, *, session: Any = None, config: Any = None,
                 secret: bytes | None = None) -> None:
        super().__init__(session, config)
        self.key = pose_key(fleet, robot)
        self.robot = robot
        self._secret = check_secret(secret)
        self._pub: Any = None

    def open(self) -> None:
        """Open the Zenoh session (or use the one given) and declare the key; idempotent."""
        if self._session is not None:
            return
        self._session = self._open_session()
        self._pub = self._session.declare_publisher(self.key)

    def publish(self, pose: Any, stamp: float | None = None) -> None:
        """Publish ``pose`` ``(x, y, yaw)`` (m, m, rad), with ``stamp`` (s, the sender's clock) if given;
        receivers age poses by their own arrival time either way. With a secret the payload is
        signed and stamped (``time.time()`` when no stamp is given)."""
        if self._pub is None:
            raise ConnectionError("ZenohPosePublisher: not open; call open() first")
        if self._secret is not None and stamp is None:
            stamp = time.time()
        self._pub.put(encode_pose_payload(pose, stamp, secret=self._secret, robot=self.robot))

    def close(self) -> None:
        """Undeclare the publisher and close a session this publisher opened; idempotent."""
        if self._pub is not None:
            with contextlib.suppress(Exception):
                self._pub.undeclare()
            self._pub = None
        self._close_session()

    def __enter__(self) -> ZenohPosePublisher:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
