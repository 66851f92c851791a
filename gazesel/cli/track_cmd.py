"""``gazesel track VIDEO_OR_CAMERA_INDEX``: tracked faces with stable identities, per frame."""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
from pathlib import Path
from typing import Any

from ._common import CommandError, add_command

SUMMARY = "track faces in a video or camera with stable identities and gaze angles"
"""``gazesel --help``: the command in one line."""

DESCRIPTION = """\
Run one robot's perception (paper section III-A/B) on a video file or a camera: faces are detected,
tracked, identified against the gallery G (optional) and their gaze angle theta estimated. --json
prints one JSON line per frame: {"frame": I, "faces": [{"track": ID, "identity": NAME_OR_NULL,
"confirmed": BOOL, "box": [x0, y0, x1, y1], "theta_deg": T}]}. --out writes a video with boxes,
names and track ids drawn. A video file that stops decoding well before the frame count its
container claims (damaged or cut short) is processed up to there and the command exits 1, saying how
many frames were read of how many claimed.
"""
"""``gazesel track --help``: what the command does."""


def register(sub: Any) -> None:
    from .method_options import add_method_arguments, add_perception_arguments

    p = add_command(sub, "track", SUMMARY, DESCRIPTION)
    p.add_argument("source", metavar="VIDEO_OR_CAMERA_INDEX", nargs="?",
                   help="a video file, or a camera index such as 0 (required)")
    p.add_argument("--gallery", metavar="G", help="identity gallery file (.npz, from `gazesel enroll`)")
    p.add_argument("--json", action="store_true", help="print one JSON line per frame on stdout")
    p.add_argument("--out", metavar="ANNOTATED.mp4", help="write the annotated video here")
    p.add_argument("--calibration", "--camera", dest="camera", metavar="CALIB",
                   help="camera calibration file (OpenCV YAML/JSON, see PinholeCamera.load); --camera is the old name")
    p.add_argument("--hfov-deg", type=float, default=60.0, metavar="DEG",
                   help="horizontal field of view when no --camera is given (default: %(default)g, a typical webcam)")
    add_method_arguments(p)
    add_perception_arguments(p)
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="stop after N frames")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


_GREEN, _YELLOW, _WHITE = (60, 200, 60), (0, 200, 255), (255, 255, 255)

FRAME_COUNT_TOLERANCE = 0.05
"""A video file that stops decoding more than this fraction of the frames its container
claims (and more than 2 frames) before their end is damaged: ``gazesel track`` says how many
frames were read of how many claimed and exits 1. The claimed count is the container's
estimate (some containers compute it from the duration and the frame rate), hence the
tolerance."""


def _claimed_frames(cv2: Any, cap: Any) -> int | None:
    """The container's frame count (an estimate), None when it has none."""
    n = cap.get(cv2.CAP_PROP_FRAME_COUNT)
    return int(n) if n and math.isfinite(n) and n > 0 else None


def _cut_short(read: int, claimed: int | None) -> bool:
    """Whether ``read`` decoded frames fall well short of the ``claimed`` ones."""
    return claimed is not None and claimed - read > max(2.0, FRAME_COUNT_TOLERANCE * claimed)


def _annotate(cv2: Any, image: Any, faces: Any) -> Any:
    out = image.copy()
    for f in faces:
        x0, y0, x1, y1 = (int(round(v)) for v in f.box)
        colour = _GREEN if f.confirmed else _YELLOW
        cv2.rectangle(out, (x0, y0), (x1, y1), colour, 2)
        label = f"#{f.track} {f.identity if f.identity is not None else '?'}"
        if f.theta is not None:
            label += f" {math.degrees(f.theta):+.0f}deg"
        cv2.putText(out, label, (x0, max(y0 - 6, 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    return out


def _open(cv2: Any, source: str) -> tuple[Any, bool]:
    is_camera = source.isdigit()
    if not is_camera and Path(source).is_dir():
        raise CommandError(f"VIDEO_OR_CAMERA_INDEX: {source!r} is a directory; "
                           "expected a video file or a camera index (e.g. 0)")
    if not is_camera and not Path(source).is_file():
        raise CommandError(f"VIDEO_OR_CAMERA_INDEX: no such file {source!r} (a camera is given by its index, e.g. 0)")
    cap = cv2.VideoCapture(int(source) if is_camera else source)
    if not cap.isOpened():
        cap.release()
        what = f"camera {source}" if is_camera else f"video {source!r}"
        raise CommandError(f"VIDEO_OR_CAMERA_INDEX: cannot open {what}", 1)
    return cap, is_camera


def effective_method(args: argparse.Namespace) -> Any:
    """``--method`` with ``--detect-every`` and ``--follow`` applied (``--workers`` checked)."""
    from .method_options import apply_perception_arguments, method_from_args

    return apply_perception_arguments(args, method_from_args(args))


def run(args: argparse.Namespace) -> int:
    from .method_options import print_and_exit

    method = effective_method(args)
    if print_and_exit(args, method):
        return 0
    if args.source is None:
        raise CommandError("VIDEO_OR_CAMERA_INDEX: required (a video file or a camera index)")
    if args.max_frames is not None and args.max_frames < 1:
        raise CommandError(f"--max-frames: expected a positive number, got {args.max_frames}")
    if not (0.0 < args.hfov_deg < 180.0):
        raise CommandError(f"--hfov-deg: expected degrees in (0, 180), got {args.hfov_deg:g}")
    from ..vision._models import import_cv2
    from ..vision.camera import PinholeCamera

    cv2 = import_cv2()
    gallery = None
    if args.gallery is not None:
        from ..vision.identity import GalleryFormatError, IdentityGallery

        try:
            gallery = IdentityGallery.load(args.gallery)
        except (GalleryFormatError, FileNotFoundError, OSError) as exc:
            raise CommandError(f"--gallery: {exc}") from None
    calibrated = None
    if args.camera is not None:
        try:
            calibrated = PinholeCamera.load(args.camera)
        except (OSError, ValueError) as exc:
            raise CommandError(f"--calibration: {exc}") from None

    cap, is_camera = _open(cv2, args.source)
    writer = perception = restore = None
    try:
        claimed = None if is_camera else _claimed_frames(cv2, cap)
        ok, frame = cap.read()
        if not ok:
            what = "" if claimed is None else f" (its container claims {claimed})"
            raise CommandError(f"VIDEO_OR_CAMERA_INDEX: {args.source!r} gave no frame{what}", 1)
        h, w = frame.shape[:2]
        camera = calibrated or PinholeCamera.from_fov(w, h, math.radians(args.hfov_deg))
        if calibrated is not None:
            try:
                camera.check_image(frame, "VIDEO_OR_CAMERA_INDEX")
            except ValueError as exc:
                raise CommandError(f"--calibration: {exc}") from None
        from .method_options import perception_runtime

        # a file is read faster than a camera: its frames wait for the first search and embeddings
        runtime = perception_runtime(args, method, from_file=not is_camera)
        perception = method.build_perception(camera, gallery, runtime=runtime)
        from ..vision.workers import WorkerError

        try:
            perception.start()  # the workers load their models before the first frame
        except WorkerError as exc:
            raise CommandError(f"--workers: {exc}", 1) from None
        if args.out is not None:
            fps = cap.get(cv2.CAP_PROP_FPS)
            fps = fps if fps and math.isfinite(fps) and fps > 0 else 30.0
            writer = cv2.VideoWriter(args.out, cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
            if not writer.isOpened():
                raise CommandError(f"--out: cannot write a video to {args.out!r}", 1)
        total = claimed
        if args.max_frames is not None:
            total = args.max_frames if total is None else min(total, args.max_frames)

        from tqdm import tqdm

        tracks: set[int] = set()
        identities: dict[str, int] = {}
        n = 0
        ended = False  # the source ran out of frames (rather than --max-frames)
        from .serve_cmd import install_stop_handlers

        stop = threading.Event()  # SIGINT/SIGTERM end the loop after the frame in hand
        restore = install_stop_handlers(stop)
        with tqdm(total=total, desc="tracking", unit="frame", file=sys.stderr, disable=args.quiet, leave=False) as bar:
            while ok and not stop.is_set():
                out = perception.process(frame)
                n += 1
                for f in out.faces:
                    tracks.add(f.track)
                    if f.confirmed and f.identity is not None:
                        identities[str(f.identity)] = identities.get(str(f.identity), 0) + 1
                if args.json:
                    print(json.dumps(out.to_json()), flush=False)
                if writer is not None:
                    writer.write(_annotate(cv2, frame, out.faces))
                bar.update(1)
                if args.max_frames is not None and n >= args.max_frames:
                    break
                ok, frame = cap.read()
                ended = not ok
                if ok and frame.shape[:2] != (h, w):
                    raise CommandError(f"VIDEO_OR_CAMERA_INDEX: frame {n} is {frame.shape[1]}x{frame.shape[0]}, "
                                       f"the first was {w}x{h}", 1)
        sys.stdout.flush()
    finally:
        if restore is not None:
            restore()
        if perception is not None:
            perception.close()
        cap.release()
        if writer is not None:
            writer.release()
    damaged = ended and _cut_short(n, claimed)
    if not args.json:
        held = ", ".join(f"{k} ({v} frames)" for k, v in sorted(identities.items(), key=lambda kv: -kv[1])) or "none"
        of = f" (of the {claimed} its container claims)" if damaged else ""
        print(f"{n} frames{of}, {len(tracks)} tracks; identities of confirmed tracks: {held}")
        if args.out is not None:
            print(f"annotated video written to {args.out}" + (f" ({n} frames)" if damaged else ""))
        sys.stdout.flush()
    if damaged:
        raise CommandError(
            f"VIDEO_OR_CAMERA_INDEX: decoding {args.source!r} stopped after {n} frames of the {claimed} its "
            f"container claims (an estimate): the video is damaged or cut short; the {n} frames read were processed", 1)
    return 0
