"""Per-stage time of the vision pipeline on 640x480 frames (medians; peers side by side).

Run:  .venv/bin/python benchmarks/vision.py               (about 1 min; CPU time per call)
      .venv/bin/python benchmarks/vision.py --clock wall  (wall-clock time instead)
      .venv/bin/python benchmarks/vision.py --no-cnn      (skip dlib's CNN detector, ~1.5 s a frame)

Frames: the BIWI RGB frame (640x480, one face at 0.9 m, 90 px) and the PASCAL VOC photo
2008_007676 from dlib ``examples/faces`` (7 faces of 37-44 px) scaled to 640 px wide and padded
to 640x480; both from ``../shared/data`` (a synthetic grey frame stands in when it is absent).
Stages: face detection (dlib HOG with 0/1 upsampling, inside a tracker's region of interest,
dlib CNN), 68 landmarks (as they are and flip-averaged), head pose (the paper's 8-point gazr model vs the mean face; SQPnP vs
seeded ITERATIVE; the exact theta alone vs with the paper's second solve), the identity
embedding (``gazesel.vision.identity.FaceEmbedder``, when present) and the whole per-frame chain.
The machine is shared and noisy: compare within the table, read the medians and ratios.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / ".." / "shared" / "data"
sys.path.insert(0, str(ROOT))

from gazesel.vision import (  # noqa: E402
    CnnFaceDetector,
    HeadPoseEstimator,
    HogFaceDetector,
    LandmarkDetector,
    PinholeCamera,
)


CLOCK = {"clock": "cpu"}


def timeit(fn, min_time: float = 0.6, min_reps: int = 5, max_reps: int = 2000) -> float:
    """Median seconds of one call: this process's CPU time (default; steadier on a shared machine,
    and every stage here runs on one thread) or wall-clock time (``--clock wall``)."""
    clock = time.process_time if CLOCK["clock"] == "cpu" else time.perf_counter
    times = []
    start = time.perf_counter()
    while len(times) < min_reps or (time.perf_counter() - start < min_time and len(times) < max_reps):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return statistics.median(times)


def frames() -> dict[str, np.ndarray]:
    import cv2

    out = {}
    biwi = DATA / "biwi_sample" / "kinect_head_pose_db" / "hpdb" / "01" / "frame_00003_rgb.png"
    voc = DATA / "dlib" / "examples" / "faces" / "2008_007676.jpg"
    if biwi.is_file():
        out["BIWI (1 face)"] = cv2.imread(str(biwi))
    if voc.is_file():
        img = cv2.imread(str(voc))
        h = round(img.shape[0] * 640 / img.shape[1])
        frame = np.zeros((480, 640, 3), np.uint8)
        frame[:h] = cv2.resize(img, (640, h), interpolation=cv2.INTER_LINEAR)[:480]
        out["VOC group (7 faces)"] = frame
    if not out:
        out["grey (no data)"] = np.full((480, 640, 3), 127, np.uint8)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-cnn", action="store_true", help="skip dlib's CNN detector")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="time by this process's CPU time (default) or by the wall clock")
    args = ap.parse_args(argv)
    CLOCK["clock"] = args.clock

    camera = PinholeCamera.from_fov(640, 480, math.radians(60.0))
    hog0, hog1 = HogFaceDetector(0), HogFaceDetector(1)
    cnn = None if args.no_cnn else CnnFaceDetector(0)
    lmd = LandmarkDetector()
    lmd_flip = LandmarkDetector(flip_average=True)
    try:
        from gazesel.vision.identity import FaceEmbedder

        embedder = FaceEmbedder()
    except ImportError:
        embedder = None
    estimators = {
        "gazr8, SQPnP": HeadPoseEstimator(camera, "gazr8"),
        "meanface, SQPnP (default)": HeadPoseEstimator(camera),
        "meanface, ITERATIVE (seeded)": HeadPoseEstimator(camera, solver="iterative"),
    }

    rows = []
    for name, frame in frames().items():
        dets = hog1.detect(frame)
        n = len(dets)
        rows.append([name, "detect: dlib HOG, upsample 0", len(hog0.detect(frame)), timeit(lambda: hog0.detect(frame)),
                     None])
        base_hog = timeit(lambda: hog1.detect(frame))
        rows.append([name, "detect: dlib HOG, upsample 1 (default)", n, base_hog, 1.0])
        if n:
            b = dets.xyxy[0]
            w = b[2] - b[0]
            roi = (int(max(b[0] - w, 0)), int(max(b[1] - w, 0)), int(min(b[2] + w, 640)), int(min(b[3] + w, 480)))
            t = timeit(lambda: hog1.detect(frame, roi=roi))
            rows.append([name, "detect: HOG upsample 1 in one face's ROI (3x box)", len(hog1.detect(frame, roi=roi)),
                         t, t / base_hog])
        if cnn is not None:
            t = timeit(lambda: cnn.detect(frame), min_time=0.0, min_reps=3)
            rows.append([name, "detect: dlib CNN, upsample 0", len(cnn.detect(frame)), t, t / base_hog])
        if not n:
            continue
        t_lm = timeit(lambda: lmd.locate(frame, dets))
        rows.append([name, "landmarks: dlib 68 points, all faces", n, t_lm, 1.0])
        t = timeit(lambda: lmd_flip.locate(frame, dets))
        rows.append([name, "landmarks: + mirrored pass (flip_average=True)", n, t, t / t_lm])
        lms = lmd.locate(frame, dets)
        base_pose = None
        for label, est in estimators.items():
            t = timeit(lambda: [est.estimate(lm) for lm in lms])
            base_pose = base_pose or t
            rows.append([name, f"head pose: {label}", n, t, t / base_pose])
        if embedder is not None:
            t_emb = timeit(lambda: embedder.embed(frame, dets.xyxy), min_reps=3)
            rows.append([name, "identity: FaceEmbedder.embed, all faces", n, t_emb, None])
        est = estimators["meanface, SQPnP (default)"]

        def chain() -> None:
            d = hog1.detect(frame)
            lm = lmd.locate(frame, d)
            for x in lm:
                est.estimate(x)
            if embedder is not None:
                embedder.embed(frame, d.xyxy)

        t = timeit(chain, min_reps=3)
        what = "detect + landmarks + pose" + (" + embed" if embedder is not None else "")
        rows.append([name, f"frame: {what}", n, t, t / base_hog])

    print(f"Vision stages on 640x480 frames ({args.clock} time): median time per call (ms), per face, and the ratio to the "
          "first row of its group (HOG upsample 1 for detection and the chain, plain landmarks, gazr8 SQPnP for "
          "head pose)")
    header = ["frame", "stage", "faces", "ms", "ms/face", "ratio"]
    cells = [header] + [[r[0], r[1], str(r[2]), f"{r[3] * 1000:.2f}",
                         "" if r[1].startswith(("detect", "frame")) else f"{r[3] * 1000 / max(r[2], 1):.2f}",
                         "" if r[4] is None else f"{r[4]:.2f}"] for r in rows]
    w = [max(len(c[i]) for c in cells) for i in range(len(header))]
    for c in cells:
        print("  ".join(x.ljust(w[i]) if i < 2 else x.rjust(w[i]) for i, x in enumerate(c)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
