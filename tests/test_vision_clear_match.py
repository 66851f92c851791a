"""The fast path to a name: clear matches, confirmation by identity, a search's first pass.

* A clear match (:attr:`PerceptionConfig.clear_match_margin`) is an embedding whose nearest
  identity is well inside the gallery's threshold with no rival inside it; it counts
  ``clear_match_votes`` votes, so one names a track. Everything else counts one vote, and
  the paper's method (margin ``None``) gives the tracker the same votes as before.
* ``TrackerConfig.confirm_on_identity`` confirms a track that holds an identity.
* ``HogFaceDetector.first_pass`` and a pool's ``first_pass`` searches: the large faces come first.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.methods import GAZESEL, PAPER
from gazesel.tracking import FaceTracker, TrackerConfig
from gazesel.vision.config import PerceptionConfig
from gazesel.vision.identity import IdentityGallery
from gazesel.vision.observe import IdentityObserver

NAMES = ("ann", "bob", "cy")


def _gallery(threshold: float = 0.5) -> IdentityGallery:
    g = IdentityGallery(threshold=threshold)
    for k, name in enumerate(NAMES):
        v = np.zeros((1, 128))
        v[0, k] = 1.0  # unit vectors: every two people are sqrt(2) apart
        g.enroll(name, v)
    return g


def _query(dists: dict[int, float]) -> np.ndarray:
    """A query at distance ``d`` from person ``k`` along its axis (the others are farther)."""
    (k, d), = dists.items()
    q = np.zeros(128)
    q[k] = 1.0
    q[127] = d  # orthogonal to every person
    return q


def _observer(config: PerceptionConfig, gallery: IdentityGallery) -> IdentityObserver:
    return IdentityObserver(config, gallery, object(), tuple(gallery.names), window=15)


def test_a_clear_match_counts_three_votes_an_ordinary_one_one_and_a_stranger_none():
    obs = _observer(GAZESEL.perception, _gallery())
    queries = np.stack([_query({0: 0.30}), _query({1: 0.45}), _query({2: 0.70})])
    assert obs.observe(queries) == [(0, 3.0), (1, 1.0), (-1, 1.0)]
    # the tracker gets rows: the vote times its weight; an unknown adds nothing
    votes, rows, observed = obs.evidence(3, dict(enumerate(obs.observe(queries))))
    assert votes is None and observed is not None and observed.tolist() == [True, True, True]
    np.testing.assert_array_equal(rows, [[3, 0, 0], [0, 1, 0], [0, 0, 0]])


def test_a_match_with_a_rival_inside_the_threshold_is_not_clear():
    g = _gallery()
    g.enroll("bob", _query({0: 0.45})[None, :])  # bob has a sample that looks like ann
    obs = _observer(GAZESEL.perception, g)
    q = _query({0: 0.2})
    d = g.distances(q[None, :])[0]
    assert d[0] == pytest.approx(0.2) and d[1] == pytest.approx(0.25)  # both inside the threshold 0.5
    assert obs.observe(q[None, :]) == [(0, 1.0)]


@settings(max_examples=60, deadline=None)
@given(d=st.floats(0.0, 0.9), threshold=st.floats(0.3, 0.7), margin=st.floats(0.0, 0.3))
def test_a_vote_is_clear_exactly_when_its_distance_is_inside_threshold_minus_margin(d, threshold, margin):
    g = _gallery(threshold)
    obs = _observer(PerceptionConfig(clear_match_margin=margin), g)
    q = _query({1: d})
    dist = float(g.distances(q[None, :])[0, 1])
    [(k, w)] = obs.observe(q[None, :])
    assert k == (1 if dist <= threshold else -1)
    assert w == (3.0 if dist <= threshold - margin else 1.0)


def test_the_papers_method_has_no_clear_matches_and_gives_the_tracker_plain_votes():
    assert PAPER.perception.clear_match_margin is None
    obs = _observer(PAPER.perception, _gallery())
    got = obs.observe(np.stack([_query({0: 0.1}), _query({2: 0.7})]))
    assert got == [(0, 1.0), (-1, 1.0)]
    votes, rows, observed = obs.evidence(2, dict(enumerate(got)))
    assert rows is None and votes is not None and observed is not None
    assert votes.tolist() == [0, -1] and observed.all()


def test_a_gallery_without_distances_gives_ordinary_votes():
    class Plain:
        names = NAMES
        threshold = 0.5

        def identify(self, embeddings):
            return _gallery().identify(embeddings)

    obs = _observer(GAZESEL.perception, Plain())  # type: ignore[arg-type]
    assert obs.observe(_query({0: 0.1})[None, :]) == [(0, 1.0)]


@pytest.mark.parametrize("kwargs, match", [
    ({"clear_match_margin": -0.1}, "clear_match_margin"),
    ({"clear_match_margin": math.nan}, "clear_match_margin"),
    ({"clear_match_votes": 0.5}, "clear_match_votes"),
    ({"search_first_pass": 1}, "search_first_pass"),
])
def test_bad_settings_are_refused_naming_the_field(kwargs, match):
    with pytest.raises((TypeError, ValueError), match=match):
        PerceptionConfig(**kwargs)


# ------------------------------------------------------------------ confirmation by identity
def _named_after(tracker: FaceTracker, votes: list[int]) -> list[tuple[bool, object]]:
    box = np.array([[100.0, 100.0, 160.0, 160.0]])
    out = []
    for v in votes:
        u = tracker.update(box, votes=[v])
        out.append((u.tracks[0].confirmed, u.tracks[0].identity))
    return out


def test_a_track_is_confirmed_once_it_holds_an_identity():
    got = _named_after(FaceTracker(NAMES), [0, 0, 0, 0, 0])  # three votes name it (> 2)
    assert got == [(False, None), (False, None), (True, "ann"), (True, "ann"), (True, "ann")]


def test_without_confirm_on_identity_only_the_frame_count_confirms():
    got = _named_after(FaceTracker(NAMES, TrackerConfig(confirm_on_identity=False)), [0, 0, 0, 0, 0])
    assert got == [(False, None), (False, None), (False, "ann"), (False, "ann"), (True, "ann")]
    assert PAPER.tracker.confirm_on_identity is False


def test_a_stranger_is_confirmed_by_the_frame_count():
    got = _named_after(FaceTracker(NAMES), [-1] * 5)
    assert got == [(False, None)] * 4 + [(True, None)]


def test_a_missed_track_is_not_confirmed_by_its_identity():
    t = FaceTracker(NAMES, TrackerConfig(min_identity_confidence=0.0, confirm_after=5))
    box = np.array([[100.0, 100.0, 160.0, 160.0]])
    t.update(box, confidences=np.zeros((1, 3)))
    u = t.update(np.zeros((0, 4)))
    assert u.tracks[0].confirmed is False  # held no identity while detected


# ------------------------------------------------------------------ a search's first pass
def test_the_first_pass_of_an_upsampling_hog_detector_is_the_same_model_without_upsampling():
    from gazesel.vision import HogFaceDetector

    d = HogFaceDetector(upsample=1, threshold=-0.2)
    quick = d.first_pass()
    assert quick is not None and quick.upsample == 0 and quick.threshold == -0.2
    assert quick._detector is d._detector and d.upsample == 1
    assert HogFaceDetector(upsample=0).first_pass() is None


@pytest.mark.data
def test_a_search_with_a_first_pass_hands_over_the_large_faces_first():
    import cv2

    from gazesel.vision import HogFaceDetector
    from gazesel.vision.workers import PerceptionWorkers
    path = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "dlib" / "examples" / "faces" / (
        "2008_002470.jpg")
    if not path.is_file():
        pytest.skip(f"real data not found at {path}")
    raw = cv2.imread(str(path))
    assert raw is not None
    img = cv2.resize(raw, (640, 480))
    detector = HogFaceDetector(upsample=1)
    large = detector.first_pass().detect(img)  # type: ignore[union-attr]
    every = detector.detect(img)
    assert 0 < len(large) < len(every)  # the picture has faces under 80 px
    with PerceptionWorkers(2, detector) as pool:
        assert pool.submit_search(7, img, first_pass=True)
        got = []
        for _ in range(600):
            got += pool.results(wait=0.1)
            if pool.search_free():
                break
    assert [(r.kind, r.frame, r.partial) for r in got] == [("search", 7, True), ("search", 7, False)]
    np.testing.assert_allclose(got[0].value[0], large.xyxy)
    np.testing.assert_allclose(got[1].value[0], every.xyxy)


# ------------------------------------------------------------------ which faces are embedded
def test_a_face_without_a_name_is_embedded_every_frame_a_named_one_every_reverify_every():
    from types import SimpleNamespace

    obs = _observer(PerceptionConfig(reverify_every=3, reverify_jump=None), _gallery())
    box = np.array([[100.0, 100.0, 160.0, 160.0], [300.0, 100.0, 360.0, 160.0]])
    wanted = []
    for frame in range(7):
        live = {0: SimpleNamespace(identity=None, observations=frame, box=box[0]),
                1: SimpleNamespace(identity="bob", observations=frame, box=box[1])}
        want = obs.wanted(frame, box, np.array([0, 1]), live, set())
        for d in np.flatnonzero(want).tolist():
            obs.embedded(d, frame)
        wanted.append(want.tolist())
    assert [w[0] for w in wanted] == [True] * 7
    assert [w[1] for w in wanted] == [True, False, False, True, False, False, True]
    # the paper's: every face every frame
    paper = _observer(PAPER.perception, _gallery())
    live = {0: SimpleNamespace(identity="ann", observations=2, box=box[0])}
    assert all(paper.wanted(f, box[:1], np.array([0]), live, set()).tolist() == [True] for f in range(3))


def test_the_identity_share_counts_a_clear_match_by_its_weight_and_stays_in_the_unit_interval():
    t = FaceTracker(NAMES, TrackerConfig(min_identity_confidence=2.0))
    box = np.array([[100.0, 100.0, 160.0, 160.0]])
    shares = []
    for row in ([3.0, 0, 0], [0, 1.0, 0], [0, 1.0, 0], [0, 0, 0]):  # a clear match, two votes for bob, unknown
        u = t.update(box, confidences=np.array([row]))
        shares.append(u.tracks[0].identity_share)
    assert shares == pytest.approx([1.0, 0.75, 0.6, 0.6])  # 3 / max(observations, summed evidence)
    assert FaceTracker(NAMES).update(box, votes=[-1]).tracks[0].identity_share == 0.0  # no identity
