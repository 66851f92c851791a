"""SelectionServer says why it selects nobody: reports accepted while no robot can be selected
(no liveliness token, or reports that score only robots that are not alive) and reports
rejected for a clock skew each log one warning; counters are documented."""

from __future__ import annotations

import logging
import pydoc

import numpy as np
import pytest

from gazesel.fleet.messages import ScoreReport
from gazesel.fleet.server import NO_SELECTION_AFTER, REJECT_REASONS, SelectionServer, ServerConfig

from paper_reference import IDENTITIES, ROBOTS, TABLE_III

LOGGER = "gazesel.fleet.server"


class Clock:
    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def rep(robot, seq, stamp, scored=ROBOTS, rows=None):
    rows = TABLE_III[robot] if rows is None else rows
    return ScoreReport("lab", robot, seq, stamp, tuple(scored), tuple(IDENTITIES), np.asarray(rows, dtype=float))


def make(clock: Clock, **kw: object) -> SelectionServer:
    return SelectionServer("lab", ServerConfig(decision="score"), clock=clock, **kw)  # type: ignore[arg-type]


def feed(srv: SelectionServer, clock: Clock, seconds: float, robots=("robot_0", "robot_1"), scored=ROBOTS,
         score: float | None = None) -> None:
    """Every robot of ``robots`` reports every 0.1 s for ``seconds`` (stamped now): its rows of
    Table III, or ``score`` everywhere."""
    for _ in range(round(seconds * 10)):
        clock.t += 0.1
        for r in robots:
            rows = (np.full((len(scored), len(IDENTITIES)), score) if score is not None
                    else np.asarray([TABLE_III[r][ROBOTS.index(x)] for x in scored], dtype=float))
            assert srv.submit(rep(r, round(clock.t * 10), clock.t, scored, rows)) == "accepted"


def warnings_of(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == LOGGER and r.levelno == logging.WARNING]


def test_reports_without_liveliness_tokens_warn_once_and_again_after_a_recovery(caplog):
    clock = Clock()
    srv = make(clock)
    srv.set_alive("robot_9", True)  # tokens are in use, but not the reporting robots'
    caplog.set_level(logging.WARNING, LOGGER)
    feed(srv, clock, NO_SELECTION_AFTER - 0.5)
    assert warnings_of(caplog) == [] and srv.selection.seq == 0  # not yet 2 s
    feed(srv, clock, 4.0)
    said = warnings_of(caplog)
    assert len(said) == 1, said  # said once
    assert "nothing can be selected" in said[0] and "liveliness token" in said[0]
    assert "'robot_0', 'robot_1'" in said[0] and "liveliness=False" in said[0]
    srv.set_alive("robot_0", True)  # recovered
    feed(srv, clock, 1.0)
    assert srv.selection.as_dict() == {"robot_0": "Mary"} and len(warnings_of(caplog)) == 1
    srv.set_alive("robot_0", False)  # and failed again
    feed(srv, clock, 3.0)
    assert len(warnings_of(caplog)) == 2


def test_reports_that_score_only_robots_that_are_not_alive_warn_once(caplog):
    """Without liveliness: a camera reports scores for robots that send no reports of their own."""
    clock = Clock()
    srv = make(clock, liveliness=False)
    caplog.set_level(logging.WARNING, LOGGER)
    feed(srv, clock, 5.0, robots=("camera",), scored=("robot_1", "robot_2"), score=90.0)
    said = warnings_of(caplog)
    assert srv.selection.seq == 1 and srv.selection.as_dict() == {}  # 'camera' alive, nobody selected
    assert len(said) == 1, said
    assert "'robot_1', 'robot_2'" in said[0] and "not alive" in said[0] and "ttl=1 s" in said[0]


@pytest.mark.parametrize("liveliness", [True, False])
def test_a_working_fleet_says_nothing_even_when_nobody_is_selected(caplog, liveliness):
    clock = Clock()
    srv = make(clock, liveliness=liveliness)
    caplog.set_level(logging.WARNING, LOGGER)
    for r in ("robot_0", "robot_1"):
        srv.set_alive(r, True)
    feed(srv, clock, 5.0)
    assert srv.selection.as_dict() == {"robot_0": "Mary", "robot_1": "Bill"}
    feed(srv, clock, 5.0, score=10.0)  # nobody looks at a robot: legitimately nobody
    assert srv.selection.as_dict() == {}
    assert warnings_of(caplog) == []


def test_stale_reports_warn_once_naming_the_robot_and_the_skew(caplog):
    clock = Clock()
    srv = make(clock)
    caplog.set_level(logging.WARNING, LOGGER)
    for seq in range(1, 6):
        clock.t += 0.1
        assert srv.submit(rep("robot_0", seq, clock.t - 12.5)) == "stale"
    assert srv.submit(rep("robot_1", 1, clock.t + 3.0)) == "future"
    said = warnings_of(caplog)
    assert len(said) == 1, said  # then counted quietly, future ones too
    assert "'robot_0'" in said[0] and "stale" in said[0] and "-12.500 s" in said[0] and "max_age 1 s" in said[0]
    assert srv.counters.rejected["stale"] == 5 and srv.counters.rejected["future"] == 1


def test_a_future_report_names_a_positive_skew(caplog):
    clock = Clock()
    srv = make(clock, max_age=2.0)
    caplog.set_level(logging.WARNING, LOGGER)
    assert srv.submit(rep("robot_2", 1, clock.t + 30.25)) == "future"
    said = warnings_of(caplog)
    assert len(said) == 1 and "'robot_2'" in said[0] and "+30.250 s" in said[0] and "future" in said[0]


def test_help_lists_the_counters_and_every_key():
    text = pydoc.plain(pydoc.render_doc(SelectionServer))
    assert "counters" in text and "received = accepted + rejected_total +" in text
    for key in make(Clock()).counters.as_dict():
        assert f"``{key}``" in text, key
    assert all(reason in REJECT_REASONS for reason in make(Clock()).counters.rejected)


def test_received_is_accepted_plus_rejected_plus_superseded():
    clock = Clock()
    srv = make(clock)
    assert srv.submit(rep("robot_0", 1, clock.t)) == "accepted"
    assert srv.submit(rep("robot_0", 1, clock.t)) == "duplicate"
    assert srv.submit(rep("robot_1", 1, clock.t - 50.0)) == "stale"
    assert srv.count_rejection("malformed") == "malformed"
    c = srv.counters.as_dict()
    assert (c["received"], c["accepted"], srv.counters.rejected_total, c["superseded"]) == (4, 1, 3, 0)
    assert c["rejected"]["duplicate"] == c["rejected"]["stale"] == c["rejected"]["malformed"] == 1
