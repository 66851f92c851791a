"""Perception's logic with stand-in stages: which frames detect where, which faces are embedded.

The stand-ins work on synthetic frames of flat bright squares on black: the detector finds
the squares (in the full frame or in a cropped, resized region, like dlib would), the
"embedding" is a square's grey level, the gallery names grey levels, the landmarks span the
box and the head pose is a known function of the box. So every decision of the pipeline can
be checked exactly and fast; tests/test_pipeline_data.py runs the real stages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from gazesel.geometry import face_world_pose
from gazesel.methods import PAPER
from gazesel.tracking import KalmanFilterFactory, NoFilterFactory, SmoothingConfig, TrackerConfig
from gazesel.vision.pipeline import IN_PROCESS, Perception, PerceptionConfig, PerceptionFrame, PerceptionRuntime

cv2 = pytest.importorskip("cv2")

LEVELS = {"Mary": 250, "Andy": 200, "Bill": 150}


@dataclass
class Found:
    xyxy: np.ndarray
    scores: np.ndarray


class SquareDetector:
    def __init__(self) -> None:
        self.calls: list[tuple[int, int]] = []

    def detect(self, image, roi=None):
        self.calls.append(image.shape[:2])
        g = image[:, :, 1]
        boxes = []
        for level in [*LEVELS.values(), 120]:  # one grey level per person (120: a stranger)
            n, _, stats, _ = cv2.connectedComponentsWithStats((np.abs(g.astype(int) - level) < 15).astype(np.uint8))
            for x, y, w, h, area in stats[1:]:
                whole = x > 0 and y > 0 and x + w < g.shape[1] and y + h < g.shape[0]
                if w >= 8 and h >= 8 and whole and 0.8 <= w / h <= 1.25 and area >= 0.8 * w * h:
                    boxes.append([x, y, x + w, y + h])  # only whole, square-ish blobs, like a face detector
        b = np.array(boxes, dtype=float).reshape(-1, 4)
        return Found(b, np.ones(len(b)))


class Landmarks:
    def locate(self, image, boxes):
        b = np.asarray(boxes, float).reshape(-1, 4)
        t = np.linspace(0, 1, 68)
        lines = [np.stack([x0 + (x1 - x0) * t, y0 + (y1 - y0) * t], axis=1) for x0, y0, x1, y1 in b]
        return np.stack(lines).reshape(-1, 68, 2)


@dataclass
class Pose:
    dx: float
    dy: float
    theta: float

    def __bool__(self):
        return True


class HeadPose:
    """dx from the face size, dy from its image column, theta from its row (all exact)."""

    def estimate(self, lm):
        x0, y0 = lm[0]
        x1, y1 = lm[-1]
        return Pose(dx=200.0 / (x1 - x0), dy=(320.0 - (x0 + x1) / 2) / 200.0, theta=((y0 + y1) / 2 - 240.0) / 400.0)


class Embedder:
    def __init__(self) -> None:
        self.calls = 0
        self.faces = 0

    def embed(self, image, boxes, landmarks68=None):
        self.calls += 1
        self.faces += len(boxes)
        out = []
        for x0, y0, x1, y1 in np.asarray(boxes, float):
            cx, cy = int((x0 + x1) / 2), int((y0 + y1) / 2)
            out.append([float(image[cy, cx, 1])])
        return np.array(out).reshape(-1, 1)


@dataclass
class Match:
    identity: str | None


class Gallery:
    names = tuple(LEVELS)

    def identify(self, emb):
        out = []
        for (v,) in emb:
            name = min(LEVELS, key=lambda n: abs(LEVELS[n] - v))
            out.append(Match(name if abs(LEVELS[name] - v) < 20 else None))
        return out

    def confidences(self, emb):
        return np.array([[max(0.0, 1 - abs(LEVELS[n] - v) / 50) for n in LEVELS] for (v,) in emb])


def frame_with(*faces, size=(480, 640)):
    img = np.zeros(size + (3,), np.uint8)
    for name, cx, cy, s in faces:
        img[int(cy - s / 2):int(cy + s / 2), int(cx - s / 2):int(cx + s / 2)] = LEVELS.get(name, 120)
    return img


def in_process(**kw):
    """gazesel's perception with these fields changed, following faces by region detection (the
    fakes' landmarks cannot refit a box); :func:`make` runs it in this process (deterministic)."""
    return PerceptionConfig(follow="detect", **kw)


def make(config=None, camera=None, **kw):
    det, roi, emb = SquareDetector(), SquareDetector(), Embedder()
    p = Perception(
        camera=camera, gallery=Gallery(), config=config or in_process(), runtime=IN_PROCESS,
        detector=det, roi_detector=roi, landmarks=Landmarks(), headpose=HeadPose(), embedder=emb, **kw,
    )
    return p, det, roi, emb


THREE = [("Mary", 150, 200, 60), ("Andy", 320, 230, 60), ("Bill", 490, 260, 60)]  # track ids follow rows
PAPER_TRACKING = dict(tracker=PAPER.tracker, smoothing=None)  # the paper's tracker: windows of 5, raw poses


def test_the_paper_configuration_detects_and_embeds_every_face_every_frame():
    p, det, roi, emb = make(PAPER.perception, **PAPER_TRACKING)
    for f in range(12):
        out = p.process(frame_with(*[(n, x + f, y, s) for n, x, y, s in THREE]))
        assert out.full_detection and out.embedded == 3
    assert len(det.calls) == 12 and roi.calls == [] and emb.faces == 36
    assert [(x.track, x.identity, x.confirmed) for x in out.faces] == [
        (0, "Mary", True), (1, "Andy", True), (2, "Bill", True)]


@pytest.mark.parametrize("tracking, votes", [({}, 3), (PAPER_TRACKING, 1)], ids=["default", "paper-tracker"])
def test_default_redetects_in_regions_and_embeds_only_until_a_face_is_named(tracking, votes):
    cfg = in_process(detect_every=10, reverify_every=0)
    p, det, roi, emb = make(cfg, **tracking)
    # a name takes the votes that exceed min_identity_confidence (2 by default: 3; the paper's 0: 1)
    assert math.floor(p.tracker.config.min_identity_confidence) + 1 == votes
    embedded = []
    for f in range(25):
        out = p.process(frame_with(*[(n, x + 2 * f, y, s) for n, x, y, s in THREE]))
        assert out.full_detection == (f % 10 == 0)
        embedded.append(out.embedded)
        assert len(out.faces) == 3
    assert embedded == [3] * votes + [0] * (25 - votes)  # until named; re-verification is off here
    assert len(det.calls) == 3  # frames 0, 10 and 20
    assert len(roi.calls) == 22 * 3  # one region per track on the other frames
    # regions are resized so the face is about roi_face_px wide
    h, w = roi.calls[0]
    assert abs(w - 60 * 1.5 * 85 / 60) <= 2 and abs(h - 60 * 1.5 * 85 / 60) <= 2
    assert [(x.track, x.identity, x.confirmed, x.confidence) for x in out.faces] == [
        (0, "Mary", True, 1.0), (1, "Andy", True, 1.0), (2, "Bill", True, 1.0)]
    np.testing.assert_allclose(out.faces[0].box, [120 + 48, 170, 180 + 48, 230], atol=0.5)  # resampled region


def test_periodic_reverification_is_spread_one_face_per_frame():
    cfg = in_process(detect_every=1000, reverify_every=10, reverify_jump=None)
    p, det, roi, emb = make(cfg, **PAPER_TRACKING)
    embedded = [p.process(frame_with(*THREE)).embedded for _ in range(30)]
    assert embedded[0] == 3  # one vote names each track (the paper's tracker)
    # each named track is due 10 frames after its last embedding, and one is re-verified per frame
    assert embedded[1:10] == [0] * 9
    assert embedded[10:13] == [1, 1, 1] and embedded[13:20] == [0] * 7 and embedded[20:23] == [1, 1, 1]


def test_a_jump_triggers_an_embedding_at_once():
    cfg = in_process(detect_every=1, reverify_every=0, reverify_jump=0.5)
    p, *_ = make(cfg, **PAPER_TRACKING)  # the window of 5 is full after 5 frames
    for _ in range(6):
        p.process(frame_with(("Mary", 200, 200, 60)))
    assert p.process(frame_with(("Mary", 220, 200, 60))).embedded == 0  # 20 px < 30 px
    assert p.process(frame_with(("Mary", 260, 200, 60))).embedded == 1  # 40 px > 30 px


def test_a_new_person_is_found_at_the_next_full_detection():
    p, *_ = make(in_process(detect_every=4), **PAPER_TRACKING)  # any vote names a track
    for _ in range(3):
        out = p.process(frame_with(("Mary", 150, 200, 60)))
    out = p.process(frame_with(("Mary", 150, 200, 60), ("Bill", 450, 200, 60)))  # frame 3: regions only
    assert [x.track for x in out.faces] == [0]
    out = p.process(frame_with(("Mary", 150, 200, 60), ("Bill", 450, 200, 60)))  # frame 4: full frame
    assert out.full_detection and [x.track for x in out.faces] == [0, 1]
    assert out.faces[1].identity == "Bill" and not out.faces[1].confirmed


def test_a_frame_without_tracks_always_gets_a_full_detection():
    p, det, roi, _ = make(in_process(detect_every=100))
    for _ in range(3):
        assert p.process(frame_with()).full_detection
    assert len(det.calls) == 3 and roi.calls == []


def test_confidences_mode_and_unknown_faces():
    # the stranger's grey level (120) is 30 from Bill's: confidence 0.4, below min_confidence
    # the paper's tracker: any evidence names a track (gazesel's needs a window sum above 2)
    p, *_ = make(in_process(identity_mode="confidences"), **PAPER_TRACKING)
    for _ in range(5):
        out = p.process(frame_with(("Mary", 150, 200, 60), ("Stranger", 450, 200, 60)))
    assert [(x.identity, round(x.confidence, 3)) for x in out.faces] == [("Mary", 1.0), (None, 0.0)]
    p, *_ = make(in_process(identity_mode="confidences", min_confidence=0.3), **PAPER_TRACKING)
    for _ in range(5):
        out = p.process(frame_with(("Mary", 150, 200, 60), ("Stranger", 450, 200, 60)))
    assert [(x.identity, round(x.confidence, 3)) for x in out.faces] == [("Mary", 1.0), ("Bill", 0.4)]
    p2, *_ = make()
    for _ in range(5):
        out = p2.process(frame_with(("Mary", 150, 200, 60), ("Stranger", 450, 200, 60)))
    # gazesel's: Mary is embedded until named (3 votes), the stranger every frame (unknown: nothing)
    np.testing.assert_array_equal(out.update.confidence, [[3, 0, 0], [0, 0, 0]])
    assert [x.identity for x in out.faces] == ["Mary", None]


def test_world_poses_follow_eqs_1_to_3_and_the_frame_keeps_its_timestamp():
    p, *_ = make(**PAPER_TRACKING)  # raw poses: each frame's Eqs 1-3 exactly
    own = np.array([1.0, 2.0, 0.5])
    for f in range(5):
        out = p.process(frame_with(("Mary", 150, 200, 60), ("Bill", 450, 300, 50)), robot_pose=own,
                        timestamp=10.0 + f / 30)
        assert out.timestamp == pytest.approx(10.0 + f / 30) and out.update.timestamp == out.timestamp
        assert [x.confirmed for x in out.faces] == [f >= 4] * 2  # the paper's window of 5
    mary, bill = out.faces
    hp = HeadPose()
    for face, track in zip((mary, bill), out.update.tracks, strict=True):
        pose = hp.estimate(Landmarks().locate(None, face.box[None])[0])
        assert (face.dx, face.dy, face.theta) == pytest.approx((pose.dx, pose.dy, pose.theta))
        wp = face_world_pose(own, pose.dx, pose.dy, pose.theta)
        np.testing.assert_allclose(face.world_pose, wp)
        np.testing.assert_array_equal(track.pose, face.world_pose)  # what a robot's reporter scores
    assert out.identities == ("Mary", "Andy", "Bill") and [x.identity for x in out.faces] == ["Mary", "Bill"]
    assert not hasattr(out, "scores") and not hasattr(out, "robots")  # scores are the reporter's (gazesel.robot)


def test_a_frame_without_a_timestamp_has_none():
    p, *_ = make()
    assert p.process(frame_with(("Mary", 150, 200, 60))).timestamp is None


def test_json_lines_have_the_documented_form():
    p, *_ = make()
    for _ in range(5):
        out = p.process(frame_with(("Andy", 150, 200, 60)))
    j = out.to_json()
    assert set(j) == {"frame", "faces"} and j["frame"] == 4
    (face,) = j["faces"]
    assert set(face) == {"track", "identity", "confirmed", "box", "theta_deg"}
    assert face["track"] == 0 and face["identity"] == "Andy" and face["confirmed"] is True
    np.testing.assert_allclose(face["box"], [120.0, 170.0, 180.0, 230.0], atol=0.5)
    assert all(round(v, 1) == v for v in face["box"])
    assert face["theta_deg"] == pytest.approx(math.degrees((200 - 240) / 400), abs=0.01)


def test_without_gallery_or_camera_faces_are_tracked_only():
    p = Perception(camera=None, gallery=None, detector=SquareDetector(), roi_detector=SquareDetector(),
                   config=in_process(), runtime=IN_PROCESS)
    out = p.process(frame_with(("Mary", 150, 200, 60)))
    assert p.identities == () and out.faces[0].identity is None and out.faces[0].theta is None
    assert out.faces[0].world_pose is None and out.embedded == 0


def test_the_default_tracker_is_gazesels_and_the_paper_pipeline_is_explicit():
    p, *_ = make()
    assert p.tracker.config == TrackerConfig() and TrackerConfig().max_size_ratio == 2.0
    assert isinstance(p.tracker.filter_factory, KalmanFilterFactory)
    assert p.tracker.filter_factory.config == SmoothingConfig()
    assert PerceptionConfig().detect_every == 10 and PerceptionConfig().reverify_every > 0
    assert (PerceptionRuntime().workers, PerceptionConfig().follow) == (2, "refit")  # a camera's every frame
    assert PerceptionRuntime.default_for(PerceptionConfig()) == PerceptionRuntime()
    # the paper: a search every frame, in order
    assert (PerceptionRuntime.default_for(PAPER.perception), PAPER.perception.follow) == (IN_PROCESS, "detect")
    p, *_ = make(PAPER.perception, **PAPER_TRACKING)
    assert p.tracker.config == PAPER.tracker and PAPER.tracker.max_size_ratio == math.inf
    assert isinstance(p.tracker.filter_factory, NoFilterFactory)
    cfg = PAPER.perception
    assert (cfg.detect_every, cfg.reverify_every, cfg.reverify_jump) == (1, 1, None)


def test_tracker_configuration_and_smoothing_pass_through():
    p, *_ = make(in_process(), tracker=TrackerConfig(confirm_after=2), filter_factory=KalmanFilterFactory())
    p.process(frame_with(("Mary", 150, 200, 60)), robot_pose=(0, 0, 0))
    out = p.process(frame_with(("Mary", 150, 200, 60)), robot_pose=(0, 0, 0))
    assert out.faces[0].confirmed and isinstance(p.tracker.filter_factory, KalmanFilterFactory)
    assert p.tracker.config == TrackerConfig(confirm_after=2)
    smooth = SmoothingConfig(position_std=0.3)
    p, *_ = make(smoothing=smooth)
    assert p.tracker.filter_factory.config == smooth


def test_the_world_poses_are_the_smoothed_track_poses():
    # gazesel's default: the tracks' poses are Kalman-filtered; a face's world pose is its
    # track's (what a robot's reporter scores), not the frame's raw measurement
    p, *_ = make()
    own = np.array([1.0, 2.0, 0.5])
    for f in range(6):
        out = p.process(frame_with(("Mary", 150 + 6 * f, 200 + 4 * f, 60)), robot_pose=own)
    (face,) = out.faces
    (track,) = out.update.tracks
    assert face.confirmed and face.identity == "Mary"
    np.testing.assert_array_equal(face.world_pose, track.pose)
    raw = HeadPose().estimate(Landmarks().locate(None, face.box[None])[0])
    assert np.abs(face_world_pose(own, raw.dx, raw.dy, raw.theta) - track.pose).max() > 1e-6  # filtered


@pytest.mark.parametrize("tracking, tracks", [({}, [0]), (PAPER_TRACKING, [5])], ids=["default", "paper-tracker"])
def test_the_robots_turn_moves_the_tracks_with_ego_motion(tracking, tracks):
    # a robot turning left 0.14 rad per frame moves a face ~80 px across the image, past the
    # search area (+-60 px for a 60 px face): the default tracker (ego_motion) moves the
    # tracks' boxes by the turn first and keeps one track; the paper's starts one per frame
    from gazesel.vision import PinholeCamera

    camera = PinholeCamera.from_fov(640, 480, math.radians(60.0))
    p, *_ = make(in_process(detect_every=1), camera, **tracking)
    bearing = math.radians(20.0)
    for k in range(6):
        yaw = 0.14 * k
        u = camera.cx - camera.fx * math.tan(bearing - yaw)
        out = p.process(frame_with(("Mary", u, 240, 60)), robot_pose=(0.0, 0.0, yaw))
        assert len(out.faces) == 1
    assert [f.track for f in out.faces] == tracks
    # without a camera (no focal length) nothing is moved, whatever the config says
    p, *_ = make(in_process(detect_every=1))
    for k in range(6):
        u = 320.0 - 554.0 * math.tan(bearing - 0.14 * k)
        out = p.process(frame_with(("Mary", u, 240, 60)), robot_pose=(0.0, 0.0, 0.14 * k))
    assert [f.track for f in out.faces] == [5]


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(robot_pose=[0, 0]), ValueError, r"robot_pose: expected poses of shape \(\.\.\., 3\)"),
        (dict(robot_pose=[[0, 0, 0]]), ValueError, r"robot_pose: expected one pose"),
        (dict(fleet_poses=[[0, 0, 0]]), TypeError, r"fleet_poses"),  # scores are the reporter's
        (dict(robots=["a"]), TypeError, r"robots"),
        (dict(timestamp="now"), TypeError, r"timestamp: expected a number of seconds"),
    ],
)
def test_bad_poses_are_rejected(kwargs, exc, match):
    p, *_ = make()
    with pytest.raises(exc, match=match):
        p.process(frame_with(), **kwargs)


def test_bad_images_and_configuration_are_rejected():
    p, *_ = make()
    with pytest.raises(TypeError, match=r"image: expected dtype uint8"):
        p.process(np.zeros((10, 10, 3)))
    with pytest.raises(ValueError, match=r"image: expected shape \(H, W, 3\)"):
        p.process(np.zeros((10, 10), np.uint8))
    bad_configs: list[tuple[dict[str, Any], str]] = [
        (dict(detect_every=0), r"detect_every: expected an integer in \[1, 1000000\], got 0"),
        (dict(roi_scale=-1.0), r"roi_scale: expected a number in \(0, 20\]"),
        (dict(roi_face_px=1e308), r"roi_face_px: expected a number of pixels in \[16, 1024\] \(null: off\)"),
        (dict(roi_nms_iou=1.5), r"roi_nms_iou: expected a number in \(0, 1\]"),
        (dict(identity_mode="argmax"), r"identity_mode: expected one of"),
        (dict(reverify_every=-1), r"reverify_every: expected an integer in \[0, 1000000\]"),
    ]
    for kw, match in bad_configs:
        with pytest.raises(ValueError, match=match):
            PerceptionConfig(**kw)
    with pytest.raises(TypeError, match=r"tracker: expected a TrackerConfig"):
        Perception(tracker={"window": 5},  # type: ignore[arg-type]  # the wrong type is the point of the test
                   detector=SquareDetector(), roi_detector=SquareDetector())
    with pytest.raises(TypeError, match=r"smoothing: expected a SmoothingConfig"):
        Perception(smoothing={"position_std": 0.1},  # type: ignore[arg-type]  # the wrong type is the point of the test
                   detector=SquareDetector(), roi_detector=SquareDetector())
    with pytest.raises(TypeError, match=r"detector: expected an object with a detect\(\) method"):
        Perception(detector=object(), roi_detector=SquareDetector())
    with pytest.raises(TypeError, match=r"config: expected a PerceptionConfig"):
        Perception(config={},  # type: ignore[arg-type]  # the wrong type is the point of the test
                   detector=SquareDetector(), roi_detector=SquareDetector())


def test_the_runtime_is_checked_and_holds_the_process_details():
    assert PerceptionRuntime() == PerceptionRuntime(workers=2, worker_start="spawn", worker_nice=5, file_wait=0.0)
    for kw, match in ((dict(workers=17), r"workers: expected an integer in \[0, 16\], got 17"),
                      (dict(worker_nice=20), r"worker_nice: expected an integer in \[0, 19\]"),
                      (dict(file_wait=-1.0), r"file_wait: expected a number of seconds in \[0, 3600\]"),
                      (dict(worker_start="fork"), r"worker_start: expected one of \('spawn', 'forkserver'\)")):
        with pytest.raises(ValueError, match=match):
            PerceptionRuntime(**kw)
    assert PerceptionRuntime().for_file() == PerceptionRuntime(file_wait=1.0)  # a file waits for its workers
    assert IN_PROCESS.for_file() is IN_PROCESS  # in process nothing is in flight
    assert PerceptionRuntime(file_wait=3.0).for_file().file_wait == 3.0
    with pytest.raises(TypeError, match="workers"):  # not a choice of the algorithm any more
        PerceptionConfig(workers=0)  # type: ignore[call-arg]  # the moved field is the point of the test
    with pytest.raises(TypeError, match=r"runtime: expected a PerceptionRuntime or None, got dict"):
        Perception(runtime={"workers": 0},  # type: ignore[arg-type]  # the wrong type is the point of the test
                   detector=SquareDetector(), roi_detector=SquareDetector())
    p, *_ = make()
    assert p.runtime is IN_PROCESS and p.workers is None and p.start() is p  # nothing to start in process
    p = Perception(detector=SquareDetector(), roi_detector=SquareDetector(), config=PAPER.perception)
    assert p.runtime == IN_PROCESS  # the paper's search every frame runs in process by default


def test_a_perception_field_that_moved_to_the_runtime_is_named_with_where_it_went():
    from gazesel.vision.runtime import RUNTIME_FIELDS, check_no_runtime_fields

    assert RUNTIME_FIELDS == ("workers", "worker_start", "worker_nice", "file_wait")
    check_no_runtime_fields({"detect_every": 5}, "m.json: perception")  # nothing moved: no error
    with pytest.raises(ValueError, match=r"^m\.json: perception\.file_wait: not a perception field: workers, "
                                         r"worker_start, worker_nice, file_wait are process details of "
                                         r"gazesel\.vision\.PerceptionRuntime"):
        check_no_runtime_fields({"file_wait": 1, "workers": 0}, "m.json: perception")


def test_process_takes_the_image_and_only_the_robot_pose_and_time_by_keyword():
    import inspect

    params = inspect.signature(Perception.process).parameters
    assert list(params) == ["self", "image", "robot_pose", "timestamp"]
    assert all(params[k].kind is inspect.Parameter.KEYWORD_ONLY for k in ("robot_pose", "timestamp"))


def test_process_does_not_modify_the_frame():
    p, *_ = make()
    img = frame_with(*THREE)
    copy = img.copy()
    out = p.process(img, robot_pose=(0, 0, 0))
    assert isinstance(out, PerceptionFrame)
    np.testing.assert_array_equal(img, copy)


def _swap_run(cfg, n):
    p, *_ = make(cfg)
    held = []
    for f in range(n):
        left, right = ("Mary", "Bill") if f < 7 else ("Bill", "Mary")  # the tracks swap people at frame 7
        out = p.process(frame_with((left, 150, 200, 60), (right, 450, 200, 60)))
        held.append(tuple(x.identity for x in out.faces))
    return held


def test_a_disputed_identity_is_reverified_until_it_is_corrected():
    cfg = in_process(detect_every=1000, reverify_every=10, reverify_jump=None)
    held = _swap_run(cfg, 24)
    assert held[2] == ("Mary", "Bill")  # named by their third votes (frames 0-2)
    assert held[11] == ("Mary", "Bill")  # swapped at frame 7, nothing checked yet
    # frame 12 re-verifies track 0 (both due 10 frames after their last embedding, one per frame),
    # frame 13 track 1; the disagreeing tracks are then embedded every frame until their windows
    # outvote the past: 3 votes and the hysteresis of 5, so 9 votes
    fixed = next(f for f in range(12, 24) if held[f] == ("Bill", "Mary"))
    assert fixed <= 12 + 9 and all(h == ("Bill", "Mary") for h in held[fixed:])
    slow = _swap_run(in_process(detect_every=1000, reverify_every=10, reverify_jump=None,
                                      reverify_disputed=False), 24)
    assert slow[23] == ("Mary", "Bill")  # one vote per 10 frames cannot outvote the window so soon


def _occlusion_run(cfg):
    p, *_ = make(cfg)
    counts = []
    # Bill walks behind Mary (Mary drawn in front) and comes out on her other side
    bill = [300, 288, 276, 264, 252, 240, 228, 200, 150]  # steps small enough for its 1.5x region
    mary = [200] * 5 + [205] * 4
    script = [((b, 200), (m, 200)) for b, m in zip(bill, mary, strict=True)]
    for (bx, by), (mx, my) in script:
        img = frame_with(("Bill", bx, by, 60), ("Mary", mx, my, 60))  # later squares are in front
        out = p.process(img)
        counts.append(len(out.faces))
    return counts, out


def test_a_face_coming_out_from_behind_another_is_found_in_the_widened_region():
    cfg = in_process(detect_every=1000)
    counts, out = _occlusion_run(cfg)
    assert counts == [2] * 5 + [1, 1, 1, 2]  # hidden in frames 5-7, found again in frame 8
    assert not out.full_detection and sorted(x.identity for x in out.faces) == ["Bill", "Mary"]
    counts, _ = _occlusion_run(in_process(detect_every=1000, occluder_roi_scale=None))
    assert counts == [2] * 5 + [1, 1, 1, 1]  # only the next full-frame detection would find Bill


class _LaggingPool:
    """A stand-in for PerceptionWorkers: one search worker and one embedding worker whose jobs
    run at once in this process and come back ``lag`` calls of ``results()`` later."""

    def __init__(self, n, detector, embedder=None, *, start_method="spawn", nice=10, lag=1):
        from gazesel.vision.workers import WorkerResult

        self.result = WorkerResult
        self.detector, self.embedder, self.lag = detector, embedder, lag
        self.calls, self.jobs, self.busy = 0, [], {"search": False, "embed": False}
        self.embedded_frames: list[int] = []

    def start(self):
        return self

    def close(self):
        pass

    def search_free(self):
        return not self.busy["search"]

    def embed_free_count(self):
        return int(not self.busy["embed"])

    def submit_quick(self, frame, image):
        return False  # no quick searches here: the searches come back at the next look anyway

    def submit_search(self, frame, image, first_pass=False):
        found = self.detector.detect(image)
        self.busy["search"] = True
        self.jobs.append(("search", self.calls + self.lag, frame, None, (found.xyxy, found.scores)))
        return True

    def submit_embed(self, frame, job, images, boxes, landmarks):
        value = np.concatenate([self.embedder.embed(img, np.reshape(b, (1, 4))) for img, b in
                                zip(images, boxes, strict=True)])
        self.busy["embed"] = True
        self.embedded_frames.append(frame)
        self.jobs.append(("embed", self.calls + self.lag, frame, job, value))
        return True

    def results(self, wait=0.0):
        self.calls += 1
        done = [j for j in self.jobs if j[1] <= self.calls]
        self.jobs = [j for j in self.jobs if j[1] > self.calls]
        for kind, *_ in done:
            self.busy[kind] = False
        return [self.result(kind, frame, job, value) for kind, _, frame, job, value in done]


def test_with_workers_searches_and_embeddings_join_the_frames_after_they_were_sent(monkeypatch):
    import gazesel.vision.workers as workers

    pools: list[_LaggingPool] = []

    def pool(*args, **kwargs):
        pools.append(_LaggingPool(*args, **kwargs))
        return pools[-1]

    monkeypatch.setattr(workers, "PerceptionWorkers", pool)
    det, roi, emb = SquareDetector(), SquareDetector(), Embedder()
    p = Perception(gallery=Gallery(), config=in_process(), runtime=PerceptionRuntime(workers=2), detector=det,
                   roi_detector=roi, landmarks=Landmarks(), headpose=HeadPose(), embedder=emb,
                   tracker=PAPER.tracker, smoothing=None)
    outs = [p.process(frame_with(("Mary", 150 + f, 200, 60), ("Bill", 450, 200, 60))) for f in range(8)]
    (started,) = pools
    assert p.workers is started
    # each search is back at the next look (the same frame): its faces join the frame it searched
    assert all(o.full_detection and len(o.faces) == 2 for o in outs) and p.searches == 8 == len(det.calls)
    # the embedding sent after a frame's update (one face per job) joins the next frame; a face without
    # a name goes first (Mary, then Bill); named (one vote, the paper's tracker), they are re-verified
    # only after reverify_every (30) frames
    assert started.embedded_frames == [0, 1] and [o.embedded for o in outs] == [0, 1, 1] + [0] * 5
    assert [[f.embedded for f in o.faces] for o in outs[1:3]] == [[True, False], [False, True]]
    assert [f.identity for f in outs[2].faces] == ["Mary", "Bill"] and emb.faces == len(started.embedded_frames)
    assert [(f.identity, f.confirmed) for f in outs[-1].faces] == [("Mary", True), ("Bill", True)]
    p.close()
    assert p.workers is None
