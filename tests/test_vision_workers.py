"""Perception's worker processes, following faces by their landmarks, and faces at working distance.

The worker tests start real processes (``spawn``) and stop every one of them; the sequence
tests need ``../shared/data`` (skipped with the reason when absent).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.vision.landmarks import BOX_SHAPE_68, box_from_landmarks
from gazesel.vision.pipeline import IN_PROCESS, Perception, PerceptionConfig, PerceptionRuntime
from gazesel.vision.workers import PerceptionWorkers, WorkerError

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data"
sys.path.insert(0, str(REPO / "benchmarks"))


def _gone(pid: int, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().split(") ", 1)[1].startswith("Z"):  # exited, not yet reaped
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.05)
    return False


# ----------------------------------------------------------------------------- box from landmarks


@settings(max_examples=60, deadline=None)
@given(cx=st.floats(-500, 1500), cy=st.floats(-500, 1500), width=st.floats(5, 800))
def test_box_from_landmarks_inverts_the_box_shape(cx, cy, width):
    lm = BOX_SHAPE_68 * width + np.array([cx, cy])
    box = box_from_landmarks(lm)
    np.testing.assert_allclose(box, [cx - width / 2, cy - width / 2, cx + width / 2, cy + width / 2],
                               rtol=1e-9, atol=1e-7 * max(1.0, abs(cx), abs(cy), width))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.floats(0.2, 5.0), dx=st.floats(-300, 300), dy=st.floats(-300, 300))
def test_box_from_landmarks_moves_and_scales_with_the_points(seed, k, dx, dy):
    rng = np.random.default_rng(seed)
    lm = BOX_SHAPE_68 * 90.0 + rng.normal(0.0, 3.0, (68, 2)) + 300.0
    box = box_from_landmarks(lm)
    moved = box_from_landmarks(lm * k + np.array([dx, dy]))
    np.testing.assert_allclose(moved, box * k + np.array([dx, dy, dx, dy]), rtol=1e-9, atol=1e-6)


def test_box_from_landmarks_takes_batches_and_rejects_bad_shapes():
    lm = np.stack([BOX_SHAPE_68 * 50 + 100, BOX_SHAPE_68 * 80 + 300])
    assert box_from_landmarks(lm).shape == (2, 4)
    with pytest.raises(ValueError, match=r"\(\.\.\., 68, 2\)"):
        box_from_landmarks(np.zeros((5, 2)))


# ----------------------------------------------------------------------------- configuration


@pytest.mark.parametrize("field, value, message", [
    ("follow", "track", "follow: expected one of"),
    ("refit_check_scale", 0.9, r"refit_check_scale: expected a number in \[1, 20\]"),
    ("refit_check_scale", 1e308, r"refit_check_scale: expected a number in \[1, 20\], got 1e\+308"),
    ("refit_check_threshold", math.nan, r"refit_check_threshold: expected a number in \[-100, 100\], got nan"),
])
def test_config_rejects_bad_values_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        PerceptionConfig(**{field: value})


@pytest.mark.parametrize("field, value, message", [
    ("workers", -1, r"workers: expected an integer in \[0, 16\], got -1"),
    ("workers", 1000, r"workers: expected an integer in \[0, 16\], got 1000"),
    ("worker_start", "fork", "worker_start: expected one of"),
    ("worker_nice", 20, r"worker_nice: expected an integer in \[0, 19\]"),
    ("file_wait", -1.0, r"file_wait: expected a number of seconds in \[0, 3600\]"),
])
def test_runtime_rejects_bad_values_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        PerceptionRuntime(**{field: value})


def test_without_landmarks_refit_follows_faces_by_region_detection():
    """Nothing to refit without a camera, gallery or landmarks component: the regions are re-detected."""
    from gazesel.vision.detect import Detections

    class Square:
        def __init__(self) -> None:
            self.calls: list[tuple[int, ...]] = []

        def detect(self, image, roi=None):
            self.calls.append(image.shape[:2])
            ys, xs = np.nonzero(image[:, :, 0] > 100)
            if not len(xs):
                return Detections(np.zeros((0, 4)), np.zeros(0))
            return Detections(np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], float), np.ones(1))

    img = np.zeros((240, 320, 3), np.uint8)
    img[100:140, 150:190] = 200
    full, roi = Square(), Square()
    p = Perception(None, None, PerceptionConfig(follow="refit", roi_face_px=None), runtime=IN_PROCESS, detector=full,
                   roi_detector=roi)
    assert p.landmarks is None
    boxes = [p.process(img).faces[0].box for _ in range(3)]
    assert full.calls[0] == (240, 320) and len(roi.calls) >= 2  # frames 1 and 2 re-detected their region
    assert all(np.allclose(b, [150, 100, 190, 140]) for b in boxes)


def test_workers_reject_bad_arguments():
    from gazesel.vision import HogFaceDetector

    with pytest.raises(ValueError, match="start_method"):
        PerceptionWorkers(1, HogFaceDetector(), start_method="fork")
    with pytest.raises(ValueError, match="n: expected"):
        PerceptionWorkers(0, HogFaceDetector())
    with pytest.raises(TypeError, match="cannot be sent to a worker"):
        PerceptionWorkers(1, lambda image: None)  # a lambda cannot be pickled


# ----------------------------------------------------------------------------- worker processes


@pytest.fixture(scope="module")
def frame90():
    if not (DATA / "dlib" / "examples" / "johns").is_dir():
        pytest.skip(f"real data not found at {DATA} (../shared/data relative to the repository root)")
    import pipeline as bench  # type: ignore[import-not-found]  # benchmarks/, on sys.path only at run time

    people = bench.load_people(DATA)
    bg = bench.load_background(DATA)
    actors = bench.working_actors(people, 90, 10)
    img, truth = next(bench.render(actors, bg, 1))
    return img, truth


def test_a_search_in_a_worker_gives_the_in_process_detections(frame90):
    from gazesel.vision import HogFaceDetector

    img, truth = frame90
    det = HogFaceDetector(upsample=1)
    with PerceptionWorkers(1, det) as pool:
        pids = pool.pids
        assert pool.submit_search(7, img)
        assert not pool.submit_search(8, img)  # one job in flight: the second is refused at once
        results = pool.drain(timeout=60.0)
    assert [(r.kind, r.frame) for r in results] == [("search", 7)]
    xyxy, scores = results[0].value
    here = det.detect(img)
    np.testing.assert_array_equal(xyxy, here.xyxy)
    np.testing.assert_array_equal(scores, here.scores)
    assert len(xyxy) == len(truth) == 3
    assert all(_gone(p) for p in pids)


def test_workers_start_from_a_script_without_a_main_guard(tmp_path):
    """A worker never runs the parent's ``__main__`` again: an unguarded script's top-level code
    (which builds the pool) would otherwise run in every worker, and fail there."""
    script = tmp_path / "unguarded.py"
    marker = tmp_path / "imports.txt"
    script.write_text(
        "import numpy as np\n"
        "from gazesel.vision import HogFaceDetector\n"
        "from gazesel.vision.workers import PerceptionWorkers\n"
        f"with open({str(marker)!r}, 'a') as f:\n"
        "    f.write('x')\n"
        "with PerceptionWorkers(1, HogFaceDetector(upsample=0)) as pool:\n"
        "    assert pool.submit_search(3, np.zeros((120, 160, 3), np.uint8))\n"
        "    results = pool.drain(timeout=60.0)\n"
        "print([(r.kind, r.frame, len(r.value[0])) for r in results])\n"
        "print(__spec__, '__file__' in globals())\n"
    )
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["[('search', 3, 0)]", "None True"]  # __main__ is restored
    assert marker.read_text() == "x"  # the script's top level ran once, in the parent only


def test_the_search_worker_runs_nicer_than_the_embedding_worker():
    """Where the two workers share a core, new tracks' embeddings come before the next search."""
    from gazesel.vision import HogFaceDetector
    from gazesel.vision.workers import SEARCH_NICE_OFFSET

    def niceness(pid: int) -> int:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[16])  # field 19 of proc(5)

    base = os.nice(0)
    with PerceptionWorkers(2, HogFaceDetector(upsample=0), None, nice=3) as pool:
        search, embed = pool.pids
        assert niceness(embed) == min(base + 3, 19)
        assert niceness(search) == min(base + 3 + SEARCH_NICE_OFFSET, 19)
        assert base + 3 >= 19 or niceness(search) > niceness(embed)
    with PerceptionWorkers(1, HogFaceDetector(upsample=0), None, nice=3) as pool:  # one worker does both
        assert niceness(pool.pids[0]) == min(base + 3, 19)


def test_closing_stops_the_workers_and_is_idempotent(frame90):
    from gazesel.vision import HogFaceDetector

    pool = PerceptionWorkers(2, HogFaceDetector(upsample=0)).start()
    pids = pool.pids
    assert len(pids) == 2 and all(not _gone(p, 0.0) for p in pids)
    pool.close()
    pool.close()
    assert all(_gone(p) for p in pids)
    with pytest.raises(WorkerError, match="closed"):
        pool.start()


def test_an_embedding_in_a_worker_equals_the_in_process_one(frame90):
    from gazesel.vision import HogFaceDetector, LandmarkDetector
    from gazesel.vision.identity import FaceEmbedder

    img, _ = frame90
    det = HogFaceDetector(upsample=1).detect(img)
    lm = LandmarkDetector().locate(img, det)
    emb = FaceEmbedder()
    here = emb.embed(img, det.xyxy, lm)
    p = Perception(None, _gallery_of(here), runtime=PerceptionRuntime(workers=1), embedder=emb)
    results = []
    with p:
        for d in range(3):  # one face per job: the job of the first face sent, the others wait
            assert p._scheduler._submit(3, img, det.xyxy, lm, [d, *range(d + 1, 3)],  # type: ignore[attr-defined]
                                        [10 + d, *range(11 + d, 13)])
            results += p.workers.drain(timeout=60.0)
    assert [(r.kind, r.frame, r.job) for r in results] == [("embed", 3, [10]), ("embed", 3, [11]),
                                                           ("embed", 3, [12])]
    # the worker embeds a cut-out of each face with its margin: the same chips, the same vectors
    np.testing.assert_allclose(np.concatenate([r.value for r in results]), here, atol=1e-6)


def _gallery_of(vectors):
    from gazesel.vision.identity import IdentityGallery

    g = IdentityGallery()
    for i, v in enumerate(vectors):
        g.enroll(f"p{i}", v[None, :])
    return g


# ----------------------------------------------------------------------------- recorded sequences


@pytest.fixture(scope="module")
def world():
    if not (DATA / "dlib" / "examples" / "johns").is_dir():
        pytest.skip(f"real data not found at {DATA} (../shared/data relative to the repository root)")
    import pipeline as bench

    from gazesel.vision.identity import FaceEmbedder

    people = bench.load_people(DATA)
    bg = bench.load_background(DATA)
    embedder = FaceEmbedder()
    gallery = bench.build_gallery(people, bg, enroll=range(0, 4), embedder=embedder)
    return bench, people, bg, embedder, gallery


def _camera():
    from gazesel.vision import PinholeCamera

    return PinholeCamera.from_fov(640, 480, math.radians(60))


@pytest.mark.data
@pytest.mark.slow
@pytest.mark.parametrize("face_px", [90, 50])
def test_following_by_landmarks_scores_like_region_detection(world, face_px):
    """In process (workers=0): refitting landmarks instead of re-detecting loses nothing."""
    bench, people, bg, embedder, gallery = world
    actors = bench.working_actors(people, face_px, 10)
    frames = list(bench.render(actors, bg, 80))
    scores = {}
    for follow in ("detect", "refit"):
        p = Perception(_camera(), gallery, PerceptionConfig(follow=follow), runtime=IN_PROCESS, embedder=embedder)
        scores[follow] = bench.evaluate(p, iter(frames))
    for s in scores.values():
        assert s.switches == 0 and s.fragments == 0 and s.false_faces == 0
    assert scores["refit"].settled_success >= scores["detect"].settled_success
    assert scores["refit"].settled_success >= 0.95 * scores["refit"].settled_frames


@pytest.mark.data
@pytest.mark.slow
def test_the_worker_variant_finds_the_same_tracks_on_a_recorded_sequence(world):
    """workers=1 against workers=0 on the same frames, given at a camera's 15 fps."""
    bench, people, bg, embedder, gallery = world
    actors = bench.working_actors(people, 90, 8)
    frames = [img for img, _ in bench.render(actors, bg, 60)]
    found = {}
    for workers in (0, 1):
        p = Perception(_camera(), gallery, PerceptionConfig(follow="refit"),
                       runtime=PerceptionRuntime(workers=workers, file_wait=5.0), embedder=embedder)
        pids: tuple[int, ...] = ()
        with p:
            if p.workers is not None:
                pids = p.workers.pids
            tracks: dict[int, list] = {}
            for img in frames:
                t0 = time.perf_counter()
                out = p.process(img)
                for f in out.faces:
                    tracks.setdefault(f.track, []).append(f)
                time.sleep(max(0.0, 1 / 15 - (time.perf_counter() - t0)))
        assert all(_gone(pid) for pid in pids)
        found[workers] = tracks
    for tracks in found.values():
        assert len(tracks) == 3  # one track per person, no fragment
    last = {w: sorted((str(fs[-1].identity), tuple(np.round(fs[-1].box, -1))) for fs in t.values())
            for w, t in found.items()}
    names = sorted(a.name for a in actors)
    assert [n for n, _ in last[0]] == [n for n, _ in last[1]] == names  # the same identities, all right
    for (_, b0), (_, b1) in zip(last[0], last[1], strict=True):
        assert np.abs(np.array(b0) - np.array(b1)).max() <= 20  # the same faces at the end


@pytest.mark.data
@pytest.mark.slow
def test_gazesel_track_with_workers_stops_them_on_sigterm(tmp_path, world):
    bench, people, bg, *_ = world
    cv2 = pytest.importorskip("cv2")
    clip = tmp_path / "clip.mp4"
    w = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), 30, (640, 480))
    for img, _ in bench.render(bench.working_actors(people, 90, 10), bg, 400):
        w.write(img)
    w.release()
    exe = Path(sys.executable).with_name("gazesel")
    proc = subprocess.Popen([str(exe), "track", str(clip), "--json", "--quiet", "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.stdout is not None
    try:
        first = proc.stdout.readline()  # the workers are running once frames come out
        assert first.startswith(b'{"frame": 0')
        with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
            children = [int(c) for c in f.read().split()]
        assert len(children) >= 2
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err.decode()
    lines = [first.rstrip(b"\n")] + out.splitlines()
    assert 1 <= len(lines) < 400  # stopped early, every frame printed whole
    assert all(line.startswith(b'{"frame": ') and line.endswith(b"]}") for line in lines if line.strip())
    assert b"Traceback" not in err
    assert all(_gone(c) for c in children)


@pytest.mark.data
@pytest.mark.slow
def test_on_a_file_the_first_faces_and_new_identities_come_as_in_process(world):
    """``for_file()`` (what ``gazesel track FILE`` runs): frames read as fast as they go wait for
    the first search, for a search once it is FILE_SEARCH_AGE * ``detect_every`` frames old, and for a new face's
    identity, so every person is confirmed with their identity within a bounded number of frames,
    whatever the machine's speed."""
    from gazesel.methods import GAZESEL
    from gazesel.vision.scheduler import FILE_SEARCH_AGE

    bench, people, bg, embedder, gallery = world
    runtime = PerceptionRuntime().for_file()
    assert runtime.workers == 2 and runtime.file_wait == 1.0 and PerceptionRuntime().file_wait == 0.0
    assert IN_PROCESS.for_file() == IN_PROCESS  # nothing to wait for
    actors, n = bench.scenario("enter_cross_leave", people, probe=7)
    scores = {}
    for label, r in (("workers", runtime), ("in process", IN_PROCESS)):
        with Perception(_camera(), gallery, GAZESEL.perception, runtime=r, tracker=GAZESEL.tracker,
                        smoothing=GAZESEL.smoothing, embedder=embedder) as p:
            scores[label] = bench.evaluate(p, bench.render(actors, bg, n))
    for score in scores.values():
        assert score.switches == 0 and score.fragments == 0 and score.false_faces == 0
        assert len(score.confirm_frames) == 3  # everyone, with their own identity
    # in process a frame holds its own search and embeddings: a clear match names and confirms a face
    # on the frame it appears; with workers, the embedding sent after that frame's update joins the next
    assert scores["in process"].confirm_frames == [0, 0, 0]
    assert scores["workers"].confirm_frames[0] == 1
    # a later face is in the next search sent, which a frame awaits FILE_SEARCH_AGE * detect_every frames
    # after it was sent (so at most twice that after the face appeared); its first embedding names it
    assert max(scores["workers"].confirm_frames) <= 2 * FILE_SEARCH_AGE * GAZESEL.perception.detect_every + 1


def test_the_first_faces_go_to_the_free_embedding_workers_one_face_each(frame90):
    from gazesel.vision import HogFaceDetector, LandmarkDetector
    from gazesel.vision.identity import FaceEmbedder

    img, truth = frame90
    boxes = np.array(HogFaceDetector(upsample=1).detect(img).xyxy, dtype=np.float64)
    assert len(boxes) == 3
    lms = LandmarkDetector().locate(img, boxes)
    embedder = FaceEmbedder()
    gallery = _gallery_of(embedder.embed(img, boxes, lms))
    p = Perception(None, gallery, runtime=PerceptionRuntime(workers=3), embedder=embedder)
    with p:
        assert p.workers.embed_free_count() == 2
        assert p._scheduler._submit(5, img, boxes, lms, [2, 0, 1], [12, 10, 11])  # type: ignore[attr-defined]
        assert p.workers.embed_free_count() == 0  # two jobs: the first two faces given, one each
        results = p.workers.drain(timeout=60.0)
        assert p._scheduler._submit(5, img, boxes, lms, [1], [11])  # type: ignore[attr-defined]
        results += p.workers.drain(timeout=60.0)
    jobs = [(r.job, r.value.shape) for r in results if r.kind == "embed"]
    assert sorted(jobs[:2]) == [([10], (1, 128)), ([12], (1, 128))] and jobs[2] == ([11], (1, 128))
    here = embedder.embed(img, boxes, lms)
    got = {t: v for r in results if r.kind == "embed" for t, v in zip(r.job, r.value, strict=True)}
    np.testing.assert_allclose(np.stack([got[10], got[11], got[12]]), here, atol=1e-6)
