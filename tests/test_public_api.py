"""The public API: what each subpackage (and top-level module) exports is pinned here, so a
change to it is deliberate, and every public module's ``__all__`` lists only names that exist,
are public and are documented (a docstring, or an attribute docstring for a constant)."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import sys
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

import gazesel

PACKAGE = Path(gazesel.__file__).resolve().parent

EXPORTS = {
    "gazesel": {
        "__version__", "aggregate", "bearing", "DEFAULT_THRESHOLD", "face_score", "face_world_pose",
        "gaze_offset", "linear_sum_assignment", "NOT_TRACKED", "Pair", "Pose2D", "relative_position",
        "score_rows", "select", "select_sparse", "Selection", "wrap_angle",
    },
    "gazesel.assign": {
        "available_backends", "BACKEND", "Backend", "DEFAULT_THRESHOLD", "ENV_VAR", "linear_sum_assignment",
        "linear_sum_assignment_batch", "load_backend", "max_weight_matching", "ORDERS", "Pair", "PREFERENCE",
        "select", "select_sparse", "Selection",
    },
    "gazesel.cli": {
        "build_parser", "CommandError", "COMMANDS", "main",
    },
    "gazesel.fleet": {
        "Assignment", "BeliefTable", "Counters", "decode_pose", "decode_report", "decode_selection", "encode_pose",
        "encode_report", "encode_selection", "gaze_evidence", "load_secret", "MessageError", "NetworkPoseSource",
        "PoseMessage", "PosePublisher", "ReportGate", "RobotNode", "ScoreAggregator", "ScoreReport",
        "SelectionServer", "SelectionUpdate", "ServerConfig", "ServerNode",
    },
    "gazesel.fleet.transport": {
        "alive_key", "Endpoint", "Event", "fleet_selection_key", "InProcessBus", "NotConnected", "pose_key",
        "PoseEndpoint", "RobotEndpoint", "scores_key", "selection_key", "ServerEndpoint", "ZenohConfig",
        "ZenohTransport",
    },
    "gazesel.hw": {
        "ApproachCommand", "ApproachConfig", "ApproachController", "ApproachState", "CREATE_LIKE_LIMITS",
        "create_limits", "CreateRobot", "CreateSerialError", "draw_selection", "DriveCommand", "DriverLoadError",
        "DriverRegistry", "DRIVERS", "DriverSpec", "FeedbackStep", "Limits", "load_driver", "make_driver",
        "NotConnectedError", "OdomPoseSource", "PoseSource", "PoseUnavailableError", "register_driver", "Robot",
        "RobotConnectionError", "RobotError", "Ros2Base", "Ros2BaseError", "SafetyStopError", "SelectionFeedback",
        "SensorState", "SimPoseSource", "SimRobot", "Speaker", "SpeechResult", "StalePoseError", "StampedPose",
        "StaticPoseSource",
    },
    "gazesel.ros2": {
        "check_topic", "dds_topic", "dds_type", "DEFAULT", "domain_id", "from_ros_id", "join_topic", "LATCHED",
        "loopback_config", "QosProfile", "require_cyclonedds", "Ros2Node", "Ros2Participant", "ros_id", "SENSOR_DATA",
    },
    "gazesel.robot": {
        "build_feedback", "build_robot_loop", "check_port", "ClockedRobot", "Feedback", "FleetPoses",
        "FleetPoseSource", "identity_confidence", "load_fleet_poses", "NameSpeaker", "OwnPosePublisher",
        "PerceptionSource", "port_members", "ReportFrame", "ReportingConfig", "ReportingNode", "RobotLoop",
        "RobotStep", "ScoreReporter", "StepPublisher",
    },
    "gazesel.sim": {
        "count_flicker", "GazeChange", "get_noise", "MEASURED_NOISE", "NOISE_PRESETS", "NoiseModel", "Observation",
        "Outcome", "PAPER_NOISE", "paper_scenarios", "Person", "run", "Scenario", "SensorModel", "SensorPerception",
        "switch_latency", "Trace", "visible",
        "DELAY_PRESETS", "delay_for", "GAZESEL_DELAY", "get_delay", "NamingDelay", "NO_DELAY", "PAPER_DELAY",
    },
    "gazesel.tracking": {
        "as_boxes", "associate", "association_cost", "box_centres", "check_confidence_matrix", "FaceTracker",
        "FilterFactory", "IdentityWindow", "in_search_area", "KalmanFilterFactory", "match_identities",
        "NoFilter", "NoFilterFactory", "PoseFilter", "search_area", "SmoothingConfig", "Track",
        "TrackerConfig", "TrackUpdate",
    },
    "gazesel.viz": {
        "DEFAULT_FOV_RAD", "DEFAULT_RANGE_M", "PersonView", "ROSTER_GAP", "RobotView", "Scene", "SelectionLine",
        "TRUTH_LAYER", "WORLD_FRAME", "scene_from_frame", "scene_from_server", "scores_json", "selection_json",
    },
    "gazesel.vision": {
        "box_iou", "CaptureFrames", "CnnFaceDetector", "DEFAULT_MODEL", "Detections", "euler_from_rotation",
        "FaceDetector", "FaceEmbedder", "FaceInImage", "faces_in_image", "GAZR_MODEL", "HEAD_MODELS", "HeadModel",
        "HeadPose", "HeadPoseEstimator", "HeadPoseFailure", "HogFaceDetector", "IdentityGallery", "IdentityMatch",
        "LandmarkDetector", "line_of_sight_rotation", "MEAN_FACE_MODEL", "normalized_mean_error", "PAPER_POINTS",
        "paper_points", "Perception", "PerceptionConfig", "PerceptionFrame", "PerceptionRuntime", "PinholeCamera",
        "rotation_from_euler", "SFM_FACE_MODEL", "TrackedFace",
    },
    "gazesel.geometry": {
        "bearing", "face_world_pose", "gaze_offset", "Pose2D", "relative_position", "wrap_angle",
    },
    "gazesel.methods": {
        "GAZESEL", "load_method", "Method", "PAPER", "PRESETS", "resolve_method",
    },
    "gazesel.scoring": {
        "aggregate", "check_scores", "face_score", "MAX_SCORE", "NOT_TRACKED", "score_rows", "observation_std",
        "HEAD_STD_FRONTAL", "HEAD_STD_ANGLE", "HEAD_STD_SIZE",
    },
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_public(name: str) -> bool:
    """A module a user may import: no part of its dotted name is private; the command-line
    front end's command modules are not a library API (only :mod:`gazesel.cli` itself)."""
    parts = name.split(".")
    if any(p.startswith("_") for p in parts[1:]):
        return False
    return not (name.startswith("gazesel.cli.") or name == "gazesel.__main__")


MODULES = sorted(_module_name(p) for p in PACKAGE.rglob("*.py"))
PUBLIC = [m for m in MODULES if _is_public(m)]
SUBPACKAGES = sorted(_module_name(p) for p in PACKAGE.rglob("__init__.py"))


def _import(name: str) -> ModuleType:
    """The module, or a skip naming the optional extra it needs (e.g. cyclonedds for ROS 2)."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        if "pip install" in str(exc):  # gazesel's own message for a missing extra
            pytest.skip(f"{name}: {exc}")
        raise


@cache
def _top_level(name: str) -> tuple[frozenset[str], dict[str, str]]:
    """The names a module assigns at its top level and the attribute docstrings among them
    (a string literal right after ``NAME = ...``, the convention Sphinx reads)."""
    path = PACKAGE.parent / (name.replace(".", "/") + ".py")
    if not path.exists():
        path = path.with_suffix("") / "__init__.py"
    body = ast.parse(path.read_text()).body
    assigned: set[str] = set()
    docs: dict[str, str] = {}
    for i, node in enumerate(body):
        if isinstance(node, ast.Assign):
            targets = [t.id for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            targets = [node.target.id]
        else:
            continue
        assigned.update(targets)
        nxt = body[i + 1] if i + 1 < len(body) else None
        if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
            docs.update(dict.fromkeys(targets, nxt.value.value))
    return frozenset(assigned), docs


def _documentation(obj: Any, name: str) -> str:
    """What documents ``obj`` (exported as ``name``): its own docstring for a class, function
    or module; for a constant, the attribute docstring where it is assigned or its
    ``:data:`` entry in that module's docstring. Empty if nothing does."""
    if inspect.isclass(obj):
        doc = obj.__dict__.get("__doc__") or ""  # its own, not a base class's
        if dataclasses.is_dataclass(obj) and doc.startswith(obj.__name__ + "("):
            return ""  # the signature dataclass writes when the class has no docstring
        return doc.strip()
    if inspect.isroutine(obj) or inspect.ismodule(obj):
        return (obj.__doc__ or "").strip()
    for mod_name in MODULES:
        if mod_name not in sys.modules:  # not imported: it cannot be where obj comes from
            continue
        assigned, docs = _top_level(mod_name)
        if name in assigned and getattr(sys.modules.get(mod_name), name, None) is obj:
            if name in docs:
                return docs[name].strip()
            if f":data:`{name}`" in (sys.modules[mod_name].__doc__ or ""):
                return f"(the docstring of {mod_name})"
    return ""


def test_every_subpackage_and_top_level_module_is_pinned():
    tops = {m for m in PUBLIC if m.count(".") == 1 and m in MODULES and m not in SUBPACKAGES}
    assert set(EXPORTS) == set(SUBPACKAGES) | tops, "a new subpackage or module: pin its __all__ here"


@pytest.mark.parametrize("name", sorted(EXPORTS))
def test_the_exports_are_pinned(name):
    mod = _import(name)
    assert len(mod.__all__) == len(set(mod.__all__)), f"{name}.__all__ lists a name twice"
    assert set(mod.__all__) == EXPORTS[name], (
        f"{name}.__all__ changed: added {sorted(set(mod.__all__) - EXPORTS[name])}, "
        f"removed {sorted(EXPORTS[name] - set(mod.__all__))}; if deliberate, update EXPORTS"
    )


@pytest.mark.parametrize("name", PUBLIC)
def test_every_public_module_lists_public_documented_names(name):
    mod = _import(name)
    assert isinstance(getattr(mod, "__all__", None), (list, tuple)), f"{name} has no __all__"
    private = [n for n in mod.__all__ if n.startswith("_") and not (n.startswith("__") and n.endswith("__"))]
    assert not private, f"{name}.__all__ exports private names {private}"
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"
    undocumented = [n for n in mod.__all__ if n != "__version__" and not _documentation(getattr(mod, n), n)]
    assert not undocumented, f"{name}: no docstring for {undocumented}"
    assert (mod.__doc__ or "").strip(), f"{name} has no module docstring"


def test_the_documentation_check_can_fail():
    @dataclasses.dataclass
    class Bare:
        x: int

    class Child(ValueError):
        pass

    def plain() -> None:
        pass

    assert _documentation(Bare, "Bare") == ""  # dataclass's own signature is not documentation
    assert _documentation(Child, "Child") == ""  # nor a base class's docstring
    assert _documentation(plain, "plain") == ""
    assert _documentation(object(), "nothing") == ""
    from gazesel.geometry import wrap_angle
    from gazesel.hw.oi import MAX_VELOCITY_MM_S
    from gazesel.ros2.qos import DEFAULT

    assert _documentation(wrap_angle, "wrap_angle").startswith("Wrap angles")
    assert _documentation(MAX_VELOCITY_MM_S, "MAX_VELOCITY_MM_S").startswith("Largest wheel")
    assert _documentation(DEFAULT, "DEFAULT") == "(the docstring of gazesel.ros2.qos)"
