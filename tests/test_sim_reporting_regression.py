"""The move of the robot-side reporting logic into gazesel.reporting changed no outcome.

``EXPECTED`` was recorded with the simulation's OWN per-robot loop (``hold_missed``, the
``max_jump`` check and ``_average_poses`` inline in gazesel/sim/run.py at commit b266d0c),
before that logic became :class:`gazesel.reporting.ScoreReporter`, by running
``gazesel.sim.run(paper_scenarios()[k], seed=s, noise="paper", method=m, record=False)`` for
``k`` in a-f, ``s`` in 0-1 and ``m`` the two methods of that commit (``OLD_GAZESEL`` below
is that commit's ``GAZESEL_METHOD``, spelled out so that later tuning of the default does
not move this check). Columns: scenario, seed, method, success, selection_changes, flicker,
time_to_first_correct (s, rounded to 0.1; ``None``: never correct). If the simulator's
world or sensor model changes on purpose, re-record the table and say so here.
"""

from __future__ import annotations

import pytest

from gazesel.sim import PAPER_METHOD, Method, paper_scenarios, run

pytestmark = pytest.mark.slow

OLD_GAZESEL = Method(
    "gazesel", order="mask", threshold=80.0, smoothing=True, angular_acceleration_std=0.3,
    server_hysteresis=10.0, identity_hysteresis=5.0, identity_window=15, remove_after=10, hold_missed=True,
    max_jump=0.6, pose_average=3.0, ego_motion=True,
)

EXPECTED = [
    ('a', 0, 'paper', True, 122, 119, 0.6),
    ('a', 0, 'gazesel', True, 2, 0, 8.6),
    ('a', 1, 'paper', True, 120, 119, 0.4),
    ('a', 1, 'gazesel', False, 1, 0, None),
    ('b', 0, 'paper', True, 139, 138, 0.4),
    ('b', 0, 'gazesel', False, 7, 0, None),
    ('b', 1, 'paper', False, 138, 129, 1.7),
    ('b', 1, 'gazesel', True, 1, 0, 0.4),
    ('c', 0, 'paper', False, 127, 126, 0.4),
    ('c', 0, 'gazesel', False, 6, 3, 8.8),
    ('c', 1, 'paper', False, 133, 131, 0.5),
    ('c', 1, 'gazesel', True, 1, 0, 0.4),
    ('d', 0, 'paper', True, 131, 128, 0.6),
    ('d', 0, 'gazesel', True, 11, 8, 1.8),
    ('d', 1, 'paper', True, 117, 116, 0.4),
    ('d', 1, 'gazesel', True, 3, 1, 1.9),
    ('e', 0, 'paper', True, 132, 123, 1.2),
    ('e', 0, 'gazesel', True, 5, 1, 9.1),
    ('e', 1, 'paper', True, 137, 136, 0.4),
    ('e', 1, 'gazesel', True, 2, 1, 0.4),
    ('f', 0, 'paper', True, 132, 128, 0.9),
    ('f', 0, 'gazesel', False, 12, 4, 10.8),
    ('f', 1, 'paper', False, 143, 141, 0.5),
    ('f', 1, 'gazesel', False, 11, 10, 0.4),
]


@pytest.mark.parametrize("scenario", sorted({row[0] for row in EXPECTED}))
def test_outcomes_match_the_recording_before_the_refactor(scenario):
    scs = paper_scenarios()
    methods = {"paper": PAPER_METHOD, "gazesel": OLD_GAZESEL}
    for key, seed, method, success, changes, flicker, first in EXPECTED:
        if key != scenario:
            continue
        o = run(scs[key], seed=seed, noise="paper", method=methods[method], record=False)
        got = (key, seed, method, o.success, o.selection_changes, o.flicker,
               None if o.time_to_first_correct is None else round(o.time_to_first_correct, 1))
        assert got == (key, seed, method, success, changes, flicker, first)
