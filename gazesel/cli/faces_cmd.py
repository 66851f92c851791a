"""``gazesel faces IMAGE...``: faces, identities and head poses in images."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from ..vision.still import DEFAULT_HFOV_DEG
from ._common import CommandError, add_command, argument_error, format_table

_VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")


SUMMARY = "find faces in images: box, identity, head pose (yaw/pitch/roll), theta and distance"
"""``gazesel --help``: the command in one line."""

DESCRIPTION = """\
For each image, detect the faces (dlib), locate their landmarks, estimate each head's pose against a
3-D head model and, with --gallery, who each face is. theta is the angle between the head's forward
axis and the face-to-camera direction in the ground plane (0 = looking at the camera; positive =
gaze counter-clockwise of it, seen from above); yaw/pitch/roll follow head-pose benchmarks (yaw + =
face turned toward the image's left, pitch + = head up, roll + = clockwise in the image). Distances
and theta depend on the camera: give --calibration, or --hfov (default 60 deg, a typical webcam,
announced on stderr). With --gallery, identity is the matched name or unknown, and confidence (0..1)
is the confidence of that outcome: of the name when matched, that the face is nobody in the gallery
when unknown. Unreadable files are reported one line each and skipped; the exit status is then 1.
"""
"""``gazesel faces --help``: what the command does."""


def register(sub: Any) -> None:
    p = add_command(sub, "faces", SUMMARY, DESCRIPTION)
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (anything OpenCV reads)")
    p.add_argument("--gallery", metavar="G", help="identity gallery (from `gazesel enroll`) to name the faces")
    cam = p.add_mutually_exclusive_group()
    cam.add_argument("--hfov", "--hfov-deg", dest="hfov", type=float, metavar="DEG",
                     help=f"horizontal field of view of the camera, degrees (default {DEFAULT_HFOV_DEG:g}); "
                          "--hfov-deg is the same flag under the name `track` and `robot` use")
    cam.add_argument("--calibration", metavar="FILE", help="OpenCV camera calibration (camera_matrix, "
                     "distortion_coefficients, image_width, image_height)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object per image (JSON lines); each face also has dx_m, dy_m, its "
                        "position in the robot frame (m, x forward, y left, the camera at the robot origin)")
    p.add_argument("--annotate", metavar="OUT_DIR", help="write each image with boxes, names and head axes here")
    p.add_argument("--detector", choices=("hog", "cnn"), default="hog", help="dlib HOG (default) or CNN (slow)")
    p.add_argument("--upsample", type=int, default=None, metavar="N",
                   help="times the image is doubled before detecting, 0..4 (default: HOG 1 for images under "
                        "1000 px, 0 for larger ones, which already show small faces at 40 px or more; CNN 0)")
    p.add_argument("--model", choices=("meanface", "gazr8"), default=None,
                   help="3-D head model (default: the library default, meanface)")
    p.add_argument("--theta", choices=("exact", "paper"), default="exact",
                   help="theta from the pose (exact, default) or the paper's re-centred solve")
    p.set_defaults(func=run)


def _num(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _camera_for(path: str, image: Any, calibration: Any, hfov_deg: float) -> Any:
    """The camera of ``image``: the calibration (scaled to its size), or one of ``hfov_deg``;
    ``None`` (said on stderr) when the calibration is for another aspect ratio."""
    from ..vision.camera import PinholeCamera

    h, w = image.shape[:2]
    if calibration is None:
        return PinholeCamera.from_fov(w, h, math.radians(hfov_deg))
    camera = calibration
    if camera.width is not None and camera.height is not None and (camera.width, camera.height) != (w, h):
        if abs(camera.width / camera.height - w / h) > 1e-3:
            print(f"gazesel faces: {path}: the calibration is for {camera.width}x{camera.height} images, "
                  f"this one is {w}x{h}", file=sys.stderr)
            return None
        camera = camera.scaled(w / camera.width)
    return camera


def _print_faces(path: str, faces: list[dict[str, Any]], named: bool, as_json: bool) -> None:
    """One image's faces on stdout: a JSON line, or a table (``named``: a gallery was given)."""
    if as_json:
        print(json.dumps({"image": path, "faces": faces}))
    else:
        print(f"{path}: {len(faces)} face(s)")
        if faces:
            rows = []
            for f in faces:
                box = "[" + ", ".join(f"{v:.0f}" for v in f["box"]) + "]"
                ident = (f["identity"] or "unknown") if named else "-"
                rows.append([box, ident, _num(f["confidence"], 2), _num(f["yaw_deg"]), _num(f["pitch_deg"]),
                             _num(f["roll_deg"]), _num(f["theta_deg"]), _num(f["distance_m"], 2)])
            print(format_table(["  box", "identity", "confidence", "yaw", "pitch", "roll", "theta", "distance_m"],
                               [["  " + r[0]] + r[1:] for r in rows], align_right_from=2))
    sys.stdout.flush()  # each image's result is out before the next is read (pipes, a killed run)


def _annotated(image: Any, found: Any, named: bool, estimator: Any) -> Any:
    """``image`` with the faces ``found`` drawn: boxes, names (``named``) and theta, head axes."""
    import numpy as np

    from ..vision.detect import Detections
    from ..vision.draw import draw_faces

    labels = []
    for f in found:
        text = (f.identity or "unknown") if named else ""
        pose = f.to_json()
        if pose["theta_deg"] is not None:
            text = f"{text} theta {pose['theta_deg']:.0f}".strip()
        labels.append(text)
    dets = Detections(np.array([f.box for f in found]).reshape(-1, 4), np.array([f.score for f in found]))
    return draw_faces(image, dets, labels, [f.head_pose for f in found], estimator)


def _out_name(path: str, written: set[str]) -> str:
    """A file name for the annotated ``path``, not one of ``written`` (which it joins)."""
    stem, suffix = Path(path).stem, Path(path).suffix.lower()
    if suffix not in (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"):
        suffix = ".png"
    name, k = f"{stem}{suffix}", 1
    while name in written:
        k += 1
        name = f"{stem}-{k}{suffix}"
    written.add(name)
    return name


def _out_dir(args: argparse.Namespace) -> Path | None:
    if args.annotate is None:
        return None
    out_dir = Path(args.annotate)
    if out_dir.exists() and not out_dir.is_dir():
        raise CommandError(f"--annotate: expected a directory for the annotated images, got the file {out_dir}")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"--annotate: cannot create {out_dir}: {exc}", 1) from None
    return out_dir


def _unreadable(path: str) -> str:
    """Why ``path`` gave no image."""
    why = "no such file" if not Path(path).exists() else (
        "is a directory" if Path(path).is_dir() else "not a readable image")
    if why == "not a readable image" and Path(path).suffix.lower() in _VIDEO_SUFFIXES:
        why += " (a video? `gazesel track` reads videos)"
    return why


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..vision import _models

    try:
        cv2 = _models.import_cv2()
        from ..vision.camera import PinholeCamera
        from ..vision.detect import CnnFaceDetector, HogFaceDetector
        from ..vision.headpose import DEFAULT_MODEL, HeadPoseEstimator
        from ..vision.landmarks import LandmarkDetector
        from ..vision.still import faces_in_image
    except ImportError as exc:
        raise CommandError(str(exc), 1) from None

    if args.hfov is not None and not (0.0 < args.hfov < 180.0):
        raise CommandError(f"--hfov: expected degrees in (0, 180), got {args.hfov:g}")
    calibration = None
    if args.calibration is not None:
        try:
            calibration = PinholeCamera.load(args.calibration)
        except (OSError, ValueError) as exc:
            raise CommandError(f"--calibration: {exc}") from None
    hfov_deg = DEFAULT_HFOV_DEG if args.hfov is None else args.hfov

    gallery = embedder = None
    if args.gallery is not None:
        try:
            from ..vision.identity import FaceEmbedder, IdentityGallery

            gallery = IdentityGallery.load(args.gallery)
            embedder = FaceEmbedder()
        except ImportError as exc:
            raise CommandError(str(exc), 1) from None
        except (OSError, ValueError) as exc:
            raise CommandError(f"--gallery: {exc}") from None

    detectors: dict[int, Any] = {}

    def detector_for(image: Any) -> Any:
        if args.upsample is not None:
            up = args.upsample
        else:
            up = 0 if args.detector == "cnn" or max(image.shape[:2]) >= 1000 else 1
        if up not in detectors:
            detectors[up] = HogFaceDetector(up) if args.detector == "hog" else CnnFaceDetector(up)
        return detectors[up]

    if args.upsample is not None:
        try:
            detector_for(np.zeros((1, 1, 3), np.uint8))
        except ValueError as exc:
            raise argument_error("--upsample", exc) from None
    landmarker = LandmarkDetector()
    model = args.model or DEFAULT_MODEL
    out_dir = _out_dir(args)
    written: set[str] = set()
    if calibration is None and args.hfov is None:
        print(f"gazesel faces: note: no --calibration or --hfov, assuming a horizontal field of view of "
              f"{DEFAULT_HFOV_DEG:g} deg (distances and theta depend on it)", file=sys.stderr)

    failures = 0
    for path in args.images:
        image = cv2.imread(path, cv2.IMREAD_COLOR) if Path(path).is_file() else None
        if image is None:
            print(f"gazesel faces: {path}: {_unreadable(path)}", file=sys.stderr)
            failures += 1
            continue
        camera = _camera_for(path, image, calibration, hfov_deg)
        if camera is None:
            failures += 1
            continue
        estimator = HeadPoseEstimator(camera, model, theta=args.theta)
        found = faces_in_image(image, camera, gallery, detector=detector_for(image), landmarks=landmarker,
                               headpose=estimator, embedder=embedder)
        _print_faces(path, [f.to_json() for f in found], gallery is not None, args.json)
        if out_dir is not None:
            target = out_dir / _out_name(path, written)
            if not cv2.imwrite(str(target), _annotated(image, found, gallery is not None, estimator)):
                print(f"gazesel faces: {path}: could not write {target}", file=sys.stderr)
                failures += 1
    return 1 if failures else 0
