"""Frames of a camera or a video file, for a robot's loop (:meth:`gazesel.robot.RobotLoop.run`)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["CaptureFrames"]


class CaptureFrames:
    """Frames of a camera (an ``int`` index) or a video file, for :meth:`gazesel.robot.RobotLoop.run`.

    Nothing opens at construction; :meth:`open` opens the OpenCV capture and reads the
    first frame (``size`` ``(width, height)``, ``fps`` are then known), iteration yields
    BGR frames ``(H, W, 3) uint8`` until the video ends or ``max_frames`` were given, and
    :meth:`close` (idempotent) releases it. A frame of another size than the first raises
    ``ValueError``.
    """

    def __init__(self, source: int | str | Path, *, max_frames: int | None = None) -> None:
        if isinstance(source, bool) or not isinstance(source, (int, str, Path)):
            raise TypeError(f"source: expected a camera index (int) or a video path, got {type(source).__name__}")
        if isinstance(source, int) and source < 0:
            raise ValueError(f"source: expected a camera index >= 0, got {source}")
        if max_frames is not None and (isinstance(max_frames, bool) or not isinstance(max_frames, int)
                                       or max_frames < 1):
            raise ValueError(f"max_frames: expected a positive integer or None, got {max_frames!r}")
        self.source = source
        self.is_camera = isinstance(source, int)
        self.max_frames = max_frames
        self.size: tuple[int, int] | None = None
        self.fps: float | None = None
        self.frames_read = 0
        self._cap: Any = None
        self._first: NDArray[np.uint8] | None = None

    def open(self) -> None:
        """Open the camera or the video and read its first frame (``size`` and ``fps`` are then
        known); a no-op when open. ``FileNotFoundError`` for a missing file, ``OSError`` when
        OpenCV cannot open it or it gives no frame."""
        if self._cap is not None:
            return
        if not isinstance(self.source, int) and not Path(self.source).is_file():
            raise FileNotFoundError(f"source: no such video file {str(self.source)!r}")
        from ._models import import_cv2

        cv2 = import_cv2()
        cap = cv2.VideoCapture(self.source if self.is_camera else str(self.source))
        if not cap.isOpened():
            cap.release()
            what = f"camera {self.source}" if self.is_camera else f"video {str(self.source)!r}"
            raise OSError(f"source: cannot open {what}")
        ok, frame = cap.read()
        if not ok:
            cap.release()
            raise OSError(f"source: {self.source!r} gave no frame")
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and math.isfinite(fps) and fps > 0 else None
        self.size = (int(frame.shape[1]), int(frame.shape[0]))
        self._cap, self._first = cap, frame

    def close(self) -> None:
        """Release the capture (idempotent)."""
        if self._cap is not None:
            self._cap.release()
        self._cap, self._first = None, None

    def __enter__(self) -> CaptureFrames:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __iter__(self) -> Iterator[NDArray[np.uint8]]:
        self.open()
        while self._cap is not None:
            if self.max_frames is not None and self.frames_read >= self.max_frames:
                return
            if self._first is not None:
                frame, self._first = self._first, None
            else:
                ok, frame = self._cap.read()
                if not ok:
                    return
            size = self.size
            if size is not None and (frame.shape[1], frame.shape[0]) != size:
                raise ValueError(f"source: frame {self.frames_read} is {frame.shape[1]}x{frame.shape[0]}, "
                                 f"the first was {size[0]}x{size[1]}")
            self.frames_read += 1
            yield frame
