"""A pinhole camera with lens distortion: the intrinsics every pose estimate needs.

Nothing in gazesel assumes a focal length: a camera is built from a calibration
(:meth:`PinholeCamera.load`, OpenCV's ``FileStorage`` format as written by its
calibration sample), from a field of view (:meth:`PinholeCamera.from_fov`, radians) or
from explicit numbers. Pixel coordinates follow OpenCV: x right, y down, origin at the
centre of the top-left pixel; the camera frame is OpenCV's optical frame (x right,
y down, z forward). Distortion coefficients are OpenCV's ``(k1, k2, p1, p2[, k3[, ...]])``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import as_real_array, check_finite, check_number, check_real

__all__ = ["PinholeCamera"]

_DIST_LENGTHS = (0, 4, 5, 8, 12, 14)


def _pixels(value: Any, name: str) -> int:
    """A positive whole number of pixels (``640`` or ``640.0``, as calibration files write it)."""
    v = check_number(value, name, unit="pixels")
    if not v.is_integer():
        raise ValueError(f"{name}: expected a positive whole number of pixels, got {value!r}")
    return int(v)


def _parser_detail(exc: BaseException) -> str:
    """The useful part of an OpenCV ``FileStorage`` parse error.

    The Python binding raises ``SystemError("... returned a result with an exception set")``
    with the real ``cv2.error`` as its cause, whose text is
    ``OpenCV(x) file.cpp:N: error: (-212:Parsing error) parse in function 'FILE(LINE): WHAT'``;
    this returns ``Parsing error at FILE(LINE): WHAT``.
    """
    err = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ is not None else exc
    text = " ".join(str(err).split())
    m = re.search(r"\(-?\d+:([^)]*)\).* in function '(.*)'$", text)
    if m:
        return f"{m.group(1).strip()} at {m.group(2).strip()}"
    return text or type(err).__name__


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics ``fx, fy, cx, cy`` (pixels) and OpenCV distortion coefficients.

    ``width`` and ``height`` (pixels) are optional: when given, :meth:`check_image`
    verifies that frames match the calibration.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    width: int | None = None
    height: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "fx", check_number(self.fx, "fx", unit="pixels"))
        object.__setattr__(self, "fy", check_number(self.fy, "fy", unit="pixels"))
        object.__setattr__(self, "cx", check_real(self.cx, "cx", unit="pixels"))
        object.__setattr__(self, "cy", check_real(self.cy, "cy", unit="pixels"))
        d = self.distortion
        d = np.zeros(0) if d is None else check_finite(as_real_array(d, "distortion"), "distortion").ravel()
        if d.size not in _DIST_LENGTHS:
            raise ValueError(
                f"distortion: expected {', '.join(map(str, _DIST_LENGTHS))} OpenCV coefficients, got {d.size}"
            )
        d.setflags(write=False)
        object.__setattr__(self, "distortion", d)
        for name in ("width", "height"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _pixels(v, name))

    # -- construction ---------------------------------------------------------------
    @classmethod
    def from_fov(cls, width: int, height: int, hfov: float, distortion: Any = None) -> PinholeCamera:
        """A camera of ``width`` x ``height`` pixels with horizontal field of view ``hfov`` (radians).

        Square pixels, principal point at the image centre ``((w - 1) / 2, (h - 1) / 2)``,
        ``fx = fy = (w / 2) / tan(hfov / 2)``.
        """
        w = _pixels(width, "width")
        h = _pixels(height, "height")
        fov = check_number(hfov, "hfov", unit="radians")
        if fov >= math.pi:
            raise ValueError(f"hfov: expected radians in (0, pi) for a pinhole camera, got {hfov!r}")
        f = (w / 2.0) / math.tan(fov / 2.0)
        return cls(f, f, (w - 1) / 2.0, (h - 1) / 2.0, distortion, w, h)

    @classmethod
    def from_matrix(cls, matrix: Any, distortion: Any = None, width: int | None = None,
                    height: int | None = None) -> PinholeCamera:
        """From a 3x3 OpenCV camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (no skew)."""
        k = check_finite(as_real_array(matrix, "matrix"), "matrix")
        if k.shape != (3, 3):
            raise ValueError(f"matrix: expected shape (3, 3), got {k.shape}")
        if k[0, 1] != 0 or k[1, 0] != 0 or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1:
            raise ValueError(f"matrix: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {k.tolist()}")
        return cls(k[0, 0], k[1, 1], k[0, 2], k[1, 2], distortion, width, height)

    @classmethod
    def load(cls, path: str | Path) -> PinholeCamera:
        """Read an OpenCV calibration file (YAML/XML/JSON ``FileStorage``).

        Expects ``camera_matrix`` (3x3) and optionally ``distortion_coefficients``,
        ``image_width`` and ``image_height``, the names OpenCV's calibration sample
        writes and :meth:`save` uses.
        """
        from ._models import import_cv2

        cv2 = import_cv2()
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"calibration file not found: {p}")
        try:
            fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
        except (cv2.error, SystemError) as exc:  # OpenCV's parser errors surface as either
            raise ValueError(f"{p}: not an OpenCV calibration file ({_parser_detail(exc)})") from None
        try:
            if not fs.isOpened():
                raise ValueError(f"{p}: not an OpenCV calibration file")
            k = fs.getNode("camera_matrix").mat()
            if k is None:
                raise ValueError(f"{p}: no camera_matrix in the calibration file")
            d = fs.getNode("distortion_coefficients").mat()
            wn, hn = fs.getNode("image_width"), fs.getNode("image_height")
            w = int(wn.real()) if not wn.empty() else None
            h = int(hn.real()) if not hn.empty() else None
        finally:
            fs.release()
        try:
            return cls.from_matrix(k, None if d is None else d.ravel(), w or None, h or None)
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write this camera as an OpenCV ``FileStorage`` file (format from the suffix)."""
        from ._models import import_cv2

        cv2 = import_cv2()
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        try:
            if self.width is not None and self.height is not None:
                fs.write("image_width", int(self.width))
                fs.write("image_height", int(self.height))
            fs.write("camera_matrix", self.matrix)
            fs.write("distortion_coefficients", np.asarray(self.distortion_coefficients).reshape(1, -1))
        finally:
            fs.release()

    # -- use ----------------------------------------------------------------------
    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 OpenCV camera matrix (a new array)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion_coefficients(self) -> NDArray[np.float64]:
        """Distortion as OpenCV wants it: at least the 4 coefficients ``(k1, k2, p1, p2)``."""
        d = np.zeros(max(4, self.distortion.size))
        d[: self.distortion.size] = self.distortion
        return d

    @property
    def hfov(self) -> float:
        """Horizontal field of view in radians (needs ``width``)."""
        if self.width is None:
            raise ValueError("hfov: this camera has no width")
        return 2.0 * math.atan((self.width / 2.0) / self.fx)

    def scaled(self, factor: float) -> PinholeCamera:
        """The same camera for images resized by ``factor`` (e.g. 0.5 for half size)."""
        s = check_number(factor, "factor")
        w = None if self.width is None else int(round(self.width * s))
        h = None if self.height is None else int(round(self.height * s))
        # pixel centres: x' + 0.5 = s * (x + 0.5)
        return PinholeCamera(self.fx * s, self.fy * s, (self.cx + 0.5) * s - 0.5, (self.cy + 0.5) * s - 0.5,
                             self.distortion, w, h)

    def check_image(self, image: Any, name: str = "image") -> None:
        """Raise ``ValueError`` when a calibrated size is known and the image differs."""
        shape = getattr(image, "shape", None)
        if shape is None or self.width is None or self.height is None:
            return
        if (shape[1], shape[0]) != (self.width, self.height):
            raise ValueError(
                f"{name}: the camera is calibrated for {self.width}x{self.height} pixels, "
                f"got an image of {shape[1]}x{shape[0]}"
            )

    def project(self, points: Any) -> NDArray[np.float64]:
        """Pixels ``(..., 2)`` of camera-frame points ``(..., 3)`` (z > 0), with distortion."""
        from ._models import import_cv2

        cv2 = import_cv2()
        p = check_finite(as_real_array(points, "points"), "points")
        if p.ndim == 0 or p.shape[-1] != 3:
            raise ValueError(f"points: expected shape (..., 3), got {p.shape}")
        if np.any(p[..., 2] <= 0):
            raise ValueError("points: expected points in front of the camera (z > 0)")
        flat = p.reshape(-1, 3)
        px, _ = cv2.projectPoints(flat, np.zeros(3), np.zeros(3), self.matrix, self.distortion_coefficients)
        return px.reshape(p.shape[:-1] + (2,))

    def undistort(self, pixels: Any) -> NDArray[np.float64]:
        """Distorted pixels ``(..., 2)`` -> the pixels an ideal camera with the same K would see."""
        from ._models import import_cv2

        px = check_finite(as_real_array(pixels, "pixels"), "pixels")
        if px.ndim == 0 or px.shape[-1] != 2:
            raise ValueError(f"pixels: expected shape (..., 2), got {px.shape}")
        if not np.any(self.distortion):
            return px
        cv2 = import_cv2()
        out = cv2.undistortPoints(px.reshape(-1, 1, 2), self.matrix, self.distortion_coefficients, P=self.matrix)
        return out.reshape(px.shape)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PinholeCamera):
            return NotImplemented
        return (
            (self.fx, self.fy, self.cx, self.cy, self.width, self.height)
            == (other.fx, other.fy, other.cx, other.cy, other.width, other.height)
            and np.array_equal(self.distortion_coefficients, other.distortion_coefficients)
        )

    __hash__ = None  # type: ignore[assignment]  # unhashable on purpose: equality compares arrays
