"""Time to a named face on a live camera: how many frames from a face's appearance until its
track is confirmed, and until it holds the right identity, and where that time goes.

Faces appear one after another (staggered) in synthetic 640x480 sequences (dlib's ``johns`` crops
6-10, unseen at enrolment, over ``dogs.jpg``; the 6-face scenes add a stranger who is not in the
gallery) and the frames go to the perception as a 30 fps camera gives them, in wall-clock time
(:func:`benchmarks.pipeline.live_outputs`: the newest frame whenever the pipeline is free; a frame
knows the newest output finished by its capture time). For 1, 3 and 6 faces, 90 px and 52 px
wide, on both cores and with one core busy (a busy-loop process pinned to CPU 1), it runs
gazesel's default method (worker processes), the same method in process
(``PerceptionRuntime(workers=0)``) and the paper's, and prints per configuration the frames (and
seconds) to confirmed and to named (mean, p90, max, median), then per face where the time went:

* ``search wait`` — appearance to the start of the full-frame search that first finds the face
  (its schedule: ``detect_every`` in process; with workers, whenever the search worker is free);
* ``search`` — that search's start to the first output that has the face's track (its latency,
  and with workers the hand-over to the next frame);
* ``1st embedding`` — the track's first output to the first output whose track has an identity
  observation (with workers: the wait for a free embedding worker, the job, the hand-over);
* ``votes`` — the first observation to the first output where the track holds its identity
  (``TrackerConfig.min_identity_confidence`` over ``window``; the observations it took);
* ``confirm`` — the track's first output to its first confirmed output (``confirm_after``);
* the face is named when both are done: ``named = found + max(confirm, 1st embedding + votes)``.

All times are on the camera's clock: an output finished at ``t`` s is known from frame
``ceil(t * 30)``. Worker jobs are timed from the outside (the pool's ``submit_*`` and
``results`` calls are wrapped on the instance).

    nice -n 5 .venv/bin/python benchmarks/time_to_name.py [--quick] [--faces 1 3 6] [--sizes 90 52] [--json OUT]

``--json OUT`` also writes the per-face samples (frames of the 30 fps clock from the face's
appearance; ``null``: not before it left) per configuration: ``found``, ``first_embedding``
(first identity observation), ``identity``, ``confirmed``, ``named``. The simulation's delay
presets are made from them: ``benchmarks/sim_delay.py --table OUT`` prints the new table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pipeline import (  # noqa: E402 - the benchmarks folder is not a package
    DATA,
    HEIGHT,
    WIDTH,
    Actor,
    _inside,
    _linear,
    _method,
    build_gallery,
    live_outputs,
    load_background,
    load_people,
    render,
)

FPS = 30.0
STRANGER = Path("face_recognition/examples/obama-480p.jpg")
_SLOTS = {
    1: [(320, 240)],
    3: [(150, 230), (320, 250), (490, 230)],
    6: [(130, 150), (320, 150), (510, 150), (130, 340), (320, 340), (510, 340)],
}


# ----------------------------------------------------------------------------- scenes


def stranger_crop(data: Path) -> np.ndarray | None:
    """A 150x150 face crop of someone not in the gallery (``None`` when the photo is missing)."""
    import cv2

    from gazesel.vision import HogFaceDetector

    img = cv2.imread(str(data / STRANGER))
    if img is None:
        return None
    det = HogFaceDetector(upsample=1).detect(img)
    if len(det) == 0:
        return None
    x0, y0, x1, y1 = det.xyxy[0]
    cx, cy, s = (x0 + x1) / 2, (y0 + y1) / 2, 1.25 * max(x1 - x0, y1 - y0)
    h, w = img.shape[:2]
    a, b = int(max(cx - s / 2, 0)), int(max(cy - s / 2, 0))
    crop = img[b:min(int(cy + s / 2), h), a:min(int(cx + s / 2), w)]
    return np.asarray(cv2.resize(crop, (150, 150), interpolation=cv2.INTER_AREA))


@dataclass(frozen=True)
class Appearance:
    """One face's stretch in view: ``actor`` (name = its identity, or ``None`` for a stranger)
    visible from frame ``start`` to ``end`` (exclusive)."""

    name: str
    identity: str | None
    start: int
    end: int


def scene(people: dict[str, list[np.ndarray]], stranger: np.ndarray | None, n: int, px: int, frames: int
          ) -> tuple[list[Actor], list[Appearance]]:
    """Waves of ``n`` faces ``px`` wide: in each wave they appear 15 frames apart, stay, and all
    leave 20 frames before the next wave (a lost track is removed by then); every wave shows other
    people or other crops. 1 face: waves of 100 frames; 3: 150; 6: one wave (5 people and a stranger)."""
    names = list(people)
    wave = {1: 100, 3: 150}.get(n, frames)
    actors: list[Actor] = []
    shown: list[Appearance] = []
    for w in range(max(frames // wave, 1)):
        for i, (x, y) in enumerate(_SLOTS[n]):
            start, end = w * wave + 5 + 15 * i, (w + 1) * wave - 20
            k = (w * n + i) % len(names)
            if n == 6 and i == 5 and stranger is not None:
                crop, name, ident = stranger, "stranger", None
            else:
                crop, name, ident = people[names[k]][6 + (w + i) % 5], names[k], names[k]
            label = f"{name}#{w}.{i}"
            drift = (x + 20 * (1 if i % 2 else -1), y + 10)
            actors.append(Actor(label, crop, _linear(start, end, (x, y), drift, px, 3.0)))
            shown.append(Appearance(label, ident, start, end))
    return actors, shown


# ----------------------------------------------------------------------------- instrumentation


class _Recorder:
    """Wraps a perception: records each ``process`` call's camera frame and finish time."""

    def __init__(self, perception: Any, index: dict[int, int], start: list[float]) -> None:
        self.p = perception
        self.index = index
        self.start = start
        self.calls: list[tuple[int, float, float, Any]] = []  # (camera frame, t start, t end, output)

    def process(self, image: Any) -> Any:
        if not self.start:
            self.start.append(time.perf_counter())
        t0 = time.perf_counter() - self.start[0]
        out = self.p.process(image)
        self.calls.append((self.index[id(image)], t0, time.perf_counter() - self.start[0], out))
        return out


@dataclass
class _PoolLog:
    searches: dict[int, float] = field(default_factory=dict)  # perception frame -> submit time
    search_done: list[tuple[float, int, Any]] = field(default_factory=list)  # (collected, frame, boxes)
    embeds: list[tuple[float, int, list[int]]] = field(default_factory=list)  # (submit time, frame, tracks)
    embed_done: list[tuple[float, int, list[int]]] = field(default_factory=list)


def _wrap_pool(pool: Any, log: _PoolLog, start: list[float]) -> None:
    """Time the pool's jobs from the outside (instance attributes shadow the methods)."""
    sub_s, sub_e, res = pool.submit_search, pool.submit_embed, pool.results

    def now() -> float:
        return time.perf_counter() - start[0] if start else 0.0

    def submit_search(frame: int, image: Any, **kw: Any) -> bool:
        ok = bool(sub_s(frame, image, **kw))
        if ok:
            log.searches[frame] = now()
        return ok

    def submit_embed(frame: int, job: Any, *a: Any) -> bool:
        ok = bool(sub_e(frame, job, *a))
        if ok:
            log.embeds.append((now(), frame, list(job)))
        return ok

    def results(wait: float = 0.0) -> list[Any]:
        out = res(wait)
        t = now()
        for r in out:
            if r.kind == "search":
                if not getattr(r, "partial", False):  # a search's first pass: the search goes on
                    log.search_done.append((t, r.frame, r.value[0]))
            elif r.kind == "embed":  # (a quick search on an embedding worker is not an embedding)
                log.embed_done.append((t, r.frame, list(r.job)))
        return out

    pool.submit_search, pool.submit_embed, pool.results = submit_search, submit_embed, results


# ----------------------------------------------------------------------------- one run


@dataclass
class FaceTimes:
    """One face's events, in camera frames from its appearance (``inf``: not before it left)."""

    identity: str | None
    found: float = math.inf
    first_obs: float = math.inf
    identity_at: float = math.inf
    confirmed: float = math.inf
    named: float = math.inf
    search_start: float = math.inf  # the finding search's start
    votes_taken: int = 0  # observations in the window when the identity came
    embed_queue: float = math.inf  # found -> first embedding job sent (workers)
    competing: int = 0  # other tracks' embeddings sent meanwhile (workers)


def _frames_at(t: float) -> int:
    return math.ceil(t * FPS - 1e-9)


def run_one(run: Any, camera: Any, gallery: Any, embedder: Any, imgs: list[np.ndarray],
            truths: list[dict[str, tuple]], shown: list[Appearance]) -> dict[str, Any]:
    """Run one configuration on the live clock; the per-face times and the run's figures."""
    start: list[float] = []
    index = {id(img): f for f, img in enumerate(imgs)}
    log = _PoolLog()
    p = run.build_perception(camera, gallery, embedder=embedder)
    t0 = time.perf_counter()
    p.start()
    started = time.perf_counter() - t0
    pooled = p.workers is not None  # (close() at the end drops the pool)
    if pooled:
        _wrap_pool(p.workers, log, start)
    rec = _Recorder(p, index, start)
    with p:
        _, ms, dropped = live_outputs(rec, imgs, FPS)
    pframe_cam = {out.frame: cam for cam, _, _, out in rec.calls}
    window = run.method.tracker.window
    faces = []
    for a in shown:
        ft = FaceTimes(a.identity)
        base = a.start
        for cam, ts, te, out in rec.calls:
            if not a.start <= cam < a.end or a.name not in truths[cam]:
                continue
            box = truths[cam][a.name]
            mine = [x for x in out.faces if _inside(x.box, box)]
            if not mine:
                continue
            k = _frames_at(te) - base
            tracks = [out.update.track(x.track) for x in mine]
            if math.isinf(ft.found):
                ft.found = k
                if out.full_detection and not pooled:
                    ft.search_start = _frames_at(ts) - base
            if math.isinf(ft.first_obs) and any(t.observations > 0 for t in tracks):
                ft.first_obs = k
            if math.isinf(ft.confirmed) and any(x.confirmed for x in mine):
                ft.confirmed = k
            if a.identity is not None and math.isinf(ft.identity_at) and any(x.identity == a.identity for x in mine):
                ft.identity_at = k
                ft.votes_taken = max(t.observations for t in tracks if t.identity == a.identity)
            if a.identity is not None and math.isinf(ft.named) and any(
                    x.confirmed and x.identity == a.identity for x in mine):
                ft.named = k
        if pooled:
            _worker_parts(ft, a, log, pframe_cam, truths, rec.calls)
        faces.append(ft)
    search_ms = [1e3 * (t - log.searches[f]) for t, f, _ in log.search_done if f in log.searches]
    inproc_search = [1e3 * out.timings["detect"] for *_, out in rec.calls if out.full_detection]
    submits = sorted(log.searches.values())
    return {
        "faces": faces, "ms": ms, "dropped": dropped, "start_s": started,
        "search_ms": search_ms or inproc_search,
        "search_period_ms": [1e3 * (b - a) for a, b in zip(submits, submits[1:], strict=False)],
        "embed_ms": _embed_latency(log),
        "embedded": _embedded_kinds(log, {out.frame: out for *_, out in rec.calls}, window) if pooled else
        _embedded_kinds_inproc(rec.calls, window),
    }


def _kind(track: Any, window: int) -> str:
    return "new" if track.identity is None else "filling" if track.observations < window else "reverify"


def _embedded_kinds(log: _PoolLog, outs: dict[int, Any], window: int) -> dict[str, int]:
    """How many faces the embedding jobs held, by the state of their track when sent: ``new``
    (no identity yet), ``filling`` (identity held, window not full), ``reverify`` (window full);
    and ``jobs``."""
    kinds = {"new": 0, "filling": 0, "reverify": 0, "jobs": len(log.embeds)}
    for _, f, job in log.embeds:
        out = outs.get(f)
        if out is None:
            continue
        live = {t.id: t for t in out.update.tracks}
        for tid in job:
            if tid in live:
                kinds[_kind(live[tid], window)] += 1
    return kinds


def _embedded_kinds_inproc(calls: list[Any], window: int) -> dict[str, int]:
    """:func:`_embedded_kinds` in process: the faces embedded in each frame, by their track's state
    in the frame before."""
    kinds = {"new": 0, "filling": 0, "reverify": 0, "jobs": 0}
    before: dict[int, Any] = {}
    for *_, out in calls:
        for x in out.faces:
            if x.embedded:
                prev = before.get(x.track)
                kinds["new" if prev is None else _kind(prev, window)] += 1
                kinds["jobs"] += 1
        before = {t.id: t for t in out.update.tracks}
    return kinds


def _embed_latency(log: _PoolLog) -> list[float]:
    sent = {(f, tuple(job)): t for t, f, job in log.embeds}
    return [1e3 * (t - sent[(f, tuple(job))]) for t, f, job in log.embed_done if (f, tuple(job)) in sent]


def _worker_parts(ft: FaceTimes, a: Appearance, log: _PoolLog, pframe_cam: dict[int, int],
                  truths: list[dict[str, tuple]], calls: list[Any]) -> None:
    """The finding search's start, the first embedding's queue and its competitors (workers)."""
    for _, f, boxes in log.search_done:
        cam = pframe_cam.get(f)
        if cam is None or not a.start <= cam < a.end or a.name not in truths[cam] or f not in log.searches:
            continue
        if any(_inside(b.tolist(), truths[cam][a.name]) for b in np.asarray(boxes).reshape(-1, 4)):
            ft.search_start = _frames_at(log.searches[f]) - a.start
            break
    tid, t_found = None, 0.0
    for c, _, te, out in calls:
        if a.start <= c < a.end and a.name in truths[c]:
            mine = [x for x in out.faces if _inside(x.box, truths[c][a.name])]
            if mine:
                tid, t_found = mine[0].track, te
                break
    if tid is None:
        return
    for t, _, job in log.embeds:
        if tid in job:
            ft.embed_queue = max(t - t_found, 0.0) * FPS  # sent by the frame that made the track: 0
            ft.competing = sum(len([j for j in jb if j != tid]) for tt, _, jb in log.embeds if t_found <= tt < t)
            break


# ----------------------------------------------------------------------------- statistics and output


def _q(values: Sequence[float], q: float) -> float:
    """The ``q`` quantile (nearest rank) of ``values``, ``inf`` counted as the largest (nan: none)."""
    v = sorted(values)
    if not v:
        return math.nan
    return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]


def _fmt(x: float, digits: int = 0) -> str:
    if math.isnan(x):
        return "–"
    if math.isinf(x):
        return "never"
    return f"{x:.{digits}f}"


def _summary(values: Sequence[float]) -> str:
    """``mean p90 max median`` in frames (``mean`` of the finite ones; ``never`` beyond the end)."""
    fin = [v for v in values if not math.isinf(v)]
    mean = statistics.fmean(fin) if fin else math.nan
    return (f"{_fmt(mean, 1):>6}{_fmt(_q(values, 0.9)):>6}{_fmt(max(values) if values else math.nan):>6}"
            f"{_fmt(_q(values, 0.5)):>6}")


def _seconds(values: Sequence[float]) -> str:
    return f"{_fmt(_q(values, 0.5) / FPS, 2):>6}{_fmt(_q(values, 0.9) / FPS, 2):>6}"


def _row(label: str, res: dict[str, Any], load: tuple[float, float]) -> str:
    faces: list[FaceTimes] = res["faces"]
    conf = [f.confirmed for f in faces]
    named = [f.named for f in faces if f.identity is not None]
    ms = res["ms"]
    return (f"{label:<34}{_summary(conf)} {_seconds(conf)} |{_summary(named)} {_seconds(named)} |"
            f"{sum(not math.isinf(v) for v in named):>3}/{len(named):<3}"
            f"{statistics.fmean(ms):>6.1f}{_q(ms, 0.5):>6.1f}{res['dropped']:>5}{res['start_s']:>6.1f}"
            f"  {load[0]:.1f}-{load[1]:.1f}")


_HEAD = (f"{'':<34}{'to confirmed (frames)':^24} {'(s) p50 p90':>12} |{'to named (frames)':^24} {'(s) p50 p90':>12} |"
         f"{'named':>7}{'ms':>6}{'p50':>6}{'drop':>5}{'start':>6}  load\n"
         f"{'':<34}{'mean':>6}{'p90':>6}{'max':>6}{'p50':>6} {'':>12} |{'mean':>6}{'p90':>6}{'max':>6}{'p50':>6}")


def _parts(label: str, res: dict[str, Any]) -> list[str]:
    """The breakdown rows: median / p90 (frames) of each part over the run's faces."""
    faces: list[FaceTimes] = [f for f in res["faces"] if not math.isinf(f.found)]
    named = [f for f in faces if not math.isinf(f.named)]

    def mp(values: Sequence[float], digits: int = 0) -> str:
        return f"{_fmt(_q(values, 0.5), digits):>5}/{_fmt(_q(values, 0.9), digits):<5}"

    wait = [f.search_start for f in faces if not math.isinf(f.search_start)]
    search = [f.found - f.search_start for f in faces if not math.isinf(f.search_start)]
    first = [f.first_obs - f.found for f in faces]
    votes = [f.identity_at - f.first_obs for f in faces if f.identity is not None and not math.isinf(f.first_obs)]
    confirm = [f.confirmed - f.found for f in faces]
    later = sum(f.identity_at > f.confirmed for f in named)
    queue = [f.embed_queue for f in faces if not math.isinf(f.embed_queue)]
    taken = [float(f.votes_taken) for f in named]
    sms, per = res["search_ms"], res["search_period_ms"]
    emb = res["embed_ms"]
    return [
        f"{label:<34}{mp(wait)}{mp(search)}{mp(first)}{mp(queue, 1)}{mp(votes)}{mp(taken)}{mp(confirm)}"
        f"{later:>3}/{len(named):<3}{mp(sms)}{mp(per) if per else '           '}{mp(emb) if emb else '           '}"
        f"  {res['embedded']['new']}/{res['embedded']['filling']}/{res['embedded']['reverify']}"
    ]


_PARTS_HEAD = (f"{'':<34}{'search wait':>11}{'search':>10}{'1st embed':>10}{'emb queue':>11}{'votes':>9}"
               f"{'obs held':>11}{'confirm':>9}{'id last':>9}{'search ms':>10}{'period ms':>11}{'embed ms':>10}"
               f"{'embedded new/filling/reverify':>31}\n"
               f"{'':<34}{'(all: median/p90; frames of the 30 fps clock unless ms)':<60}")


class _BusyCore:
    """A busy-loop process pinned to CPU 1 while it is open (stopped, by its own pid, at the end)."""

    def __enter__(self) -> _BusyCore:
        code = "import os\nos.sched_setaffinity(0, {1})\nwhile True:\n    pass\n"
        self.proc = subprocess.Popen([sys.executable, "-c", code])
        time.sleep(0.3)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.proc.terminate()
        self.proc.wait(5)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, nargs="+", default=[1, 3, 6], choices=[1, 3, 6])
    ap.add_argument("--sizes", type=int, nargs="+", default=[90, 52])
    ap.add_argument("--frames", type=int, default=300, help="frames per configuration (default 300, 10 s)")
    ap.add_argument("--methods", nargs="+", default=["workers", "in process", "paper"],
                    choices=["workers", "in process", "paper"])
    ap.add_argument("--loads", nargs="+", default=["idle", "busy"], choices=["idle", "busy"],
                    help="idle: both cores; busy: a busy loop pinned to CPU 1")
    ap.add_argument("--quick", action="store_true", help="3 faces at 90 px, idle, 150 frames")
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--json", type=Path, default=None, metavar="OUT",
                    help="also write the per-face samples (frames) per configuration to OUT")
    args = ap.parse_args(argv)
    if args.quick:
        args.faces, args.sizes, args.loads, args.frames = [3], [90], ["idle"], 150
    from gazesel.vision import PinholeCamera
    from gazesel.vision.identity import FaceEmbedder

    people = load_people(args.data)
    bg = load_background(args.data)
    stranger = stranger_crop(args.data)
    embedder = FaceEmbedder()
    gallery = build_gallery(people, bg, enroll=range(0, 6), embedder=embedder)
    camera = PinholeCamera.from_fov(WIDTH, HEIGHT, math.radians(60.0))
    runs = {"workers": _method(), "in process": _method({"workers": 0}), "paper": _method(base="paper")}
    print(f"Time to a named face, {WIDTH}x{HEIGHT} at {FPS:.0f} fps on the wall clock, {args.frames} frames per "
          f"configuration; {os.cpu_count()} cores; gallery: {len(people)} people (crops 0-5); faces: crops 6-10, "
          f"appearing 15 frames apart{'; 6 faces: 5 people and a stranger' if stranger is not None else ''}")
    results: list[tuple[str, dict[str, Any]]] = []
    samples: list[dict[str, Any]] = []
    for load in args.loads:
        for n in args.faces:
            for px in args.sizes:
                actors, shown = scene(people, stranger, n, px, args.frames)
                frames = list(render(actors, bg, args.frames))
                imgs = [img for img, _ in frames]
                truths = [t for _, t in frames]
                print(f"\n{load}, {n} face{'s' if n > 1 else ''}, {px} px", flush=True)
                print(_HEAD)
                for m in args.methods:
                    l0 = os.getloadavg()[0]
                    if load == "busy":
                        with _BusyCore():
                            res = run_one(runs[m], camera, gallery, embedder, imgs, truths, shown)
                    else:
                        res = run_one(runs[m], camera, gallery, embedder, imgs, truths, shown)
                    label = f"{m}"
                    print(_row(label, res, (l0, os.getloadavg()[0])), flush=True)
                    results.append((f"{load} {n}x{px} {m}", res))
                    samples.append({"load": load, "faces": n, "px": px, "method": m, "per_face": [
                        _face_json(f) for f in res["faces"]]})
    print("\nWhere the time goes, per face (median/p90; frames of the 30 fps clock; search wait: appearance -> the "
          "finding search starts; search: -> the track's first output; 1st embed: -> first identity observation "
          "in an output; emb queue: track's first output -> its first embedding job sent (workers); votes: first "
          "observation -> identity held; obs held: observations in the window then; confirm: track's first output "
          "-> confirmed; id last: faces whose identity came after confirmation / named faces)")
    print(_PARTS_HEAD)
    for label, res in results:
        for line in _parts(label, res):
            print(line)
    if args.json is not None:
        doc = {"fps": FPS, "frames": args.frames, "units": "frames of the camera clock from the face's appearance; "
               "null: not before it left", "command": "benchmarks/time_to_name.py " + " ".join(
                   sys.argv[1:] if argv is None else argv), "configs": samples}
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"\nper-face samples: {args.json}")
    return 0


def _face_json(f: FaceTimes) -> dict[str, Any]:
    """One face's events for ``--json`` (frames; ``None`` for never)."""
    def v(x: float) -> float | None:
        return None if math.isinf(x) else float(x)
    return {"identity": f.identity, "found": v(f.found), "first_embedding": v(f.first_obs),
            "identity_at": v(f.identity_at), "confirmed": v(f.confirmed), "named": v(f.named)}


if __name__ == "__main__":
    sys.exit(main())
