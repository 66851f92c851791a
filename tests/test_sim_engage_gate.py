"""Method.fleet_gate, the simulation's prototype of a server-side rule: a robot's report of an
identity is left out when the robots that reported it in the previous frame put it elsewhere."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazesel.sim import GAZESEL_METHOD, PAPER, Method, paper_scenarios, run
from gazesel.sim.run import _gate_reports

IDS = ("Ada", "Ben")


def _report(ada=None, ben=None, rows=2):
    scores = np.full((rows, 2), -1.0)
    pos = {}
    for c, (h, p) in enumerate((("Ada", ada), ("Ben", ben))):
        if p is not None:
            scores[:, c] = [90.0 + c, 10.0 + c]
            pos[h] = p
    return scores, pos


def test_a_name_on_another_face_is_left_out_and_the_rest_kept():
    accepted = {}
    # frame 1: robot 0 sees Ada at (1, 0); nobody else reported her before: accepted
    out = _gate_reports([_report(ada=(1.0, 0.0)), _report()], IDS, accepted, 0.5)
    assert out[0][1] == {"Ada": (1.0, 0.0)} and accepted == {"Ada": {0: (1.0, 0.0)}}
    # frame 2: robot 1 names "Ada" a face 0.8 m away (another person), and sees Ben
    out = _gate_reports([_report(ada=(1.1, 0.0)), _report(ada=(1.0, 0.8), ben=(2.0, 0.0))], IDS, accepted, 0.5)
    scores1, pos1 = out[1]
    assert pos1 == {"Ben": (2.0, 0.0)}
    np.testing.assert_array_equal(scores1[:, 0], [-1.0, -1.0])  # Ada's column left out
    np.testing.assert_array_equal(scores1[:, 1], [91.0, 11.0])  # Ben's kept
    assert out[0][1] == {"Ada": (1.1, 0.0)}  # robot 0 is compared with nobody else: kept
    assert accepted == {"Ada": {0: (1.1, 0.0)}, "Ben": {1: (2.0, 0.0)}}
    # frame 3: robot 1 now puts Ada within 0.5 m of robot 0's last (1.1, 0): accepted
    out = _gate_reports([_report(ada=(1.2, 0.0)), _report(ada=(1.4, 0.3))], IDS, accepted, 0.5)
    assert out[1][1] == {"Ada": (1.4, 0.3)} and set(accepted["Ada"]) == {0, 1}


def test_the_gate_compares_with_the_mean_of_the_others_and_never_changes_its_input():
    accepted = {"Ada": {0: (0.0, 0.0), 1: (1.0, 0.0)}}
    rep = _report(ada=(0.5, 0.45))
    before = rep[0].copy()
    out = _gate_reports([_report(), _report(), rep], IDS, accepted, 0.5)  # mean (0.5, 0): 0.45 m away
    assert "Ada" in out[2][1]
    np.testing.assert_array_equal(rep[0], before)
    accepted = {"Ada": {0: (0.0, 0.0), 1: (1.0, 0.0)}}
    out = _gate_reports([_report(), _report(), _report(ada=(0.5, 0.51))], IDS, accepted, 0.5)
    assert "Ada" not in out[2][1] and np.all(out[2][0][:, 0] == -1.0)
    np.testing.assert_array_equal(rep[0], before)


def test_fleet_gate_is_checked_and_off_by_default():
    assert Method("x").fleet_gate == math.inf
    for bad in (0.0, -1.0, math.nan, True, "1"):
        with pytest.raises(ValueError, match="fleet_gate"):
            Method("x", fleet_gate=bad)


def test_with_a_perfect_camera_the_gate_changes_nothing():
    none = PAPER.with_(name="none", location_error=0.0, angle_error=0.0, vote_accuracy=1.0, vote_unknown=0.0,
                       p_miss=0.0, false_positive_rate=0.0, pixel_jitter=0.0)
    sc = paper_scenarios()["e"]
    base = run(sc, seed=0, noise=none, method=GAZESEL_METHOD)
    gated = run(sc, seed=0, noise=none, method=dataclasses.replace(GAZESEL_METHOD, fleet_gate=0.5))
    assert base.success and gated.to_dict() == base.to_dict()
