"""A robot reports the identities it has evidence for, not its whole gallery (issue 28, row 12).

A gallery of more names than the server takes in one report (``max_identities``, by default
:data:`gazesel.fleet.server.DEFAULT_MAX_IDENTITIES`) used to make every report of the robot
``over_limit``: the robot was never selected and nothing said why. A report now lists the
identities that some robot's score is ``>= 0`` for or that have a position; an identity left out
is, for the server, exactly the ``-1`` (not tracked) it replaced (paper III-C). ``gazesel enroll``
says when a gallery grows past the limit, naming it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_node import Fleet, World

from gazesel.cli import main
from gazesel.fleet import RobotNode, ScoreReport, SelectionServer
from gazesel.fleet.server import DEFAULT_MAX_IDENTITIES, ServerConfig
from gazesel.fleet.transport import InProcessBus
from gazesel.vision import identity as identity_mod
from gazesel.vision.identity import EMBEDDING_SIZE, IdentityGallery


def _report(robot: str, identities, scores, seq: int = 1, positions=None) -> ScoreReport:
    return ScoreReport("lab", robot, seq, 0.0, ("r0", "r1"), tuple(identities), np.asarray(scores, float),
                       positions=positions)


def test_a_node_reports_only_the_identities_with_a_score_or_a_position() -> None:
    bus = InProcessBus()
    node = RobotNode("r0", bus.robot("lab", "r0"), fleet="lab", clock=lambda: 0.0)
    node.open()
    names = [f"p{k}" for k in range(DEFAULT_MAX_IDENTITIES + 76)]
    scores = np.full((2, len(names)), -1.0)
    scores[0, 5], scores[1, 5] = 80.0, 0.0  # p5: tracked (0 = tracked, not looking)
    scores[1, 9] = 0.0  # p9: tracked, not looking at either robot
    rep = node.report(("r0", "r1"), names, scores, positions={"p5": (1.0, 2.0), "p700": (3.0, 0.0)})
    assert rep.identities == ("p5", "p9", "p700")  # the gallery's order
    np.testing.assert_array_equal(rep.scores, [[80.0, -1.0, -1.0], [0.0, 0.0, -1.0]])
    assert rep.positions is not None and dict(rep.positions) == {"p5": (1.0, 2.0), "p700": (3.0, 0.0)}
    # nobody tracked: nobody listed
    none = node.report(("r0", "r1"), names, np.full((2, len(names)), -1.0))
    assert none.identities == () and none.scores.shape == (2, 0) and none.seq == rep.seq + 1
    # bad input is still refused on the caller's shapes
    with pytest.raises(ValueError, match="scores"):
        node.report(("r0", "r1"), names, np.zeros((2, 3)))
    node.close()


def test_an_identity_left_out_aggregates_exactly_like_minus_one() -> None:
    # two robots, two galleries; the same evidence written with -1 columns or without them
    full = [
        _report("r0", ["ann", "bob", "cy", "dee"], [[90.0, -1.0, 40.0, -1.0], [20.0, -1.0, 70.0, -1.0]]),
        _report("r1", ["dee", "ann", "bob", "cy"], [[-1.0, 60.0, -1.0, -1.0], [-1.0, 10.0, 85.0, -1.0]]),
    ]
    short = [
        _report("r0", ["ann", "cy"], [[90.0, 40.0], [20.0, 70.0]]),
        _report("r1", ["ann", "bob"], [[60.0, -1.0], [10.0, 85.0]]),
    ]
    out = []
    for reports in (full, short):
        srv = SelectionServer("lab", ServerConfig(decision="score"), clock=lambda: 0.0)  # the paper's mean, at once
        for r in reports:
            assert srv.submit(r) == "accepted"
        robots, ids, mean = srv.aggregated()
        by_id = {h: mean[:, j] for j, h in enumerate(ids)}
        out.append((robots, by_id, srv.selection.as_dict()))
    (robots_a, mean_a, sel_a), (robots_b, mean_b, sel_b) = out
    assert robots_a == robots_b == ["r0", "r1"]
    # identities nobody tracks may be listed (all -1) or absent; every tracked one agrees exactly
    tracked = {h for h, col in mean_a.items() if np.any(col >= 0)}
    assert tracked == {h for h, col in mean_b.items() if np.any(col >= 0)} == {"ann", "bob", "cy"}
    for h in tracked:
        np.testing.assert_array_equal(mean_a[h], mean_b[h])
    np.testing.assert_array_equal(mean_a["ann"], [75.0, 15.0])  # the mean of the non-negative scores
    assert sel_a == sel_b == {"r0": "ann", "r1": "bob"}


class BigGalleryWorld(World):
    """The test_node world, its gallery padded with ``extra`` enrolled strangers nobody sees."""

    def __init__(self, people, extra: int) -> None:
        super().__init__(people)
        rng = np.random.default_rng(11)
        for k in range(extra):
            self.gallery.enroll(f"stranger_{k:04d}", rng.normal(0, 0.1, EMBEDDING_SIZE) + 5.0)


def test_a_robot_with_a_gallery_beyond_the_servers_limit_is_still_selected() -> None:
    # issue 28 row 12: 1,100 names against a default server; every report was over_limit
    world = BigGalleryWorld({"Mary": (2.0, 0.0, math.pi)}, extra=1_099)
    assert len(world.gallery) == 1_100 > DEFAULT_MAX_IDENTITIES
    fleet = Fleet(world, {"robot_0": (0.0, 0.0, 0.0), "robot_1": (0.0, 2.0, math.pi / 2)}, feedback=False)
    try:
        fleet.run_until(lambda: bool(fleet.steps["robot_0"]) and fleet.steps["robot_0"][-1].identity == "Mary", 120)
        rep = fleet.steps["robot_0"][-1].report
        assert rep.identities == ("Mary",)
        assert fleet.steps["robot_1"][-1].report.identities == ()  # robot_1 sees nobody
        assert fleet.server.counters.rejected["over_limit"] == 0
        assert fleet.server.selection.as_dict() == {"robot_0": "Mary"}
    finally:
        fleet.close()


# -- the side that makes the gallery says where the limit is --------------------------------


@pytest.fixture
def fake_embedding(monkeypatch):
    """``gazesel enroll`` without models: every image embeds to a vector named by its file."""

    class _Nothing:
        def __init__(self, *args, **kwargs) -> None:
            pass

    def embed(path, embedder, detector, source=None):
        seed = sum(str(path).encode())
        return np.random.default_rng(seed).normal(0, 1.0, EMBEDDING_SIZE)

    monkeypatch.setattr(identity_mod, "FaceEmbedder", _Nothing)
    monkeypatch.setattr(identity_mod, "EnrollmentDetector", _Nothing)
    monkeypatch.setattr(identity_mod, "embed_single_face", embed)


def _gallery_of(n: int) -> IdentityGallery:
    g = IdentityGallery()
    rng = np.random.default_rng(3)
    for k in range(n):
        g.enroll(f"person_{k:04d}", rng.normal(0, 1.0, EMBEDDING_SIZE) * 10.0)
    return g


def test_enroll_says_when_the_gallery_passes_the_servers_limit(tmp_path, capsys, fake_embedding) -> None:
    path = tmp_path / "big.npz"
    _gallery_of(DEFAULT_MAX_IDENTITIES - 1).save(path)
    (tmp_path / "a.jpg").write_bytes(b"")
    (tmp_path / "b.jpg").write_bytes(b"")
    # the 1,024th: at the limit, not past it: nothing said
    assert main(["enroll", "--quiet", "--gallery", str(path), "ann", str(tmp_path / "a.jpg")]) == 0
    out, err = capsys.readouterr()
    assert f"{DEFAULT_MAX_IDENTITIES} identities" in out and "warning" not in err
    # the 1,025th: said, naming the limit and the server's flag
    assert main(["enroll", "--quiet", "--gallery", str(path), "bob", str(tmp_path / "b.jpg")]) == 0
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if "warning" in line]
    assert len(lines) == 1, err
    assert f"holds {DEFAULT_MAX_IDENTITIES + 1} identities, more than the {DEFAULT_MAX_IDENTITIES}" in lines[0]
    assert "--max-identities" in lines[0] and "only the people they track" in lines[0]
    assert len(IdentityGallery.load(path)) == DEFAULT_MAX_IDENTITIES + 1  # still enrolled: it works
