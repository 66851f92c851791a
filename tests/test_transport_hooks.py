"""A transport of one's own, written from the public hooks only: the endpoints' templates
(``open``, ``close``, ``recv``, the sending methods) keep the state, a transport implements
``do_*`` and calls ``deliver``; the fleet (server, robots, poses) runs on it unchanged."""

from __future__ import annotations

import pytest

from gazesel.fleet import ServerNode
from gazesel.fleet.messages import PoseMessage
from gazesel.fleet.nodes import NetworkPoseSource, PosePublisher, RobotNode
from gazesel.fleet.server import SelectionServer, ServerConfig
from gazesel.fleet.transport import (
    NotConnected,
    PoseEndpoint,
    RobotEndpoint,
    ServerEndpoint,
    alive_key,
    pose_key,
    scores_key,
    selection_key,
)
from gazesel.geometry import Pose2D


class Broker:
    """A toy message bus: key -> subscribers' callbacks (what a lab's own bus would be)."""

    def __init__(self):
        self.subs = {}
        self.tokens = set()

    def subscribe(self, prefix, callback):
        self.subs.setdefault(prefix, []).append(callback)

    def unsubscribe(self, prefix, callback):
        self.subs[prefix].remove(callback)

    def put(self, key, payload):
        for prefix, callbacks in list(self.subs.items()):
            if key.startswith(prefix):
                for cb in list(callbacks):
                    cb(key, payload)


class BrokerServer(ServerEndpoint):
    tracks_liveliness = False

    def __init__(self, broker, fleet):
        super().__init__(fleet)
        self.broker = broker

    def do_open(self):
        self.broker.subscribe(f"gazesel/{self.fleet}/robot/", self._on)

    def _on(self, key, payload):
        parts = key.split("/")
        if parts[-1] == "scores":
            self.deliver("report", parts[3], payload)

    def do_close(self):
        self.broker.unsubscribe(f"gazesel/{self.fleet}/robot/", self._on)

    def do_publish_selection(self, robot, payload):
        self.broker.put(f"gazesel/{self.fleet}/selection" if robot is None else selection_key(self.fleet, robot),
                        payload)


class BrokerRobot(RobotEndpoint):
    def __init__(self, broker, fleet, robot):
        super().__init__(fleet, robot)
        self.broker = broker

    def do_open(self):
        self.broker.tokens.add(alive_key(self.fleet, self.robot))
        self.broker.subscribe(selection_key(self.fleet, self.robot), self._on)

    def _on(self, key, payload):
        self.deliver("selection", self.robot, payload)

    def do_close(self):
        self.broker.tokens.discard(alive_key(self.fleet, self.robot))
        self.broker.unsubscribe(selection_key(self.fleet, self.robot), self._on)

    def do_send_report(self, payload):
        self.broker.put(scores_key(self.fleet, self.robot), payload)


class BrokerPoses(PoseEndpoint):
    def __init__(self, broker, fleet, robots=None):
        super().__init__(fleet, robots)
        self.broker = broker

    def do_open(self):
        self.broker.subscribe(f"gazesel/{self.fleet}/pose/", self._on)

    def _on(self, key, payload):
        robot = key.rsplit("/", 1)[-1]
        if self.robots is None or robot in self.robots:
            self.deliver("pose", robot, payload)

    def do_close(self):
        self.broker.unsubscribe(f"gazesel/{self.fleet}/pose/", self._on)

    def do_send_pose(self, robot, payload):
        self.broker.put(pose_key(self.fleet, robot), payload)


def test_a_fleet_runs_on_a_transport_written_from_the_public_hooks():
    broker = Broker()
    clock = [100.0]
    server = SelectionServer("lab", ServerConfig(decision="score", threshold=50.0), clock=lambda: clock[0],
                             liveliness=False)
    robots = [RobotNode(r, BrokerRobot(broker, "lab", r), fleet="lab", clock=lambda: clock[0])
              for r in ("r0", "r1")]
    with ServerNode(server, BrokerServer(broker, "lab"), republish=None) as node:
        for r in robots:
            r.open()
        assert broker.tokens == {alive_key("lab", "r0"), alive_key("lab", "r1")}
        robots[0].report(("r0", "r1"), ("Ann", "Bob"), [[90.0, 10.0], [20.0, 80.0]])
        robots[1].report(("r0", "r1"), ("Ann", "Bob"), [[85.0, 0.0], [10.0, 75.0]])
        node.step(0.0)
        got = {r.robot: [u.identity_of(r.robot) for u in r.poll(0.0)] for r in robots}
        assert got == {"r0": ["Ann"], "r1": ["Bob"]}
        assert server.counters.accepted == 2
        for r in robots:
            r.close()
    assert broker.tokens == set() and all(not cbs for cbs in broker.subs.values())


def test_poses_on_a_transport_of_ones_own():
    broker = Broker()
    source = NetworkPoseSource(BrokerPoses(broker, "lab"), max_age=5.0)
    publisher = PosePublisher("r1", BrokerPoses(broker, "lab", ()), epoch=7)
    with source, publisher:
        msg = publisher.publish((1.0, -2.0, 0.5), stamp=3.0)
        assert msg == PoseMessage("lab", "r1", 1, 3.0, (1.0, -2.0, 0.5), 7)
        got = source.get("r1")
        assert got.pose == Pose2D(1.0, -2.0, 0.5) and got.stamp == 3.0
        broker.put(pose_key("lab", "r1"), b"\x00not a frame")
        assert source.rejected == 1 and "msgpack" in (source.last_error or "")
    assert source.get("r1").pose == Pose2D(1.0, -2.0, 0.5)  # kept after close, judged by age


def test_the_templates_keep_the_state_and_say_what_is_wrong():
    ep = BrokerRobot(Broker(), "lab", "r0")
    with pytest.raises(NotConnected, match="is not open; call open\\(\\) first"):
        ep.send_report(b"x")
    ep.open()
    ep.open()  # idempotent
    assert ep.is_open and ep.recv(0.0) is None
    ep.close()
    ep.close()
    with pytest.raises(NotConnected, match="is closed; open\\(\\) it again"):
        ep.recv(0.0)
    ep.deliver("selection", "r0", b"late")  # after close: nothing is kept
    ep.open()
    assert ep.recv(0.0) is None
    ep.deliver("selection", "r0", b"x" * (ep.max_bytes + 1))
    ev = ep.recv(0.0)
    assert ev is not None and (ev.kind, ev.payload, ev.size) == ("oversized", b"", ep.max_bytes + 1)


def test_a_failing_do_open_leaves_the_endpoint_closed_and_undone():
    undone = []

    class Flaky(BrokerRobot):
        def do_open(self):
            super().do_open()
            raise ConnectionError("the bus is down")

        def do_close(self):
            undone.append(True)
            super().do_close()

    broker = Broker()
    ep = Flaky(broker, "lab", "r0")
    with pytest.raises(ConnectionError, match="the bus is down"):
        ep.open()
    assert not ep.is_open and undone == [True] and broker.tokens == set()
    with pytest.raises(NotConnected, match="call open\\(\\) first"):
        ep.recv(0.0)


def test_a_template_cannot_be_overridden_and_the_error_names_the_hook():
    with pytest.raises(TypeError, match="open\\(\\) is the endpoint's template.*do_open"):
        class _OwnOpen(BrokerRobot):
            def open(self):
                pass
    with pytest.raises(TypeError, match="send_report\\(\\) is the endpoint's template.*do_send_report"):
        class _OwnSend(BrokerRobot):
            def send_report(self, payload):
                pass
    with pytest.raises(TypeError, match="abstract"):
        class _NoHooks(RobotEndpoint):
            pass

        _NoHooks("lab", "r0")  # type: ignore[abstract]  # the missing hooks are the point of the test

