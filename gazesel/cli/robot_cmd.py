"""``gazesel robot``: a robot node of the fleet.

``--replay REPORT.json`` re-sends a score report at a rate; ``--camera N`` / ``--video FILE``
run the perception pipeline on every frame (:class:`gazesel.robot.RobotLoop`, composed by
:meth:`gazesel.methods.Method.build_robot_loop`): the node scores every robot of the fleet,
reports the scores and the tracked people's world positions, and drives the feedback (speech,
approach) from the selections it receives. The loop itself is the library's; this module only
parses options, builds the parts and owns their life cycle.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ._common import CommandError, add_command, format_number


def _hw_cli() -> Any:
    """The robot-driver options of :mod:`gazesel.cli.hw_options`, if that module exists and imports."""
    try:
        if importlib.util.find_spec("gazesel.cli.hw_options") is None:
            return None
        import gazesel.cli.hw_options as hw_cli
    except Exception:  # a missing or broken optional module must not break the whole CLI
        return None
    if not (hasattr(hw_cli, "add_driver_arguments") and hasattr(hw_cli, "build_robot")):
        return None
    return hw_cli


SUMMARY = "run a robot node: perception or a replayed report -> the server; selections -> speech and approach"
"""``gazesel --help``: the command in one line."""

DESCRIPTION = """\
Connect to the selection server over Zenoh and act as one robot of the fleet. With --camera N or
--video FILE every frame goes through the perception pipeline: faces are tracked and identified
(--gallery), every robot of the fleet is scored from the robots' poses (this robot's own from
--pose-source or --poses, the others' from --poses FILE or the network key
gazesel/<fleet>/pose/<robot>), and the scores and the tracked people's world positions are reported.
On each selection received the robot says the name once and approaches the person (face in view:
keep it centred, drive up to --stop-distance; not in view: turn toward the position the server
forwards, Eq 7), and stops when deselected. --replay REPORT.json re-sends a fixed score report
instead and only prints the selections it receives (it has no faces to approach, so it does not
drive; a --driver still reports its pose). SIGINT/SIGTERM stop the robot and close everything.
"""
"""``gazesel robot --help``: what the command does."""


def register(sub: Any) -> None:
    from .method_options import add_method_arguments, add_perception_arguments
    from .serve_cmd import add_zenoh_arguments

    p = add_command(sub, "robot", SUMMARY, DESCRIPTION)
    p.add_argument("--id", metavar="R", help="this robot's id (as in the reports; required)")
    p.add_argument("--fleet", default="default", help="fleet id (default: %(default)s)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="the server's Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; required)")
    p.add_argument("--secret-file", metavar="K", help="shared secret: sign every report with HMAC-SHA256")
    add_method_arguments(p)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--replay", metavar="REPORT.json", help="re-send this score report (format of `gazesel select`)")
    src.add_argument("--camera", type=int, metavar="N", help="score the faces seen by camera N (OpenCV index)")
    src.add_argument("--video", metavar="FILE", help="score the faces of a video file (paced at --rate or its fps)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="reports per second: --replay 10 by default; --video the file's frame rate by default "
                        "(real time); --camera as fast as the camera delivers unless given; 0: unpaced, "
                        "every frame as fast as it can (--camera/--video)")
    p.add_argument("--count", type=int, default=None, metavar="N",
                   help="stop after N reports (--replay) or N frames (--camera/--video; default: until a signal "
                        "or the end of the video)")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help="give up if the server cannot be reached within S seconds at start (default: keep trying)")
    p.add_argument("--json", action="store_true", help="print one JSON line per selection message")

    v = p.add_argument_group("perception (--camera / --video)")
    v.add_argument("--gallery", metavar="G", help="identity gallery (.npz, from `gazesel enroll`); without it "
                   "nobody has an identity and nothing is reported as tracked")
    v.add_argument("--robots", metavar="R0,R1,...",
                   help="the fleet's robots to score, this one included (default: the robots of --poses and --id)")
    v.add_argument("--poses", metavar="FILE",
                   help='static world poses of robots, JSON {"robot_0": [x, y, yaw], ...} (m, m, rad; or '
                        '{"x", "y", "yaw_deg"}); robots not in it are looked up on gazesel/<fleet>/pose/<robot>')
    v.add_argument("--publish-pose", action="store_true",
                   help="publish this robot's pose on gazesel/<fleet>/pose/<id> for the other robots")
    v.add_argument("--calibration", metavar="CALIB", help="camera calibration file (OpenCV YAML/JSON)")
    v.add_argument("--hfov-deg", type=float, default=60.0, metavar="DEG",
                   help="horizontal field of view without --calibration (default: %(default)g)")
    add_perception_arguments(v)
    v.add_argument("--speak", action=argparse.BooleanOptionalAction, default=None,
                   help="say the selecting person's name (default: on with a --driver, off without)")
    r = p.add_argument_group("ROS 2 output (--camera / --video; the 'ros2' extra; see docs/ros2.md)")
    r.add_argument("--ros2", action="store_true",
                   help="publish the perception as REP-155 topics (humans/faces, humans/persons, "
                        "humans/candidate_matches) and the face and gaze frames on /tf")
    r.add_argument("--ros-namespace", default=None, metavar="NS",
                   help="namespace of the REP-155 topics and frames (default: /<this robot's id as a ROS name>; "
                        "/ puts them at the root, where ROS4HRI tools look)")
    r.add_argument("--camera-frame", default="camera", metavar="FRAME",
                   help="the camera's tf frame, parent of the face frames (default %(default)s)")
    r.add_argument("--base-frame", default="base_link", metavar="FRAME",
                   help="the robot's base frame (default %(default)s)")
    r.add_argument("--camera-pose", default="0,0,0,0", metavar="X,Y,Z,YAW_DEG",
                   help="the camera in the base frame, published on /tf_static (m, m, m, degrees; default %(default)s)")
    add_zenoh_arguments(p)
    hw = _hw_cli()
    if hw is not None:
        with contextlib.suppress(Exception):  # depends on the robot module
            hw.add_driver_arguments(p)
    p.set_defaults(func=run)


def _format(robot: str, upd: Any, as_json: bool) -> str:
    e = upd.entry(robot)
    identity, score = (e.identity, e.score) if e is not None else (None, None)
    if as_json:
        out = {"seq": upd.seq, "epoch": upd.epoch, "robot": robot, "identity": identity, "score": score}
        position = getattr(e, "position", None) if e is not None else None
        if position is not None:
            out["position"] = [float(position[0]), float(position[1])]
        return json.dumps(out)
    if e is None or e.identity is None:
        return f"seq {upd.seq}: {robot} is not selected"
    return f"seq {upd.seq}: {robot} is selected by {e.identity} ({format_number(e.score)})"


def _driver_name(args: argparse.Namespace) -> str | None:
    d = getattr(args, "driver", None)
    return None if d in (None, "none") else d


def _wants_hw(args: argparse.Namespace) -> bool:
    return _driver_name(args) is not None or getattr(args, "pose_source", "auto") != "auto"


def _build_driver(args: argparse.Namespace) -> Any:
    """The robot driver from the robot layer's options, not connected; ``None`` without one."""
    hw = _hw_cli()
    if hw is None or _driver_name(args) is None:
        return None
    try:
        return hw.build_robot(args, name=args.id)
    except (ValueError, TypeError, OSError) as exc:
        raise CommandError(str(exc), 2) from None


def _build_pose_source(args: argparse.Namespace, driver: Any, transport: Any, robots: Any,
                       secret: bytes | None = None) -> Any:
    hw = _hw_cli()
    if hw is None or not _wants_hw(args) or not hasattr(hw, "build_pose_source"):
        return None
    try:
        return hw.build_pose_source(args, driver, name=args.id, fleet=args.fleet, robots=robots,
                                    transport=transport, secret=secret)
    except (ValueError, TypeError, OSError) as exc:
        raise CommandError(str(exc), 2) from None


def _pose_of(source: Any, robot: str) -> Any:
    """This robot's world pose ``(x, y, yaw)`` from the pose source, or ``None`` while unknown or stale."""
    if source is None:
        return None
    try:
        p = source.pose(robot)
    except LookupError:  # PoseUnavailableError / StalePoseError: report without a pose
        return None
    return (float(p.x), float(p.y), float(p.yaw))


def _checked_common(args: argparse.Namespace) -> tuple[Any, Any]:
    """Checks shared by both modes; returns ``(secret, ZenohConfig)``."""
    from ..fleet.messages import check_name
    from ..fleet.transport.zenoh_transport import ZenohConfig
    from .serve_cmd import load_secret_arg

    try:
        check_name(args.id, "--id")
        check_name(args.fleet, "--fleet")
    except (TypeError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    if args.rate is not None and not (0 <= args.rate <= 1000):
        raise CommandError(f"--rate: expected a rate in [0, 1000] Hz (0: unpaced), got {args.rate:g}")
    if args.rate == 0 and args.replay is not None:
        raise CommandError("--rate: 0 (unpaced) is for --camera/--video; --replay expects a rate in (0, 1000] Hz")
    if args.count is not None and args.count < 1:
        raise CommandError(f"--count: expected a positive number, got {args.count}")
    secret = load_secret_arg(args.secret_file)
    try:
        config = ZenohConfig(mode="client", connect=tuple(args.connect), multicast_scouting=args.multicast,
                             lease_ms=args.lease_ms, config_file=args.zenoh_config)
        config.to_zenoh()  # the configuration file and every key are checked before anything starts
    except (TypeError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    return secret, config


def _open_transport(transport: Any, args: argparse.Namespace, stop: threading.Event) -> bool:
    """Open the Zenoh session; ``False`` when a signal came first."""
    from ..fleet.transport.base import NotConnected

    try:
        transport.open(wait=args.wait, stop=stop)
    except NotConnected as exc:
        if stop.is_set():
            return False
        raise CommandError(str(exc), 1) from None
    return True


def _connect_driver(driver: Any, args: argparse.Namespace) -> None:
    if driver is not None:
        try:
            driver.connect()
        except (OSError, ConnectionError) as exc:
            raise CommandError(f"--driver {args.driver}: {exc}", 1) from None


def effective_method(args: argparse.Namespace) -> Any:
    """``--method`` with this command's flags applied (``--detect-every``, ``--workers``, ``--follow``, the
    approach options)."""
    from .method_options import apply_perception_arguments, method_from_args

    method = apply_perception_arguments(args, method_from_args(args))
    hw = _hw_cli()
    if hw is not None and hasattr(hw, "approach_config") and hasattr(args, "stop_distance"):
        # every approach number is checked before any connection is waited for, also with
        # --replay (which drives nothing but must not accept a typo silently)
        try:
            method = method.replace(approach=hw.approach_config(args, method.approach))
        except ValueError as exc:
            raise CommandError(str(exc)) from None
    return method


def run(args: argparse.Namespace) -> int:
    from .method_options import print_and_exit

    method = effective_method(args)
    if print_and_exit(args, method):
        return 0
    missing = [flag for flag, value in (("--id", args.id), ("--connect", args.connect)) if not value]
    if missing:
        raise CommandError(f"{' and '.join(missing)}: required (this robot's id and the server's endpoint)")
    if args.replay is None and args.camera is None and args.video is None:
        raise CommandError("--replay, --camera or --video: required (what the robot reports)")
    args.method_resolved = method
    if args.replay is not None:
        if getattr(args, "ros2", False):
            raise CommandError("--ros2: needs --camera or --video (the REP-155 topics come from the perception)")
        return _run_replay(args)
    return _run_perception(args)


def _rep155_options(args: argparse.Namespace) -> dict[str, Any] | None:
    """The checked ``--ros2`` options (``None`` without ``--ros2``); one-line errors naming the flag."""
    if not getattr(args, "ros2", False):
        return None
    from ..ros2.dds import domain_id, require_cyclonedds

    try:
        require_cyclonedds()
    except ImportError as exc:
        raise CommandError(f"--ros2: {exc}") from None
    parts = [q.strip() for q in str(args.camera_pose).split(",")]
    try:
        x, y, z, yaw_deg = (float(q) for q in parts)
        if not all(math.isfinite(v) for v in (x, y, z, yaw_deg)):
            raise ValueError
    except ValueError:
        raise CommandError("--camera-pose: expected four finite numbers X,Y,Z,YAW_DEG, "
                           f"got {args.camera_pose!r}") from None
    opts = {"namespace": args.ros_namespace, "camera_frame": args.camera_frame, "base_frame": args.base_frame,
            "camera_pose": (x, y, z, math.radians(yaw_deg))}
    from ..ros2.rep155 import Rep155Publisher

    try:
        Rep155Publisher(None, args.id, (1, 1), session="0000", **opts)  # checks the names only
    except ValueError as exc:
        flag = {"namespace": "--ros-namespace", "camera_frame": "--camera-frame", "base_frame": "--base-frame"}
        name = str(exc).split(":", 1)[0]
        raise CommandError(f"{flag.get(name, '--ros2')}: {str(exc).split(': ', 1)[-1]}") from None
    try:
        opts["domain"] = domain_id(getattr(args, "ros_domain", None))
    except ValueError as exc:
        raise CommandError(f"--ros-domain: {str(exc).split(': ', 1)[1]}" if getattr(args, "ros_domain", None)
                           is not None else str(exc)) from None
    return opts


# ---------------------------------------------------------------------- --replay
def _run_replay(args: argparse.Namespace) -> int:
    from ..fleet.nodes import RobotNode
    from ..fleet.report_files import ReportError, load_report
    from ..fleet.transport.zenoh_transport import ZenohTransport
    from .serve_cmd import install_stop_handlers

    secret, config = _checked_common(args)
    try:
        report = load_report(args.replay)
    except ReportError as exc:
        raise CommandError(str(exc)) from None
    if report.robot != args.id:
        raise CommandError(f"--replay: {args.replay} is the report of robot {report.robot!r}, but --id is {args.id!r}")
    rate = 10.0 if args.rate is None else args.rate

    stop = threading.Event()
    driver = _build_driver(args)
    poses = None
    restore = install_stop_handlers(stop)
    transport = ZenohTransport(config)
    try:
        _connect_driver(driver, args)
        if not _open_transport(transport, args, stop):
            return 0
        poses = _build_pose_source(args, driver, transport, [args.id], secret)
        if poses is not None:
            poses.open()
        node = RobotNode(args.id, transport.robot(args.fleet, args.id), fleet=args.fleet, secret=secret)
        node.open()
        print(f"gazesel robot: {args.id} connected to {', '.join(config.connect)}", file=sys.stderr, flush=True)
        period = 1.0 / rate
        sent = 0
        next_t = time.monotonic()
        while not stop.is_set():
            if args.count is not None and sent >= args.count:
                break
            node.report(report.robots, report.identities, report.scores, pose=_pose_of(poses, args.id))
            sent += 1
            next_t += period
            while not stop.is_set():
                wait = next_t - time.monotonic()
                for upd in node.poll(max(0.0, min(wait, 0.05))):
                    print(_format(args.id, upd, args.json), flush=True)
                if wait <= 0:
                    break
        # a last look for the answer to the final report
        for upd in node.poll(min(period, 0.2)):
            print(_format(args.id, upd, args.json), flush=True)
    finally:
        if poses is not None:
            poses.close()
        transport.close()
        if driver is not None:
            driver.close()
        restore()
    return 0


# ---------------------------------------------------------------------- --camera / --video
def _fleet_robots(args: argparse.Namespace, static: dict[str, Any]) -> list[str]:
    from ..fleet.messages import check_name

    if args.robots is not None:
        names = [n.strip() for n in args.robots.split(",") if n.strip()]
        try:
            for n in names:
                check_name(n, "--robots")
        except (TypeError, ValueError) as exc:
            raise CommandError(str(exc)) from None
        if len(set(names)) != len(names):
            raise CommandError(f"--robots: expected distinct robot names, got {args.robots!r}")
        if args.id not in names:
            raise CommandError(f"--robots: expected this robot {args.id!r} among the fleet's robots, "
                               f"got {args.robots!r}")
        return names
    return sorted(set(static) | {args.id})


class _Paced:
    """Frames at most ``rate`` per second (sleeping between them; a set ``stop`` ends the wait).

    ``rate`` ``None`` or 0: unpaced, every frame as soon as it is decoded.
    """

    def __init__(self, frames: Any, rate: float | None, stop: threading.Event) -> None:
        self.frames, self.rate, self.stop = frames, rate, stop

    def __iter__(self) -> Any:
        next_t = time.monotonic()
        for f in self.frames:
            if self.rate:
                wait = next_t - time.monotonic()
                if wait > 0 and self.stop.wait(wait):
                    return
                next_t = max(next_t + 1.0 / self.rate, time.monotonic() - 1.0)
            yield f


def _run_perception(args: argparse.Namespace) -> int:
    from contextlib import ExitStack

    from ..fleet.nodes import RobotNode
    from ..fleet.transport.zenoh_transport import ZenohTransport
    from ..vision.capture import CaptureFrames
    from .serve_cmd import install_stop_handlers

    secret, config = _checked_common(args)
    method = args.method_resolved
    rep_opts = _rep155_options(args)
    flag, static, robots, gallery, calibrated = _perception_inputs(args)
    driver = _build_driver(args)
    speaker = _speaker(args, driver)
    frames = CaptureFrames(args.camera if args.camera is not None else args.video, max_frames=args.count)
    stop = threading.Event()
    with ExitStack() as stack:
        stack.callback(install_stop_handlers(stop))
        stack.callback(frames.close)
        if speaker is not None and callable(getattr(speaker, "close", None)):
            stack.callback(speaker.close)
        if driver is not None:
            stack.callback(driver.close)
        try:
            frames.open()
        except (OSError, ValueError) as exc:
            raise CommandError(f"{flag}: {exc}", 1) from None
        rate = frames.fps if args.video is not None and args.rate is None else args.rate
        perception = stack.enter_context(_started_perception(args, method, frames, gallery, calibrated, flag, rate))
        _connect_driver(driver, args)
        transport = ZenohTransport(config)
        stack.callback(transport.close)
        if not _open_transport(transport, args, stop):
            return 0
        poses = _fleet_pose_source(args, driver, transport, static, robots, secret)
        stack.enter_context(poses)
        publisher = None
        if args.publish_pose:
            from ..fleet.nodes import PosePublisher

            publisher = stack.enter_context(PosePublisher(args.id, transport.poses(args.fleet, ()), secret=secret))
        node = stack.enter_context(RobotNode(args.id, transport.robot(args.fleet, args.id), fleet=args.fleet,
                                             secret=secret))
        rep = None if rep_opts is None else _rep155_publisher(stack, args, rep_opts, frames)
        from ..hw.twin import SimRobot

        loop = method.build_robot_loop(node, perception, poses, robot=driver, speaker=speaker, robots=robots,
                                       sim=driver if isinstance(driver, SimRobot) else None, publisher=publisher,
                                       ros2=rep)
        print(f"gazesel robot: {args.id} connected to {', '.join(config.connect)}; scoring {', '.join(robots)}",
              file=sys.stderr, flush=True)
        _drive_loop(args, loop, node, _Paced(frames, rate, stop), stop, flag)
    return 0


def _perception_inputs(args: argparse.Namespace) -> tuple[str, dict[str, Any], list[str], Any, Any]:
    """The checked inputs of ``--camera``/``--video``: the flag, the ``--poses`` file's poses, the fleet's
    robots, the ``--gallery`` and the ``--calibration`` camera (each bad one a one-line exit 2)."""
    from ..robot import load_fleet_poses

    flag = "--camera" if args.camera is not None else "--video"
    if args.camera is not None and args.camera < 0:
        raise CommandError(f"--camera: expected a camera index >= 0, got {args.camera}")
    if args.video is not None and not Path(args.video).is_file():
        raise CommandError(f"--video: no such file {args.video!r}")
    if not (0.0 < args.hfov_deg < 180.0):
        raise CommandError(f"--hfov-deg: expected degrees in (0, 180), got {args.hfov_deg:g}")
    static: dict[str, Any] = {}
    if args.poses is not None:
        try:
            static = load_fleet_poses(args.poses)
        except ValueError as exc:
            raise CommandError(f"--poses: {exc}") from None
    robots = _fleet_robots(args, static)
    gallery = None
    if args.gallery is not None:
        from ..vision.identity import GalleryFormatError, IdentityGallery

        try:
            gallery = IdentityGallery.load(args.gallery)
        except (GalleryFormatError, FileNotFoundError, OSError, ValueError) as exc:
            raise CommandError(f"--gallery: {exc}") from None
    calibrated = None
    if args.calibration is not None:
        from ..vision.camera import PinholeCamera

        try:
            calibrated = PinholeCamera.load(args.calibration)
        except (OSError, ValueError) as exc:
            raise CommandError(f"--calibration: {exc}") from None
    return flag, static, robots, gallery, calibrated


def _speaker(args: argparse.Namespace, driver: Any) -> Any:
    """Who says the names: ``--speak`` (default: with a driver), silent for a driver told not to."""
    hw = _hw_cli()
    speak = hw is not None and (args.speak if args.speak is not None else driver is not None)
    try:
        if speak:
            return hw.build_speaker(args)
        if driver is not None:
            from ..hw.feedback import Speaker

            return Speaker("silent")
    except (ValueError, TypeError) as exc:
        raise CommandError(str(exc)) from None
    return None


def _started_perception(args: argparse.Namespace, method: Any, frames: Any, gallery: Any, calibrated: Any,
                        flag: str, rate: float | None) -> Any:
    """The method's perception for the opened ``frames``, its workers started (a context manager)."""
    from ..vision.camera import PinholeCamera
    from ..vision.workers import WorkerError
    from .method_options import perception_runtime

    assert frames.size is not None  # known once the capture is open
    w, h = frames.size
    camera = calibrated or PinholeCamera.from_fov(w, h, math.radians(args.hfov_deg))
    if calibrated is not None:
        import numpy as np

        try:
            camera.check_image(np.zeros((h, w, 3), dtype=np.uint8), flag)
        except ValueError as exc:
            raise CommandError(f"--calibration: {exc}") from None
    # unpaced frames of a file are read faster than a camera gives them (paced, a file is one)
    runtime = perception_runtime(args, method, from_file=args.video is not None and rate == 0)
    perception = method.build_perception(camera, gallery, runtime=runtime)
    try:
        perception.start()  # the workers load their models before the first frame
    except WorkerError as exc:
        perception.close()
        raise CommandError(f"{flag}: the perception workers did not start: {exc}", 1) from None
    return perception


def _fleet_pose_source(args: argparse.Namespace, driver: Any, transport: Any, static: dict[str, Any],
                       robots: list[str], secret: bytes | None) -> Any:
    """This robot's own pose source, then the ``--poses`` file, then the fleet's pose messages for
    the robots that neither knows (not opened)."""
    from ..hw.pose import StaticPoseSource
    from ..robot import FleetPoseSource

    own = _build_pose_source(args, driver, transport, None, secret)
    sources = [s for s in (own,) if s is not None]
    if static:
        sources.append(StaticPoseSource(static))
    if not any(_listens_to_all(s) for s in sources):
        from ..fleet.nodes import NetworkPoseSource

        missing = [r for r in robots if r not in static and not (own is not None and r == args.id)]
        if missing:
            sources.append(NetworkPoseSource(transport.poses(args.fleet, missing),
                                             max_age=getattr(args, "pose_max_age", 0.5), secret=secret))
    if not sources:  # pragma: no cover - robots always holds --id, so something is missing
        raise CommandError(f"--poses: no pose for {args.id!r}")
    return FleetPoseSource(*sources)


def _rep155_publisher(stack: Any, args: argparse.Namespace, opts: dict[str, Any], frames: Any) -> Any:
    """The ``--ros2`` REP-155 publisher on its own DDS participant, both closed by ``stack``."""
    from ..ros2 import Ros2Participant
    from ..ros2.rep155 import Rep155Publisher

    ros_dp = Ros2Participant(opts.pop("domain"))
    stack.callback(ros_dp.close)
    try:
        ros_dp.open()
    except ConnectionError as exc:
        raise CommandError(f"--ros2: {exc}", 1) from None
    w, h = frames.size
    rep = Rep155Publisher(ros_dp, args.id, (int(w), int(h)), **opts)
    stack.callback(rep.close)
    rep.open()
    return rep


def _drive_loop(args: argparse.Namespace, loop: Any, node: Any, frames: Any, stop: threading.Event,
                flag: str) -> None:
    """Run the loop over the frames, printing every selection message (and once, the lack of a pose)."""
    steps = [0]
    warned = [False]

    def on_step(st: Any) -> None:
        steps[0] += 1
        for upd in st.updates:
            print(_format(args.id, upd, args.json), flush=True)
        if st.pose is None and not warned[0] and steps[0] >= 20:
            warned[0] = True
            print(f"gazesel robot: no pose for {args.id} yet (nothing can be scored); see --poses, "
                  f"--pose-source", file=sys.stderr, flush=True)

    try:
        loop.run(frames, stop=stop, on_step=on_step)
    except ValueError as exc:  # a frame of another size
        raise CommandError(f"{flag}: {exc}", 1) from None
    # a last look for the answer to the final report
    for upd in node.poll(0.2):
        print(_format(args.id, upd, args.json), flush=True)


def _listens_to_all(source: Any) -> bool:
    from ..fleet.nodes import NetworkPoseSource

    return isinstance(source, NetworkPoseSource) and source.robots is None
