"""FaceEmbedder against dlib itself, enrolment from images, and identity accuracy on the Johns."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from gazesel.vision._models import model_path
from gazesel.vision.detect import HogFaceDetector
from gazesel.vision.identity import (
    EMBEDDING_SIZE,
    EnrollmentDetector,
    EnrollmentError,
    FaceEmbedder,
    IdentityGallery,
    embed_single_face,
)

# gazesel imports OpenCV and dlib only when a detector or embedder is made: the module skips here
cv2 = pytest.importorskip("cv2")
dlib = pytest.importorskip("dlib")

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
JOHNS = DATA / "dlib" / "examples" / "johns"


@pytest.fixture(scope="module")
def embedder() -> FaceEmbedder:
    return FaceEmbedder()


@pytest.fixture(scope="module")
def johns() -> list[tuple[str, Path]]:
    if not JOHNS.is_dir():
        pytest.skip(f"the Johns are not at {JOHNS} (../shared/data relative to the repository root)")
    return [(d.name, p) for d in sorted(JOHNS.iterdir()) for p in sorted(d.glob("*.jpg"))]


def noise_image(h: int = 200, w: int = 240, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def dlib_reference(bgr: np.ndarray, rect, jitter: int = 0) -> np.ndarray:
    """dlib's own pipeline: RGB, 5-point shape in the dlib rectangle, compute_face_descriptor."""
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    sp = dlib.shape_predictor(str(model_path("shape_predictor_5")))
    net = dlib.face_recognition_model_v1(str(model_path("face_recognition")))
    shape = sp(rgb, rect)
    return np.asarray(net.compute_face_descriptor(rgb, shape, jitter), dtype=np.float64)


# -- the embedding ------------------------------------------------------------------------


def test_matches_dlib_reference_pipeline_without_upsampling() -> None:
    img = noise_image()
    box = [30, 40, 190, 200]  # 160 px (exclusive right/bottom edges): not upsampled by default
    ours = FaceEmbedder(min_face_px=None).embed(img, np.array([box], float))
    assert ours.shape == (1, EMBEDDING_SIZE) and ours.dtype == np.float64
    # dlib rectangles are inclusive: the same box is (30, 40)-(189, 199)
    np.testing.assert_allclose(ours[0], dlib_reference(img, dlib.rectangle(30, 40, 189, 199)), atol=1e-6)
    np.testing.assert_allclose(FaceEmbedder().embed(img, np.array([box], float)), ours, atol=1e-6)


@pytest.mark.data
def test_matches_dlib_on_a_real_detection(johns, hog) -> None:
    _, path = johns[10]
    img = cv2.imread(str(path))
    rect = dlib.get_frontal_face_detector()(np.ascontiguousarray(img[:, :, ::-1]), 1)[0]
    box = hog.detect(img).xyxy  # the same detection, as xyxy
    ours = FaceEmbedder(min_face_px=None).embed(img, box)
    np.testing.assert_allclose(ours[0], dlib_reference(img, rect), atol=1e-6)


def test_image_is_read_as_bgr(embedder: FaceEmbedder) -> None:
    img = noise_image(seed=1)
    box = np.array([[20.0, 20.0, 180.0, 180.0]])
    swapped = np.ascontiguousarray(img[:, :, ::-1])
    assert np.linalg.norm(embedder.embed(img, box) - embedder.embed(swapped, box)) > 1e-3


def test_several_boxes_are_independent_and_inputs_untouched(embedder: FaceEmbedder) -> None:
    img = noise_image(260, 400, seed=2)
    boxes = np.array([[10.0, 10.0, 170.0, 170.0], [200.0, 50.0, 390.0, 240.0]])
    img0, boxes0 = img.copy(), boxes.copy()
    both = embedder.embed(img, boxes)
    np.testing.assert_array_equal(img, img0)
    np.testing.assert_array_equal(boxes, boxes0)
    np.testing.assert_allclose(both[1], embedder.embed(img, boxes[1:])[0], atol=1e-6)
    np.testing.assert_allclose(both[0], embedder.embed(img, boxes[:1])[0], atol=1e-6)
    assert embedder.embed(img, np.zeros((0, 4))).shape == (0, EMBEDDING_SIZE)
    chips = embedder.chips(img, boxes)
    assert chips.shape == (2, 150, 150, 3) and chips.dtype == np.uint8


@pytest.mark.parametrize(
    ("image", "boxes", "error", "match"),
    [
        (np.zeros((50, 50, 3), np.float32), [[0, 0, 10, 10]], TypeError, "image: expected dtype uint8"),
        (np.zeros((50, 50), np.uint8), [[0, 0, 10, 10]], ValueError, r"image: expected shape \(H, W, 3\)"),
        (np.zeros((0, 50, 3), np.uint8), np.zeros((0, 4)), ValueError, "non-empty image"),
        ([[1, 2, 3]], [[0, 0, 10, 10]], TypeError, "image: expected an"),
        (np.zeros((50, 50, 3), np.uint8), [0, 0, 10, 10], ValueError, r"boxes_xyxy: expected shape \(n, 4\)"),
        (np.zeros((50, 50, 3), np.uint8), [[0, 0, 10, np.nan]], ValueError, "boxes_xyxy: expected finite"),
        (np.zeros((50, 50, 3), np.uint8), [[10, 0, 5, 10]], ValueError, "box 0 must have x1 > x0"),
        (np.zeros((50, 50, 3), np.uint8), [[60, 0, 90, 30]], ValueError, "lies outside the 50 x 50 image"),
    ],
)
def test_bad_input_is_named(embedder: FaceEmbedder, image, boxes, error, match) -> None:
    with pytest.raises(error, match=match):
        embedder.embed(image, boxes)


def test_landmarks68_are_checked(embedder: FaceEmbedder) -> None:
    img = noise_image()
    with pytest.raises(ValueError, match=r"landmarks68: expected shape \(1, 68, 2\)"):
        embedder.embed(img, [[10, 10, 100, 100]], landmarks68=np.zeros((1, 5, 2)))
    with pytest.raises(ValueError, match="landmarks68: expected finite"):
        embedder.embed(img, [[10, 10, 100, 100]], landmarks68=np.full((1, 68, 2), np.nan))


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [({"jitter": -1}, ValueError, "jitter: expected an integer >= 0, got -1"),
     ({"jitter": 1.5}, ValueError, "jitter: expected an integer >= 0, got 1.5"),
     ({"jitter": True}, TypeError, "jitter: expected an integer >= 0, got bool"),
     ({"min_face_px": 0}, ValueError, "min_face_px"),
     ({"model_path": "/nonexistent/model.dat"}, FileNotFoundError, "model_path: model file")],
)
def test_constructor_checks(kwargs, error, match) -> None:
    with pytest.raises(error, match=match):
        FaceEmbedder(**kwargs)


# -- real faces ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hog() -> HogFaceDetector:
    return HogFaceDetector(upsample=1)


def _native_box(img: np.ndarray, hog: HogFaceDetector) -> np.ndarray:
    boxes = hog.detect(img).xyxy
    assert boxes.shape[0] == 1
    return boxes[0]


def scaled_face(img: np.ndarray, box: np.ndarray, width_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The image scaled so the face is ``width_px`` wide, in a 40 px grey border (as the benchmark)."""
    f = width_px / (box[2] - box[0])
    h, w = img.shape[:2]
    size = (round(w * f), round(h * f))
    small = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    small = cv2.copyMakeBorder(small, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=(114, 114, 114))
    return small, box * np.array([size[0] / w, size[1] / h] * 2) + 40


@pytest.fixture(scope="module")
def johns_embeddings(johns, embedder, hog):
    """Native and ~45 px embeddings of all 55 Johns (about 10 s)."""
    native, small, digests = [], [], []
    for _, path in johns:
        img = cv2.imread(str(path))
        box = _native_box(img, hog)
        native.append(embedder.embed(img, box[None])[0])
        s_img, s_box = scaled_face(img, box, 45.0)
        small.append(embedder.embed(s_img, s_box[None])[0])
        digests.append(hashlib.sha1(path.read_bytes()).hexdigest())
    return [p for p, _ in johns], np.array(native), np.array(small), digests


def _leave_one_out(people, native, queries, digests):
    right = 0
    for i in range(len(people)):
        g = IdentityGallery()
        keep = [j for j in range(len(people)) if j != i and digests[j] != digests[i]]
        for p in dict.fromkeys(people):
            g.enroll(p, native[[j for j in keep if people[j] == p]])
        right += g.identify(queries[i])[0].identity == people[i]
    return right


@pytest.mark.data
@pytest.mark.slow
def test_johns_leave_one_out_native_and_at_45_px(johns_embeddings) -> None:
    people, native, small, digests = johns_embeddings
    assert len(people) == 55 and len(set(people)) == 5
    assert len(set(digests)) == 54  # the one byte-identical pair is held out together
    assert _leave_one_out(people, native, native, digests) == 55  # target: 100 %
    assert _leave_one_out(people, native, small, digests) >= 0.97 * 55  # target: >= 97 % at ~45 px


@pytest.mark.data
@pytest.mark.slow
def test_no_john_is_accepted_as_another_john(johns_embeddings) -> None:
    people, native, small, _ = johns_embeddings
    for held_out in set(people):
        g = IdentityGallery()
        for p in dict.fromkeys(people):
            if p != held_out:
                g.enroll(p, native[[j for j, q in enumerate(people) if q == p]])
        rows = [j for j, q in enumerate(people) if q == held_out]
        for queries in (native[rows], small[rows]):
            assert all(m.identity is None for m in g.identify(queries)), held_out
            assert np.all(g.confidences(queries) < 0.5)


@pytest.mark.data
def test_landmarks68_alignment_agrees_with_five_point(johns, embedder, hog) -> None:
    _, path = johns[0]
    img = cv2.imread(str(path))
    box = _native_box(img, hog)
    sp68 = dlib.shape_predictor(str(model_path("shape_predictor_68")))
    rgb = np.ascontiguousarray(img[:, :, ::-1])
    shape = sp68(rgb, dlib.rectangle(*[int(v) for v in box]))
    lm = np.array([[shape.part(k).x, shape.part(k).y] for k in range(68)], float)
    a = embedder.embed(img, box[None])[0]
    b = embedder.embed(img, box[None], landmarks68=lm[None])[0]
    assert 0 < np.linalg.norm(a - b) < 0.15  # a different alignment, the same person


@pytest.mark.data
def test_upsampling_small_faces_keeps_them_close_to_native(johns, embedder, hog) -> None:
    _, path = johns[3]
    img = cv2.imread(str(path))
    box = _native_box(img, hog)
    native = embedder.embed(img, box[None])[0]
    s_img, s_box = scaled_face(img, box, 40.0)
    up = embedder.embed(s_img, s_box[None])[0]
    plain = FaceEmbedder(min_face_px=None).embed(s_img, s_box[None])[0]
    assert np.linalg.norm(up - plain) > 1e-4  # the small face really went through the upsampling path
    assert np.linalg.norm(up - native) < 0.4


# -- enrolment from images -----------------------------------------------------------------


def test_single_face_errors_name_the_image(tmp_path, embedder: FaceEmbedder) -> None:
    grey = np.full((240, 320, 3), 128, np.uint8)
    with pytest.raises(EnrollmentError, match="no face found"):
        embed_single_face(grey, embedder)
    path = tmp_path / "grey.png"
    cv2.imwrite(str(path), grey)
    with pytest.raises(EnrollmentError, match=f"{path}: no face found") as info:
        embed_single_face(path, embedder)
    assert info.value.source == str(path) and info.value.reason == "no face found"
    notes = tmp_path / "notes.jpg"
    notes.write_text("not an image")
    with pytest.raises(EnrollmentError, match="notes.jpg: not a readable image"):
        embed_single_face(notes, embedder)
    with pytest.raises(EnrollmentError, match="missing.jpg: no such file"):
        embed_single_face(tmp_path / "missing.jpg", embedder)
    with pytest.raises(EnrollmentError, match="is a directory"):
        embed_single_face(tmp_path, embedder)
    with pytest.raises(EnrollmentError, match="image: expected dtype uint8"):
        embed_single_face(grey.astype(float), embedder)


@pytest.mark.data
def test_two_faces_are_refused(embedder: FaceEmbedder) -> None:
    two = DATA / "face_recognition" / "examples" / "two_people.jpg"
    if not two.is_file():
        pytest.skip(f"{two} is absent")
    with pytest.raises(EnrollmentError, match="two_people.jpg: 2 faces found, enrolment needs exactly one"):
        embed_single_face(two, embedder)


@pytest.mark.data
def test_enroll_folder_and_images(tmp_path, johns, embedder: FaceEmbedder) -> None:
    root = tmp_path / "people"
    for person in ("John_Salley", "John_Simm"):
        (root / person).mkdir(parents=True)
        for p in sorted((JOHNS / person).glob("*.jpg"))[:2]:
            (root / person / p.name).symlink_to(p.resolve())
    (root / "John_Simm" / "README.txt").write_text("ignored: not an image suffix")
    g = IdentityGallery()
    det = EnrollmentDetector()  # built once, used for every image
    reports = g.enroll_folder(root, embedder, det)
    assert [(r.name, r.added, r.ok) for r in reports] == [("John_Salley", 2, True), ("John_Simm", 2, True)]
    assert g.names == ("John_Salley", "John_Simm")
    third = sorted((JOHNS / "John_Simm").glob("*.jpg"))[5]
    assert g.identify(embed_single_face(third, embedder, det))[0].identity == "John_Simm"

    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"\x00\x01")
    with pytest.raises(EnrollmentError, match="bad.jpg: not a readable image"):
        g.enroll_images("John_Savage", [bad, third], embedder, det)
    assert "John_Savage" not in g  # all or nothing by default
    report = g.enroll_images("John_Savage", [bad, *sorted((JOHNS / "John_Savage").glob("*.jpg"))[:1]],
                             embedder, det, skip_errors=True)
    assert report.added == 1 and not report.ok and "bad.jpg" in str(report.failures[0])
    with pytest.raises(EnrollmentError, match="no usable image to enrol 'Nobody'"):
        g.enroll_images("Nobody", [bad], embedder, det, skip_errors=True)
    with pytest.raises(FileNotFoundError, match="is not a directory"):
        g.enroll_folder(tmp_path / "missing", embedder)
