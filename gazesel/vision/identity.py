"""Who is this face? dlib's 128-D face embedding and a gallery of enrolled people.

Paper section III-A: each robot recognises the identity of every detected face with a
per-identity confidence; the tracker then buffers those confidences over frames and
matches tracks to identities with the Hungarian algorithm. This module gives the
per-frame part:

- :class:`FaceEmbedder` turns face boxes in an OpenCV ``(H, W, 3) uint8 BGR`` image into
  dlib ResNet embeddings ``(n, 128)``: each face is aligned on dlib's 5 landmarks (or on the
  caller's 68 landmarks) into a 150 x 150 chip, small faces first being upsampled (see
  ``min_face_px``).
- :class:`IdentityGallery` holds the enrolled people (several embeddings each), gives every
  known identity a confidence in [0, 1] for each query embedding
  (:meth:`IdentityGallery.confidences`, an ``(n, K)`` matrix for the tracker, optionally
  with an "unknown" column), the hard per-face vote :meth:`IdentityGallery.votes`
  (``-1`` = unknown) and the per-face outcome :meth:`IdentityGallery.identify`, where
  ``identity=None`` means "unknown": a stranger, or a face too unlike everyone enrolled.
- Enrolment: :meth:`IdentityGallery.enroll` (embeddings), :meth:`~IdentityGallery.enroll_images`
  (photos with exactly one face each), :meth:`~IdentityGallery.enroll_folder` (one folder per
  person); :meth:`~IdentityGallery.save` / :meth:`~IdentityGallery.load` a versioned ``.npz``.

Distances are Euclidean between embeddings; a query's distance to an identity is its
distance to the nearest enrolled embedding of that identity. The confidence is a logistic
function of that distance, 0.5 exactly at the acceptance threshold::

    confidence = 1 / (1 + exp((distance - threshold) / confidence_scale))

so "accepted" and "confidence >= 0.5" are the same thing. :data:`DEFAULT_MATCH_DISTANCE` and
:data:`DEFAULT_CONFIDENCE_SCALE` were calibrated on the deepface identity clusters and
checked on other people (the Johns, face_recognition's knn examples, facenet-pytorch);
``docs/accuracy.md`` ("Identity") has the numbers and the command that reproduces them.

Models are loaded from the ``face-recognition-models`` package when a
:class:`FaceEmbedder` is built, never at import and never from the network.
"""

from __future__ import annotations

import math
import os
import tempfile
import zipfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import MAX_IDENTITY, as_real_array, check_finite, check_identity, check_int, check_number

__all__ = [
    "EMBEDDING_SIZE",
    "DEFAULT_MATCH_DISTANCE",
    "DEFAULT_CONFIDENCE_SCALE",
    "DEFAULT_MIN_FACE_PX",
    "GALLERY_FORMAT",
    "GALLERY_VERSION",
    "FaceEmbedder",
    "IdentityGallery",
    "IdentityMatch",
    "EnrollmentDetector",
    "EnrollmentError",
    "EnrollmentReport",
    "GalleryFormatError",
    "IMAGE_SUFFIXES",
    "MAX_GALLERY_EMBEDDINGS",
    "embed_single_face",
]

EMBEDDING_SIZE = 128
"""Length of a dlib ResNet face embedding."""

DEFAULT_MATCH_DISTANCE = 0.5
"""Largest embedding distance at which a face is accepted as an enrolled identity.

Calibrated on the deepface clusters (13 people, anonymous): see ``docs/accuracy.md``.
dlib's own recommendation for this model is 0.6 (on LFW); 0.5 is stricter so that no
stranger is accepted, at the cost of more "unknown" answers for poor views.
"""

DEFAULT_CONFIDENCE_SCALE = 0.04
"""Width of the logistic confidence around the threshold (embedding distance units)."""

DEFAULT_MIN_FACE_PX = 150.0
"""Faces whose box is narrower than this (pixels) are upsampled to it before alignment.

Measured on the Johns and the deepface clusters scaled to 45 px faces: no upsampling
96.7 %, 100 px 98.4 %, 150 px 100 % accepted on deepface (``docs/accuracy.md``)."""

GALLERY_FORMAT = "gazesel-identity-gallery"
"""The format name stored in every gallery file (what :meth:`IdentityGallery.load` checks)."""
GALLERY_VERSION = 1
"""Version of the gallery file written by :meth:`IdentityGallery.save`."""

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
"""File suffixes (lower case) that :meth:`IdentityGallery.enroll_folder` treats as images."""

_EMBEDDER_NAME = "dlib_face_recognition_resnet_model_v1"
_CHIP_SIZE = 150
_CHIP_PADDING = 0.25


# ---------------------------------------------------------------------------------------
# the gallery file: one bounded reader

MAX_GALLERY_EMBEDDINGS = 100_000
"""Most embeddings (and so most identities) a gallery file may hold: 98 MiB of float64
embeddings. Every member of a gallery file is checked against its declared size and these
bounds before any of its data is read (:meth:`IdentityGallery.load`)."""

_MAX_MEMBERS = 64  # zip members of a gallery file (gazesel writes 8); the others are ignored unread
_MAX_CENTRAL_DIRECTORY = 1 << 20  # bytes of the zip's central directory (8 members take < 1 KB)
_MAX_NPY_HEADER = 4096  # bytes of a member's .npy header (numpy writes 64-128)
_NPY_MAGIC = b"\x93NUMPY"
_NPY_KEYS = {"descr", "fortran_order", "shape"}
_SCALAR_BYTES = 4 * 1024  # a scalar field: a number, or a short string
# member -> (most elements, largest item in bytes); members not named here are never read
_MEMBERS: dict[str, tuple[int, int]] = {
    "format": (1, _SCALAR_BYTES),
    "version": (1, 8),
    "embedder": (1, _SCALAR_BYTES),
    "threshold": (1, 16),
    "confidence_scale": (1, 16),
    "names": (MAX_GALLERY_EMBEDDINGS, 4 * MAX_IDENTITY),
    "labels": (MAX_GALLERY_EMBEDDINGS, 8),
    "embeddings": (MAX_GALLERY_EMBEDDINGS * EMBEDDING_SIZE, 16),
}


class _OverLimit(ValueError):
    """A gallery member larger than the reader's bounds (a gallery, but too large to load)."""


def _line(text: object, limit: int = 160) -> str:
    """``text`` on one line, cut to ``limit`` characters (what an error message may quote)."""
    s = " ".join(str(text).split())
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _zip_directory_size(fh: Any, size: int) -> int:
    """The central directory size that the end record of the zip ``fh`` declares.

    Found as :mod:`zipfile` finds it (the record at the very end, else the last one in the
    final 64 KiB); a zip64 end record (only needed past 65,535 members or 4 GiB) is refused.
    """
    import struct

    window = min(size, (1 << 16) + 22)  # where zipfile looks for the end record
    before = min(20, size - window)  # and the 20 bytes before it, for a zip64 locator
    fh.seek(size - window - before)
    data = fh.read(window + before)
    if len(data) != window + before:
        raise ValueError("not a zip archive (cut short)")
    if data[-22:-18] == b"PK\x05\x06" and data[-2:] == b"\x00\x00":
        pos = len(data) - 22
    else:
        pos = data.rfind(b"PK\x05\x06", before)
    if pos < 0 or len(data) - pos < 22:
        raise ValueError("not a zip archive (no end of central directory record)")
    if pos >= 20 and data[pos - 20:pos - 16] == b"PK\x06\x07":
        raise ValueError("a zip64 archive (more than 65,535 members or 4 GiB), not a gallery")
    return int(struct.unpack("<L", data[pos + 12:pos + 16])[0])


def _npy_header(fh: Any, member: str) -> tuple[tuple[int, ...], bool, np.dtype[Any], int]:
    """Read a ``.npy`` header from ``fh`` and nothing more: ``(shape, fortran, dtype, bytes read)``."""
    import ast
    import struct

    magic = fh.read(8)
    if len(magic) != 8 or magic[:6] != _NPY_MAGIC:
        raise ValueError(f"member {member!r}: not a .npy array")
    version = (magic[6], magic[7])
    if version == (1, 0):
        fmt, encoding = "<H", "latin1"
    elif version in ((2, 0), (3, 0)):
        fmt, encoding = "<I", "latin1" if version == (2, 0) else "utf8"
    else:
        raise ValueError(f"member {member!r}: unknown .npy format version {version[0]}.{version[1]}")
    raw = fh.read(struct.calcsize(fmt))
    if len(raw) != struct.calcsize(fmt):
        raise ValueError(f"member {member!r}: .npy header cut short")
    length = struct.unpack(fmt, raw)[0]
    if length > _MAX_NPY_HEADER:
        raise ValueError(f"member {member!r}: .npy header of {length} bytes, expected at most {_MAX_NPY_HEADER}")
    text = fh.read(length)
    if len(text) != length:
        raise ValueError(f"member {member!r}: .npy header cut short")
    try:
        d = ast.literal_eval(text.decode(encoding))
    except (SyntaxError, ValueError, TypeError, MemoryError, RecursionError, UnicodeDecodeError):
        raise ValueError(f"member {member!r}: unreadable .npy header") from None
    if not isinstance(d, dict) or set(d) != _NPY_KEYS:
        raise ValueError(f"member {member!r}: .npy header is not a dict of {sorted(_NPY_KEYS)}")
    shape, fortran, descr = d["shape"], d["fortran_order"], d["descr"]
    if (not isinstance(shape, tuple) or len(shape) > 8
            or not all(type(n) is int and n >= 0 for n in shape)):
        raise ValueError(f"member {member!r}: bad .npy shape {_line(repr(shape), 60)}")
    if not isinstance(fortran, bool):
        raise ValueError(f"member {member!r}: bad .npy fortran_order {_line(repr(fortran), 60)}")
    # a plain number or string type only: no objects (pickles), records or sub-arrays
    if not isinstance(descr, str) or len(descr) > 16:
        raise ValueError(f"member {member!r}: unsupported .npy dtype {_line(repr(descr), 60)}")
    try:
        dtype = np.dtype(descr)
    except (TypeError, ValueError, OverflowError, SyntaxError):
        raise ValueError(f"member {member!r}: unsupported .npy dtype {_line(repr(descr), 60)}") from None
    if dtype.kind not in "biufU" or dtype.hasobject or dtype.fields is not None or dtype.shape != ():
        raise ValueError(f"member {member!r}: unsupported .npy dtype {dtype.str}")
    return shape, fortran, dtype, 8 + struct.calcsize(fmt) + length


def _read_gallery_members(path: Path) -> dict[str, NDArray[Any]]:
    """The known members of the gallery file ``path``, each read only after its zip entry's
    declared size and its ``.npy`` header (shape, dtype) were checked against the bounds of
    :data:`_MEMBERS`; members of other names are never read. Raises ``ValueError`` (one line,
    without the path) for anything else: the caller names the file."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        cd_size = _zip_directory_size(fh, size)
        if cd_size > _MAX_CENTRAL_DIRECTORY:
            raise ValueError(f"zip central directory of {cd_size} bytes, expected at most {_MAX_CENTRAL_DIRECTORY}")
        fh.seek(0)
        with zipfile.ZipFile(fh) as zf:
            infos = zf.infolist()
            if len(infos) > _MAX_MEMBERS:
                raise ValueError(f"{len(infos)} zip members, expected at most {_MAX_MEMBERS}")
            found: dict[str, zipfile.ZipInfo] = {}
            for info in infos:
                key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                if key not in _MEMBERS:
                    continue  # not a gallery field: ignored, unread
                if key in found:
                    raise ValueError(f"member {key!r}: appears twice")
                found[key] = info
            out: dict[str, NDArray[Any]] = {}
            for key, info in found.items():
                out[key] = _read_member(zf, info, key)
    return out


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, key: str) -> NDArray[Any]:
    most, itemsize = _MEMBERS[key]
    if info.flag_bits & 0x1:
        raise ValueError(f"member {key!r}: encrypted")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise ValueError(f"member {key!r}: compression method {info.compress_type}, expected stored or deflated")
    limit = _MAX_NPY_HEADER + 12 + most * itemsize
    bound = f"{most} items of at most {itemsize} bytes"
    if info.file_size > limit:
        raise _OverLimit(f"member {key!r}: declares {info.file_size} bytes, expected at most {limit} ({bound})")
    with zf.open(info) as fh:
        shape, fortran, dtype, head = _npy_header(fh, key)
        count = math.prod(shape)
        if count > most or dtype.itemsize > itemsize or dtype.itemsize == 0:
            raise _OverLimit(f"member {key!r}: a {dtype.str} array of shape {shape} is over the limit ({bound})")
        nbytes = count * dtype.itemsize
        if head + nbytes != info.file_size:
            raise ValueError(f"member {key!r}: its .npy header gives {head + nbytes} bytes, the zip "
                             f"directory {info.file_size}")
        data = fh.read(nbytes)
        if len(data) != nbytes or fh.read(1):
            raise ValueError(f"member {key!r}: holds {len(data)} bytes of data, expected {nbytes}")
    flat = np.frombuffer(data, dtype=dtype, count=count)
    if dtype.kind == "U":  # numpy turns a code point past U+10FFFF into a SystemError, later
        cp = flat.view(dtype.byteorder.replace("|", "=") + "u4")
        if cp.size and (cp.max() > 0x10FFFF or np.any((cp >= 0xD800) & (cp <= 0xDFFF))):
            raise ValueError(f"member {key!r}: text that is not valid Unicode")
    if fortran:
        return flat.reshape(shape[::-1]).transpose()
    return flat.reshape(shape)


# ---------------------------------------------------------------------------------------
# input checks


def _cv2() -> Any:
    from ._models import import_cv2

    return import_cv2()


def _dlib() -> Any:
    from ._models import import_dlib

    return import_dlib()


def _check_image(image: Any, name: str = "image") -> NDArray[np.uint8]:
    if not isinstance(image, np.ndarray):
        raise TypeError(f"{name}: expected an (H, W, 3) uint8 BGR numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise TypeError(f"{name}: expected dtype uint8 (an OpenCV BGR image), got dtype {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{name}: expected shape (H, W, 3) (BGR), got shape {image.shape}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{name}: expected a non-empty image, got shape {image.shape}")
    return image


def _check_boxes(boxes: Any, image_shape: tuple[int, ...], name: str = "boxes_xyxy") -> NDArray[np.float64]:
    arr = as_real_array(boxes, name)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"{name}: expected shape (n, 4) = (x0, y0, x1, y1), got shape {arr.shape}")
    check_finite(arr, name)
    h, w = image_shape[:2]
    for i, (x0, y0, x1, y1) in enumerate(arr):
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"{name}: box {i} must have x1 > x0 and y1 > y0, got {arr[i].tolist()}")
        if x1 <= 0 or y1 <= 0 or x0 >= w or y0 >= h:
            raise ValueError(
                f"{name}: box {i} = {arr[i].tolist()} lies outside the {w} x {h} image"
            )
    return arr


def _check_embeddings(value: Any, name: str = "embeddings") -> NDArray[np.float64]:
    arr = as_real_array(value, name)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != EMBEDDING_SIZE:
        raise ValueError(
            f"{name}: expected shape (n, {EMBEDDING_SIZE}) (or one ({EMBEDDING_SIZE},) embedding), "
            f"got shape {np.shape(value)}"
        )
    return check_finite(arr, name)


# ---------------------------------------------------------------------------------------
# embedding


class FaceEmbedder:
    """dlib's ResNet face embedding (128-D) of faces given by their boxes.

    Parameters
    ----------
    jitter:
        dlib's ``num_jitters``: each face is randomly jittered this many times and the
        embeddings averaged (0 = one plain pass). Jitter costs that many extra passes
        (~75 ms each here) and is meant for enrolment, not for every frame.
    min_face_px:
        A face whose box is narrower than this many pixels is cut out with a margin and
        upsampled (bicubic) to this width before landmarking and alignment; dlib's 5-point
        landmarks are unreliable on the 40-60 px faces a robot sees at 2 m. ``None``
        disables it.
    model_path, landmarks_path:
        Override the model files (default: those of ``face-recognition-models``).

    Models load here, at construction; :meth:`embed` is then safe to call from one thread
    at a time (dlib models are not documented as thread-safe; build one embedder per thread).
    """

    def __init__(
        self,
        jitter: int = 0,
        *,
        min_face_px: float | None = DEFAULT_MIN_FACE_PX,
        model_path: str | os.PathLike[str] | None = None,
        landmarks_path: str | os.PathLike[str] | None = None,
    ) -> None:
        self.jitter = check_int(jitter, "jitter", low=0)
        self.min_face_px = None if min_face_px is None else check_number(min_face_px, "min_face_px", unit="pixels")
        dlib = _dlib()
        model_path, landmarks_path = _model_files(model_path, landmarks_path)
        for label, path in (("model_path", model_path), ("landmarks_path", landmarks_path)):
            if not Path(path).is_file():
                raise FileNotFoundError(f"{label}: model file {str(path)!r} does not exist")
        self._dlib = dlib
        self._net = dlib.face_recognition_model_v1(str(model_path))
        self._landmarks = dlib.shape_predictor(str(landmarks_path))
        self.model_path = str(model_path)
        self.landmarks_path = str(landmarks_path)

    def __repr__(self) -> str:
        return f"FaceEmbedder(jitter={self.jitter}, min_face_px={self.min_face_px})"

    def chips(
        self, image: NDArray[np.uint8], boxes_xyxy: Any, landmarks68: Any = None
    ) -> NDArray[np.uint8]:
        """The aligned 150 x 150 face chips ``(n, 150, 150, 3)`` (BGR) that :meth:`embed` uses."""
        rgb_chips = self._chips_rgb(image, boxes_xyxy, landmarks68)
        if not rgb_chips:
            return np.zeros((0, _CHIP_SIZE, _CHIP_SIZE, 3), np.uint8)
        return np.stack([c[:, :, ::-1] for c in rgb_chips])

    def embed(
        self, image: NDArray[np.uint8], boxes_xyxy: Any, landmarks68: Any = None
    ) -> NDArray[np.float64]:
        """Embeddings ``(n, 128)`` of the faces at ``boxes_xyxy`` ``(n, 4)`` in ``image``.

        ``image`` is OpenCV's ``(H, W, 3) uint8 BGR``. ``landmarks68`` ``(n, 68, 2)`` (pixel
        x, y), if given, align each face instead of dlib's 5-point landmarks. An empty
        ``(0, 4)`` box array gives a ``(0, 128)`` result. The caller's arrays are not changed.
        """
        chips = self._chips_rgb(image, boxes_xyxy, landmarks68)
        if not chips:
            return np.zeros((0, EMBEDDING_SIZE), np.float64)
        vecs = self._net.compute_face_descriptor(chips, self.jitter)
        return np.array([np.asarray(v, dtype=np.float64) for v in vecs], dtype=np.float64)

    def _chips_rgb(self, image: Any, boxes_xyxy: Any, landmarks68: Any) -> list[NDArray[np.uint8]]:
        image = _check_image(image)
        boxes = _check_boxes(boxes_xyxy, image.shape)
        n = boxes.shape[0]
        lm = None
        if landmarks68 is not None:
            lm = as_real_array(landmarks68, "landmarks68")
            if lm.shape != (n, 68, 2):
                raise ValueError(
                    f"landmarks68: expected shape ({n}, 68, 2) to match {n} boxes, got shape {lm.shape}"
                )
            check_finite(lm, "landmarks68")
        dlib = self._dlib
        h, w = image.shape[:2]
        full_rgb: NDArray[np.uint8] | None = None  # the whole frame in RGB, made once if needed
        chips: list[NDArray[np.uint8]] = []
        for i in range(n):
            x0, y0, x1, y1 = boxes[i]
            bw = x1 - x0
            if self.min_face_px is not None and bw < self.min_face_px:
                # cut out the face with a margin of one box size, then upsample the cut-out
                m = max(bw, y1 - y0)
                ox, oy = max(int(math.floor(x0 - m)), 0), max(int(math.floor(y0 - m)), 0)
                cx1, cy1 = min(int(math.ceil(x1 + m)), w), min(int(math.ceil(y1 + m)), h)
                region = image[oy:cy1, ox:cx1]
                rh, rw = region.shape[:2]
                scale = self.min_face_px / bw
                size = (max(1, round(rw * scale)), max(1, round(rh * scale)))
                cv2 = _cv2()
                rgb = np.ascontiguousarray(cv2.resize(region, size, interpolation=cv2.INTER_CUBIC)[:, :, ::-1])
                sx, sy = size[0] / rw, size[1] / rh  # exact per-axis scale after rounding
            else:
                if full_rgb is None:
                    full_rgb = np.ascontiguousarray(image[:, :, ::-1])
                rgb, ox, oy, sx, sy = full_rgb, 0, 0, 1.0, 1.0
            # xyxy edges are exclusive; dlib rectangles are inclusive pixel bounds
            rect = dlib.rectangle(
                int(round((x0 - ox) * sx)), int(round((y0 - oy) * sy)),
                int(round((x1 - ox) * sx)) - 1, int(round((y1 - oy) * sy)) - 1,
            )
            if lm is None:
                shape = self._landmarks(rgb, rect)
            else:
                pts = [
                    dlib.point(int(round((px - ox) * sx)), int(round((py - oy) * sy)))
                    for px, py in lm[i]
                ]
                shape = dlib.full_object_detection(rect, pts)
            chips.append(dlib.get_face_chip(rgb, shape, size=_CHIP_SIZE, padding=_CHIP_PADDING))
        return chips


def _model_files(
    model_path: str | os.PathLike[str] | None, landmarks_path: str | os.PathLike[str] | None
) -> tuple[str | os.PathLike[str], str | os.PathLike[str]]:
    from ._models import model_path as _locate

    return (
        model_path if model_path is not None else _locate("face_recognition"),
        landmarks_path if landmarks_path is not None else _locate("shape_predictor_5"),
    )


# ---------------------------------------------------------------------------------------
# enrolment from images


class EnrollmentError(ValueError):
    """An image cannot be used for enrolment (unreadable, no face, several faces)."""

    def __init__(self, message: str, source: str | None = None) -> None:
        super().__init__(message if source is None else f"{source}: {message}")
        self.source = source
        self.reason = message


def _read_image(path: str | os.PathLike[str]) -> NDArray[np.uint8]:
    cv2 = _cv2()

    p = Path(path)
    if not p.exists():
        raise EnrollmentError("no such file", str(path))
    if p.is_dir():
        raise EnrollmentError("is a directory, not an image", str(path))
    try:
        data = np.fromfile(str(p), dtype=np.uint8)
    except OSError as exc:
        raise EnrollmentError(f"cannot read file ({exc.strerror or exc})", str(path)) from None
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise EnrollmentError("not a readable image (OpenCV cannot decode it)", str(path))
    return img


class EnrollmentDetector:
    """dlib HOG for enrolment photos: upsampled once for images under 1000 px, not above.

    Building a dlib detector costs about a second, so build this once and pass it to
    :func:`embed_single_face` for many images (the gallery's ``enroll_*`` methods do).
    """

    def __init__(self) -> None:
        self._by_upsample: dict[int, Any] = {}

    def detect(self, image: NDArray[np.uint8], roi: Any = None) -> Any:
        upsample = 0 if max(image.shape[:2]) >= 1000 else 1
        if upsample not in self._by_upsample:  # each dlib detector is built on first need
            from .detect import HogFaceDetector

            self._by_upsample[upsample] = HogFaceDetector(upsample=upsample)
        return self._by_upsample[upsample].detect(image, roi)


_DETECT_MAX_SIDE = 1600


def embed_single_face(
    image: NDArray[np.uint8] | str | os.PathLike[str],
    embedder: FaceEmbedder,
    detector: Any = None,
    *,
    source: str | None = None,
) -> NDArray[np.float64]:
    """The ``(128,)`` embedding of the one face in an enrolment image (array or file path).

    Raises :class:`EnrollmentError` (a ``ValueError``) that names the image when it cannot
    be read, has no face, or has more than one face. ``detector`` is any object with
    ``detect(image) -> detections with .xyxy``; by default an :class:`EnrollmentDetector`
    (build one and pass it when embedding many images). Images larger than 1600 px are
    searched for faces at 1600 px; the face is then embedded at full resolution.
    """
    if isinstance(image, (str, os.PathLike)):
        source = source or str(image)
        image = _read_image(image)
    else:
        try:
            _check_image(image)
        except (TypeError, ValueError) as exc:
            raise EnrollmentError(str(exc), source) from None
    h, w = image.shape[:2]
    factor = 1.0
    search = image
    if max(h, w) > _DETECT_MAX_SIDE:
        cv2 = _cv2()

        factor = _DETECT_MAX_SIDE / max(h, w)
        search = cv2.resize(image, (round(w * factor), round(h * factor)), interpolation=cv2.INTER_AREA)
    if detector is None:
        detector = EnrollmentDetector()
    boxes = np.asarray(detector.detect(search).xyxy, dtype=np.float64).reshape(-1, 4) / factor
    if boxes.shape[0] == 0:
        raise EnrollmentError("no face found", source)
    if boxes.shape[0] > 1:
        raise EnrollmentError(f"{boxes.shape[0]} faces found, enrolment needs exactly one", source)
    return embedder.embed(image, boxes)[0]


@dataclass(frozen=True)
class EnrollmentReport:
    """What :meth:`IdentityGallery.enroll_images` did for one person."""

    name: str
    added: int
    failures: tuple[EnrollmentError, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.failures


# ---------------------------------------------------------------------------------------
# the gallery


@dataclass(frozen=True)
class IdentityMatch:
    """The identity decided for one face.

    ``identity`` is the enrolled name, or ``None`` for "unknown" (nearest identity farther
    than the threshold, or an empty gallery). ``confidence`` is the confidence of *that
    outcome*: the identity's confidence when known, ``1 - best_confidence`` when unknown.
    ``best_identity`` / ``best_confidence`` / ``distance`` describe the nearest enrolled
    identity even when it was rejected (``None`` / 0.0 / inf for an empty gallery).
    """

    identity: str | None
    confidence: float
    distance: float
    best_identity: str | None
    best_confidence: float

    @property
    def known(self) -> bool:
        """True when the face was accepted as an enrolled identity (``identity`` is not None)."""
        return self.identity is not None


class GalleryFormatError(ValueError):
    """A gallery file is missing, not a gallery, of an unknown version, or inconsistent."""


class IdentityGallery:
    """Enrolled people and their face embeddings; decides who a face is.

    Parameters
    ----------
    threshold:
        Largest distance at which a face is accepted as an enrolled identity
        (default :data:`DEFAULT_MATCH_DISTANCE`, calibrated on data).
    confidence_scale:
        Width of the logistic confidence (default :data:`DEFAULT_CONFIDENCE_SCALE`).
    """

    def __init__(
        self,
        threshold: float = DEFAULT_MATCH_DISTANCE,
        confidence_scale: float = DEFAULT_CONFIDENCE_SCALE,
    ) -> None:
        self.threshold = threshold
        self.confidence_scale = confidence_scale
        self._samples: dict[str, NDArray[np.float64]] = {}
        self._count = 0  # embeddings in all (at most MAX_GALLERY_EMBEDDINGS)

    @property
    def threshold(self) -> float:
        """Largest embedding distance (Euclidean, dlib's 128-D space) at which a face is accepted
        as an identity; the confidence is 0.5 there (default :data:`DEFAULT_MATCH_DISTANCE`)."""
        return self._threshold

    @threshold.setter
    def threshold(self, value: float) -> None:
        self._threshold = check_number(value, "threshold")

    @property
    def confidence_scale(self) -> float:
        """Width (embedding distance units) of the logistic that turns a distance into a
        confidence: ``1 / (1 + exp((distance - threshold) / confidence_scale))``."""
        return self._confidence_scale

    @confidence_scale.setter
    def confidence_scale(self, value: float) -> None:
        self._confidence_scale = check_number(value, "confidence_scale")

    def __repr__(self) -> str:
        n = sum(len(s) for s in self._samples.values())
        return (
            f"IdentityGallery({len(self)} identities, {n} embeddings, threshold={self.threshold:g}, "
            f"confidence_scale={self.confidence_scale:g})"
        )

    # -- contents -------------------------------------------------------------------

    @property
    def names(self) -> tuple[str, ...]:
        """Enrolled identities, in enrolment order (the columns of :meth:`confidences`)."""
        return tuple(self._samples)

    def __len__(self) -> int:
        return len(self._samples)

    def __contains__(self, name: object) -> bool:
        return name in self._samples

    def samples(self, name: str) -> NDArray[np.float64]:
        """A copy of the embeddings ``(m, 128)`` enrolled for ``name``."""
        if name not in self._samples:
            raise KeyError(f"name: {name!r} is not enrolled (enrolled: {', '.join(self.names) or 'nobody'})")
        return self._samples[name].copy()

    def enroll(self, name: str, embeddings: Any) -> int:
        """Add embeddings ``(m, 128)`` (or one ``(128,)``) for ``name``; returns how many.

        Enrolling an existing name adds to its samples. The caller's array is copied.
        """
        name = check_identity(name, "name")
        emb = _check_embeddings(embeddings)
        if emb.shape[0] == 0:
            raise ValueError(f"embeddings: expected at least one embedding for {name!r}, got shape {emb.shape}")
        total = self._count + emb.shape[0]
        if total > MAX_GALLERY_EMBEDDINGS:
            raise ValueError(f"embeddings: a gallery holds at most {MAX_GALLERY_EMBEDDINGS} embeddings "
                             f"(MAX_GALLERY_EMBEDDINGS), these {emb.shape[0]} would make {total}")
        old = self._samples.get(name)
        self._samples[name] = emb if old is None else np.concatenate([old, emb])
        self._count = total
        return emb.shape[0]

    def remove(self, name: str) -> None:
        """Forget ``name`` and all its embeddings."""
        if name not in self._samples:
            raise KeyError(f"name: {name!r} is not enrolled")
        self._count -= len(self._samples.pop(name))

    def enroll_images(
        self,
        name: str,
        images: Iterable[NDArray[np.uint8] | str | os.PathLike[str]],
        embedder: FaceEmbedder,
        detector: Any = None,
        *,
        skip_errors: bool = False,
    ) -> EnrollmentReport:
        """Enrol ``name`` from images (arrays or paths), each holding exactly one face.

        With ``skip_errors=False`` the first bad image raises :class:`EnrollmentError` and
        nothing is enrolled; with ``True`` bad images are reported in the result and the
        good ones enrolled. Raises ``ValueError`` when no image was usable.
        """
        name = check_identity(name, "name")
        if isinstance(images, (str, os.PathLike, np.ndarray)):
            images = [images]
        if detector is None:
            detector = EnrollmentDetector()
        vecs: list[NDArray[np.float64]] = []
        failures: list[EnrollmentError] = []
        for k, img in enumerate(images):
            src = str(img) if isinstance(img, (str, os.PathLike)) else f"image {k}"
            try:
                vecs.append(embed_single_face(img, embedder, detector, source=src))
            except EnrollmentError as exc:
                if not skip_errors:
                    raise
                failures.append(exc)
        if not vecs:
            detail = "; ".join(str(f) for f in failures) or "no images given"
            raise EnrollmentError(f"no usable image to enrol {name!r} ({detail})")
        self.enroll(name, np.stack(vecs))
        return EnrollmentReport(name, len(vecs), tuple(failures))

    def enroll_folder(
        self,
        root: str | os.PathLike[str],
        embedder: FaceEmbedder,
        detector: Any = None,
        *,
        skip_errors: bool = False,
    ) -> list[EnrollmentReport]:
        """Enrol one person per sub-folder of ``root`` (folder name = identity name)."""
        root_p = Path(root)
        if not root_p.is_dir():
            raise FileNotFoundError(f"root: {str(root)!r} is not a directory")
        reports = []
        if detector is None:
            detector = EnrollmentDetector()
        people = sorted(p for p in root_p.iterdir() if p.is_dir())
        if not people:
            raise ValueError(f"root: {str(root)!r} has no sub-folder (one folder per person expected)")
        for person in people:
            files = sorted(p for p in person.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
            reports.append(self.enroll_images(person.name, files, embedder, detector, skip_errors=skip_errors))
        return reports

    # -- decisions -------------------------------------------------------------------

    def distances(self, embeddings: Any) -> NDArray[np.float64]:
        """``(n, K)``: distance of each query to the nearest sample of each identity."""
        q = _check_embeddings(embeddings)
        out = np.empty((q.shape[0], len(self._samples)), np.float64)
        for k, samples in enumerate(self._samples.values()):
            diff = q[:, None, :] - samples[None, :, :]
            out[:, k] = np.sqrt(np.einsum("nmd,nmd->nm", diff, diff)).min(axis=1)
        return out

    def _confidence(self, d: NDArray[np.float64]) -> NDArray[np.float64]:
        z = np.clip((d - self.threshold) / self.confidence_scale, -700.0, 700.0)
        return 1.0 / (1.0 + np.exp(z))

    def confidences(self, embeddings: Any, *, with_unknown: bool = False) -> NDArray[np.float64]:
        """``(n, K)`` confidence in [0, 1] that each query is each enrolled identity.

        With ``with_unknown=True`` an extra last column holds the confidence of
        "unknown", ``1 - max`` over the identities (1 for an empty gallery).
        Columns follow :attr:`names`.
        """
        c = self._confidence(self.distances(embeddings))
        if with_unknown:
            best = c.max(axis=1) if c.shape[1] else np.zeros(c.shape[0])
            c = np.concatenate([c, (1.0 - best)[:, None]], axis=1)
        return c

    def votes(self, embeddings: Any) -> NDArray[np.int64]:
        """``(n,)`` index into :attr:`names` of each query's accepted identity, ``-1`` = unknown.

        The tracker's "vote" observation (paper III-A counts one vote per frame); the soft
        alternative is :meth:`confidences`, where a stranger still adds small confidences.
        """
        d = self.distances(embeddings)
        if d.shape[1] == 0:
            return np.full(d.shape[0], -1, np.int64)
        k = np.argmin(d, axis=1)
        return np.where(d[np.arange(d.shape[0]), k] <= self.threshold, k, -1).astype(np.int64)

    def identify(self, embeddings: Any) -> list[IdentityMatch]:
        """One :class:`IdentityMatch` per query: nearest identity if within the threshold."""
        d = self.distances(embeddings)
        names = self.names
        out = []
        if not names:
            return [IdentityMatch(None, 1.0, math.inf, None, 0.0) for _ in range(d.shape[0])]
        c = self._confidence(d)
        for i in range(d.shape[0]):
            k = int(np.argmin(d[i]))
            dist, conf = float(d[i, k]), float(c[i, k])
            if dist <= self.threshold:
                out.append(IdentityMatch(names[k], conf, dist, names[k], conf))
            else:
                out.append(IdentityMatch(None, 1.0 - conf, dist, names[k], conf))
        return out

    # -- files -------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the gallery to ``path`` (a versioned ``.npz``; written atomically).

        ``path`` names the file; a missing parent directory raises ``FileNotFoundError`` and
        a path that is a directory (or any other failure to write there) an ``OSError``
        whose message names the path.
        """
        if not self._samples:
            raise ValueError("gallery: nothing to save, nobody is enrolled")
        names = list(self._samples)
        labels = np.concatenate([np.full(len(s), k, np.int64) for k, s in enumerate(self._samples.values())])
        emb = np.concatenate(list(self._samples.values()))
        target = Path(path)
        directory = target.parent if str(target.parent) else Path(".")
        if not directory.is_dir():
            raise FileNotFoundError(f"path: the directory {str(directory)!r} of {str(path)!r} does not exist")
        if target.is_dir():
            raise IsADirectoryError(f"path: {str(path)!r} is a directory; expected the gallery's file name "
                                    f"(e.g. {str(target / 'people.npz')!r})")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
        except OSError as exc:
            raise type(exc)(f"path: cannot write the gallery {str(path)!r}: {exc.strerror or exc}") from None
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(
                    fh,
                    format=np.array(GALLERY_FORMAT),
                    version=np.array(GALLERY_VERSION, np.int64),
                    embedder=np.array(_EMBEDDER_NAME),
                    names=np.array(names, dtype=str),
                    labels=labels,
                    embeddings=emb,
                    threshold=np.array(self.threshold),
                    confidence_scale=np.array(self.confidence_scale),
                )
            os.replace(tmp, target)
        except OSError as exc:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise type(exc)(f"path: cannot write the gallery {str(path)!r}: {exc.strerror or exc}") from None
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> IdentityGallery:
        """Read a gallery written by :meth:`save`; every field is checked."""
        p = Path(path)
        if p.is_dir():
            raise GalleryFormatError(f"{str(path)}: is a directory, expected a gallery file (.npz)")
        if not p.is_file():
            raise GalleryFormatError(f"{str(path)}: no such gallery file")
        if not zipfile.is_zipfile(p):
            raise GalleryFormatError(f"{str(path)}: not a gazesel identity gallery (not an .npz file)")
        try:
            data = _read_gallery_members(p)
        except _OverLimit as exc:
            raise GalleryFormatError(f"{str(path)}: {exc}") from None
        except (ValueError, OSError, EOFError, RuntimeError, NotImplementedError, zipfile.BadZipFile,
                zipfile.LargeZipFile, zlib.error) as exc:  # never MemoryError: the reader is bounded
            raise GalleryFormatError(f"{str(path)}: not a gazesel identity gallery ({_line(exc)})") from None

        def need(key: str) -> NDArray[Any]:
            if key not in data:
                raise GalleryFormatError(f"{str(path)}: not a gazesel identity gallery (no {key!r} field)")
            return data[key]

        fmt = need("format")
        if fmt.shape != () or str(fmt) != GALLERY_FORMAT:
            raise GalleryFormatError(f"{str(path)}: not a gazesel identity gallery (format {fmt!r})"[:200])
        version = need("version")
        if version.shape != () or version.dtype.kind not in "iu":
            raise GalleryFormatError(f"{str(path)}: bad version field {version!r}")
        if int(version) > GALLERY_VERSION:
            raise GalleryFormatError(
                f"{str(path)}: gallery format version {int(version)} is newer than this gazesel "
                f"understands ({GALLERY_VERSION}); upgrade gazesel"
            )
        if int(version) < 1:
            raise GalleryFormatError(f"{str(path)}: bad gallery format version {int(version)}")
        embedder = need("embedder")
        if str(embedder) != _EMBEDDER_NAME:
            raise GalleryFormatError(
                f"{str(path)}: embeddings come from {_line(repr(str(embedder)), 80)}, expected {_EMBEDDER_NAME!r}"
            )
        names, labels, emb = need("names"), need("labels"), need("embeddings")
        if names.ndim != 1 or names.dtype.kind != "U" or names.size == 0:
            raise GalleryFormatError(f"{str(path)}: 'names' must be a non-empty list of strings")
        if emb.ndim != 2 or emb.shape[1] != EMBEDDING_SIZE or emb.dtype.kind != "f":
            raise GalleryFormatError(
                f"{str(path)}: 'embeddings' must be float (m, {EMBEDDING_SIZE}), got {emb.dtype} {emb.shape}"
            )
        if not np.all(np.isfinite(emb)):
            raise GalleryFormatError(f"{str(path)}: 'embeddings' holds NaN or inf")
        if labels.shape != (emb.shape[0],) or labels.dtype.kind not in "iu":
            raise GalleryFormatError(
                f"{str(path)}: 'labels' must be {emb.shape[0]} integers, got {labels.dtype} {labels.shape}"
            )
        if labels.size and (labels.min() < 0 or labels.max() >= names.size):
            raise GalleryFormatError(f"{str(path)}: 'labels' index outside the {names.size} names")
        params = []
        for key in ("threshold", "confidence_scale"):
            v = need(key)
            if v.shape != () or v.dtype.kind not in "iuf":
                raise GalleryFormatError(f"{str(path)}: {key!r} must be one number, got {v.dtype} {v.shape}")
            params.append(float(v))
        try:
            gallery = cls(*params)
        except (TypeError, ValueError) as exc:
            raise GalleryFormatError(f"{str(path)}: {exc}") from None
        name_list = names.tolist()
        if len(set(name_list)) != names.size:
            raise GalleryFormatError(f"{str(path)}: 'names' has duplicates")
        # each identity's rows in file order, in one pass (not one scan of the labels per name)
        label_index = labels.astype(np.intp)
        counts = np.bincount(label_index, minlength=names.size)
        if counts.min() == 0:
            raise GalleryFormatError(f"{str(path)}: identity {name_list[int(np.argmin(counts))]!r} has no embeddings")
        order = np.argsort(label_index, kind="stable")
        groups = np.split(emb[order].astype(np.float64), np.cumsum(counts)[:-1])
        for name, rows in zip(name_list, groups, strict=True):
            try:
                gallery.enroll(name, rows)
            except (TypeError, ValueError) as exc:
                raise GalleryFormatError(f"{str(path)}: {exc}") from None
        return gallery
