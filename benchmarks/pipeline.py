"""Per-robot pipeline: throughput (default), per-stage times (``--stages``) and tracking accuracy (``--accuracy``).

Throughput: two 640x480 clips with 3 moving faces (90 px and 52 px wide, the second a face
at working distance), each run through the library call (``Perception.process`` on decoded
frames), through ``gazesel track --json`` end to end (decode and JSON included, the gaps
between its output lines) and through ``gazesel robot --video CLIP --rate 0`` reporting to a
local ``gazesel serve`` over Zenoh on 127.0.0.1 (both started and stopped by the benchmark;
a frame's time is the gap between consecutive reports' robot stamps, as the server recorded
them), with and without a gallery, beside the naive pipeline in the same run; every row gives
mean, fps, p99 and max first, then p50 and p90, the speed-up over the naive row, and the
machine's load.

    .venv/bin/python benchmarks/pipeline.py [--frames 300] [--sizes 90 52] [--repeat 2] [--no-robot]

Stages (``--stages``): one run at 640x480 with 3 faces (enrolled face crops composited over a real photo
without people, moving a little every frame) times, in steady state (every track confirmed
and its identity window full), the default ``Perception``, the paper-style naive pipeline
(full-frame detection and an embedding for every face every frame,
``gazesel.methods.PAPER``) and each stage alone, and prints medians side by side.

    .venv/bin/python benchmarks/pipeline.py --stages [--frames 200] [--naive-frames 20]

Head pose by face size (``--head-pose``): yaw error (mean, median, p90) and detection rate at
each ``--sizes`` on the throughput clips (against the same crop at its native 150 px), on the
AFLW2000-3D subset scaled to those sizes (against its labels) and on the BIWI frame.

    .venv/bin/python benchmarks/pipeline.py --head-pose [--frames 120] [--sizes 90 52]

Accuracy: synthetic sequences with known identities (people entering, crossing, leaving)
score both pipelines with the paper's Table VIII protocol (a frame succeeds when every
visible face is reported, confirmed, with its right identity), identity switches, track
fragmentation and frames to confirm / to drop; the real videos of ``../shared/data`` give
continuity and identity-switch counts (they have no labels).

    .venv/bin/python benchmarks/pipeline.py --accuracy

Data: ``../shared/data`` next to the repository (dlib's ``examples/johns`` identity crops,
``examples/faces/dogs.jpg`` as a background without people, the videos). The synthetic
helpers (:func:`load_people`, :func:`scenario`, :func:`render`, :func:`evaluate`) are also
used by ``tests/test_pipeline_data.py``.
"""

from __future__ import annotations

import argparse
import ast
import math
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data"
JOHNS = Path("dlib/examples/johns")
BACKGROUND = Path("dlib/examples/faces/dogs.jpg")
WIDTH, HEIGHT = 640, 480


# ----------------------------------------------------------------------------- synthetic data


def _cv2() -> Any:
    import cv2

    return cv2


def load_people(data: Path = DATA) -> dict[str, list[np.ndarray]]:
    """``{name: [crops]}``: dlib's identity crops (150x150 BGR), sorted by file name."""
    cv2 = _cv2()
    root = data / JOHNS
    people = {}
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        crops = [cv2.imread(str(f)) for f in sorted(d.glob("*.jpg"))]
        people[d.name] = [c for c in crops if c is not None]
    return people


def load_background(data: Path = DATA, size: tuple[int, int] = (WIDTH, HEIGHT)) -> np.ndarray:
    cv2 = _cv2()
    img = cv2.imread(str(data / BACKGROUND))
    if img is None:
        raise FileNotFoundError(f"background image {data / BACKGROUND} not found")
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def paste(image: np.ndarray, crop: np.ndarray, cx: float, cy: float, size: int) -> tuple[float, float, float, float]:
    """Composite ``crop`` scaled to ``size`` px, centred at ``(cx, cy)``, with a soft oval edge.

    Modifies ``image`` in place (the caller's own canvas) and returns the ground-truth box
    (the pasted square, clipped to the image).
    """
    cv2 = _cv2()
    c = cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32)
    yy, xx = np.mgrid[0:size, 0:size]
    r = np.hypot((xx - size / 2) / (size * 0.5), (yy - size / 2) / (size * 0.55))
    alpha = np.clip((1.0 - r) / 0.15, 0.0, 1.0)[..., None]
    x0, y0 = int(round(cx - size / 2)), int(round(cy - size / 2))
    h, w = image.shape[:2]
    ix0, iy0, ix1, iy1 = max(x0, 0), max(y0, 0), min(x0 + size, w), min(y0 + size, h)
    if ix1 <= ix0 or iy1 <= iy0:
        return (0.0, 0.0, 0.0, 0.0)
    sub = (slice(iy0 - y0, iy1 - y0), slice(ix0 - x0, ix1 - x0))
    region = image[iy0:iy1, ix0:ix1].astype(np.float32)
    a = alpha[sub]
    image[iy0:iy1, ix0:ix1] = np.clip(a * c[sub] + (1 - a) * region, 0, 255).astype(np.uint8)
    return (float(ix0), float(iy0), float(ix1), float(iy1))


@dataclass(frozen=True)
class Actor:
    """A person in a synthetic sequence: ``path(frame) -> (cx, cy, size)`` or ``None`` (absent)."""

    name: str
    crop: np.ndarray
    path: Callable[[int], tuple[float, float, int] | None]


def _linear(f0: int, f1: int, p0: tuple[float, float], p1: tuple[float, float], size: int,
            wobble: float = 0.0) -> Callable[[int], tuple[float, float, int] | None]:
    def path(f: int) -> tuple[float, float, int] | None:
        if not f0 <= f < f1:
            return None
        u = (f - f0) / max(f1 - f0 - 1, 1)
        x = p0[0] + (p1[0] - p0[0]) * u + wobble * math.sin(0.31 * f)
        y = p0[1] + (p1[1] - p0[1]) * u + wobble * math.cos(0.23 * f)
        return (x, y, size)

    return path


def scenario(name: str, people: dict[str, list[np.ndarray]], probe: int = -1,
             frames: int | None = None) -> tuple[list[Actor], int]:
    """``(actors, n_frames)`` of a named synthetic sequence; each actor shows crop ``probe``.

    * ``static3`` — three people in view throughout, moving a few pixels (the benchmark and
      the paper's Table VIII set-up);
    * ``enter_cross_leave`` — A and B enter from opposite sides and cross (their search areas
      overlap as they pass), C enters later, A leaves, B leaves;
    * ``swap`` — two people exchange places quickly, their paths 1.2 face heights apart;
    * ``pass_in_front`` — one person walks in front of another, hiding them for a while,
      and both go on (the hidden one's track is lost and must come back with its identity);
    * ``distance3`` — three people at working distance (faces 52 px wide, about 1.5-2 m from a
      640x480 60-degree camera), drifting and wobbling (:func:`working_actors`).
    """
    names = list(people)
    crop = {n: people[n][probe] for n in names}
    s = 110
    if name == "static3":
        n = frames or 150
        actors = [
            Actor(names[0], crop[names[0]], _linear(0, n, (150, 200), (160, 210), s, 3.0)),
            Actor(names[1], crop[names[1]], _linear(0, n, (320, 250), (310, 240), s, 3.0)),
            Actor(names[2], crop[names[2]], _linear(0, n, (490, 210), (480, 220), s, 3.0)),
        ]
        return actors, n
    if name == "enter_cross_leave":
        n = frames or 240
        actors = [
            Actor(names[0], crop[names[0]], _linear(0, 200, (70, 150), (600, 160), s, 1.0)),
            Actor(names[1], crop[names[1]], _linear(10, 230, (580, 290), (60, 300), s, 1.0)),
            Actor(names[3], crop[names[3]], _linear(60, n, (320, 400 - 10), (330, 390), 100, 2.0)),
        ]
        return actors, n
    if name == "swap":
        n = frames or 150
        actors = [
            Actor(names[2], crop[names[2]], _linear(0, n, (140, 170), (500, 170), s, 0.0)),
            Actor(names[4], crop[names[4]], _linear(0, n, (500, 300), (140, 300), s, 0.0)),
        ]
        return actors, n
    if name == "pass_in_front":
        n = frames or 180
        actors = [
            Actor(names[1], crop[names[1]], _linear(0, n, (120, 240), (520, 250), s, 1.0)),
            Actor(names[3], crop[names[3]], _linear(0, n, (520, 230), (120, 240), s + 10, 1.0)),
        ]
        return actors, n
    if name == "distance3":
        n = frames or 150
        return working_actors(people, 52, frames=n, probe=probe), n
    raise ValueError(f"scenario: unknown name {name!r}; expected one of {SCENARIOS}")


SCENARIOS = ("static3", "enter_cross_leave", "swap", "pass_in_front", "distance3")


def working_actors(people: dict[str, list[np.ndarray]], face_px: int, wobble: float = 4.0,
                   frames: int = 300, probe: int = -1) -> list[Actor]:
    """Three people in view throughout, each drifting about 50 px over ``frames`` frames and
    wobbling by ``wobble`` px, faces ``face_px`` wide (the throughput clips: 90 px, and 52 px,
    a face at 1.5-2 m from a 640x480 60-degree camera)."""
    names = list(people)
    c = {n: people[n][probe] for n in names}
    return [
        Actor(names[0], c[names[0]], _linear(0, frames, (150, 200), (200, 230), face_px, wobble)),
        Actor(names[1], c[names[1]], _linear(0, frames, (320, 250), (290, 220), face_px, wobble)),
        Actor(names[2], c[names[2]], _linear(0, frames, (490, 210), (450, 260), face_px, wobble)),
    ]


def write_clip(path: Path, actors: Sequence[Actor], background: np.ndarray, frames: int, fps: float = 30.0) -> Path:
    """Render ``actors`` over ``background`` into an mp4 file (mp4v) of ``frames`` frames."""
    cv2 = _cv2()
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (background.shape[1], background.shape[0]))
    if not w.isOpened():
        raise OSError(f"cannot write a video to {path}")
    for img, _ in render(actors, background, frames):
        w.write(img)
    w.release()
    return path


def render(actors: Sequence[Actor], background: np.ndarray, n_frames: int) -> Iterator[tuple[np.ndarray, dict[str, tuple]]]:
    """Frames and their ground truth ``{name: box}``.

    Actors are drawn in order, later ones in front. A face counts as visible when at least
    80% of it is inside the image and at most 30% of it is hidden behind faces in front.
    """
    for f in range(n_frames):
        img = background.copy()
        drawn = []
        for a in actors:
            p = a.path(f)
            if p is None:
                continue
            cx, cy, size = p
            drawn.append((a.name, paste(img, a.crop, cx, cy, int(size)), float(size) ** 2))
        truth = {}
        for i, (name, box, full) in enumerate(drawn):
            area = (box[2] - box[0]) * (box[3] - box[1])
            hidden = 0.0
            for _, other, _ in drawn[i + 1:]:
                w = min(box[2], other[2]) - max(box[0], other[0])
                h = min(box[3], other[3]) - max(box[1], other[1])
                hidden += max(w, 0.0) * max(h, 0.0)
            if area >= 0.8 * full and hidden <= 0.3 * full:
                truth[name] = box
        yield img, truth


def build_gallery(people: dict[str, list[np.ndarray]], background: np.ndarray, enroll: Sequence[int],
                  embedder: Any = None, detector: Any = None) -> Any:
    """A gallery of every person from their crops ``enroll``, each composited on the background."""
    from gazesel.vision import FaceEmbedder, HogFaceDetector, IdentityGallery

    embedder = embedder or FaceEmbedder()
    detector = detector or HogFaceDetector(upsample=1)
    gallery = IdentityGallery()
    for name, crops in people.items():
        vecs = []
        for i in enroll:
            img = background.copy()
            paste(img, crops[i], WIDTH / 2, HEIGHT / 2, 120)
            det = detector.detect(img)
            if len(det) != 1:
                continue
            vecs.append(embedder.embed(img, det.xyxy)[0])
        if vecs:
            gallery.enroll(name, np.stack(vecs))
    return gallery


# ----------------------------------------------------------------------------- evaluation


def _inside(box: Sequence[float], truth: Sequence[float]) -> bool:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return truth[0] <= cx <= truth[2] and truth[1] <= cy <= truth[3]


@dataclass
class Score:
    frames: int = 0
    success: int = 0
    settled_frames: int = 0
    settled_success: int = 0
    switches: int = 0
    fragments: int = 0
    confirm_frames: list[int] | None = None
    drop_frames: list[int] | None = None
    false_faces: int = 0
    ms_per_frame: list[float] | None = None
    ok_frames: list[bool] | None = None
    dropped: int | None = None

    def row(self) -> dict[str, Any]:
        med = lambda v: statistics.median(v) if v else float("nan")  # noqa: E731
        return {
            "frame success %": 100.0 * self.success / max(self.frames, 1),
            "settled success %": 100.0 * self.settled_success / max(self.settled_frames, 1),
            "id switches": self.switches,
            "fragments": self.fragments,
            "frames to confirm (median)": med(self.confirm_frames or []),
            "frames to drop (median)": med(self.drop_frames or []),
            "false faces": self.false_faces,
            "ms/frame (median)": med(self.ms_per_frame or []),
            **({} if self.dropped is None else {"frames dropped": self.dropped}),
        }


class _Scorer:
    """The scoring of :func:`evaluate`, one frame at a time: ``add(f, truth, out)`` scores the
    output ``out`` (a ``PerceptionFrame`` or ``None``: nothing known yet) against frame ``f``'s truth."""

    def __init__(self, settle: int) -> None:
        self.sc = Score(confirm_frames=[], drop_frames=[], ms_per_frame=[], ok_frames=[])
        self.settle = settle
        self.visible_since: dict[str, int] = {}
        self.last_identity: dict[str, Any] = {}
        self.track_of: dict[str, int] = {}
        self.confirmed_at: set[str] = set()
        self.left_at: dict[int, int] = {}  # track id -> frame its person left
        self.seen_removed: set[int] = set()  # outputs already counted (a live camera repeats them)

    def add(self, f: int, truth: dict[str, tuple], out: Any) -> None:
        sc = self.sc
        for name in list(self.visible_since):
            if name not in truth:
                del self.visible_since[name]
                self.confirmed_at.discard(name)
                if name in self.track_of:
                    self.left_at[self.track_of.pop(name)] = f
        for name in truth:
            self.visible_since.setdefault(name, f)
        faces = () if out is None else out.faces
        if out is not None and id(out) not in self.seen_removed:
            self.seen_removed.add(id(out))
            for t in out.update.removed:
                if t.id in self.left_at:
                    sc.drop_frames.append(f - self.left_at.pop(t.id))
        ok = True
        used: set[int] = set()
        for name, box in truth.items():
            mine = [x for x in faces if x.confirmed and _inside(x.box, box)]
            right = [x for x in mine if x.identity == name]
            if len(right) != 1 or len(mine) != 1:
                ok = False
            if mine:
                x = mine[0]
                used.add(x.track)
                if name in self.track_of and self.track_of[name] != x.track:
                    sc.fragments += 1
                self.track_of[name] = x.track
                if x.identity is not None:
                    if name in self.last_identity and self.last_identity[name] != x.identity:
                        sc.switches += 1
                    self.last_identity[name] = x.identity
                if x.identity == name and name not in self.confirmed_at:
                    self.confirmed_at.add(name)
                    sc.confirm_frames.append(f - self.visible_since[name])
        for x in faces:
            if x.confirmed and x.track not in used:
                sc.false_faces += 1
                if x.identity is not None:
                    ok = False
        sc.frames += 1
        sc.success += ok
        sc.ok_frames.append(bool(ok))
        if all(f - s >= self.settle for s in self.visible_since.values()):
            sc.settled_frames += 1
            sc.settled_success += ok


def evaluate(perception: Any, frames: Iterator[tuple[np.ndarray, dict[str, tuple]]], settle: int = 10,
             paced: float | None = None, camera: float | None = None) -> Score:
    """Score a pipeline on frames with ground truth (the Table VIII protocol and more).

    A frame succeeds when every visible person is reported by exactly one confirmed face
    whose box centre lies in the person's box and whose identity is theirs, and no
    confirmed face carries a wrong identity. *Settled* frames are those where everyone
    visible has been visible for at least ``settle`` frames. An identity switch is a change
    of the identity reported for a person (ignoring frames without one); a fragment is a
    new track id for a person already tracked in the same visible stretch. ``paced`` (fps):
    give the frames no faster than a camera at that rate would (for pipelines with workers).

    ``camera`` (fps): a live camera in wall-clock time, as a robot has it. Frame ``f`` is
    captured at ``f / camera`` s; whenever the pipeline is free it takes the newest frame
    captured (the frames it was too slow for are dropped, as a camera driver drops them), and
    every captured frame is scored by the newest output finished by its capture time (what
    the robot knows, and reports, at that moment; nothing before the first output). Both an
    in-process pipeline, which holds frames while it searches and embeds, and a worker
    pipeline, whose results come later, are judged by the same clock.
    """
    if camera:
        return _evaluate_live(perception, list(frames), settle, camera)
    score = _Scorer(settle)
    next_t = time.perf_counter()
    for f, (img, truth) in enumerate(frames):
        if paced:
            time.sleep(max(0.0, next_t - time.perf_counter()))
            next_t = max(next_t + 1.0 / paced, time.perf_counter() - 1.0)
        t0 = time.perf_counter()
        out = perception.process(img)
        assert score.sc.ms_per_frame is not None
        score.sc.ms_per_frame.append(1e3 * (time.perf_counter() - t0))
        score.add(f, truth, out)
    return score.sc


def live_outputs(perception: Any, images: Sequence[np.ndarray], fps: float
                 ) -> tuple[list[Any], list[float], int]:
    """Run ``perception`` on ``images`` as a live camera at ``fps`` gives them (wall clock).

    Frame ``f`` is captured at ``f / fps`` s after the start; whenever the pipeline is free it
    takes the newest frame captured, dropping those it was too slow for. Returns, for every
    captured frame, the newest output finished by its capture time (``None`` before the
    first), the milliseconds of every ``process`` call, and how many frames were dropped."""
    finished: list[tuple[float, Any]] = []  # (time the output was ready, output), in order
    ms: list[float] = []
    dropped = 0
    start = time.perf_counter()
    taken = -1
    while taken < len(images) - 1:
        now = time.perf_counter() - start
        newest = min(int(now * fps), len(images) - 1)
        if newest <= taken:
            time.sleep(max(0.0, (taken + 1) / fps - now))
            continue
        dropped += newest - taken - 1
        taken = newest
        t0 = time.perf_counter()
        out = perception.process(images[newest])
        t1 = time.perf_counter()
        ms.append(1e3 * (t1 - t0))
        finished.append((t1 - start, out))
    known: list[Any] = []
    k = -1
    for f in range(len(images)):
        while k + 1 < len(finished) and finished[k + 1][0] <= f / fps:
            k += 1
        known.append(finished[k][1] if k >= 0 else None)
    return known, ms, dropped


def _evaluate_live(perception: Any, frames: list[tuple[np.ndarray, dict[str, tuple]]], settle: int,
                   fps: float) -> Score:
    """:func:`evaluate` with ``camera=fps``."""
    known, ms, dropped = live_outputs(perception, [img for img, _ in frames], fps)
    score = _Scorer(settle)
    for f, ((_, truth), out) in enumerate(zip(frames, known, strict=True)):
        score.add(f, truth, out)
    score.sc.ms_per_frame = ms
    score.sc.dropped = dropped
    return score.sc


# ----------------------------------------------------------------------------- speed


@dataclass(frozen=True)
class _Run:
    """A method and the :class:`~gazesel.vision.runtime.PerceptionRuntime` its perception runs with
    (``None``: the method's default), built like :meth:`gazesel.methods.Method.build_perception`."""

    method: Any
    runtime: Any = None

    @property
    def perception(self) -> Any:
        return self.method.perception

    def build_perception(self, camera: Any = None, gallery: Any = None, **components: Any) -> Any:
        return self.method.build_perception(camera, gallery, runtime=self.runtime, **components)

    def for_file(self) -> _Run:
        """As ``gazesel track FILE`` runs it: the runtime's ``for_file()``."""
        from gazesel.vision.runtime import PerceptionRuntime

        runtime = self.runtime or PerceptionRuntime.default_for(self.method.perception)
        return _Run(self.method, runtime.for_file())


def _method(perception: dict[str, Any] | None = None, tracker: dict[str, Any] | None = None,
            base: str = "gazesel") -> _Run:
    """A preset of :mod:`gazesel.methods` (``base``) with these perception / tracker fields changed;
    ``perception`` may also name :class:`~gazesel.vision.runtime.PerceptionRuntime` fields (``workers``, ...)."""
    import dataclasses

    from gazesel.methods import PRESETS
    from gazesel.vision.runtime import RUNTIME_FIELDS, PerceptionRuntime

    m = PRESETS[base]
    algorithm = {k: v for k, v in (perception or {}).items() if k not in RUNTIME_FIELDS}
    process = {k: v for k, v in (perception or {}).items() if k in RUNTIME_FIELDS}
    if algorithm:
        m = m.replace(perception=dataclasses.replace(m.perception, **algorithm))
    if tracker:
        m = m.replace(tracker=dataclasses.replace(m.tracker, **tracker))
    runtime = dataclasses.replace(PerceptionRuntime.default_for(m.perception), **process) if process else None
    return _Run(m, runtime)


def _median_ms(values: Sequence[float]) -> float:
    return 1e3 * statistics.median(values) if values else float("nan")


def run_speed(frames: int, naive_frames: int, data: Path) -> None:
    from gazesel.vision import HogFaceDetector, LandmarkDetector, PinholeCamera
    from gazesel.vision.headpose import HeadPoseEstimator
    from gazesel.vision.identity import FaceEmbedder

    people = load_people(data)
    bg = load_background(data)
    embedder = FaceEmbedder()
    gallery = build_gallery(people, bg, enroll=range(0, 6), embedder=embedder)
    camera = PinholeCamera.from_fov(WIDTH, HEIGHT, math.radians(60.0))
    warm = 15  # windows fill in 5 frames; then steady state
    actors, _ = scenario("static3", people, probe=-1, frames=warm + frames)
    imgs = [img for img, _ in render(actors, bg, warm + frames)]
    pose = (0.0, 0.0, 0.0)

    results = {}
    # the default (its workers' stages count only this process's share: sending a job, taking a
    # result), the same method in process (every stage's time is this process's), the paper's
    for label, method, n in (("default", _method(), frames), ("in process", _method({"workers": 0}), frames),
                             ("naive (paper)", _method(base="paper"), naive_frames)):
        p = method.build_perception(camera, gallery, embedder=embedder).start()
        per_frame, cpu, stages = [], [], {}
        faces = []
        for i, img in enumerate(imgs[: warm + n]):
            if i < warm:
                time.sleep(1 / 30)  # a camera's first frames: the workers' first results come back
            c0 = time.process_time()
            t0 = time.perf_counter()
            out = p.process(img, robot_pose=pose)
            dt = time.perf_counter() - t0
            dc = time.process_time() - c0
            if i >= warm:
                per_frame.append(dt)
                cpu.append(dc)
                faces.append(sum(x.confirmed and x.identity is not None for x in out.faces))
                for k, v in out.timings.items():
                    stages.setdefault(k, []).append(v)
        p.close()
        results[label] = (per_frame, stages, faces, cpu)

    # each stage alone, on the same frames
    img = imgs[warm]
    hog1 = HogFaceDetector(upsample=1)
    det = hog1.detect(img)
    lmk = LandmarkDetector()
    hp = HeadPoseEstimator(camera)
    alone: dict[str, list[float]] = {k: [] for k in ("full-frame HOG (upsample 1)", "landmarks, 1 face",
                                                      "head pose, 1 face", "embedding, 1 face", "gallery identify, 1 face")}
    lm = lmk.locate(img, det)
    for _ in range(7):
        t0 = time.perf_counter(); hog1.detect(img); alone["full-frame HOG (upsample 1)"].append(time.perf_counter() - t0)
        t0 = time.perf_counter(); lmk.locate(img, det.xyxy[:1]); alone["landmarks, 1 face"].append(time.perf_counter() - t0)
        t0 = time.perf_counter(); hp.estimate(lm[0]); alone["head pose, 1 face"].append(time.perf_counter() - t0)
        t0 = time.perf_counter(); e = embedder.embed(img, det.xyxy[:1], lm[:1]); alone["embedding, 1 face"].append(time.perf_counter() - t0)
        t0 = time.perf_counter(); gallery.identify(e); alone["gallery identify, 1 face"].append(time.perf_counter() - t0)

    d_ms = _median_ms(results["default"][0])
    n_ms = _median_ms(results["naive (paper)"][0])
    print(f"Per-robot pipeline, {WIDTH}x{HEIGHT}, 3 faces, steady state (medians; {len(results['default'][0])} "
          f"default frames, {len(results['naive (paper)'][0])} naive frames)")
    print(f"{'pipeline':<16}{'ms/frame median':>16}{'mean':>9}{'p90':>9}{'fps (median)':>14}"
          f"{'CPU ms median':>15}{'CPU mean':>10}{'faces identified':>18}")
    for label, (pf, _, faces, cpu) in results.items():
        ms = np.array(pf) * 1e3
        cms = np.array(cpu) * 1e3
        print(f"{label:<16}{np.median(ms):>16.1f}{ms.mean():>9.1f}{np.percentile(ms, 90):>9.1f}"
              f"{1e3 / np.median(ms):>14.1f}{np.median(cms):>15.1f}{cms.mean():>10.1f}{np.mean(faces):>18.2f}")
    c_d = _median_ms(results["default"][3])
    c_n = _median_ms(results["naive (paper)"][3])
    print(f"speed-up of default over naive (medians): {n_ms / d_ms:.1f}x wall-clock, {c_n / c_d:.1f}x CPU time")
    print("(CPU time: time.process_time of this process, all its threads (not the workers'); wall-clock includes "
          "waiting for a core on a shared machine)")
    print()
    print(f"{'stage inside the pipeline (ms/frame: median, mean)':<52}" + "".join(f"{k:>22}" for k in results))
    from gazesel.vision.pipeline import STAGES

    for k in STAGES:
        cells = []
        for label in results:
            v = results[label][1].get(k, [])
            cells.append(f"{_median_ms(v):>11.2f}{(1e3 * float(np.mean(v)) if v else float('nan')):>11.2f}")
        print(f"{k:<52}" + "".join(cells))
    print()
    print(f"{'stage alone (median ms)':<46}{'ms':>10}")
    for k, v in alone.items():
        print(f"{k:<46}{_median_ms(v):>10.2f}")


# ----------------------------------------------------------------------------- throughput


def frame_stats(ms: Sequence[float]) -> dict[str, float]:
    """Mean, p50, p90, p99, max (ms) and sustained fps (frames over their summed time) of frame times."""
    a = np.asarray(ms, dtype=np.float64)
    if a.size == 0:
        return {k: float("nan") for k in ("mean", "p50", "p90", "p99", "max", "fps")}
    return {"mean": float(a.mean()), "p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max()), "fps": float(1e3 * a.size / a.sum())}


def _stats_row(label: str, ms: Sequence[float], load: tuple[float, float], extra: str = "",
               naive_fps: float | None = None) -> str:
    st = frame_stats(ms)
    ratio = f"{st['fps'] / naive_fps:>6.1f}x" if naive_fps else f"{'':>7}"
    return (f"{label:<46}{st['mean']:>7.1f}{st['fps']:>7.1f}{st['p99']:>7.1f}{st['max']:>7.1f}{st['p50']:>7.1f}"
            f"{st['p90']:>7.1f}{len(ms):>7d}{ratio}   {load[0]:.2f}-{load[1]:.2f}  {extra}")


_HEADER = (f"{'':<46}{'mean':>7}{'fps':>7}{'p99':>7}{'max':>7}{'p50':>7}{'p90':>7}{'frames':>7}{'naive':>7}"
           "   load       tracks / faces")


def _cli_frame_times(cmd: list[str], skip: int) -> tuple[list[float], str]:
    """Frame times (ms) of a ``gazesel track --json`` run: the gaps between its output lines, as
    this process receives them (decode, perception and JSON included), after ``skip`` frames."""
    import json
    import os
    import subprocess

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    stamps, tracks, faces = [], set(), 0
    assert proc.stdout is not None
    for line in proc.stdout:
        stamps.append(time.perf_counter())
        rec = json.loads(line)
        tracks.update(f["track"] for f in rec["faces"])
        faces += len(rec["faces"])
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.wait() != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {err}")
    gaps = list(1e3 * np.diff(stamps))[skip:]
    return gaps, f"{len(tracks)} tracks, {faces / max(len(stamps), 1):.2f} faces/frame"


def _wait_for(path: Path, text: str, proc: Any, timeout: float) -> None:
    """Wait until ``text`` is in the file ``path`` (a process's stderr), at most ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in path.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    raise RuntimeError(f"{text!r} not on {path.name} within {timeout} s: {path.read_text(errors='replace')[-500:]}")


def _end(proc: Any, timeout: float = 10.0) -> int:
    """SIGTERM ``proc``, wait up to ``timeout`` s, then SIGKILL; its exit status."""
    import signal
    import subprocess

    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)
    return proc.returncode


def _robot_frame_times(exe: str, clip: Path, frames: int, extra: list[str], skip: int,
                       tmp: Path) -> tuple[list[float], str]:
    """Frame times (ms) of ``gazesel robot --video CLIP --rate 0`` reporting to a local ``gazesel serve``.

    Both processes are started here (Zenoh on 127.0.0.1 only) and stopped here, every wait
    bounded. The robot sends one score report per frame, stamped with its own
    clock (``time.time()``) when the frame's scores are ready; the server records every report
    it accepts (``--record``). A frame's time is the gap between the stamps of consecutive
    reports (``seq`` and ``seq + 1``): decode, perception, scoring and sending included. The
    server's delivery rate (reports over the span of their ``received_at``) is given beside
    it, so a robot that scores fast but whose reports do not reach the server would show.
    """
    import json
    import os
    import socket
    import subprocess

    from gazesel.fleet.recording import read_recording

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    run = tmp / f"robot-{port}.mcap"
    poses = tmp / "poses.json"
    poses.write_text(json.dumps({"robot_0": [0.0, 0.0, 0.0], "robot_1": [0.0, 1.5, -math.pi / 2]}))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    serve_err, robot_err = tmp / f"serve-{port}.err", tmp / f"robot-{port}.err"
    with open(serve_err, "w") as se:
        server = subprocess.Popen([exe, "serve", "--listen", endpoint, "--record", str(run)],
                                  stdout=subprocess.DEVNULL, stderr=se, env=env)
    robot = None
    try:
        _wait_for(serve_err, "listening", server, 30.0)
        with open(robot_err, "w") as re_:
            robot = subprocess.Popen([exe, "robot", "--id", "robot_0", "--connect", endpoint, "--video", str(clip),
                                      "--rate", "0", "--poses", str(poses), "--wait", "20", *extra],
                                     stdout=subprocess.DEVNULL, stderr=re_, env=env)
        try:
            status = robot.wait(60.0 + frames)  # a second per frame at worst
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"gazesel robot did not finish {frames} frames within {60 + frames} s") from None
        if status != 0:
            raise RuntimeError(f"gazesel robot failed ({status}): {robot_err.read_text(errors='replace')[-500:]}")
        time.sleep(0.5)  # the server reads and records what is still on the wire
    finally:
        if robot is not None:
            _end(robot)
        server_status = _end(server)
    if server_status != 0:
        raise RuntimeError(f"gazesel serve failed ({server_status}): {serve_err.read_text(errors='replace')[-500:]}")
    reports = sorted(((v.seq, v.stamp, t, v) for kind, t, v in read_recording(run).events
                      if kind == "report" and v.robot == "robot_0"), key=lambda r: r[0])
    by_seq = {seq: stamp for seq, stamp, _t, _v in reports}
    gaps = [1e3 * (by_seq[q] - by_seq[q - 1]) for q in sorted(by_seq) if q - 1 in by_seq and q > skip + 1]
    tracked = sum(int((v.scores >= 0).any()) for *_x, v in reports)
    rx = [t for _q, _s, t, _v in reports]
    served = (len(rx) - 1) / (rx[-1] - rx[0]) if len(rx) > 1 and rx[-1] > rx[0] else float("nan")
    return gaps, (f"{len(reports)}/{frames} reports at the server ({served:.1f}/s received), "
                  f"{tracked} with a tracked identity")


def _cli_paper_flag(exe: str, command: str) -> list[str] | None:
    """How ``gazesel COMMAND`` is told to run the paper's method (``--method paper`` or ``--paper``), or ``None``."""
    import subprocess

    text = subprocess.run([exe, command, "--help"], capture_output=True, text=True, timeout=60).stdout
    if "--method" in text:
        return ["--method", "paper"]
    if "--paper" in text:
        return ["--paper"]
    return None


def run_throughput(data: Path, frames: int, naive_frames: int, sizes: Sequence[int], repeat: int,
                   robot: bool = True) -> None:
    """Sustained frame times of the library call, of ``gazesel track`` and (``robot``) of
    ``gazesel robot --video --rate 0`` with a local ``gazesel serve``, end to end, beside the
    naive pipeline in the same run."""
    import os
    import tempfile

    from gazesel.vision import PinholeCamera
    from gazesel.vision.identity import FaceEmbedder

    people = load_people(data)
    bg = load_background(data)
    embedder = FaceEmbedder()
    gallery = build_gallery(people, bg, enroll=range(0, 6), embedder=embedder)
    camera = PinholeCamera.from_fov(WIDTH, HEIGHT, math.radians(60.0))
    exe = str(Path(sys.executable).with_name("gazesel"))
    skip = 10  # the first frames: tracks start, windows fill
    track_paper = _cli_paper_flag(exe, "track")
    robot_paper = _cli_paper_flag(exe, "robot") if robot else None
    print(f"Throughput at {WIDTH}x{HEIGHT}, 3 moving faces, {frames} frames per clip (frame times in ms, after the "
          f"first {skip}; fps = frames / their summed time; naive = this row's fps over the naive row's above it "
          f"(library rows: the library's; gazesel track rows: gazesel track's; gazesel robot rows: gazesel robot's, "
          f"else gazesel track's); load = "
          f"os.getloadavg() 1-min before-after each run; {os.cpu_count()} cores)")
    if robot:
        print("gazesel robot rows: --video CLIP --rate 0 (unpaced) reporting over Zenoh on 127.0.0.1 to a local "
              "gazesel serve --record; frame time = gap between consecutive reports' robot stamps")
    with tempfile.TemporaryDirectory() as tmp:
        gpath = Path(tmp) / "gallery.npz"
        gallery.save(gpath)
        for size in sizes:
            actors = working_actors(people, size, frames=frames)
            clip = write_clip(Path(tmp) / f"clip{size}.mp4", actors, bg, frames)
            imgs = [img for img, _ in render(actors, bg, frames)]
            print()
            print(f"faces {size} px wide")
            print(_HEADER)
            for rep_i in range(repeat):
                inproc = {"follow": "detect", "workers": 0}
                library = [
                    ("library: naive (paper), gallery", _method(base="paper"), gallery, naive_frames),
                    ("library: default (2 workers, refit), gallery", _method(), gallery, frames),
                    ("library: default, no gallery", _method(), None, frames),
                    ("library: in process (workers 0), detect, gallery", _method(inproc), gallery, frames),
                    ("library: in process, refit, gallery", _method({"workers": 0}), gallery, frames),
                ]
                naive_fps = None
                for label, method, g, n in library:
                    load0 = os.getloadavg()[0]
                    p = method.build_perception(camera, g, embedder=embedder if g is not None else None)
                    ms, tracks, faces = [], set(), 0
                    with p:
                        for i, img in enumerate(imgs[: skip + n]):
                            t0 = time.perf_counter()
                            out = p.process(img)
                            dt = time.perf_counter() - t0
                            if i < skip:
                                time.sleep(max(0.0, 1 / 30 - dt))  # a camera's first frames: the workers start work
                            else:
                                ms.append(1e3 * dt)
                            tracks.update(f.track for f in out.faces)
                            faces += len(out.faces)
                    print(_stats_row(label, ms, (load0, os.getloadavg()[0]),
                                     f"{len(tracks)} tracks, {faces / (skip + n):.2f} faces/frame", naive_fps))
                    if naive_fps is None:
                        naive_fps = frame_stats(ms)["fps"]
                cli: list[tuple[str, list[str]]] = []
                if track_paper is not None:
                    cli.append((f"gazesel track {' '.join(track_paper)} --gallery (naive)",
                                [*track_paper, "--gallery", str(gpath), "--max-frames", str(skip + 1 + naive_frames)]))
                inproc_flags = ["--workers", "0", "--follow", "detect"]
                cli += [
                    ("gazesel track (default: 2 workers, refit)", []),
                    ("  same, --gallery", ["--gallery", str(gpath)]),
                    ("gazesel track --workers 0 --follow detect", inproc_flags),
                    ("  same, --gallery", [*inproc_flags, "--gallery", str(gpath)]),
                ]
                naive_fps = None
                for label, extra in cli:
                    load0 = os.getloadavg()[0]
                    ms, what = _cli_frame_times([exe, "track", str(clip), "--json", "--quiet", *extra], skip)
                    print(_stats_row(label, ms, (load0, os.getloadavg()[0]), what, naive_fps))
                    if naive_fps is None and "(naive)" in label:
                        naive_fps = frame_stats(ms)["fps"]
                if not robot:
                    continue
                rows: list[tuple[str, list[str], int]] = []
                if robot_paper is not None:
                    rows.append((f"gazesel robot {' '.join(robot_paper)} --gallery (naive)",
                                 [*robot_paper, "--gallery", str(gpath), "--count", str(skip + 1 + naive_frames)],
                                 skip + 1 + naive_frames))
                rows += [
                    ("gazesel robot --rate 0 + serve (default)", [], frames),
                    ("  same, --gallery", ["--gallery", str(gpath)], frames),
                    ("gazesel robot --rate 0 --workers 0 --follow detect", inproc_flags, frames),
                    ("  same, --gallery", [*inproc_flags, "--gallery", str(gpath)], frames),
                ]
                for label, extra, n in rows:
                    load0 = os.getloadavg()[0]
                    ms, what = _robot_frame_times(exe, clip, n, extra, skip, Path(tmp))
                    naive_row = "(naive)" in label
                    print(_stats_row(label, ms, (load0, os.getloadavg()[0]), what, None if naive_row else naive_fps))
                    if naive_row:
                        naive_fps = frame_stats(ms)["fps"]


# ----------------------------------------------------------------------------- accuracy


def run_accuracy(data: Path, naive: bool, tracker_sets: dict[str, Any] | None = None,
                 perception_sets: dict[str, Any] | None = None, scenarios: Sequence[str] = SCENARIOS,
                 videos: bool = True, paced: float | None = None, live: float | None = None,
                 file: bool = False) -> None:
    from gazesel.vision import PinholeCamera
    from gazesel.vision.identity import FaceEmbedder

    people = load_people(data)
    bg = load_background(data)
    embedder = FaceEmbedder()
    gallery = build_gallery(people, bg, enroll=range(0, 6), embedder=embedder)
    camera = PinholeCamera.from_fov(WIDTH, HEIGHT, math.radians(60.0))
    # counted in frames (neither --camera nor --file), each frame's answer must be that frame's:
    # gazesel's method in process; on a live camera or a file, the default as it runs
    configs = [("default", _method())] if (live or file) else [("in process", _method({"workers": 0}))]
    variant = _variant(tracker_sets, perception_sets)
    if variant is not None:
        configs.append(variant)
    if naive:
        configs.append(("naive (paper)", _method(base="paper")))
    if file:  # as `gazesel track FILE` runs them: frames read faster than a camera gives them
        configs = [(label, m.for_file()) for label, m in configs]
    cols = None
    print("Synthetic sequences (dlib 'johns' crops 6-10 unseen at enrolment, over dogs.jpg), 640x480")
    for sc_name in scenarios:
        for probe in (6, 8, 10):
            actors, n = scenario(sc_name, people, probe=probe)
            for label, method in configs:
                if label == "naive (paper)" and probe != 10:
                    continue  # the naive pipeline is slow: one probe per scenario
                with method.build_perception(camera, gallery, embedder=embedder) as p:
                    row = evaluate(p, render(actors, bg, n), paced=paced, camera=live).row()
                if cols is None:
                    cols = list(row)
                    print(f"{'scenario':<20}{'probe':>6}{'pipeline':>15}" + "".join(f"{c[:18]:>20}" for c in cols))
                print(f"{sc_name:<20}{probe:>6}{label:>15}" + "".join(f"{row[c]:>20.1f}" for c in cols))
    if videos:
        run_videos(data, embedder, [c for c in configs if c[0] != "naive (paper)"], paced=paced,
                   camera=live)


def _variant(tracker_sets: dict[str, Any] | None, perception_sets: dict[str, Any] | None = None
             ) -> tuple[str, Any] | None:
    """``("+FIELD=VALUE...", GAZESEL with those TrackerConfig and PerceptionConfig (or PerceptionRuntime)
    fields)``, or ``None``."""
    if not tracker_sets and not perception_sets:
        return None
    both = {**(perception_sets or {}), **(tracker_sets or {})}
    label = "+" + ",".join(f"{k}={v}" for k, v in both.items())
    return label, _method(perception_sets, tracker_sets)


VIDEOS = (
    ("face_recognition/examples/short_hamilton_clip.mp4", "single person per shot"),
    ("3ddfa/demo@obama/obama.mp4", "single person"),
    ("facenet_pytorch/examples/video.mp4", "3-5 pedestrians, half size"),
)


def video_gallery(data: Path, embedder: Any) -> Any:
    from gazesel.vision import HogFaceDetector, IdentityGallery

    cv2 = _cv2()
    det = HogFaceDetector(upsample=1)
    g = IdentityGallery()
    root = data / "face_recognition/examples"
    sources = {p.name: sorted(p.iterdir()) for p in sorted((root / "knn_examples/train").iterdir()) if p.is_dir()}
    sources["lin_manuel_miranda"] = [root / "lin-manuel-miranda.png"]
    sources.setdefault("alex_lacamoire", []).append(root / "alex-lacamoire.png")
    for name, files in sources.items():
        vecs = []
        for f in files:
            img = cv2.imread(str(f))
            if img is None:
                continue
            d = det.detect(img)
            if len(d) == 1:
                vecs.append(embedder.embed(img, d.xyxy)[0])
        if vecs:
            g.enroll(name, np.stack(vecs))
    return g


def _paced_outputs(p: Any, images: Sequence[np.ndarray], paced: float | None) -> Iterator[Any]:
    next_t = time.perf_counter()
    for frame in images:
        if paced:
            time.sleep(max(0.0, next_t - time.perf_counter()))
            next_t = max(next_t + 1.0 / paced, time.perf_counter() - 1.0)
        yield p.process(frame)


def run_videos(data: Path, embedder: Any, configs: list[tuple[str, Any]] | None = None,
               paced: float | None = None, camera: float | None = None) -> None:
    configs = configs or [("default", _method())]

    cv2 = _cv2()
    gallery = video_gallery(data, embedder)
    print()
    print(f"Real videos (no labels). Gallery: {', '.join(gallery.names)}")
    print(f"{'video':<44}{'pipeline':>10}{'frames':>7}{'tracks':>7}{'confirmed':>10}{'id switches':>12}"
          f"{'longest track':>14}  identities held by confirmed tracks (frames)")
    for (rel, _), (label, method) in ((v, c) for v in VIDEOS for c in configs):
        path = data / rel
        cap = cv2.VideoCapture(str(path))
        p = method.build_perception(None, gallery, embedder=embedder).start()
        ids: dict[int, list[Any]] = {}
        confirmed_tracks: set[int] = set()
        lengths: dict[int, int] = {}
        held: dict[str, int] = {}
        images = []
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            if frame.shape[1] > 960:
                frame = cv2.resize(frame, (frame.shape[1] // 2, frame.shape[0] // 2), interpolation=cv2.INTER_AREA)
            images.append(frame)
        if camera:
            outputs: Iterable[Any] = live_outputs(p, images, camera)[0]
        else:
            outputs = _paced_outputs(p, images, paced)
        n = 0
        for out in outputs:
            n += 1
            for x in () if out is None else out.faces:
                lengths[x.track] = lengths.get(x.track, 0) + 1
                if x.confirmed:
                    confirmed_tracks.add(x.track)
                if x.confirmed and x.identity is not None:
                    seq = ids.setdefault(x.track, [])
                    if not seq or seq[-1] != x.identity:
                        seq.append(x.identity)
                    held[str(x.identity)] = held.get(str(x.identity), 0) + 1
        cap.release()
        p.close()
        switches = sum(len(s) - 1 for s in ids.values())
        confirmed = len(confirmed_tracks)
        print(f"{rel:<44}{label[:10]:>10}{n:>7}{len(lengths):>7}{confirmed:>10}{switches:>12}{max(lengths.values(), default=0):>14}  "
              + ", ".join(f"{k} ({v})" for k, v in sorted(held.items(), key=lambda kv: -kv[1])))


# ----------------------------------------------------------------------------- head pose by face size

AFLW = Path("aflw2000_subset")
BIWI = Path("biwi_sample/kinect_head_pose_db/hpdb/01")


def _scaled(img: np.ndarray, k: np.ndarray, scale: float, dist: Any = None) -> tuple[np.ndarray, Any]:
    """``img`` scaled by ``scale`` and its camera (the camera matrix ``k`` of ``img`` scaled with it).

    The image is not padded to 640x480: dlib's HOG boxes shift by a pixel or two with the
    image's size, and the landmarks and poses with them, so the native row stays the AFLW
    table's protocol (docs/accuracy.md) exactly.
    """
    cv2 = _cv2()
    from gazesel.vision import PinholeCamera

    h, w = img.shape[:2]
    sw, sh = max(1, round(w * scale)), max(1, round(h * scale))
    small = img if (sw, sh) == (w, h) else cv2.resize(
        img, (sw, sh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    ks = np.array(k, dtype=np.float64).copy()
    ks[0, 0] *= sw / w
    ks[1, 1] *= sh / h
    ks[0, 2] = (ks[0, 2] + 0.5) * sw / w - 0.5
    ks[1, 2] = (ks[1, 2] + 0.5) * sh / h - 0.5
    return small, PinholeCamera.from_matrix(ks, dist, sw, sh)


def _yaw_stats(errors: Sequence[float]) -> str:
    a = np.abs(np.asarray(errors, dtype=np.float64))
    if a.size == 0:
        return f"{'-':>7}{'-':>7}{'-':>7}"
    return f"{a.mean():>7.2f}{np.median(a):>7.2f}{np.percentile(a, 90):>7.2f}"


def run_head_pose(data: Path, sizes: Sequence[int], frames: int) -> None:
    """Yaw error and detection rate by face size, on the throughput clips and on labelled real faces.

    A face's size is the width of the pasted identity crop, as in the throughput clips; dlib's
    HOG box of such a face is about 0.85 of it (printed). Synthetic: the throughput clip of each
    size through ``Perception`` (no gallery; this frame's head pose of every face found); the
    crops carry no pose label, so a face's reference is the pose estimated from the same crop
    pasted at 150 px (its native resolution) at the image centre: the error is what the smaller
    size adds. Real: the AFLW2000-3D subset (yaw labels), each image scaled so that its face's
    HOG box is the box of a crop of that size (f = the scaled image's width, the AFLW table's
    f = W; the image alone, see :func:`_scaled`); the usual protocol (|yaw| <= 60, every |angle| <= 99) for the
    error, all 32 images for the detection rate. The BIWI frame (calibrated camera; one face)
    gives signed errors. Full-frame HOG at upsample 1 (the pipeline's), dlib's 68 landmarks,
    the default head-pose estimator (meanface, SQPnP, line of sight; camera frame for BIWI).
    """
    import csv
    import os

    cv2 = _cv2()
    from gazesel.vision import HogFaceDetector, LandmarkDetector, PinholeCamera
    from gazesel.vision.headpose import HeadPoseEstimator

    people = load_people(data)
    bg = load_background(data)
    hog, lmk = HogFaceDetector(upsample=1), LandmarkDetector()
    camera = PinholeCamera.from_fov(WIDTH, HEIGHT, math.radians(60.0))
    est = HeadPoseEstimator(camera)

    def one_face(img: np.ndarray, estimator: Any, near: tuple[float, float]) -> tuple[Any, float | None]:
        """The pose and HOG box width of the detected face nearest ``near`` (``None, None`` if none)."""
        det = hog.detect(img)
        if not len(det):
            return None, None
        i = int(np.argmin(np.hypot(*(det.centers - np.array(near)).T)))
        pose = estimator.estimate(lmk.locate(img, det.xyxy[i:i + 1])[0])
        return (pose if pose else None), float(det.widths[i])

    # the HOG box of a crop pasted at its native 150 px, as a fraction of the crop's size
    ref_yaw, ratios = {}, []
    for name, crops in people.items():
        img = bg.copy()
        paste(img, crops[-1], WIDTH / 2, HEIGHT / 2, 150)
        pose, width = one_face(img, est, (WIDTH / 2, HEIGHT / 2))
        if pose is not None and width is not None:
            ref_yaw[name] = pose.yaw_deg
            ratios.append(width / 150.0)
    box_ratio = float(np.median(ratios))
    load0 = os.getloadavg()[0]
    print(f"Head pose by face size (yaw error in degrees: mean, median, p90 of |error|; face px = the width of the "
          f"pasted crop, HOG box = {box_ratio:.2f} of it; load {load0:.2f})")
    print()
    print(f"Synthetic: the throughput clips ({frames} frames, 3 moving faces, {WIDTH}x{HEIGHT}, 60 deg), through "
          f"Perception (no gallery); reference = the same crop at 150 px")
    print(f"{'follow':<8}{'face px':>8}{'HOG box':>8}{'samples':>9}{'mean':>7}{'p50':>7}{'p90':>7}"
          f"{'detected':>10}{'posed':>8}")
    for follow in ("detect", "refit"):
        for size in sizes:
            actors = working_actors(people, size, frames=frames)
            errors, widths, seen, found, posed = [], [], 0, 0, 0
            p = _method({"follow": follow}).build_perception(camera, None)
            with p:
                for img, truth in render(actors, bg, frames):
                    out = p.process(img)
                    for name, box in truth.items():
                        seen += 1
                        hit = next((f for f in out.faces if _inside(f.box, box)), None)
                        if hit is None:
                            continue
                        found += 1
                        widths.append(float(hit.box[2] - hit.box[0]))
                        hp = hit.head_pose
                        if hp and name in ref_yaw:
                            posed += 1
                            errors.append(hp.yaw_deg - ref_yaw[name])
            print(f"{follow:<8}{size:>8d}{np.median(widths) if widths else float('nan'):>8.0f}{len(errors):>9d}"
                  f"{_yaw_stats(errors)}{found / max(seen, 1):>10.1%}{posed / max(seen, 1):>8.1%}")

    # AFLW2000-3D: labels in degrees; the native camera is f = W, principal point at the centre
    base = data / AFLW
    faces = []
    with open(base / "pose_labels_deg.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            img = cv2.imread(str(base / "data" / "JPEG" / row["image"]))
            if img is None:
                raise FileNotFoundError(base / "data" / "JPEG" / row["image"])
            angles = (float(row["yaw_deg"]), float(row["pitch_deg"]), float(row["roll_deg"]))
            faces.append((row["image"], img, angles))
    natives = {}
    for name, img, _a in faces:
        h, w = img.shape[:2]
        k = np.array([[w, 0.0, (w - 1) / 2], [0.0, w, (h - 1) / 2], [0.0, 0.0, 1.0]])
        frame, cam = _scaled(img, k, 1.0)
        _pose, width = one_face(frame, HeadPoseEstimator(cam), (frame.shape[1] / 2, frame.shape[0] / 2))
        natives[name] = width
    known = [v for v in natives.values() if v is not None]
    typical = float(np.median(known))
    print()
    print(f"AFLW2000-3D subset ({len(faces)} images, {len(known)} with a face found at native size, HOG box median "
          f"{typical:.0f} px; images without one are scaled by that median); error on |yaw| <= 60, every |angle| <= 99")
    rows: list[tuple[str, str, list[float], dict[str, float], int, int]] = []
    for size in (None, *sizes):
        errors: dict[str, float] = {}
        widths, found, posed = [], 0, 0
        for name, img, (yaw, pitch, roll) in faces:
            h, w = img.shape[:2]
            k = np.array([[w, 0.0, (w - 1) / 2], [0.0, w, (h - 1) / 2], [0.0, 0.0, 1.0]])
            scale = 1.0 if size is None else box_ratio * size / (natives[name] or typical)
            frame, cam = _scaled(img, k, scale)
            pose, width = one_face(frame, HeadPoseEstimator(cam), (frame.shape[1] / 2, frame.shape[0] / 2))
            if width is None:
                continue
            found += 1
            widths.append(width)
            if pose is None:
                continue
            posed += 1
            if abs(yaw) <= 60 and max(abs(yaw), abs(pitch), abs(roll)) <= 99:
                errors[name] = pose.yaw_deg - yaw
        rows.append(("native" if size is None else "scaled", "-" if size is None else str(size), widths, errors,
                     found, posed))
    common = set.intersection(*(set(r[3]) for r in rows))
    print(f"{'size':<8}{'face px':>8}{'HOG box':>8}{'samples':>9}{'mean':>7}{'p50':>7}{'p90':>7}"
          f"{'detected':>10}{'posed':>8}   on the {len(common)} faces posed at every size: mean, change from "
          f"native +- its standard error")
    names = sorted(common)
    base_err = np.abs([rows[0][3][n] for n in names])
    for label, px, widths, errors, found, posed in rows:
        both = np.abs([errors[n] for n in names])
        d = both - base_err
        se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else float("nan")
        paired = f"{both.mean():.2f}" + ("" if label == "native" else f", {d.mean():+.2f} +- {se:.2f}")
        print(f"{label:<8}{px:>8}{np.median(widths) if widths else float('nan'):>8.0f}{len(errors):>9d}"
              f"{_yaw_stats(list(errors.values()))}{found / len(faces):>10.1%}{posed / len(faces):>8.1%}"
              f"   {paired if names else '-'}")

    # BIWI: one calibrated frame; the labels are camera-frame angles (the usual Hopenet conversion)
    bdir = data / BIWI
    if not (bdir / "frame_00003_rgb.png").is_file():
        print(f"\nBIWI frame: not found under {bdir}")
        return
    nums = [[float(x) for x in line.split()] for line in (bdir / "frame_00003_pose.txt").read_text().splitlines()
            if line.strip()]
    rt = np.array(nums[:3]).T
    yaw = -math.degrees(math.atan2(-rt[2, 0], math.hypot(rt[2, 1], rt[2, 2])))
    cal = [[float(x) for x in line.split()] for line in (bdir / "rgb.cal").read_text().splitlines() if line.strip()]
    k, dist = np.array(cal[:3]), np.array(cal[3])
    img = cv2.imread(str(bdir / "frame_00003_rgb.png"))
    row = []
    native = None
    for size in (None, *sizes):
        scale = 1.0 if size is None else box_ratio * size / native
        frame, cam = _scaled(img, k, scale, dist)
        pose, width = one_face(frame, HeadPoseEstimator(cam, angles="camera"), (frame.shape[1] / 2, frame.shape[0] / 2))
        if size is None:
            native = width
            if native is None:
                print("\nBIWI frame: no face found at native size")
                return
        row.append("not found" if width is None else "no pose" if pose is None else
                   f"{pose.yaw_deg - yaw:+.2f} (box {width:.0f} px)")
    print()
    print(f"BIWI frame_00003 (label yaw {yaw:.2f} deg; signed yaw error, camera frame): native {row[0]}; "
          + "; ".join(f"{s} px {r}" for s, r in zip(sizes, row[1:])))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames per clip (--stages: steady-state frames)")
    ap.add_argument("--naive-frames", type=int, default=20, help="frames of the naive pipeline")
    ap.add_argument("--sizes", type=int, nargs="+", default=[90, 52], metavar="PX",
                    help="face widths of the throughput clips (default: 90 52)")
    ap.add_argument("--repeat", type=int, default=1, help="throughput: run every row this many times")
    ap.add_argument("--no-robot", action="store_true",
                    help="throughput: skip the gazesel robot --video --rate 0 rows (which start a local gazesel serve)")
    ap.add_argument("--head-pose", action="store_true",
                    help="yaw error and detection rate by face size (--sizes; synthetic clips of --frames frames "
                         "and the labelled real faces) instead of the throughput")
    ap.add_argument("--stages", action="store_true",
                    help="the per-stage breakdown of the in-process pipeline (medians) instead of the throughput")
    ap.add_argument("--accuracy", action="store_true", help="measure tracking accuracy instead of speed")
    ap.add_argument("--no-naive", action="store_true", help="with --accuracy: skip the (slow) naive pipeline")
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data folder (default: ../shared/data)")
    ap.add_argument("--tracker-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="with --accuracy: also run the default pipeline with this TrackerConfig field changed "
                         "(Python literal or inf, repeatable), side by side")
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS,
                    help="with --accuracy: the synthetic sequences to score (default: all)")
    ap.add_argument("--no-videos", action="store_true", help="with --accuracy: skip the real videos")
    ap.add_argument("--paced", type=float, default=None, metavar="FPS",
                    help="with --accuracy: give the frames no faster than a camera at FPS (for workers)")
    ap.add_argument("--file", action="store_true",
                    help="with --accuracy: run every pipeline as for a video file (PerceptionRuntime.for_file(), what "
                         "gazesel track FILE does: with workers, frames wait for late searches and new identities)")
    ap.add_argument("--camera", type=float, default=None, metavar="FPS",
                    help="with --accuracy: run every pipeline as on a live camera at FPS, in wall-clock time "
                         "(frames it is too slow for are dropped; every frame is scored by the newest output "
                         "ready at its capture time)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="with --accuracy: also run the default pipeline with this PerceptionConfig field changed "
                         "(e.g. follow='refit'; Python literal, repeatable), side by side (with --tracker-set: "
                         "one variant with both)")
    args = ap.parse_args(argv)

    def parse(items: list[str], flag: str) -> dict[str, Any]:
        sets: dict[str, Any] = {}
        for item in items:
            if "=" not in item:
                ap.error(f"{flag}: expected FIELD=VALUE, got {item!r}")
            k, v = item.split("=", 1)
            try:
                sets[k.strip()] = ast.literal_eval(v.strip())
            except (ValueError, SyntaxError):
                try:
                    sets[k.strip()] = float(v.strip())  # inf, nan
                except ValueError:
                    sets[k.strip()] = v.strip()  # a bare word: follow=refit
        return sets

    sets = parse(args.tracker_set, "--tracker-set")
    psets = parse(args.set, "--set")
    if not (args.data / JOHNS).is_dir():
        print(f"data not found: {args.data / JOHNS}", file=sys.stderr)
        return 2
    if args.accuracy:
        run_accuracy(args.data, naive=not args.no_naive, tracker_sets=sets, perception_sets=psets,
                     scenarios=args.scenarios, videos=not args.no_videos, paced=args.paced,
                     live=args.camera, file=args.file)
    elif args.head_pose:
        run_head_pose(args.data, args.sizes, args.frames)
    elif args.stages:
        run_speed(args.frames, args.naive_frames, args.data)
    else:
        run_throughput(args.data, args.frames, args.naive_frames, args.sizes, args.repeat, robot=not args.no_robot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
