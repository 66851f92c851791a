"""Detections (struct of arrays, validated) and the dlib face detectors on real photos."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from gazesel.vision.detect import (
    CnnFaceDetector,
    Detections,
    FaceDetector,
    HogFaceDetector,
    box_iou,
    check_image,
    check_roi,
)

cv2 = pytest.importorskip("cv2")
pytest.importorskip("dlib")


# -- Detections ---------------------------------------------------------------------------

def test_detections_validation_messages():
    with pytest.raises(ValueError, match=r"xyxy: expected shape \(_, 4\), got \(3, 5\)"):
        Detections(np.zeros((3, 5)), np.zeros(3))
    with pytest.raises(ValueError, match=r"scores: expected shape \(2,\) to match xyxy, got \(3,\)"):
        Detections(np.zeros((2, 4)), np.zeros(3))
    with pytest.raises(ValueError, match="xyxy: expected finite"):
        Detections(np.array([[0, 0, np.nan, 1]]), np.array([1.0]))
    with pytest.raises(ValueError, match=r"x0 <= x1 and y0 <= y1, got \[5.0, 0.0, 1.0, 1.0\] at row 0"):
        Detections(np.array([[5.0, 0, 1, 1]]), np.array([1.0]))
    with pytest.raises(TypeError, match="xyxy: expected real numbers"):
        Detections("boxes", [1.0])  # type: ignore[arg-type]  # the wrong type is the point of the test


def test_detections_copy_freeze_and_index():
    boxes = np.array([[0, 0, 10, 10], [5, 5, 20, 25], [1, 2, 3, 4]], dtype=np.float32)
    scores = np.array([0.5, 2.0, -0.1])
    d = Detections(boxes, scores)  # type: ignore[arg-type]  # float32 boxes, stored as float64, are the point of the test
    boxes[0, 0] = 99  # the caller's array is not shared
    assert d.xyxy[0, 0] == 0 and d.xyxy.dtype == np.float64 and d.scores.dtype == np.float64
    with pytest.raises(ValueError):
        d.xyxy[0, 0] = 1  # read-only
    assert len(d) == 3
    one = d[1]
    assert isinstance(one, Detections) and len(one) == 1 and one.scores.tolist() == [2.0]
    assert d[-1].xyxy.tolist() == [[1, 2, 3, 4]]
    assert d[1:].scores.tolist() == [2.0, -0.1]
    assert d[d.scores > 0].scores.tolist() == [0.5, 2.0]
    assert d[[2, 0]].scores.tolist() == [-0.1, 0.5]
    with pytest.raises(IndexError):
        d[3]
    np.testing.assert_array_equal(d.widths, [10, 15, 2])
    np.testing.assert_array_equal(d.heights, [10, 20, 2])
    np.testing.assert_array_equal(d.centers[1], [12.5, 15])
    assert d.shifted(1, 2).xyxy[0].tolist() == [1, 2, 11, 12]
    assert d.scaled(2).xyxy[1].tolist() == [10, 10, 40, 50]
    assert [len(x) for x in d] == [1, 1, 1]


def test_empty_detections():
    empties = (Detections(np.zeros((0, 4)), []), Detections([], []))  # type: ignore[arg-type]  # lists are the point of the test
    for d in (Detections(), Detections.empty(), *empties):
        assert len(d) == 0 and d.xyxy.shape == (0, 4) and d.scores.shape == (0,)
    assert Detections() == Detections.empty()


def test_box_iou_reference_values():
    a = [[0, 0, 10, 10]]
    b = [[0, 0, 10, 10], [5, 0, 15, 10], [10, 10, 20, 20], [2, 2, 4, 4]]
    np.testing.assert_allclose(box_iou(a, b), [[1.0, 50 / 150, 0.0, 4 / 100]])
    assert box_iou(np.zeros((0, 4)), b).shape == (0, 4)


def test_check_image_and_roi():
    with pytest.raises(TypeError, match="numpy array, got list"):
        check_image([[1, 2, 3]])
    with pytest.raises(TypeError, match="uint8"):
        check_image(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(ValueError, match=r"expected shape \(H, W, 3\) \(BGR\), got \(4, 4\)"):
        check_image(np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match=r"got \(0, 4, 3\)"):
        check_image(np.zeros((0, 4, 3), np.uint8))
    shape = (100, 200, 3)
    assert check_roi([0, 0, 200, 100], shape) == (0, 0, 200, 100)
    with pytest.raises(ValueError, match="roi: expected 0 <= x0 < x1 <= 200"):
        check_roi([10, 10, 201, 50], shape)
    with pytest.raises(ValueError, match="roi: expected 0 <= x0 < x1"):
        check_roi([10, 10, 10, 50], shape)
    with pytest.raises(ValueError, match="whole pixels"):
        check_roi([0.5, 0, 10, 10], shape)
    with pytest.raises(ValueError, match=r"roi: expected \(x0, y0, x1, y1\)"):
        check_roi([0, 0, 10], shape)


def test_face_detector_is_abstract_and_roi_is_shifted():
    with pytest.raises(TypeError):
        FaceDetector()  # type: ignore[abstract]  # instantiating the abstract class is what is tested

    class Fixed(FaceDetector):
        def __init__(self):
            self.seen = []

        def _detect(self, image):
            self.seen.append(image.shape)
            return Detections(np.array([[1.0, 2, 3, 4]]), np.array([1.0]))

    f = Fixed()
    img = np.zeros((50, 80, 3), np.uint8)
    assert f.detect(img).xyxy.tolist() == [[1, 2, 3, 4]]
    assert f.detect(img, roi=(10, 20, 40, 50)).xyxy.tolist() == [[11, 22, 13, 24]]
    assert f.seen == [(50, 80, 3), (30, 30, 3)]


@pytest.mark.parametrize("upsample, error", [(-1, ValueError), (5, ValueError), (1.5, ValueError),
                                             (True, TypeError), ("1", TypeError)])
def test_upsample_is_checked(upsample, error):
    with pytest.raises(error, match=r"upsample: expected an integer in \[0, 4\], got"):
        HogFaceDetector(upsample)


def test_blank_frame_has_no_faces():
    img = np.full((240, 320, 3), 127, np.uint8)
    assert len(HogFaceDetector(0).detect(img)) == 0


# -- real photos ---------------------------------------------------------------------------

def _truth(xml, name):
    for img in ET.parse(xml).getroot().iter("image"):
        if img.get("file") == name:
            return np.array([[float(b.attrib["left"]), float(b.attrib["top"]),
                              float(b.attrib["left"]) + float(b.attrib["width"]),
                              float(b.attrib["top"]) + float(b.attrib["height"])] for b in img.iter("box")])
    raise KeyError(name)


@pytest.mark.data
def test_hog_finds_the_labelled_faces_and_no_dogs(shared_data):
    base = shared_data / "dlib" / "examples" / "faces"
    img = cv2.imread(str(base / "2008_002506.jpg"))
    before = img.copy()
    det = HogFaceDetector(upsample=0)
    found = det.detect(img)
    np.testing.assert_array_equal(img, before)  # the caller's frame is untouched
    truth = _truth(base / "testing.xml", "2008_002506.jpg")
    iou = box_iou(found.xyxy, truth)
    assert len(found) == len(truth) == 3
    assert np.all(iou.max(axis=0) >= 0.5) and np.all(found.scores > 0)
    # 37-44 px faces need one upsampling: all 7 of this photo, no false ones
    img7 = cv2.imread(str(base / "2008_004176.jpg"))
    truth7 = _truth(base / "testing.xml", "2008_004176.jpg")
    found7 = HogFaceDetector(upsample=1).detect(img7)
    assert len(found7) == 7 and np.all(box_iou(found7.xyxy, truth7).max(axis=0) >= 0.5)
    assert len(det.detect(cv2.imread(str(base / "dogs.jpg")))) == 0


@pytest.mark.data
def test_roi_detection_matches_full_frame(shared_data):
    img = cv2.imread(str(shared_data / "dlib" / "examples" / "faces" / "2008_002506.jpg"))
    det = HogFaceDetector(upsample=0)
    full = det.detect(img)
    box = full.xyxy[np.argmin(full.xyxy[:, 0])]  # the leftmost face
    w = box[2] - box[0]
    roi = [int(max(box[0] - w / 2, 0)), int(max(box[1] - w / 2, 0)),
           int(min(box[2] + w / 2, img.shape[1])), int(min(box[3] + w / 2, img.shape[0]))]
    inside = det.detect(img, roi=roi)
    assert len(inside) == 1
    assert box_iou(inside.xyxy, box[None])[0, 0] > 0.8
    assert np.all(inside.xyxy[:, :2] >= roi[:2]) and np.all(inside.xyxy[:, 2:] <= np.add(roi[2:], 1))
    assert len(det.detect(img, roi=(0, 250, 100, 375))) == 0  # a shirt, no face


@pytest.mark.data
def test_cnn_detector_finds_the_faces(shared_data):
    base = shared_data / "dlib" / "examples" / "faces"
    img = cv2.imread(str(base / "2008_002506.jpg"))
    found = CnnFaceDetector(upsample=0).detect(img)  # ~100 px faces, no upsampling needed
    truth = _truth(base / "testing.xml", "2008_002506.jpg")
    assert len(found) == 3
    assert np.all(box_iou(found.xyxy, truth).max(axis=0) >= 0.4)
    assert np.all((found.scores > 0) & (found.scores < 5))



def test_every_public_member_of_the_vision_api_is_documented():
    import inspect

    import gazesel.vision as vision

    missing = []
    for name in vision.__all__:
        obj = getattr(vision, name)
        if not inspect.isclass(obj) or issubclass(obj, (str, dict, tuple)):
            continue
        for attr, member in vars(obj).items():
            if attr.startswith("_"):
                continue
            target = member.fget if isinstance(member, property) else getattr(obj, attr)
            if callable(target) and not inspect.getdoc(target):
                missing.append(f"{name}.{attr}")
    assert missing == []
