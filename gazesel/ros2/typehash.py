"""ROS 2 type hashes (REP-2011 ``RIHS01``) of ``cyclonedds`` IDL struct types.

ROS 2 Iron and later put ``typehash=RIHS01_<sha256 hex>;`` into every endpoint's DDS user
data. rosidl (``rosidl_generator_type_description``) computes it from the type's *type
description*: the message's fields and, recursively, every type it references, each field as
``{name, type: {type_id, capacity, string_capacity, nested_type_name}}``, serialised as JSON
without the default values, and hashed with SHA-256.

:func:`type_description` builds that description from an :class:`~cyclonedds.idl.IdlStruct`
class the way rosidl builds it from the ``.msg`` file: the ROS type name comes from the DDS
type name (``pkg::msg::dds_::Name_``), the fields, in order, from the struct's annotations:

==========================================  =================================================
annotation (``cyclonedds.idl.types``)       ROS 2 field type
==========================================  =================================================
``bool``                                    ``bool`` (``boolean``)
``int8`` .. ``uint64``, ``int``             ``int8`` .. ``uint64``; plain ``int`` is ``int64``
``float32``, ``float64``, ``float``         ``float32`` (``float``), ``float64`` (``double``)
``byte``                                    ``byte`` (``octet``)
``char``, ``wchar``                         IDL ``char``, ``wchar``
``str``, ``bounded_str[N]``                 ``string``, ``string<=N``
``array[T, N]``                             ``T[N]``
``sequence[T]``, ``sequence[T, N]``         ``T[]``, ``T[<=N]``
another ``IdlStruct``                       the nested message, described in turn
``typedef[name, T]``                        ``T``
==========================================  =================================================

A ``.msg`` ``char`` is ``uint8`` on the wire and in the hash (rosidl maps it so), so a class
following such a ``.msg`` spells it ``uint8``. Constants are not fields and have no part in
the hash. Unions, enums, optional members and nested arrays have no ROS 2 ``.msg`` form and
raise :class:`TypeError`.

Results are cached per class.
"""

from __future__ import annotations

import hashlib
import json
import threading
from typing import Any

try:
    import cyclonedds.idl.types as _t
    from cyclonedds.idl import IdlBitmask, IdlEnum, IdlStruct, IdlUnion
    from cyclonedds.idl._type_normalize import get_extended_type_hints
except ImportError as exc:  # pragma: no cover - exercised where the extra is missing
    raise ImportError("gazesel.ros2 needs cyclonedds: pip install 'gazesel[ros2]'") from exc

from .names import ros_type_of_dds

__all__ = ["RIHS01_PREFIX", "type_description", "type_hash", "type_description_json"]

RIHS01_PREFIX = "RIHS01_"
"""The prefix of a REP-2011 version 1 type hash string (``RIHS01_`` + 64 hex digits)."""

# type_description_interfaces/msg/FieldType.msg
_NESTED = 1
_SCALAR_IDS: dict[str, int] = {
    "int8": 2, "uint8": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7,
    "int64": 8, "uint64": 9, "float32": 10, "float64": 11,
    "char": 13, "wchar": 14, "bool": 15, "byte": 16,
}
_STRING = 17
_BOUNDED_STRING = 21
_ARRAY_OFFSET = 48             # FIELD_TYPE_<T>_ARRAY = id + 48
_BOUNDED_SEQUENCE_OFFSET = 96  # FIELD_TYPE_<T>_BOUNDED_SEQUENCE = id + 96
_UNBOUNDED_SEQUENCE_OFFSET = 144

_ANNOTATED_NAMES = {
    _t.int8: "int8", _t.uint8: "uint8", _t.int16: "int16", _t.uint16: "uint16",
    _t.int32: "int32", _t.uint32: "uint32", _t.int64: "int64", _t.uint64: "uint64",
    _t.float32: "float32", _t.float64: "float64", _t.byte: "byte", _t.char: "char",
    _t.wchar: "wchar",
}
_PLAIN_NAMES: dict[Any, str] = {bool: "bool", int: "int64", float: "float64"}

# rosidl_parser gives a message without fields this one member
_EMPTY_MEMBER = {
    "name": "structure_needs_at_least_one_member",
    "type": {"type_id": _SCALAR_IDS["uint8"], "capacity": 0, "string_capacity": 0, "nested_type_name": ""},
}

_lock = threading.Lock()
_descriptions: dict[type, dict[str, Any]] = {}
_individual: dict[type, tuple[str, list[dict[str, Any]], list[type]]] = {}
_hashes: dict[type, str] = {}


def _ros_name(cls: type) -> str:
    name = getattr(cls, "__idl_typename__", None)
    if not isinstance(name, str):
        raise TypeError(f"expected an IdlStruct class, got {cls!r}")
    try:
        return ros_type_of_dds(name.replace(".", "::"))
    except ValueError:
        raise TypeError(f"{cls.__name__}: DDS type name {name!r} is not a ROS 2 one "
                        "(pkg::msg::dds_::Name_)") from None


def _element(tp: Any, where: str) -> tuple[int, int, str, type | None]:
    """(type id, string capacity, nested type name, nested class) of a non-collection type."""
    while isinstance(tp, _t.typedef):
        tp = tp.subtype
    if tp in _ANNOTATED_NAMES:
        return _SCALAR_IDS[_ANNOTATED_NAMES[tp]], 0, "", None
    if tp in _PLAIN_NAMES:
        return _SCALAR_IDS[_PLAIN_NAMES[tp]], 0, "", None
    if tp is str:
        return _STRING, 0, "", None
    if isinstance(tp, _t.bounded_str):
        return _BOUNDED_STRING, int(tp.max_length), "", None
    if isinstance(tp, (_t.array, _t.sequence)):
        raise TypeError(f"{where}: a collection of collections has no ROS 2 .msg form")
    if isinstance(tp, type) and issubclass(tp, IdlStruct):
        return _NESTED, 0, _ros_name(tp), tp
    if isinstance(tp, type) and issubclass(tp, (IdlUnion, IdlEnum, IdlBitmask)):
        raise TypeError(f"{where}: {tp.__name__} (a union, enum or bitmask) has no ROS 2 .msg form")
    if type(tp).__name__ == "WrapOpt":
        raise TypeError(f"{where}: optional members have no ROS 2 .msg form")
    raise TypeError(f"{where}: {tp!r} has no ROS 2 field type")


def _field_type(tp: Any, where: str) -> tuple[dict[str, Any], type | None]:
    while isinstance(tp, _t.typedef):
        tp = tp.subtype
    capacity, offset = 0, 0
    if isinstance(tp, _t.array):
        capacity, offset, tp = int(tp.length), _ARRAY_OFFSET, tp.subtype
    elif isinstance(tp, _t.sequence):
        if tp.max_length:
            capacity, offset = int(tp.max_length), _BOUNDED_SEQUENCE_OFFSET
        else:
            offset = _UNBOUNDED_SEQUENCE_OFFSET
        tp = tp.subtype
    type_id, string_capacity, nested, nested_cls = _element(tp, where)
    return ({"type_id": type_id + offset, "capacity": capacity,
             "string_capacity": string_capacity, "nested_type_name": nested}, nested_cls)


def _describe_individual(cls: type) -> tuple[str, list[dict[str, Any]], list[type]]:
    cached = _individual.get(cls)
    if cached is not None:
        return cached
    if not (isinstance(cls, type) and issubclass(cls, IdlStruct)):
        raise TypeError(f"expected an IdlStruct class, got {cls!r}")
    name = _ros_name(cls)
    try:
        # the members as cyclonedds puts them on the wire: in order, forward references resolved
        hints = get_extended_type_hints(cls)
    except Exception as exc:
        raise TypeError(f"{name}: cannot resolve the field annotations: {exc}") from exc
    fields: list[dict[str, Any]] = []
    nested: list[type] = []
    for fname, ftp in hints.items():
        ftype, ncls = _field_type(ftp, f"{name}.{fname}")
        fields.append({"name": fname, "type": ftype})
        if ncls is not None:
            nested.append(ncls)
    if not fields:
        fields.append(json.loads(json.dumps(_EMPTY_MEMBER)))
    result = (name, fields, nested)
    _individual[cls] = result
    return result


def type_description(msg_type: type) -> dict[str, Any]:
    """The REP-2011 type description of ``msg_type`` in the form that is hashed.

    ``{"type_description": {"type_name", "fields"}, "referenced_type_descriptions": [...]}``
    with every nested type (recursively) in ``referenced_type_descriptions``, sorted by name,
    as ``rosidl_generator_type_description`` makes it, without the ``default_value`` of each
    field (the hash does not cover defaults). Raises :class:`TypeError` for a class that is not
    an IdlStruct with a ROS 2 type name or has a member with no ROS 2 field type, and
    :class:`ValueError` when two different classes describe one ROS type differently.
    The returned dict is a fresh copy; results are cached per class.
    """
    with _lock:
        cached = _descriptions.get(msg_type)
        if cached is None:
            cached = _build(msg_type)
            _descriptions[msg_type] = cached
    return json.loads(json.dumps(cached))


def _build(msg_type: type) -> dict[str, Any]:
    top_name, top_fields, pending = _describe_individual(msg_type)
    seen: dict[str, tuple[type, list[dict[str, Any]]]] = {top_name: (msg_type, top_fields)}
    pending = list(pending)
    while pending:
        cls = pending.pop()
        name, fields, nested = _describe_individual(cls)
        if name in seen:
            other_cls, other_fields = seen[name]
            if other_fields != fields:
                raise ValueError(f"{name} is described differently by {other_cls.__qualname__} "
                                 f"and {cls.__qualname__}")
            continue
        seen[name] = (cls, fields)
        pending.extend(nested)
    return {
        "type_description": {"type_name": top_name, "fields": top_fields},
        "referenced_type_descriptions": [
            {"type_name": n, "fields": seen[n][1]} for n in sorted(seen) if n != top_name
        ],
    }


def type_description_json(msg_type: type) -> str:
    """The exact text that is hashed: :func:`type_description` as rosidl serialises it
    (``json.dumps`` with ``", "`` / ``": "`` separators, keys in order, ASCII)."""
    return json.dumps(type_description(msg_type), ensure_ascii=True, allow_nan=False,
                      indent=None, separators=(", ", ": "), sort_keys=False)


def type_hash(msg_type: type) -> str:
    """The ROS 2 type hash of ``msg_type``: ``"RIHS01_"`` and the SHA-256 (64 hex digits) of
    :func:`type_description_json`, equal to what rosidl computes from the ``.msg`` the class
    follows. Cached per class; raises as :func:`type_description`."""
    with _lock:
        cached = _hashes.get(msg_type)
    if cached is not None:
        return cached
    digest = hashlib.sha256(type_description_json(msg_type).encode("utf-8")).hexdigest()
    result = RIHS01_PREFIX + digest
    with _lock:
        _hashes[msg_type] = result
    return result
