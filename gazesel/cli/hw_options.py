"""Command-line options of the robot layer (:mod:`gazesel.hw`), for ``gazesel robot`` (``robot_cmd``).

The command module calls :func:`add_driver_arguments` on its parser and then builds the
parts from the parsed arguments; every builder returns an object that is **not yet
connected or opened** (the command owns the life cycle, ideally with ``with``):

* :func:`build_robot` - ``--driver create --port /dev/ttyUSB0 [--model create2]`` or
  ``--driver sim [--start-pose X,Y,YAW_DEG]`` or ``--driver ros2 [--cmd-vel T] [--odom T]
  [--ros-domain N]``, or any other driver of the registry (:mod:`gazesel.hw.drivers`: a
  registered or entry-point name, or ``--driver module:Class``) with ``--driver-option
  KEY=VALUE`` (``--driver none``, the default: no robot);
* :func:`build_pose_source` - ``--pose-source {auto,static,sim,zenoh,odom}``;
* :func:`build_controller` and :func:`build_speaker` - the approach behaviour's numbers
  and the speech engine; :func:`build_feedback` - both tied to the robot
  (:class:`~gazesel.hw.feedback.SelectionFeedback`).

A command loop then looks like::

    robot = build_robot(args, name=rid)
    poses = build_pose_source(args, robot, name=rid, fleet=fleet)
    feedback = build_feedback(args, robot)
    with robot, poses:
        while running:
            if driver is sim: robot.step_to(time.monotonic() - t0)
            identity = <this robot's entry in the latest selection, or None>
            person = <that identity's world (x, y), e.g. from the score reports' face poses>
            feedback.update(identity, robot_pose=poses.get(rid).as_array(), person=person)

Bad values raise ``ValueError`` naming the option (the command turns that into its
one-line error). Options here avoid the fleet's names (``--fleet``, robot names,
transport endpoints): those are passed to :func:`build_pose_source` as arguments.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import re
from collections.abc import Sequence
from typing import Any

__all__ = [
    "add_driver_arguments",
    "build_robot",
    "build_pose_source",
    "build_controller",
    "build_speaker",
    "build_feedback",
    "parse_pose_deg",
    "check_approach_arguments",
    "approach_config",
]


def parse_pose_deg(text: str, option: str) -> tuple[float, float, float]:
    """``"X,Y,YAW_DEG"`` -> ``(x m, y m, yaw rad)``."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 3:
        raise ValueError(f"{option}: expected X,Y,YAW_DEG (metres, metres, degrees), got {text!r}")
    try:
        x, y, yaw_deg = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"{option}: expected three numbers X,Y,YAW_DEG, got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, y, yaw_deg)):
        raise ValueError(f"{option}: expected finite numbers, got {text!r}")
    return x, y, math.radians(yaw_deg)


def _pair(text: str, option: str) -> tuple[float, float]:
    parts = [p.strip() for p in str(text).split(",")]
    try:
        a, b = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"{option}: expected two numbers A,B, got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a < 0 or b < 0:
        raise ValueError(f"{option}: expected two finite numbers >= 0, got {text!r}")
    return a, b


_NEGATIVE_VALUE = re.compile(r"^-\d*\.?\d+(?:[eE][-+]?\d+)?(?:,\s*-?\d*\.?\d+(?:[eE][-+]?\d+)?)*$")
"""A number or comma-separated numbers starting with ``-``: ``-1.5``, ``-1,2,90``, ``-0.5,-1e-3``."""


def add_driver_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the driver, pose-source, approach and speech options to *parser*.

    Pose values may start with a minus sign (``--start-pose -1.5,0,90``): argparse would
    take ``-1.5,0,90`` for an unknown option, so *parser* is told that such comma-separated
    numbers are values (it has no option spelled like a number).
    """
    if hasattr(parser, "_negative_number_matcher"):
        parser._negative_number_matcher = _NEGATIVE_VALUE
    g = parser.add_argument_group("robot driver")
    g.add_argument("--driver", default=None, metavar="{none,sim,create,ros2}|MODULE:CLASS",
                   help="drive a robot: sim (a simulated robot), create (an iRobot Create over serial), ros2 "
                        "(any ROS 2 base: /cmd_vel out, /odom in; the 'ros2' extra), another driver registered "
                        "in gazesel.hw.drivers (or an entry point of the group gazesel.drivers), or "
                        "MODULE:CLASS, a gazesel.hw.Robot subclass (see docs/hardware.md); "
                        "none (the default): no robot driver, only print")
    g.add_argument("--driver-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a keyword argument for a driver other than sim, create and ros2 (repeatable); VALUE is "
                        "read as JSON when it parses (1.5, true, \"text\"), else as text")
    g.add_argument("--port", metavar="DEVICE", help="serial device or pyserial URL of the Create, e.g. /dev/ttyUSB0")
    g.add_argument("--model", choices=("create", "create2"), default="create",
                   help="Create model: create (57600 baud, the paper's robot) or create2 (115200 baud)")
    g.add_argument("--baud", type=int, metavar="BAUD", help="override the model's baud rate")
    g.add_argument("--oi-mode", choices=("safe", "full"), default="safe",
                   help="Open Interface mode; safe keeps the robot's cliff and wheel-drop stops (default)")
    g.add_argument("--drive-command", choices=("drive_direct", "drive"), default="drive_direct",
                   help="wire command: drive_direct (145, wheel speeds, default) or drive (137, velocity and radius)")
    g.add_argument("--watchdog", type=float, default=0.5, metavar="S",
                   help="stop the motors when no command arrives for S seconds (0 disables; default %(default)g)")
    g.add_argument("--start-pose", default="0,0,0", metavar="X,Y,YAW_DEG",
                   help="start pose of the simulated robot (m, m, degrees; default %(default)s)")

    r = parser.add_argument_group("ROS 2 base (--driver ros2; see docs/ros2.md)")
    r.add_argument("--cmd-vel", default="/cmd_vel", metavar="TOPIC",
                   help="the base's velocity command topic (geometry_msgs/Twist; default %(default)s)")
    r.add_argument("--odom", default="/odom", metavar="TOPIC",
                   help="the base's odometry topic (nav_msgs/Odometry; default %(default)s)")
    r.add_argument("--ros-domain", type=int, default=None, metavar="N",
                   help="DDS domain id (default: ROS_DOMAIN_ID, else 0); the network comes from CYCLONEDDS_URI")
    r.add_argument("--twist-stamped", action="store_true",
                   help="send geometry_msgs/TwistStamped on --cmd-vel (newer Nav2 set-ups)")
    r.add_argument("--odom-origin", default="0,0,0", metavar="X,Y,YAW_DEG",
                   help="world pose of the odometry frame (m, m, degrees; default %(default)s)")
    r.add_argument("--connect-timeout", type=float, default=5.0, metavar="S",
                   help="give up when no base subscribes to --cmd-vel within S seconds (default %(default)g)")

    p = parser.add_argument_group("robot pose")
    p.add_argument("--pose-source", choices=("auto", "static", "sim", "zenoh", "odom"), default="auto",
                   help="where the robot's world pose comes from: auto = sim for --driver sim, odom (the base's "
                        "/odom and --odom-origin) for --driver ros2, zenoh otherwise")
    p.add_argument("--pose", metavar="X,Y,YAW_DEG", help="the fixed pose for --pose-source static")
    p.add_argument("--pose-noise", default="0,0", metavar="XY_M,YAW_DEG",
                   help="standard deviations of the simulated localisation noise (default %(default)s)")
    p.add_argument("--pose-seed", type=int, default=None, metavar="N", help="seed of the simulated noise")
    p.add_argument("--pose-max-age", type=float, default=0.5, metavar="S",
                   help="a network pose older than S seconds is stale (default %(default)g)")
    p.add_argument("--pose-connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to for poses, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--pose-listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on for poses (repeatable)")

    a = parser.add_argument_group("approach and speech")
    a.add_argument("--stop-distance", type=float, default=None, metavar="M",
                   help="stop this far from the person (default: the method's, 0.35 m, the paper's 35 cm)")
    a.add_argument("--center-tolerance-deg", type=float, default=None, metavar="DEG",
                   help="keep the face centred within +-DEG (default: the method's, 10, the paper's value)")
    a.add_argument("--search-tolerance-deg", type=float, default=None, metavar="DEG",
                   help="drive toward an unseen person only while |alpha| < DEG (default: the method's, 10)")
    a.add_argument("--max-speed", type=float, default=None, metavar="M_S",
                   help="approach speed limit (m/s; default: the method's, 0.3)")
    a.add_argument("--max-turn-rate", type=float, default=None, metavar="RAD_S",
                   help="approach turn-rate limit (rad/s; default: the method's, 1.5)")
    a.add_argument("--return-home", action=argparse.BooleanOptionalAction, default=None,
                   help="when the selection is withdrawn for --return-delay, drive back to where the robot was "
                        "selected (default: the method's; paper: no, gazesel: yes)")
    a.add_argument("--return-delay", type=float, default=None, metavar="S",
                   help="with --return-home: how long the selection must stay withdrawn (default 2 s)")
    a.add_argument("--engage-hold", type=float, default=None, metavar="S",
                   help="once arrived at the person who selected it, follow a change of the selection only "
                        "after it has lasted S seconds (paper: 0, at once; gazesel: 8)")
    a.add_argument("--switch-hold", type=float, default=None, metavar="S",
                   help="with --engage-hold: the hold for a change to another person (paper: the same as "
                        "--engage-hold; gazesel: 0, followed at once)")
    a.add_argument("--engage-margin", type=float, default=None, metavar="M",
                   help="engage already within M metres of the stopping distance (paper: 0; gazesel: 0.15)")
    a.add_argument("--speech", choices=("auto", "espeak-ng", "pyttsx3", "silent"), default="auto",
                   help="speech engine for saying the selected person's name (default %(default)s)")


def build_robot(args: argparse.Namespace, name: str = "robot", registry: Any = None) -> Any:
    """The robot chosen by ``--driver``; not connected. ``name`` (the robot's id) names a simulated robot.

    ``registry`` is a :class:`~gazesel.hw.drivers.DriverRegistry` (default
    :data:`~gazesel.hw.drivers.DRIVERS`). ``sim``, ``create`` and ``ros2`` are built from their
    options above; any other driver (a registered name or ``module:Class``) as
    ``cls(**config, **options)`` with the ``--driver-option`` values, plus ``watchdog_timeout``
    (``--watchdog``) and ``name`` when its constructor has parameters of those names. A driver
    that cannot be found or imported, or is not a :class:`~gazesel.hw.base.Robot`, is a one-line
    ``ValueError`` naming ``--driver``.
    """
    from ..hw.drivers import DRIVERS

    driver = getattr(args, "driver", None)
    if driver in (None, "none"):
        raise ValueError("--driver: no robot driver chosen (use --driver sim, --driver create --port DEVICE, "
                         "--driver ros2 or --driver MODULE:CLASS)")
    if not isinstance(driver, str) or not driver.strip():
        raise ValueError(f"--driver: expected a driver name or MODULE:CLASS, got {driver!r}")
    watchdog = None if args.watchdog is None or args.watchdog == 0 else float(args.watchdog)
    if watchdog is not None and (not math.isfinite(watchdog) or watchdog < 0):
        raise ValueError(f"--watchdog: expected a number of seconds >= 0, got {args.watchdog!r}")
    reg = DRIVERS if registry is None else registry
    options = _driver_options(getattr(args, "driver_option", None) or [])
    if driver in _BUILT_FROM_OPTIONS and driver in reg and reg.get(driver).reference == _BUILT_FROM_OPTIONS[driver]:
        if options:
            raise ValueError(f"--driver-option: --driver {driver} takes its own options, not --driver-option")
        return _build_builtin(args, driver, reg.load(driver), name, watchdog)
    try:
        cls = reg.load(driver)
        spec_config = {} if ":" in driver else dict(reg.get(driver).config)
        params = inspect.signature(cls).parameters
        extra: dict[str, Any] = {}
        if "watchdog_timeout" in params and "watchdog_timeout" not in options:
            extra["watchdog_timeout"] = watchdog
        if "name" in params and "name" not in options:
            extra["name"] = name
        return cls(**{**spec_config, **extra, **options})
    except (ValueError, TypeError) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if message.startswith("driver "):  # the registry's errors name the driver already
            raise ValueError(f"--driver: {message}") from None
        raise ValueError(f"--driver {driver}: {message}") from None


_BUILT_FROM_OPTIONS = {  # drivers with options of their own above -> the class they expect
    "create": "gazesel.hw.create:CreateRobot",
    "sim": "gazesel.hw.twin:SimRobot",
    "ros2": "gazesel.hw.ros2_base:Ros2Base",
}


def _driver_options(items: Sequence[str]) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` -> keyword arguments; a VALUE that parses as JSON is that value."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise ValueError(f"--driver-option: expected KEY=VALUE with KEY a keyword name, got {item!r}")
        if key in out:
            raise ValueError(f"--driver-option: {key} given twice")
        try:
            out[key] = json.loads(text)
        except ValueError:
            out[key] = text
    return out


def _build_builtin(args: argparse.Namespace, driver: str, cls: Any, name: str, watchdog: float | None) -> Any:
    if driver == "create":
        if not args.port:
            raise ValueError("--port: --driver create needs the serial device, e.g. --port /dev/ttyUSB0")
        return cls(args.port, args.model, baudrate=args.baud, mode=args.oi_mode,
                   command=args.drive_command, watchdog_timeout=watchdog)
    if driver == "sim":
        pose = parse_pose_deg(args.start_pose, "--start-pose")
        return cls(pose, name=name, watchdog_timeout=watchdog)
    return _build_ros2_base(args, watchdog, name)


def _build_ros2_base(args: argparse.Namespace, watchdog: float | None, name: str = "robot") -> Any:
    from ..ros2.dds import domain_id, require_cyclonedds

    try:
        require_cyclonedds()
    except ImportError as exc:
        raise ValueError(f"--driver ros2: {exc}") from None
    from ..hw.ros2_base import Ros2Base
    from ..ros2.names import check_topic

    check_topic(args.cmd_vel, "--cmd-vel")
    check_topic(args.odom, "--odom")
    parse_pose_deg(args.odom_origin, "--odom-origin")
    try:
        domain_id(args.ros_domain)  # ROS_DOMAIN_ID's errors name it already
    except ValueError as exc:
        if args.ros_domain is None:
            raise
        raise ValueError(f"--ros-domain: {str(exc).split(': ', 1)[1]}") from None
    timeout = args.connect_timeout
    if timeout is None or not (math.isfinite(timeout) and timeout >= 0):
        raise ValueError(f"--connect-timeout: expected a number of seconds >= 0, got {timeout!r}")
    return Ros2Base(args.cmd_vel, args.odom, stamped=args.twist_stamped, watchdog_timeout=watchdog,
                    connect_timeout=timeout, domain_id=args.ros_domain, node_namespace=_ros2_node_namespace(args, name))


def _ros2_node_namespace(args: argparse.Namespace, name: str) -> str:
    """The namespace of the base's ROS 2 node: ``--ros-namespace`` if given, else ``/<ros_id(robot id)>``."""
    from ..ros2.names import check_namespace, ros_id

    ns = getattr(args, "ros_namespace", None)
    if ns is not None:
        return check_namespace(ns, "--ros-namespace")
    return "/" + ros_id(name, "--id")


def build_pose_source(args: argparse.Namespace, robot: Any = None, *, name: str = "robot",
                      fleet: str = "default", robots: Sequence[str] | None = None, transport: Any = None,
                      secret: bytes | None = None) -> Any:
    """The pose source chosen by ``--pose-source``; not opened.

    ``robot`` (the object from :func:`build_robot`) is needed for ``sim``; ``name`` is
    its name in the fleet, ``fleet`` the fleet name of the pose keys, ``robots`` the
    names to listen for (default: all), ``transport`` the fleet's transport to share (a
    :class:`~gazesel.fleet.transport.ZenohTransport`; without it ``--pose-connect`` /
    ``--pose-listen`` make one that the source owns) and ``secret`` the fleet secret that
    network poses must be signed with.
    """
    kind = args.pose_source
    if kind == "auto":
        kind = {"sim": "sim", "ros2": "odom"}.get(args.driver, "zenoh")
    if kind == "odom":
        from ..hw.ros2_base import Ros2Base

        if not isinstance(robot, Ros2Base):
            raise ValueError("--pose-source: odom needs --driver ros2 (it reads the base's /odom)")
        if args.pose_max_age is None or not args.pose_max_age > 0:
            raise ValueError(f"--pose-max-age: expected a positive number of seconds, got {args.pose_max_age!r}")
        return robot.pose_source(name, origin=parse_pose_deg(args.odom_origin, "--odom-origin"),
                                 max_age=args.pose_max_age)
    if kind == "static":
        from ..hw.pose import StaticPoseSource

        if not args.pose:
            raise ValueError("--pose: --pose-source static needs --pose X,Y,YAW_DEG")
        return StaticPoseSource({name: parse_pose_deg(args.pose, "--pose")})
    if kind == "sim":
        from ..hw.pose import SimPoseSource
        from ..hw.twin import SimRobot

        if not isinstance(robot, SimRobot):
            raise ValueError("--pose-source: sim needs --driver sim (it reads the simulated robot's true pose)")
        xy, yaw_deg = _pair(args.pose_noise, "--pose-noise")
        return SimPoseSource({name: robot}, noise_xy=xy, noise_yaw=math.radians(yaw_deg), seed=args.pose_seed)
    if kind == "zenoh":
        from ..fleet.nodes import NetworkPoseSource
        from ..fleet.transport.zenoh_transport import ZenohConfig, ZenohTransport

        if args.pose_max_age is None or not args.pose_max_age > 0:
            raise ValueError(f"--pose-max-age: expected a positive number of seconds, got {args.pose_max_age!r}")
        owned = None
        if transport is None:
            if not args.pose_connect and not args.pose_listen:
                raise ValueError("--pose-connect/--pose-listen: a Zenoh pose source needs an endpoint, "
                                 "e.g. --pose-connect tcp/127.0.0.1:7447")
            owned = transport = ZenohTransport(ZenohConfig(
                mode="peer", listen=tuple(args.pose_listen or ()), connect=tuple(args.pose_connect or ()),
                extra=(("scouting/gossip/enabled", "false"),)))
        return NetworkPoseSource(transport.poses(fleet, robots), max_age=args.pose_max_age, secret=secret,
                                 transport=owned)
    raise ValueError(f"--pose-source: expected auto, static, sim, zenoh or odom, got {kind!r}")


_APPROACH_FLAGS = {  # ApproachConfig field -> (option, the option's unit and range)
    "stop_distance": ("--stop-distance", "a positive distance in metres"),
    "center_tolerance": ("--center-tolerance-deg", "degrees in (0, 180)"),
    "search_tolerance": ("--search-tolerance-deg", "degrees in (0, 180)"),
    "max_v": ("--max-speed", "a positive speed in m/s"),
    "max_omega": ("--max-turn-rate", "a positive turn rate in rad/s"),
}


def check_approach_arguments(args: argparse.Namespace) -> None:
    """Reject bad approach numbers naming the option, in the option's own unit.

    A command can call this before it opens any connection, so a typo is reported at
    once and not after the network or the serial port has been waited for;
    :func:`build_controller` calls it too.
    """
    values = {
        "stop_distance": args.stop_distance,
        "center_tolerance": args.center_tolerance_deg,
        "search_tolerance": args.search_tolerance_deg,
        "max_v": args.max_speed,
        "max_omega": args.max_turn_rate,
    }
    for field, value in values.items():
        if value is None:  # not given: the method's value
            continue
        option, expected = _APPROACH_FLAGS[field]
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
        if ok and option.endswith("-deg"):
            ok = value < 180.0
        if not ok:
            raise ValueError(f"{option}: expected {expected}, got {value!r}")
    for field in ("return_delay", "engage_hold", "switch_hold", "engage_margin"):
        value = getattr(args, field, None)
        if value is not None and not (isinstance(value, (int, float)) and not isinstance(value, bool)
                                      and math.isfinite(value) and value >= 0):
            unit = "metres" if field == "engage_margin" else "seconds"
            raise ValueError(f"--{field.replace('_', '-')}: expected {unit} >= 0, got {value!r}")


def approach_config(args: argparse.Namespace, base: Any = None) -> Any:
    """``base`` (an :class:`~gazesel.hw.approach.ApproachConfig`, default gazesel's: the
    method's) with the approach options that were given on top."""
    import dataclasses

    from ..hw.approach import ApproachConfig

    check_approach_arguments(args)
    cfg = ApproachConfig() if base is None else base
    changes: dict[str, Any] = {}
    for field, (option, _) in _APPROACH_FLAGS.items():
        value = getattr(args, option[2:].replace("-", "_"), None)
        if value is not None:
            changes[field] = math.radians(value) if option.endswith("-deg") else float(value)
    for field in ("return_home", "return_delay", "engage_hold", "switch_hold", "engage_margin"):
        value = getattr(args, field, None)
        if value is not None:
            changes[field] = bool(value) if field == "return_home" else float(value)
    try:
        return dataclasses.replace(cfg, **changes)
    except (TypeError, ValueError) as exc:
        message = str(exc)
        for field, (option, _) in _APPROACH_FLAGS.items():  # name the option, not the config field
            if message.startswith(f"ApproachConfig.{field}:"):
                raise ValueError(f"{option}:{message.split(':', 1)[1]}") from None
        raise ValueError(f"approach options: {exc}") from None


def build_controller(args: argparse.Namespace, base: Any = None) -> Any:
    """The :class:`~gazesel.hw.approach.ApproachController` of :func:`approach_config`."""
    from ..hw.approach import ApproachController

    return ApproachController(approach_config(args, base))


def build_speaker(args: argparse.Namespace) -> Any:
    from ..hw.feedback import Speaker

    return Speaker(args.speech)


def build_feedback(args: argparse.Namespace, robot: Any, names: Any = None, base: Any = None) -> Any:
    """A :class:`~gazesel.hw.feedback.SelectionFeedback` for *robot* with the options' speech
    engine and approach numbers on ``base`` (the method's approach); ``names`` maps
    identities to the names to say."""
    from ..hw.feedback import SelectionFeedback

    return SelectionFeedback(robot, speaker=build_speaker(args), controller=build_controller(args, base), names=names)
