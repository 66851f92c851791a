"""The scene in Foxglove: live over its WebSocket protocol and into MCAP (the ``viz`` extra).

:class:`FoxgloveView` turns a :class:`~gazesel.viz.scene.Scene` into Foxglove messages, one
definition for every sink, and writes them to its sinks:

* ``/gazesel/scene`` (``foxglove.SceneUpdate``): ``robot/<name>``, a box at the robot's pose
  (its long side along its heading), its name, its camera's field of view (a wedge of lines);
  ``person/<id>``, a sphere at the fused position, the name, a gaze arrow;
  ``selection/<robot>``, a line robot -> person coloured by score (:func:`score_colour`); every
  update holds the whole scene and deletes (by id) what went away since the last one;
* ``/tf`` (``foxglove.FrameTransforms``): ``world`` -> each placed robot;
* ``/gazesel/scores`` (JSON): the aggregated person x robot table (:func:`scores_json`), every
  :data:`SCORES_PERIOD` s;
* ``/gazesel/selection`` (JSON): the selection as ``gazesel serve --json`` prints it, on every
  change and again every :data:`REPEAT` s;
* ``/gazesel/log`` (``foxglove.Log``): selections made and released, robots joined and lost,
  liveliness tokens, reports rejected and why.

Sinks: :class:`LiveSink` (a Foxglove WebSocket server with its own ``foxglove.Context``, a
bounded backlog per client) and :class:`RecorderSink` (the scene, ``/tf`` and the log into the
MCAP file of a :class:`~gazesel.fleet.recording.Recorder`, protobuf-encoded with Foxglove's
schemas, so the recording opens in Foxglove as a 3D scene). :class:`ServerView` attaches the
view to a :class:`~gazesel.fleet.server.SelectionServer` through its public hooks: the hooks
only queue what happened; :meth:`ServerView.step`, called from the serve loop (never from the
server's report path), publishes at most ``rate`` scenes per second and spends at most
``budget`` of a core on it. A message nobody subscribes to is not built. Colours: :data:`COLOURS`.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

try:
    import foxglove
    from foxglove import Context
    from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel
    from foxglove.messages import (
        ArrowPrimitive,
        Color,
        CubePrimitive,
        FrameTransform,
        FrameTransforms,
        KeyValuePair,
        LinePrimitive,
        LinePrimitiveLineType,
        Log,
        LogLevel,
        Point3,
        Pose,
        Quaternion,
        SceneEntity,
        SceneEntityDeletion,
        SceneEntityDeletionType,
        SceneUpdate,
        SpherePrimitive,
        TextPrimitive,
        Timestamp,
        Vector3,
    )
except ImportError as _exc:  # pragma: no cover - exercised by a subprocess test
    raise ImportError(f"gazesel.viz.foxglove needs foxglove-sdk ({_exc}): pip install 'gazesel[viz]'") from None

from .scene import Scene, scene_from_server, scores_json, selection_json

__all__ = ["COLOURS", "LAYER_ALPHA", "DEFAULT_BACKLOG", "DEFAULT_BUDGET", "DEFAULT_RATE", "FoxgloveView", "LiveSink",
           "RecorderSink", "REPEAT", "ReplayView", "SCORES_PERIOD", "ServerView", "TOPICS", "VizError",
           "frame_transforms", "layout", "scene_update", "score_colour"]

TOPICS = {"scene": "/gazesel/scene", "tf": "/tf", "scores": "/gazesel/scores", "selection": "/gazesel/selection",
          "log": "/gazesel/log"}
"""The topics of the view (key -> topic). A scene of another layer than ``"server"`` goes on
``/gazesel/<layer>/scene``."""

DEFAULT_RATE = 10.0
"""Scenes published per second at most (the scores table with them)."""

SCORES_PERIOD = 0.5
"""Seconds between two scores tables (a table is for reading, and a 100 x 100 one costs more than
a scene)."""

DEFAULT_BUDGET = 0.02
"""The share of one core the server view may spend publishing: after a scene that took ``c`` s
of CPU the next one waits at least ``c / budget`` s (so a huge fleet is drawn less often than
:data:`DEFAULT_RATE`, never at the cost of its selections)."""

REPEAT = 1.0
"""Seconds after which an unchanged selection is published again on ``/gazesel/selection`` (a
viewer that connects later sees it within this time)."""

DEFAULT_BACKLOG = 64
"""Messages buffered per WebSocket client (foxglove-sdk's ``message_backlog_size``; its default
is 1024): the oldest data message is dropped when a client reads slower than the view publishes,
so a slow client, or one that never reads, costs at most this many messages of memory and never
slows the server. A few seconds of every channel at :data:`DEFAULT_RATE`."""

COLOURS: dict[str, tuple[float, float, float, float]] = {
    "robot_selected": (0.15, 0.75, 0.30, 1.0),
    "robot_free": (0.35, 0.55, 0.95, 1.0),
    "robot_not_counted": (0.55, 0.55, 0.55, 0.6),
    "fov": (0.35, 0.55, 0.95, 0.5),
    "person": (1.00, 0.55, 0.10, 1.0),
    "gaze": (1.00, 0.85, 0.10, 1.0),
    "unplaced": (0.70, 0.70, 0.70, 1.0),
    "text": (1.0, 1.0, 1.0, 1.0),
}
"""RGBA of the scene: a selected robot green, an unselected live one blue, one whose report is not
counted (no liveliness token yet) grey and translucent; people orange with a yellow gaze arrow;
a thing with no known position is a grey label on the roster line; selection lines
:func:`score_colour`."""


class VizError(ValueError):
    """A viewer sink that cannot start (the port is in use, the host cannot be bound); one line."""


def score_colour(score: float) -> tuple[float, float, float, float]:
    """A selection line's RGBA by its score: red at 50 and below, through yellow (75), to green at 100."""
    f = min(max((score - 50.0) / 50.0, 0.0), 1.0)
    return (min(1.0, 2.0 - 2.0 * f), min(1.0, 2.0 * f), 0.1, 1.0)


def _c(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _yaw_q(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


_Q0 = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=_yaw_q(yaw) if yaw else _Q0)


def _stamp(t: float) -> Timestamp:
    return Timestamp.from_epoch_secs(max(t, 0.0))


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


# ---------------------------------------------------------------------- the conversion
_COLOUR_CACHE: dict[tuple[float, float, float, float], Color] = {}


LAYER_ALPHA = 0.45
"""Every layer but the server's (e.g. ``gazesel demo``'s true world) is drawn this much as opaque,
as translucent ghosts, so that it and the server's belief can be shown together and told apart."""


def _cc(rgba: tuple[float, float, float, float], alpha: float = 1.0) -> Color:
    """A colour object per RGBA (its opacity times ``alpha``), made once (the messages copy it)."""
    rgba = (rgba[0], rgba[1], rgba[2], rgba[3] * alpha)
    c = _COLOUR_CACHE.get(rgba)
    if c is None:
        c = _COLOUR_CACHE[rgba] = _c(rgba)
    return c


def _robot_parts(r: Any, alpha: float = 1.0) -> dict[str, Any]:
    """A robot's primitives (``SceneEntity`` keyword arguments); ``alpha`` scales every opacity."""
    if not r.alive:
        colour = COLOURS["robot_not_counted"]
    elif r.selected_by is not None:
        colour = COLOURS["robot_selected"]
    else:
        colour = COLOURS["robot_free"]
    label = r.name if r.placed else f"{r.name} (no pose)"
    if r.selected_by is not None:
        label += f" <- {r.selected_by}"
    texts = [TextPrimitive(pose=_pose(r.x, r.y, 0.55), billboard=True, font_size=14.0, scale_invariant=True,
                           color=_cc(COLOURS["text"] if r.placed else COLOURS["unplaced"], alpha), text=label)]
    if not r.placed:
        return {"texts": texts}
    n = max(2, int(math.degrees(r.fov_rad) // 20))
    start, step, x, y, rng = r.yaw - r.fov_rad / 2.0, r.fov_rad / n, r.x, r.y, r.range_m
    pts = [Point3(x=x, y=y, z=0.05)] + [
        Point3(x=x + rng * math.cos(start + step * k), y=y + rng * math.sin(start + step * k), z=0.05)
        for k in range(n + 1)]
    fov = LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.02, points=pts,
                        color=_cc(COLOURS["fov"] if r.alive else COLOURS["robot_not_counted"], alpha))
    return {"cubes": [CubePrimitive(pose=_pose(x, y, 0.15, r.yaw), size=_ROBOT_SIZE, color=_cc(colour, alpha))],
            "lines": [fov], "texts": texts}


_ROBOT_SIZE = Vector3(x=0.4, y=0.3, z=0.3)
_HEAD_SIZE = Vector3(x=0.25, y=0.25, z=0.25)


def _person_parts(p: Any, alpha: float = 1.0) -> dict[str, Any]:
    """A person's primitives (``SceneEntity`` keyword arguments); ``alpha`` scales every opacity."""
    label = p.identity if p.placed else f"{p.identity} (position unknown)"
    if p.selected is not None:
        label += f" -> {p.selected}"
    texts = [TextPrimitive(pose=_pose(p.x, p.y, 1.95), billboard=True, font_size=14.0, scale_invariant=True,
                           color=_cc(COLOURS["text"] if p.placed else COLOURS["unplaced"], alpha), text=label)]
    if not p.placed:
        return {"texts": texts}
    arrows = []
    if p.gaze_yaw is not None:
        length = 0.3 + 0.7 * (p.gaze_score if p.gaze_score is not None else 50.0) / 100.0
        arrows.append(ArrowPrimitive(pose=_pose(p.x, p.y, 1.6, p.gaze_yaw), shaft_length=length, shaft_diameter=0.03,
                                     head_length=0.12, head_diameter=0.08, color=_cc(COLOURS["gaze"], alpha)))
    return {"spheres": [SpherePrimitive(pose=_pose(p.x, p.y, 1.6), size=_HEAD_SIZE,
                                        color=_cc(COLOURS["person"], alpha))],
            "arrows": arrows, "texts": texts}


def _selection_parts(line: Any, r: Any, p: Any, alpha: float = 1.0) -> dict[str, Any]:
    """A selection line's primitives and metadata (``SceneEntity`` keyword arguments)."""
    colour = _cc(score_colour(round(line.score)), alpha)  # whole points: a bounded set of colour objects
    return {
        "lines": [LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.05,
                                points=[Point3(x=r.x, y=r.y, z=0.35), Point3(x=p.x, y=p.y, z=1.2)], color=colour)],
        "texts": [TextPrimitive(pose=_pose((r.x + p.x) / 2, (r.y + p.y) / 2, 0.9), billboard=True, font_size=12.0,
                                scale_invariant=True, color=colour, text=f"{line.score:.0f}")],
        "metadata": [KeyValuePair(key="identity", value=line.identity)]}


def scene_update(scene: Scene, previous: Iterable[str] = (), cache: dict[Any, Any] | None = None
                 ) -> tuple[SceneUpdate, list[str]]:
    """The scene as one ``SceneUpdate`` (every entity, and a deletion of each id of ``previous``
    that is gone) and the ids it holds (the next call's ``previous``). ``cache``: the primitives of
    the last call, by the view they drew (a robot that has not moved, a person who is where they
    were, are not drawn again; only the entities, with this scene's time, are new); it is replaced
    by this call's, so it never holds more than one scene."""
    ts = _stamp(scene.time)
    frame = scene.frame_id
    alpha = 1.0 if scene.layer == "server" else LAYER_ALPHA
    old = cache if cache is not None else {}
    new: dict[Any, Any] = {}
    entities, ids = [], []
    for r in scene.robots:
        parts = old.get(r) or _robot_parts(r, alpha)
        new[r] = parts
        ids.append(f"robot/{r.name}")
        entities.append(SceneEntity(timestamp=ts, frame_id=frame, id=ids[-1], **parts))
    for p in scene.people:
        parts = old.get(p) or _person_parts(p, alpha)
        new[p] = parts
        ids.append(f"person/{p.identity}")
        entities.append(SceneEntity(timestamp=ts, frame_id=frame, id=ids[-1], **parts))
    for line in scene.selections:
        rv, pv = scene.robot(line.robot), scene.person(line.identity)
        if rv is None or pv is None:
            continue
        key = (line, rv.x, rv.y, pv.x, pv.y)
        parts = old.get(key) or _selection_parts(line, rv, pv, alpha)
        new[key] = parts
        ids.append(f"selection/{line.robot}")
        entities.append(SceneEntity(timestamp=ts, frame_id=frame, id=ids[-1], **parts))
    if cache is not None:
        cache.clear()
        cache.update(new)
    now = set(ids)
    gone = [i for i in previous if i not in now]
    deletions = [SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.MatchingId, id=i) for i in gone]
    return SceneUpdate(deletions=deletions, entities=entities), ids


def frame_transforms(scene: Scene) -> FrameTransforms:
    """``world`` -> each placed robot (child frame: the robot's name)."""
    ts = _stamp(scene.time)
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=ts, parent_frame_id=scene.frame_id, child_frame_id=r.name,
                       translation=Vector3(x=r.x, y=r.y, z=0.0), rotation=_yaw_q(r.yaw))
        for r in scene.robots if r.placed])


# ---------------------------------------------------------------------- sinks
_JSON_SCHEMAS = {
    "scores": {"title": "gazesel.Scores", "type": "object", "properties": {
        "time": {"type": "number"}, "robots": {"type": "array", "items": {"type": "string"}},
        "identities": {"type": "array", "items": {"type": "string"}},
        "rows": {"type": "array", "items": {"type": "object"}}}},
    "selection": {"title": "gazesel.Selection", "type": "object", "properties": {
        "seq": {"type": "integer"}, "alive": {"type": "array", "items": {"type": "string"}},
        "selection": {"type": "array", "items": {"type": "object", "properties": {
            "robot": {"type": "string"}, "identity": {"type": "string"}, "score": {"type": ["number", "null"]}}}}}},
}


class LiveSink:
    """A Foxglove WebSocket server on ``host:port`` (0: any free port, :attr:`port` says which) with
    its own ``foxglove.Context`` and at most ``backlog`` messages buffered per client
    (:data:`DEFAULT_BACKLOG`). ``open()`` starts it (:class:`VizError` if it cannot listen);
    ``close()`` (idempotent) stops it."""

    topics = frozenset(TOPICS.values())

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, *, backlog: int = DEFAULT_BACKLOG,
                 name: str = "gazesel") -> None:
        if isinstance(backlog, bool) or not isinstance(backlog, int) or backlog < 1:
            raise ValueError(f"backlog: expected a positive number of messages, got {backlog!r}")
        self.host, self.port, self.backlog, self.name = host, int(port), backlog, name
        self._ctx: Any = None
        self._server: Any = None
        self._ch: dict[str, Any] = {}

    def open(self) -> None:
        if self._server is not None:
            return
        self._ctx = Context()
        try:
            self._server = foxglove.start_server(name=self.name, host=self.host, port=self.port, context=self._ctx,
                                                 message_backlog_size=self.backlog)
        except RuntimeError as exc:
            why = str(exc).removeprefix("FoxgloveError: ").removeprefix("Failed to bind port: ")
            raise VizError(f"cannot listen on {self.host}:{self.port}: {why}") from None
        self.port = int(self._server.port)
        ctx = self._ctx
        self._ch = {
            TOPICS["scene"]: SceneUpdateChannel(TOPICS["scene"], context=ctx),
            TOPICS["tf"]: FrameTransformsChannel(TOPICS["tf"], context=ctx),
            TOPICS["log"]: LogChannel(TOPICS["log"], context=ctx),
            TOPICS["scores"]: foxglove.Channel(TOPICS["scores"], schema=_JSON_SCHEMAS["scores"], context=ctx),
            TOPICS["selection"]: foxglove.Channel(TOPICS["selection"], schema=_JSON_SCHEMAS["selection"], context=ctx),
        }

    def _channel(self, topic: str) -> Any:
        ch = self._ch.get(topic)
        if ch is None and self._ctx is not None and topic.endswith("/scene"):  # another layer's scene
            ch = self._ch[topic] = SceneUpdateChannel(topic, context=self._ctx)
        return ch

    def wants(self, topic: str) -> bool:
        """Whether a client subscribes to ``topic`` (else nothing is built for it)."""
        ch = self._channel(topic)
        return ch is not None and ch.has_sinks()

    def write(self, topic: str, t: float, msg: Any) -> None:
        ch = self._channel(topic)
        if ch is not None:
            ch.log(msg, log_time=_ns(t))

    def close(self) -> None:
        server, self._server = self._server, None
        if server is not None:
            for ch in self._ch.values():
                ch.close()
            self._ch = {}
            server.stop()
        self._ctx = None


class RecorderSink:
    """The scene channels (``/gazesel/scene``, ``/tf``, ``/gazesel/log``) into the MCAP file of an
    open :class:`~gazesel.fleet.recording.Recorder` (its :meth:`~Recorder.add_channel`), protobuf
    with Foxglove's schemas; each channel is added with its first message."""

    topics = frozenset({TOPICS["scene"], TOPICS["tf"], TOPICS["log"]})

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder
        self._ch: dict[str, int] = {}

    def wants(self, topic: str) -> bool:
        return topic in self.topics or (topic.startswith("/gazesel/") and topic.endswith("/scene"))

    def write(self, topic: str, t: float, msg: Any) -> None:
        cid = self._ch.get(topic)
        if cid is None:
            schema = type(msg).get_schema()
            cid = self._ch[topic] = self.recorder.add_channel(
                topic, message_encoding="protobuf", schema_name=schema.name, schema_encoding=schema.encoding,
                schema_data=schema.data)
        self.recorder.write_message(cid, t, msg.encode())

    def close(self) -> None:
        """Nothing to do: the recorder closes its file."""


# ---------------------------------------------------------------------- the view
class FoxgloveView:
    """Scenes, tables, selections and log lines to ``sinks`` (:class:`LiveSink`,
    :class:`RecorderSink`, or anything with ``wants(topic)``, ``write(topic, t, msg)`` and
    ``close()``). The deletions of a scene's update are relative to the last scene of its layer."""

    def __init__(self, sinks: Iterable[Any] = ()) -> None:
        self.sinks = list(sinks)
        self._ids: dict[str, list[str]] = {}
        self._cache: dict[str, dict[Any, Any]] = {}  # per scene topic: the last scene's primitives
        self.published = 0

    def _to(self, topic: str) -> list[Any]:
        return [s for s in self.sinks if s.wants(topic)]

    def publish(self, scene: Scene) -> None:
        """The scene (``/gazesel/scene``, or ``/gazesel/<layer>/scene``) and its ``/tf``."""
        topic = TOPICS["scene"] if scene.layer == "server" else f"/gazesel/{scene.layer}/scene"
        to = self._to(topic)
        if to:
            cache = self._cache.setdefault(topic, {})
            update, self._ids[topic] = scene_update(scene, self._ids.get(topic, ()), cache)
            for s in to:
                s.write(topic, scene.time, update)
        else:
            self._ids.pop(topic, None)  # a client that subscribes later gets the whole scene anyway
            self._cache.pop(topic, None)
        if scene.layer == "server":
            tf = self._to(TOPICS["tf"])
            if tf:
                msg = frame_transforms(scene)
                for s in tf:
                    s.write(TOPICS["tf"], scene.time, msg)
        self.published += 1

    def publish_json(self, key: str, t: float, obj: dict[str, Any] | Callable[[], dict[str, Any]]) -> None:
        """``obj`` (or what calling it returns: built only when someone subscribes) on the JSON
        topic ``TOPICS[key]`` (``"scores"`` or ``"selection"``)."""
        to = self._to(TOPICS[key])
        if not to:
            return
        value = obj() if callable(obj) else obj
        data = json.dumps(value).encode()
        for s in to:
            s.write(TOPICS[key], t, data)

    def log(self, t: float, message: str, level: str = "info", name: str = "gazesel.server") -> None:
        """A line on ``/gazesel/log`` (``level``: debug, info, warning or error)."""
        to = self._to(TOPICS["log"])
        if not to:
            return
        lv = {"debug": LogLevel.Debug, "info": LogLevel.Info, "warning": LogLevel.Warning, "error": LogLevel.Error}
        msg = Log(timestamp=_stamp(t), level=lv.get(level, LogLevel.Info), message=message, name=name)
        for s in to:
            s.write(TOPICS["log"], t, msg)

    def close(self) -> None:
        for s in self.sinks:
            s.close()


_REASONS = {
    "oversized": "the frame is larger than the transport's cap", "malformed": "the frame does not decode",
    "version": "an unknown schema version", "unauthenticated": "no valid HMAC tag",
    "wrong_fleet": "a report of another fleet", "wrong_robot": "sent on another robot's key",
    "stale": "its stamp is older than max_age (clock skew?)", "future": "its stamp is ahead of the server's clock",
    "duplicate": "a seq already taken", "out_of_order": "a seq older than the last taken",
    "over_limit": "beyond the server's limits (identities, robots, cells)",
    "invalid_id": "a robot id breaking the id rule",
}


class ServerView:
    """A :class:`FoxgloveView` of a running :class:`~gazesel.fleet.server.SelectionServer`.

    Built, it attaches to the server's public hooks (a listener, an alive hook); they only queue
    what happened (bounded). :meth:`step` — from the loop that drives the server, e.g. after each
    ``ServerNode.step`` — publishes, at most ``rate`` times per second of the server's clock, the
    scene (:func:`~gazesel.viz.scene.scene_from_server`), ``/tf`` and the scores table, and the log
    lines and selections queued since (rejections: the server's counters, by reason, since the
    last look)."""

    def __init__(self, server: Any, view: FoxgloveView, *, rate: float = DEFAULT_RATE, budget: float = DEFAULT_BUDGET,
                 **scene_options: Any) -> None:
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate: expected a positive number of scenes per second, got {rate!r}")
        if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not 0 < budget <= 1:
            raise ValueError(f"budget: expected a share of one core in (0, 1], got {budget!r}")
        self.server, self.view, self.period, self.budget = server, view, 1.0 / float(rate), float(budget)
        self._scores_at = -math.inf
        self.scene_options = scene_options
        self._queue: deque[tuple[str, Any]] = deque(maxlen=4096)
        self._dropped = 0
        self._last: Any = None  # the last selection update logged
        self._next = -math.inf
        self._rejected = dict(server.counters.rejected)
        self._selection_at = -math.inf  # when the selection was last published (repeated every REPEAT s)
        self.step_seconds: deque[float] = deque(maxlen=4096)  # wall time of each publishing step
        server.add_listener(self._on_update)
        server.add_alive_hook(self._on_alive)

    def _push(self, item: tuple[str, Any]) -> None:
        if len(self._queue) == self._queue.maxlen:
            self._dropped += 1
        self._queue.append(item)

    def _on_update(self, update: Any) -> None:
        self._push(("update", update))

    def _on_alive(self, robot: str, alive: bool, now: float) -> None:
        self._push(("token", (robot, alive, now)))

    def step(self, now: float | None = None, *, force: bool = False) -> bool:
        """Publish what is queued, and the scene if its period has passed (or ``force``); returns
        whether a scene was published."""
        c0 = time.thread_time()
        t = self.server.now(now)
        self._drain(t)
        nxt, period = self._next, self.period
        if not force and nxt - 10 * period <= t < nxt:  # (a clock gone back by more: start again)
            return False
        t0 = time.perf_counter()
        server = self.server
        self._log_rejections(t)
        if not t - REPEAT < self._selection_at <= t:  # for a viewer that came after the last change
            self._selection_at = t
            self.view.publish_json("selection", t, lambda: selection_json(server.last_update))
        self.view.publish(scene_from_server(server, t, **self.scene_options))
        if not t - SCORES_PERIOD < self._scores_at <= t:

            def table() -> dict[str, Any]:
                robots, identities, mean = server.aggregated(t)
                return scores_json(robots, identities, mean, t)

            self._scores_at = t
            self.view.publish_json("scores", t, table)
        cost = time.thread_time() - c0
        # the next scene after the period, and after cost / budget: the view's share of a core stays
        # at most `budget` however large the fleet (a scene of 100 robots costs a few ms)
        wait = max(period, cost / self.budget)
        self._next = nxt + wait if nxt <= t < nxt + period and wait == period else t + wait
        self.step_seconds.append(time.perf_counter() - t0)
        return True

    def _drain(self, t: float) -> None:
        v = self.view
        if self._dropped:
            v.log(t, f"{self._dropped} events were not shown (the view fell behind)", "warning")
            self._dropped = 0
        while self._queue:
            kind, item = self._queue.popleft()
            if kind == "token":
                robot, alive, at = item
                v.log(at, f"{robot}: liveliness token {'appeared' if alive else 'went'}")
                continue
            for line in _changes(self._last, item):
                v.log(item.stamp, line)
            self._last = item
            self._selection_at = item.stamp
            v.publish_json("selection", item.stamp, selection_json(item))

    def _log_rejections(self, t: float) -> None:
        now = self.server.counters.rejected
        diff = {k: n - self._rejected.get(k, 0) for k, n in now.items() if n != self._rejected.get(k, 0)}
        if diff:
            self._rejected = dict(now)
            parts = "; ".join(f"{k} {n} ({_REASONS.get(k, k)})" for k, n in sorted(diff.items()))
            self.view.log(t, f"rejected {sum(diff.values())} report(s): {parts}", "warning")


def _changes(before: Any, after: Any) -> list[str]:
    """Log lines from one selection update to the next: robots that joined or were lost, selections
    made, changed and released."""
    old = {} if before is None else {e.robot: e for e in before.entries}
    new = {e.robot: e for e in after.entries}
    was, now = set(() if before is None else before.alive), set(after.alive)
    out = [f"{r} joined (its reports count)" for r in sorted(now - was)]
    out += [f"{r} lost (no fresh counted report)" for r in sorted(was - now)]
    for r in sorted(set(old) | set(new)):
        a = old[r].identity if r in old else None
        b = new[r].identity if r in new else None
        if a == b:
            continue
        if a is not None:
            out.append(f"{r} released by {a}")
        if b is not None:
            score = new[r].score
            out.append(f"{r} selected by {b}" + ("" if score is None else f" (score {score:.1f})"))
    return out


class ReplayView:
    """Paces a replay (:func:`gazesel.fleet.recording.replay`'s ``observe``) at ``speed`` times the
    recorded clock and draws the replaying server with a :class:`ServerView` on ``view``: called
    before each recorded event, it publishes the scene at ``rate`` per second of the recorded
    clock while it waits for the event's wall-clock time. ``finish()`` publishes the last scene."""

    def __init__(self, view: FoxgloveView, *, speed: float = 1.0, rate: float = DEFAULT_RATE,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed: expected a positive finite factor of the recorded clock, got {speed!r}")
        self.view, self.speed, self.rate = view, float(speed), rate
        self._clock, self._sleep = clock, sleep
        self.server_view: ServerView | None = None
        self._t0 = self._w0 = 0.0
        self._last = -math.inf

    def __call__(self, server: Any, t: float) -> None:
        if self.server_view is None or self.server_view.server is not server:
            self.server_view = ServerView(server, self.view, rate=self.rate)
            self._t0, self._w0 = t, self._clock()
        sv = self.server_view
        if t < self._last:  # recorded times that go back (a recording's clock jumped): start the pacing again
            self._t0, self._w0 = t, self._clock()
        self._last = t
        while True:
            left = self._w0 + (t - self._t0) / self.speed - self._clock()
            at = min(t, self._t0 + (self._clock() - self._w0) * self.speed)
            sv.step(max(at, self._t0))
            if left <= 0:
                return
            self._sleep(min(left, sv.period / self.speed))

    def finish(self) -> None:
        if self.server_view is not None:
            self.server_view.step(self._last, force=True)


def layout() -> str:
    """The Foxglove layout shipped as ``docs/foxglove-layout.json`` (JSON text, foxglove-sdk's
    ``foxglove.layouts``): a 3D panel following ``world`` with ``/gazesel/scene`` shown, the
    scores table (``/gazesel/scores.rows``), the selection (raw message ``/gazesel/selection``)
    and the log (``/gazesel/log``)."""
    import foxglove.layouts as fl

    three_d = fl.ThreeDeePanel(title="fleet", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world", follow_mode="follow-pose",
        camera_state=fl.ThreeDeeCameraState(distance=14.0, perspective=True, phi=45.0, target_offset=(2.0, 2.0, 0.0)),
        topics={TOPICS["scene"]: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(frame_id="world", size=20.0, divisions=20.0)}))
    table = fl.TablePanel(title="scores (robot x person)", config=fl.TableConfig(topic_path=f"{TOPICS['scores']}.rows"))
    selection = fl.RawMessagesPanel(title="selection", config=fl.RawMessagesConfig(
        topic_path=TOPICS["selection"], expansion="all"))
    log = fl.LogPanel(title="log", config=fl.LogConfig(topic_to_render=TOPICS["log"], min_log_level=1))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=table), fl.SplitItem(proportion=1, content=selection),
        fl.SplitItem(proportion=2, content=log)])
    root = fl.SplitContainer(direction="row", items=[fl.SplitItem(proportion=3, content=three_d),
                                                      fl.SplitItem(proportion=2, content=right)])
    return json.dumps(json.loads(fl.Layout(content=root).to_json()), indent=2) + "\n"
