"""Transports: the in-process bus and Zenoh on loopback (127.0.0.1 only, bounded waits)."""

from __future__ import annotations

import time

import pytest

from gazesel.fleet.messages import DEFAULT_MAX_BYTES
from gazesel.fleet.nodes import RobotNode, ServerNode
from gazesel.fleet.server import SelectionServer
from gazesel.fleet.transport import (
    InProcessBus,
    NotConnected,
    ZenohConfig,
    ZenohTransport,
    alive_key,
    fleet_selection_key,
    scores_key,
    selection_key,
)

from fleet_helpers import endpoint, free_port
from paper_reference import IDENTITIES, ROBOTS, TABLE_III, TABLE_V


def test_key_layout():
    assert scores_key("lab", "r1") == "gazesel/lab/robot/r1/scores"
    assert selection_key("lab", "r1") == "gazesel/lab/robot/r1/selection"
    assert fleet_selection_key("lab") == "gazesel/lab/selection"
    assert alive_key("lab", "r1") == "gazesel/lab/alive/r1"
    with pytest.raises(ValueError, match="robot"):
        scores_key("lab", "r/*")


# ---------------------------------------------------------------------------- in-process


def test_in_process_delivery_order_liveliness_and_history():
    bus = InProcessBus()
    r1 = bus.robot("lab", "r1")
    r1.open()
    srv = bus.server("lab")
    other = bus.server("elsewhere")
    srv.open()
    other.open()
    ev = srv.recv(0)
    assert ev is not None and ev.kind == "alive"  # the token that was there before the server (history)
    r2 = bus.robot("lab", "r2")
    r2.open()
    r1.send_report(b"a")
    r2.send_report(b"b")
    r1.send_report(b"c")
    r2.close()
    got = []
    while (ev := srv.recv(0)) is not None:
        got.append((ev.kind, ev.robot, ev.payload))
    assert got == [("alive", "r2", b""), ("report", "r1", b"a"), ("report", "r2", b"b"),
                   ("report", "r1", b"c"), ("gone", "r2", b"")]
    assert other.recv(0) is None  # another fleet hears nothing
    srv.publish_selection("r1", b"sel")
    srv.publish_selection("r2", b"lost")  # r2 is gone: dropped
    sel = r1.recv(0)
    assert sel is not None and sel.payload == b"sel" and r1.recv(0) is None


def test_in_process_endpoints_must_be_open_and_close_is_idempotent():
    bus = InProcessBus()
    ep = bus.robot("lab", "r1")
    with pytest.raises(NotConnected, match="open"):
        ep.send_report(b"x")
    with pytest.raises(NotConnected):
        ep.recv(0)
    with ep, pytest.raises(NotConnected, match="already"):
        bus.robot("lab", "r1").open()
    ep.close()
    ep.close()
    assert not ep.is_open


def test_in_process_oversized_frames_are_dropped_unread():
    bus = InProcessBus(max_bytes=100)
    srv, r = bus.server("lab"), bus.robot("lab", "r1")
    srv.open()
    r.open()
    srv.recv(0)
    r.send_report(b"x" * 101)
    ev = srv.recv(0)
    assert ev is not None and (ev.kind, ev.payload, ev.size) == ("oversized", b"", 101)


# ---------------------------------------------------------------------------- Zenoh configuration


def test_zenoh_config_is_explicit():
    cfg = ZenohConfig.for_server("tcp/127.0.0.1:7447")
    items = dict(cfg.items())
    assert items["mode"] == '"peer"' and items["scouting/multicast/enabled"] == "false"
    assert items["listen/endpoints"] == '["tcp/127.0.0.1:7447"]'
    assert int(items["transport/link/tx/lease"]) <= 1000  # a hung robot is noticed within 2 s
    rob = dict(ZenohConfig.for_robot("tcp/127.0.0.1:7447").items())
    assert rob["mode"] == '"client"' and '"period_init_ms": 100' in rob["connect/retry"]
    cfg.to_zenoh()  # Zenoh accepts every key


@pytest.mark.parametrize(
    "kw, words",
    [(dict(mode="server"), "mode"), (dict(listen=("127.0.0.1:7447",)), "listen"),
     (dict(mode="client"), "connect"), (dict(lease_ms=0), "lease_ms"), (dict(connect=("tcp/ a",)), "connect")],
)
def test_bad_zenoh_settings_are_named(kw, words):
    with pytest.raises(ValueError, match=words):
        ZenohConfig(**kw)


def test_zenoh_use_before_open_raises_not_connected():
    t = ZenohTransport(ZenohConfig.for_server(endpoint(free_port())))
    with pytest.raises(NotConnected, match="open"):
        t.server("lab").open()
    t.close()
    t.close()


def test_a_client_without_a_server_gives_up_after_its_wait():
    t = ZenohTransport(ZenohConfig.for_robot(endpoint(free_port())))
    start = time.monotonic()
    with pytest.raises(NotConnected, match="cannot open"):
        t.open(wait=0.5)
    assert time.monotonic() - start < 5.0


# ---------------------------------------------------------------------------- Zenoh on loopback


def _wait(pred, timeout: float, step) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        step()
        if pred():
            return True
    return False


@pytest.mark.network
def test_zenoh_fleet_on_loopback_gives_table_v_and_notices_a_robot_leaving():
    ep = endpoint(free_port())
    server_t = ZenohTransport(ZenohConfig.for_server(ep))
    robot_ts = [ZenohTransport(ZenohConfig.for_robot(ep)) for _ in ROBOTS]
    try:
        server_t.open()
        srv = SelectionServer("lab", liveliness=True)
        node = ServerNode(srv, server_t.server("lab"))
        node.open()
        robots = {}
        for r, t in zip(ROBOTS, robot_ts, strict=True):
            t.open(wait=5)
            robots[r] = RobotNode(r, t.robot("lab", r), fleet="lab")
            robots[r].open()

        def step():
            for r, n in robots.items():
                if n.endpoint.is_open:
                    n.report(ROBOTS, IDENTITIES, TABLE_III[r])
            node.step(0.02)

        assert _wait(lambda: len(srv.selection.as_dict()) == 3, 10.0, step), srv.counters.as_dict()
        assert {h: r for r, h in srv.selection.as_dict().items()} == TABLE_V
        want = {v: k for k, v in TABLE_V.items()}
        # each robot's own message: the belief server may have told a robot "nobody" before (the
        # live robots changed while it was still gathering evidence), so wait for the selection
        assert _wait(lambda: all(n.poll() is not None and n.assignment is not None and n.assignment.identity == want[r]
                                 for r, n in robots.items()), 5.0, step)
        for r, n in robots.items():
            assert n.assignment is not None and n.assignment.identity == want[r]
        # a robot that closes its session drops its token: it leaves at once, not after the TTL
        robot_ts[2].close()
        t0 = time.monotonic()
        assert _wait(lambda: "robot_2" not in srv.selection.alive, 5.0, step)
        assert time.monotonic() - t0 < 1.0
        assert srv.counters.rejected_total == 0
    finally:
        for t in robot_ts:
            t.close()
        server_t.close()


@pytest.mark.network
def test_zenoh_oversized_frames_are_counted_unread():
    ep = endpoint(free_port())
    server_t = ZenohTransport(ZenohConfig.for_server(ep), max_bytes=4096)
    robot_t = ZenohTransport(ZenohConfig.for_robot(ep))
    try:
        server_t.open()
        srv = SelectionServer("lab", liveliness=True)
        node = ServerNode(srv, server_t.server("lab"))
        node.open()
        robot_t.open(wait=5)
        rep = robot_t.robot("lab", "r1")
        rep.open()
        big = b"\xc1" * (DEFAULT_MAX_BYTES + 10)

        def step():
            rep.send_report(big)
            node.step(0.05)

        assert _wait(lambda: srv.counters.rejected["oversized"] > 0, 5.0, step)
        assert srv.counters.rejected["malformed"] == 0  # never parsed
    finally:
        robot_t.close()
        server_t.close()


def test_a_zenoh_config_file_is_read_and_the_explicit_settings_go_over_it(tmp_path):
    f = tmp_path / "tls.json5"
    f.write_text('{ mode: "router", transport: { link: { tls: { root_ca_certificate: "/nonexistent/ca.pem",'
                 ' enable_mtls: true } } } }')
    cfg = ZenohConfig(mode="peer", listen=("tls/127.0.0.1:7447",), config_file=str(f))
    conf = cfg.to_zenoh()  # accepted by Zenoh
    assert conf.get_json("mode") == '"peer"'  # the explicit mode wins over the file's
    assert conf.get_json("transport/link/tls/enable_mtls") == "true"  # the file's TLS settings stay
    assert conf.get_json("listen/endpoints") == '["tls/127.0.0.1:7447"]'
    assert conf.get_json("scouting/multicast/enabled") == "false"
    bad = tmp_path / "bad.json5"
    bad.write_text("{ not json5")
    with pytest.raises(ValueError, match="config_file"):
        ZenohConfig(mode="peer", config_file=str(bad)).to_zenoh()
    with pytest.raises(ValueError, match="config_file"):
        ZenohConfig(mode="peer", config_file=str(tmp_path / "missing.json5")).to_zenoh()


def test_zenoh_errors_are_one_line_without_the_rust_source_location():
    """A connection error names what failed and where it connected, not a path in Zenoh's build."""
    pytest.importorskip("zenoh", reason="the 'fleet' extra (eclipse-zenoh) is not installed")
    from gazesel.fleet.transport.zenoh_transport import NotConnected, ZenohConfig, ZenohTransport

    t = ZenohTransport(ZenohConfig(mode="peer", listen=("tcp/127.0.0.1:notaport",)))
    with pytest.raises(NotConnected) as info:
        t.open(wait=0.2)
    text = str(info.value)
    assert text.startswith("cannot open a Zenoh peer session (tcp/127.0.0.1:notaport): ") and "port" in text
    assert ".rs:" not in text and ".cargo" not in text and "\n" not in text
    with pytest.raises(ValueError) as bad_file:
        ZenohConfig(config_file="/nonexistent/zenoh.json5").to_zenoh()
    assert ".rs:" not in str(bad_file.value)


def test_error_text_drops_every_rust_location_and_keeps_the_message():
    from gazesel._zenoh import error_text

    exc = RuntimeError("Unable to connect. Timeout! at /root/.cargo/git/x/zenoh/src/net/orchestrator.rs:388.")
    assert error_text(exc) == "Unable to connect. Timeout!"
    assert error_text(RuntimeError("a at /a/b.rs:1:2 b at c.rs:9")) == "a b"
    assert error_text(RuntimeError("plain text")) == "plain text"
