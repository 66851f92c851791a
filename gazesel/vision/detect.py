"""Face detection: a small :class:`FaceDetector` interface returning :class:`Detections`.

Backends (models load when the object is built, never at import):

* :class:`HogFaceDetector` -- dlib's HOG + linear SVM frontal face detector (the default,
  the paper's choice: tens of ms on a 640x480 frame);
* :class:`CnnFaceDetector` -- dlib's CNN (MMOD) detector, slower on a CPU, better on small
  and turned faces.

Images are OpenCV's ``(H, W, 3) uint8 BGR``. ``detect(image, roi=None)`` looks only inside
``roi = (x0, y0, x1, y1)`` (pixels, half-open) when given, e.g. twice the face size around a
tracked face as in paper section III-A, and returns boxes in full-image coordinates.
"""

from __future__ import annotations

import abc
import copy
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import as_real_array, check_finite, check_int, check_number, check_real

__all__ = [
    "Detections",
    "FaceDetector",
    "HogFaceDetector",
    "CnnFaceDetector",
    "check_image",
    "check_roi",
]


def check_image(image: Any, name: str = "image") -> NDArray[np.uint8]:
    """Validate an OpenCV BGR frame: a ``(H, W, 3) uint8`` array with H, W >= 1."""
    if not isinstance(image, np.ndarray):
        raise TypeError(f"{name}: expected a (H, W, 3) uint8 BGR numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise TypeError(f"{name}: expected dtype uint8 (OpenCV BGR), got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"{name}: expected shape (H, W, 3) (BGR), got {image.shape}")
    return image


def check_roi(roi: Any, shape: tuple[int, ...], name: str = "roi") -> tuple[int, int, int, int]:
    """A region of interest ``(x0, y0, x1, y1)`` in whole pixels, non-empty, inside the image."""
    arr = check_finite(as_real_array(roi, name), name)
    if arr.shape != (4,):
        raise ValueError(f"{name}: expected (x0, y0, x1, y1), got shape {arr.shape}")
    if not np.all(arr == np.round(arr)):
        raise ValueError(f"{name}: expected whole pixels, got {arr.tolist()}")
    x0, y0, x1, y1 = (int(v) for v in arr)
    h, w = shape[:2]
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ValueError(
            f"{name}: expected 0 <= x0 < x1 <= {w} and 0 <= y0 < y1 <= {h} for a {w}x{h} image, "
            f"got {(x0, y0, x1, y1)}"
        )
    return x0, y0, x1, y1


def _frozen(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Detections:
    """Detected faces as a struct of arrays.

    ``xyxy``: ``(n, 4)`` float64 boxes ``(x0, y0, x1, y1)`` in pixels (x right, y down;
    a box may reach past the image border, as dlib's do); ``scores``: ``(n,)`` float64
    detector scores (higher is more confident; the scale depends on the backend). Both
    are validated and copied at construction and read-only afterwards.
    """

    xyxy: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    scores: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        xyxy = check_finite(as_real_array(self.xyxy, "xyxy"), "xyxy")
        if xyxy.size == 0 and (xyxy.ndim == 1 or (xyxy.ndim == 2 and xyxy.shape[1] in (0, 4))):
            xyxy = xyxy.reshape(0, 4)  # [] or np.zeros((0, 4)): no detections
        if xyxy.ndim != 2 or xyxy.shape[1] != 4:
            raise ValueError(f"xyxy: expected shape (_, 4), got {xyxy.shape}")
        scores = check_finite(as_real_array(self.scores, "scores"), "scores")
        if scores.ndim != 1 or scores.shape[0] != xyxy.shape[0]:
            raise ValueError(f"scores: expected shape ({xyxy.shape[0]},) to match xyxy, got {scores.shape}")
        bad = np.flatnonzero((xyxy[:, 2] < xyxy[:, 0]) | (xyxy[:, 3] < xyxy[:, 1]))
        if bad.size:
            raise ValueError(f"xyxy: expected x0 <= x1 and y0 <= y1, got {xyxy[bad[0]].tolist()} at row {bad[0]}")
        object.__setattr__(self, "xyxy", _frozen(xyxy))
        object.__setattr__(self, "scores", _frozen(scores))

    @classmethod
    def empty(cls) -> Detections:
        """No faces: ``xyxy`` of shape ``(0, 4)``, ``scores`` of shape ``(0,)``."""
        return cls(np.zeros((0, 4)), np.zeros(0))

    def __len__(self) -> int:
        return int(self.xyxy.shape[0])

    def __getitem__(self, index: Any) -> Detections:
        """Index with an int, a slice, an index array or a boolean mask; always a ``Detections``."""
        if isinstance(index, (int, np.integer)):
            n = len(self)
            if not -n <= index < n:
                raise IndexError(f"index {index} is out of range for {n} detections")
            index = [int(index)]
        return Detections(self.xyxy[index], self.scores[index])

    def __iter__(self) -> Iterator[Detections]:  # one-row Detections, like supervision
        return (self[i] for i in range(len(self)))

    @property
    def widths(self) -> NDArray[np.float64]:
        """Box widths ``x1 - x0``, pixels, shape ``(n,)``."""
        return self.xyxy[:, 2] - self.xyxy[:, 0]

    @property
    def heights(self) -> NDArray[np.float64]:
        """Box heights ``y1 - y0``, pixels, shape ``(n,)``."""
        return self.xyxy[:, 3] - self.xyxy[:, 1]

    @property
    def centers(self) -> NDArray[np.float64]:
        """``(n, 2)`` box centres (x, y)."""
        return np.stack([(self.xyxy[:, 0] + self.xyxy[:, 2]) / 2, (self.xyxy[:, 1] + self.xyxy[:, 3]) / 2], axis=1)

    def shifted(self, dx: float, dy: float) -> Detections:
        """The boxes moved by ``(dx, dy)`` pixels (e.g. from a crop back to the full frame)."""
        dx, dy = check_real(dx, "dx"), check_real(dy, "dy")
        return Detections(self.xyxy + np.array([dx, dy, dx, dy], dtype=np.float64), self.scores)

    def scaled(self, factor: float) -> Detections:
        """Boxes for the image resized by ``factor`` (pixel edges scale exactly)."""
        return Detections(self.xyxy * check_number(factor, "factor"), self.scores)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Detections):
            return NotImplemented
        return np.array_equal(self.xyxy, other.xyxy) and np.array_equal(self.scores, other.scores)

    __hash__ = None  # type: ignore[assignment]  # unhashable on purpose: equality compares arrays

    def __repr__(self) -> str:
        return f"Detections(n={len(self)}, xyxy={self.xyxy.tolist()}, scores={self.scores.tolist()})"


def box_iou(a: Any, b: Any) -> NDArray[np.float64]:
    """Intersection over union of boxes ``a (n, 4)`` and ``b (m, 4)`` (xyxy) -> ``(n, m)``."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    ix = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    iy = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = ix * iy
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


__all__.append("box_iou")


class FaceDetector(abc.ABC):
    """Finds faces in an OpenCV BGR frame. Subclasses implement :meth:`_detect`."""

    def detect(self, image: Any, roi: Any = None) -> Detections:
        """Faces in ``image`` ((H, W, 3) uint8 BGR), optionally only inside ``roi`` (x0, y0, x1, y1)."""
        img = check_image(image)
        if roi is None:
            return self._detect(img)
        x0, y0, x1, y1 = check_roi(roi, img.shape)
        return self._detect(img[y0:y1, x0:x1]).shifted(x0, y0)

    def detect_rgb(self, rgb: Any, roi: Any = None) -> Detections:
        """:meth:`detect` on an image already converted to RGB (one conversion per frame, shared by
        every stage); the same result as ``detect(BGR of rgb, roi)``."""
        img = check_image(rgb, "rgb")
        if roi is None:
            return self._detect_rgb(img)
        x0, y0, x1, y1 = check_roi(roi, img.shape)
        return self._detect_rgb(img[y0:y1, x0:x1]).shifted(x0, y0)

    def _detect_rgb(self, rgb: NDArray[np.uint8]) -> Detections:
        """Faces in a validated RGB image; backends that work in RGB override this."""
        return self._detect(np.ascontiguousarray(rgb[:, :, ::-1]))

    __call__ = detect

    @abc.abstractmethod
    def _detect(self, image: NDArray[np.uint8]) -> Detections:
        """Faces in a validated BGR image (possibly a view of a larger frame)."""


def _rgb(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    # a new C-contiguous RGB copy (dlib wants RGB; the caller's frame is never touched);
    # cv2.cvtColor gives the same bytes as image[:, :, ::-1] about 20x faster
    from ._models import import_cv2

    cv2 = import_cv2()
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_BGR2RGB)


def _rect_xyxy(r: Any) -> list[float]:
    # dlib rectangles are inclusive pixel bounds; xyxy edges are exclusive on the right/bottom
    return [float(r.left()), float(r.top()), float(r.right() + 1), float(r.bottom() + 1)]


class HogFaceDetector(FaceDetector):
    """dlib's HOG frontal face detector.

    ``upsample``: how many times the image is doubled before detecting (0..4; 1 finds
    faces down to about 40 px, 0 about 80 px, at a quarter of the cost). ``threshold``:
    dlib's ``adjust_threshold`` (0 is dlib's default; negative finds more, with more false
    detections). Scores are SVM margins.
    """

    def __init__(self, upsample: int = 1, threshold: float = 0.0) -> None:
        from ._models import import_dlib

        self.upsample = check_int(upsample, "upsample", 0, 4)  # 2x upsamplings
        self.threshold = check_real(threshold, "threshold")
        self._detector = import_dlib().get_frontal_face_detector()

    def _detect(self, image: NDArray[np.uint8]) -> Detections:
        return self._detect_rgb(_rgb(image))

    def _detect_rgb(self, rgb: NDArray[np.uint8]) -> Detections:
        rects, scores, _ = self._detector.run(rgb, self.upsample, self.threshold)
        if not rects:
            return Detections.empty()
        return Detections(np.array([_rect_xyxy(r) for r in rects]), np.asarray(scores, dtype=np.float64))

    def first_pass(self) -> HogFaceDetector | None:
        """This detector without upsampling (the same dlib model): the faces from about 80 px at a
        quarter of the cost, which a search can hand over before its own result; ``None`` when this
        detector does not upsample (nothing cheaper to run first)."""
        if self.upsample == 0:
            return None
        quick = copy.copy(self)  # shares the dlib model
        quick.upsample = 0
        return quick

    def __repr__(self) -> str:
        return f"HogFaceDetector(upsample={self.upsample}, threshold={self.threshold})"


class CnnFaceDetector(FaceDetector):
    """dlib's CNN face detector (MMOD, ``mmod_human_face_detector.dat``).

    ``upsample`` as for :class:`HogFaceDetector` (the CNN finds faces down to about 40 px
    without upsampling). Scores are the detector's confidences.
    """

    def __init__(self, upsample: int = 0) -> None:
        from ._models import import_dlib, model_path

        self.upsample = check_int(upsample, "upsample", 0, 4)  # 2x upsamplings
        self._detector = import_dlib().cnn_face_detection_model_v1(str(model_path("cnn_face_detector")))

    def _detect(self, image: NDArray[np.uint8]) -> Detections:
        return self._detect_rgb(_rgb(image))

    def _detect_rgb(self, rgb: NDArray[np.uint8]) -> Detections:
        found = self._detector(rgb, self.upsample)
        if len(found) == 0:
            return Detections.empty()
        return Detections(np.array([_rect_xyxy(d.rect) for d in found]),
                          np.array([float(d.confidence) for d in found]))

    def __repr__(self) -> str:
        return f"CnnFaceDetector(upsample={self.upsample})"
