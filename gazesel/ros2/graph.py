"""The ROS 2 node graph on the wire: ``ros_discovery_info`` and the bookkeeping behind it.

ROS 2's ``rmw`` layers (``rmw_cyclonedds``, ``rmw_fastrtps``) tell each other which ROS nodes a
DDS participant holds, and which of its readers and writers belong to which node, by
publishing one ``rmw_dds_common/msg/ParticipantEntitiesInfo`` per participant on the DDS topic
``ros_discovery_info`` (no ``rt/`` prefix; reliable, transient-local, keep-last 1,
:data:`DISCOVERY_QOS`). ``ros2 node list``, rclpy's ``get_node_names_and_namespaces`` and
the node of every endpoint in ``get_publishers_info_by_topic`` come from it; an endpoint that
no such sample names belongs to ``_CREATED_BY_BARE_DDS_APP_``.

* :class:`Gid`, :class:`NodeEntitiesInfo`, :class:`ParticipantEntitiesInfo` - the messages of
  ``rmw_dds_common`` 3.x (ROS 2 Jazzy): ``Gid`` is ``char[16] data`` (``uint8[16]`` on the wire),
  ``NodeEntitiesInfo`` is ``string<=256 node_namespace``, ``string<=256 node_name``,
  ``Gid[] reader_gid_seq``, ``Gid[] writer_gid_seq``, and ``ParticipantEntitiesInfo`` is
  ``Gid gid``, ``NodeEntitiesInfo[] node_entities_info_seq``;
* :func:`gid_bytes` - an entity's GID as the rmw layers make it: the 16 bytes of its DDS GUID
  (the 12-byte GUID prefix, then the 4-byte entity id);
* :func:`participant_user_data`, :func:`endpoint_user_data` - the ``key=value;`` user data the
  rmw layers put on a participant (``enclave=/;``) and on an endpoint (``typehash=RIHS01_...;``);
* :class:`NodeGraph` - which nodes a participant holds and which readers and writers each
  node owns; :meth:`NodeGraph.message` is the sample to publish after every change.

gazesel only writes ``ros_discovery_info``; it never reads it.
"""

# no "from __future__ import annotations": cyclonedds reads the IDL annotations at run time

import threading
import uuid
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

try:
    import cyclonedds.idl.types as _t
    from cyclonedds.idl import IdlStruct
except ImportError as exc:  # pragma: no cover - exercised where the extra is missing
    raise ImportError("gazesel.ros2 needs cyclonedds: pip install 'gazesel[ros2]'") from exc

from .names import check_namespace, check_node_name, dds_type, node_fqn
from .qos import QosProfile

__all__ = [
    "DISCOVERY_TOPIC",
    "DISCOVERY_QOS",
    "GID_SIZE",
    "Gid",
    "NodeEntitiesInfo",
    "ParticipantEntitiesInfo",
    "NodeGraph",
    "gid_bytes",
    "participant_user_data",
    "endpoint_user_data",
]

DISCOVERY_TOPIC = "ros_discovery_info"
"""The DDS topic of the node graph (as the rmw layers name it: no ``rt/`` prefix)."""

DISCOVERY_QOS = QosProfile("reliable", "transient_local", 1)
"""The QoS of ``ros_discovery_info`` in the rmw layers: reliable, transient-local, keep-last 1."""

GID_SIZE = 16
"""Bytes of a GID in ROS 2 Jazzy (``RMW_GID_STORAGE_SIZE``): a DDS GUID."""

if TYPE_CHECKING:  # what the IDL annotations hold, for a type checker (cyclonedds reads them at run time)
    _Gid16 = list[int]
    _seq = list
    _str256 = str
else:
    _Gid16 = _t.array[_t.uint8, GID_SIZE]
    _seq = _t.sequence
    _str256 = _t.bounded_str[256]


def _zero_gid() -> list[int]:
    return [0] * GID_SIZE


@dataclass
class Gid(IdlStruct, typename=dds_type("rmw_dds_common/msg/Gid")):
    """The ROS 2 message ``rmw_dds_common/msg/Gid`` (Jazzy: ``char[16] data``)."""
    data: _Gid16 = field(default_factory=_zero_gid)


@dataclass
class NodeEntitiesInfo(IdlStruct, typename=dds_type("rmw_dds_common/msg/NodeEntitiesInfo")):
    """The ROS 2 message ``rmw_dds_common/msg/NodeEntitiesInfo``: one node and its endpoints' GIDs."""
    node_namespace: _str256 = ""
    node_name: _str256 = ""
    reader_gid_seq: _seq[Gid] = field(default_factory=list)
    writer_gid_seq: _seq[Gid] = field(default_factory=list)


@dataclass
class ParticipantEntitiesInfo(IdlStruct, typename=dds_type("rmw_dds_common/msg/ParticipantEntitiesInfo")):
    """The ROS 2 message ``rmw_dds_common/msg/ParticipantEntitiesInfo``: a participant's nodes."""
    gid: Gid = field(default_factory=Gid)
    node_entities_info_seq: _seq[NodeEntitiesInfo] = field(default_factory=list)


def gid_bytes(guid: Any) -> bytes:
    """The 16-byte GID of a DDS entity from its GUID (a ``uuid.UUID``, as ``cyclonedds``'
    ``entity.guid`` gives it, or 16 bytes): GUID prefix then entity id, as the rmw layers copy it."""
    raw = guid.bytes if isinstance(guid, uuid.UUID) else bytes(guid)
    if len(raw) != GID_SIZE:
        raise ValueError(f"guid: expected {GID_SIZE} bytes, got {len(raw)}")
    return raw


def _kv(key: str, value: str) -> bytes:
    if not value or any(c in value for c in ";=") or not value.isprintable():
        raise ValueError(f"{key}: expected a printable value without ';' or '=', got {value!r}"[:200])
    return f"{key}={value};".encode()


def participant_user_data(enclave: str = "/") -> bytes:
    """A participant's user data as the rmw layers write it: ``enclave=/;``."""
    return _kv("enclave", check_namespace(enclave, "enclave"))


def endpoint_user_data(type_hash: str) -> bytes:
    """An endpoint's user data as the rmw layers write it: ``typehash=RIHS01_<64 hex>;``."""
    if not isinstance(type_hash, str):
        raise TypeError(f"type_hash: expected a string, got {type(type_hash).__name__}")
    return _kv("typehash", type_hash)


class _Node:
    __slots__ = ("namespace", "name", "readers", "writers")

    def __init__(self, namespace: str, name: str) -> None:
        self.namespace = namespace
        self.name = name
        self.readers: list[bytes] = []
        self.writers: list[bytes] = []


class NodeGraph:
    """The nodes of one participant (GID *participant_gid*) and each node's readers and writers.

    Nodes are keyed by their fully qualified name (``/ns/name``); a participant holds a
    name once. Thread-safe. :meth:`message` is the ``ParticipantEntitiesInfo`` of the
    current state, nodes in the order they were added.
    """

    def __init__(self, participant_gid: bytes) -> None:
        self.gid = gid_bytes(participant_gid)
        self._nodes: dict[str, _Node] = {}
        self._owner: dict[bytes, str] = {}
        self._lock = threading.Lock()

    def add_node(self, name: str, namespace: str = "/") -> str:
        """Add node *name* in *namespace*; returns its fully qualified name.

        ``ValueError`` for a bad name or one this participant holds already."""
        name = check_node_name(name)
        namespace = check_namespace(namespace, "namespace")
        if len(namespace) > 256:
            raise ValueError(f"namespace: at most 256 characters (string<=256 in NodeEntitiesInfo), "
                             f"got {len(namespace)}")
        fqn = node_fqn(namespace, name)
        with self._lock:
            if fqn in self._nodes:
                raise ValueError(f"node {fqn}: this participant holds a node of that name already")
            self._nodes[fqn] = _Node(namespace, name)
        return fqn

    def remove_node(self, fqn: str) -> None:
        """Remove a node and its endpoints (nothing for a node not held)."""
        with self._lock:
            node = self._nodes.pop(fqn, None)
            if node is not None:
                for g in node.readers + node.writers:
                    self._owner.pop(g, None)

    def _add(self, fqn: str, gid: Any, kind: str) -> None:
        g = gid_bytes(gid)
        with self._lock:
            node = self._nodes.get(fqn)
            if node is None:
                raise KeyError(f"node {fqn}: not in this participant's graph")
            if g in self._owner:
                raise ValueError(f"gid {g.hex()}: already owned by {self._owner[g]}")
            (node.readers if kind == "r" else node.writers).append(g)
            self._owner[g] = fqn

    def add_reader(self, fqn: str, gid: Any) -> None:
        """Attribute the reader *gid* to node *fqn*."""
        self._add(fqn, gid, "r")

    def add_writer(self, fqn: str, gid: Any) -> None:
        """Attribute the writer *gid* to node *fqn*."""
        self._add(fqn, gid, "w")

    def remove_endpoint(self, gid: Any) -> bool:
        """Forget the reader or writer *gid*; True if it was attributed to a node."""
        g = gid_bytes(gid)
        with self._lock:
            fqn = self._owner.pop(g, None)
            node = self._nodes.get(fqn) if fqn is not None else None
            if node is None:
                return False
            for seq in (node.readers, node.writers):
                if g in seq:
                    seq.remove(g)
            return True

    def nodes(self) -> list[tuple[str, str]]:
        """``(namespace, name)`` of every node, in the order they were added."""
        with self._lock:
            return [(n.namespace, n.name) for n in self._nodes.values()]

    def endpoints(self, fqn: str) -> tuple[list[bytes], list[bytes]]:
        """``(reader GIDs, writer GIDs)`` of node *fqn* (``KeyError`` for a node not held)."""
        with self._lock:
            node = self._nodes[fqn]
            return list(node.readers), list(node.writers)

    def message(self) -> ParticipantEntitiesInfo:
        """The ``ParticipantEntitiesInfo`` of the current state."""
        with self._lock:
            nodes = [NodeEntitiesInfo(n.namespace, n.name, [Gid(list(g)) for g in n.readers],
                                      [Gid(list(g)) for g in n.writers]) for n in self._nodes.values()]
        return ParticipantEntitiesInfo(Gid(list(self.gid)), nodes)
