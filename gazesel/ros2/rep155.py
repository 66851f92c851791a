"""REP-155 (ROS4HRI) topics from a robot's perception, and its face and gaze frames on ``/tf``.

:class:`Rep155Publisher` turns each :class:`~gazesel.robot.loop.RobotStep` (its
:class:`~gazesel.vision.pipeline.PerceptionFrame`) into, under the robot's namespace
``<ns>`` (``/`` + :func:`~gazesel.ros2.names.ros_id` of the robot id by default; ``/`` puts a
single robot at the root, where ROS4HRI tools look):

* ``<ns>/humans/faces/tracked`` - ``hri_msgs/IdsList``: the face ids seen in this frame;
* ``<ns>/humans/faces/<face_id>/roi`` - ``hri_msgs/NormalizedRegionOfInterest2D``: the face's
  box divided by the image size (the message requires ``[0, 1]``, so a box reaching past the
  image edge is cut at it), ``c`` = the identity confidence; best-effort (a perception stream);
* ``<ns>/humans/persons/tracked`` - ``IdsList``: the person ids of the confirmed, identified faces;
* ``<ns>/humans/persons/<person_id>/face_id`` - ``std_msgs/String``, latched (transient-local):
  the person's current face id, ``""`` once the person's face is gone;
* ``<ns>/humans/candidate_matches`` - ``hri_msgs/IdsMatch``: face -> person with the identity's
  confidence when a face gets (or changes) its identity, and ``confidence = 0`` when that pair
  ends (the face is gone or identified as someone else), as the message defines;
* ``/tf`` - ``tf2_msgs/TFMessage``: ``<prefix>face_<face_id>`` (x out of the face, z up) and
  ``<prefix>gaze_<face_id>`` (the same origin in the optical convention: z along the gaze, x
  right, y down), children of the camera frame; ``/tf_static`` (latched) holds base -> camera.

Ids: a person id is ``ros_id(identity)`` (persistent: the same person has the same id in
every run); a face id is ``f`` + 4 hex digits drawn when the publisher is made + ``_`` + the
tracker's track id (transient: a new run never reuses one). Every frame is prefixed with the
namespace (``robot_0/face_...``, ``robot_0/camera``, ``robot_0/base_link``); the camera and
base frames are given without the prefix.

Geometry: a face's position is its ground-plane ``(dx, dy)`` in the robot frame at the
camera's height (the pipeline measures no height), and its heading the face's world yaw
minus the robot's; both are expressed in the camera frame given by ``camera_pose`` ``(x, y,
z, yaw)`` (m, m, m, rad) of the camera in the base frame (REP-103 body axes, not optical).

In the ROS 2 graph every writer belongs to the node ``<ns>/gazesel_robot`` (:data:`ROBOT_NODE`;
``node_name`` chooses another), which :meth:`Rep155Publisher.open` adds to the participant and
:meth:`Rep155Publisher.close` takes away.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Sequence
from typing import Any

from .._validate import check_count
from ..geometry import wrap_angle
from .names import check_namespace, check_node_name, join_topic, ros_id
from .qos import DEFAULT, LATCHED, SENSOR_DATA

__all__ = ["Rep155Publisher", "frame_prefix", "yaw_quaternion", "OPTICAL_FROM_BODY", "ROBOT_NODE"]

ROBOT_NODE = "gazesel_robot"
"""The ROS 2 node name of a robot's REP-155 publisher, in the robot's namespace (``/robot_0/gazesel_robot``)."""

OPTICAL_FROM_BODY = (-0.5, 0.5, -0.5, 0.5)
"""The rotation ``(x, y, z, w)`` from a body frame (x forward, z up) to its optical frame
(z forward, x right, y down)."""


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by *yaw* rad about +z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def _qmul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def frame_prefix(namespace: str) -> str:
    """``/robot_0`` -> ``robot_0/``; ``/`` -> ``""``."""
    ns = check_namespace(namespace)
    return "" if ns == "/" else ns[1:] + "/"


def _stamp(msgs: Any, now: float) -> Any:
    sec = int(math.floor(now))
    return msgs.Time(sec, min(int((now - sec) * 1e9), 999_999_999))


class Rep155Publisher:
    """Publishes one robot's REP-155 topics and frames (see the module docstring).

    ``participant`` is an open :class:`~gazesel.ros2.Ros2Participant` (not closed here), on
    which :meth:`open` makes the node ``node_name`` in the namespace; ``robot`` the gazesel
    robot id; ``image_size`` ``(width, height)`` pixels.
    """

    def __init__(self, participant: Any, robot: str, image_size: tuple[int, int], *, namespace: str | None = None,
                 camera_frame: str = "camera", base_frame: str = "base_link",
                 camera_pose: Sequence[float] = (0.0, 0.0, 0.0, 0.0), session: str | None = None,
                 clock: Any = time.time, node_name: str = ROBOT_NODE) -> None:
        self.robot = robot
        self.node_name = check_node_name(node_name, "node_name")
        self.namespace = check_namespace("/" + ros_id(robot, "robot") if namespace is None else namespace, "namespace")
        self.prefix = frame_prefix(self.namespace)
        if not isinstance(image_size, (tuple, list)) or len(image_size) != 2:
            raise TypeError(f"image_size: expected (width, height) in pixels, got {image_size!r}"[:160])
        self.image_size = (check_count(image_size[0], "image_size[0]"), check_count(image_size[1], "image_size[1]"))
        for name, fr in (("camera_frame", camera_frame), ("base_frame", base_frame)):
            if not isinstance(fr, str) or not fr or fr.startswith("/") or any(c.isspace() for c in fr):
                raise ValueError(f"{name}: expected a tf frame name (no leading '/', no spaces), got {fr!r}")
        self.camera_frame = camera_frame
        self.base_frame = base_frame
        cp = [float(v) for v in camera_pose]
        if len(cp) != 4 or not all(math.isfinite(v) for v in cp):
            raise ValueError(f"camera_pose: expected 4 finite numbers (x, y, z m, yaw rad), got {camera_pose!r}")
        self.camera_pose = tuple(cp)
        if session is None:
            session = os.urandom(2).hex()
        if not (isinstance(session, str) and len(session) == 4 and all(c in "0123456789abcdef" for c in session)):
            raise ValueError(f"session: expected 4 lower-case hex digits, got {session!r}")
        self.session = session
        self._clock = clock
        self._participant = participant
        self._dp: Any = None  # the node, between open() and close()
        self._pubs: dict[str, Any] = {}
        self._roi: dict[str, Any] = {}
        self._face_of: dict[str, str] = {}  # person id -> current face id ("" once gone)
        self._matches: dict[str, tuple[str, float]] = {}  # face id -> (person id, confidence) published
        self.published = 0

    # -- names --------------------------------------------------------------------------------------
    def face_id(self, track: int) -> str:
        """The REP-155 face id of a track of this run."""
        return f"f{self.session}_{int(track)}"

    def topic(self, *tokens: str) -> str:
        return join_topic(self.namespace, *tokens)

    def _pub(self, key: str, topic: str, msg_type: Any, qos: Any = DEFAULT) -> Any:
        p = self._pubs.get(key)
        if p is None:
            p = self._pubs[key] = self._dp.publisher(topic, msg_type, qos)
        return p

    def subscribers(self) -> dict[str, int]:
        """How many subscriptions each fixed topic reaches now (the per-face topics come and go)."""
        return {p.topic: p.matched() for k, p in self._pubs.items() if not k.startswith("person:")}

    def _send(self, pub: Any, msg: Any) -> None:
        pub.publish(msg)
        self.published += 1

    def open(self) -> None:
        """Add the node, declare the fixed topics and publish base -> camera on ``/tf_static``."""
        from . import msgs

        if self._dp is None:
            self._dp = self._participant.node(self.node_name, self.namespace)
        self._pub("faces", self.topic("humans", "faces", "tracked"), msgs.IdsList)
        self._pub("persons", self.topic("humans", "persons", "tracked"), msgs.IdsList)
        self._pub("matches", self.topic("humans", "candidate_matches"), msgs.IdsMatch)
        self._pub("tf", "/tf", msgs.TFMessage)
        static = self._pub("tf_static", "/tf_static", msgs.TFMessage, LATCHED)
        x, y, z, yaw = self.camera_pose
        t = msgs.TransformStamped(msgs.Header(_stamp(msgs, self._clock()), self.prefix + self.base_frame),
                                  self.prefix + self.camera_frame,
                                  msgs.Transform(msgs.Vector3(x, y, z), msgs.Quaternion(*yaw_quaternion(yaw))))
        self._send(static, msgs.TFMessage([t]))

    # -- one step --------------------------------------------------------------------------------
    def publish(self, step: Any) -> None:
        """Publish what one :class:`~gazesel.robot.loop.RobotStep` saw.

        Usable as ``RobotLoop.run(on_step=...)``."""
        from . import msgs

        perception = getattr(step, "perception", step)
        robot_pose = getattr(step, "pose", None)
        now = self._clock()
        stamp = _stamp(msgs, now)
        w, h = self.image_size
        faces = list(getattr(perception, "faces", ()))
        face_ids: list[str] = []
        persons: dict[str, str] = {}
        matches: dict[str, tuple[str, float]] = {}
        transforms = []
        cx, cy, _cz, cyaw = self.camera_pose
        cc, cs = math.cos(cyaw), math.sin(cyaw)
        for f in faces:
            fid = self.face_id(f.track)
            face_ids.append(fid)
            x0, y0, x1, y1 = (float(v) for v in f.box)
            xmin, ymin, xmax, ymax = (min(max(v, 0.0), 1.0) for v in (x0 / w, y0 / h, x1 / w, y1 / h))
            roi = msgs.NormalizedRegionOfInterest2D(
                msgs.Header(stamp, self.prefix + self.camera_frame), xmin, ymin, xmax, ymax, float(f.confidence))
            pub = self._roi.get(fid)
            if pub is None:
                pub = self._roi[fid] = self._dp.publisher(self.topic("humans", "faces", fid, "roi"),
                                                          msgs.NormalizedRegionOfInterest2D, SENSOR_DATA)
            self._send(pub, roi)
            if f.confirmed and f.identity is not None:
                pid = ros_id(str(f.identity), "identity")
                persons.setdefault(pid, fid)
                matches[fid] = (pid, float(f.confidence))
            if f.dx is not None and f.dy is not None and robot_pose is not None and f.world_pose is not None:
                ex, ey = float(f.dx) - cx, float(f.dy) - cy
                px, py = cc * ex + cs * ey, -cs * ex + cc * ey
                heading = float(f.world_pose[2]) - float(robot_pose[2]) - cyaw
                q = yaw_quaternion(float(wrap_angle(heading)))
                header = msgs.Header(stamp, self.prefix + self.camera_frame)
                for name, rot in (("face_", q), ("gaze_", _qmul(q, OPTICAL_FROM_BODY))):
                    transforms.append(msgs.TransformStamped(
                        header, self.prefix + name + fid,
                        msgs.Transform(msgs.Vector3(px, py, 0.0), msgs.Quaternion(*rot))))
        self._send(self._pubs["faces"], msgs.IdsList(msgs.Header(stamp, self.prefix + self.camera_frame), face_ids))
        self._send(self._pubs["persons"], msgs.IdsList(msgs.Header(stamp, self.prefix + self.camera_frame),
                                                        sorted(persons)))
        if transforms:
            self._send(self._pubs["tf"], msgs.TFMessage(transforms))
        # candidate matches: new or changed pairs, and 0 for the pairs that ended
        for fid, (pid, conf) in matches.items():
            old = self._matches.get(fid)
            if old is not None and old[0] != pid:
                self._send(self._pubs["matches"],
                           msgs.IdsMatch(fid, msgs.IdsMatch.FACE, old[0], msgs.IdsMatch.PERSON, 0.0))
            if old is None or old[0] != pid or abs(old[1] - conf) > 1e-6:
                self._send(self._pubs["matches"],
                           msgs.IdsMatch(fid, msgs.IdsMatch.FACE, pid, msgs.IdsMatch.PERSON, conf))
        for fid, (pid, _conf) in self._matches.items():
            if fid not in matches:
                self._send(self._pubs["matches"],
                           msgs.IdsMatch(fid, msgs.IdsMatch.FACE, pid, msgs.IdsMatch.PERSON, 0.0))
        self._matches = matches
        # each person's face id, latched, on change
        for pid in set(self._face_of) | set(persons):
            fid = persons.get(pid, "")
            if self._face_of.get(pid) != fid:
                key = "person:" + pid
                pub = self._pub(key, self.topic("humans", "persons", pid, "face_id"), msgs.String, LATCHED)
                self._send(pub, msgs.String(fid))
                self._face_of[pid] = fid
        # the roi topics of faces that are gone
        for fid in [k for k in self._roi if k not in face_ids]:
            self._roi.pop(fid).close()

    def close(self) -> None:
        """Delete this publisher's writers and its node (the participant stays open); idempotent."""
        for p in list(self._roi.values()) + list(self._pubs.values()):
            with contextlib.suppress(Exception):
                p.close()
        self._roi.clear()
        self._pubs.clear()
        node, self._dp = self._dp, None
        if node is not None:
            with contextlib.suppress(Exception):
                node.close()
