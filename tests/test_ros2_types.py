"""The Python wire types of gazesel.ros2.msgs against the .msg definitions, and their CDR bytes
against an independent codec.

The reference is rosbags: its ROS 2 type stores (Humble and Jazzy) for the standard
packages, plus the ``.msg`` text of ``ros2/gazesel_msgs`` (gazesel's one definition) and of
``tests/ros2_msgs/hri_msgs`` (hri_msgs 2.x written out field for field) registered from
source. Every class must have the same fields, in the same order, with the same types, the
same DDS type name and the same constants; and the bytes cyclonedds writes for a sample full
of non-default values must equal, byte for byte, what rosbags writes for the same values,
and decode back to them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from ros2_peer import MSG_DIRS, make_typestore

pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
pytest.importorskip("rosbags", reason="rosbags (the independent CDR decoder) is not installed")

# these import cyclonedds or rosbags, so they follow the importorskip
from cyclonedds.idl import IdlStruct  # noqa: E402 - after the importorskip
from cyclonedds.idl import types as t  # noqa: E402 - after the importorskip
from cyclonedds.idl._type_normalize import get_extended_type_hints  # noqa: E402 - after the importorskip
from rosbags.interfaces import Nodetype  # noqa: E402 - after the importorskip

from gazesel.ros2 import dds_type, msgs  # noqa: E402 - after the importorskip

STORES = ["ROS2_HUMBLE", "ROS2_JAZZY"]


@pytest.fixture(scope="module", params=STORES)
def typestore(request):
    return make_typestore(request.param)


def _py_type(hint) -> str:
    """A cyclonedds field type as a rosbags-like spelling: float64, string, seq<...>, arr<...,36>, pkg/msg/Name."""
    if hint is str:
        return "string"
    if hint is bool:
        return "bool"
    if isinstance(hint, type) and issubclass(hint, IdlStruct):
        return msgs.ros_type(hint)
    m = _container(hint)
    if isinstance(m, t.array):
        return f"arr<{_py_type(m.subtype)},{m.length}>"
    if isinstance(m, t.sequence):
        return f"seq<{_py_type(m.subtype)},{m.max_length or 0}>"
    meta = getattr(hint, "__metadata__", None)
    if meta and isinstance(meta[0], str):
        return meta[0]
    raise AssertionError(f"unexpected field type {hint!r}")


def _container(hint):
    """The cyclonedds array/sequence descriptor of a field type, or None."""
    if isinstance(hint, (t.array, t.sequence)):
        return hint
    meta = getattr(hint, "__metadata__", None)
    if meta and isinstance(meta[0], (t.array, t.sequence)):
        return meta[0]
    return None


def _ref_type(node) -> str:
    kind, spec = node
    if kind == Nodetype.BASE:
        return spec[0]
    if kind == Nodetype.NAME:
        return spec
    sub, n = spec
    return f"arr<{_ref_type(sub)},{n}>" if kind == Nodetype.ARRAY else f"seq<{_ref_type(sub)},{n}>"


def test_every_package_the_issue_names_is_covered():
    pkgs = {name.split("/")[0] for name in msgs.ROS_TYPES}
    assert pkgs == {"builtin_interfaces", "std_msgs", "geometry_msgs", "nav_msgs", "tf2_msgs", "hri_msgs",
                    "gazesel_msgs"}
    on_disk = {f"gazesel_msgs/msg/{p.stem}" for p in MSG_DIRS["gazesel_msgs"].glob("*.msg")}
    assert on_disk == {n for n in msgs.ROS_TYPES if n.startswith("gazesel_msgs/")}


@pytest.mark.parametrize("name", sorted(msgs.ROS_TYPES))
def test_fields_types_names_and_constants_match_the_msg_definitions(name, typestore):
    cls = msgs.ROS_TYPES[name]
    consts, fields = typestore.fielddefs[name]
    ours = [(k, _py_type(v)) for k, v in get_extended_type_hints(cls).items()]
    assert ours == [(k, _ref_type(v)) for k, v in fields]
    assert issubclass(cls, IdlStruct)
    assert cls.__idl_typename__ == dds_type(name) == "{}::{}::dds_::{}_".format(*name.split("/"))
    assert msgs.ros_type(cls) == name
    for cname, ctype, value in consts:
        assert getattr(cls, cname) == value, cname
        assert ctype == "int8" and -128 <= value <= 127


def _filled(cls, seed: list[int]):
    """A sample of *cls* with a distinct non-default value in every field (strings non-ASCII)."""
    kw = {}
    for k, hint in get_extended_type_hints(cls).items():
        seed[0] += 1
        n = seed[0]
        ty = _py_type(hint)
        kw[k] = _value(ty, hint, n, seed)
    return cls(**kw)


def _value(ty: str, hint, n: int, seed):
    if ty == "string":
        return f"s{n}-é.{'x' * (n % 5)}"
    if ty == "bool":
        return n % 2 == 1
    if ty in ("float64",):
        return n * 1.25 - 3.0 + 1e-9
    if ty == "float32":
        return float(np.float32(n * 0.5 - 1.0))
    if ty == "int8":
        return (n % 200) - 100
    if ty in ("int32",):
        return -n * 1000
    if ty in ("uint32", "uint64"):
        return n * 7 + (2**40 if ty == "uint64" else 0)
    if ty.startswith("arr<"):
        m = _container(hint)
        return [_value(_py_type(m.subtype), m.subtype, n + i, seed) for i in range(m.length)]
    if ty.startswith("seq<"):
        m = _container(hint)
        return [_value(_py_type(m.subtype), m.subtype, n + i, seed) for i in range(3)]
    return _filled(hint, seed)


def _to_rosbags(obj, typestore):
    if isinstance(obj, IdlStruct):
        name = msgs.ros_type(obj)
        cls = typestore.types[name]
        _consts, fields = typestore.fielddefs[name]
        kw: dict[str, Any] = {}
        for fname, node in fields:
            v = getattr(obj, fname)
            kind, spec = node
            numeric_array = spec[0][0] == Nodetype.BASE and spec[0][1][0] != "string"
            if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) and numeric_array:
                kw[fname] = np.array(v, dtype={"float64": np.float64, "float32": np.float32}.get(spec[0][1][0]))
            elif isinstance(v, list):
                kw[fname] = [_to_rosbags(x, typestore) for x in v]
            else:
                kw[fname] = _to_rosbags(v, typestore)
        return cls(**kw)
    return obj


def _same(ours, ref) -> None:
    if isinstance(ours, IdlStruct):
        for k in get_extended_type_hints(type(ours)):
            _same(getattr(ours, k), getattr(ref, k))
    elif isinstance(ours, list):
        assert len(ours) == len(ref)
        for a, b in zip(ours, ref, strict=True):
            _same(a, b)
    elif isinstance(ours, float):
        assert math.isclose(ours, float(ref), rel_tol=0, abs_tol=0) or ours == float(ref)
    else:
        assert ours == ref


@pytest.mark.parametrize("name", sorted(msgs.ROS_TYPES))
def test_cdr_bytes_equal_an_independent_encoder_and_decode_to_the_same_values(name, typestore):
    sample = _filled(msgs.ROS_TYPES[name], [0])
    ours = sample.serialize()
    assert ours[:4] == b"\x00\x01\x00\x00"  # CDR_LE encapsulation (XCDR1 little-endian)
    ref = bytes(typestore.serialize_cdr(_to_rosbags(sample, typestore), name))
    assert ours == ref
    _same(sample, typestore.deserialize_cdr(ours, name))
    assert type(sample).deserialize(ref) == sample


def test_a_twist_on_the_wire_is_the_documented_48_bytes():
    raw = msgs.Twist(msgs.Vector3(0.25, 0.0, 0.0), msgs.Vector3(0.0, 0.0, -1.5)).serialize()
    assert len(raw) == 4 + 6 * 8
    vals = np.frombuffer(raw[4:], dtype="<f8")
    assert vals.tolist() == [0.25, 0.0, 0.0, 0.0, 0.0, -1.5]
