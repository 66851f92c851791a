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

With ``--build-msgs DIR`` it builds instead the interface packages PyPI lacks (tf2_msgs,
hri_msgs, gazesel_msgs, from the ``.msg`` files in this repo) with the wheels' own rosidl
generators and gcc (:func:`build_msgs`), and exits; a peer started with ``DIR/python`` on
``PYTHONPATH`` and ``DIR/lib`` on ``LD_LIBRARY_PATH`` then subscribes to those types like any other.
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


# -- interface packages that PyPI does not carry, built with the wheels' own rosidl tools ---------
REPO = __import__("pathlib").Path(__file__).resolve().parents[1]
MSG_PACKAGES = (  # (package, folder of its msg/, packages it depends on), in build order
    ("tf2_msgs", REPO / "tests" / "ros2_msgs" / "tf2_msgs", ("builtin_interfaces", "std_msgs", "geometry_msgs")),
    ("hri_msgs", REPO / "tests" / "ros2_msgs" / "hri_msgs", ("builtin_interfaces", "std_msgs")),
    ("gazesel_msgs", REPO / "ros2" / "gazesel_msgs", ("builtin_interfaces", "std_msgs")),
)


def build_msgs(out: Any) -> dict[str, Any]:
    """Generate and compile :data:`MSG_PACKAGES` for this rclpy (C, Fast DDS and introspection
    type supports, Python bindings) into *out*: ``out/python`` for ``PYTHONPATH`` and ``out/lib``
    for ``LD_LIBRARY_PATH``. Needs gcc/g++ and ``catkin_pkg`` (rosidl's .msg translator) in this
    venv; no ROS installation. Returns the seconds taken per package."""
    import pathlib
    import shutil
    import subprocess
    import sysconfig

    import numpy  # the ROS venv's (its headers compile the Python bindings)

    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    from rosidl_generator_c.cli import GenerateC  # type: ignore[import-not-found]  # the ROS venv's
    from rosidl_generator_py.cli import GeneratePython  # type: ignore[import-not-found]  # the ROS venv's
    from rosidl_typesupport_c.cli import GenerateCTypesupport  # type: ignore[import-not-found]  # the ROS venv's
    from rosidl_typesupport_fastrtps_c.cli import (  # type: ignore[import-not-found]  # the ROS venv's
        GenerateFastRTPSCTypesupport,
    )
    from rosidl_typesupport_introspection_c.cli import (  # type: ignore[import-not-found]  # the ROS venv's
        GenerateIntrospectionCTypesupport,
    )

    prefix, out = pathlib.Path(sys.prefix), pathlib.Path(out)
    lib = out / "lib"
    lib.mkdir(parents=True, exist_ok=True)
    exts = {"c": GenerateC, "py": GeneratePython, "typesupport_c": GenerateCTypesupport,
            "typesupport_fastrtps_c": GenerateFastRTPSCTypesupport,
            "typesupport_introspection_c": GenerateIntrospectionCTypesupport}
    took: dict[str, Any] = {}
    for pkg, src, deps in MSG_PACKAGES:
        t0 = time.monotonic()
        gen = out / "gen" / pkg
        files = [f"{src}:msg/{p.name}" for p in sorted((src / "msg").glob("*.msg"))]
        for name, ext in exts.items():
            ext(name).generate(pkg, files, [str(prefix / "share"), str(out / "share")], gen / name)
        share = out / "share" / pkg / "msg"  # for the packages built after this one
        share.mkdir(parents=True, exist_ok=True)
        for p in [*(src / "msg").glob("*.msg"), *(gen / "c" / "msg").glob("*.json")]:
            shutil.copy(p, share)
        for name in ("c", "typesupport_fastrtps_c", "typesupport_introspection_c"):
            for h in (gen / name / "msg").rglob("*.h"):
                d = out / "include" / pkg / pkg / "msg" / h.relative_to(gen / name / "msg").parent
                d.mkdir(parents=True, exist_ok=True)
                shutil.copy(h, d)
        incs = [f"-I{out / 'include' / pkg}", f"-I{prefix / 'include'}",
                *(f"-I{p}" for p in sorted((prefix / "include").iterdir())),
                *(f"-I{out / 'include' / d}" for d in deps if (out / "include" / d).exists()),
                f"-I{sysconfig.get_paths()['include']}", f"-I{numpy.get_include()}"]

        def so(target: Any, sources: list[Any], libs: list[str], cxx: bool = False, incs: list[str] = incs) -> None:
            subprocess.run(["g++" if cxx else "gcc", "-shared", "-fPIC", "-O1", "-w", "-o", str(target),
                            *map(str, sources), *incs, f"-L{prefix / 'lib'}", f"-L{lib}", *(f"-l{x}" for x in libs)],
                           check=True, timeout=300)

        c = [f"{pkg}__rosidl_generator_c"] + [f"{d}__rosidl_generator_c" for d in deps]
        so(lib / f"lib{pkg}__rosidl_generator_c.so", sorted((gen / "c").rglob("*.c")), c[1:] + ["rosidl_runtime_c",
                                                                                                 "rcutils"])
        so(lib / f"lib{pkg}__rosidl_typesupport_fastrtps_c.so", sorted((gen / "typesupport_fastrtps_c").rglob("*.cpp")),
           c + [f"{d}__rosidl_typesupport_fastrtps_c" for d in deps] +
           ["rosidl_typesupport_fastrtps_c", "rosidl_runtime_c", "fastcdr", "rmw", "rcutils"], cxx=True)
        so(lib / f"lib{pkg}__rosidl_typesupport_introspection_c.so",
           sorted((gen / "typesupport_introspection_c").rglob("*.c")),
           c + [f"{d}__rosidl_typesupport_introspection_c" for d in deps] + ["rosidl_runtime_c"])
        so(lib / f"lib{pkg}__rosidl_typesupport_c.so", sorted((gen / "typesupport_c").rglob("*.cpp")),
           c + [f"{d}__rosidl_typesupport_c" for d in deps] + ["rosidl_typesupport_c", "rosidl_runtime_c", "rcutils"],
           cxx=True)
        pydir = out / "python" / pkg
        shutil.rmtree(pydir, ignore_errors=True)
        (pydir / "msg").mkdir(parents=True)
        for p in (gen / "py" / "msg").glob("*.py"):
            shutil.copy(p, pydir / "msg")
        (pydir / "__init__.py").write_text("")
        so(lib / f"lib{pkg}__rosidl_generator_py.so", sorted((gen / "py" / "msg").glob("*_s.c")),
           c + [f"{pkg}__rosidl_typesupport_c"] + [f"{d}__rosidl_generator_py" for d in deps] +
           ["rosidl_runtime_c", "rcutils"])
        so(pydir / f"{pkg}_s__rosidl_typesupport_c.so", [gen / "py" / f"_{pkg}_s.ep.rosidl_typesupport_c.c"],
           [f"{pkg}__rosidl_generator_py", f"{pkg}__rosidl_typesupport_c", *c, "rmw", "rosidl_runtime_c", "rcutils"])
        took[pkg] = round(time.monotonic() - t0, 2)
    (out / "built.json").write_text(json.dumps(took))
    return took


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
    ap.add_argument("--build-msgs", metavar="DIR", help="build tf2_msgs, hri_msgs and gazesel_msgs into DIR and exit")
    args = ap.parse_args(argv)
    if args.build_msgs:
        emit({"built": build_msgs(args.build_msgs)})
        return 0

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
