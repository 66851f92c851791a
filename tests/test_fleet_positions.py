"""Face positions travel with the reports; the server hands the selecting person's mean
world position to the robot they selected (how an unseen person is approached, Eq 7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gazesel.fleet.messages import (
    Assignment,
    MessageError,
    ScoreReport,
    SelectionUpdate,
    decode_report,
    decode_selection,
    encode_report,
    encode_selection,
)
from gazesel.fleet.server import SelectionServer, ServerConfig

import paper_reference as ref


def position(entry: Assignment | None) -> tuple[float, float] | None:
    """The position an assignment carries; the assignment must be there."""
    assert entry is not None
    return entry.position


def report(robot, scores, positions=None, seq=1, stamp=0.0):
    return ScoreReport(fleet="lab", robot=robot, seq=seq, stamp=stamp, robots=tuple(ref.ROBOTS),
                       identities=tuple(ref.IDENTITIES), scores=np.array(scores, float), positions=positions)


def test_positions_round_trip_on_the_wire_and_as_dicts():
    rep = report("robot_1", ref.TABLE_III["robot_1"], {"Mary": (1.5, -0.25), "Bill": [2.0, 0.5]})
    back = decode_report(encode_report(rep))
    assert back.positions is not None
    assert back == rep and dict(back.positions) == {"Mary": (1.5, -0.25), "Bill": (2.0, 0.5)}
    assert ScoreReport.from_dict(rep.to_dict()) == rep
    plain = report("robot_2", ref.TABLE_III["robot_2"])
    assert decode_report(encode_report(plain)).positions is None and "positions" not in plain.to_dict()
    upd = SelectionUpdate("lab", 3, 1.0, (Assignment("robot_0", "Mary", 94.0, (1.0, 2.0)),
                                         Assignment("robot_1", None, None)), ("robot_0", "robot_1"))
    assert decode_selection(encode_selection(upd)) == upd
    assert SelectionUpdate.from_dict(upd.to_dict()) == upd
    assert upd.to_dict()["selection"][0]["position"] == [1.0, 2.0]


@pytest.mark.parametrize("positions, exc, match", [
    ({"Zoe": (0, 0)}, ValueError, "positions: 'Zoe' is not one of the report's identities"),
    ({"Mary": (0, math.nan)}, ValueError, r"positions\['Mary'\]\[1\]"),
    ({"Mary": (0, 1, 2)}, ValueError, r"positions\['Mary'\]: expected a world position \(x, y\)"),
    ([(0, 1)], TypeError, "positions: expected a mapping"),
])
def test_bad_positions_are_refused(positions, exc, match):
    with pytest.raises(exc, match=match):
        report("robot_0", ref.TABLE_III["robot_0"], positions)
    with pytest.raises(ValueError, match="a position without an identity"):
        Assignment("robot_0", None, None, (0.0, 0.0))


def test_bad_positions_on_the_wire_are_a_message_error():
    import msgpack

    good = encode_report(report("robot_0", ref.TABLE_III["robot_0"], {"Mary": (1.0, 1.0)}))
    frame = msgpack.unpackb(good, raw=False)
    body = msgpack.unpackb(frame["body"], raw=False)
    body["positions"] = {"Mary": ["x", 1.0]}
    frame["body"] = msgpack.packb(body, use_bin_type=True)
    with pytest.raises(MessageError, match="report body: positions"):
        decode_report(msgpack.packb(frame, use_bin_type=True))


def test_the_server_forwards_the_mean_position_of_the_selecting_person():
    now = [0.0]
    server = SelectionServer("lab", ServerConfig(decision="score"), clock=lambda: now[0])  # selects at once
    # robot_0 and robot_1 see Mary and Andy, robot_1 and robot_2 see Bill (Table III)
    server.submit(report("robot_0", ref.TABLE_III["robot_0"], {"Mary": (2.0, 0.0), "Andy": (2.0, 1.0)}))
    server.submit(report("robot_1", ref.TABLE_III["robot_1"],
                         {"Mary": (2.2, 0.2), "Andy": (2.0, 1.2), "Bill": (1.8, 3.0)}))
    server.submit(report("robot_2", ref.TABLE_III["robot_2"], {"Bill": (2.0, 3.2)}))
    sel = server.selection
    assert sel.as_dict() == {v: k for k, v in ref.TABLE_V.items()}
    where = {e.robot: e.position for e in sel.entries}
    assert where["robot_0"] == pytest.approx((2.1, 0.1))  # Mary, seen by two robots
    assert where["robot_2"] == pytest.approx((2.0, 1.1))  # Andy: robot_2 itself cannot see him
    assert where["robot_1"] == pytest.approx((1.9, 3.1))  # Bill
    # the position follows a moving person without a change of selection
    now[0] = 0.1
    server.submit(report("robot_0", ref.TABLE_III["robot_0"], {"Mary": (3.0, 0.0), "Andy": (2.0, 1.0)},
                         seq=2, stamp=0.1))
    assert position(server.selection.entry("robot_0")) == pytest.approx((2.6, 0.1))
    # when the robot that reported a position expires (robot_2, TTL 1 s), it no longer counts
    now[0] = 1.15
    server.submit(report("robot_0", ref.TABLE_III["robot_0"], {"Mary": (3.0, 0.0)}, seq=3, stamp=1.15))
    server.submit(report("robot_1", ref.TABLE_III["robot_1"], {"Bill": (1.8, 3.0)}, seq=2, stamp=1.15))
    sel = server.selection
    assert sel.alive == ("robot_0", "robot_1")
    assert sel.as_dict() == {"robot_0": "Mary", "robot_1": "Bill"}
    assert position(sel.entry("robot_1")) == pytest.approx((1.8, 3.0))
    assert position(sel.entry("robot_0")) == pytest.approx((3.0, 0.0))


class _Inbox:
    """A robot endpoint stand-in: hands out queued selection frames."""

    def __init__(self):
        self.frames = []

    def recv(self, timeout):
        from gazesel.fleet.transport.base import Event

        return Event("selection", "robot_0", self.frames.pop(0)) if self.frames else None

    def send_report(self, payload):
        pass


def test_a_robot_keeps_the_latest_position_of_a_re_sent_selection():
    from gazesel.fleet.nodes import RobotNode

    inbox = _Inbox()
    node = RobotNode("robot_0", inbox, fleet="lab")
    node.report((), (), np.zeros((0, 0)))  # the server acknowledges this report in its selections

    def sel(seq, xy, identity="Mary"):
        return encode_selection(SelectionUpdate("lab", seq, 0.0, (Assignment("robot_0", identity, 90.0, xy),), (), 7,
                                                ack=(node.epoch, node.seq)))

    inbox.frames.append(sel(1, (2.0, 0.0)))
    assert len(node.poll()) == 1 and position(node.assignment) == (2.0, 0.0)
    inbox.frames.append(sel(1, (2.5, 0.5)))  # the server's periodic re-send: same seq, the person moved
    assert node.poll() == [] and position(node.assignment) == (2.5, 0.5)
    inbox.frames.append(sel(0, (9.0, 9.0)))  # an older seq is still ignored
    assert node.poll() == [] and position(node.assignment) == (2.5, 0.5)
