"""`gazesel replay` of liveliness tokens that go together (found by the live view's recording
test): a live server computes once for a batch of tokens (``set_alive(..., defer=True)``, as
ServerNode does), so the replay admits them deferred too and computes at the recorded update."""

from __future__ import annotations

import numpy as np
import pytest

from gazesel.fleet.messages import ScoreReport
from gazesel.fleet.recording import Recorder, replay
from gazesel.fleet.server import SelectionServer, ServerConfig

from paper_reference import IDENTITIES, ROBOTS, TABLE_III


@pytest.mark.parametrize("decision", ["score", "belief"])
def test_tokens_that_go_in_one_batch_replay_identically(decision, tmp_path):
    now = [100.0]
    s = SelectionServer("f", ServerConfig(decision=decision), clock=lambda: now[0])
    path = tmp_path / "run.mcap"
    with Recorder(path, s):
        for r in ROBOTS:
            s.set_alive(r, True, now=100.0)
        for k in range(20):
            now[0] = 100.0 + 0.05 * k
            for r in ROBOTS:
                s.submit(ScoreReport("f", r, k + 1, now[0], tuple(ROBOTS), tuple(IDENTITIES),
                                     np.array(TABLE_III[r], dtype=float)), now=now[0], defer=True)
            s.flush(now[0])
        now[0] += 0.01
        s.set_alive("robot_1", False, now=now[0], defer=True)  # two robots leave together
        s.set_alive("robot_2", False, now=now[0], defer=True)
        s.flush(now[0])
        s.tick(now[0])
    res = replay(path)
    assert res.ok, res.differences
    assert res.recorded_updates >= 2
