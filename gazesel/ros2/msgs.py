"""The ROS 2 message types gazesel puts on (or reads from) the wire, field for field.

Each class is a ``cyclonedds`` IDL struct whose DDS type name is ROS 2's
(``pkg::msg::dds_::Name_``, :func:`gazesel.ros2.names.dds_type`) and whose fields are, in
order and type, those of the public ``.msg`` definition it follows:

* ``builtin_interfaces/msg/Time``, ``std_msgs/msg/Header``, ``std_msgs/msg/String`` -
  ``builtin_interfaces`` / ``std_msgs`` as shipped since ROS 2 Foxy (unchanged through
  Humble, Jazzy and Rolling; ROS 2's Header has no ``seq``);
* ``geometry_msgs/msg/{Vector3, Twist, TwistStamped, Point, Quaternion, Pose,
  PoseWithCovariance, TwistWithCovariance, Transform, TransformStamped}``,
  ``nav_msgs/msg/Odometry``, ``tf2_msgs/msg/TFMessage`` - ``common_interfaces`` /
  ``geometry2`` of ROS 2 Humble and Jazzy (same fields in both);
* ``hri_msgs/msg/{IdsList, IdsMatch, NormalizedRegionOfInterest2D}`` - ROS4HRI
  ``hri_msgs`` 2.x (the ROS 2 branch, 2.0.0 to 2.3.x; ``IdsMatch`` with
  ``id1/id1_type/id2/id2_type/confidence`` and the ``int8`` type constants);
* ``gazesel_msgs/msg/{Assignment, Selection, AssignmentStamped}`` - gazesel's own, defined by
  ``ros2/gazesel_msgs/msg/*.msg`` in the repository (a test checks these classes against
  those files and every class against an independent CDR decoder).

A ``float64[36]`` is a fixed array and ``T[]`` an unbounded sequence, as in ROS 2's IDL.
:data:`ROS_TYPES` maps each ROS type name to its class; :func:`ros_type` is the inverse.
"""



from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

try:
    import cyclonedds.idl.types as _t
    from cyclonedds.idl import IdlStruct
except ImportError as exc:  # pragma: no cover - exercised where the extra is missing
    raise ImportError("gazesel.ros2 needs cyclonedds: pip install 'gazesel[ros2]'") from exc

from .names import dds_type

__all__ = [
    "Time", "Header", "String",
    "Vector3", "Twist", "TwistStamped", "Point", "Quaternion", "Pose",
    "PoseWithCovariance", "TwistWithCovariance", "Transform", "TransformStamped",
    "Odometry", "TFMessage",
    "IdsList", "IdsMatch", "NormalizedRegionOfInterest2D",
    "Assignment", "Selection", "AssignmentStamped",
    "ROS_TYPES", "ros_type",
]

_f64 = _t.float64
_f32 = _t.float32
if TYPE_CHECKING:  # what the IDL annotations hold, for a type checker (cyclonedds reads them at run time)
    _seq = list
    _Cov36 = list[float]
else:
    _seq = _t.sequence
    _Cov36 = _t.array[_f64, 36]


def _zeros36() -> "list[float]":
    return [0.0] * 36


# -- builtin_interfaces, std_msgs ------------------------------------------------------
@dataclass
class Time(IdlStruct, typename=dds_type("builtin_interfaces/msg/Time")):
    """The ROS 2 message ``builtin_interfaces/msg/Time``."""
    sec: _t.int32 = 0
    nanosec: _t.uint32 = 0


@dataclass
class Header(IdlStruct, typename=dds_type("std_msgs/msg/Header")):
    """The ROS 2 message ``std_msgs/msg/Header``."""
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename=dds_type("std_msgs/msg/String")):
    """The ROS 2 message ``std_msgs/msg/String``."""
    data: str = ""


# -- geometry_msgs, nav_msgs, tf2_msgs ------------------------------------------------
@dataclass
class Vector3(IdlStruct, typename=dds_type("geometry_msgs/msg/Vector3")):
    """The ROS 2 message ``geometry_msgs/msg/Vector3``."""
    x: _f64 = 0.0
    y: _f64 = 0.0
    z: _f64 = 0.0


@dataclass
class Twist(IdlStruct, typename=dds_type("geometry_msgs/msg/Twist")):
    """The ROS 2 message ``geometry_msgs/msg/Twist``."""
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename=dds_type("geometry_msgs/msg/TwistStamped")):
    """The ROS 2 message ``geometry_msgs/msg/TwistStamped``."""
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class Point(IdlStruct, typename=dds_type("geometry_msgs/msg/Point")):
    """The ROS 2 message ``geometry_msgs/msg/Point``."""
    x: _f64 = 0.0
    y: _f64 = 0.0
    z: _f64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename=dds_type("geometry_msgs/msg/Quaternion")):
    """The ROS 2 message ``geometry_msgs/msg/Quaternion``."""
    x: _f64 = 0.0
    y: _f64 = 0.0
    z: _f64 = 0.0
    w: _f64 = 1.0  # the .msg default: the identity rotation


@dataclass
class Pose(IdlStruct, typename=dds_type("geometry_msgs/msg/Pose")):
    """The ROS 2 message ``geometry_msgs/msg/Pose``."""
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename=dds_type("geometry_msgs/msg/PoseWithCovariance")):
    """The ROS 2 message ``geometry_msgs/msg/PoseWithCovariance``."""
    pose: Pose = field(default_factory=Pose)
    covariance: _Cov36 = field(default_factory=_zeros36)


@dataclass
class TwistWithCovariance(IdlStruct, typename=dds_type("geometry_msgs/msg/TwistWithCovariance")):
    """The ROS 2 message ``geometry_msgs/msg/TwistWithCovariance``."""
    twist: Twist = field(default_factory=Twist)
    covariance: _Cov36 = field(default_factory=_zeros36)


@dataclass
class Odometry(IdlStruct, typename=dds_type("nav_msgs/msg/Odometry")):
    """The ROS 2 message ``nav_msgs/msg/Odometry``."""
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class Transform(IdlStruct, typename=dds_type("geometry_msgs/msg/Transform")):
    """The ROS 2 message ``geometry_msgs/msg/Transform``."""
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename=dds_type("geometry_msgs/msg/TransformStamped")):
    """The ROS 2 message ``geometry_msgs/msg/TransformStamped``."""
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename=dds_type("tf2_msgs/msg/TFMessage")):
    """The ROS 2 message ``tf2_msgs/msg/TFMessage``."""
    transforms: _seq[TransformStamped] = field(default_factory=list)


# -- hri_msgs 2.x (ROS4HRI, REP-155) ---------------------------------------------------
@dataclass
class IdsList(IdlStruct, typename=dds_type("hri_msgs/msg/IdsList")):
    """The ROS 2 message ``hri_msgs/msg/IdsList``."""
    header: Header = field(default_factory=Header)
    ids: _seq[str] = field(default_factory=list)


@dataclass
class IdsMatch(IdlStruct, typename=dds_type("hri_msgs/msg/IdsMatch")):
    """The ROS 2 message ``hri_msgs/msg/IdsMatch``."""
    # the .msg constants of id1_type / id2_type (int8); class attributes, not fields
    UNSET = 0
    PERSON = 1
    FACE = 2
    BODY = 3
    VOICE = 4

    id1: str = ""
    id1_type: _t.int8 = 0
    id2: str = ""
    id2_type: _t.int8 = 0
    confidence: _f32 = 0.0


@dataclass
class NormalizedRegionOfInterest2D(IdlStruct, typename=dds_type("hri_msgs/msg/NormalizedRegionOfInterest2D")):
    """The ROS 2 message ``hri_msgs/msg/NormalizedRegionOfInterest2D``."""
    header: Header = field(default_factory=Header)
    xmin: _f32 = 0.0
    ymin: _f32 = 0.0
    xmax: _f32 = 0.0
    ymax: _f32 = 0.0
    c: _f32 = 0.0


# -- gazesel_msgs (ros2/gazesel_msgs/msg/*.msg) -----------------------------------------
@dataclass
class Assignment(IdlStruct, typename=dds_type("gazesel_msgs/msg/Assignment")):
    """The ROS 2 message ``gazesel_msgs/msg/Assignment``."""
    robot: str = ""
    selected: bool = False
    identity: str = ""
    score: _f64 = 0.0
    has_position: bool = False
    x: _f64 = 0.0
    y: _f64 = 0.0


@dataclass
class Selection(IdlStruct, typename=dds_type("gazesel_msgs/msg/Selection")):
    """The ROS 2 message ``gazesel_msgs/msg/Selection``."""
    header: Header = field(default_factory=Header)
    fleet: str = ""
    epoch: _t.uint64 = 0
    seq: _t.uint64 = 0
    alive: _seq[str] = field(default_factory=list)
    entries: _seq[Assignment] = field(default_factory=list)


@dataclass
class AssignmentStamped(IdlStruct, typename=dds_type("gazesel_msgs/msg/AssignmentStamped")):
    """The ROS 2 message ``gazesel_msgs/msg/AssignmentStamped``."""
    header: Header = field(default_factory=Header)
    fleet: str = ""
    epoch: _t.uint64 = 0
    seq: _t.uint64 = 0
    assignment: Assignment = field(default_factory=Assignment)


ROS_TYPES: "dict[str, type]" = {
    "builtin_interfaces/msg/Time": Time,
    "std_msgs/msg/Header": Header,
    "std_msgs/msg/String": String,
    "geometry_msgs/msg/Vector3": Vector3,
    "geometry_msgs/msg/Twist": Twist,
    "geometry_msgs/msg/TwistStamped": TwistStamped,
    "geometry_msgs/msg/Point": Point,
    "geometry_msgs/msg/Quaternion": Quaternion,
    "geometry_msgs/msg/Pose": Pose,
    "geometry_msgs/msg/PoseWithCovariance": PoseWithCovariance,
    "geometry_msgs/msg/TwistWithCovariance": TwistWithCovariance,
    "geometry_msgs/msg/Transform": Transform,
    "geometry_msgs/msg/TransformStamped": TransformStamped,
    "nav_msgs/msg/Odometry": Odometry,
    "tf2_msgs/msg/TFMessage": TFMessage,
    "hri_msgs/msg/IdsList": IdsList,
    "hri_msgs/msg/IdsMatch": IdsMatch,
    "hri_msgs/msg/NormalizedRegionOfInterest2D": NormalizedRegionOfInterest2D,
    "gazesel_msgs/msg/Assignment": Assignment,
    "gazesel_msgs/msg/Selection": Selection,
    "gazesel_msgs/msg/AssignmentStamped": AssignmentStamped,
}
"""ROS type name -> wire class."""

_BY_CLASS = {cls: name for name, cls in ROS_TYPES.items()}


def ros_type(cls_or_msg: Any) -> str:
    """The ROS type name (``pkg/msg/Name``) of a wire class or message."""
    cls = cls_or_msg if isinstance(cls_or_msg, type) else type(cls_or_msg)
    try:
        return _BY_CLASS[cls]
    except KeyError:
        raise TypeError(f"expected a gazesel.ros2.msgs class, got {cls.__name__}") from None
