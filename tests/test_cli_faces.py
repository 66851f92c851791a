"""``gazesel faces``: text and JSON output, bad files, annotation, camera options, galleries."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gazesel.cli import main

cv2 = pytest.importorskip("cv2")
pytest.importorskip("dlib")

KEYS = ["box", "identity", "confidence", "yaw_deg", "pitch_deg", "roll_deg", "theta_deg", "distance_m", "dx_m", "dy_m"]


@pytest.fixture()
def blank(tmp_path):
    path = tmp_path / "blank.png"
    cv2.imwrite(str(path), np.full((120, 160, 3), 90, np.uint8))
    return path


@pytest.fixture()
def three(shared_data):
    return shared_data / "dlib" / "examples" / "faces" / "2008_002506.jpg"


def _json_lines(out):
    return [json.loads(line) for line in out.strip().splitlines()]


def test_blank_image_has_no_faces_and_default_hfov_is_announced(blank, capsys):
    assert main(["faces", str(blank)]) == 0
    cap = capsys.readouterr()
    assert f"{blank}: 0 face(s)" in cap.out
    assert "assuming a horizontal field of view of 60 deg" in cap.err
    assert main(["faces", "--json", "--hfov", "70", str(blank)]) == 0
    cap = capsys.readouterr()
    assert _json_lines(cap.out) == [{"image": str(blank), "faces": []}] and cap.err == ""


def test_bad_files_are_reported_and_the_rest_processed(tmp_path, blank, capsys):
    text = tmp_path / "notes.jpg"
    text.write_text("not an image")
    missing = tmp_path / "missing.png"
    rc = main(["faces", "--json", "--hfov", "60", str(text), str(blank), str(missing), str(tmp_path)])
    cap = capsys.readouterr()
    assert rc == 1
    assert [d["image"] for d in _json_lines(cap.out)] == [str(blank)]
    lines = cap.err.strip().splitlines()
    assert lines == [f"gazesel faces: {text}: not a readable image", f"gazesel faces: {missing}: no such file",
                     f"gazesel faces: {tmp_path}: is a directory"]


@pytest.mark.parametrize("argv, match", [
    (["--hfov", "0"], "--hfov: expected degrees in (0, 180)"),
    (["--hfov", "180"], "--hfov"),
    (["--upsample", "9"], "--upsample"),
    (["--calibration", "/nonexistent/cal.yaml"], "--calibration: calibration file not found"),
    (["--gallery", "/nonexistent/g.npz"], "--gallery:"),
    (["--upsample", "-1"], "--upsample: expected an integer in [0, 4], got -1"),
    (["--hfov-deg", "nan"], "--hfov: expected degrees in (0, 180), got nan"),
])
def test_bad_options_end_with_one_line(argv, match, blank, capsys):
    assert main(["faces", *argv, str(blank)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gazesel faces: error: ") and match in err[0]


@pytest.mark.data
def test_json_matches_the_library(three, capsys):
    from gazesel.vision import HeadPoseEstimator, HogFaceDetector, LandmarkDetector, PinholeCamera

    assert main(["faces", "--json", "--hfov", "55", str(three)]) == 0
    (record,) = _json_lines(capsys.readouterr().out)
    assert record["image"] == str(three) and len(record["faces"]) == 3
    img = cv2.imread(str(three))
    dets = HogFaceDetector(1).detect(img)
    lms = LandmarkDetector().locate(img, dets)
    est = HeadPoseEstimator(PinholeCamera.from_fov(img.shape[1], img.shape[0], math.radians(55)))
    for face, box, lm in zip(record["faces"], dets.xyxy, lms, strict=True):
        assert list(face) == KEYS
        assert face["box"] == pytest.approx(box.tolist(), abs=0.05)
        assert face["identity"] is None and face["confidence"] is None
        pose = est.estimate(lm)
        assert face["yaw_deg"] == pytest.approx(pose.yaw_deg, abs=0.006)
        assert face["pitch_deg"] == pytest.approx(pose.pitch_deg, abs=0.006)
        assert face["roll_deg"] == pytest.approx(pose.roll_deg, abs=0.006)
        assert face["theta_deg"] == pytest.approx(pose.theta_deg, abs=0.006)
        assert face["distance_m"] == pytest.approx(pose.distance, abs=0.0006)
        assert face["dx_m"] == pytest.approx(pose.dx, abs=0.0006) and face["dy_m"] == pytest.approx(pose.dy, abs=0.0006)
        # robot frame: in front of the camera, and a face left in the image is at +y (left)
        assert face["dx_m"] > 0 and (face["dy_m"] > 0) == (0.5 * (box[0] + box[2]) < img.shape[1] / 2)
    # the outer two men face the middle one: opposite yaws
    yaws = sorted((f["box"][0], f["yaw_deg"]) for f in record["faces"])
    assert yaws[0][1] < -15 and yaws[2][1] > 15


@pytest.mark.data
def test_text_table_and_annotation(three, tmp_path, capsys):
    out_dir = tmp_path / "ann"
    assert main(["faces", "--hfov", "60", "--annotate", str(out_dir), str(three), str(three)]) == 0
    out = capsys.readouterr().out
    assert out.count(f"{three}: 3 face(s)") == 2
    assert "yaw" in out and "theta" in out and "distance_m" in out
    written = sorted(p.name for p in out_dir.iterdir())
    assert written == ["2008_002506-2.jpg", "2008_002506.jpg"]  # same name twice: not overwritten
    original, drawn = cv2.imread(str(three)), cv2.imread(str(out_dir / written[1]))
    assert drawn.shape == original.shape
    assert np.mean(np.any(drawn.astype(int) - original != 0, axis=2)) > 0.005  # boxes and axes drawn


@pytest.mark.data
def test_calibration_file(shared_data, tmp_path, capsys):
    from gazesel.vision import PinholeCamera

    frame = shared_data / "biwi_sample" / "kinect_head_pose_db" / "hpdb" / "01" / "frame_00003_rgb.png"
    cal = tmp_path / "biwi.yaml"
    PinholeCamera(517.679, 517.679, 320.0, 240.5, width=640, height=480).save(cal)
    assert main(["faces", "--json", "--calibration", str(cal), str(frame)]) == 0
    (face,) = _json_lines(capsys.readouterr().out)[0]["faces"]
    assert 0.75 < face["distance_m"] < 1.0  # the head centre is labelled 0.87 m away
    assert abs(face["yaw_deg"] - 3.29) < 3 and abs(face["roll_deg"] + 1.57) < 2
    # a calibration of another size and aspect ratio: one line, exit 1
    PinholeCamera(500.0, 500.0, 200.0, 200.0, width=400, height=400).save(cal)
    assert main(["faces", "--calibration", str(cal), str(frame)]) == 1
    assert "the calibration is for 400x400 images, this one is 640x480" in capsys.readouterr().err


@pytest.mark.data
@pytest.mark.slow
def test_gallery_names_known_faces_and_not_strangers(shared_data, tmp_path, capsys):
    identity = pytest.importorskip("gazesel.vision.identity")
    from gazesel.vision import HogFaceDetector

    johns = shared_data / "dlib" / "examples" / "johns"
    embedder, gallery, det = identity.FaceEmbedder(), identity.IdentityGallery(), HogFaceDetector(1)
    queries = {}
    for person in ("John_Salley", "John_Simm"):
        files = sorted((johns / person).glob("*.jpg"))
        queries[person] = files[0]
        for path in files[1:6]:  # the query image is not enrolled
            img = cv2.imread(str(path))
            d = det.detect(img)
            gallery.enroll(person, embedder.embed(img, d.xyxy[np.argmax(d.widths)][None]))
    g = tmp_path / "g.npz"
    gallery.save(g)
    stranger = sorted((johns / "John_Savage").glob("*.jpg"))[0]
    paths = [queries["John_Salley"], queries["John_Simm"], stranger]
    assert main(["faces", "--json", "--hfov", "60", "--gallery", str(g), *map(str, paths)]) == 0
    records = _json_lines(capsys.readouterr().out)
    assert [[f["identity"] for f in r["faces"]] for r in records] == [["John_Salley"], ["John_Simm"], [None]]
    for r in records:
        assert 0.5 < r["faces"][0]["confidence"] <= 1.0  # the confidence of the outcome given
    assert main(["faces", "--hfov", "60", "--gallery", str(g), str(stranger)]) == 0
    assert "unknown" in capsys.readouterr().out


def test_option_errors_name_the_flag_once(tmp_path, blank, capsys):
    note = tmp_path / "note.txt"
    note.write_text("hello")
    for argv, line in [
        (["--upsample", "7"],
         "gazesel faces: error: --upsample: expected an integer in [0, 4], got 7"),
        (["--annotate", str(note)],
         f"gazesel faces: error: --annotate: expected a directory for the annotated images, got the file {note}"),
        (["--gallery", str(tmp_path)],
         f"gazesel faces: error: --gallery: {tmp_path}: is a directory, expected a gallery file (.npz)"),
    ]:
        assert main(["faces", *argv, str(blank)]) == 2, argv
        assert capsys.readouterr().err.strip().splitlines() == [line]


def test_hfov_deg_is_the_same_flag_as_hfov(blank, capsys):
    # `track` and `robot` call it --hfov-deg; faces accepts both names for one setting
    assert main(["faces", "--json", "--hfov-deg", "70", str(blank)]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and _json_lines(cap.out) == [{"image": str(blank), "faces": []}]


def test_unknown_option_is_reported_by_the_subcommand(blank, capsys):
    with pytest.raises(SystemExit) as info:
        main(["faces", "--bogus", str(blank)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: gazesel faces ")
    assert err.strip().splitlines()[-1] == "gazesel faces: error: unrecognized arguments: --bogus"


def test_a_video_given_as_an_image_points_to_track(tmp_path, blank, capsys):
    clip = tmp_path / "clip.mp4"
    clip.write_bytes(b"\x00\x00\x00\x18ftypmp42")  # not decodable as an image
    assert main(["faces", "--json", "--hfov", "60", str(clip), str(blank)]) == 1
    cap = capsys.readouterr()
    assert [d["image"] for d in _json_lines(cap.out)] == [str(blank)]  # the rest is still processed
    assert cap.err.strip().splitlines() == [
        f"gazesel faces: {clip}: not a readable image (a video? `gazesel track` reads videos)"]


def test_each_image_is_flushed_before_the_next_is_read(tmp_path, blank, monkeypatch):
    import io
    import sys

    class Recorder(io.StringIO):
        def __init__(self):
            super().__init__()
            self.flushed = []

        def flush(self):
            self.flushed.append(self.getvalue())

    out = Recorder()
    monkeypatch.setattr(sys, "stdout", out)
    second = tmp_path / "second.png"
    second.write_bytes(blank.read_bytes())
    assert main(["faces", "--json", "--hfov", "60", str(blank), str(second)]) == 0
    first_line = json.dumps({"image": str(blank), "faces": []}) + "\n"
    # a flush happened with exactly the first image's line written (a pipe reader gets it at once)
    assert first_line in out.flushed
