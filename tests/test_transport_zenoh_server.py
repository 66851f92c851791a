"""The Zenoh server endpoint's report channel: order, bounded waits, settings (loopback only)."""

from __future__ import annotations

import time

import pytest

from gazesel.fleet.transport import Event, ZenohConfig, ZenohTransport

from fleet_helpers import endpoint, free_port


@pytest.mark.network
def test_reports_arrive_in_order_and_an_empty_wait_is_bounded():
    ep = endpoint(free_port())
    server_t = ZenohTransport(ZenohConfig.for_server(ep))
    robot_t = ZenohTransport(ZenohConfig.for_robot(ep))
    try:
        server_t.open()
        srv = server_t.server("lab", capacity=64, poll=0.002)
        srv.open()
        robot_t.open(wait=5)
        rob = robot_t.robot("lab", "r1")
        rob.open()
        events: list[Event] = []
        deadline = time.monotonic() + 5.0
        while not any(e.kind == "alive" for e in events) and time.monotonic() < deadline:
            ev = srv.recv(0.05)
            if ev is not None:
                events.append(ev)
        assert [e.kind for e in events] == ["alive"] and events[0].robot == "r1"
        for k in range(20):
            rob.send_report(bytes([k]) * 100)
            time.sleep(0.005)  # 200 Hz, above any robot's report rate; a burst may be dropped whole when starved
        got: list[Event] = []
        deadline = time.monotonic() + 5.0
        while len(got) < 20 and time.monotonic() < deadline:
            ev = srv.recv(0.05)
            if ev is not None:
                got.append(ev)
        # Reports are latest-wins data: the robots' publishers use Zenoh's "drop" congestion
        # control, so a starved machine may drop some; what arrives arrives once, in order.
        assert all((e.kind, e.robot, e.size) == ("report", "r1", 100) for e in got)
        ks = [e.payload[0] for e in got]
        assert ks == sorted(set(ks)) and set(ks) <= set(range(20))
        assert len(ks) >= 10, f"only {len(ks)} of 20 reports arrived: {ks}"
        t0 = time.monotonic()
        assert srv.recv(0.05) is None
        assert 0.04 <= time.monotonic() - t0 < 1.0
        assert srv.recv(0.0) is None
        rob.close()
        robot_t.close()
        deadline = time.monotonic() + 5.0
        ev = None
        while ev is None and time.monotonic() < deadline:
            ev = srv.recv(0.05)
        assert ev is not None and (ev.kind, ev.robot) == ("gone", "r1")
        srv.close()
        srv.close()  # idempotent
    finally:
        robot_t.close()
        server_t.close()


@pytest.mark.parametrize("kw, error, words", [
    (dict(capacity=0), ValueError, "capacity: expected an integer >= 1, got 0"),
    (dict(capacity=True), TypeError, "capacity: expected an integer >= 1, got bool"),
    (dict(poll=0.0), ValueError, "poll"), (dict(poll=1.0), ValueError, "poll"),
])
def test_bad_channel_settings_are_named(kw, error, words):
    t = ZenohTransport(ZenohConfig.for_server(endpoint(free_port())))
    with pytest.raises(error, match=words):
        t.server("lab", **kw)


@pytest.mark.network
def test_a_close_from_another_thread_ends_a_waiting_recv():
    import threading

    t = ZenohTransport(ZenohConfig.for_server(endpoint(free_port())))
    try:
        t.open()
        srv = t.server("lab")
        srv.open()
        out = []
        th = threading.Thread(target=lambda: out.append(srv.recv(None)))
        th.start()
        time.sleep(0.05)
        srv.close()
        th.join(2.0)
        assert not th.is_alive() and out == [None]
    finally:
        t.close()
