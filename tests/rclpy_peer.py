"""A real ROS 2 peer for the tests: rclpy (the PyPI wheels, Fast DDS) driven by JSON lines.

Run with the ROS virtual environment's python (``GAZESEL_ROS_PYTHON``), never gazesel's: it
imports nothing from gazesel. It starts one rclpy node (``--node``, default ``rclpy_peer``),
prints ``{"ready": ...}`` on stdout once the node is up, and then answers each JSON request read
from stdin with one JSON line carrying the request's ``id``. Samples received and events are
printed as further JSON lines (without ``id``). Every request is bounded; the peer stops on
``{"op": "quit"}``, on end of input, on SIGTERM/SIGINT or after ``--duration`` s.

Requests (``op``):

* ``base``: play a mobile base. Subscribes ``cmd_vel`` (``geometry_msgs/msg/Twist``, reliable,
  depth ``depth``) and prints ``{"cmd": {"t", "v", "omega", "others"}}`` for each command
  (``t`` = ``time.time()`` at arrival); publishes ``nav_msgs/msg/Odometry`` on ``odom`` at
  ``rate`` Hz with the fixed ``pose`` ``[x, y, z, qx, qy, qz, qw]``.
* ``publish``: ``count`` messages of ``type`` on ``topic`` at ``rate`` Hz (0: as fast as it can),
  fields from ``data`` (a nested mapping; ``"nan"``, ``"inf"``, ``"-inf"`` are those floats);
  reliable unless ``best_effort``. Answers once all are written.
* ``subscribe``: subscribe ``topic`` with ``type`` (QoS ``reliability``/``durability``/``depth``)
  and print ``{"msg": topic, "t": ..., "data": {...}}`` per sample.
* ``graph``: ``nodes`` (``get_node_names_and_namespaces()``) and, for each of ``topics``, the
  publishers' and subscriptions' info (node name, namespace, type, type hash, QoS).
* ``own_hash``: the type hash rclpy itself gives ``type`` (from its own publisher's info).
* ``types``: which of ``types`` this interpreter can import (``pkg/msg/Name``).
* ``quit``.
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
from typing import Any


def emit(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj, allow_nan=True) + "\n")
    sys.stdout.flush()


def import_type(name: str) -> Any:
    """The rclpy message class of ``pkg/msg/Name``."""
    import importlib

    pkg, kind, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)


def to_plain(msg: Any) -> Any:
    """A message as nested dicts and lists (floats stay floats; NaN as NaN)."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: to_plain(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ == "ndarray" or type(msg).__name__ == "array":
        return [to_plain(x) for x in msg]
    if isinstance(msg, bytes):
        return list(msg)
    return msg


_SPECIAL = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def fill(msg: Any, data: dict[str, Any]) -> Any:
    """Set *msg*'s fields from *data* (nested), converting the special float strings."""
    for key, value in data.items():
        if isinstance(value, dict):
            fill(getattr(msg, key), value)
        else:
            setattr(msg, key, _SPECIAL.get(value, value) if isinstance(value, str) else value)
    return msg


def qos_of(req: dict[str, Any]) -> Any:
    from rclpy import qos  # type: ignore[import-not-found]  # the ROS venv's

    return qos.QoSProfile(
        history=qos.HistoryPolicy.KEEP_LAST, depth=int(req.get("depth", 10)),
        reliability=qos.ReliabilityPolicy.BEST_EFFORT
        if req.get("reliability") == "best_effort" or req.get("best_effort") else qos.ReliabilityPolicy.RELIABLE,
        durability=qos.DurabilityPolicy.TRANSIENT_LOCAL if req.get("durability") == "transient_local"
        else qos.DurabilityPolicy.VOLATILE)


def endpoint_info(info: Any) -> dict[str, Any]:
    q = info.qos_profile
    h = info.topic_type_hash
    return {"node_name": info.node_name, "node_namespace": info.node_namespace, "topic_type": info.topic_type,
            "type_hash": str(h), "endpoint_type": str(info.endpoint_type.name),
            "gid": bytes(info.endpoint_gid).hex(),
            "qos": {"reliability": q.reliability.name.lower(), "durability": q.durability.name.lower(),
                    "history": q.history.name.lower(), "depth": q.depth}}


class PeerNode:
    """The rclpy node and its executor thread; requests are served from the main thread."""

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor  # type: ignore[import-not-found]  # the ROS venv's

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node(name)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.keep: list[Any] = []
        self._hash_topics = 0
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as exc:  # the context is shutting down
                if not self.stop.is_set():
                    emit({"error": f"spin: {type(exc).__name__}: {exc}"})
                return

    # -- requests ---------------------------------------------------------------------------
    def base(self, req: dict[str, Any]) -> dict[str, Any]:
        from geometry_msgs.msg import Twist  # type: ignore[import-not-found]  # the ROS venv's
        from nav_msgs.msg import Odometry  # type: ignore[import-not-found]  # the ROS venv's

        def on_cmd(m: Any) -> None:
            emit({"cmd": {"t": time.time(), "v": m.linear.x, "omega": m.angular.z,
                          "others": [m.linear.y, m.linear.z, m.angular.x, m.angular.y]}})

        self.keep.append(self.node.create_subscription(Twist, req.get("cmd_vel", "/cmd_vel"), on_cmd,
                                                       qos_of({"depth": req.get("depth", 100)})))
        odom = req.get("odom", "/odom")
        if odom:
            pub = self.node.create_publisher(Odometry, odom, qos_of({"depth": 10}))
            x, y, z, qx, qy, qz, qw = (float(v) for v in req.get("pose", [0, 0, 0, 0, 0, 0, 1]))

            def tick() -> None:
                m = Odometry()
                m.header.frame_id, m.child_frame_id = "odom", "base_link"
                m.header.stamp = self.node.get_clock().now().to_msg()
                p = m.pose.pose
                p.position.x, p.position.y, p.position.z = x, y, z
                p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = qx, qy, qz, qw
                pub.publish(m)

            self.keep += [pub, self.node.create_timer(1.0 / float(req.get("rate", 20)), tick)]
        return {"ok": True}

    def publish(self, req: dict[str, Any]) -> dict[str, Any]:
        cls = import_type(req["type"])
        pub = self.node.create_publisher(cls, req["topic"], qos_of(req))
        self.keep.append(pub)
        deadline = time.monotonic() + float(req.get("match_timeout", 5))
        while pub.get_subscription_count() < int(req.get("min_matched", 0)) and time.monotonic() < deadline:
            time.sleep(0.01)
        count, rate = int(req.get("count", 1)), float(req.get("rate", 0))
        t0 = time.monotonic()
        for i in range(count):
            pub.publish(fill(cls(), req.get("data", {})))
            if rate > 0:
                time.sleep(max(0.0, t0 + (i + 1) / rate - time.monotonic()))
        return {"ok": True, "sent": count, "seconds": time.monotonic() - t0,
                "matched": pub.get_subscription_count()}

    def subscribe(self, req: dict[str, Any]) -> dict[str, Any]:
        cls = import_type(req["type"])
        topic = req["topic"]

        def on_msg(m: Any) -> None:
            emit({"msg": topic, "t": time.time(), "data": to_plain(m)})

        self.keep.append(self.node.create_subscription(cls, topic, on_msg, qos_of(req)))
        return {"ok": True}

    def graph(self, req: dict[str, Any]) -> dict[str, Any]:
        n = self.node
        out: dict[str, Any] = {"nodes": [list(x) for x in n.get_node_names_and_namespaces()],
                               "topics": [[t, list(ty)] for t, ty in n.get_topic_names_and_types()], "endpoints": {}}
        for topic in req.get("topics", []):
            out["endpoints"][topic] = {
                "publishers": [endpoint_info(i) for i in n.get_publishers_info_by_topic(topic)],
                "subscriptions": [endpoint_info(i) for i in n.get_subscriptions_info_by_topic(topic)]}
        return out

    def own_hash(self, req: dict[str, Any]) -> dict[str, Any]:
        cls = import_type(req["type"])
        self._hash_topics += 1
        topic = f"/{self.node.get_name()}/own_hash_{self._hash_topics}"
        pub = self.node.create_publisher(cls, topic, 1)
        try:
            infos = [i for i in self.node.get_publishers_info_by_topic(topic) if i.node_name == self.node.get_name()]
            return {"type": req["type"], "type_hash": str(infos[0].topic_type_hash) if infos else None}
        finally:
            self.node.destroy_publisher(pub)

    def types(self, req: dict[str, Any]) -> dict[str, Any]:
        have = {}
        for t in req.get("types", []):
            try:
                import_type(t)
                have[t] = True
            except (ImportError, AttributeError, ValueError):
                have[t] = False
        return {"types": have}

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        try:
            self.node.destroy_node()
        finally:
            if self.rclpy.ok():
                self.rclpy.shutdown()


def set_profile() -> None:
    """Point Fast DDS at the XML profile in ``GAZESEL_FASTDDS_PROFILE``, under the variable its
    version reads (Fast DDS 2, Jazzy: ``FASTRTPS_DEFAULT_PROFILES_FILE``; 3, Kilted: ``FASTDDS_...``)."""
    import importlib.metadata

    profile = os.environ.get("GAZESEL_FASTDDS_PROFILE")
    if not profile:
        return
    try:
        importlib.metadata.version("ros-fastrtps")
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
    except importlib.metadata.PackageNotFoundError:
        os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = profile


def versions() -> dict[str, str | None]:
    """The ROS distribution (from the meta-package's name) and the Fast DDS version of these wheels."""
    import importlib.metadata as md

    out: dict[str, str | None] = {"distro": None, "fastdds": None}
    for distro in ("jazzy", "kilted", "rolling", "humble"):
        try:
            md.version(f"ros-{distro}-rclpy")
            out["distro"] = distro
            break
        except md.PackageNotFoundError:
            continue
    for dist in ("ros-fastrtps", "ros-fastdds"):
        try:
            out["fastdds"] = md.version(dist)
            break
        except md.PackageNotFoundError:
            continue
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--node", default="rclpy_peer")
    ap.add_argument("--duration", type=float, default=120.0, help="stop after this many seconds whatever happens")
    args = ap.parse_args(argv)

    set_profile()
    import rclpy  # noqa: F401  fail here, before "ready", when the ROS venv is broken

    peer = PeerNode(args.node)
    done = threading.Event()

    def on_signal(*_: Any) -> None:
        done.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    threading.Timer(args.duration, done.set).start()
    import rclpy.utilities  # type: ignore[import-not-found]  # the ROS venv's

    emit({"ready": True, "node": args.node, "pid": os.getpid(),
          "rmw": rclpy.utilities.get_rmw_implementation_identifier(), **versions()})

    def serve() -> None:
        for line in sys.stdin:
            if not line.strip():
                continue
            try:
                req = json.loads(line)
            except ValueError as exc:
                emit({"error": f"bad request: {exc}"})
                continue
            op = req.get("op")
            if op == "quit":
                break
            handler = getattr(peer, str(op), None) if op in ("base", "publish", "subscribe", "graph",
                                                              "own_hash", "types") else None
            try:
                with peer.lock:
                    out = handler(req) if handler else {"error": f"unknown op {op!r}"}
            except Exception as exc:
                out = {"error": f"{op}: {type(exc).__name__}: {exc}"}
            out["id"] = req.get("id")
            emit(out)
        done.set()

    threading.Thread(target=serve, daemon=True).start()
    done.wait()
    peer.close()
    emit({"bye": True})
    os._exit(0)  # the timer and stdin threads must not hold the process


if __name__ == "__main__":
    sys.exit(main())
