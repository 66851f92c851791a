"""``gazesel track``: errors, JSON lines and the annotated video."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from gazesel.cli import main

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data"
sys.path.insert(0, str(REPO / "benchmarks"))


def test_a_missing_video_is_a_one_line_error(capsys):
    assert main(["track", "no/such/video.mp4", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == (
        "gazesel track: error: VIDEO_OR_CAMERA_INDEX: no such file 'no/such/video.mp4' "
        "(a camera is given by its index, e.g. 0)"
    )


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--max-frames", "0"], "--max-frames: expected a positive number, got 0"),
        (["--detect-every", "0"], "--detect-every: expected an integer in [1, 1000000], got 0"),
        (["--hfov-deg", "180"], "--hfov-deg: expected degrees in (0, 180), got 180"),
    ],
)
def test_bad_options(tmp_path, capsys, extra, message):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"")
    assert main(["track", str(video), "--quiet", *extra]) == 2
    assert capsys.readouterr().err.strip() == f"gazesel track: error: {message}"


def test_a_bad_gallery_or_unreadable_video(tmp_path, capsys):
    bad = tmp_path / "g.npz"
    bad.write_bytes(b"not a gallery")
    video = tmp_path / "v.mp4"
    video.write_bytes(b"not a video")
    assert main(["track", str(video), "--gallery", str(bad), "--quiet"]) == 2
    assert capsys.readouterr().err.startswith("gazesel track: error: --gallery: ")
    assert main(["track", str(video), "--quiet"]) == 1
    assert "cannot open video" in capsys.readouterr().err


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    if not (DATA / "dlib" / "examples" / "johns").is_dir():
        pytest.skip(f"real data not found at {DATA} (../shared/data relative to the repository root)")
    import cv2
    import pipeline as bench  # type: ignore[import-not-found]  # benchmarks/pipeline.py: the synthetic sequences

    people = bench.load_people(DATA)
    bg = bench.load_background(DATA)
    gallery = bench.build_gallery(people, bg, enroll=range(0, 3))
    root = tmp_path_factory.mktemp("track")
    gpath = root / "people.npz"
    gallery.save(gpath)
    actors, _ = bench.scenario("static3", people, probe=-1, frames=24)
    vpath = root / "three.mp4"
    w = cv2.VideoWriter(str(vpath), cv2.VideoWriter.fourcc(*"mp4v"), 25.0, (bench.WIDTH, bench.HEIGHT))
    truth = None  # the last frame's
    for img, frame_truth in bench.render(actors, bg, 24):
        w.write(img)
        truth = frame_truth
    w.release()
    return gpath, vpath, truth


@pytest.mark.data
@pytest.mark.slow
def test_json_lines_and_annotated_video(synthetic, tmp_path, capsys):
    gpath, vpath, truth = synthetic
    out = tmp_path / "annotated.mp4"
    assert main(["track", str(vpath), "--gallery", str(gpath), "--json", "--out", str(out), "--quiet"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 24
    frames = [json.loads(x) for x in lines]
    assert [f["frame"] for f in frames] == list(range(24))
    for f in frames:
        for face in f["faces"]:
            assert set(face) == {"track", "identity", "confirmed", "box", "theta_deg"}
            assert len(face["box"]) == 4 and isinstance(face["confirmed"], bool)
            assert face["theta_deg"] is None or -180.0 < face["theta_deg"] <= 180.0
    last = frames[-1]["faces"]
    assert all(face["confirmed"] for face in last)
    got = {}
    for face in last:
        cx, cy = (face["box"][0] + face["box"][2]) / 2, (face["box"][1] + face["box"][3]) / 2
        for name, (x0, y0, x1, y1) in truth.items():
            if x0 <= cx <= x1 and y0 <= cy <= y1:
                got[name] = face["identity"]
    assert got == {name: name for name in truth}  # every face, its own identity
    # a face is confirmed once it is named (its first embedding, a clear match, joins the frame after it
    # was sent) and at the latest after 5 frames (confirm_after 5, the paper's "effective")
    # one face per embedding job, and a frame of a file waits for the embedding of a face without a name
    assert [sum(x["identity"] is not None for x in f["faces"]) for f in frames[:4]] == [0, 1, 2, 3]
    assert all(face["confirmed"] == (face["identity"] is not None) for f in frames[:4] for face in f["faces"])
    assert len(frames[4]["faces"]) == 3 and all(face["confirmed"] for face in frames[4]["faces"])
    import cv2

    cap = cv2.VideoCapture(str(out))
    n = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        n += 1
        assert img.shape == (480, 640, 3)
    cap.release()
    assert n == 24


@pytest.mark.data
@pytest.mark.slow
def test_the_papers_method_tracks_the_same_faces(synthetic, capsys):
    # --method paper: a full-frame detection and an embedding of every face every frame,
    # windows of 5, no smoothing; on three still faces the same tracks and identities
    gpath, vpath, truth = synthetic
    assert main(["track", str(vpath), "--gallery", str(gpath), "--method", "paper", "--json", "--max-frames", "6",
                 "--quiet"]) == 0
    frames = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert [f["frame"] for f in frames] == list(range(6))
    assert all(not face["confirmed"] for face in frames[3]["faces"])
    last = frames[5]["faces"]
    assert sorted(face["track"] for face in last) == [0, 1, 2] and all(face["confirmed"] for face in last)
    got = {}
    for face in last:
        cx, cy = (face["box"][0] + face["box"][2]) / 2, (face["box"][1] + face["box"][3]) / 2
        got.update({name: face["identity"] for name, (x0, y0, x1, y1) in truth.items()
                    if x0 <= cx <= x1 and y0 <= cy <= y1})
    assert got == {name: name for name in truth}


@pytest.mark.data
@pytest.mark.slow
def test_summary_without_json(synthetic, capsys):
    gpath, vpath, _ = synthetic
    assert main(["track", str(vpath), "--gallery", str(gpath), "--max-frames", "8", "--quiet"]) == 0
    text = capsys.readouterr().out.strip()
    assert text.startswith("8 frames, 3 tracks; identities of confirmed tracks: ")
    assert np.all([name in text for name in ("John_Salley", "John_Savage", "John_Schneider")])


def test_a_directory_is_named_as_one(tmp_path, capsys):
    assert main(["track", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"gazesel track: error: VIDEO_OR_CAMERA_INDEX: {str(tmp_path)!r} is a directory; "
                   "expected a video file or a camera index (e.g. 0)")


@pytest.mark.parametrize("flag", ["--calibration", "--camera"])
def test_the_calibration_flag_has_the_name_the_other_commands_use(tmp_path, capsys, flag):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"")
    assert main(["track", str(video), "--quiet", flag, str(tmp_path / "none.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gazesel track: error: --calibration:") and "none.yaml" in err
