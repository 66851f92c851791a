"""What a selected robot does for the person who selected it (paper III-D, Fig. 1).

1. **Speech** (:class:`Speaker`): say the person's name, with espeak-ng or pyttsx3 when
   present and a silent fallback otherwise. Every call returns a :class:`SpeechResult`
   that says which engine was used and whether anything was audible; ``wav_path=``
   writes a WAV instead of playing (espeak-ng ``-w``, pyttsx3 ``save_to_file``). The
   silent engine writes a *tone* WAV (a 440 Hz beep per word) and says so
   (``wav_content="tone"``): a file for pipelines and tests, never passed off as speech.
2. **Visual** (:func:`draw_selection`): the selected face in a green box with the name,
   drawn with OpenCV on a copy of the BGR frame (or into ``out=``).
3. **Movement**: :class:`~gazesel.hw.approach.ApproachController`;
   :class:`SelectionFeedback` ties the three to one robot and the selections it receives.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import time
import wave
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._validate import check_count, check_int, check_number
from .approach import ApproachCommand, ApproachController, ApproachState
from .base import DriveCommand, Robot

__all__ = [
    "ENGINES",
    "SpeechResult",
    "Speaker",
    "draw_selection",
    "SELECTED_COLOR_BGR",
    "FeedbackStep",
    "SelectionFeedback",
]

ENGINES = ("espeak-ng", "pyttsx3", "silent")
"""The speech engines a :class:`Speaker` can use, besides ``"auto"``."""
SELECTED_COLOR_BGR = (0, 255, 0)
"""Colour (OpenCV BGR) of the selected person's box in :func:`draw_selection`."""


@dataclass(frozen=True)
class SpeechResult:
    """The outcome of :meth:`Speaker.say`.

    ``engine`` is the engine that ran; ``audible`` is True only when sound was sent to
    the audio device; ``wav_path`` is the file written (or ``None``) and
    ``wav_content`` is ``"speech"`` (a synthesiser's output) or ``"tone"`` (the silent
    engine's placeholder).
    """

    text: str
    engine: str
    audible: bool
    wav_path: Path | None = None
    wav_content: str | None = None


def _write_tone_wav(path: Path, text: str, rate: int = 16000) -> None:
    """A 440 Hz beep of 0.15 s per word, 0.05 s apart: a stand-in, not speech."""
    words = max(1, len(text.split()))
    beep = np.sin(2 * np.pi * 440.0 * np.arange(int(0.15 * rate)) / rate) * 0.3
    gap = np.zeros(int(0.05 * rate))
    signal = np.concatenate([np.concatenate([beep, gap]) for _ in range(words)])
    pcm = (signal * 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm.tobytes())


class Speaker:
    """Text to speech with an honest fallback.

    ``engine``: ``"auto"`` (espeak-ng if on PATH, else pyttsx3 if installed, else
    silent), or one of :data:`ENGINES`; asking for an engine that is missing raises
    ``RuntimeError`` at the first :meth:`say` (never silently downgraded).
    ``rate_wpm`` is the speaking rate in words per minute; ``voice`` an engine voice
    name; ``timeout`` (s) bounds a WAV synthesis. Nothing is probed at construction.
    """

    def __init__(self, engine: str = "auto", *, voice: str | None = None, rate_wpm: int = 160,
                 timeout: float = 20.0, espeak_command: str = "espeak-ng") -> None:
        if engine != "auto" and engine not in ENGINES:
            raise ValueError(f"engine: expected 'auto' or one of {ENGINES}, got {engine!r}")
        self.requested_engine = engine
        self.voice = voice
        self.rate_wpm = check_int(rate_wpm, "rate_wpm", 40, 500)
        self.timeout = check_number(timeout, "timeout", unit="seconds")
        self.espeak_command = espeak_command
        self._engine: str | None = None
        self._pyttsx3: Any = None
        self._procs: list[subprocess.Popen[bytes]] = []
        self.history: list[SpeechResult] = []

    @property
    def engine(self) -> str:
        """The engine in use (resolved at first use)."""
        if self._engine is None:
            self._engine = self._resolve()
        return self._engine

    def _resolve(self) -> str:
        have_espeak = shutil.which(self.espeak_command) is not None
        have_pyttsx3 = importlib.util.find_spec("pyttsx3") is not None
        req = self.requested_engine
        if req == "auto":
            return "espeak-ng" if have_espeak else "pyttsx3" if have_pyttsx3 else "silent"
        if req == "espeak-ng" and not have_espeak:
            raise RuntimeError(f"Speaker: engine 'espeak-ng' requested but {self.espeak_command!r} is not on PATH")
        if req == "pyttsx3" and not have_pyttsx3:
            raise RuntimeError("Speaker: engine 'pyttsx3' requested but it is not installed (pip install pyttsx3)")
        return req

    def say(self, text: str, *, wav_path: str | Path | None = None, wait: bool = False) -> SpeechResult:
        """Say *text* (or write it to ``wav_path``). Playback does not block unless ``wait``."""
        if not isinstance(text, str):
            raise TypeError(f"text: expected a str, got {type(text).__name__}")
        engine = self.engine
        path = None if wav_path is None else Path(wav_path)
        if engine == "espeak-ng":
            cmd = [self.espeak_command, "-s", str(self.rate_wpm)]
            if self.voice:
                cmd += ["-v", self.voice]
            if path is not None:
                cmd += ["-w", str(path)]
            cmd += ["--", text]
            if path is not None or wait:
                subprocess.run(cmd, check=True, timeout=self.timeout, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            else:
                self._reap()
                self._procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            result = SpeechResult(text, engine, path is None, path, "speech" if path is not None else None)
        elif engine == "pyttsx3":
            if self._pyttsx3 is None:
                import pyttsx3

                self._pyttsx3 = pyttsx3.init()
                self._pyttsx3.setProperty("rate", self.rate_wpm)
                if self.voice:
                    self._pyttsx3.setProperty("voice", self.voice)
            if path is not None:
                self._pyttsx3.save_to_file(text, str(path))
            else:
                self._pyttsx3.say(text)
            self._pyttsx3.runAndWait()
            result = SpeechResult(text, engine, path is None, path, "speech" if path is not None else None)
        else:
            if path is not None:
                _write_tone_wav(path, text)
            result = SpeechResult(text, "silent", False, path, "tone" if path is not None else None)
        self.history.append(result)
        return result

    def _reap(self) -> None:
        self._procs = [p for p in self._procs if p.poll() is None]

    def close(self) -> None:
        """Wait (bounded) for speech still playing; idempotent."""
        for p in self._procs:
            try:
                p.wait(timeout=self.timeout)
            except subprocess.TimeoutExpired:
                p.kill()
        self._procs = []

    def __enter__(self) -> Speaker:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _check_frame(frame: Any, name: str) -> np.ndarray:
    if not isinstance(frame, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array (H, W, 3) uint8 BGR, got {type(frame).__name__}")
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"{name}: expected an array (H, W, 3) of uint8 (BGR), "
                         f"got dtype {frame.dtype} shape {frame.shape}")
    return frame


def draw_selection(frame: np.ndarray, box: Any, name: str, *, color: tuple[int, int, int] = SELECTED_COLOR_BGR,
                   thickness: int = 2, font_scale: float = 0.6, out: np.ndarray | None = None) -> np.ndarray:
    """Draw the selected face: a box ``(x0, y0, x1, y1)`` (pixels, xyxy) and the name.

    Returns a new image; the caller's ``frame`` is never modified unless it is passed as
    ``out`` (``out`` must have the frame's shape and dtype; the drawing goes there and it
    is returned). The label sits above the box, or inside it at the top of the image.
    """
    import cv2

    img = _check_frame(frame, "frame")
    b = np.asarray(box, dtype=np.float64)
    if b.shape != (4,) or not np.all(np.isfinite(b)):
        raise ValueError(f"box: expected 4 finite numbers (x0, y0, x1, y1) in pixels, got {box!r}")
    if b[2] <= b[0] or b[3] <= b[1]:
        raise ValueError(f"box: expected x1 > x0 and y1 > y0, got {box!r}")
    if not isinstance(name, str):
        raise TypeError(f"name: expected a str, got {type(name).__name__}")
    thickness = check_count(thickness, "thickness")
    if out is None:
        canvas = img.copy()
    else:
        _check_frame(out, "out")
        if out.shape != img.shape:
            raise ValueError(f"out: expected shape {img.shape}, got {out.shape}")
        if not out.flags.c_contiguous or not out.flags.writeable:
            raise ValueError("out: expected a writeable C-contiguous array (OpenCV draws in place)")
        if out is not img:
            np.copyto(out, img)
        canvas = out
    x0, y0, x1, y1 = (int(round(v)) for v in b)
    cv2.rectangle(canvas, (x0, y0), (x1, y1), color, thickness, lineType=cv2.LINE_AA)
    if name:
        font = cv2.FONT_HERSHEY_SIMPLEX
        (tw, th), base = cv2.getTextSize(name, font, font_scale, 1)
        ty = y0 - 4 if y0 - th - base - 4 >= 0 else y0 + th + 4
        top = ty - th - 2
        cv2.rectangle(canvas, (x0, top), (x0 + tw + 4, ty + base), color, cv2.FILLED)
        cv2.putText(canvas, name, (x0 + 2, ty), font, font_scale, (0, 0, 0), 1, cv2.LINE_AA)
    return canvas


@dataclass(frozen=True)
class FeedbackStep:
    """One :meth:`SelectionFeedback.update`: the person the robot acts for (``None``: nobody;
    while an engaged controller holds, the person it is engaged with), what was said (if
    anything), the controller's decision and the command the robot applied."""

    identity: Hashable | None
    speech: SpeechResult | None
    approach: ApproachCommand
    applied: DriveCommand


class SelectionFeedback:
    """Speech, approach and overlay of one robot, driven by the selections it receives.

    ``names`` maps identities to the names to speak (default: ``str(identity)``);
    ``announce`` formats what is said (default: the name, as in the paper). When the
    selected identity changes the robot says it once and the controller starts a new
    approach; when deselected, the robot stops (or, with the controller's ``return_home``,
    goes back). A controller that is engaged (``engage_hold`` / ``switch_hold``: it arrived
    at the person who selected it) decides itself when to follow a change: while it holds
    (state ``HOLDING``) :attr:`identity` stays the person it is engaged with and nothing is
    said. ``bumped=None`` in :meth:`update` reads the robot's bumper.
    """

    def __init__(self, robot: Robot, *, speaker: Speaker | None = None,
                 controller: ApproachController | None = None,
                 names: Mapping[Hashable, str] | Callable[[Hashable], str] | None = None,
                 announce: str = "{name}") -> None:
        if not isinstance(robot, Robot):
            raise TypeError(f"robot: expected a gazesel.hw Robot, got {type(robot).__name__}")
        self.robot = robot
        self.speaker = speaker if speaker is not None else Speaker("auto")
        self.controller = controller if controller is not None else ApproachController()
        self._names = names
        self.announce = announce
        self.identity: Hashable | None = None

    def name_of(self, identity: Hashable) -> str:
        """The name to say and draw for ``identity``: from ``names`` (a mapping or a function),
        else ``str(identity)``."""
        if self._names is None:
            return str(identity)
        if callable(self._names) and not isinstance(self._names, Mapping):
            return str(self._names(identity))
        return str(self._names.get(identity, identity))

    def update(self, identity: Hashable | None, *, robot_pose: Any = None, face: Any = None,
               person: Any = None, bumped: bool | None = None, now: float | None = None) -> FeedbackStep:
        """One control step for the selection ``identity`` this robot holds (``None``: not selected).

        A new identity starts a new approach and says its name once (unless an engaged
        controller holds, see the class); then the controller's command is sent to the robot.
        ``face`` is the person's face ``(dx, dy)`` in the robot frame (m, x forward, y left)
        when in view, ``person`` their world ``(x, y)`` (m) and ``robot_pose`` this robot's
        world ``(x, y, yaw)`` (m, m, rad), needed when the face is not in view (Eq 7).
        ``bumped`` defaults to the robot's bumper sensors (read every step: a robot that goes
        home after a withdrawal stops where it bumps). ``now`` (s, a
        monotonic clock; default :func:`time.monotonic`) times the controller's
        ``return_delay`` and ``engage_hold``.
        """
        t = time.monotonic() if now is None else now
        if identity != self.identity and self.controller.engaged is None:
            self.controller.reset()  # a new person (or none): a new approach, bump and arrival cleared
        if bumped is None:
            bumped = self.robot.read_sensors().bumped  # also deselected: a robot going home stops on a bump
        cmd = self.controller.update(robot_pose, face=face, person=person, selected=identity is not None,
                                     identity=identity, bumped=bool(bumped), now=t)
        speech = None
        if cmd.state is not ApproachState.HOLDING and identity != self.identity:
            self.identity = identity
            if identity is not None:
                speech = self.speaker.say(self.announce.format(name=self.name_of(identity)))
        applied = self.robot.drive(cmd.v, cmd.omega)
        return FeedbackStep(self.identity, speech, cmd, applied)

    def halt(self) -> FeedbackStep:
        """Stop the robot now, whatever the controller would do (no way home, no hold): for
        shutting down. The controller is reset and :attr:`identity` cleared."""
        self.controller.reset()
        self.identity = None
        applied = self.robot.drive(0.0, 0.0)
        return FeedbackStep(None, None, ApproachCommand(0.0, 0.0, ApproachState.IDLE), applied)

    def overlay(self, frame: np.ndarray, box: Any, out: np.ndarray | None = None) -> np.ndarray:
        """The frame with the selected face boxed and named (a copy unless ``out``)."""
        if self.identity is None:
            img = _check_frame(frame, "frame")
            if out is None:
                return img.copy()
            _check_frame(out, "out")
            if out is not img:
                np.copyto(out, img)
            return out
        return draw_selection(frame, box, self.name_of(self.identity), out=out)
