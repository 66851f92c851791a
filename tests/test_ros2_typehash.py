"""ROS 2 type hashes (REP-2011 RIHS01) of gazesel's wire types against ROS 2's own tool.

The reference is ``rosidl_generator_type_description`` (the Jazzy wheel from PyPI) run on the
``.msg`` definitions of the same types: tests/ros2_type_hashes.json holds its hashes and
hashed type descriptions, made by tests/make_ros2_type_hashes.py. With ``GAZESEL_ROS_REF``
naming a virtual environment that holds the reference (see that script), the reference also
runs here, live, on the same files and on a changed ``.msg``. Pure Python: no DDS is opened.
"""

import json
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("cyclonedds")

import cyclonedds.idl.types as t  # noqa: E402
from cyclonedds.idl import IdlStruct, make_idl_struct, make_idl_union  # noqa: E402

from gazesel.ros2 import msgs  # noqa: E402
from gazesel.ros2.names import dds_type  # noqa: E402
from gazesel.ros2.typehash import (  # noqa: E402
    RIHS01_PREFIX,
    type_description,
    type_description_json,
    type_hash,
)

HERE = Path(__file__).resolve().parent
TABLE = json.loads((HERE / "ros2_type_hashes.json").read_text())["types"]


# cyclonedds builds array/sequence/bounded_str/typedef/case annotations in __class_getitem__ at
# run time, which mypy does not model: the test's classes are made with make_idl_struct
A: Any = t.array
S: Any = t.sequence
B: Any = t.bounded_str
TD: Any = t.typedef
CASE: Any = t.case


def struct(ros_name: str, fields: dict[str, Any]) -> type:
    """An IdlStruct with ROS 2's DDS type name for ``ros_name`` and these fields, in order."""
    return make_idl_struct(ros_name.replace("/", "__"), dds_type(ros_name), fields)


# -- rmw_dds_common (Jazzy) and the test-only gazesel_test_msgs, as cyclonedds classes ----------
Gid = struct("rmw_dds_common/msg/Gid", {"data": A[t.uint8, 16]})  # .msg: char[16]
NodeEntitiesInfo = struct("rmw_dds_common/msg/NodeEntitiesInfo", {
    "node_namespace": B[256], "node_name": B[256],
    "reader_gid_seq": S[Gid], "writer_gid_seq": S[Gid]})
ParticipantEntitiesInfo = struct("rmw_dds_common/msg/ParticipantEntitiesInfo", {
    "gid": Gid, "node_entities_info_seq": S[NodeEntitiesInfo]})
StdEmpty = struct("std_msgs/msg/Empty", {})
OwnEmpty = struct("gazesel_test_msgs/msg/Empty", {})
AllKinds = struct("gazesel_test_msgs/msg/AllKinds", {
    "flag": bool,
    "octet": t.byte,
    "letter": t.uint8,  # .msg char is uint8
    "i8": t.int8, "u8": t.uint8, "i16": t.int16, "u16": t.uint16,
    "i32": t.int32, "u32": t.uint32,
    "i64": int,  # plain int is int64 in cyclonedds
    "u64": t.uint64,
    "f32": t.float32,
    "f64": float,  # plain float is float64
    "text": str,
    "short_text": B[10],
    "triple": A[t.float64, 3],
    "pair": A[str, 2],
    "short_names": A[B[5], 3],
    "few": S[t.int32, 4],
    "blob": S[t.uint8],
    "tags": S[B[8], 2],
    "stamps": A[TD["gazesel_test::Stamp", msgs.Time], 2],  # a typedef is its type
    "corners": S[msgs.Point, 2],
    "path": S[msgs.Point],
    "nothing": StdEmpty,
})

LOCAL_TYPES: dict[str, type] = {
    "rmw_dds_common/msg/Gid": Gid,
    "rmw_dds_common/msg/NodeEntitiesInfo": NodeEntitiesInfo,
    "rmw_dds_common/msg/ParticipantEntitiesInfo": ParticipantEntitiesInfo,
    "std_msgs/msg/Empty": StdEmpty,
    "gazesel_test_msgs/msg/Empty": OwnEmpty,
    "gazesel_test_msgs/msg/AllKinds": AllKinds,
}


def _graph_types() -> dict[str, type]:
    """rmw_dds_common's classes of gazesel.ros2.graph, where that module defines them."""
    try:
        from gazesel.ros2 import graph
    except ImportError:
        return {}
    out = {}
    for name in ("Gid", "NodeEntitiesInfo", "ParticipantEntitiesInfo"):
        cls = getattr(graph, name, None)
        if isinstance(cls, type) and issubclass(cls, IdlStruct):
            out[f"rmw_dds_common/msg/{name}"] = cls
    return out


# (where the class is defined, ROS type name, class)
CASES = [("msgs", name, cls) for name, cls in msgs.ROS_TYPES.items()]
CASES += [("test", name, cls) for name, cls in LOCAL_TYPES.items()]
CASES += [("graph", name, cls) for name, cls in _graph_types().items()]


def test_table_covers_every_gazesel_type():
    assert set(msgs.ROS_TYPES) | set(LOCAL_TYPES) <= set(TABLE)
    for entry in TABLE.values():
        assert entry["hash"].startswith(RIHS01_PREFIX) and len(entry["hash"]) == 7 + 64
        int(entry["hash"][7:], 16)


@pytest.mark.parametrize("where, name, cls", CASES, ids=[f"{w}:{n}" for w, n, _ in CASES])
def test_hash_equals_rosidl(where, name, cls):
    ref = TABLE[name]
    # the description first: a difference there says which field is not what ROS has
    assert type_description(cls) == ref["description"]
    assert type_hash(cls) == ref["hash"]


def test_published_values():
    # rclpy's own /cmd_vel endpoint (issue 26), and TFMessage as Jazzy nodes announce it on /tf
    assert type_hash(msgs.Twist) == "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    assert type_hash(msgs.TFMessage) == "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def test_hashed_text_is_rosidls_form():
    text = type_description_json(msgs.Time)
    assert text == (
        '{"type_description": {"type_name": "builtin_interfaces/msg/Time", "fields": ['
        '{"name": "sec", "type": {"type_id": 6, "capacity": 0, "string_capacity": 0, "nested_type_name": ""}}, '
        '{"name": "nanosec", "type": {"type_id": 7, "capacity": 0, "string_capacity": 0, "nested_type_name": ""}}'
        ']}, "referenced_type_descriptions": []}')


# -- a changed field changes the hash ----------------------------------------------------------
_f64, _f32 = t.float64, t.float32
Vector3Renamed = struct("geometry_msgs/msg/Vector3", {"x": _f64, "y": _f64, "w": _f64})
Vector3Float32 = struct("geometry_msgs/msg/Vector3", {"x": _f64, "y": _f64, "z": _f32})
Vector3Reordered = struct("geometry_msgs/msg/Vector3", {"x": _f64, "z": _f64, "y": _f64})
TwistOfFloat32 = struct("geometry_msgs/msg/Twist", {"linear": Vector3Float32, "angular": Vector3Float32})
NodeEntitiesInfo255 = struct("rmw_dds_common/msg/NodeEntitiesInfo", {
    "node_namespace": B[255], "node_name": B[256],
    "reader_gid_seq": S[Gid], "writer_gid_seq": S[Gid]})
NodeEntitiesInfoBounded = struct("rmw_dds_common/msg/NodeEntitiesInfo", {
    "node_namespace": B[256], "node_name": B[256],
    "reader_gid_seq": S[Gid, 100], "writer_gid_seq": S[Gid]})
GidOf24 = struct("rmw_dds_common/msg/Gid", {"data": A[t.uint8, 24]})  # Humble's Gid
GidOfBytes = struct("rmw_dds_common/msg/Gid", {"data": A[t.byte, 16]})

CHANGED = {
    "Vector3.z_renamed_w": ("geometry_msgs/msg/Vector3", Vector3Renamed),
    "Vector3.z_float32": ("geometry_msgs/msg/Vector3", Vector3Float32),
    "Vector3.zy_reordered": ("geometry_msgs/msg/Vector3", Vector3Reordered),
    "Twist.nested_float32": ("geometry_msgs/msg/Twist", TwistOfFloat32),  # the change is in a nested type
    "NodeEntitiesInfo.string<=255": ("rmw_dds_common/msg/NodeEntitiesInfo", NodeEntitiesInfo255),
    "NodeEntitiesInfo.Gid[<=100]": ("rmw_dds_common/msg/NodeEntitiesInfo", NodeEntitiesInfoBounded),
    "Gid.uint8[24]": ("rmw_dds_common/msg/Gid", GidOf24),
    "Gid.byte[16]": ("rmw_dds_common/msg/Gid", GidOfBytes),
}


@pytest.mark.parametrize("name, cls", CHANGED.values(), ids=CHANGED.keys())
def test_a_changed_field_changes_the_hash(name, cls):
    assert type_description(cls) != TABLE[name]["description"]
    assert type_hash(cls) != TABLE[name]["hash"]


def test_changed_types_all_differ():
    hashes = [type_hash(cls) for _, cls in CHANGED.values()]
    assert len(set(hashes)) == len(hashes)


def test_defaults_and_constants_are_not_hashed():
    @dataclass
    class Vector3OtherDefaults(IdlStruct, typename=dds_type("geometry_msgs/msg/Vector3")):
        LIMIT = 3.0
        x: t.float64 = 5.0
        y: t.float64 = -1.0
        z: t.float64 = 2.0

    assert type_hash(Vector3OtherDefaults) == TABLE["geometry_msgs/msg/Vector3"]["hash"]


# -- the cache and the errors ------------------------------------------------------------------
def test_cached_per_class_and_copies_returned():
    assert type_hash(msgs.Odometry) is type_hash(msgs.Odometry)
    d = type_description(msgs.Odometry)
    d["type_description"]["fields"].clear()
    d["referenced_type_descriptions"].append({"type_name": "x"})
    assert type_description(msgs.Odometry) == TABLE["nav_msgs/msg/Odometry"]["description"]


NotRos = make_idl_struct("NotRos", "plain::Thing", {"x": t.int32})
Choice = make_idl_union("Choice", "gazesel_test::Choice", {"a": CASE[0, t.int32], "b": CASE[1, _f64]},
                        discriminator=t.int32)
WithUnion = struct("gazesel_test_msgs/msg/WithUnion", {"c": Choice})
WithOptional = struct("gazesel_test_msgs/msg/WithOptional", {"v": t.int32 | None})
WithNestedSequences = struct("gazesel_test_msgs/msg/WithNestedSequences", {"v": S[S[t.int32]]})
WithNotRosNested = struct("gazesel_test_msgs/msg/WithNotRosNested", {"v": NotRos})


@pytest.mark.parametrize("cls", [int, msgs.Twist(), NotRos, WithUnion, WithOptional,
                                 WithNestedSequences, WithNotRosNested],
                         ids=["int", "instance", "not_ros", "union", "optional", "nested_seq", "nested_not_ros"])
def test_no_ros_form_is_a_type_error(cls):
    with pytest.raises(TypeError):
        type_hash(cls)


def test_one_name_two_definitions_is_a_value_error():
    Both = struct("gazesel_test_msgs/msg/Both", {"a": msgs.Vector3, "b": Vector3Float32})

    with pytest.raises(ValueError, match="geometry_msgs/msg/Vector3"):
        type_hash(Both)


# -- the reference, live (GAZESEL_ROS_REF = a venv with the Jazzy wheels) ----------------------
REF = os.environ.get("GAZESEL_ROS_REF")
live = pytest.mark.skipif(not REF, reason="GAZESEL_ROS_REF (a venv with rosidl_generator_type_description) not set")


def _run_reference(*args: str) -> dict:
    python = Path(REF or "") / "bin" / "python"
    proc = subprocess.run([str(python), str(HERE / "make_ros2_type_hashes.py"), "--out", "-", *args],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)["types"]


@live
def test_live_reference_equals_table_and_gazesel():
    fresh = _run_reference()
    assert {k: v["hash"] for k, v in fresh.items()} == {k: v["hash"] for k, v in TABLE.items()}
    for where, name, cls in CASES:
        assert type_hash(cls) == fresh[name]["hash"], f"{where}: {name}"


@live
def test_live_reference_on_a_changed_msg(tmp_path):
    changed = tmp_path / "Vector3.msg"
    changed.write_text("float64 x\nfloat64 y\nfloat32 z\n")
    fresh = _run_reference("--msg", f"geometry_msgs/msg/Vector3={changed}",
                           "--types", "geometry_msgs/msg/Vector3", "geometry_msgs/msg/Twist")
    assert fresh["geometry_msgs/msg/Vector3"]["hash"] == type_hash(Vector3Float32)
    assert fresh["geometry_msgs/msg/Twist"]["hash"] == type_hash(TwistOfFloat32)
    assert fresh["geometry_msgs/msg/Twist"]["hash"] != type_hash(msgs.Twist)

