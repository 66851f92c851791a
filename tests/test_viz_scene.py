"""The scene model (gazesel.viz.scene): built by hand and from hand-built server states."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.fleet.messages import ScoreReport
from gazesel.fleet.server import SelectionServer, ServerConfig
from gazesel.viz import (
    ROSTER_GAP,
    PersonView,
    RobotView,
    Scene,
    SelectionLine,
    scene_from_server,
    scores_json,
    selection_json,
)

from paper_reference import IDENTITIES, ROBOTS, TABLE_III

T0 = 100.0


def _robot(scene, name) -> RobotView:
    r = scene.robot(name)
    assert r is not None, name
    return r


def _person(scene, identity) -> PersonView:
    p = scene.person(identity)
    assert p is not None, identity
    return p


def _server(**kw):
    now = [T0]
    s = SelectionServer("f", ServerConfig(decision="score", threshold=80.0, hysteresis=0.0), clock=lambda: now[0],
                        **kw)
    return s, now


def _report(robot, seq=1, t=T0, pose=None, positions=None, scores=None, robots=ROBOTS, identities=IDENTITIES):
    m = np.array(TABLE_III[robot] if scores is None else scores, dtype=float)
    return ScoreReport("f", robot, seq, t, tuple(robots), tuple(identities), m, pose=pose, positions=positions)


POSES = {"robot_0": (0.0, 0.0, math.pi / 2), "robot_1": (2.0, 0.0, math.pi / 2), "robot_2": (4.0, 0.0, math.pi / 2)}
WHERE = {"Mary": (0.0, 3.0), "Andy": (2.0, 3.0), "Bill": (4.0, 3.0)}


def _table3_server(poses=True, positions=True):
    s, now = _server()
    for r in ROBOTS:
        tracked = {h: WHERE[h] for j, h in enumerate(IDENTITIES) if TABLE_III[r][0][j] >= 0}
        s.submit(_report(r, pose=POSES[r] if poses else None, positions=tracked if positions else None), now=T0)
    return s, now


def test_a_scene_by_hand_checks_its_values():
    scene = Scene(1.0, (RobotView("a", 0, 0),), (PersonView("Mary", 1, 2, 0.5),), (SelectionLine("a", "Mary", 90),))
    assert _robot(scene, "a").x == 0.0 and _person(scene, "Mary").gaze_yaw == 0.5 and scene.robot("b") is None
    assert scene.frame_id == "world" and scene.layer == "server"
    with pytest.raises(ValueError, match="robots: expected unique names"):
        Scene(0, (RobotView("a", 0, 0), RobotView("a", 1, 1)))
    with pytest.raises(ValueError, match="x: expected a finite"):
        RobotView("a", math.nan, 0)
    with pytest.raises(ValueError, match=r"fov_rad: expected radians in \(0, 2 pi\], got 7"):
        RobotView("a", 0, 0, fov_rad=7)
    with pytest.raises(ValueError, match="score: expected a score in"):
        SelectionLine("a", "b", 101)
    with pytest.raises(TypeError, match=r"people\[0\]: expected a PersonView, got RobotView"):
        Scene(0, people=(RobotView("a", 0, 0),))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="name: expected a non-empty string"):
        RobotView("", 0, 0)


def test_the_paper_table_iii_as_a_scene():
    s, _ = _table3_server()
    scene = scene_from_server(s)
    assert scene.time == T0
    assert [r.name for r in scene.robots] == list(ROBOTS)
    assert {p.identity for p in scene.people} == set(IDENTITIES)
    sel = {e.robot: e.identity for e in s.selection.entries if e.identity}
    assert {(ln.robot, ln.identity) for ln in scene.selections} == set(sel.items())
    for r in scene.robots:
        assert r.placed and (r.x, r.y, r.yaw) == POSES[r.name] and r.alive
        assert r.selected_by == sel.get(r.name)
    for p in scene.people:
        assert p.placed and (p.x, p.y) == WHERE[p.identity]
        assert p.selected == {h: r for r, h in sel.items()}.get(p.identity)
    # the gaze points at the robot with the highest mean score for the person
    _r, ids, mean = s.aggregated()
    for p in scene.people:
        best = ROBOTS[int(np.argmax(mean[:, ids.index(p.identity)]))]
        bx, by, _ = POSES[best]
        assert p.gaze_yaw == pytest.approx(math.atan2(by - p.y, bx - p.x))
        assert p.gaze_score == pytest.approx(mean[:, ids.index(p.identity)].max())
    for ln in scene.selections:
        entry = next(e for e in s.selection.entries if e.robot == ln.robot)
        assert ln.score == pytest.approx(entry.score)


def test_what_has_no_position_is_on_the_roster_line():
    s, _ = _table3_server(poses=False, positions=False)
    scene = scene_from_server(s)
    assert all(not r.placed for r in scene.robots) and all(not p.placed for p in scene.people)
    assert all(p.gaze_yaw is None for p in scene.people)  # no position, no direction
    assert all(p.gaze_score is not None for p in scene.people)  # but how directly they look is known
    assert len({(r.x, r.y) for r in scene.robots}) == 3 and len({(p.x, p.y) for p in scene.people}) == 3
    # placed things set where the roster goes: left of the smallest x
    s2, _ = _server()
    s2.submit(_report("robot_0", pose=(5.0, 1.0, 0.0)), now=T0)
    s2.submit(_report("robot_1"), now=T0)
    sc = scene_from_server(s2)
    assert _robot(sc, "robot_1").x == 5.0 - ROSTER_GAP and not _robot(sc, "robot_1").placed
    assert all(p.x == 5.0 - 2 * ROSTER_GAP for p in sc.people)


def test_expired_robots_leave_and_token_robots_stay_uncounted():
    s, now = _table3_server()
    now[0] = T0 + 5.0  # every report expired (ttl 1 s)
    scene = scene_from_server(s)
    assert scene.robots == () and scene.people == () and scene.selections == ()
    s2, _ = _server()
    s2.set_alive("robot_0", True, now=T0)
    s2.submit(_report("robot_1", pose=POSES["robot_1"]), now=T0)  # a report, no token: held aside
    sc = scene_from_server(s2, T0)
    assert [(r.name, r.alive) for r in sc.robots] == [("robot_0", False)]  # token only, nothing counted


def test_selection_json_is_what_serve_json_prints():
    from gazesel.cli.serve_cmd import update_json

    s, _ = _table3_server()
    import json

    assert json.loads(update_json(s.selection)) == selection_json(s.selection)
    d = selection_json(s.selection)
    assert set(d) == {"seq", "selection", "alive"} and all(e["identity"] for e in d["selection"])


def test_scores_json_table():
    s, _ = _table3_server()
    robots, ids, mean = s.aggregated()
    d = scores_json(robots, ids, mean, T0)
    assert d["robots"] == list(ROBOTS) and d["identities"] == sorted(IDENTITIES) and d["time"] == T0
    for i in range(len(robots)):
        row = d["rows"][i]
        assert row["robot"] == robots[i]
        for j, h in enumerate(ids):
            assert (h in row) == (mean[i, j] >= 0)
            if h in row:
                assert row[h] == pytest.approx(mean[i, j], abs=1e-3)


_names = st.lists(st.sampled_from([f"h{k}" for k in range(6)]), min_size=1, max_size=6, unique=True)


@settings(max_examples=60, deadline=None)
@given(data=st.data(), n_robots=st.integers(1, 5), identities=_names)
def test_properties_of_any_server_state(data, n_robots, identities):
    """Every live robot and every identity of the live reports is in the scene, once; every
    selection line joins a robot and a person of the scene and agrees with the server; a person's
    gaze points at a placed robot with the best mean score."""
    s, _ = _server()
    robots = [f"r{i}" for i in range(n_robots)]
    for i, r in enumerate(robots):
        scores = data.draw(st.lists(st.lists(st.sampled_from([-1.0, 0.0, 50.0, 85.0, 95.0]), min_size=len(identities),
                                             max_size=len(identities)), min_size=n_robots, max_size=n_robots))
        posed = data.draw(st.booleans())
        tracked = [h for j, h in enumerate(identities) if any(row[j] >= 0 for row in scores)]
        where = {h: (float(j), 3.0 + i) for j, h in enumerate(tracked)} if data.draw(st.booleans()) else None
        s.submit(_report(r, pose=(float(i), 0.0, 0.0) if posed else None, positions=where, scores=scores,
                         robots=robots, identities=identities), now=T0)
    scene = scene_from_server(s)
    alive = s.alive()
    assert sorted(r.name for r in scene.robots) == sorted(alive)
    _r, ids, mean = s.aggregated()
    tracked = [h for j, h in enumerate(ids) if (mean[:, j] >= 0).any()]
    assert sorted(p.identity for p in scene.people) == sorted(tracked)
    sel = {e.robot: e.identity for e in s.selection.entries if e.identity}
    assert {ln.robot: ln.identity for ln in scene.selections} == sel
    for p in scene.people:
        col = mean[:, ids.index(p.identity)]
        assert p.gaze_score == pytest.approx(col.max())
        best = _robot(scene, _r[int(np.argmax(col))])
        assert (p.gaze_yaw is not None) == (p.placed and best.placed)
        if p.gaze_yaw is not None:
            assert -math.pi <= p.gaze_yaw <= math.pi
