"""Facial landmarks: dlib's 68 points (iBUG 300-W order) and the paper's 8 of them.

The 8 points of paper section III-B and the attention-tracker / gazr head model, in the
order of :data:`PAPER_POINTS`: sellion 27, right eye 36 and left eye 45 (outer corners),
right "ear" 0 and left "ear" 16 (the jaw ends), menton 8, nose tip 30 and stomion (the
mean of the inner-lip points 62 and 66). "Right" is the person's right, which is the
image's left in a frontal view. Landmarks are pixels ``(x, y)``, x right, y down.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import as_real_array, check_finite
from .detect import Detections, check_image

__all__ = [
    "LandmarkDetector",
    "PAPER_POINTS",
    "PAPER_POINT_INDICES",
    "paper_points",
    "check_landmarks68",
    "interocular_distance",
    "normalized_mean_error",
    "MIRROR_68",
    "BOX_SHAPE_68",
    "box_from_landmarks",
]

PAPER_POINTS = ("sellion", "right_eye", "left_eye", "right_ear", "left_ear", "menton", "nose", "stomion")
"""Names of the paper's 8 points, in the order :func:`paper_points` returns them."""

PAPER_POINT_INDICES = {
    "sellion": (27,),
    "right_eye": (36,),
    "left_eye": (45,),
    "right_ear": (0,),
    "left_ear": (16,),
    "menton": (8,),
    "nose": (30,),
    "stomion": (62, 66),
}
"""Each paper point as the 68-point indices it averages."""


MIRROR_68 = tuple(
    list(range(16, -1, -1))  # jaw
    + list(range(26, 16, -1))  # brows
    + [27, 28, 29, 30]  # nose bridge
    + [35, 34, 33, 32, 31]  # nostrils
    + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]  # eyes
    + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55]  # outer lips
    + [64, 63, 62, 61, 60, 67, 66, 65]  # inner lips
)
"""``MIRROR_68[i]`` is the point that ``i`` becomes in a left-right mirrored face."""


BOX_SHAPE_68 = np.array([
    (-0.4778, -0.2045), (-0.4778, -0.0733), (-0.4667, +0.0497), (-0.4545, +0.1818),
    (-0.4079, +0.3068), (-0.3226, +0.4091), (-0.2333, +0.5000), (-0.1267, +0.5682),
    (+0.0000, +0.5909), (+0.1222, +0.5698), (+0.2333, +0.5000), (+0.3333, +0.4111),
    (+0.4000, +0.3068), (+0.4447, +0.1897), (+0.4722, +0.0604), (+0.4778, -0.0714),
    (+0.4778, -0.2045), (-0.4000, -0.3080), (-0.3409, -0.3667), (-0.2556, -0.3901),
    (-0.1698, -0.3864), (-0.0909, -0.3544), (+0.0714, -0.3528), (+0.1591, -0.3750),
    (+0.2473, -0.3864), (+0.3333, -0.3611), (+0.3889, -0.3039), (+0.0000, -0.2500),
    (-0.0027, -0.1705), (+0.0000, -0.0899), (+0.0000, +0.0000), (-0.1000, +0.0500),
    (-0.0556, +0.0682), (-0.0055, +0.0849), (+0.0455, +0.0682), (+0.0909, +0.0580),
    (-0.2955, -0.2363), (-0.2500, -0.2725), (-0.1889, -0.2667), (-0.1364, -0.2273),
    (-0.1923, -0.2222), (-0.2500, -0.2222), (+0.1264, -0.2222), (+0.1813, -0.2611),
    (+0.2444, -0.2582), (+0.2955, -0.2263), (+0.2473, -0.2045), (+0.1818, -0.2056),
    (-0.2000, +0.2273), (-0.1265, +0.2033), (-0.0556, +0.1818), (+0.0000, +0.1944),
    (+0.0472, +0.1833), (+0.1264, +0.2045), (+0.2045, +0.2273), (+0.1264, +0.3056),
    (+0.0472, +0.3389), (+0.0000, +0.3409), (-0.0660, +0.3353), (-0.1333, +0.3000),
    (-0.1667, +0.2363), (-0.0556, +0.2273), (+0.0000, +0.2278), (+0.0469, +0.2273),
    (+0.1703, +0.2333), (+0.0467, +0.2727), (-0.0027, +0.2778), (-0.0604, +0.2727)
])
"""Where dlib's 68 points sit in the box of dlib's HOG detector: ``(68, 2)``, relative to the
box centre, in units of the box width (the median over 414 HOG detections with their
landmarks, on the synthetic sequences of benchmarks/pipeline.py and the real videos it scores;
the boxes are square)."""


def box_from_landmarks(landmarks68: Any) -> NDArray[np.float64]:
    """The detector-style box ``(..., 4)`` ``xyxy`` of faces whose 68 landmarks are ``(..., 68, 2)``.

    A least-squares fit of :data:`BOX_SHAPE_68` (centre and scale, no rotation) to the points:
    the box dlib's HOG detector would most likely have given for that face (median IoU 0.89
    with the detector's own box on the 414 detections :data:`BOX_SHAPE_68` comes from). Used to
    follow a face between detections: landmarks fitted in the predicted box give the new box.
    """
    lm = check_landmarks68(landmarks68)
    shape = BOX_SHAPE_68 - BOX_SHAPE_68.mean(axis=0)
    mean = lm.mean(axis=-2, keepdims=True)
    scale = ((lm - mean) * shape).sum(axis=(-2, -1)) / float((shape * shape).sum())
    centre = mean[..., 0, :] - scale[..., None] * BOX_SHAPE_68.mean(axis=0)
    half = np.abs(scale)[..., None] / 2.0
    return np.concatenate([centre - half, centre + half], axis=-1)


def check_landmarks68(landmarks: Any, name: str = "landmarks68") -> NDArray[np.float64]:
    """``(..., 68, 2)`` finite pixels, as a new float64 array."""
    arr = check_finite(as_real_array(landmarks, name), name)
    if arr.ndim < 2 or arr.shape[-2:] != (68, 2):
        raise ValueError(f"{name}: expected shape (..., 68, 2), got {arr.shape}")
    return arr


def paper_points(landmarks68: Any) -> NDArray[np.float64]:
    """The paper's 8 points ``(..., 8, 2)`` from dlib's 68 ``(..., 68, 2)``, in :data:`PAPER_POINTS` order."""
    lm = check_landmarks68(landmarks68)
    return np.stack([lm[..., list(PAPER_POINT_INDICES[n]), :].mean(axis=-2) for n in PAPER_POINTS], axis=-2)


def interocular_distance(landmarks68: Any) -> NDArray[np.float64]:
    """Distance between the outer eye corners 36 and 45 (the 300-W normaliser), ``(...)``."""
    lm = check_landmarks68(landmarks68)
    return np.linalg.norm(lm[..., 45, :] - lm[..., 36, :], axis=-1)


def normalized_mean_error(predicted: Any, truth: Any) -> NDArray[np.float64]:
    """Mean point-to-point error over the 68 points divided by the true inter-ocular distance.

    Both ``(..., 68, 2)``; returns ``(...)``. This is the 300-W "NME (inter-ocular)".
    """
    p = check_landmarks68(predicted, "predicted")
    t = check_landmarks68(truth, "truth")
    if p.shape != t.shape:
        raise ValueError(f"predicted, truth: expected the same shape, got {p.shape} and {t.shape}")
    return np.linalg.norm(p - t, axis=-1).mean(axis=-1) / interocular_distance(t)


def _boxes(detections_or_boxes: Any) -> NDArray[np.float64]:
    if isinstance(detections_or_boxes, Detections):
        return detections_or_boxes.xyxy
    arr = check_finite(as_real_array(detections_or_boxes, "detections_or_boxes"), "detections_or_boxes")
    if arr.ndim == 1 and arr.shape == (4,):
        arr = arr[None, :]
    if arr.ndim == 2 and arr.shape[0] == 0:
        arr = arr.reshape(0, 4)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"detections_or_boxes: expected Detections or boxes of shape (_, 4), got {arr.shape}")
    if np.any(arr[:, 2] <= arr[:, 0]) or np.any(arr[:, 3] <= arr[:, 1]):
        raise ValueError("detections_or_boxes: expected boxes with x0 < x1 and y0 < y1")
    return arr


class LandmarkDetector:
    """dlib's 68-point shape predictor (Kazemi and Sullivan, the paper's [10]).

    The model (``shape_predictor_68_face_landmarks.dat`` of ``face-recognition-models``)
    loads when the object is built, into one of two backends that give the same points:

    - ``"native"``: gazesel's compiled predictor (``gazesel.vision._shape``), which reads
      dlib's model file itself and runs dlib's algorithm with dlib's arithmetic, 3-5x faster
      than dlib's own (it fetches the regression trees' leaves from memory in parallel instead
      of one after the other) and without holding the GIL; tests/test_vision_shape.py checks
      its points against dlib's;
    - ``"dlib"``: ``dlib.shape_predictor`` itself.

    ``backend=None`` (the default) takes the native one when the extension is built, dlib's
    otherwise; ``"native"`` raises ImportError when it is not built. :attr:`backend` says which
    one runs. The native backend never loads dlib's predictor.

    ``flip_average``: also run the predictor on the left-right mirrored image (mirrored box),
    map that result back (``x -> W - 1 - x`` and :data:`MIRROR_68`) and return the mean of the
    two. dlib's regression trees are not mirror-symmetric, so their errors on a face and on
    its mirror image are partly independent and partly cancel (test-time augmentation). It
    costs one more predictor call per face and one mirrored copy of the image per call of
    :meth:`locate`. Off by default; docs/accuracy.md "Face detection and landmarks" gives its
    effect on landmark error and head pose.
    """

    def __init__(self, *, flip_average: bool = False, backend: str | None = None) -> None:
        from ._models import model_path

        if not isinstance(flip_average, (bool, np.bool_)):
            raise TypeError(f"flip_average: expected a bool, got {type(flip_average).__name__}")
        if backend not in (None, "native", "dlib"):
            raise ValueError(f"backend: expected None, 'native' or 'dlib', got {backend!r}")
        self.flip_average = bool(flip_average)
        self._requested = backend
        native = _native_module() if backend != "dlib" else None
        if backend == "native" and native is None:
            raise ImportError("backend='native': gazesel's compiled shape predictor (gazesel.vision._shape) is not "
                              "built; reinstall gazesel with a C++ compiler, or use backend='dlib'")
        path = str(model_path("shape_predictor_68"))
        self._native: Any = None
        self._predictor: Any = None
        if native is not None:
            self._native = native.ShapePredictor(path)
            self.backend = "native"
        else:
            from ._models import import_dlib

            self._dlib = import_dlib()
            self._predictor = self._dlib.shape_predictor(path)
            self.backend = "dlib"

    def _predict(self, rgb: NDArray[np.uint8], rects: NDArray[np.int64]) -> NDArray[np.float64]:
        """The 68 points ``(n, 68, 2)`` of each inclusive pixel rectangle ``left, top, right, bottom``
        (a row of ``rects``) in the RGB image."""
        if self._native is not None:
            out: NDArray[np.float64] = self._native.predict(np.ascontiguousarray(rgb), rects)
            return out
        pts = np.zeros((rects.shape[0], 68, 2))
        for i, (left, top, right, bottom) in enumerate(rects.tolist()):
            shape = self._predictor(rgb, self._dlib.rectangle(left, top, right, bottom))
            pts[i] = [(p.x, p.y) for p in shape.parts()]
        return pts

    def locate(self, image: Any, detections_or_boxes: Any) -> NDArray[np.float64]:
        """The 68 landmarks ``(n, 68, 2)`` (pixels) of each face box in ``image`` (BGR)."""
        return self._locate(image, detections_or_boxes, self.flip_average)[0]

    def locate_rgb(self, rgb: Any, detections_or_boxes: Any) -> NDArray[np.float64]:
        """:meth:`locate` on an image already converted to RGB (one conversion per frame, shared by
        every stage); the same result as ``locate(BGR of rgb, boxes)``."""
        return self._locate(rgb, detections_or_boxes, self.flip_average, is_rgb=True)[0]

    def locate_with_spread(
        self, image: Any, detections_or_boxes: Any
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(landmarks (n, 68, 2), spread (n,))``: :meth:`locate`'s landmarks and how far apart the
        plain and the mirrored pass are.

        ``spread`` is the mean distance over the 68 points between the predictor's result on the
        face and on its mirror image (mapped back), divided by the outer-eye-corner distance of
        the returned landmarks: a unitless per-face self-consistency score that needs no ground
        truth. Where dlib goes wrong the two passes usually disagree: on the 27 detected AFLW2000
        faces its correlation with the true NME is 0.94 (docs/accuracy.md). It always costs the
        second predictor call, whatever ``flip_average`` is.
        """
        return self._locate(image, detections_or_boxes, True, spread=True)

    def _locate(self, image: Any, detections_or_boxes: Any, mirror: bool, spread: bool = False,
                is_rgb: bool = False) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        img = check_image(image)
        boxes = _boxes(detections_or_boxes)
        h, w = img.shape[:2]
        for i, (x0, y0, x1, y1) in enumerate(boxes):
            if x1 <= 0 or y1 <= 0 or x0 >= w or y0 >= h:  # dlib would return made-up points
                raise ValueError(f"detections_or_boxes: box {i} = {boxes[i].tolist()} lies outside the "
                                 f"{w} x {h} image: no pixels to locate landmarks in")
            if max(abs(x0), abs(y0), abs(x1), abs(y1)) >= 2.0**31:
                raise ValueError(f"detections_or_boxes: box {i} = {boxes[i].tolist()} reaches beyond +-2^31 pixels")
        out = np.zeros((boxes.shape[0], 68, 2))
        apart = np.zeros(boxes.shape[0])
        if boxes.shape[0] == 0:
            return out, apart
        import cv2

        # (cvtColor = img[:, :, ::-1], 20x faster)
        rgb: NDArray[np.uint8] = (
            img if is_rgb
            else np.asarray(cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2RGB), dtype=np.uint8)
        )
        mirrored = np.asarray(cv2.flip(rgb, 1), dtype=np.uint8) if mirror else None  # = rgb[:, ::-1]
        last = img.shape[1] - 1
        rects = np.empty((boxes.shape[0], 4), np.int64)  # dlib's inclusive rectangles
        rects[:, :2] = np.round(boxes[:, :2])
        rects[:, 2:] = np.round(boxes[:, 2:]) - 1
        thin = np.flatnonzero((rects[:, 2] < rects[:, 0]) | (rects[:, 3] < rects[:, 1]))
        if thin.size:
            raise ValueError(f"detections_or_boxes: box {thin[0]} = {boxes[thin[0]].tolist()} is less than one "
                             "pixel wide or high once rounded to whole pixels: no rectangle to locate landmarks in")
        out = self._predict(rgb, rects)
        if mirrored is not None:
            mrects = np.stack([last - rects[:, 2], rects[:, 1], last - rects[:, 0], rects[:, 3]], axis=1)
            back = self._predict(mirrored, mrects)
            back[..., 0] = last - back[..., 0]
            back = back[:, list(MIRROR_68)]
            if spread:
                apart = np.linalg.norm(out - back, axis=-1).mean(axis=-1)
            if self.flip_average:
                out = 0.5 * (out + back)
        if spread:
            apart /= np.maximum(interocular_distance(out), 1e-9)
        return out, apart

    __call__ = locate

    def __repr__(self) -> str:
        args = ["flip_average=True"] if self.flip_average else []
        if self._requested is not None:
            args.append(f"backend={self._requested!r}")
        return f"LandmarkDetector({', '.join(args)})"


def _native_module() -> Any:
    """gazesel's compiled shape predictor module, or None when it is not built."""
    try:
        from . import _shape  # a compiled extension (typed Any through the package's __getattr__)
    except ImportError:
        return None
    return _shape
