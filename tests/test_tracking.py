"""FaceTracker: replayed frame sequences asserting each track's life (paper III-A)."""

from __future__ import annotations

import numpy as np
import pytest

from gazesel.methods import PAPER
from gazesel.tracking import (
    FaceTracker,
    KalmanFilterFactory,
    NoFilterFactory,
    TrackerConfig,
    as_boxes,
    associate,
    in_search_area,
    match_identities,
    search_area,
)

NAMES = ["Mary", "Andy", "Bill"]


def paper_tracker(identities=NAMES, **overrides) -> FaceTracker:
    """The paper's tracker (section III-A): windows of 5, removal after 3 missed frames, no
    size gate, no confidence floor, no hysteresis, raw poses (``PAPER.tracker``, no smoothing)."""
    return FaceTracker(identities, PAPER.tracker, smoothing=None, **overrides)


def box(cx: float, cy: float = 50.0, size: float = 10.0) -> list[float]:
    h = size / 2.0
    return [cx - h, cy - h, cx + h, cy + h]


# --------------------------------------------------------------------------- search area


def test_search_area_is_the_box_scaled_twice_about_its_centre():
    np.testing.assert_array_equal(search_area([[10, 20, 30, 60]]), [[0, 0, 40, 80]])
    np.testing.assert_array_equal(search_area([[10, 20, 30, 60]], 1.5), [[5, 10, 35, 70]])


def test_search_area_boundary_is_inclusive_and_a_hair_beyond_is_out():
    track = np.array([[0.0, 0.0, 10.0, 10.0]])  # centre (5, 5); area x, y in [-5, 15]
    hair = 1e-9

    def at(cx, cy):  # a 2 x 2 detection centred exactly at (cx, cy)
        return [cx - 1.0, cy - 1.0, cx + 1.0, cy + 1.0]

    dets = np.array([at(15.0, 5.0), at(15.0 + hair, 5.0), at(15.0 - hair, 5.0),
                     at(5.0, -5.0), at(5.0, -5.0 - hair), at(-5.0, 15.0), at(-5.0 - hair, 15.0)])
    assert in_search_area(track, dets).tolist() == [[True, False, True, True, False, True, False]]


def test_the_area_scales_with_the_track_face_size_not_the_detection():
    small = np.array([box(0, 0, 4)])  # area half-width 4
    big_det = np.array([box(5, 0, 40)])  # centre 5: outside, however big the detection
    assert not in_search_area(small, big_det)[0, 0]
    assert in_search_area(np.array([box(0, 0, 10)]), big_det)[0, 0]


def test_association_is_optimal_where_greedy_nearest_first_fails():
    # T1 at x=0, T2 at x=5, faces of size 4 (areas +-4). D1 at x=3 lies in both areas and is
    # nearest to T2; D2 at x=8 lies only in T2's area. Nearest-first gives T2-D1 and leaves
    # T1 unmatched; the optimal association continues both tracks.
    tracks = np.array([box(0, 0, 4), box(5, 0, 4)])
    dets = np.array([box(3, 0, 4), box(8, 0, 4)])
    t, d = associate(tracks, dets)
    assert t.tolist() == [0, 1] and d.tolist() == [0, 1]

    tr = FaceTracker(NAMES)
    first = tr.update(tracks)
    assert first.created == (0, 1)
    second = tr.update(dets)
    assert second.detection_track.tolist() == [0, 1]
    assert second.created == ()
    assert [(x.id, x.detection) for x in second] == [(0, 0), (1, 1)]


def test_among_full_associations_the_closer_one_wins():
    tracks = np.array([box(0), box(12)])
    dets = np.array([box(11), box(1)])
    t, d = associate(tracks, dets)
    assert list(zip(t.tolist(), d.tolist(), strict=True)) == [(0, 1), (1, 0)]


def test_two_detections_in_one_area_nearest_continues_the_other_starts_a_track():
    tr = FaceTracker(NAMES)
    tr.update([box(50)])
    u = tr.update([box(57), box(52)])
    assert u.detection_track.tolist() == [1, 0]
    assert u.created == (1,)
    assert u.track(0).detection == 1


def test_match_peeks_without_changing_the_tracker():
    tr = FaceTracker(NAMES)
    tr.update([box(0), box(100)])
    before = tr.tracks
    peek = tr.match([box(101), box(300), box(2)])
    assert peek.tolist() == [1, -1, 0]
    after = tr.tracks
    assert [(t.id, t.age, t.hits, t.box.tolist()) for t in before] == [
        (t.id, t.age, t.hits, t.box.tolist()) for t in after]
    assert tr.frame_count == 1
    u = tr.update([box(101), box(300), box(2)])
    assert u.detection_track.tolist() == [1, 2, 0]


# --------------------------------------------------------------------------- lifecycle


def test_a_face_is_effective_after_five_frames_and_removed_after_three_misses():
    tr = paper_tracker(NAMES)
    life = []
    for f in range(7):
        u = tr.update([box(50 + f)])  # a slowly moving face
        (t,) = u.tracks
        life.append((u.frame, t.id, t.detection, t.age, t.hits, t.hit_streak, t.misses, t.confirmed))
    assert life == [
        (0, 0, 0, 1, 1, 1, 0, False),
        (1, 0, 0, 2, 2, 2, 0, False),
        (2, 0, 0, 3, 3, 3, 0, False),
        (3, 0, 0, 4, 4, 4, 0, False),
        (4, 0, 0, 5, 5, 5, 0, True),  # "effective when it appears in at least 5 continuous frames"
        (5, 0, 0, 6, 6, 6, 0, True),
        (6, 0, 0, 7, 7, 7, 0, True),
    ]
    u = tr.update([])
    (t,) = u.tracks
    assert (t.detection, t.age, t.hits, t.hit_streak, t.misses, t.confirmed) == (None, 8, 7, 0, 1, True)
    np.testing.assert_array_equal(t.box, box(56))  # the last detected box is kept
    u = tr.update(np.zeros((0, 4)))
    assert [x.misses for x in u.tracks] == [2] and u.removed == ()
    u = tr.update([])  # third consecutive miss: "removed if it cannot be detected in three continuous frames"
    assert u.tracks == () and [x.id for x in u.removed] == [0]
    assert (u.removed[0].misses, u.removed[0].last_frame, u.removed[0].first_frame) == (3, 6, 0)


def test_the_default_tracker_is_gazesels():
    cfg = FaceTracker(NAMES).config
    assert cfg == TrackerConfig()
    assert (cfg.search_scale, cfg.max_size_ratio, cfg.window, cfg.confirm_after, cfg.remove_after,
            cfg.min_identity_confidence, cfg.identity_hysteresis, cfg.ego_motion, cfg.confirm_on_identity) == (
        2.0, 2.0, 15, 5, 10, 2.0, 5.0, True, True)
    assert isinstance(FaceTracker(NAMES).filter_factory, KalmanFilterFactory)  # smoothed by default
    assert isinstance(paper_tracker().filter_factory, NoFilterFactory)
    assert PAPER.tracker == TrackerConfig(max_size_ratio=float("inf"), window=5, remove_after=3,
                                          min_identity_confidence=0.0, identity_hysteresis=0.0, ego_motion=False,
                                          confirm_on_identity=False)


def test_the_default_tracker_keeps_a_track_ten_misses_and_smooths_its_pose():
    tr = FaceTracker(NAMES)
    for _ in range(5):
        u = tr.update([box(50)], poses=[[1.0, 2.0, 0.5]])
    assert u.track(0).confirmed
    for misses in range(1, 10):
        u = tr.update([])
        assert [(t.id, t.misses) for t in u.tracks] == [(0, misses)] and u.removed == ()
    u = tr.update([])  # tenth consecutive miss
    assert u.tracks == () and [(t.id, t.misses) for t in u.removed] == [(0, 10)]
    # a jump in the measured pose is filtered, not taken as it is (the paper's raw poses are)
    smooth, raw = FaceTracker(NAMES), paper_tracker()
    for t in (smooth, raw):
        t.update([box(50)], poses=[[1.0, 2.0, 0.0]])
        u = t.update([box(50)], poses=[[1.5, 2.0, 0.0]])
        pose = u.track(0).pose
        assert pose is not None
        if t is raw:
            assert pose.tolist() == [1.5, 2.0, 0.0]
        else:
            assert 1.0 < pose[0] < 1.5


def test_the_default_identity_needs_three_votes_and_holds_through_a_contrary_run():
    tr = FaceTracker(NAMES)
    names = []
    for v in [0] * 3 + [1] * 9:
        names.append(tr.update([box(0)], votes=[v]).track(0).identity)
    # min_identity_confidence 2: three votes; hysteresis 5: Andy must lead Mary by more than 5
    assert names == [None, None] + ["Mary"] * 9 + ["Andy"]
    assert tr.tracks[0].confidences.tolist() == [3, 9, 0]  # window 15: no vote has left it
    assert tr.tracks[0].observations == 12
    # the paper's window of 5 with plain matching follows the last five votes
    tr = paper_tracker()
    names = [tr.update([box(0)], votes=[v]).track(0).identity for v in [0] * 3 + [1] * 9]
    assert names == ["Mary"] * 3 + ["Mary", "Mary"] + ["Andy"] * 7


def test_the_default_size_gate_refuses_a_detection_of_another_size():
    tr = FaceTracker(NAMES)
    tr.update([box(50, size=20)])
    u = tr.update([box(52, size=8)])  # in the search area, 2.5 times narrower: a new track
    assert u.created == (1,) and u.track(0).misses == 1
    tr = paper_tracker()
    tr.update([box(50, size=20)])
    u = tr.update([box(52, size=8)])  # the paper's search area only: the same track
    assert u.created == () and u.detection_track.tolist() == [0]


def test_a_miss_resets_the_run_so_a_tentative_track_needs_five_fresh_frames():
    tr = paper_tracker(NAMES)
    pattern = [1, 1, 1, 0, 1, 1, 1, 1, 1]
    confirmed = []
    for seen in pattern:
        u = tr.update([box(50)] if seen else [])
        confirmed.append(u.track(0).confirmed)
    assert confirmed == [False] * 8 + [True]
    assert u.track(0).hits == 8 and u.track(0).age == 9


def test_a_confirmed_track_survives_two_misses_and_stays_confirmed():
    tr = paper_tracker(NAMES)
    for seen in [1] * 5 + [0, 0, 1, 0, 0, 1]:
        u = tr.update([box(50)] if seen else [])
    assert [(t.id, t.confirmed, t.misses, t.hit_streak) for t in u] == [(0, True, 0, 1)]


def test_a_jump_beyond_the_area_starts_a_new_track_and_ids_are_never_reused():
    tr = paper_tracker(NAMES)
    for _ in range(3):
        tr.update([box(50)])
    u = tr.update([box(71)])  # 21 px > 10 px half-width of the area
    assert u.created == (1,) and [t.id for t in u] == [0, 1] and u.track(0).misses == 1
    u = tr.update([box(72)])
    u = tr.update([box(73)])
    assert [t.id for t in u] == [1] and [t.id for t in u.removed] == [0]
    for _ in range(3):
        u = tr.update([])
    assert [t.id for t in u.removed] == [1] and u.tracks == ()
    u = tr.update([box(50)])  # the same place again: a new track with a new id
    assert u.created == (2,) and tr.next_id == 3


def test_track_ids_are_per_tracker_instance():
    a, b = FaceTracker(NAMES), FaceTracker(NAMES)
    a.update([box(0), box(100)])
    assert b.update([box(0)]).created == (0,)
    assert a.update([box(0), box(100), box(200)]).created == (2,)


def test_every_number_is_configurable():
    tr = FaceTracker(NAMES, confirm_after=2, remove_after=1, search_scale=4.0)
    u = tr.update([box(50)])
    assert not u.track(0).confirmed
    u = tr.update([box(68)])  # 18 px: outside a x2 area (10 px), inside a x4 one (20 px)
    assert u.detection_track.tolist() == [0] and u.track(0).confirmed
    u = tr.update([])
    assert u.tracks == () and [t.id for t in u.removed] == [0]
    cfg = TrackerConfig(window=3, confirm_after=1)
    tr2 = FaceTracker(3, cfg, remove_after=10)
    assert tr2.config == TrackerConfig(window=3, confirm_after=1, remove_after=10)
    assert tr2.identities == (0, 1, 2)
    assert tr2.update([box(0)]).track(0).confirmed


def test_detections_are_duck_typed_by_xyxy():
    class Detections:
        def __init__(self, xyxy):
            self.xyxy = np.asarray(xyxy, dtype=float)

    tr = FaceTracker(NAMES)
    u = tr.update(Detections([box(0), box(50)]))
    assert u.created == (0, 1)
    with pytest.raises(ValueError, match=r"detections\.xyxy: expected boxes of shape \(n, 4\)"):
        tr.update(Detections([[1, 2, 3]]))


def test_payloads_poses_and_thetas_stay_with_their_tracks():
    tr = paper_tracker(NAMES)
    u = tr.update([box(0), box(100)], payloads=["a", "b"], poses=[[1, 2, 0.5], [3, 4, -0.5]], thetas=[0.1, -0.2])
    got = [(t.payload, None if t.pose is None else t.pose.tolist(), t.theta) for t in u]
    assert got == [("a", [1, 2, 0.5], 0.1), ("b", [3, 4, -0.5], -0.2)]
    u = tr.update([box(101), box(1)], payloads=["B", "A"], poses=[[3, 5, 3.5], [1, 3, 0.6]], thetas=[0.3, 0.2])
    assert [(t.payload, t.theta) for t in u] == [("A", 0.2), ("B", 0.3)]
    pose = u.track(1).pose
    assert pose is not None
    np.testing.assert_allclose(pose, [3, 5, 3.5 - 2 * np.pi])  # yaw wrapped to (-pi, pi]
    u = tr.update([box(2)])
    assert u.track(1).payload == "B" and u.track(1).detection is None and u.track(1).theta == 0.3


def test_inputs_are_not_modified():
    tr = FaceTracker(NAMES)
    boxes = np.array([box(0), box(100)])
    votes = np.array([0, 1])
    poses = np.array([[1.0, 2.0, 4.0], [3.0, 4.0, -4.0]])
    thetas = np.array([4.0, -4.0])
    copies = [a.copy() for a in (boxes, votes, poses, thetas)]
    for _ in range(3):
        u = tr.update(boxes, votes=votes, poses=poses, thetas=thetas)
        u.tracks[0].box[:] = -1  # snapshots own their arrays
        u.confidence[:] = 99
    for a, c in zip((boxes, votes, poses, thetas), copies, strict=True):
        np.testing.assert_array_equal(a, c)
    assert tr.tracks[0].box.tolist() == box(0)
    assert tr.confidence_matrix()[1].tolist() == [[3, 0, 0], [0, 3, 0]]


# --------------------------------------------------------------------------- identities


def test_table_I_window_gives_the_confidence_matrix_and_table_II_matching():
    # Five frames of the classifier's top identity for the faces of trackers A, B and C.
    per_frame = [
        ["Mary", "Andy", "Bill"],
        ["Mary", "Andy", "Bill"],
        ["Mary", "Andy", "Bill"],
        ["Andy", "Mary", "Bill"],
        ["Bill", "Bill", "Mary"],
    ]
    tr = paper_tracker(NAMES)
    faces = [box(0), box(100), box(200)]
    for names in per_frame:
        u = tr.update(faces, votes=[NAMES.index(x) for x in names])
    # Table I
    np.testing.assert_array_equal(u.confidence, [[3, 1, 1], [1, 3, 1], [1, 0, 4]])
    # Table II: A-Mary, B-Andy, C-Bill, and all three trackers are now effective
    assert [(t.id, t.identity, t.identity_confidence, t.confirmed) for t in u] == [
        (0, "Mary", 3.0, True),
        (1, "Andy", 3.0, True),
        (2, "Bill", 4.0, True),
    ]
    assert u.identity_map() == {"Mary": 0, "Andy": 1, "Bill": 2}
    # the last frame alone named Bill twice: the per-frame assignment the paper replaces
    assert per_frame[-1].count("Bill") == 2
    assert match_identities([[3, 1, 1], [1, 3, 1], [1, 0, 4]]).tolist() == [0, 1, 2]


def test_the_window_slides_over_the_last_five_observations():
    tr = paper_tracker(NAMES)
    for v in [0, 0, 0, 1, 1, 1, 1]:
        u = tr.update([box(0)], votes=[v])
    np.testing.assert_array_equal(u.track(0).confidences, [1, 4, 0])
    assert u.track(0).identity == "Andy" and u.track(0).observations == 5


def test_hungarian_matching_never_gives_one_identity_twice():
    # both windows favour Mary; the optimum gives Mary to the stronger claim
    tr = paper_tracker(NAMES[:2])
    for votes in [[0, 0], [0, 0], [0, 0], [1, 0], [1, 1]]:
        u = tr.update([box(0), box(100)], votes=votes)
    np.testing.assert_array_equal(u.confidence, [[3, 2], [4, 1]])
    assert [t.identity for t in u] == ["Andy", "Mary"]  # 2 + 4 > 3 + 1


def test_unknown_votes_fill_the_window_and_unobserved_frames_do_not():
    tr = paper_tracker(NAMES)
    for v in [2, 2, -1, -1, -1]:
        u = tr.update([box(0)], votes=[v])
    assert u.track(0).observations == 5 and u.track(0).identity == "Bill"
    u = tr.update([box(0)], votes=[-1])  # pushes one Bill out
    np.testing.assert_array_equal(u.track(0).confidences, [0, 0, 1])
    u = tr.update([box(0)], votes=[0], observed=np.array([False]))
    np.testing.assert_array_equal(u.track(0).confidences, [0, 0, 1])
    u = tr.update([box(0)])  # no observation at all
    np.testing.assert_array_equal(u.track(0).confidences, [0, 0, 1])
    u = tr.update([box(0)], votes=[-1])
    assert u.track(0).identity is None and u.track(0).identity_index == -1
    assert u.track(0).identity_confidence == 0.0


def test_confidence_rows_are_summed_over_the_window():
    tr = paper_tracker(NAMES, window=2)
    u = tr.update([box(0), box(100)], confidences=[[0.9, 0.1, 0.0], [0.6, 0.3, 0.1]])
    assert [t.identity for t in u] == ["Mary", "Andy"]  # 0.9 + 0.3 > 0.6 + 0.1
    u = tr.update([box(0), box(100)], confidences=[[0.2, 0.1, 0.0], [0.9, 0.0, 0.1]])
    np.testing.assert_allclose(u.confidence, [[1.1, 0.2, 0.0], [1.5, 0.3, 0.2]])
    assert [t.identity for t in u] == ["Andy", "Mary"]  # 0.2 + 1.5 > 1.1 + 0.3
    u = tr.update([box(0), box(100)], confidences=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(u.confidence, [[0.2, 0.1, 0.0], [0.9, 0.0, 0.1]])


def test_a_track_without_evidence_never_takes_an_identity():
    tr = paper_tracker(NAMES)
    u = tr.update([box(0), box(100)], votes=[0, -1])
    assert [t.identity for t in u] == ["Mary", None]


def test_min_identity_confidence_and_hysteresis():
    tr = paper_tracker(NAMES, min_identity_confidence=1.0)
    u = tr.update([box(0)], votes=[0])
    assert u.track(0).identity is None  # one vote is not more than 1
    u = tr.update([box(0)], votes=[0])
    assert u.track(0).identity == "Mary"
    # a tie after a tie: with hysteresis the previous identity holds
    t2 = paper_tracker(NAMES, identity_hysteresis=0.5)
    for v, expected in zip([0, 1, 1, 0], ["Mary", "Mary", "Andy", "Andy"], strict=True):
        u = t2.update([box(0)], votes=[v])
        assert u.track(0).identity == expected
    assert u.track(0).confidences.tolist() == [2, 2, 0]
    assert match_identities([[3, 2]], previous=[1], hysteresis=1.5).tolist() == [1]
    assert match_identities([[3, 2]], previous=[1], hysteresis=0.5).tolist() == [0]
    prev = match_identities([[2, 2]], previous=[1], hysteresis=0.5)
    assert prev.tolist() == [1]
    assert match_identities([[2, 3]], previous=[0], hysteresis=0.5).tolist() == [1]


def test_identity_passes_on_when_its_track_is_removed():
    tr = paper_tracker(NAMES)
    for _ in range(5):
        tr.update([box(0), box(100)], votes=[0, 0])
    u = tr.update([box(0), box(100)], votes=[0, 0])
    holder = u.identity_map()["Mary"]
    other = 1 - holder
    for _ in range(3):
        u = tr.update([box(0) if other == 0 else box(100)], votes=[0])
    assert [t.id for t in u.removed] == [holder]
    assert u.identity_map() == {"Mary": other}


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "boxes, match",
    [
        ([[0, 0, 10]], r"detections: expected boxes of shape \(n, 4\)"),
        ([[0, 0, 10, 10, 1]], r"shape \(1, 5\)"),
        ([[10, 0, 0, 10]], r"x1 > x0 and y1 > y0 .* index 0"),
        ([[0, 0, 10, 10], [0, 5, 10, 5]], r"index 1"),
        ([[0, 0, np.nan, 10]], r"detections: expected finite numbers"),
    ],
)
def test_bad_boxes_are_rejected_with_the_argument_named(boxes, match):
    with pytest.raises(ValueError, match=match):
        FaceTracker(NAMES).update(boxes)


def test_bad_box_types():
    with pytest.raises(TypeError, match="detections: expected real numbers"):
        FaceTracker(NAMES).update("boxes")
    assert as_boxes([]).shape == (0, 4)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(votes=[0]), ValueError, r"votes: expected shape \(2,\)"),
        (dict(votes=[0, 3]), ValueError, r"votes: expected identity indices in \[-1, 2\].*got 3 at index 1"),
        (dict(votes=[0, 0.5]), ValueError, r"votes: expected identity indices"),
        (dict(votes=[0, -2]), ValueError, r"votes: expected identity indices"),
        (dict(votes=[0, 1], confidences=np.zeros((2, 3))), ValueError, r"at most one kind"),
        (dict(confidences=np.zeros((2, 2))), ValueError, r"confidences: expected shape \(2, 3\)"),
        (dict(confidences=[[0, 0, -0.1], [0, 0, 0]]), ValueError, r"confidences: expected non-negative"),
        (dict(confidences=[[0, 0, np.inf], [0, 0, 0]]), ValueError, r"confidences: expected finite"),
        (dict(votes=[0, 1], observed=[1, 0]), ValueError, r"observed: expected a boolean array"),
        (dict(observed=np.array([True, True])), ValueError, r"observed: given without"),
        (dict(poses=[[0, 0, 0]]), ValueError, r"poses: expected shape \(2, 3\)"),
        (dict(thetas=[0, 0, 0]), ValueError, r"thetas: expected shape \(2,\)"),
        (dict(thetas=[0, np.nan]), ValueError, r"thetas: expected finite"),
        (dict(payloads=["a"]), ValueError, r"payloads: expected 2 payloads"),
        (dict(payloads="ab"), TypeError, r"payloads: .* got a string"),
        (dict(timestamp="now"), TypeError, r"timestamp: expected a number"),
        (dict(timestamp=float("nan")), ValueError, r"timestamp: expected a finite"),
    ],
)
def test_bad_observations_are_rejected(kwargs, exc, match):
    tr = FaceTracker(NAMES)
    with pytest.raises(exc, match=match):
        tr.update([box(0), box(100)], **kwargs)
    assert tr.frame_count == 0 and tr.tracks == ()  # a rejected update changes nothing


def test_timestamps_must_increase_and_be_given_always_or_never():
    tr = FaceTracker(NAMES)
    tr.update([box(0)], timestamp=1.0)
    with pytest.raises(ValueError, match=r"timestamp: expected a time after the previous update's 1.0 s, got 1.0"):
        tr.update([box(0)], timestamp=1.0)
    with pytest.raises(ValueError, match=r"timestamp: earlier updates had timestamps"):
        tr.update([box(0)])
    tr2 = FaceTracker(NAMES)
    tr2.update([box(0)])
    with pytest.raises(ValueError, match=r"timestamp: earlier updates had none"):
        tr2.update([box(0)], timestamp=2.0)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(window=0), ValueError, r"window: expected an integer in \[1, 10000\], got 0"),
        (dict(window=2**63), ValueError, r"window: expected an integer in \[1, 10000\], got 9223372036854775808"),
        (dict(window=True), TypeError, r"window: expected an integer"),
        (dict(confirm_after=2.0), ValueError, r"confirm_after: expected an integer in \[1, 1000000\], got 2.0"),
        (dict(remove_after=0), ValueError, r"remove_after: expected an integer in \[1, 1000000\]"),
        (dict(search_scale=0), ValueError, r"search_scale: expected a number in \(0, 100\]"),
        (dict(search_scale=1e308), ValueError, r"search_scale: expected a number in \(0, 100\], got 1e\+308"),
        (dict(search_scale="2"), TypeError, r"search_scale"),
        (dict(min_identity_confidence=-1), ValueError, r"min_identity_confidence"),
        (dict(identity_hysteresis=float("inf")), ValueError, r"identity_hysteresis"),
        (dict(windo=5), TypeError, r"unexpected keyword argument\(s\) \['windo'\]"),
    ],
)
def test_bad_configuration(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        FaceTracker(NAMES, **kwargs)


def test_bad_identities_and_factories():
    with pytest.raises(ValueError, match=r"identities: labels must be distinct, 'Mary'"):
        FaceTracker(["Mary", "Mary"])
    with pytest.raises(TypeError, match=r"identities: expected a sequence of labels or a count"):
        FaceTracker(None)  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(ValueError, match=r"identities: expected an integer >= 0"):
        FaceTracker(-1)
    with pytest.raises(TypeError, match=r"filter_factory: expected an object with create_filter"):
        FaceTracker(NAMES, filter_factory=object())  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(TypeError, match=r"config: expected a TrackerConfig"):
        FaceTracker(NAMES, {"window": 5})  # type: ignore[arg-type]  # the wrong type is the point of the test


def test_bad_confidence_matrix_for_matching():
    with pytest.raises(ValueError, match=r"confidence: expected a 2-D array"):
        match_identities([1, 2])
    with pytest.raises(ValueError, match=r"confidence: expected non-negative"):
        match_identities([[1, -2]])
    with pytest.raises(ValueError, match=r"previous: expected 1 identity indices"):
        match_identities([[1, 2]], previous=[2])
    assert match_identities(np.zeros((0, 3))).tolist() == []
    assert match_identities(np.zeros((2, 0))).tolist() == [-1, -1]


def test_no_identities_at_all_still_tracks():
    tr = FaceTracker(0)
    u = tr.update([box(0)])
    assert u.track(0).identity is None and u.confidence.shape == (1, 0)


def test_poses_and_thetas_may_be_missing_for_some_detections():
    tr = FaceTracker(NAMES)
    u = tr.update([box(0), box(100)], poses=[None, [3, 4, 0.5]], thetas=(0.25, None))
    assert u.track(0).pose is None and u.track(0).theta == 0.25
    assert (p1 := u.track(1).pose) is not None and p1.tolist() == [3, 4, 0.5] and u.track(1).theta is None
    u = tr.update([box(0), box(100)], poses=[[1, 2, 0.1], None], thetas=[None, None])
    assert (p0 := u.track(0).pose) is not None and p0.tolist() == [1, 2, 0.1]
    assert (p1 := u.track(1).pose) is not None and p1.tolist() == [3, 4, 0.5]
    with pytest.raises(ValueError, match=r"poses: expected 2 entries"):
        tr.update([box(0), box(100)], poses=[None])
    with pytest.raises(ValueError, match=r"poses: expected entries of shape \(3,\)"):
        tr.update([box(0), box(100)], poses=[None, [1, 2]])
    with pytest.raises(ValueError, match=r"thetas: expected finite"):
        tr.update([box(0), box(100)], thetas=[None, float("nan")])
