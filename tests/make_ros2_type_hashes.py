"""Make tests/ros2_type_hashes.json: the ROS 2 type hashes (RIHS01) of every type gazesel uses,
computed by ROS 2's own tool, ``rosidl_generator_type_description``, from the ``.msg`` files.

Run it with a Python environment that holds the Jazzy wheels (not gazesel's)::

    python3.11 -m venv /work/ros-ref
    /work/ros-ref/bin/pip install ros-jazzy-rosidl-generator-type-description \\
        ros-jazzy-rosidl-parser ros-jazzy-builtin-interfaces ros-jazzy-std-msgs \\
        ros-jazzy-geometry-msgs ros-jazzy-nav-msgs ros-jazzy-rmw-dds-common
    /work/ros-ref/bin/python tests/make_ros2_type_hashes.py            # rewrites the table
    /work/ros-ref/bin/python tests/make_ros2_type_hashes.py --out -    # prints it

The ``.msg`` sources: ``builtin_interfaces``, ``std_msgs``, ``geometry_msgs``, ``nav_msgs``
and ``rmw_dds_common`` from the wheels' ``share/<pkg>/msg/``; ``tf2_msgs`` (no wheel on
PyPI) and ``hri_msgs`` (ROS4HRI, not on PyPI) from ``tests/ros2_msgs/``; ``gazesel_msgs``
from ``ros2/gazesel_msgs/``; the test-only ``gazesel_test_msgs`` (every field kind) from
``tests/ros2_msgs/``. Each package goes through rosidl's own pipeline, as colcon
would build it: ``rosidl_adapter`` turns each ``.msg`` into ``.idl``, then
``generate_type_hash`` writes the type description JSON with the hashes, the packages in
dependency order with the earlier packages' JSON as includes (so no hash comes from a
prebuilt file). For the standard packages the script also checks each hash against the
JSON the wheel ships (made by ROS's build farm) and fails on a difference.

``--msg PKG/msg/Name=FILE`` replaces one ``.msg`` before hashing (the test uses it to show
that a changed field changes the hash). ``--types`` limits the output to some types.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import sys
import tempfile
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

# every ROS type gazesel.ros2 uses (gazesel.ros2.msgs.ROS_TYPES and rmw_dds_common's
# discovery types), with the packages in dependency order
TYPES = [
    "builtin_interfaces/msg/Time",
    "std_msgs/msg/Header",
    "std_msgs/msg/String",
    "geometry_msgs/msg/Vector3",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/Point",
    "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/PoseWithCovariance",
    "geometry_msgs/msg/TwistWithCovariance",
    "geometry_msgs/msg/Transform",
    "geometry_msgs/msg/TransformStamped",
    "nav_msgs/msg/Odometry",
    "tf2_msgs/msg/TFMessage",
    "rmw_dds_common/msg/Gid",
    "rmw_dds_common/msg/NodeEntitiesInfo",
    "rmw_dds_common/msg/ParticipantEntitiesInfo",
    "hri_msgs/msg/IdsList",
    "hri_msgs/msg/IdsMatch",
    "hri_msgs/msg/NormalizedRegionOfInterest2D",
    "gazesel_msgs/msg/Assignment",
    "gazesel_msgs/msg/Selection",
    "gazesel_msgs/msg/AssignmentStamped",
    # test-only (tests/ros2_msgs/gazesel_test_msgs): every field kind, and a message without fields
    "std_msgs/msg/Empty",
    "gazesel_test_msgs/msg/AllKinds",
    "gazesel_test_msgs/msg/Empty",
]
PACKAGES = ["builtin_interfaces", "std_msgs", "geometry_msgs", "nav_msgs", "tf2_msgs",
            "rmw_dds_common", "hri_msgs", "gazesel_msgs", "gazesel_test_msgs"]
LOCAL = {"tf2_msgs": HERE / "ros2_msgs" / "tf2_msgs",
         "hri_msgs": HERE / "ros2_msgs" / "hri_msgs",
         "gazesel_msgs": REPO / "ros2" / "gazesel_msgs",
         "gazesel_test_msgs": HERE / "ros2_msgs" / "gazesel_test_msgs"}
WHEELS = ["ros-jazzy-rosidl-generator-type-description", "ros-jazzy-rosidl-parser",
          "ros-jazzy-builtin-interfaces", "ros-jazzy-std-msgs", "ros-jazzy-geometry-msgs",
          "ros-jazzy-nav-msgs", "ros-jazzy-rmw-dds-common"]
COMMAND = "/work/ros-ref/bin/python tests/make_ros2_type_hashes.py (see its docstring for the venv)"


def _share(pkg: str) -> Path:
    # the wheels install into the environment's prefix; a sourced ROS set-up names its own
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    from ament_index_python import packages  # type: ignore[import-not-found]  # the ROS venv's
    get_package_share_directory = packages.get_package_share_directory
    return Path(get_package_share_directory(pkg))


def _source_dir(pkg: str) -> tuple[Path, str]:
    if pkg in LOCAL:
        return LOCAL[pkg], str(LOCAL[pkg].relative_to(REPO))
    share = _share(pkg)
    return share, f"share/{pkg} of {_wheel_version(pkg)}"


def _wheel_version(pkg: str) -> str:
    name = "ros-jazzy-" + pkg.replace("_", "-")
    try:
        return f"{name} {metadata.version(name)}"
    except metadata.PackageNotFoundError:
        return name


def hash_packages(overrides: dict[str, Path], work: Path) -> dict[str, dict]:
    """Run rosidl's pipeline over PACKAGES; return {type name: {"hash", "source", "description"}}."""
    from rosidl_adapter.msg import convert_msg_to_idl  # type: ignore[import-not-found]  # the ROS venv's
    from rosidl_generator_type_description import generate_type_hash  # type: ignore[import-not-found]

    results: dict[str, dict] = {}
    include_paths: list[str] = []
    for pkg in PACKAGES:
        src_dir, src_label = _source_dir(pkg)
        pkg_src = work / "src" / pkg
        (pkg_src / "msg").mkdir(parents=True)
        sources: dict[str, str] = {}
        for msg in sorted((src_dir / "msg").glob("*.msg")):
            shutil.copy(msg, pkg_src / "msg" / msg.name)
            sources[f"{pkg}/msg/{msg.stem}"] = f"{src_label}/msg/{msg.name}"
        for name, path in overrides.items():
            if name.startswith(pkg + "/msg/"):
                shutil.copy(path, pkg_src / "msg" / (name.rsplit("/", 1)[1] + ".msg"))
                sources[name] = str(path)
        idl_dir = work / "idl" / pkg
        (idl_dir / "msg").mkdir(parents=True)
        idl_tuples = []
        for msg in sorted((pkg_src / "msg").glob("*.msg")):
            with contextlib.redirect_stdout(io.StringIO()):  # it prints each file it reads
                convert_msg_to_idl(pkg_src, pkg, Path("msg") / msg.name, idl_dir / "msg")
            idl_tuples.append(f"{idl_dir}:msg/{msg.stem}.idl")
        out_dir = work / "out" / pkg
        out_dir.mkdir(parents=True)
        args_file = work / f"{pkg}.args.json"
        args_file.write_text(json.dumps({
            "package_name": pkg, "output_dir": str(out_dir), "idl_tuples": idl_tuples,
            "include_paths": include_paths,
        }))
        generate_type_hash(str(args_file))
        include_paths = include_paths + [f"{pkg}:{out_dir}"]
        for json_file in sorted((out_dir / "msg").glob("*.json")):
            doc = json.loads(json_file.read_text())
            name = doc["type_description_msg"]["type_description"]["type_name"]
            results[name] = {
                "hash": next(h["hash_string"] for h in doc["type_hashes"] if h["type_name"] == name),
                "source": sources[name],
                "description": _without_defaults(doc["type_description_msg"]),
            }
    return results


def _without_defaults(description: dict) -> dict:
    """The type description as it is hashed (rosidl's calculate_type_hash drops default_value)."""
    out = json.loads(json.dumps(description))
    for td in [out["type_description"], *out["referenced_type_descriptions"]]:
        for f in td["fields"]:
            f.pop("default_value", None)
    return out


def check_shipped(results: dict[str, dict], overrides: dict[str, Path]) -> list[str]:
    """Differences between the hashes made here and the JSON the standard wheels ship."""
    problems = []
    for name, entry in results.items():
        pkg = name.split("/")[0]
        if pkg in LOCAL or name in overrides:
            continue
        shipped = _share(pkg) / "msg" / (name.rsplit("/", 1)[1] + ".json")
        if not shipped.exists():
            continue
        doc = json.loads(shipped.read_text())
        want = next(h["hash_string"] for h in doc["type_hashes"] if h["type_name"] == name)
        if want != entry["hash"]:
            problems.append(f"{name}: made {entry['hash']}, the wheel ships {want}")
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(HERE / "ros2_type_hashes.json"),
                    help="where to write the table ('-' = stdout)")
    ap.add_argument("--msg", action="append", default=[], metavar="PKG/msg/Name=FILE",
                    help="hash FILE in place of that type's .msg (repeatable)")
    ap.add_argument("--types", nargs="*", default=None, help="only these type names")
    args = ap.parse_args(argv)
    overrides = {}
    for item in args.msg:
        name, _, path = item.partition("=")
        overrides[name] = Path(path).resolve()
    with tempfile.TemporaryDirectory(prefix="ros2-type-hashes-") as tmp:
        results = hash_packages(overrides, Path(tmp))
    # a replaced .msg changes the hashes of the types that use it too: no wheel check then
    problems = [] if overrides else check_shipped(results, overrides)
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 1
    wanted = args.types if args.types is not None else TYPES
    missing = [t for t in wanted if t not in results]
    if missing:
        print(f"no .msg for {missing}", file=sys.stderr)
        return 1
    table = {
        "about": "ROS 2 type hashes (REP-2011 RIHS01) made by rosidl_generator_type_description "
                 "from the .msg files; description = the type description as hashed "
                 "(default values dropped)",
        "command": COMMAND,
        "reference": [_wheel_version(w[len("ros-jazzy-"):].replace("-", "_")) for w in WHEELS],
        "types": {t: results[t] for t in wanted},
    }
    text = json.dumps(table, indent=1) + "\n"
    if args.out == "-":
        sys.stdout.write(text)
    else:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
