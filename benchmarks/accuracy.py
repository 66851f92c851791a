"""Accuracy of the vision stages on real data: head pose, face detection, landmarks (+ identity).

Run:  .venv/bin/python benchmarks/accuracy.py                (all tables, about 1-2 min)
      .venv/bin/python benchmarks/accuracy.py --no-identity  (skip benchmarks/accuracy_identity.py)
      .venv/bin/python benchmarks/accuracy.py --head-pose-only (the head-pose tables only)
      .venv/bin/python benchmarks/accuracy.py --head-pose-only --flip-table (+ head pose with
                                                              flip-averaged landmarks, held-out)
      .venv/bin/python benchmarks/accuracy.py --write-model  (print the mean-face constants and the
                                                              sfm68 pitch constant that
                                                              gazesel/vision/headpose.py ships;
                                                              the sfm68 shape itself comes from
                                                              benchmarks/fit_meanface.py)

Data: ``../shared/data`` relative to the repository root (see its SOURCES.md). Tables:

1. Head pose on the AFLW2000-3D subset (32 images, labels in degrees): faces found by dlib HOG
   (upsample 1) and located by dlib's 68-point predictor; yaw/pitch/roll mean absolute error on
   faces with |yaw| <= 60 deg and on all detected faces (the usual protocol drops the 3 images with
   an angle beyond 99 deg), by yaw bin; detection rate separately. The AFLW crops have no camera
   calibration, so the focal length is a parameter of the table (f = image width, 2x, 4x).
   The "meanface" model is fitted *leave-one-out*: for each test image the mean face (and its
   pitch calibration) is rebuilt from the other images only; the shipped constants (fitted on all
   of them) are shown separately and marked in-sample. The "sfm68" shape comes from independent
   data (benchmarks/fit_meanface.py); its one constant, a pitch tilt, is refitted leave-one-out.
2. theta (angle between the head's forward axis and the face-to-camera ray) computed exactly
   and as the paper does (re-centre, solve again): on synthetic faces with known truth across a
   640x480 60-degree view, on the BIWI frame and on AFLW.
3. The BIWI frame (calibrated Kinect RGB camera): yaw/pitch/roll and distance errors.
4. Face detection recall/precision (IoU >= 0.5, one-to-one) against the hand-labelled boxes of
   dlib ``examples/faces`` (training.xml + testing.xml, 43 faces in 9 photos), false detections on
   ``dogs.jpg``; dlib HOG (upsample 0, 1, 2) and CNN (0, 1).
5. Landmark error (mean over 68 points / outer-eye-corner distance) against manual 68-point
   annotations: 3DDFA's re-annotated AFLW2000 (the 32 images), 300-W and 300-VW samples; dlib's
   landmarks as they are and flip-averaged (``LandmarkDetector(flip_average=True)``).

Head pose by face size (yaw error and detection at 90 and 52 px faces, synthetic and AFLW scaled
down): ``benchmarks/pipeline.py --head-pose``.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import math
import statistics
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / ".." / "shared" / "data"
sys.path.insert(0, str(ROOT))

from gazesel.vision.camera import PinholeCamera  # noqa: E402
from gazesel.vision.detect import CnnFaceDetector, HogFaceDetector, box_iou  # noqa: E402
from gazesel.vision.headpose import (  # noqa: E402
    GAZR_MODEL,
    MEAN_FACE_INDICES,
    MEAN_FACE_MODEL,
    SFM_FACE_INDICES,
    SFM_FACE_MODEL,
    HeadModel,
    HeadPoseEstimator,
    _SFM_FACE_68,
    build_mean_face,
    mean_face_model,
    rotation_from_euler,
    tilt_head_up,
)
from gazesel.vision.landmarks import LandmarkDetector, normalized_mean_error, paper_points  # noqa: E402

YAW_BINS = ((0, 15), (15, 30), (30, 60), (60, 181))
_G = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # head frame <- benchmark head frame


def _imread(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(path)
    return img


def _mae(x: list[float] | np.ndarray) -> float:
    return float(np.mean(np.abs(x))) if len(x) else float("nan")


def _f(x: float, digits: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _table(header: list[str], rows: list[list[object]]) -> str:
    cells = [header] + [[str(c) for c in r] for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(header))]
    return "\n".join("  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r)) for r in cells)


# --------------------------------------------------------------------------------------
# AFLW2000-3D subset


@dataclass
class AflwFace:
    name: str
    image: np.ndarray
    yaw: float  # degrees, label
    pitch: float
    roll: float
    pt3d: np.ndarray  # (3, 68) fitted 3-D landmarks (image pixels, y down)
    pose_para: np.ndarray  # (7,) pitch, yaw, roll (radians), ...
    landmarks: np.ndarray | None = None  # dlib (68, 2), None when not detected
    box: np.ndarray | None = None

    @property
    def labels(self) -> np.ndarray:
        return np.array([self.yaw, self.pitch, self.roll])

    @property
    def usual(self) -> bool:
        """The usual AFLW2000 protocol keeps samples with every |angle| <= 99 deg."""
        return bool(np.max(np.abs(self.labels)) <= 99.0)


def load_aflw(data: Path = DATA, detector=None, landmarker=None) -> list[AflwFace]:
    import scipy.io as sio

    base = data / "aflw2000_subset"
    detector = detector or HogFaceDetector(upsample=1)
    landmarker = landmarker or LandmarkDetector()
    out = []
    with open(base / "pose_labels_deg.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            name = row["image"]
            mat = sio.loadmat(base / "data" / "MAT" / name.replace(".jpg", ".mat"))
            img = _imread(base / "data" / "JPEG" / name)
            face = AflwFace(name, img, float(row["yaw_deg"]), float(row["pitch_deg"]), float(row["roll_deg"]),
                            mat["pt3d_68"].astype(np.float64), mat["Pose_Para"][0].astype(np.float64))
            det = detector.detect(img)
            if len(det):
                # the labelled face is the one nearest the crop centre
                c = det.centers - np.array([img.shape[1] / 2, img.shape[0] / 2])
                i = int(np.argmin(np.hypot(c[:, 0], c[:, 1])))
                face.box = det.xyxy[i]
                face.landmarks = landmarker.locate(img, det[i])[0]
            out.append(face)
    return out


def aligned_shape(face: AflwFace, landmarks: np.ndarray | None) -> np.ndarray:
    """A frontal 3-D shape (68, 3) in the head frame from one AFLW face.

    The image-plane coordinates are dlib's landmarks (so the model matches what dlib marks),
    the depth that of the fitted 3-D landmarks; the whole is rotated to frontal with the
    labelled pose (``Rx(-pitch) Ry(-yaw) Rz(-roll)`` in a frame x right, y up, z toward the
    viewer, the ``Pose_Para`` convention checked on ``pt3d_68``).
    """
    p = face.pt3d.copy()
    if landmarks is not None:
        p[:2] = landmarks.T
    p[1] *= -1.0  # y up
    pitch, yaw, roll = face.pose_para[:3]
    r_view = _rx(-pitch) @ _ry(-yaw) @ _rz(-roll)
    return (_G @ (r_view.T @ p)).T


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def aflw_camera(face: AflwFace, focal_factor: float = 1.0) -> PinholeCamera:
    h, w = face.image.shape[:2]
    f = focal_factor * w
    return PinholeCamera(f, f, (w - 1) / 2, (h - 1) / 2, width=w, height=h)


def pose_angles_deg(pose, model: HeadModel, line_of_sight: bool = False) -> np.ndarray:
    """(yaw, pitch, roll) degrees of an estimate: in the camera frame, or (``line_of_sight``) as seen
    along the ray to the centroid of the model's points, what weak-perspective labels measure."""
    return np.degrees(pose.sight_angles if line_of_sight else pose.camera_angles)


def fit_mean_face(train: list[AflwFace], calibrate: int = 2, focal_factor: float = 1.0,
                  indices=MEAN_FACE_INDICES, line_of_sight: bool = False) -> np.ndarray:
    """Mean face (68, 3) mm from detected training faces, pitch-calibrated on them.

    The mean of the aligned shapes is tilted about the head's left axis so that the median
    pitch error on the training faces with |yaw| <= 60 deg is zero (``calibrate`` rounds): the
    frontal direction of a mean of 3-D landmarks is otherwise a few degrees off the direction the
    labels call frontal.
    """
    faces = [f for f in train if f.landmarks is not None and f.usual]
    mean = build_mean_face(np.array([aligned_shape(f, f.landmarks) for f in faces]))
    return calibrate_tilt(mean, faces, indices, focal_factor, calibrate, line_of_sight)[0]


def calibrate_tilt(mean: np.ndarray, train: list[AflwFace], indices, focal_factor: float = 1.0,
                   rounds: int = 2, line_of_sight: bool = False) -> tuple[np.ndarray, float]:
    """``(mean face turned head-up, angle in degrees)``: the one pitch constant of a mean face.

    ``rounds`` times, the face is turned about the head's left axis by the median pitch error of
    the detected training faces with |yaw| <= 60 deg (f = ``focal_factor`` image widths, SQPnP).
    """
    faces = [f for f in train if f.landmarks is not None and f.usual and abs(f.yaw) <= 60]
    total = 0.0
    for _ in range(rounds):
        model = mean_face_model(mean, indices=indices)
        errors = []
        for f in faces:
            pose = HeadPoseEstimator(aflw_camera(f, focal_factor), model).estimate(f.landmarks)
            if pose:
                errors.append(pose_angles_deg(pose, model, line_of_sight)[1] - f.pitch)
        if not errors:
            break
        step = statistics.median(errors)
        total += step
        mean = tilt_head_up(mean, math.radians(step))
        mean = mean - mean[27]
    return mean, total


def headpose_tables(faces: list[AflwFace]) -> None:
    detected = [f for f in faces if f.landmarks is not None]
    print(f"Head pose on the AFLW2000-3D subset: {len(detected)} of {len(faces)} faces detected "
          f"(dlib HOG, upsample 1; detection rate {len(detected) / len(faces):.0%}); by |yaw| label: "
          + ", ".join(f"{lo}-{hi if hi < 181 else 'up'}: {sum(lo <= abs(f.yaw) < hi for f in detected)}/"
                      f"{sum(lo <= abs(f.yaw) < hi for f in faces)}" for lo, hi in YAW_BINS))

    loo_cache: dict[tuple[str, float, bool], np.ndarray] = {}

    def loo_model(face: AflwFace, focal: float, los: bool = False) -> HeadModel:
        key = (face.name, focal, los)
        if key not in loo_cache:
            loo_cache[key] = fit_mean_face([g for g in faces if g.name != face.name], focal_factor=focal,
                                           line_of_sight=los)
        return mean_face_model(loo_cache[key], name="meanface")

    sfm_cache: dict[tuple[str, float, bool], np.ndarray] = {}

    def sfm_loo_model(face: AflwFace, focal: float, los: bool = False) -> HeadModel:
        key = (face.name, focal, los)
        if key not in sfm_cache:
            sfm_cache[key] = calibrate_tilt(_SFM_FACE_68, [g for g in faces if g.name != face.name],
                                            SFM_FACE_INDICES, focal, line_of_sight=los)[0]
        return mean_face_model(sfm_cache[key], name="sfm68", indices=SFM_FACE_INDICES)

    sfm_untilted = mean_face_model(_SFM_FACE_68, name="sfm68", indices=SFM_FACE_INDICES)
    configs = []
    for focal in (1.0, 2.0, 4.0):
        for solver in ("sqpnp", "iterative"):
            configs.append(("gazr8", focal, solver, False, lambda f, focal, los: GAZR_MODEL))
            configs.append(("meanface (held-out)", focal, solver, False, loo_model))
            configs.append(("sfm68 (held-out tilt)", focal, solver, False, sfm_loo_model))
    configs.append(("sfm68 (no tilt: nothing fitted here)", 1.0, "sqpnp", False, lambda f, focal, los: sfm_untilted))
    # the same, angles as seen along the line of sight (what AFLW's weak-perspective labels measure);
    # the held-out pitch constants are refitted under that convention
    for focal in (1.0, 2.0):
        configs.append(("gazr8", focal, "sqpnp", True, lambda f, focal, los: GAZR_MODEL))
        configs.append(("meanface (held-out)", focal, "sqpnp", True, loo_model))
        configs.append(("sfm68 (held-out tilt)", focal, "sqpnp", True, sfm_loo_model))
        configs.append(("sfm68 (no tilt: nothing fitted here)", focal, "sqpnp", True,
                        lambda f, focal, los: sfm_untilted))
    configs.append(("meanface (held-out)", 1.0, "iterative", True, loo_model))
    # the shipped constants (their pitch constants fitted on all these faces, line of sight)
    configs.append(("meanface (shipped, in-sample)", 1.0, "sqpnp", True, lambda f, focal, los: MEAN_FACE_MODEL))
    configs.append(("sfm68 (shipped, tilt in-sample)", 1.0, "sqpnp", True, lambda f, focal, los: SFM_FACE_MODEL))

    results = {}
    rows = []
    for name, focal, solver, los, model_for in configs:
        errs, yaws, failures = [], [], 0
        for f in detected:
            if not f.usual:
                continue
            model = model_for(f, focal, los)
            pose = HeadPoseEstimator(aflw_camera(f, focal), model, solver=solver).estimate(f.landmarks)
            if not pose:
                failures += 1
                continue
            errs.append(pose_angles_deg(pose, model, los) - f.labels)
            yaws.append(abs(f.yaw))
        e, y = np.abs(np.array(errs)), np.array(yaws)
        results[(name, focal, solver, los)] = (e, y)
        near = y <= 60
        rows.append([name, f"{focal:g}W", solver, "sight" if los else "camera", int(near.sum()),
                     *[_f(v) for v in e[near].mean(axis=0)],
                     _f(float(e[near].mean())), len(y), *[_f(v) for v in e.mean(axis=0)], failures])
    print("\nMean absolute error (deg) on detected faces; f = focal length in image widths; "
          "'all' = every detected face with all |angles| <= 99 deg:")
    print("'angles': camera = in the camera frame (HeadPose.yaw/pitch/roll); sight = as seen along the line "
          "of sight to the face (gazesel.vision.headpose.line_of_sight_rotation)")
    print(_table(["model", "f", "solver", "angles", "n<=60", "yaw", "pitch", "roll", "mean", "n all", "yaw", "pitch",
                  "roll", "failed"], rows))

    print("\nBy |yaw| bin (deg), f = W, SQPnP:")
    rows = []
    for los in (False, True):
        for name in ("gazr8", "meanface (held-out)", "sfm68 (held-out tilt)"):
            e, y = results[(name, 1.0, "sqpnp", los)]
            for lo, hi in YAW_BINS:
                m = (y >= lo) & (y < hi)
                label = f"{lo}-{hi}" if hi < 181 else f">{lo}"
                rows.append([name, "sight" if los else "camera", label, int(m.sum()),
                             *[_f(v) for v in (e[m].mean(axis=0) if m.any() else [math.nan] * 3)]])
    print(_table(["model", "angles", "|yaw|", "n", "yaw", "pitch", "roll"], rows))


def hand_landmark_table(faces: list[AflwFace], data: Path = DATA) -> None:
    """The same faces with the hand-re-annotated landmarks (3DDFA) in place of dlib's: how much of
    the error is the landmark detector's. Diagnostic only (the shipped constants; the pitch constants
    of meanface and sfm68 were fitted on dlib's landmarks of these faces)."""
    rean = data / "3ddfa" / "test.configs" / "AFLW2000-3D-Reannotated.pts68.npy"
    if not rean.is_file():
        return
    arr = np.load(rean).astype(np.float64)
    with open(data / "aflw2000_subset" / "pose_labels_deg.csv", newline="") as fh:
        rows_of = {r["image"]: int(r["row_in_3ddfa_AFLW2000-3D_arrays"]) for r in csv.DictReader(fh)}
    detected = [f for f in faces if f.landmarks is not None and f.usual and abs(f.yaw) <= 60]
    rows = []
    for model in (GAZR_MODEL, MEAN_FACE_MODEL, SFM_FACE_MODEL):
        for source in ("dlib", "hand"):
            errs = []
            for f in detected:
                lm = f.landmarks if source == "dlib" else arr[rows_of[f.name]].T
                pose = HeadPoseEstimator(aflw_camera(f), model, angles="sight").estimate(lm)
                if pose:
                    errs.append([pose.yaw_deg - f.yaw, pose.pitch_deg - f.pitch, pose.roll_deg - f.roll])
            e = np.abs(np.array(errs))
            y15 = np.array([15 <= abs(f.yaw) < 30 for f in detected])
            rows.append([model.name, source, len(e), *[_f(v) for v in e.mean(axis=0)], _f(float(e[y15, 0].mean()))])
    print("\nThe same detected faces (|yaw| <= 60, f = W, SQPnP, line-of-sight angles, shipped constants) with "
          "dlib's landmarks "
          "and with the hand re-annotation (3DDFA) of the same images:")
    print(_table(["model", "landmarks", "n", "yaw", "pitch", "roll", "yaw 15-30"], rows))


# --------------------------------------------------------------------------------------
# theta: exact vs the paper's re-centring


def _ground_angle(forward_r: np.ndarray, to_camera_r: np.ndarray) -> float:
    a = math.atan2(forward_r[1], forward_r[0]) - math.atan2(to_camera_r[1], to_camera_r[0])
    return math.atan2(math.sin(a), math.cos(a))


def theta_tables(faces: list[AflwFace], biwi: dict | None) -> None:
    from gazesel.vision.headpose import OPTICAL_TO_ROBOT

    rng = np.random.default_rng(4)
    cam = PinholeCamera.from_fov(640, 480, math.radians(60.0))
    model = MEAN_FACE_MODEL
    full = np.zeros((68, 3))
    full[list(MEAN_FACE_INDICES)] = model.points
    est = {m: HeadPoseEstimator(cam, model, theta=m) for m in ("exact", "paper")}
    err: dict[str, list[float]] = {"exact": [], "paper": []}
    off_axis = []
    n = 0
    while n < 400:
        dist = rng.uniform(1.0, 3.0)
        u, v = rng.uniform(60, 580), rng.uniform(60, 420)
        ray = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
        t = ray / np.linalg.norm(ray) * dist
        yaw, pitch, roll = rng.uniform(-60, 60), rng.uniform(-20, 20), rng.uniform(-10, 10)
        rot = rotation_from_euler(*np.radians([yaw, pitch, roll]))
        pts = (model.points / 1000.0) @ rot.T + t
        px = cam.project(pts) + rng.normal(0.0, 1.0, (len(model), 2))
        lm = np.zeros((68, 2))
        lm[list(MEAN_FACE_INDICES)] = px
        truth = _ground_angle(OPTICAL_TO_ROBOT @ rot[:, 0], OPTICAL_TO_ROBOT @ -t)
        poses = {m: e.estimate(lm) for m, e in est.items()}
        if not all(poses.values()):
            continue
        for m, p in poses.items():
            err[m].append(math.degrees(abs(math.atan2(math.sin(p.theta - truth), math.cos(p.theta - truth)))))
        off_axis.append(math.degrees(math.acos(ray[2] / np.linalg.norm(ray))))
        n += 1
    off = np.array(off_axis)
    rows = []
    for m in ("exact", "paper"):
        e = np.array(err[m])
        rows.append([f"synthetic ({m})", len(e), _f(float(e.mean())), _f(float(np.median(e))),
                     _f(float(e[off < 10].mean())), _f(float(e[off >= 20].mean()))])
    print("\ntheta error (deg), synthetic: the meanface model seen by a 640x480 60-deg camera at 1-3 m anywhere "
          "in view, |yaw| <= 60, |pitch| <= 20, |roll| <= 10, 1 px landmark noise (400 faces):")
    print(_table(["theta method", "n", "MAE", "median", "off-axis<10", "off-axis>=20"], rows))

    # AFLW (weak-perspective labels: the label's view direction is the optical axis)
    rows = []
    for m in ("exact", "paper"):
        e = []
        for f in faces:
            if f.landmarks is None or not f.usual or abs(f.yaw) > 60:
                continue
            rot = rotation_from_euler(*np.radians([f.yaw, f.pitch, f.roll]))
            truth = _ground_angle(OPTICAL_TO_ROBOT @ rot[:, 0], OPTICAL_TO_ROBOT @ np.array([0.0, 0.0, -1.0]))
            p = HeadPoseEstimator(aflw_camera(f), model, theta=m).estimate(f.landmarks)
            if p:
                e.append(math.degrees(abs(math.atan2(math.sin(p.theta - truth), math.cos(p.theta - truth)))))
        rows.append([f"AFLW |yaw|<=60 ({m})", len(e), _f(_mae(e))])
    if biwi is not None:
        for m in ("exact", "paper"):
            p = HeadPoseEstimator(biwi["camera"], model, theta=m).estimate(biwi["landmarks"])
            rows.append([f"BIWI frame ({m})", 1, _f(math.degrees(abs(p.theta - biwi["theta"]))) if p else "failed"])
    print(_table(["theta method (real)", "n", "MAE"], rows))


# --------------------------------------------------------------------------------------
# BIWI


def load_biwi(data: Path, detector, landmarker) -> dict | None:
    base = data / "biwi_sample" / "kinect_head_pose_db" / "hpdb" / "01"
    if not base.is_dir():
        return None
    nums = [[float(x) for x in line.split()] for line in (base / "frame_00003_pose.txt").read_text().splitlines()
            if line.strip()]
    r_head, t_head = np.array(nums[:3]), np.array(nums[3]) / 1000.0
    cal = [[float(x) for x in line.split()] for line in (base / "rgb.cal").read_text().splitlines() if line.strip()]
    k = np.array(cal[:3])
    dist = np.array(cal[3])
    r_ext, t_ext = np.array(cal[4:7]), np.array(cal[7]) / 1000.0
    size = cal[8]
    camera = PinholeCamera.from_matrix(k, dist, int(size[0]), int(size[1]))
    # head pose in the RGB camera frame (extrinsics: RGB relative to depth)
    r_rgb, t_rgb = r_ext @ r_head, r_ext @ t_head + t_ext
    # labels by the usual Hopenet/6DRepNet conversion of the depth-frame matrix (SOURCES.md)
    rt = r_head.T
    pitch = math.degrees(math.atan2(rt[2, 1], rt[2, 2]))
    yaw = -math.degrees(math.atan2(-rt[2, 0], math.hypot(rt[2, 1], rt[2, 2])))
    roll = -math.degrees(math.atan2(rt[1, 0], rt[0, 0]))
    from gazesel.vision.headpose import OPTICAL_TO_ROBOT

    forward = -r_rgb[:, 2]  # BIWI's head z axis points back, out of the head (frontal R = I)
    theta = _ground_angle(OPTICAL_TO_ROBOT @ forward, OPTICAL_TO_ROBOT @ -t_rgb)
    img = _imread(base / "frame_00003_rgb.png")
    det = detector.detect(img)
    if not len(det):
        return {"camera": camera, "landmarks": None}
    lm = landmarker.locate(img, det[int(np.argmax(det.widths))])[0]
    return {"camera": camera, "landmarks": lm, "yaw": yaw, "pitch": pitch, "roll": roll,
            "head_centre": t_rgb, "theta": theta}


def biwi_table(biwi: dict | None) -> None:
    if biwi is None or biwi["landmarks"] is None:
        print("\nBIWI frame: not available" + ("" if biwi is None else " (no face detected)"))
        return
    rows = []
    for model in (GAZR_MODEL, MEAN_FACE_MODEL, SFM_FACE_MODEL):
        for solver in ("sqpnp", "iterative"):
            # BIWI's labels are the rotation in the (calibrated) camera frame
            p = HeadPoseEstimator(biwi["camera"], model, solver=solver, angles="camera").estimate(biwi["landmarks"])
            if not p:
                rows.append([model.name, solver, "failed", "", "", "", ""])
                continue
            rows.append([model.name, solver, _f(p.yaw_deg - biwi["yaw"]), _f(p.pitch_deg - biwi["pitch"]),
                         _f(p.roll_deg - biwi["roll"]), _f(p.translation[2], 3),
                         _f(float(np.linalg.norm(p.translation - biwi["head_centre"])), 3)])
    print(f"\nBIWI frame_00003 (calibrated RGB camera; labels yaw {biwi['yaw']:.2f}, pitch {biwi['pitch']:.2f}, "
          f"roll {biwi['roll']:.2f} deg; head centre at depth {biwi['head_centre'][2]:.3f} m): signed errors (deg), "
          "estimated sellion depth and its distance to the labelled head centre (m; where BIWI's head centre "
          "lies on its head template is not documented: a scale check only):")
    print(_table(["model", "solver", "yaw", "pitch", "roll", "z (m)", "|sellion - centre|"], rows))


# --------------------------------------------------------------------------------------
# detection


def _imglab_boxes(xml: Path) -> dict[str, np.ndarray]:
    out = {}
    for img in ET.parse(xml).getroot().iter("image"):
        boxes = [[float(b.get("left")), float(b.get("top")), float(b.get("left")) + float(b.get("width")),
                  float(b.get("top")) + float(b.get("height"))] for b in img.iter("box")]
        out[img.get("file")] = np.array(boxes).reshape(-1, 4)
    return out


def match_boxes(pred: np.ndarray, truth: np.ndarray, iou: float = 0.5) -> int:
    """True positives of a one-to-one matching (greedy by IoU) at the IoU threshold."""
    if len(pred) == 0 or len(truth) == 0:
        return 0
    m = box_iou(pred, truth)
    tp = 0
    while m.size and m.max() >= iou:
        i, j = np.unravel_index(int(np.argmax(m)), m.shape)
        tp += 1
        m[i, :] = -1
        m[:, j] = -1
    return tp


def detection_table(data: Path, cnn: bool = True) -> None:
    base = data / "dlib" / "examples" / "faces"
    truth = {**_imglab_boxes(base / "training.xml"), **_imglab_boxes(base / "testing.xml")}
    images = {name: _imread(base / name) for name in truth}
    dogs = _imread(base / "dogs.jpg")
    detectors = [(f"dlib HOG upsample {u}", HogFaceDetector(u).detect) for u in (0, 1, 2)]
    if cnn:
        detectors += [(f"dlib CNN upsample {u}", CnnFaceDetector(u).detect) for u in (0, 1)]
    n_true = sum(len(b) for b in truth.values())
    rows = []
    for name, fn in detectors:
        tp = fp = 0
        tp3 = 0
        times = []
        for file, img in images.items():
            t0 = time.perf_counter()
            out = fn(img)
            times.append(time.perf_counter() - t0)
            boxes = out.xyxy if hasattr(out, "xyxy") else out
            k = match_boxes(boxes, truth[file])
            tp += k
            fp += len(boxes) - k
            tp3 += match_boxes(boxes, truth[file], 0.3)
        out = fn(dogs)
        fp_dogs = len(out.xyxy if hasattr(out, "xyxy") else out)
        rows.append([name, f"{tp}/{n_true}", _f(tp / n_true, 3), _f(tp / max(tp + fp, 1), 3), _f(tp3 / n_true, 3),
                     fp_dogs, _f(statistics.median(times) * 1000, 0)])
    print(f"\nFace detection against the hand-labelled boxes of dlib examples/faces ({len(images)} photos, "
          f"{n_true} faces, 500x~350 px), one-to-one at IoU >= 0.5 (and recall at 0.3):")
    print(_table(["detector", "found", "recall", "precision", "recall@0.3", "dogs.jpg FP", "wall ms/image"], rows))


# --------------------------------------------------------------------------------------
# landmarks


def _read_pts(path: Path) -> np.ndarray:
    lines = path.read_text().split("{")[1].split("}")[0].split()
    return np.array([float(x) for x in lines]).reshape(-1, 2)


def landmark_sets(data: Path, faces: list[AflwFace]) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """{set name: [(image, truth (68, 2)), ...]} of the manual 68-point annotations."""
    import json

    sets: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    rean = data / "3ddfa" / "test.configs" / "AFLW2000-3D-Reannotated.pts68.npy"
    if rean.is_file():
        arr = np.load(rean)
        rows = {}
        with open(data / "aflw2000_subset" / "pose_labels_deg.csv", newline="") as fh:
            for row in csv.DictReader(fh):
                rows[row["image"]] = int(row["row_in_3ddfa_AFLW2000-3D_arrays"])
        sets["AFLW2000 re-annotated (3DDFA)"] = [(f.image, arr[rows[f.name]].T.astype(np.float64)) for f in faces]
    w300 = data / "mmpose_face" / "tests" / "data" / "300w"
    if w300.is_dir():
        js = json.loads((w300 / "test_300w.json").read_text())
        files = {im["id"]: im["file_name"] for im in js["images"]}
        sets["300-W"] = [(_imread(w300 / files[a["image_id"]]), np.array(a["keypoints"], float).reshape(68, 3)[:, :2])
                         for a in js["annotations"]]
    vw = data / "mmpose_face" / "tests" / "data" / "300vw"
    if vw.is_dir():
        sets["300-VW"] = [(_imread(p), _read_pts(p.parent.parent / "annot" / (p.stem + ".pts")))
                          for p in sorted(vw.glob("*/imgs/*.jpg"))]
    return sets


def landmark_table(data: Path, faces: list[AflwFace], detector, landmarkers: dict[str, LandmarkDetector]) -> None:
    """NME of each landmark variant (``{label: LandmarkDetector}``) on every manual 68-point set."""
    rows = []
    for name, items in landmark_sets(data, faces).items():
        found = []
        missed = 0
        for img, truth in items:
            det = detector.detect(img)
            tb = np.array([*truth.min(axis=0), *truth.max(axis=0)])
            if len(det):
                iou = box_iou(det.xyxy, tb[None])[:, 0]
                i = int(np.argmax(iou))
            if not len(det) or iou[i] < 0.2:
                missed += 1
                continue
            found.append((img, det[i], truth))
        for label, landmarker in landmarkers.items():
            nme, nme8, spread = [], [], []
            for img, box, truth in found:
                lm, sp = landmarker.locate_with_spread(img, box)
                lm = lm[0]
                spread.append(float(sp[0]))
                nme.append(float(normalized_mean_error(lm, truth)))
                iod = float(np.linalg.norm(truth[45] - truth[36]))
                nme8.append(float(np.linalg.norm(paper_points(lm) - paper_points(truth), axis=-1).mean() / iod))
            corr = float(np.corrcoef(spread, nme)[0, 1]) if len(nme) > 2 else math.nan
            rows.append([name, label, len(items), len(nme), missed, _f(100 * _mae(nme)),
                         _f(100 * float(np.median(nme)) if nme else math.nan), _f(100 * _mae(nme8)),
                         _f(100 * _mae(spread)), _f(corr)])
    print("\nLandmarks: dlib 68-point predictor on dlib HOG (upsample 1) boxes, error = mean point distance / "
          "outer-eye-corner distance (%), on manual annotations; faces dlib does not find are counted apart; "
          "'flip' = LandmarkDetector(flip_average=True); 'spread' = LandmarkDetector.locate_with_spread, the "
          "plain and mirrored passes' mean distance / eye-corner distance (%), and its correlation with the NME:")
    print(_table(["set", "landmarks", "faces", "located", "not detected", "NME 68 (%)", "median (%)",
                  "NME paper 8 (%)", "spread (%)", "corr(spread, NME)"], rows))


def flip_table(data: Path, faces: list[AflwFace], biwi: dict | None, detector) -> None:
    """Head pose with dlib's landmarks as they are and flip-averaged (``LandmarkDetector(flip_average=True)``),
    on the same detected faces: held-out meanface / sfm68 (their pitch constants refitted leave-one-out on the
    landmarks of the row), gazr8; f = W, SQPnP, line of sight; per-face paired differences of |yaw error|."""
    flipped = LandmarkDetector(flip_average=True)
    variants = {"plain": faces, "flip": []}
    for f in faces:
        g = AflwFace(f.name, f.image, f.yaw, f.pitch, f.roll, f.pt3d, f.pose_para, box=f.box)
        if f.box is not None:
            g.landmarks = flipped.locate(f.image, f.box)[0]
        variants["flip"].append(g)
    errs: dict[tuple[str, str], np.ndarray] = {}
    for label, fs in variants.items():
        for model_name in ("gazr8", "meanface (held-out)", "sfm68 (held-out tilt)"):
            e = []
            for f in fs:
                if f.landmarks is None or not f.usual or abs(f.yaw) > 60:
                    continue
                train = [g for g in fs if g.name != f.name]
                if model_name == "gazr8":
                    model = GAZR_MODEL
                elif model_name.startswith("meanface"):
                    model = mean_face_model(fit_mean_face(train, line_of_sight=True), name="meanface")
                else:
                    model = mean_face_model(calibrate_tilt(_SFM_FACE_68, train, SFM_FACE_INDICES,
                                                           line_of_sight=True)[0],
                                            name="sfm68", indices=SFM_FACE_INDICES)
                pose = HeadPoseEstimator(aflw_camera(f), model).estimate(f.landmarks)
                e.append(pose_angles_deg(pose, model, True) - f.labels if pose else [math.nan] * 3)
            errs[(label, model_name)] = np.abs(np.array(e))
    yaw_bin = np.array([15 <= abs(f.yaw) < 30 for f in faces if f.landmarks is not None and f.usual
                        and abs(f.yaw) <= 60])
    rows = []
    for model_name in ("gazr8", "meanface (held-out)", "sfm68 (held-out tilt)"):
        for label in ("plain", "flip"):
            e = errs[(label, model_name)]
            d = e[:, 0] - errs[("plain", model_name)][:, 0]
            se = float(np.std(d, ddof=1) / math.sqrt(len(d))) if label == "flip" else math.nan
            rows.append([model_name, label, len(e), *[_f(v) for v in np.nanmean(e, axis=0)],
                         _f(float(np.nanmean(e[~yaw_bin, 0]))), _f(float(np.nanmean(e[yaw_bin, 0]))),
                         "-" if label == "plain" else f"{np.nanmean(d):+.2f} +- {se:.2f}"])
    print("\nLandmark flip averaging and head pose (AFLW |yaw| <= 60, f = W, SQPnP, line of sight; 'd yaw' = mean "
          "per-face change of |yaw error| against plain, +- its standard error):")
    print(_table(["model", "landmarks", "n", "yaw", "pitch", "roll", "yaw, other", "yaw, 15-30", "d yaw"], rows))
    if biwi is None or biwi["landmarks"] is None:
        return
    base = data / "biwi_sample" / "kinect_head_pose_db" / "hpdb" / "01"
    img = _imread(base / "frame_00003_rgb.png")
    det = detector.detect(img)
    lm_flip = flipped.locate(img, det[int(np.argmax(det.widths))])[0]
    rows = []
    for model in (GAZR_MODEL, MEAN_FACE_MODEL, SFM_FACE_MODEL):
        for label, lm in (("plain", biwi["landmarks"]), ("flip", lm_flip)):
            p = HeadPoseEstimator(biwi["camera"], model, angles="camera").estimate(lm)
            rows.append([model.name, label, *(["failed"] * 3 if not p else
                                              [_f(p.yaw_deg - biwi["yaw"]), _f(p.pitch_deg - biwi["pitch"]),
                                               _f(p.roll_deg - biwi["roll"])])])
    print("BIWI frame_00003, signed errors (deg, camera frame, SQPnP, shipped constants):")
    print(_table(["model", "landmarks", "yaw", "pitch", "roll"], rows))


# --------------------------------------------------------------------------------------


def write_model(faces: list[AflwFace]) -> None:
    # the shipped constants are calibrated with the library's default angles (line of sight)
    mean = fit_mean_face(faces, line_of_sight=True)
    print("_MEAN_FACE_68 = np.array([")
    for i, (x, y, z) in enumerate(mean):
        print(f"    ({x:.1f}, {y:.1f}, {z:.1f}),  # {i}")
    print("])")
    _, tilt = calibrate_tilt(_SFM_FACE_68, faces, SFM_FACE_INDICES, line_of_sight=True)
    print(f"SFM_PITCH_TILT_DEG = {tilt:.1f}  # the shape itself: benchmarks/fit_meanface.py")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-identity", action="store_true", help="skip the identity tables")
    ap.add_argument("--no-cnn", action="store_true", help="skip dlib's CNN detector (slow on a CPU)")
    ap.add_argument("--write-model", action="store_true",
                    help="print the fitted mean-face constants and the sfm68 pitch constant, and stop")
    ap.add_argument("--head-pose-only", action="store_true", help="only the head-pose tables (AFLW, BIWI, theta)")
    ap.add_argument("--flip-table", action="store_true",
                    help="also head pose with flip-averaged landmarks (LandmarkDetector(flip_average=True)) beside "
                         "plain ones, held-out (about 1 min more)")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"vision accuracy: no data at {DATA} (skipped)")
        return 0
    t0 = time.perf_counter()
    detector, landmarker = HogFaceDetector(upsample=1), LandmarkDetector()
    faces = load_aflw(DATA, detector, landmarker)
    if args.write_model:
        write_model(faces)
        return 0
    biwi = load_biwi(DATA, detector, landmarker)
    headpose_tables(faces)
    hand_landmark_table(faces)
    theta_tables(faces, biwi)
    biwi_table(biwi)
    if args.flip_table:
        flip_table(DATA, faces, biwi, detector)
    if args.head_pose_only:
        return 0
    detection_table(DATA, cnn=not args.no_cnn)
    landmark_table(DATA, faces, detector, {"plain": landmarker, "flip": LandmarkDetector(flip_average=True)})
    print(f"\n(vision tables took {time.perf_counter() - t0:.0f} s)")
    ident = ROOT / "benchmarks" / "accuracy_identity.py"
    if not args.no_identity and ident.is_file():
        spec = importlib.util.spec_from_file_location("accuracy_identity", ident)
        mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
        spec.loader.exec_module(mod)  # type: ignore[union-attr]
        if hasattr(mod, "main"):
            print()
            mod.main([])
    return 0


if __name__ == "__main__":
    sys.exit(main())
