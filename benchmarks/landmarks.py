"""dlib's 68-point shape predictor against gazesel's compiled one, on the same faces, in one process.

    .venv/bin/python benchmarks/landmarks.py [--frames 120] [--rounds 3] [--sizes 90 52] [--cold 40]

Faces: the throughput clips of benchmarks/pipeline.py (640x480, three moving faces of 90 px and
52 px, enrolled crops composited over a photo without people), each face's box the pasted
square. Both predictors (``dlib.shape_predictor`` and ``gazesel.vision._shape.ShapePredictor``,
the same model file) run on every face of every frame, interleaved round by round (the order
of the two swaps every round), and the time of each call is recorded:

- ``per face``: one predictor call per face (dlib's call; ``predict`` with one box);
- ``per frame``: all three faces of a frame (dlib: three calls; native: one call with 3 boxes);
- ``LandmarkDetector``: ``locate_rgb`` of the frame's boxes with ``backend="dlib"`` / ``"native"``
  (box rounding and the array conversions included);
- ``cold``: one call per face after 96 MB of other memory was read, so that no leaf of the model
  is in any cache (the worst case: a frame whose other stages pushed the model out).

Every row gives mean, p99, max and median (ms) and the ratio of the means (dlib over native),
with the load average before and after; the points of the two are checked to be identical.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from pipeline import DATA, load_background, load_people, render, working_actors  # noqa: E402


def _rects(truth: dict[str, tuple]) -> np.ndarray:
    """dlib's inclusive rectangles of the frame's face boxes (as LandmarkDetector rounds them)."""
    boxes = np.array(list(truth.values()), dtype=np.float64).reshape(-1, 4)
    rects = np.empty(boxes.shape, np.int64)
    rects[:, :2] = np.round(boxes[:, :2])
    rects[:, 2:] = np.round(boxes[:, 2:]) - 1
    return rects


def _stats(ms: list[float]) -> tuple[float, float, float, float]:
    a = np.asarray(ms)
    return float(a.mean()), float(np.percentile(a, 99)), float(a.max()), float(np.median(a))


def _row(label: str, dlib_ms: list[float], native_ms: list[float]) -> str:
    d, n = _stats(dlib_ms), _stats(native_ms)
    cells = "".join(f"{v:>8.3f}" for v in d) + "  " + "".join(f"{v:>8.3f}" for v in n)
    return f"{label:<34}{cells}{d[0] / n[0]:>8.2f}x{len(dlib_ms):>7d}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=120, help="frames per clip (3 faces each)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds over all frames")
    ap.add_argument("--sizes", type=int, nargs="+", default=[90, 52], help="face widths (px)")
    ap.add_argument("--cold", type=int, default=40, help="frames timed with a cold cache (0: none)")
    args = ap.parse_args(argv)

    import dlib

    from gazesel.vision import _shape
    from gazesel.vision._models import model_path
    from gazesel.vision.landmarks import LandmarkDetector

    path = str(model_path("shape_predictor_68"))
    t0 = time.perf_counter()
    det_dlib = LandmarkDetector(backend="dlib")
    t1 = time.perf_counter()
    det_native = LandmarkDetector(backend="native")
    t2 = time.perf_counter()
    # the detectors' own predictor objects (one copy of each model in memory, shared by all the rows)
    reference, native = det_dlib._predictor, det_native._native
    assert isinstance(native, _shape.ShapePredictor) and isinstance(reference, dlib.shape_predictor)
    print(f"model load ({Path(path).name}): dlib {t1 - t0:.2f} s, native {t2 - t1:.2f} s ({native.num_trees} trees, "
          f"{native.num_leaves} leaves)")

    people, background = load_people(DATA), load_background(DATA)
    load0 = os.getloadavg()
    print(f"machine: {os.cpu_count()} CPUs, load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    flush = np.ones(96 << 17, np.float64)  # 96 MB

    def dlib_face(rgb: np.ndarray, r: np.ndarray) -> np.ndarray:
        return np.array([(p.x, p.y) for p in reference(rgb, dlib.rectangle(*map(int, r))).parts()], np.float64)

    header = (f"{'':<34}{'dlib: mean':>16}{'p99':>8}{'max':>8}{'p50':>8}  {'native: mean':>16}{'p99':>8}{'max':>8}"
              f"{'p50':>8}{'ratio':>9}{'calls':>7}")
    mismatched = 0
    for size in args.sizes:
        clips = [(np.ascontiguousarray(img[:, :, ::-1]), _rects(truth))
                 for img, truth in render(working_actors(people, size, frames=args.frames), background, args.frames)]
        clips = [(rgb, r) for rgb, r in clips if len(r)]
        times: dict[str, list[float]] = {k: [] for k in ("df", "nf", "dF", "nF", "dL", "nL", "dc", "nc")}
        out: dict[str, Any] = {}

        def run_dlib(rgb: np.ndarray, rects: np.ndarray, times: dict[str, list[float]] = times,
                     out: dict[str, Any] = out) -> None:
            pts = []
            t = time.perf_counter()
            for r in rects:
                s = time.perf_counter()
                pts.append(dlib_face(rgb, r))
                times["df"].append(1e3 * (time.perf_counter() - s))
            times["dF"].append(1e3 * (time.perf_counter() - t))
            s = time.perf_counter()
            det_dlib.locate_rgb(rgb, rects + [0, 0, 1, 1])
            times["dL"].append(1e3 * (time.perf_counter() - s))
            out["dlib"] = np.stack(pts)

        def run_native(rgb: np.ndarray, rects: np.ndarray, times: dict[str, list[float]] = times,
                       out: dict[str, Any] = out) -> None:
            for i in range(len(rects)):
                s = time.perf_counter()
                native.predict(rgb, rects[i:i + 1])
                times["nf"].append(1e3 * (time.perf_counter() - s))
            s = time.perf_counter()
            out["native"] = native.predict(rgb, rects)
            times["nF"].append(1e3 * (time.perf_counter() - s))
            s = time.perf_counter()
            det_native.locate_rgb(rgb, rects + [0, 0, 1, 1])
            times["nL"].append(1e3 * (time.perf_counter() - s))

        for rnd in range(args.rounds):
            for rgb, rects in clips:
                first, second = (run_dlib, run_native) if rnd % 2 == 0 else (run_native, run_dlib)
                first(rgb, rects)
                second(rgb, rects)
                mismatched += int((out["dlib"] != out["native"]).any(axis=-1).sum())
        for k, (rgb, rects) in enumerate(clips[:args.cold]):
            for j, r in enumerate(rects):
                for who in ("dlib", "native") if (k + j) % 2 == 0 else ("native", "dlib"):
                    float(flush.sum())  # every cache line of the 96 MB: the model's leaves leave the caches
                    s = time.perf_counter()
                    if who == "dlib":
                        dlib_face(rgb, r)
                    else:
                        native.predict(rgb, r[None])
                    times["dc" if who == "dlib" else "nc"].append(1e3 * (time.perf_counter() - s))
        print(f"\n{size} px faces, {len(clips)} frames x {args.rounds} rounds (ms)")
        print(header)
        print(_row("per face", times["df"], times["nf"]))
        print(_row("per frame (3 faces)", times["dF"], times["nF"]))
        print(_row("LandmarkDetector.locate_rgb/frame", times["dL"], times["nL"]))
        if times["dc"]:
            print(_row("per face, cold cache", times["dc"], times["nc"]))
    load1 = os.getloadavg()
    print(f"\nload average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; "
          f"points differing between dlib and native: {mismatched}")
    return 1 if mismatched else 0


if __name__ == "__main__":
    raise SystemExit(main())
