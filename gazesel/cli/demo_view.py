"""``gazesel demo --foxglove`` and ``--record``: the trials one after another, drawn and recorded.

:class:`DemoViewer` runs each trial (:func:`gazesel.sim.run`) in this process and, through the
run's two hooks, draws it:

* ``on_server`` (the trial's server, as soon as it is built, before any robot reports): the
  trial's recording
  (a :class:`~gazesel.fleet.recording.Recorder` on the server, one MCAP file per trial, so that
  ``gazesel replay`` reads each) and the server's view (a
  :class:`~gazesel.viz.foxglove.ServerView`: exactly what ``gazesel serve --foxglove`` draws);
* ``on_frame``: the pacing (``--speed`` times wall-clock time), one server scene per simulated
  frame and, beside it, the true world (:func:`gazesel.viz.truth.scene_from_frame`, on
  ``/gazesel/truth/scene``).

One :class:`~gazesel.viz.foxglove.FoxgloveView` draws every trial: the live viewer's timeline
runs on from one trial to the next (each trial's times are shifted by the ones before it and a
gap of :data:`GAP` s), and the first scene of a trial deletes what the last one drew. The
recordings keep each trial's own clock (the server's), as ``gazesel replay`` needs.
"""

from __future__ import annotations

import math
import os
import re
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from ._common import CommandError

GAP = 1.0
"""Seconds of the live timeline between two trials (waited at ``--speed`` when paced)."""


def trial_path(record: str, key: str, method: str, seed: int) -> str:
    """The recording of one trial: ``RUN-<scenario>-<method>-<seed>.mcap`` beside ``RUN.mcap``
    (characters other than letters, digits, ``.``, ``_`` and ``-`` in a method's name become ``_``)."""
    root, ext = os.path.splitext(record)
    if ext.lower() != ".mcap":
        root, ext = record, ".mcap"
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", method)
    return f"{root}-{key}-{safe}-{seed}{ext}"


class _Shifted:
    """The live sink with each trial's times shifted by ``offset`` (one timeline for every trial)."""

    def __init__(self, sink: Any) -> None:
        self.sink, self.offset = sink, 0.0

    def wants(self, topic: str) -> bool:
        return bool(self.sink.wants(topic))

    def write(self, topic: str, t: float, msg: Any) -> None:
        self.sink.write(topic, t + self.offset, msg)

    def close(self) -> None:
        """Nothing: the command closes the live sink."""


class _Current:
    """The recording sink of the trial running (none between trials)."""

    def __init__(self) -> None:
        self.sink: Any = None

    def wants(self, topic: str) -> bool:
        return self.sink is not None and bool(self.sink.wants(topic))

    def write(self, topic: str, t: float, msg: Any) -> None:
        if self.sink is not None:
            self.sink.write(topic, t, msg)

    def close(self) -> None:
        """Nothing: each trial's recorder closes its file."""


class DemoViewer:
    """Runs the demo's trials one after another, drawn on ``live`` (an open
    :class:`~gazesel.viz.foxglove.LiveSink`, or ``None``) at ``speed`` times wall-clock time, and
    recorded per trial (``record``: ``RUN.mcap``, see :func:`trial_path`; ``None``: no recording).
    ``fox``: :mod:`gazesel.viz.foxglove`, or ``None`` without the ``viz`` extra (then a recording
    has the server's channels only, as ``gazesel serve --record`` writes it then)."""

    def __init__(self, fox: Any, live: Any = None, record: str | None = None, speed: float = 1.0, *,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        self.fox, self.live, self.record, self.speed = fox, live, record, float(speed)
        self.clock, self.sleep = clock, sleep
        self.shifted = _Shifted(live) if live is not None else None
        self.current = _Current()
        sinks = ([self.shifted] if self.shifted is not None else []) + ([self.current] if record else [])
        self.view = fox.FoxgloveView(sinks) if fox is not None and sinks else None
        self.recordings: list[str] = []
        self.trials = 0

    def run(self, spec: tuple[Any, str, int, str, str, bool], scenarios: dict[str, Any], total: int) -> Any:
        """One trial of :func:`gazesel.cli.demo_cmd._one`'s ``spec``, drawn and recorded; its outcome."""
        from ..fleet.recording import RecordingError
        from ..sim import run as run_sim

        method, key, seed, noise, transport, keep_trace = spec
        self.trials += 1
        what = f"trial {self.trials}/{total}: scenario {key}, method {method.name}, seed {seed}"
        trial = _Trial(self, scenarios[key], what,
                       trial_path(self.record, key, method.name, seed) if self.record else None)
        try:
            outcome = run_sim(scenarios[key], seed=seed, noise=noise, method=method, transport=transport,
                              record=keep_trace, on_frame=trial.on_frame, on_server=trial.attach)
            trial.finish(outcome)
        except RecordingError as exc:  # e.g. the disk is full: what is recorded stays readable
            raise CommandError(f"--record: {exc}", 1) from None
        finally:
            trial.close()
        return outcome


class _Trial:
    """One trial's recorder, server view and pacing (see :class:`DemoViewer`)."""

    def __init__(self, viewer: DemoViewer, scenario: Any, what: str, path: str | None) -> None:
        self.v, self.scenario, self.what, self.path = viewer, scenario, what, path
        self.recorder: Any = None
        self.sview: Any = None
        self.w0: float | None = None
        self.last = 0.0

    def attach(self, server: Any) -> None:
        """The trial's server, just built: its recording and its view start here."""
        from ..fleet.recording import Recorder, RecordingError

        v, fox = self.v, self.v.fox
        if self.path is not None:
            self.recorder = Recorder(self.path, server)
            try:
                self.recorder.open()
            except RecordingError as exc:
                self.recorder = None
                raise CommandError(f"--record: {exc}", 1) from None
            v.recordings.append(self.path)
            if fox is not None:
                v.current.sink = fox.RecorderSink(self.recorder)
        if v.view is not None:
            sc = self.scenario
            self.sview = fox.ServerView(server, v.view, budget=1.0, fov_rad=min(float(sc.fov), 2 * math.pi),
                                        range_m=float(sc.detection_range))
            v.view.log(0.0, f"{self.what}: started", name="gazesel.demo")

    def on_frame(self, info: dict[str, Any]) -> None:
        """After every simulated frame: wait for its wall-clock time, then draw both layers."""
        t = float(info["t"])
        self.last = t
        v = self.v
        if v.live is not None:  # paced: the simulated clock runs at speed x wall-clock time
            now = v.clock()
            if self.w0 is None:
                self.w0 = now - t / v.speed
            left = self.w0 + t / v.speed - now
            if left > 0:
                v.sleep(left)
        if self.sview is not None and v.view is not None:
            from ..viz.truth import scene_from_frame

            self.sview.step(t, force=True)  # one scene per frame (the demo's fps)
            v.view.publish(scene_from_frame(info, self.scenario))

    def finish(self, outcome: Any) -> None:
        v = self.v
        if v.view is not None:
            if outcome.success:
                how = f"success, time to approach {outcome.time_to_approach:.1f} s"
            else:
                how = "failure (not every robot ended where the intent says)"
            v.view.log(outcome.duration, f"{self.what}: ended at t = {outcome.duration:.1f} s: {how}",
                       name="gazesel.demo")
        if v.shifted is not None:
            v.shifted.offset += outcome.duration + GAP
            v.sleep(GAP / v.speed)  # the end of a trial stays on screen a moment

    def close(self) -> None:
        self.v.current.sink = None
        rec, self.recorder = self.recorder, None
        if rec is not None:
            from ..fleet.recording import RecordingError

            try:
                rec.close()
            except RecordingError as exc:
                raise CommandError(f"--record: {exc}", 1) from None


@contextmanager
def interrupted_by_sigterm() -> Iterator[None]:
    """SIGTERM ends the demo as SIGINT does (``KeyboardInterrupt``): the recording in progress is
    closed (complete and readable) and the live viewer stopped, and the command exits 130."""
    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave SIGTERM alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)

