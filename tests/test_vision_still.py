"""``faces_in_image``: one photo's faces, head poses and identities, without a tracker.

The real-data tests need ``../shared/data`` (skipped with the reason when absent)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gazesel.vision import FaceInImage, faces_in_image

cv2 = pytest.importorskip("cv2")
pytest.importorskip("dlib")


@pytest.fixture(scope="module")
def photo(shared_data):
    """dlib's photo of three people (about 100 px faces)."""
    img = cv2.imread(str(shared_data / "dlib" / "examples" / "faces" / "2008_002506.jpg"))
    assert img is not None
    return img


@pytest.fixture(scope="module")
def johns(shared_data):
    """``{person: [images]}`` of two people of dlib's 'johns' examples, one face each."""
    out = {}
    for person in ("John_Salley", "John_Simm"):
        files = sorted((shared_data / "dlib" / "examples" / "johns" / person).glob("*.jpg"))[:6]
        out[person] = [cv2.imread(str(f)) for f in files]
    return out


def test_a_blank_image_has_no_faces():
    assert faces_in_image(np.full((120, 160, 3), 90, np.uint8)) == ()


def test_bad_images_are_refused_naming_the_argument():
    with pytest.raises(TypeError, match=r"image: expected a \(H, W, 3\) uint8 BGR numpy array, got list"):
        faces_in_image([[0, 0, 0]])
    with pytest.raises(TypeError, match=r"image: expected dtype uint8"):
        faces_in_image(np.zeros((10, 10, 3)))


@pytest.mark.data
def test_each_face_has_its_box_landmarks_and_head_pose_as_gazesel_faces_prints(photo, tmp_path, capsys):
    from gazesel.cli import main
    from gazesel.vision import HeadPose, PinholeCamera

    found = faces_in_image(photo)
    assert len(found) == 3 and all(isinstance(f, FaceInImage) for f in found)
    for f in found:
        assert f.box.shape == (4,) and f.landmarks.shape == (68, 2) and isinstance(f.head_pose, HeadPose)
        x0, y0, x1, y1 = f.box
        inside = (f.landmarks[:, 0] > x0 - 20) & (f.landmarks[:, 0] < x1 + 20) & (f.landmarks[:, 1] > y0 - 20)
        assert inside.mean() > 0.9  # the landmarks are the face's
        assert f.match is None and f.identity is None and f.confidence is None  # no gallery
        assert 0.3 < f.head_pose.distance < 2.0 and abs(f.head_pose.theta) < math.radians(45)
    # the camera defaults to a 60 degree field of view for the image's size, as the command's
    h, w = photo.shape[:2]
    same = faces_in_image(photo, PinholeCamera.from_fov(w, h, math.radians(60.0)))
    assert [f.to_json() for f in same] == [f.to_json() for f in found]
    wider = faces_in_image(photo, PinholeCamera.from_fov(w, h, math.radians(90.0)))
    assert [f.head_pose.distance for f in wider] != [f.head_pose.distance for f in found]  # it depends on the camera
    path = tmp_path / "three.png"
    cv2.imwrite(str(path), photo)
    assert main(["faces", "--json", str(path)]) == 0
    assert json.loads(capsys.readouterr().out) == {"image": str(path), "faces": [f.to_json() for f in found]}


@pytest.mark.data
@pytest.mark.slow
def test_one_photo_names_its_face_where_one_frame_of_the_papers_perception_cannot(johns):
    from gazesel.methods import PAPER
    from gazesel.vision import HogFaceDetector
    from gazesel.vision.identity import FaceEmbedder, IdentityGallery

    embedder, gallery, det = FaceEmbedder(), IdentityGallery(), HogFaceDetector(1)
    for person, images in johns.items():
        for img in images[1:]:  # the query image is not enrolled
            d = det.detect(img)
            gallery.enroll(person, embedder.embed(img, d.xyxy[np.argmax(d.widths)][None]))
    for person, images in johns.items():
        (face,) = faces_in_image(images[0], gallery=gallery, embedder=embedder)
        assert face.identity == person and face.match.identity == person and 0.5 < face.confidence <= 1.0
        assert face.to_json()["identity"] == person
    # the paper's tracker confirms a face after 5 frames: one frame confirms nobody (gazesel's confirms
    # a face once a clear match names it, tests/test_vision_clear_match.py)
    p = PAPER.build_perception(None, gallery, embedder=embedder)
    (tracked,) = p.process(johns["John_Simm"][0]).faces
    assert tracked.identity == "John_Simm" and not tracked.confirmed
