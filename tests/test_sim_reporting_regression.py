"""A golden record of outcomes for refactors that should change none.

``EXPECTED`` was first recorded with the simulation's own per-robot loop (``hold_missed``, the
``max_jump`` check and ``_average_poses`` inline in gazesel/sim/run.py at commit b266d0c), to
show that moving that logic into :class:`gazesel.fleet.reporter.ScoreReporter` changed no outcome.
Issue 18 then changed, on purpose, where a trial's noise comes from (its seed and scenario,
one stream per robot and noise component: gazesel.sim.streams), which changes every noisy
outcome; the table was re-recorded at that change, with the reporting code unchanged, by
running ``gazesel.sim.run(paper_scenarios()[k], seed=s, noise="paper", method=m,
record=False)`` for ``k`` in a-f, ``s`` in 0-1 and ``m`` the two methods below
(``OLD_GAZESEL`` is commit b266d0c's ``GAZESEL_METHOD``, spelled out so that later tuning of
the default does not move this check). Columns: scenario, seed, method, success,
selection_changes, flicker, time_to_first_correct (s, rounded to 0.1; ``None``: never
correct). A refactor of the robot loop must leave it as it is; if the simulator's world,
sensor model or seeding changes on purpose, re-record the table and say so here.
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
    ('a', 0, 'paper', True, 133, 132, 0.4),
    ('a', 0, 'gazesel', True, 3, 2, 0.4),
    ('a', 1, 'paper', True, 135, 134, 0.4),
    ('a', 1, 'gazesel', True, 1, 0, 0.4),
    ('b', 0, 'paper', True, 137, 136, 0.4),
    ('b', 0, 'gazesel', False, 10, 9, 0.4),
    ('b', 1, 'paper', True, 141, 139, 0.5),
    ('b', 1, 'gazesel', True, 2, 0, 0.5),
    ('c', 0, 'paper', False, 131, 127, 0.7),
    ('c', 0, 'gazesel', True, 1, 0, 0.4),
    ('c', 1, 'paper', False, 123, 115, 1.2),
    ('c', 1, 'gazesel', True, 1, 0, 0.4),
    ('d', 0, 'paper', True, 119, 118, 0.4),
    ('d', 0, 'gazesel', False, 2, 1, 0.4),
    ('d', 1, 'paper', True, 126, 123, 0.6),
    ('d', 1, 'gazesel', True, 11, 8, 2.4),
    ('e', 0, 'paper', True, 141, 136, 0.9),
    ('e', 0, 'gazesel', True, 2, 0, 1.1),
    ('e', 1, 'paper', True, 147, 145, 0.5),
    ('e', 1, 'gazesel', True, 12, 10, 0.7),
    ('f', 0, 'paper', True, 135, 132, 1.2),
    ('f', 0, 'gazesel', False, 11, 9, 3.4),
    ('f', 1, 'paper', False, 121, 120, 0.4),
    ('f', 1, 'gazesel', False, 9, 5, 7.0),
]


@pytest.mark.parametrize("scenario", sorted({row[0] for row in EXPECTED}))
def test_outcomes_match_the_golden_record(scenario):
    scs = paper_scenarios()
    methods = {"paper": PAPER_METHOD, "gazesel": OLD_GAZESEL}
    for key, seed, method, success, changes, flicker, first in EXPECTED:
        if key != scenario:
            continue
        o = run(scs[key], seed=seed, noise="paper", method=methods[method], record=False)
        got = (key, seed, method, o.success, o.selection_changes, o.flicker,
               None if o.time_to_first_correct is None else round(o.time_to_first_correct, 1))
        assert got == (key, seed, method, success, changes, flicker, first)
