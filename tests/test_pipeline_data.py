"""Perception with the real stages (dlib, OpenCV) on real faces: synthetic sequences and a real video.

Needs ``../shared/data`` (skipped with the reason when absent). The synthetic sequences
composite dlib's identity crops that the gallery did not enrol over a photo without people
(``benchmarks/pipeline.py`` builds them); the paper's protocol (Table VIII) scores each frame.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data"
sys.path.insert(0, str(REPO / "benchmarks"))

pytestmark = [pytest.mark.data, pytest.mark.slow]


def in_process():
    """The runtime of gazesel's perception in this process (``workers=0``): each frame's answer is
    for that frame, so the frame counts below are exact (with workers they depend on the machine's speed)."""
    from gazesel.vision.pipeline import IN_PROCESS

    return IN_PROCESS


@pytest.fixture(scope="module")
def world():
    if not (DATA / "dlib" / "examples" / "johns").is_dir():
        pytest.skip(f"real data not found at {DATA} (../shared/data relative to the repository root)")
    import pipeline as bench  # type: ignore[import-not-found]  # benchmarks/, on sys.path only at run time

    from gazesel.vision.identity import FaceEmbedder

    people = bench.load_people(DATA)
    bg = bench.load_background(DATA)
    embedder = FaceEmbedder()
    gallery = bench.build_gallery(people, bg, enroll=range(0, 4), embedder=embedder)
    assert len(gallery) == 5
    return bench, people, bg, embedder, gallery


def test_people_entering_crossing_and_leaving_keep_their_identities(world):
    import math

    from gazesel.tracking import TrackerConfig
    from gazesel.vision import PinholeCamera
    from gazesel.vision.pipeline import Perception

    bench, people, bg, embedder, gallery = world
    camera = PinholeCamera.from_fov(bench.WIDTH, bench.HEIGHT, math.radians(60))
    actors, _ = bench.scenario("enter_cross_leave", people, probe=7)
    n = 215  # A has left (frame 200) and its track has been dropped; B is still in view
    score = bench.evaluate(Perception(camera, gallery, runtime=in_process(), embedder=embedder),
                           bench.render(actors, bg, n))
    assert score.frames == n
    assert score.switches == 0 and score.fragments == 0 and score.false_faces == 0
    assert score.settled_success / score.settled_frames >= 0.95  # the target
    # confirmed with the right identity on the frame each enters: their first embedding is a clear match
    # (counting three votes), and a track holding an identity is confirmed (confirm_on_identity)
    assert score.confirm_frames == [0, 0, 0]
    # dropped after remove_after (gazesel's 10) missed frames; counted from when less than 80%
    # of the face is in view, so detection may stop a little earlier; at worst a full-detection
    # period (10 frames) later
    remove_after = TrackerConfig().remove_after
    assert remove_after == 10
    assert len(score.drop_frames) == 1 and remove_after - 2 <= score.drop_frames[0] <= remove_after + 10


def test_the_naive_paper_pipeline_agrees_on_a_short_sequence(world):
    from gazesel.methods import PAPER
    from gazesel.vision.pipeline import Perception

    bench, people, bg, embedder, gallery = world
    actors, _ = bench.scenario("swap", people, probe=9)
    frames = list(bench.render(actors, bg, 12))
    fast = bench.evaluate(Perception(None, gallery, runtime=in_process(), embedder=embedder),
                          iter(frames))  # gazesel's
    naive = bench.evaluate(PAPER.build_perception(None, gallery, embedder=embedder), iter(frames))
    # the paper's: everyone confirmed from frame 4 on (confirm_after 5); gazesel's: named and so
    # confirmed from frame 0, by a clear match
    assert naive.success == 12 - 4 and fast.success == 12
    assert fast.switches == naive.switches == 0


def test_a_single_person_video_is_one_track_with_one_identity(world):
    import cv2
    import pipeline as bench

    from gazesel.vision.pipeline import Perception

    path = DATA / "3ddfa" / "demo@obama" / "obama.mp4"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    _, _, _, embedder, _ = world
    gallery = bench.video_gallery(DATA, embedder)
    assert "obama" in gallery.names
    p = Perception(None, gallery, runtime=in_process(), embedder=embedder)
    cap = cv2.VideoCapture(str(path))
    tracks, identities, frames, with_face = set(), [], 0, 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        img = cv2.resize(img, (640, 360), interpolation=cv2.INTER_AREA)
        out = p.process(img)
        frames += 1
        with_face += bool(out.faces)
        for f in out.faces:
            tracks.add(f.track)
            if f.confirmed:
                identities.append(f.identity)
    cap.release()
    assert frames >= 50
    assert tracks == {0}  # never fragmented
    assert with_face == frames
    assert len(identities) == frames and set(identities) == {"obama"}  # named from the first frame, no switch
    assert np.all([i == "obama" for i in identities])
