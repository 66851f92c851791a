"""ROS 2 topics over DDS with ``cyclonedds``: a participant, publishers and subscriptions.

:class:`Ros2Participant` is one DDS domain participant (``connect``/``close``, a context
manager; nothing opens at construction). The domain is ``domain_id`` if given, else the
``ROS_DOMAIN_ID`` environment variable, else 0 (:func:`domain_id`), as in ROS 2. The
network setup (interfaces, multicast, peers) is Cyclone DDS's own and comes from the
standard ``CYCLONEDDS_URI`` environment variable; :func:`loopback_config` writes one that
keeps all traffic on ``lo`` with multicast off and the peers listed (for tests).

Topic names are ROS 2 names (``/cmd_vel``); they go on the wire as ``rt/cmd_vel`` with the
ROS 2 type names and QoS of :mod:`gazesel.ros2.qos`. A subscription hands every valid sample
to its callback (on a Cyclone DDS thread); a sample that does not decode is counted in
``rejected`` and never delivered.

Every participant is also a set of ROS 2 nodes, as the ``rmw`` layers make them
(:mod:`gazesel.ros2.graph`): its user data is ``enclave=/;``, it publishes one
``rmw_dds_common/msg/ParticipantEntitiesInfo`` on ``ros_discovery_info`` (reliable,
transient-local, keep-last 1) listing its nodes with the GIDs (DDS GUIDs) of each node's
readers and writers, and it publishes it again whenever a node or an endpoint comes or goes.
:meth:`Ros2Participant.node` makes a node (:class:`Ros2Node`) whose ``publisher()`` and
``subscribe()`` endpoints belong to it; the participant's own ``publisher()`` and
``subscribe()`` belong to its default node (``node_name`` in ``node_namespace``, made at the
first use). Closing the participant deletes its DDS participant, which unregisters and
disposes its ``ros_discovery_info`` sample, so its nodes leave the graph. Every reader's and
writer's user data is ``typehash=RIHS01_<sha256>;``, the type's REP-2011 hash
(:func:`gazesel.ros2.typehash.type_hash`), as ROS 2 Iron and later write it.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .names import check_namespace, check_node_name, dds_topic, node_fqn
from .qos import DEFAULT, QosProfile

__all__ = ["Ros2Participant", "Ros2Node", "Ros2Publisher", "Ros2Subscription", "domain_id", "loopback_config",
           "require_cyclonedds", "MAX_DOMAIN_ID", "DEFAULT_NODE_NAME"]

DEFAULT_NODE_NAME = "gazesel"
"""The name of a participant's default node (in ``/``) unless ``node_name`` says otherwise."""

MAX_DOMAIN_ID = 232
"""The largest domain id Cyclone DDS can map to UDP ports (ROS 2 recommends 0-101)."""


def require_cyclonedds() -> None:
    """Raise ``ImportError`` naming the extra when ``cyclonedds`` is not installed."""
    try:
        import cyclonedds.domain  # noqa: F401  imported only to check that the ros2 extra is installed
    except ImportError as exc:
        raise ImportError("ROS 2 support needs the 'ros2' extra (cyclonedds): pip install 'gazesel[ros2]'") from exc


def domain_id(override: Any = None, environ: Mapping[str, str] | None = None) -> int:
    """The DDS domain: *override* (e.g. ``--ros-domain``) or ``ROS_DOMAIN_ID`` or 0."""
    env = os.environ if environ is None else environ
    if override is not None:
        value, name = override, "ros_domain"
    else:
        text = env.get("ROS_DOMAIN_ID", "").strip()
        if not text:
            return 0
        value, name = text, "ROS_DOMAIN_ID"
    try:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError
        out = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected an integer domain id in [0, {MAX_DOMAIN_ID}], got {value!r}") from None
    if not 0 <= out <= MAX_DOMAIN_ID:
        raise ValueError(f"{name}: expected an integer domain id in [0, {MAX_DOMAIN_ID}], got {out}")
    return out


def loopback_config(peers: Sequence[str] = ("localhost",), max_participants: int = 40) -> str:
    """A ``CYCLONEDDS_URI`` value: interface ``lo`` only, no multicast, unicast discovery of *peers*.

    Each participant on a host takes the next participant index (``auto``), and
    discovery probes the unicast ports of indices up to ``max_participants`` on every peer.
    """
    peer_xml = "".join(f'<Peer address="{p}"/>' for p in peers)
    return (
        '<CycloneDDS><Domain Id="any">'
        '<General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
        '<AllowMulticast>false</AllowMulticast></General>'
        f'<Discovery><ParticipantIndex>auto</ParticipantIndex>'
        f'<MaxAutoParticipantIndex>{int(max_participants)}</MaxAutoParticipantIndex>'
        f'<Peers>{peer_xml}</Peers></Discovery>'
        '</Domain></CycloneDDS>'
    )


class Ros2Publisher:
    """Writes messages of one type on one ROS 2 topic (made by :meth:`Ros2Participant.publisher`)."""

    def __init__(self, writer: Any, topic: str, msg_type: type, qos: QosProfile) -> None:
        self._writer = writer
        self._owner: Any = None
        self.topic = topic
        self.msg_type = msg_type
        self.qos = qos
        self.gid: bytes = b""
        """The writer's GID (its 16-byte DDS GUID), as ``ros_discovery_info`` lists it."""
        self.node: str = ""
        """The fully qualified name of the node this publisher belongs to."""

    def publish(self, msg: Any) -> None:
        """Write one message (of this publisher's type); raises ``ConnectionError`` once closed."""
        w = self._writer
        if w is None:
            raise ConnectionError(f"publisher of {self.topic}: closed")
        if not isinstance(msg, self.msg_type):
            raise TypeError(f"publisher of {self.topic}: expected a {self.msg_type.__name__}, got {type(msg).__name__}")
        w.write(msg)

    def matched(self) -> int:
        """How many subscriptions (readers) this publisher currently reaches."""
        w = self._writer
        return 0 if w is None else len(w.get_matched_subscriptions())

    def wait_for_acks(self, timeout: float) -> bool:
        """Wait up to *timeout* s until reliable readers acknowledged everything written."""
        w = self._writer
        if w is None:
            return False
        try:
            return bool(w.wait_for_acks(int(timeout * 1e9)))
        except Exception:
            return False

    def close(self) -> None:
        """Delete this publisher's DDS writer now (its topic goes when nothing else uses it); idempotent."""
        owner, self._owner = self._owner, None
        if owner is not None and self._writer is not None:
            owner._remove_publisher(self)
        self._writer = None

    def _close(self) -> None:
        self._writer = None


class Ros2Subscription:
    """Delivers each message received on one ROS 2 topic to a callback."""

    def __init__(self, topic: str, msg_type: type, qos: QosProfile, callback: Callable[[Any], None],
                 on_error: Callable[[str], None] | None = None) -> None:
        self.topic = topic
        self.msg_type = msg_type
        self.qos = qos
        self._callback = callback
        self._on_error = on_error
        self._reader: Any = None
        self._owner: Any = None
        self._lock = threading.Lock()
        self.gid: bytes = b""
        """The reader's GID (its 16-byte DDS GUID), as ``ros_discovery_info`` lists it."""
        self.node: str = ""
        """The fully qualified name of the node this subscription belongs to."""
        self.received = 0
        self.rejected = 0
        self.last_error: str | None = None

    _MAX_DRAIN = 10000  # samples taken per wake-up at most (a bound, not a limit met in practice)

    def _reject(self, exc: BaseException) -> None:
        self.rejected += 1
        self.last_error = f"{self.topic}: {type(exc).__name__}: {exc}"[:300]
        if self._on_error is not None:
            with contextlib.suppress(Exception):  # a failing error handler must not stop the reader
                self._on_error(self.last_error)

    def _on_data(self, reader: Any) -> None:
        from cyclonedds.core import DDSException

        with self._lock:  # one drain at a time; Cyclone DDS may call from more than one thread
            for _ in range(self._MAX_DRAIN):
                try:
                    samples = reader.take(1)
                except DDSException:
                    return  # the reader is gone (closing): nothing more to take
                except Exception as exc:  # a sample that does not decode: taken, dropped, counted
                    self._reject(exc)
                    continue
                if not samples:
                    return
                s = samples[0]
                if not isinstance(s, self.msg_type):
                    continue  # an invalid sample (a dispose or unregister notice)
                self.received += 1
                try:
                    self._callback(s)
                except Exception as exc:
                    self._reject(exc)

    def matched(self) -> int:
        """How many publishers (writers) this subscription currently hears."""
        r = self._reader
        return 0 if r is None else len(r.get_matched_publications())

    def close(self) -> None:
        """Delete this subscription's DDS reader now (no callback after it returns); idempotent."""
        owner, self._owner = self._owner, None
        if owner is not None and self._reader is not None:
            owner._remove_subscription(self)
        self._reader = None

    def _close(self) -> None:
        self._reader = None


class Ros2Node:
    """A ROS 2 node of a :class:`Ros2Participant` (made by :meth:`Ros2Participant.node`).

    Its :meth:`publisher` and :meth:`subscribe` endpoints belong to it in the ROS 2 graph
    (``ros_discovery_info``); :meth:`close` deletes them and takes the node out of the graph.
    """

    def __init__(self, participant: Ros2Participant, name: str, namespace: str) -> None:
        self.participant = participant
        self.name = name
        self.namespace = namespace
        self.fqn = node_fqn(namespace, name)
        self._open = True

    @property
    def is_open(self) -> bool:
        """True until :meth:`close` (or the participant's close)."""
        return self._open and self.participant.is_open

    def publisher(self, topic: str, msg_type: type, qos: QosProfile = DEFAULT) -> Ros2Publisher:
        """A publisher of *msg_type* on the ROS 2 *topic* with *qos*, belonging to this node."""
        return self.participant._publisher(self, topic, msg_type, qos)

    def subscribe(self, topic: str, msg_type: type, callback: Callable[[Any], None],
                  qos: QosProfile = DEFAULT, on_error: Callable[[str], None] | None = None) -> Ros2Subscription:
        """As :meth:`Ros2Participant.subscribe`, the subscription belonging to this node."""
        return self.participant._subscribe(self, topic, msg_type, callback, qos, on_error)

    def close(self) -> None:
        """Delete this node's publishers and subscriptions and take it out of the graph; idempotent."""
        if self._open:
            self._open = False
            self.participant._remove_node(self)

    def __repr__(self) -> str:
        return f"Ros2Node({self.fqn!r}, {'open' if self.is_open else 'closed'})"


class Ros2Participant:
    """One DDS domain participant speaking ROS 2 (see the module docstring).

    ``node_name`` in ``node_namespace`` names the default node, to which the participant's
    own :meth:`publisher` and :meth:`subscribe` endpoints belong; ``enclave`` is the
    security enclave written in the participant's user data (``/``, as ROS 2 without SROS 2).
    """

    def __init__(self, domain: Any = None, *, node_name: str = DEFAULT_NODE_NAME, node_namespace: str = "/",
                 enclave: str = "/") -> None:
        from .graph import participant_user_data

        self.domain = domain_id(domain)
        self.node_name = check_node_name(node_name, "node_name")
        self.node_namespace = check_namespace(node_namespace, "node_namespace")
        self.enclave = enclave
        self._user_data = participant_user_data(enclave)
        self._dp: Any = None
        self._topics: dict[str, Any] = {}
        self._publishers: list[Ros2Publisher] = []
        self._subscriptions: list[Ros2Subscription] = []
        self._nodes: dict[str, Ros2Node] = {}
        self._default_node: Ros2Node | None = None
        self._graph: Any = None
        self._info_writer: Any = None
        self._info_topic: Any = None
        self._lock = threading.RLock()  # the entities and the graph
        self._keep: list[Any] = []
        self.graph_updates = 0
        """How many ``ros_discovery_info`` samples this participant wrote."""

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._dp is not None

    @property
    def gid(self) -> bytes:
        """The participant's GID (its 16-byte DDS GUID); ``b""`` when closed."""
        g = self._graph
        return b"" if g is None else bytes(g.gid)

    def open(self) -> None:
        """Create the DDS participant and its ``ros_discovery_info`` writer; idempotent.

        Raises ``ConnectionError`` when Cyclone DDS refuses."""
        with self._lock:
            if self._dp is not None:
                return
            require_cyclonedds()
            from cyclonedds.core import DDSException, Policy, Qos
            from cyclonedds.domain import DomainParticipant
            from cyclonedds.pub import DataWriter
            from cyclonedds.topic import Topic

            from .graph import DISCOVERY_QOS, DISCOVERY_TOPIC, NodeGraph, ParticipantEntitiesInfo, gid_bytes

            try:
                dp = DomainParticipant(self.domain, qos=Qos(Policy.Userdata(self._user_data)))
            except DDSException as exc:
                raise ConnectionError(f"DDS participant on domain {self.domain}: {exc} "
                                      "(check CYCLONEDDS_URI)") from None
            try:
                graph = NodeGraph(gid_bytes(dp.guid))
                self._info_topic = Topic(dp, DISCOVERY_TOPIC, ParticipantEntitiesInfo, qos=DISCOVERY_QOS.to_dds())
                self._info_writer = DataWriter(dp, self._info_topic,
                                               qos=_endpoint_qos(DISCOVERY_QOS, ParticipantEntitiesInfo))
            except Exception:
                self._info_writer = self._info_topic = None
                with contextlib.suppress(Exception):
                    dp.__del__()
                raise
            self._dp, self._graph = dp, graph
            self._publish_graph()

    def _require(self) -> Any:
        if self._dp is None:
            raise ConnectionError("Ros2Participant: not open; call open() first")
        return self._dp

    def _publish_graph(self) -> None:
        w, g = self._info_writer, self._graph
        if w is not None and g is not None:
            w.write(g.message())
            self.graph_updates += 1

    def _topic(self, topic: str, msg_type: type, qos: QosProfile) -> Any:
        from cyclonedds.topic import Topic

        name = dds_topic(topic)
        t = self._topics.get(name)
        if t is None:
            t = self._topics[name] = Topic(self._require(), name, msg_type, qos=qos.to_dds())
        elif t.data_type is not msg_type:
            raise ValueError(f"topic {topic}: already used with {t.data_type.__name__}, not {msg_type.__name__}")
        return t

    # -- nodes --------------------------------------------------------------------------------
    def node(self, name: str, namespace: str = "/") -> Ros2Node:
        """A new ROS 2 node *name* in *namespace* on this (open) participant, announced at once.

        ``ValueError`` for a bad name or one this participant holds already."""
        with self._lock:
            self._require()
            fqn = self._graph.add_node(name, namespace)
            node = self._nodes[fqn] = Ros2Node(self, name, check_namespace(namespace, "namespace"))
            self._publish_graph()
            return node

    def nodes(self) -> list[Ros2Node]:
        """The open nodes of this participant, in the order they were made."""
        with self._lock:
            return list(self._nodes.values())

    @property
    def default_node(self) -> Ros2Node:
        """The default node (``node_name`` in ``node_namespace``), made at the first use."""
        with self._lock:
            n = self._default_node
            if n is None or not n.is_open:
                n = self._default_node = self.node(self.node_name, self.node_namespace)
            return n

    def _remove_node(self, node: Ros2Node) -> None:
        with self._lock:
            if self._nodes.get(node.fqn) is not node:
                return
            pubs = [p for p in self._publishers if p.node == node.fqn]
            subs = [s for s in self._subscriptions if s.node == node.fqn]
        for p in pubs:
            p.close()
        for s in subs:
            s.close()
        with self._lock:
            if self._nodes.get(node.fqn) is node:
                del self._nodes[node.fqn]
                if self._graph is not None:
                    self._graph.remove_node(node.fqn)
                    self._publish_graph()

    # -- endpoints ----------------------------------------------------------------------------
    def publisher(self, topic: str, msg_type: type, qos: QosProfile = DEFAULT) -> Ros2Publisher:
        """A publisher of *msg_type* on the ROS 2 *topic* with *qos*, belonging to the default node."""
        return self._publisher(self.default_node, topic, msg_type, qos)

    def _publisher(self, node: Ros2Node, topic: str, msg_type: type, qos: QosProfile) -> Ros2Publisher:
        from cyclonedds.pub import DataWriter

        from .graph import gid_bytes

        with self._lock:
            self._check_node(node)
            t = self._topic(topic, msg_type, qos)
            writer = DataWriter(self._require(), t, qos=_endpoint_qos(qos, msg_type))
            pub = Ros2Publisher(writer, topic, msg_type, qos)
            pub._owner = self
            pub.gid = gid_bytes(writer.guid)
            pub.node = node.fqn
            self._publishers.append(pub)
            self._graph.add_writer(node.fqn, pub.gid)
            self._publish_graph()
            return pub

    def _check_node(self, node: Ros2Node) -> None:
        self._require()
        if self._nodes.get(node.fqn) is not node:
            raise ConnectionError(f"node {node.fqn}: closed")

    def _drop_topic(self, topic: str) -> None:
        if not any(p.topic == topic for p in self._publishers) and \
                not any(s.topic == topic for s in self._subscriptions):
            t = self._topics.pop(dds_topic(topic), None)
            if t is not None:
                with contextlib.suppress(Exception):
                    t.__del__()

    def _remove_publisher(self, pub: Ros2Publisher) -> None:
        with self._lock:
            if pub in self._publishers:
                self._publishers.remove(pub)
            writer = pub._writer
            with contextlib.suppress(Exception):
                writer.__del__()  # dds_delete of the writer, now
            self._drop_topic(pub.topic)
            if self._graph is not None and self._graph.remove_endpoint(pub.gid):
                self._publish_graph()

    def subscribe(self, topic: str, msg_type: type, callback: Callable[[Any], None],
                  qos: QosProfile = DEFAULT, on_error: Callable[[str], None] | None = None) -> Ros2Subscription:
        """Call ``callback(msg)`` for every *msg_type* received on *topic* (from a DDS thread).

        The subscription belongs to the default node. A sample that does not decode, or
        whose callback raises, is counted in ``rejected`` and reported to
        ``on_error(message)`` if given.
        """
        return self._subscribe(self.default_node, topic, msg_type, callback, qos, on_error)

    def _subscribe(self, node: Ros2Node, topic: str, msg_type: type, callback: Callable[[Any], None],
                   qos: QosProfile, on_error: Callable[[str], None] | None) -> Ros2Subscription:
        from cyclonedds.core import Listener
        from cyclonedds.sub import DataReader

        from .graph import gid_bytes

        with self._lock:
            self._check_node(node)
            t = self._topic(topic, msg_type, qos)
            sub = Ros2Subscription(topic, msg_type, qos, callback, on_error)
            listener = Listener(on_data_available=sub._on_data)
            sub._reader = DataReader(self._require(), t, qos=_endpoint_qos(qos, msg_type), listener=listener)
            sub._owner = self
            sub.gid = gid_bytes(sub._reader.guid)
            sub.node = node.fqn
            self._keep.append(listener)
            self._subscriptions.append(sub)
            self._graph.add_reader(node.fqn, sub.gid)
            self._publish_graph()
        sub._on_data(sub._reader)  # anything that arrived (transient-local) before the listener
        return sub

    def _remove_subscription(self, sub: Ros2Subscription) -> None:
        with self._lock:
            if sub in self._subscriptions:
                self._subscriptions.remove(sub)
            reader = sub._reader
        # dds_delete of the reader, now: it waits for a running callback, so not under the lock
        # (a callback may make a publisher)
        with contextlib.suppress(Exception):
            reader.__del__()
        with self._lock:
            self._drop_topic(sub.topic)
            if self._graph is not None and self._graph.remove_endpoint(sub.gid):
                self._publish_graph()

    def close(self) -> None:
        """Take the nodes out of the graph and delete the participant and everything made from it
        (its ``ros_discovery_info`` sample is unregistered and disposed); idempotent."""
        with self._lock:
            dp = self._dp
            if dp is None:
                return
            for fqn in list(self._nodes):
                self._graph.remove_node(fqn)
            if self._nodes:
                with contextlib.suppress(Exception):  # the last word before the participant goes
                    self._publish_graph()
            for n in self._nodes.values():
                n._open = False
            for p in self._publishers:
                p._close()
            for s in self._subscriptions:
                s._close()
            self._publishers.clear()
            self._subscriptions.clear()
            self._nodes.clear()
            self._default_node = None
            self._topics.clear()
            keep, self._keep = self._keep, []  # the listeners live until their readers are gone
            self._dp = self._graph = self._info_writer = self._info_topic = None
        with contextlib.suppress(Exception):  # not under the lock: deleting readers waits for their callbacks
            dp.__del__()  # deletes the participant and its readers, writers and topics now
        keep.clear()

    def __enter__(self) -> Ros2Participant:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _endpoint_qos(qos: QosProfile, msg_type: type) -> Any:
    """The DDS QoS of a reader or writer: *qos*, with the user data ``typehash=<type_hash(msg_type)>;``
    as the rmw layers write it (a type with no ROS 2 type description raises ``TypeError``)."""
    from cyclonedds.core import Policy, Qos

    from .graph import endpoint_user_data
    from .typehash import type_hash

    return Qos(Policy.Userdata(endpoint_user_data(type_hash(msg_type))), base=qos.to_dds())
