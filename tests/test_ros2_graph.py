"""gazesel's DDS participants as ROS 2 nodes, read back as an rmw layer reads them.

``tests/ros2_peer.py --graph`` runs in its own process (cyclonedds and rosbags only, nothing
from gazesel) and logs what DDS discovery reports (participants, publications, subscriptions:
GUIDs, topics, types, user data, QoS) and every ``ros_discovery_info`` sample, decoded by
rosbags' ROS 2 Jazzy ``rmw_dds_common`` from the raw bytes. The tests check the nodes, that
their endpoints' GIDs are the GUIDs discovery reports for gazesel's readers and writers, the
user data (``enclave=/;``, ``typehash=...;`` equal to the hashes shipped in the ROS 2 Jazzy
wheels), the updates when endpoints and nodes come and go, the dispose when a participant
closes, and that hostile ``ros_discovery_info`` samples do not matter (gazesel reads none).
Cyclone DDS on ``lo`` only, no multicast, one domain per test; waits bounded.
"""

from __future__ import annotations

import time
from typing import Any

import pytest

from gazesel.ros2.names import check_node_name, node_fqn

from ros2_helpers import Peer

pytest.importorskip("cyclonedds", reason="the 'ros2' extra (cyclonedds) is not installed")
pytest.importorskip("rosbags", reason="rosbags (the independent CDR decoder) is not installed")

# REP-2011 hashes as shipped in the ROS 2 Jazzy wheels (share/<pkg>/msg/<Name>.json of
# ros-rmw-dds-common 3.1.0, ros-geometry-msgs 5.3.6, ros-nav-msgs 5.3.6): rosidl's own output
JAZZY_HASHES = {
    "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_":
        "RIHS01_91a0593bacdcc50ea9bdcf849a938b128412cc1ea821245c663bcd26f83c295e",
    "geometry_msgs::msg::dds_::Twist_": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "nav_msgs::msg::dds_::Odometry_": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}
DISPOSED, NO_WRITERS = 32, 64  # DDS instance states


def _wait(pred, timeout, what="it"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = pred()
        if out:
            return out
        time.sleep(0.05)
    raise AssertionError(f"{what}: not seen within {timeout} s")


def _infos(peer, gid):
    """The valid ros_discovery_info samples of the participant *gid* (hex), in arrival order."""
    out = []
    for r in peer.records():
        if "info" in r and bytes(r["info"]["gid"]["data"]).hex() == gid:
            out.append(r["info"])
    return out


def _nodes(info):
    """``{fqn: (reader GIDs, writer GIDs)}`` of one ParticipantEntitiesInfo (GIDs as hex)."""
    return {node_fqn(n["node_namespace"], n["node_name"]): (
        sorted(bytes(g["data"]).hex() for g in n["reader_gid_seq"]),
        sorted(bytes(g["data"]).hex() for g in n["writer_gid_seq"]))
        for n in info["node_entities_info_seq"]}


def _endpoints(peer, kind, participant):
    """Every publication or subscription discovery reported for *participant* (hex), by GUID."""
    return {r[kind]["guid"]: r[kind] for r in peer.records() if kind in r and r[kind]["participant"] == participant}


def _last_nodes(peer, gid):
    infos = _infos(peer, gid)
    return _nodes(infos[-1]) if infos else None


def test_a_participant_announces_its_nodes_with_the_real_guids_and_rmw_user_data(tmp_path, domain):
    from gazesel.ros2 import Ros2Participant, msgs

    peer = Peer(tmp_path / "graph.log", domain, "--graph")
    dp = Ros2Participant(node_name="gazesel_test")
    try:
        dp.open()
        node = dp.node("gazesel_robot", "/robot_0")
        cmd = node.publisher("/cmd_vel", msgs.Twist)
        odom = node.subscribe("/odom", msgs.Odometry, lambda m: None)
        tracked = dp.publisher("/robot_0/humans/faces/tracked", msgs.IdsList)  # the default node's
        gid = dp.gid.hex()
        want = {"/robot_0/gazesel_robot": ([odom.gid.hex()], [cmd.gid.hex()]),
                "/gazesel_test": ([], [tracked.gid.hex()])}
        _wait(lambda: _last_nodes(peer, gid) == want, 10, "the two nodes with their endpoints")
        pubs = _wait(lambda: (p := _endpoints(peer, "publication", gid)) and len(p) >= 3 and p,
                     10, "gazesel's three writers in discovery")
        subs = _wait(lambda: _endpoints(peer, "subscription", gid), 10, "gazesel's reader in discovery")
    finally:
        dp.close()
        peer.stop()
    # the participant: its GID is the GUID discovery reports, its user data the rmw enclave
    parts = {r["participant"]: r for r in peer.records() if "participant" in r and "user_data" in r}
    assert parts[gid]["user_data"] == "enclave=/;"
    assert gid.endswith("000001c1")  # the participant's entity id
    # every endpoint the nodes list is one discovery reports, on the right topic
    by_topic = {p["topic"]: g for g, p in pubs.items()}
    assert by_topic["rt/cmd_vel"] == cmd.gid.hex()
    assert by_topic["rt/robot_0/humans/faces/tracked"] == tracked.gid.hex()
    assert {s["topic"]: g for g, s in subs.items()} == {"rt/odom": odom.gid.hex()}  # nothing reads ros_discovery_info
    # ros_discovery_info: rmw's topic, type and QoS, in no node
    info_pub = [p for p in pubs.values() if p["topic"] == "ros_discovery_info"]
    assert len(info_pub) == 1
    assert info_pub[0]["type"] == "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"
    assert (info_pub[0]["reliable"], info_pub[0]["transient_local"], info_pub[0]["depth"]) == (True, True, 1)
    assert info_pub[0]["guid"] not in {g for r, w in want.values() for g in r + w}
    # the type hashes in the user data are rosidl's, as the Jazzy wheels ship them
    for p in list(pubs.values()) + list(subs.values()):
        if p["type"] in JAZZY_HASHES:
            assert p["user_data"] == f"typehash={JAZZY_HASHES[p['type']]};", p["topic"]
        else:
            assert p["user_data"].startswith("typehash=RIHS01_") and len(p["user_data"]) == 81, p
    assert {p["type"] for p in pubs.values()} >= {"geometry_msgs::msg::dds_::Twist_",
                                                 "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"}
    assert [s["user_data"] for s in subs.values()] == [f"typehash={JAZZY_HASHES['nav_msgs::msg::dds_::Odometry_']};"]


def test_the_graph_follows_endpoints_and_nodes_and_is_disposed_when_the_participant_closes(tmp_path, domain):
    from gazesel.ros2 import Ros2Participant, msgs

    peer = Peer(tmp_path / "graph.log", domain, "--graph")
    dp = Ros2Participant()
    try:
        dp.open()
        gid = dp.gid.hex()
        node = dp.node("gazesel_server")
        _wait(lambda: _last_nodes(peer, gid) == {"/gazesel_server": ([], [])}, 10, "the empty node")
        pub = node.publisher("/gazesel/selection", msgs.String)
        _wait(lambda: _last_nodes(peer, gid) == {"/gazesel_server": ([], [pub.gid.hex()])}, 10, "the new writer")
        sub = node.subscribe("/odom", msgs.Odometry, lambda m: None)
        _wait(lambda: _last_nodes(peer, gid) == {"/gazesel_server": ([sub.gid.hex()], [pub.gid.hex()])}, 10,
              "the new reader")
        other = dp.node("gazesel_robot", "/robot_0")
        _wait(lambda: len(_last_nodes(peer, gid) or {}) == 2, 10, "the second node")
        pub.close()
        _wait(lambda: _last_nodes(peer, gid) == {"/gazesel_server": ([sub.gid.hex()], []),
                                                 "/robot_0/gazesel_robot": ([], [])}, 10, "the writer gone")
        node.close()  # its reader goes with it
        _wait(lambda: _last_nodes(peer, gid) == {"/robot_0/gazesel_robot": ([], [])}, 10, "the node gone")
        assert sub.matched() == 0 and not node.is_open and other.is_open
        with pytest.raises(ConnectionError):
            node.publisher("/x", msgs.String)
        with pytest.raises(ValueError):
            dp.node("gazesel_robot", "/robot_0")  # a participant holds a name once
        n_before = len(_infos(peer, gid))
        t_close = time.monotonic()
        dp.close()
        # the last word lists no node, then the instance is disposed (no writer left)
        _wait(lambda: [r for r in peer.records() if r.get("info_state", r.get("state")) in (DISPOSED, NO_WRITERS)],
              5, "the dispose")
        assert time.monotonic() - t_close < 2.0
        infos = _infos(peer, gid)
        assert len(infos) > n_before and _nodes(infos[-1]) == {}
        assert not other.is_open and not dp.is_open
    finally:
        dp.close()
        peer.stop()


def test_hostile_ros_discovery_info_changes_nothing_and_nothing_reads_it(tmp_path, domain):
    from gazesel.ros2 import Ros2Participant, msgs

    peer = Peer(tmp_path / "graph.log", domain, "--graph", "--graph-garbage", "5")
    dp = Ros2Participant()
    got: list[object] = []
    try:
        dp.open()
        gid = dp.gid.hex()
        node = dp.node("gazesel_robot")
        sub = node.subscribe("/chatter", msgs.String, got.append)
        _wait(lambda: any("garbage" in r for r in peer.records()), 10, "the peer's garbage")
        # gazesel keeps announcing, and its own topics work, after the garbage
        pub = node.publisher("/chatter", msgs.String)
        _wait(lambda: _last_nodes(peer, gid) == {"/gazesel_robot": ([sub.gid.hex()], [pub.gid.hex()])}, 10,
              "the update after the garbage")
        _wait(lambda: pub.matched() >= 1, 5, "the local match")
        pub.publish(msgs.String("still here"))
        _wait(lambda: got, 5, "a sample on gazesel's own topic")
        assert sub.rejected == 0
        subs = _endpoints(peer, "subscription", gid)
        assert [s["topic"] for s in subs.values()] == ["rt/chatter"]  # no reader of ros_discovery_info
        assert [n.fqn for n in dp.nodes()] == ["/gazesel_robot"]  # the intruder's claims are not ours
    finally:
        dp.close()
        peer.stop()
    assert any(r.get("info", {}).get("node_entities_info_seq", [{}])[0].get("node_name") == "intruder"
               for r in peer.records() if "info" in r and r["info"]["node_entities_info_seq"])  # it was sent


def test_the_components_are_the_nodes_a_ros_user_expects(tmp_path, domain):
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    from gazesel.hw import Ros2Base
    from gazesel.ros2 import Ros2Participant, msgs
    from gazesel.ros2.rep155 import Rep155Publisher
    from gazesel.ros2.selection import SelectionPublisher

    peer = Peer(tmp_path / "graph.log", domain, "--graph")
    base_side = DomainParticipant(domain)  # a base's /cmd_vel subscription, so the driver connects
    cmd_reader = DataReader(base_side, Topic(base_side, "rt/cmd_vel", msgs.Twist))
    server = Ros2Participant()
    robot = Ros2Participant()
    base = Ros2Base(node_namespace="/robot_0", connect_timeout=5.0)
    try:
        server.open()
        robot.open()
        sel = SelectionPublisher(server)
        sel.open()
        rep = Rep155Publisher(robot, "robot_0", (640, 480))
        rep.open()
        root = Rep155Publisher(robot, "robot-1", (640, 480), namespace="/")
        root.open()
        base.connect()
        assert base._dp is not None
        base_gid = base._dp.gid.hex()
        _wait(lambda: _last_nodes(peer, server.gid.hex()) is not None
              and set(_last_nodes(peer, server.gid.hex()) or {}) == {"/gazesel_server"}, 10, "/gazesel_server")
        _wait(lambda: set(_last_nodes(peer, robot.gid.hex()) or {}) == {"/robot_0/gazesel_robot", "/gazesel_robot"},
              10, "the REP-155 nodes")
        nodes = _wait(lambda: _last_nodes(peer, base_gid), 10, "the base's node")
        assert set(nodes) == {"/robot_0/gazesel_base"}
        readers, writers = nodes["/robot_0/gazesel_base"]
        assert writers == [base._pub.gid.hex()] and readers == [base._sub.gid.hex()]
        # every endpoint of the components belongs to one node
        for dpart in (server, robot):
            g = dpart.gid.hex()
            pubs = _wait(lambda g=g: _endpoints(peer, "publication", g), 10, "the writers")
            owned = {w for r, ws in (_last_nodes(peer, g) or {}).values() for w in ws}
            assert {k for k, p in pubs.items() if p["topic"] != "ros_discovery_info"} <= owned
        sel.close()
        _wait(lambda: _last_nodes(peer, server.gid.hex()) == {}, 10, "the server's node gone on close")
        base.close()  # its own participant: the node's last word is no node, then the participant goes
        _wait(lambda: any(r.get("participant_gone") == base_gid for r in peer.records()), 10,
              "the base's participant gone")
        assert _last_nodes(peer, base_gid) == {}
    finally:
        base.close()
        server.close()
        robot.close()
        del cmd_reader
        base_side.__del__()
        peer.stop()


def test_node_names_and_the_bookkeeping():
    from gazesel.ros2.graph import NodeGraph, endpoint_user_data, gid_bytes, participant_user_data

    assert node_fqn("/", "gazesel_server") == "/gazesel_server"
    assert node_fqn("/robot_0", "gazesel_robot") == "/robot_0/gazesel_robot"
    for bad in ("", "0robot", "a/b", "a__b", "a-b", "x" * 256, None):
        with pytest.raises(ValueError):
            check_node_name(bad)
    assert check_node_name("x" * 255) == "x" * 255
    assert participant_user_data() == b"enclave=/;"
    assert endpoint_user_data("RIHS01_ab") == b"typehash=RIHS01_ab;"
    with pytest.raises(ValueError):
        endpoint_user_data("a;b")
    g = NodeGraph(bytes(range(16)))
    a = g.add_node("a")
    b = g.add_node("b", "/ns")
    with pytest.raises(ValueError):
        g.add_node("a")
    with pytest.raises(ValueError):
        g.add_node("c", "/" + "n" * 256)  # string<=256
    g.add_writer(a, b"\x01" * 16)
    g.add_reader(b, b"\x02" * 16)
    with pytest.raises(ValueError):
        g.add_reader(a, b"\x01" * 16)  # one owner per endpoint
    with pytest.raises(KeyError):
        g.add_writer("/nobody", b"\x03" * 16)
    with pytest.raises(ValueError):
        gid_bytes(b"\x00" * 24)  # Humble's 24-byte GIDs are not Jazzy's
    m = g.message()
    assert bytes(m.gid.data) == bytes(range(16))
    assert [(n.node_namespace, n.node_name) for n in m.node_entities_info_seq] == [("/", "a"), ("/ns", "b")]
    assert [bytes(x.data) for x in m.node_entities_info_seq[0].writer_gid_seq] == [b"\x01" * 16]
    assert g.remove_endpoint(b"\x01" * 16) and not g.remove_endpoint(b"\x01" * 16)
    g.remove_node(b)
    assert g.nodes() == [("/", "a")] and g.endpoints(a) == ([], [])
    # the sample's bytes decode with rosbags' Jazzy rmw_dds_common, field for field
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    back: Any = ts.deserialize_cdr(g.message().serialize(), "rmw_dds_common/msg/ParticipantEntitiesInfo")
    assert bytes(back.gid.data) == bytes(range(16))
    assert [(n.node_namespace, n.node_name) for n in back.node_entities_info_seq] == [("/", "a")]
