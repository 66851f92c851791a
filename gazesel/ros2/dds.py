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
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .names import dds_topic
from .qos import DEFAULT, QosProfile

__all__ = ["Ros2Participant", "Ros2Publisher", "Ros2Subscription", "domain_id", "loopback_config",
           "require_cyclonedds", "MAX_DOMAIN_ID"]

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
        self._lock = threading.Lock()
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

    def _close(self) -> None:
        self._reader = None


class Ros2Participant:
    """One DDS domain participant speaking ROS 2 (see the module docstring)."""

    def __init__(self, domain: Any = None) -> None:
        self.domain = domain_id(domain)
        self._dp: Any = None
        self._topics: dict[str, Any] = {}
        self._publishers: list[Ros2Publisher] = []
        self._subscriptions: list[Ros2Subscription] = []
        self._keep: list[Any] = []

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._dp is not None

    def open(self) -> None:
        """Create the DDS participant; idempotent. Raises ``ConnectionError`` when Cyclone DDS refuses."""
        if self._dp is not None:
            return
        require_cyclonedds()
        from cyclonedds.core import DDSException
        from cyclonedds.domain import DomainParticipant

        try:
            self._dp = DomainParticipant(self.domain)
        except DDSException as exc:
            raise ConnectionError(f"DDS participant on domain {self.domain}: {exc} (check CYCLONEDDS_URI)") from None

    def _require(self) -> Any:
        if self._dp is None:
            raise ConnectionError("Ros2Participant: not open; call open() first")
        return self._dp

    def _topic(self, topic: str, msg_type: type, qos: QosProfile) -> Any:
        from cyclonedds.topic import Topic

        name = dds_topic(topic)
        t = self._topics.get(name)
        if t is None:
            t = self._topics[name] = Topic(self._require(), name, msg_type, qos=qos.to_dds())
        elif t.data_type is not msg_type:
            raise ValueError(f"topic {topic}: already used with {t.data_type.__name__}, not {msg_type.__name__}")
        return t

    def publisher(self, topic: str, msg_type: type, qos: QosProfile = DEFAULT) -> Ros2Publisher:
        """A publisher of *msg_type* on the ROS 2 *topic* with *qos*."""
        from cyclonedds.pub import DataWriter

        t = self._topic(topic, msg_type, qos)
        pub = Ros2Publisher(DataWriter(self._require(), t, qos=qos.to_dds()), topic, msg_type, qos)
        pub._owner = self
        self._publishers.append(pub)
        return pub

    def _remove_publisher(self, pub: Ros2Publisher) -> None:
        if pub in self._publishers:
            self._publishers.remove(pub)
        writer = pub._writer
        with contextlib.suppress(Exception):
            writer.__del__()  # dds_delete of the writer, now
        name = dds_topic(pub.topic)
        if not any(p.topic == pub.topic for p in self._publishers) and \
                not any(s.topic == pub.topic for s in self._subscriptions):
            t = self._topics.pop(name, None)
            if t is not None:
                with contextlib.suppress(Exception):
                    t.__del__()

    def subscribe(self, topic: str, msg_type: type, callback: Callable[[Any], None],
                  qos: QosProfile = DEFAULT, on_error: Callable[[str], None] | None = None) -> Ros2Subscription:
        """Call ``callback(msg)`` for every *msg_type* received on *topic* (from a DDS thread).

        A sample that does not decode, or whose callback raises, is counted in ``rejected``
        and reported to ``on_error(message)`` if given.
        """
        from cyclonedds.core import Listener
        from cyclonedds.sub import DataReader

        t = self._topic(topic, msg_type, qos)
        sub = Ros2Subscription(topic, msg_type, qos, callback, on_error)
        listener = Listener(on_data_available=sub._on_data)
        sub._reader = DataReader(self._require(), t, qos=qos.to_dds(), listener=listener)
        self._keep.append(listener)
        self._subscriptions.append(sub)
        sub._on_data(sub._reader)  # anything that arrived (transient-local) before the listener
        return sub

    def close(self) -> None:
        """Delete the participant and everything made from it; idempotent."""
        dp = self._dp
        if dp is None:
            return
        for p in self._publishers:
            p._close()
        for s in self._subscriptions:
            s._close()
        self._publishers.clear()
        self._subscriptions.clear()
        self._topics.clear()
        self._keep.clear()
        self._dp = None
        with contextlib.suppress(Exception):
            dp.__del__()  # deletes the participant and its readers, writers and topics now

    def __enter__(self) -> Ros2Participant:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
