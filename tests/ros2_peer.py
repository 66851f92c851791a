"""A scripted ROS 2 mobile base for the tests, using only ``cyclonedds`` and ``rosbags``.

It imports nothing from gazesel: the message definitions come from rosbags' ROS 2 type
store (std_msgs, geometry_msgs, nav_msgs, tf2_msgs, builtin_interfaces) plus the ``.msg``
text of ``tests/ros2_msgs/hri_msgs`` and ``ros2/gazesel_msgs``, and every sample is
encoded and decoded by rosbags' CDR codec from and to the raw bytes Cyclone DDS carries.
The DDS topic of a ROS type is built here from rosbags' field definitions, so the type
names, field layout and bytes gazesel uses are checked against an independent reading.

As a process (``python tests/ros2_peer.py --log FILE``) it plays a base: it publishes
``nav_msgs/Odometry`` on ``--odom`` at ``--rate`` Hz (integrating the commands it receives,
unicycle, or turning at ``--yaw-rate`` whatever it is told with ``--ignore-commands``) and
logs every ``--cmd-vel`` sample as one JSON line (``t`` arrival and ``src`` source time
stamp, both ``time.time()`` seconds of this host; v, omega; the raw bytes in hex). It
prints ``ready`` on stdout once running and stops on SIGTERM/SIGINT or after ``--duration`` s.

With ``--listen PREFIX`` it plays a ROS 2 tool instead: it discovers every publication whose
DDS topic starts with PREFIX (the built-in publication topic gives the topic and type names and
the writer's QoS, which it logs), subscribes with the writer's reliability and durability, and
logs every sample as raw hex and as rosbags decoded it.

With ``--graph`` it plays the graph side of an rmw layer: it logs every participant,
publication and subscription that DDS discovery reports (GUID, owning participant, topic, type,
user data, QoS) and every ``ros_discovery_info`` sample (``rmw_dds_common/msg/ParticipantEntitiesInfo``
of ROS 2 Jazzy, decoded by rosbags from the raw bytes; invalid samples, a writer's dispose or
unregistration, logged with their instance state). ``--graph-garbage N`` makes it write, once
another participant's ``ros_discovery_info`` endpoint is there, N rounds of hostile samples
(impersonating that participant, a name that is not UTF-8, 2000 nodes: ``_hostile_graph``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
MSG_DIRS = {"hri_msgs": REPO / "tests" / "ros2_msgs" / "hri_msgs" / "msg",
            "gazesel_msgs": REPO / "ros2" / "gazesel_msgs" / "msg"}


def make_typestore(store: str = "ROS2_HUMBLE") -> Any:
    """rosbags' ROS 2 type store with hri_msgs and gazesel_msgs registered from their ``.msg`` text."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(getattr(Stores, store))
    types: dict[str, Any] = {}
    for pkg, folder in MSG_DIRS.items():
        for path in sorted(folder.glob("*.msg")):
            types.update(get_types_from_msg(path.read_text(), f"{pkg}/msg/{path.stem}"))
    ts.register(types)
    return ts


def dds_name(rostype: str) -> str:
    pkg, kind, name = rostype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


_BASE = {"bool": bool, "string": str, "float32": "float32", "float64": "float64", "int8": "int8",
         "uint8": "uint8", "int16": "int16", "uint16": "uint16", "int32": "int32", "uint32": "uint32",
         "int64": "int64", "uint64": "uint64", "byte": "uint8", "char": "uint8", "octet": "uint8"}


def idl_class(ts: Any, rostype: str, _cache: dict | None = None) -> type:
    """A cyclonedds IDL struct for *rostype*, built from rosbags' field definitions."""
    import cyclonedds.idl.types as t
    from cyclonedds.idl import make_idl_struct
    from rosbags.interfaces import Nodetype

    cache = {} if _cache is None else _cache
    if rostype in cache:
        return cache[rostype]

    def conv(node: Any) -> Any:
        kind, spec = node
        if kind == Nodetype.BASE:
            if spec[0] == "string" and spec[1]:  # string<=N: the bound is part of the DDS type
                bounded: Any = t.bounded_str
                return bounded[spec[1]]
            b = _BASE[spec[0]]
            return getattr(t, b) if isinstance(b, str) else b
        if kind == Nodetype.NAME:
            return idl_class(ts, spec, cache)
        sub, n = spec
        # array and sequence build their annotation in __class_getitem__ at run time, which mypy does not model
        array: Any = t.array
        sequence: Any = t.sequence
        if kind == Nodetype.ARRAY:
            return array[conv(sub), n]
        return sequence[conv(sub)] if not n else sequence[conv(sub), n]

    _consts, fields = ts.fielddefs[rostype]
    cls = make_idl_struct(rostype.replace("/", "__"), dds_name(rostype), {n: conv(f) for n, f in fields})
    cache[rostype] = cls
    return cls


class RawEndpoint:
    """A DDS reader or writer of one ROS 2 topic that moves raw CDR bytes."""

    def __init__(self, dp: Any, ts: Any, topic: str, rostype: str, *, reliable: bool = True,
                 transient_local: bool = False, depth: int = 10, dds_topic: str | None = None) -> None:
        from cyclonedds.core import Policy, Qos
        from cyclonedds.topic import Topic

        self.ts, self.rostype, self.topic = ts, rostype, topic
        qos = Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000) if reliable
                  else Policy.Reliability.BestEffort,
                  Policy.Durability.TransientLocal if transient_local else Policy.Durability.Volatile,
                  Policy.History.KeepLast(depth), Policy.DataRepresentation(use_cdrv0_representation=True))
        self.qos = qos
        self.dds_topic: Topic[Any] = Topic(dp, "rt" + topic if dds_topic is None else dds_topic,
                                           idl_class(ts, rostype), qos=qos)
        self.dp = dp

    def writer(self) -> RawEndpoint:
        from cyclonedds.pub import DataWriter

        self.w = DataWriter(self.dp, self.dds_topic, qos=self.qos)
        return self

    def reader(self) -> RawEndpoint:
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.sub import DataReader

        self.r = DataReader(self.dp, self.dds_topic, qos=self.qos)
        self.waitset = WaitSet(self.dp)
        self.condition = ReadCondition(self.r, SampleState.NotRead | ViewState.Any | InstanceState.Any)
        self.waitset.attach(self.condition)
        return self

    def wait(self, timeout: float) -> None:
        """Return when a sample is there to take, or after *timeout* s."""
        self.waitset.wait(max(0, int(timeout * 1e9)))

    def write(self, msg: Any) -> bytes:
        """Encode *msg* with rosbags and write the bytes."""
        return self.write_raw(bytes(self.ts.serialize_cdr(msg, self.rostype)))

    def write_raw(self, raw: bytes) -> bytes:
        """Write *raw* CDR bytes as they are (padded to 4 bytes, as Cyclone DDS expects)."""
        from cyclonedds._clayer import ddspy_write  # type: ignore[import-not-found]  # C extension, no stub

        raw = raw.ljust((len(raw) + 3) & ~3, b"\0")
        if ddspy_write(self.w._ref, raw) < 0:
            raise RuntimeError(f"write on {self.topic} failed")
        return raw

    def take_raw(self, n: int = 100) -> list[tuple[bytes, float]]:
        """The raw samples waiting, each with its source time stamp (s since the epoch, the writer's clock)."""
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, SampleState, ViewState

        ret = ddspy_take(self.r._ref, SampleState.Any | ViewState.Any | InstanceState.Any, n)
        if isinstance(ret, int):
            raise RuntimeError(f"take on {self.topic} failed: {ret}")
        return [(bytes(data), info.source_timestamp * 1e-9) for data, info in ret if info.valid_data]

    def decode(self, raw: bytes) -> Any:
        return self.ts.deserialize_cdr(raw, self.rostype)


def quaternion_yaw(yaw: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def odometry(ts: Any, x: float, y: float, yaw: float, v: float, omega: float, now: float) -> Any:
    T = ts.types
    sec = int(now)
    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int((now - sec) * 1e9))
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="odom")
    q = T["geometry_msgs/msg/Quaternion"](*quaternion_yaw(yaw))
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=q)
    import numpy as np

    pwc = T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36))
    tw = T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=v, y=0.0, z=0.0),
                                      angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=omega))
    twc = T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36))
    return T["nav_msgs/msg/Odometry"](header=header, child_frame_id="base_link", pose=pwc, twist=twc)


def to_plain(msg: Any) -> Any:
    """A rosbags message as JSON-able values (dicts, lists, numbers, strings)."""
    import numpy as np

    if hasattr(msg, "__dataclass_fields__"):
        return {k: to_plain(getattr(msg, k)) for k in msg.__dataclass_fields__
                if k != "__msgtype__" and not k.isupper()}  # constants are class attributes, not fields
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [to_plain(v) for v in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    return msg


def listen(args: Any, stop: threading.Event) -> int:
    """Discover every publication whose DDS topic starts with one of ``--listen``, subscribe to it
    with the writer's reliability and durability, and log each sample decoded by rosbags."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
    from cyclonedds.core import Policy
    from cyclonedds.domain import DomainParticipant

    ts = make_typestore()
    dp = DomainParticipant(args.domain)
    pubs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    readers: dict[str, RawEndpoint] = {}
    t_end = time.monotonic() + args.duration
    print("ready", flush=True)
    with open(args.log, "a", buffering=1) as log:
        while not stop.is_set() and time.monotonic() < t_end:
            for ep in pubs.take(100):
                name = getattr(ep, "topic_name", None)
                if not name or not any(name.startswith(p) for p in args.listen) or name in readers:
                    continue
                qos = ep.qos
                reliable = Policy.Reliability.BestEffort not in qos
                latched = Policy.Durability.TransientLocal in qos
                pkg, kind, _dds, base = ep.type_name.split("::")
                rostype = f"{pkg}/{kind}/{base[:-1]}"
                log.write(json.dumps({"discovered": name, "type": ep.type_name, "reliable": reliable,
                                      "transient_local": latched, "qos": str(qos)}) + "\n")
                readers[name] = RawEndpoint(dp, ts, name[2:], rostype, reliable=reliable,
                                            transient_local=latched, depth=100).reader()
            for name, r in readers.items():
                for raw, src in r.take_raw():
                    log.write(json.dumps({"topic": name, "type": r.rostype, "src": src, "t": time.time(),
                                          "hex": raw.hex(), "msg": to_plain(r.decode(raw))}) + "\n")
            stop.wait(0.01)
    return 0


def _user_data(qos: Any) -> str | None:
    from cyclonedds.core import Policy

    for p in qos:
        if isinstance(p, Policy.Userdata):
            return p.data.decode("utf-8", "replace")
    return None


def _endpoint(ep: Any) -> dict[str, Any]:
    from cyclonedds.core import Policy

    depth = None
    for p in ep.qos:
        if isinstance(p, Policy.History.KeepLast):
            depth = p.depth
    return {"guid": ep.key.bytes.hex(), "participant": ep.participant_key.bytes.hex(), "topic": ep.topic_name,
            "type": ep.type_name, "user_data": _user_data(ep.qos),
            "reliable": Policy.Reliability.BestEffort not in ep.qos,
            "transient_local": Policy.Durability.TransientLocal in ep.qos, "depth": depth}


GRAPH_TYPE = "rmw_dds_common/msg/ParticipantEntitiesInfo"


def _gone(sample: Any) -> bool:
    """A built-in topic sample that says the entity went away (disposed, or a notice without data)."""
    info = getattr(sample, "sample_info", None)
    if sample.qos is None or info is None:
        return True
    return not info.valid_data or int(info.instance_state) != 16  # 16: ALIVE


def _hostile_graph(ts: Any, info: RawEndpoint, victim: bytes, n: int) -> int:
    """Write *n* rounds of hostile ``ros_discovery_info`` samples; returns how many were written.

    Each round: a sample that impersonates *victim* (its GID) and claims a node ``/intruder``
    owning a made-up writer, one whose node name is not UTF-8, and one with 2000 nodes. (Bytes
    that do not decode as CDR cannot be sent: Cyclone DDS checks them at the writer.)"""
    T = ts.types
    Gid, Node = T["rmw_dds_common/msg/Gid"], T["rmw_dds_common/msg/NodeEntitiesInfo"]
    import numpy as np

    def gid(raw: bytes) -> Any:
        return Gid(data=np.frombuffer(raw, dtype=np.uint8))

    sent = 0
    for _ in range(n):
        claim = T[GRAPH_TYPE](gid=gid(victim), node_entities_info_seq=[
            Node(node_namespace="/", node_name="intruder", reader_gid_seq=[], writer_gid_seq=[gid(bytes(16))])])
        info.write(claim)
        raw = bytes(ts.serialize_cdr(T[GRAPH_TYPE](gid=gid(victim), node_entities_info_seq=[
            Node(node_namespace="/", node_name="abcdef", reader_gid_seq=[], writer_gid_seq=[])]), GRAPH_TYPE))
        info.write_raw(raw.replace(b"abcdef", b"\xff\xfe\xc0\x80ef", 1))  # node name not UTF-8
        many = [Node(node_namespace="/", node_name=f"n{j}", reader_gid_seq=[gid(bytes(16))] * 4,
                     writer_gid_seq=[]) for j in range(2000)]
        info.write(T[GRAPH_TYPE](gid=gid(bytes(range(16))), node_entities_info_seq=many))
        sent += 3
    return sent


def graph(args: Any, stop: threading.Event) -> int:
    """Log discovery (participants, publications, subscriptions) and every ``ros_discovery_info`` sample."""
    from cyclonedds._clayer import ddspy_take
    from cyclonedds.builtin import (
        BuiltinDataReader,
        BuiltinTopicDcpsParticipant,
        BuiltinTopicDcpsPublication,
        BuiltinTopicDcpsSubscription,
    )
    from cyclonedds.core import InstanceState, SampleState, ViewState
    from cyclonedds.domain import DomainParticipant

    ts = make_typestore("ROS2_JAZZY")
    dp = DomainParticipant(args.domain)
    own = dp.guid.bytes.hex()
    parts = BuiltinDataReader(dp, BuiltinTopicDcpsParticipant)
    pubs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    subs = BuiltinDataReader(dp, BuiltinTopicDcpsSubscription)
    info = RawEndpoint(dp, ts, "", GRAPH_TYPE, transient_local=True, depth=100, dds_topic="ros_discovery_info")
    info.reader()
    garbage_left = args.graph_garbage
    remote_info = False  # a reader or writer of ros_discovery_info of another participant is known
    target: str | None = None  # the first other participant: the one the hostile samples impersonate
    if garbage_left:
        info.writer()
    t_end = time.monotonic() + args.duration
    print("ready", flush=True)
    any_state = SampleState.Any | ViewState.Any | InstanceState.Any
    with open(args.log, "a", buffering=1) as log:
        while not stop.is_set() and time.monotonic() < t_end:
            for p in parts.take(100):
                if _gone(p):
                    log.write(json.dumps({"participant_gone": p.key.bytes.hex(), "t": time.time()}) + "\n")
                elif p.key.bytes.hex() != own:
                    log.write(json.dumps({"participant": p.key.bytes.hex(), "user_data": _user_data(p.qos)}) + "\n")
                    target = target or p.key.bytes.hex()
            for kind, reader in (("publication", pubs), ("subscription", subs)):
                for ep in reader.take(100):
                    if _gone(ep):  # an endpoint that went away
                        log.write(json.dumps({f"{kind}_gone": ep.key.bytes.hex(), "t": time.time()}) + "\n")
                    elif ep.participant_key.bytes.hex() != own:
                        log.write(json.dumps({kind: _endpoint(ep), "t": time.time()}) + "\n")
                        remote_info = remote_info or ep.topic_name == "ros_discovery_info"
            ret = ddspy_take(info.r._ref, any_state, 100)
            for data, si in ([] if isinstance(ret, int) else ret):
                if si.valid_data:
                    raw = bytes(data)
                    try:
                        msg = to_plain(info.decode(raw))
                    except Exception:  # this peer's own garbage, read back
                        log.write(json.dumps({"undecodable": raw.hex()}) + "\n")
                        continue
                    log.write(json.dumps({"info": msg, "hex": raw.hex(), "t": time.time(),
                                          "state": int(si.instance_state)}) + "\n")
                else:
                    log.write(json.dumps({"info_state": int(si.instance_state), "t": time.time()}) + "\n")
            if garbage_left and remote_info and target is not None:
                sent = _hostile_graph(ts, info, bytes.fromhex(target), garbage_left)
                log.write(json.dumps({"garbage": sent, "target": target, "t": time.time()}) + "\n")
                garbage_left = 0
            stop.wait(0.01)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    ap.add_argument("--cmd-vel", default="/cmd_vel")
    ap.add_argument("--odom", default="/odom")
    ap.add_argument("--stamped", action="store_true", help="expect geometry_msgs/TwistStamped on --cmd-vel")
    ap.add_argument("--rate", type=float, default=20.0, help="odometry rate (Hz)")
    ap.add_argument("--ignore-commands", action="store_true", help="odometry does not follow the commands")
    ap.add_argument("--yaw-rate", type=float, default=0.0, help="with --ignore-commands: turn at this rate (rad/s)")
    ap.add_argument("--log", required=True, help="JSON lines: every command received")
    ap.add_argument("--duration", type=float, default=120.0, help="stop after this many seconds")
    ap.add_argument("--bad-first", type=int, default=0, metavar="N",
                    help="once a reader matches /odom: N odometry samples with a NaN position, N with a zero "
                         "quaternion and N whose frame_id is not UTF-8, before the good ones")
    ap.add_argument("--huge-odom", action="store_true",
                    help="every odometry sample is finite but huge: x = y = +-1.7e308 (the sign alternates), "
                         "with a valid quaternion (yaw 1 rad)")
    ap.add_argument("--listen", action="append", default=[], metavar="PREFIX",
                    help="instead of playing a base: log every sample of the DDS topics starting with PREFIX "
                         "(e.g. rt/humans/), found by discovery")
    ap.add_argument("--graph", action="store_true",
                    help="instead of playing a base: log discovery and every ros_discovery_info sample")
    ap.add_argument("--graph-garbage", type=int, default=0, metavar="N",
                    help="with --graph: write N undecodable and N made-up ros_discovery_info samples first")
    args = ap.parse_args(argv)

    from cyclonedds.domain import DomainParticipant

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if args.listen:
        return listen(args, stop)
    if args.graph:
        return graph(args, stop)
    ts = make_typestore()
    dp = DomainParticipant(args.domain)
    cmd_type = "geometry_msgs/msg/TwistStamped" if args.stamped else "geometry_msgs/msg/Twist"
    cmd = RawEndpoint(dp, ts, args.cmd_vel, cmd_type).reader()
    odom = RawEndpoint(dp, ts, args.odom, "nav_msgs/msg/Odometry", reliable=True).writer()
    x = y = yaw = 0.0
    v = omega = 0.0
    period = 1.0 / args.rate
    t_end = time.monotonic() + args.duration
    last = time.monotonic()
    bad_sent = False
    print("ready", flush=True)
    with open(args.log, "a", buffering=1) as log:
        next_odom = time.monotonic()
        while not stop.is_set() and time.monotonic() < t_end:
            if args.bad_first and not bad_sent and odom.w.get_matched_subscriptions():
                bad_sent = True
                stop.wait(0.3)
                for _ in range(args.bad_first):  # 20 ms apart: a keep-last-5 reader keeps every one
                    odom.write(odometry(ts, math.nan, 0.0, 0.0, 0.0, 0.0, time.time()))
                    stop.wait(0.02)
                    zero_q = odometry(ts, 1.0, 2.0, 0.0, 0.0, 0.0, time.time())
                    zero_q.pose.pose.orientation.w = 0.0
                    odom.write(zero_q)
                    stop.wait(0.02)
                    raw = bytes(ts.serialize_cdr(odometry(ts, 0.0, 0.0, 0.0, 0.0, 0.0, time.time()),
                                                 "nav_msgs/msg/Odometry"))
                    odom.write_raw(raw.replace(b"odom\x00", b"\xff\xfeom\x00", 1))  # frame_id not UTF-8
                    stop.wait(0.02)
                log.write(json.dumps({"t": time.time(), "bad_odom": 3 * args.bad_first}) + "\n")
                stop.wait(0.3)
            for raw, src in cmd.take_raw():
                msg = cmd.decode(raw)
                tw = msg.twist if args.stamped else msg
                rec = {"t": time.time(), "src": src, "v": tw.linear.x, "omega": tw.angular.z,
                       "others": [tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y], "hex": raw.hex()}
                if args.stamped:
                    rec["frame_id"] = msg.header.frame_id
                    rec["stamp"] = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                log.write(json.dumps(rec) + "\n")
                if not args.ignore_commands:
                    v, omega = tw.linear.x, tw.angular.z
            now = time.monotonic()
            dt, last = now - last, now
            if args.ignore_commands:  # turning starts once a commander (the robot) is there
                v, omega = 0.0, (args.yaw_rate if cmd.r.get_matched_publications() else 0.0)
            x += v * math.cos(yaw) * dt
            y += v * math.sin(yaw) * dt
            yaw = math.atan2(math.sin(yaw + omega * dt), math.cos(yaw + omega * dt))
            if now >= next_odom:
                if args.huge_odom:
                    huge = 1.7e308 if int(now / period) % 2 else -1.7e308
                    odom.write(odometry(ts, huge, huge, 1.0, 0.0, 0.0, time.time()))
                    log.write(json.dumps({"t": time.time(), "huge_odom": huge}) + "\n")
                else:
                    odom.write(odometry(ts, x, y, yaw, v, omega, time.time()))
                    log.write(json.dumps({"t": time.time(), "odom": [x, y, yaw]}) + "\n")
                next_odom += period
            cmd.wait(min(0.05, max(0.0, next_odom - time.monotonic())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
