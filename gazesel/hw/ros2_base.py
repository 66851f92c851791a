"""A ROS 2 mobile base driven over DDS: ``geometry_msgs/Twist`` on ``/cmd_vel``, pose from ``/odom``.

:class:`Ros2Base` is a :class:`~gazesel.hw.base.Robot` like
:class:`~gazesel.hw.create.CreateRobot`, for any base that a ROS 2 system drives with
``/cmd_vel`` (an iRobot Create 3 or TurtleBot 4, a Nav2 robot, a simulator), without a ROS
installation (the ``ros2`` extra: ``cyclonedds``; the wire layer is :mod:`gazesel.ros2`).

* :meth:`~Ros2Base.connect` opens a DDS participant (domain ``domain_id``, else
  ``ROS_DOMAIN_ID``; network set-up from ``CYCLONEDDS_URI``), a reliable ``/cmd_vel``
  writer and a best-effort ``/odom`` reader (it hears reliable and best-effort odometry),
  and waits up to ``connect_timeout`` s for the base's ``/cmd_vel`` subscription. No
  subscriber: :class:`Ros2BaseError` (a ``ConnectionError``, as a Create that does not answer).
* :meth:`~Ros2Base.drive` publishes the clipped command (``Twist``, or ``TwistStamped`` with
  ``stamped=True`` as newer Nav2 set-ups use; ``linear.x`` = v m/s, ``angular.z`` = omega
  rad/s, REP-103) and returns it. A base that has gone (no subscription left) makes it
  raise :class:`Ros2BaseError` after a last stop, and the driver closes.
* the base class's **watchdog** (:class:`~gazesel.hw.base.Robot`) publishes a zero
  command when the robot moves and no drive command has come for ``watchdog_timeout`` s
  (default 0.5 s); :meth:`~Ros2Base.close`
  publishes a zero command and waits (bounded) for the base to acknowledge it. A process
  that ends by SIGKILL sends nothing: then only the base's own command time-out stops it.
* odometry: :meth:`~Ros2Base.odometry` is the newest ``/odom`` pose in the odometry frame;
  :meth:`~Ros2Base.pose_source` is a :class:`~gazesel.hw.pose.PoseSource` that gives the
  robot's world pose from it (``origin`` = the world pose of the odometry frame). Samples
  that do not decode, or hold non-finite numbers or a zero quaternion, are counted in
  ``odom_rejected`` (the last reason in ``odom_last_error``) and never used.

* in the ROS 2 graph the ``/cmd_vel`` writer and the ``/odom`` reader belong to the node
  ``node_name`` (:data:`BASE_NODE`, ``gazesel_base``) in ``node_namespace`` (``gazesel robot``
  puts it in the robot's namespace: ``/robot_0/gazesel_base``), added at :meth:`~Ros2Base.connect`
  and taken away at :meth:`~Ros2Base.close`.

A ROS 2 base reports its hazards on its own topics (a Create 3 on ``/hazard_detection``);
:meth:`~Ros2Base.read_sensors` reports none and the base's own safety stays in charge.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from .._validate import check_number
from ..geometry import Pose2D, wrap_angle
from .base import Limits, Robot, RobotConnectionError, SensorState
from .pose import (
    MAX_POSE_COORDINATE,
    PoseSource,
    PoseUnavailableError,
    StalePoseError,
    StampedPose,
    _as_pose2d,
    bounded_pose,
)

__all__ = ["Ros2Base", "Ros2BaseError", "OdomPoseSource", "ROS2_BASE_LIMITS", "BASE_NODE", "yaw_of_quaternion"]

BASE_NODE = "gazesel_base"
"""The ROS 2 node name of a :class:`Ros2Base` (its ``/cmd_vel`` writer and ``/odom`` reader)."""

ROS2_BASE_LIMITS = Limits(max_v=0.3, max_omega=1.5)
"""Conservative limits for an unknown base (the approach's own defaults: 0.3 m/s, 1.5 rad/s);
a Create 3 allows 0.306 m/s. Pass the base's real limits as ``limits``."""


class Ros2BaseError(RobotConnectionError):
    """No ROS 2 base subscribes to the command topic (at connect, or any more)."""


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The yaw (rad, about +z, REP-103) of a quaternion, normalised first.

    ``ValueError`` for a zero or non-finite one."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"orientation: expected a finite non-zero quaternion, got ({x}, {y}, {z}, {w})")
    x, y, z, w = x / n, y / n, z / n, w / n
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _ros2() -> Any:
    try:
        from ..ros2 import dds, msgs
    except ImportError as exc:
        raise ImportError("Ros2Base needs the 'ros2' extra (cyclonedds): pip install 'gazesel[ros2]'") from exc
    return dds, msgs


class Ros2Base(Robot):
    """A differential-drive ROS 2 base: ``/cmd_vel`` out, ``/odom`` in (see the module docstring).

    ``cmd_vel`` and ``odom`` are absolute ROS 2 topic names (``odom=None``: no odometry).
    ``domain_id`` overrides ``ROS_DOMAIN_ID``. ``frame_id`` is the ``TwistStamped`` header's
    frame. ``participant`` shares an open :class:`~gazesel.ros2.Ros2Participant` (not closed here).
    ``odom_limit`` (m) bounds ``|x|`` and ``|y|`` of an ``/odom`` sample: one beyond it is
    rejected and counted in ``odom_rejected``, as a non-finite one is. ``node_name`` in
    ``node_namespace`` is the ROS 2 node that owns the two endpoints.
    """

    def __init__(
        self,
        cmd_vel: str = "/cmd_vel",
        odom: str | None = "/odom",
        *,
        limits: Limits = ROS2_BASE_LIMITS,
        stamped: bool = False,
        frame_id: str = "base_link",
        watchdog_timeout: float | None = 0.5,
        connect_timeout: float = 5.0,
        ack_timeout: float = 0.5,
        domain_id: int | None = None,
        participant: Any = None,
        clock: Callable[[], float] = time.monotonic,
        odom_limit: float = MAX_POSE_COORDINATE,
        node_name: str = BASE_NODE,
        node_namespace: str = "/",
    ) -> None:
        from ..ros2.dds import domain_id as _domain
        from ..ros2.names import check_namespace, check_node_name, check_topic

        super().__init__(limits, watchdog_timeout=watchdog_timeout)
        self.cmd_vel = check_topic(cmd_vel, "cmd_vel")
        self.odom = None if odom is None else check_topic(odom, "odom")
        if not isinstance(stamped, bool):
            raise TypeError(f"stamped: expected a bool, got {type(stamped).__name__}")
        if not isinstance(frame_id, str):
            raise TypeError(f"frame_id: expected a string, got {type(frame_id).__name__}")
        self.stamped = stamped
        self.frame_id = frame_id
        self.connect_timeout = check_number(connect_timeout, "connect_timeout", allow_zero=True, unit="seconds")
        self.ack_timeout = check_number(ack_timeout, "ack_timeout", allow_zero=True, unit="seconds")
        self.domain_id = _domain(domain_id)
        self.odom_limit = check_number(odom_limit, "odom_limit", unit="metres")
        self.node_name = check_node_name(node_name, "node_name")
        self.node_namespace = check_namespace(node_namespace, "node_namespace")
        self._given = participant
        self._node: Any = None
        self._clock = clock
        self._dp: Any = None
        self._pub: Any = None
        self._sub: Any = None
        self._lock = threading.RLock()  # the DDS entities (inside the base class's command lock)
        self._odom_lock = threading.Lock()
        self._odom: tuple[Pose2D, float | None, float] | None = None
        self.odom_received = 0
        self.odom_rejected = 0
        self.odom_last_error: str | None = None

    # -- life cycle ---------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        """True between a successful :meth:`connect` and :meth:`close`."""
        return self._pub is not None

    def open_link(self) -> None:
        """Open DDS, declare the topics and wait for the base's ``cmd_vel`` subscription
        (:meth:`connect` calls it)."""
        dds, msgs = _ros2()
        with self._lock:
            if self._pub is not None:
                return
            dp = self._given
            if dp is None:
                dp = dds.Ros2Participant(self.domain_id)
            node = None
            try:
                dp.open()
                node = dp.node(self.node_name, self.node_namespace)
                cmd_type = msgs.TwistStamped if self.stamped else msgs.Twist
                pub = node.publisher(self.cmd_vel, cmd_type)
                if self.odom is not None:
                    from ..ros2.qos import SENSOR_DATA

                    self._sub = node.subscribe(self.odom, msgs.Odometry, self._on_odom, qos=SENSOR_DATA,
                                               on_error=self._odom_error)
            except Exception:
                self._sub = None
                self._drop(dp, node)
                raise
            self._dp, self._node = dp, node
            deadline = time.monotonic() + self.connect_timeout
            while pub.matched() == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            if pub.matched() == 0:
                self._dp = self._sub = self._node = None
                self._drop(dp, node)
                raise Ros2BaseError(
                    f"Ros2Base: no ROS 2 base subscribes to {self.cmd_vel} on domain {self.domain_id} within "
                    f"{self.connect_timeout:g} s (is the base running, on the same ROS_DOMAIN_ID and network "
                    f"(CYCLONEDDS_URI)?)"
                )
            self._pub = pub

    def close_link(self) -> None:
        """Publish a stop, wait up to ``ack_timeout`` s for the base to acknowledge it, close the
        node and DDS; idempotent (:meth:`close` calls it after stopping the watchdog)."""
        with self._lock:
            pub, dp, node = self._pub, self._dp, self._node
            self._pub = self._dp = self._sub = self._node = None
            if pub is None:
                return
            try:
                pub.publish(self._message(0.0, 0.0))
                pub.wait_for_acks(self.ack_timeout)
            except Exception:
                pass  # closing anyway: the base's own command time-out is the last line
            self._drop(dp, node)

    def _drop(self, dp: Any, node: Any) -> None:
        """Close the node, and the participant unless it was given."""
        if node is not None:
            with contextlib.suppress(Exception):
                node.close()
        if dp is not None and self._given is None:
            dp.close()

    # -- commands -------------------------------------------------------------------------
    def _message(self, v: float, omega: float) -> Any:
        _dds, msgs = _ros2()
        twist = msgs.Twist(msgs.Vector3(v, 0.0, 0.0), msgs.Vector3(0.0, 0.0, omega))
        if not self.stamped:
            return twist
        now = time.time()
        sec = int(now)
        header = msgs.Header(msgs.Time(sec, min(int((now - sec) * 1e9), 999_999_999)), self.frame_id)
        return msgs.TwistStamped(header, twist)

    def apply_velocity(self, v: float, omega: float) -> tuple[float, float]:
        """Publish ``(v, omega)`` on the command topic.

        A base that no longer subscribes raises :class:`Ros2BaseError`, and :meth:`drive`
        then closes the driver (:meth:`close_link` publishes a last stop)."""
        with self._lock:
            self._require_connected()
            pub = self._pub
            pub.publish(self._message(v, omega))
            gone = pub.matched() == 0
        if gone:
            raise Ros2BaseError(f"Ros2Base: the base no longer subscribes to {self.cmd_vel}; "
                                f"a stop was sent, and the driver is closed")
        return v, omega

    def subscribers(self) -> int:
        """How many subscriptions the command topic reaches now (0 when closed)."""
        pub = self._pub
        return 0 if pub is None else pub.matched()

    def read_sensors(self) -> SensorState:
        """No hazards known (a ROS 2 base reports them on its own topics; its own safety acts on them)."""
        self._require_connected()
        return SensorState()

    # -- odometry ---------------------------------------------------------------------------
    def _on_odom(self, msg: Any) -> None:
        now = self._clock()
        try:
            p = msg.pose.pose
            q = p.orientation
            pose = bounded_pose((float(p.position.x), float(p.position.y), yaw_of_quaternion(q.x, q.y, q.z, q.w)),
                                "position", self.odom_limit)
            st = msg.header.stamp
            stamp = st.sec + st.nanosec * 1e-9
        except (ValueError, TypeError, AttributeError, OverflowError) as exc:
            self._odom_error(f"{self.odom}: {exc}")
            return
        with self._odom_lock:
            self._odom = (pose, stamp, now)
            self.odom_received += 1

    def _odom_error(self, message: str) -> None:
        with self._odom_lock:
            self.odom_rejected += 1
            self.odom_last_error = message[:300]

    def odometry(self, max_age: float = math.inf) -> StampedPose:
        """The newest ``/odom`` pose (odometry frame); ``stamp`` is the message's header stamp (s).

        Raises :class:`~gazesel.hw.pose.PoseUnavailableError` before the first sample and
        :class:`~gazesel.hw.pose.StalePoseError` when it arrived more than ``max_age`` s ago.
        """
        with self._odom_lock:
            entry = self._odom
        if entry is None:
            raise PoseUnavailableError(f"no odometry received on {self.odom} yet")
        pose, stamp, received = entry
        age = self._clock() - received
        if age > max_age:
            raise StalePoseError(f"odometry on {self.odom} is {age:.3f} s old (max_age {max_age:g} s)")
        return StampedPose(pose, stamp, age)

    def pose_source(self, name: str, origin: Any = (0.0, 0.0, 0.0), max_age: float = 0.5) -> OdomPoseSource:
        """A pose source giving robot *name*'s world pose from this base's odometry."""
        return OdomPoseSource(self, name, origin=origin, max_age=max_age)

    def __repr__(self) -> str:
        state = "connected" if self.is_connected else "closed"
        return f"Ros2Base({self.cmd_vel!r}, {self.odom!r}, domain {self.domain_id}, {state})"


class OdomPoseSource(PoseSource):
    """The world pose of one robot from its :class:`Ros2Base` odometry.

    ``origin`` ``(x, y, yaw)`` (m, m, rad) is the world pose of the odometry frame (where
    the base started, for a base that starts its odometry at zero); the world pose is
    ``origin`` composed with the odometry pose. Older than ``max_age`` s: stale.
    """

    def __init__(self, base: Ros2Base, name: str, origin: Any = (0.0, 0.0, 0.0), max_age: float = 0.5) -> None:
        if not isinstance(base, Ros2Base):
            raise TypeError(f"base: expected a Ros2Base, got {type(base).__name__}")
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected the robot's name, got {name!r}")
        self.base = base
        self.name = name
        self.origin = _as_pose2d(origin, "origin")
        self.max_age = check_number(max_age, "max_age", allow_inf=True, unit="seconds")

    def get(self, robot: str) -> StampedPose:
        if robot != self.name:
            raise PoseUnavailableError(f"no pose for robot {robot!r} (this odometry is {self.name!r}'s)")
        od = self.base.odometry(self.max_age)
        o, p = self.origin, od.pose
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        world = bounded_pose((o.x + c * p.x - s * p.y, o.y + s * p.x + c * p.y, float(wrap_angle(o.yaw + p.yaw))),
                             f"world pose of {self.name!r} (odometry {self.base.odom} composed with origin)")
        return StampedPose(world, od.stamp, od.age)
