"""The paper's 8 points, the landmark error metric, and dlib's 68 points on manual annotations."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.vision.detect import Detections
from gazesel.vision.landmarks import (
    MIRROR_68,
    PAPER_POINT_INDICES,
    PAPER_POINTS,
    LandmarkDetector,
    interocular_distance,
    normalized_mean_error,
    paper_points,
)


def test_paper_points_pick_the_named_landmarks():
    lm = np.arange(68 * 2, dtype=float).reshape(68, 2)
    pts = paper_points(lm)
    assert pts.shape == (8, 2)
    expected = {"sellion": lm[27], "right_eye": lm[36], "left_eye": lm[45], "right_ear": lm[0],
                "left_ear": lm[16], "menton": lm[8], "nose": lm[30], "stomion": (lm[62] + lm[66]) / 2}
    assert PAPER_POINTS == ("sellion", "right_eye", "left_eye", "right_ear", "left_ear", "menton", "nose", "stomion")
    for i, name in enumerate(PAPER_POINTS):
        np.testing.assert_array_equal(pts[i], expected[name])
    assert PAPER_POINT_INDICES["stomion"] == (62, 66)


def test_paper_points_broadcast_and_do_not_mutate():
    lm = np.random.default_rng(0).normal(size=(2, 3, 68, 2))
    before = lm.copy()
    out = paper_points(lm)
    assert out.shape == (2, 3, 8, 2)
    np.testing.assert_array_equal(out[1, 2], paper_points(lm[1, 2]))
    np.testing.assert_array_equal(lm, before)


@pytest.mark.parametrize("bad, match", [(np.zeros((67, 2)), r"\(\.\.\., 68, 2\), got \(67, 2\)"),
                                        (np.zeros(68), r"got \(68,\)"),
                                        (np.full((68, 2), np.nan), "finite")])
def test_paper_points_reject_bad_shapes(bad, match):
    with pytest.raises(ValueError, match=match):
        paper_points(bad)


def test_mirror_map_is_an_involution_that_swaps_sides():
    assert sorted(MIRROR_68) == list(range(68))
    assert all(MIRROR_68[MIRROR_68[i]] == i for i in range(68))
    assert (MIRROR_68[36], MIRROR_68[0], MIRROR_68[48], MIRROR_68[30], MIRROR_68[8]) == (45, 16, 54, 30, 8)


@settings(max_examples=50)
@given(st.floats(0.1, 10), st.floats(-100, 100), st.floats(-100, 100), st.floats(-np.pi, np.pi))
def test_nme_is_invariant_to_similarity_transforms(scale, tx, ty, angle):
    rng = np.random.default_rng(3)
    truth = rng.uniform(0, 100, (68, 2))
    truth[36], truth[45] = (20, 50), (80, 50)
    pred = truth + rng.normal(0, 2, (68, 2))
    c, s = np.cos(angle), np.sin(angle)
    r = np.array([[c, -s], [s, c]])

    def move(p):
        return scale * p @ r.T + (tx, ty)

    assert normalized_mean_error(move(pred), move(truth)) == pytest.approx(normalized_mean_error(pred, truth))


def test_nme_reference_value():
    truth = np.zeros((68, 2))
    truth[45] = (100.0, 0.0)
    assert interocular_distance(truth) == 100.0
    assert normalized_mean_error(truth + (3.0, 4.0), truth) == pytest.approx(0.05)
    assert normalized_mean_error(truth, truth) == 0.0
    with pytest.raises(ValueError, match="same shape"):
        normalized_mean_error(np.zeros((2, 68, 2)), truth)


def _aflw_truth(shared_data):
    arr = np.load(shared_data / "3ddfa" / "test.configs" / "AFLW2000-3D-Reannotated.pts68.npy")
    with open(shared_data / "aflw2000_subset" / "pose_labels_deg.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return arr, rows


@pytest.mark.data
@pytest.mark.slow
def test_dlib_landmarks_against_manual_annotations(shared_data):
    cv2 = pytest.importorskip("cv2")
    from gazesel.vision.detect import HogFaceDetector

    arr, rows = _aflw_truth(shared_data)
    det, lmd = HogFaceDetector(1), LandmarkDetector()
    errors = []
    for row in rows:
        if abs(float(row["yaw_deg"])) > 30 or abs(float(row["pitch_deg"])) > 30:
            continue
        img = cv2.imread(str(shared_data / "aflw2000_subset" / "data" / "JPEG" / row["image"]))
        found = det.detect(img)
        if not len(found):
            continue
        truth = arr[int(row["row_in_3ddfa_AFLW2000-3D_arrays"])].T.astype(float)
        i = int(np.argmax(found.widths))
        lm = lmd.locate(img, found[i])
        assert lm.shape == (1, 68, 2)
        errors.append(float(normalized_mean_error(lm[0], truth)))
    assert len(errors) >= 20
    # dlib's predictor: a median of about 3.5 % of the inter-ocular distance on these near-frontal
    # faces, a few faces (elongated by dlib) near 20 % (docs/accuracy.md)
    assert np.median(errors) < 0.045
    assert np.mean(np.array(errors) < 0.08) > 0.75


@pytest.mark.data
def test_locate_accepts_detections_boxes_and_empty(shared_data):
    cv2 = pytest.importorskip("cv2")
    img = cv2.imread(str(shared_data / "aflw2000_subset" / "data" / "JPEG" / "image00002.jpg"))
    lmd = LandmarkDetector()
    box = np.array([150.0, 160.0, 310.0, 330.0])
    a = lmd.locate(img, Detections(box[None], np.array([1.0])))
    b = lmd.locate(img, box)
    c = lmd.locate(img, [box, box])
    np.testing.assert_array_equal(a, b)
    assert c.shape == (2, 68, 2) and np.array_equal(c[1], a[0])
    assert lmd.locate(img, Detections.empty()).shape == (0, 68, 2)
    assert lmd.locate(img, np.zeros((0, 4))).shape == (0, 68, 2)
    with pytest.raises(ValueError, match="x0 < x1"):
        lmd.locate(img, [10, 10, 5, 20])
    with pytest.raises(ValueError, match=r"\(_, 4\)"):
        lmd.locate(img, np.zeros((2, 3)))


@pytest.mark.data
def test_flip_average_is_mirror_equivariant_and_between_the_two_passes(shared_data):
    cv2 = pytest.importorskip("cv2")
    from gazesel.vision.landmarks import MIRROR_68

    img = cv2.imread(str(shared_data / "aflw2000_subset" / "data" / "JPEG" / "image00002.jpg"))
    last = img.shape[1] - 1
    box = np.array([150.0, 160.0, 310.0, 330.0])
    mbox = np.array([last + 1 - box[2], box[1], last + 1 - box[0], box[3]])  # the same pixels, mirrored
    mimg = np.ascontiguousarray(img[:, ::-1])

    def mirror(lm):
        out = lm[..., list(MIRROR_68), :].copy()
        out[..., 0] = last - out[..., 0]
        return out

    plain, flip = LandmarkDetector(), LandmarkDetector(flip_average=True)
    a, m = plain.locate(img, box)[0], plain.locate(mimg, mbox)[0]
    f = flip.locate(img, box)[0]
    # by definition: the mean of the plain pass and the mirrored pass mapped back
    np.testing.assert_allclose(f, 0.5 * (a + mirror(m)), atol=1e-12)
    # so mirroring the input mirrors the output exactly (plain dlib is not equivariant)
    np.testing.assert_allclose(flip.locate(mimg, mbox)[0], mirror(f), atol=1e-12)
    assert np.abs(a - mirror(m)).max() > 0.5
    assert np.all(f == np.round(2 * f) / 2)  # dlib's points are whole pixels
    assert flip.locate(img, np.zeros((0, 4))).shape == (0, 68, 2)
    assert repr(flip) == "LandmarkDetector(flip_average=True)" and repr(plain) == "LandmarkDetector()"
    with pytest.raises(TypeError, match="flip_average: expected a bool, got str"):
        LandmarkDetector(flip_average="yes")  # type: ignore[arg-type]  # the wrong type is the point of the test


@pytest.mark.data
def test_locate_with_spread_measures_the_two_passes(shared_data):
    cv2 = pytest.importorskip("cv2")
    from gazesel.vision.landmarks import MIRROR_68

    img = cv2.imread(str(shared_data / "aflw2000_subset" / "data" / "JPEG" / "image00002.jpg"))
    last = img.shape[1] - 1
    box = np.array([150.0, 160.0, 310.0, 330.0])
    mimg = np.ascontiguousarray(img[:, ::-1])
    plain, flip = LandmarkDetector(), LandmarkDetector(flip_average=True)
    a = plain.locate(img, box)[0]
    m = plain.locate(mimg, [last + 1 - box[2], box[1], last + 1 - box[0], box[3]])[0][list(MIRROR_68)]
    m[:, 0] = last - m[:, 0]
    lm, spread = plain.locate_with_spread(img, [box, box])
    assert lm.shape == (2, 68, 2) and spread.shape == (2,)
    np.testing.assert_array_equal(lm[0], a)  # the landmarks stay those of locate()
    expected = np.linalg.norm(a - m, axis=1).mean() / np.linalg.norm(a[45] - a[36])
    np.testing.assert_allclose(spread, [expected, expected], rtol=1e-12)
    lm_f, spread_f = flip.locate_with_spread(img, box)
    np.testing.assert_allclose(lm_f[0], flip.locate(img, box)[0], atol=0)
    # the same distance, over the averaged face's eye-corner distance
    assert spread_f[0] == pytest.approx(np.linalg.norm(a - m, axis=1).mean() / interocular_distance(lm_f[0]))
    empty = plain.locate_with_spread(img, np.zeros((0, 4)))
    assert empty[0].shape == (0, 68, 2) and empty[1].shape == (0,)


def test_a_box_wholly_outside_the_image_is_rejected_not_given_made_up_points():
    pytest.importorskip("dlib")
    img = np.full((100, 120, 3), 90, np.uint8)
    lmd = LandmarkDetector()
    for box in ([1000.0, 1000.0, 1100.0, 1100.0], [-50.0, 10.0, 0.0, 60.0], [10.0, 100.0, 60.0, 150.0]):
        with pytest.raises(ValueError) as info:
            lmd.locate(img, [[10.0, 10.0, 60.0, 60.0], box])
        assert str(info.value) == (f"detections_or_boxes: box 1 = {box} lies outside the 120 x 100 image: "
                                   "no pixels to locate landmarks in")
    # a box that only reaches past the border (as dlib's may) is still located
    assert lmd.locate(img, [[-20.0, -20.0, 40.0, 40.0]]).shape == (1, 68, 2)
