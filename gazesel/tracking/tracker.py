"""``FaceTracker``: the paper's face trackers with identity windows (section III-A).

Per update (one camera frame), in this order:

1. **Predict.** Every live track's filters step forward (``dt`` from the timestamps when
   they are given, else the filter's default step). With the default
   :class:`~gazesel.tracking.NoFilterFactory` nothing changes (the paper's behaviour).
2. **Associate.** A detection may continue a track when its centre lies in the track's last
   box scaled by ``search_scale`` (2: "the area of twice the face size in the previous
   frame"); competition is solved optimally (:func:`~gazesel.tracking.associate`).
3. **Create.** Every detection that continues no track starts a new one ("when a new face is
   detected in the image, we initiate a new face tracker"). Track ids count up from 0 per
   tracker instance and are never reused.
4. **Lifecycle.** A track detected this frame adds a hit; one not detected adds a miss. A
   track becomes *confirmed* (the paper's "effective") once it has been detected in
   ``confirm_after`` (5) consecutive frames, or (``confirm_on_identity``) once it holds an
   identity, and stays confirmed until removed; a miss resets the run of consecutive
   detections. A track is removed when it has not been detected in ``remove_after`` (3)
   consecutive frames.
5. **Identity.** A detection's identity observation (a vote or a confidence row) enters
   its track's window of the last ``window`` (5) observations; then all live tracks are
   matched to identities with the Hungarian algorithm on the summed windows (Table I ->
   Table II, :func:`~gazesel.tracking.match_identities`), so no identity is held twice.

The tracker never reads the clock: time is the count of updates, or the ``timestamp``
given to each update.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import Range, as_real_array, check_finite, check_int, check_label_list, check_ranges, ranged
from .association import as_boxes, associate
from .identity import IdentityWindow, match_identities
from .smoothing import DEFAULT_SMOOTHING, FilterFactory, NoFilterFactory, PoseFilter, SmoothingConfig

__all__ = ["TrackerConfig", "Track", "TrackUpdate", "FaceTracker"]

_POSE_ANGULAR = (False, False, True)
_THETA_ANGULAR = (True,)


@dataclass(frozen=True)
class TrackerConfig:
    """Every number of the tracker; the defaults are gazesel's, :data:`gazesel.methods.PAPER`
    holds the paper's (section III-A: ``window`` 5, ``remove_after`` 3, no size gate, no
    confidence floor, no hysteresis).

    * ``search_scale`` — a detection continues a track when its centre lies in the track's
      last box scaled by this factor about its centre (2: twice the face size, the paper's;
      in (0, 100]).
    * ``max_size_ratio`` — and, when finite, when its width is within this factor of the
      track's last box (2: a false positive inside a near face's box cannot take over the
      face's track; ``inf``: the paper's search area only; see
      :mod:`gazesel.tracking.association`; in [1, 100] or ``inf``).
    * ``window`` — identity observations buffered per track (15; the paper: 5; 1 to 10,000).
    * ``confirm_after`` — consecutive detected frames after which a track is effective (5;
      1 to 1,000,000).
    * ``remove_after`` — consecutive missed frames after which a track is removed (10; the
      paper: 3; 1 to 1,000,000).
    * ``min_identity_confidence`` — a track can hold an identity only when its window's
      confidence in it exceeds this (2: at least 3 votes; the paper: 0, any evidence; in
      [0, 1e6]).
    * ``identity_hysteresis`` — bonus for a track's previous identity in the matching
      (5 votes; the paper: 0, plain Hungarian matching every frame; in [0, 1e6]).
    * ``ego_motion`` — before each update, move every track's box by the image shift of the
      robot's own turn since the previous frame (:func:`turn_boxes`; the perception that
      owns the tracker knows the camera and the robot's pose), so a robot turning fast keeps
      its tracks (the paper: off).
    * ``confirm_on_identity`` — a detected track that holds an identity is confirmed at once,
      before ``confirm_after`` frames: its face matched an enrolled person's face
      (``min_identity_confidence`` of evidence in its window), which no false detection
      does, so the frame count has nothing left to prove (the paper: off, only the count).

    Measured: docs/results.md (each choice's effect on the simulated experiments).
    """

    search_scale: float = ranged(2.0, Range(0.0, 100.0, low_open=True))
    max_size_ratio: float = ranged(2.0, Range(1.0, 100.0, inf=True))
    window: int = ranged(15, Range(1, 10_000, integer=True))
    confirm_after: int = ranged(5, Range(1, 1_000_000, integer=True))
    remove_after: int = ranged(10, Range(1, 1_000_000, integer=True))
    min_identity_confidence: float = ranged(2.0, Range(0.0, 1e6))
    identity_hysteresis: float = ranged(5.0, Range(0.0, 1e6))
    ego_motion: bool = True
    confirm_on_identity: bool = True

    def __post_init__(self) -> None:
        check_ranges(self)
        for name in ("ego_motion", "confirm_on_identity"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"{name}: expected a bool, got {type(value).__name__} {value!r}")
            object.__setattr__(self, name, bool(value))


@dataclass(frozen=True, eq=False)
class Track:
    """A snapshot of one track after an update (arrays are copies owned by the snapshot).

    * ``id`` — unique within its tracker, never reused.
    * ``detection`` — index of the detection this track used in this update, ``None`` if missed.
    * ``box`` — last detected box ``(x0, y0, x1, y1)``.
    * ``age`` — updates since creation (1 in the update that created it).
    * ``hits`` — updates in which it was detected; ``hit_streak`` — of those, the current
      run of consecutive ones; ``misses`` — current run of consecutive missed updates.
    * ``confirmed`` — the paper's "effective": detected in ``confirm_after`` consecutive
      updates at some point.
    * ``identity`` — the identity label matched to it this update, or ``None``;
      ``identity_index`` — its column in the confidence matrix (``-1`` for none);
      ``identity_confidence`` — its entry in the confidence matrix (0 for none).
    * ``confidences`` — its row of the confidence matrix (the window's sum, ``(K,)``);
      ``observations`` — how many observations the window holds.
    * ``pose`` — world face pose ``(x, y, yaw)`` estimate (filtered if a filter is set), or
      ``None`` if no pose was ever given; ``theta`` likewise for the gaze offset (radians).
    * ``payload`` — the payload of the last detection it used (``None`` if none was given).
    * ``first_frame`` / ``last_frame`` — indices of the update that created it and of the
      last update in which it was detected.
    """

    id: int
    detection: int | None
    box: NDArray[np.float64]
    age: int
    hits: int
    hit_streak: int
    misses: int
    confirmed: bool
    identity: Hashable | None
    identity_index: int
    identity_confidence: float
    confidences: NDArray[np.float64]
    observations: int
    pose: NDArray[np.float64] | None
    theta: float | None
    payload: Any
    first_frame: int
    last_frame: int

    @property
    def identity_share(self) -> float:
        """How much of its window's evidence is for the identity it holds, in [0, 1] (0 without
        one): its confidence over the window's observations, or over the window's summed
        confidences where observations count more than one vote (a clear match)."""
        if self.identity is None or not self.observations:
            return 0.0
        return float(self.identity_confidence) / max(float(self.observations), float(np.sum(self.confidences)))

    @property
    def detected(self) -> bool:
        """Whether the track used a detection in this update."""
        return self.detection is not None


@dataclass(frozen=True, eq=False)
class TrackUpdate:
    """The outcome of one :meth:`FaceTracker.update`.

    ``tracks`` are the live tracks after the update, by increasing id (missed tracks that
    are not yet removed included); ``removed`` the tracks removed in this update (their
    final state); ``detection_track[d]`` the id of the track detection ``d`` continued or
    started; ``confidence`` the confidence matrix (Table I), one row per entry of ``tracks``
    and one column per entry of ``identities``.
    """

    frame: int
    timestamp: float | None
    tracks: tuple[Track, ...]
    removed: tuple[Track, ...]
    created: tuple[int, ...]
    detection_track: NDArray[np.int64]
    identities: tuple[Hashable, ...]
    confidence: NDArray[np.float64]

    def __iter__(self) -> Iterator[Track]:
        return iter(self.tracks)

    def __len__(self) -> int:
        return len(self.tracks)

    def track(self, track_id: int) -> Track:
        """The live track with this id (``KeyError`` if it is not live)."""
        for t in self.tracks:
            if t.id == track_id:
                return t
        raise KeyError(f"track {track_id} is not live in frame {self.frame}")

    @property
    def confirmed(self) -> tuple[Track, ...]:
        """The live confirmed ("effective") tracks."""
        return tuple(t for t in self.tracks if t.confirmed)

    def identity_map(self, confirmed_only: bool = True) -> dict[Hashable, int]:
        """``{identity: track id}`` for the tracks that hold an identity."""
        return {
            t.identity: t.id
            for t in self.tracks
            if t.identity is not None and (t.confirmed or not confirmed_only)
        }


@dataclass(eq=False)
class _TrackState:
    id: int
    box: NDArray[np.float64]
    window: IdentityWindow
    first_frame: int
    last_frame: int
    age: int = 1
    hits: int = 1
    hit_streak: int = 1
    misses: int = 0
    confirmed: bool = False
    detection: int | None = None
    identity_index: int = -1
    pose_filter: PoseFilter | None = None
    theta_filter: PoseFilter | None = None
    payload: Any = None


class FaceTracker:
    """The paper's multi-face tracker with identity windows (section III-A).

    ``identities`` is the list of identity labels (the gallery's names; votes and
    confidence columns index it) or an integer ``K`` for labels ``0..K-1``. ``config`` is a
    :class:`TrackerConfig` (default: gazesel's); keyword ``overrides`` replace single fields
    of it, e.g. ``FaceTracker(["Mary", "Andy"], remove_after=5)``. ``smoothing`` is the
    Kalman filter on each track's pose and theta (:class:`~gazesel.tracking.SmoothingConfig`,
    default gazesel's; ``None``: the paper's raw measurements); ``filter_factory`` replaces
    it with any :class:`~gazesel.tracking.FilterFactory`.
    """

    def __init__(
        self,
        identities: Sequence[Hashable] | int,
        config: TrackerConfig | None = None,
        *,
        smoothing: SmoothingConfig | None = DEFAULT_SMOOTHING,
        filter_factory: FilterFactory | None = None,
        **overrides: Any,
    ) -> None:
        if isinstance(identities, (bool, np.bool_)):
            raise TypeError("identities: expected a sequence of labels or a count, got a bool")
        if isinstance(identities, (int, np.integer)):
            n = check_int(identities, "identities", low=0)
            labels: list[Hashable] = list(range(n))
        else:
            try:
                n_given = len(identities)
            except TypeError:
                raise TypeError(
                    f"identities: expected a sequence of labels or a count, got {type(identities).__name__}"
                ) from None
            labels = check_label_list(identities, n_given, "identities")
        if config is None:
            config = TrackerConfig()
        elif not isinstance(config, TrackerConfig):
            raise TypeError(f"config: expected a TrackerConfig, got {type(config).__name__}")
        if overrides:
            names = {f.name for f in dataclasses.fields(TrackerConfig)}
            unknown = sorted(set(overrides) - names)
            if unknown:
                raise TypeError(f"unexpected keyword argument(s) {unknown}; TrackerConfig fields are {sorted(names)}")
            config = dataclasses.replace(config, **overrides)
        if smoothing is not None and not isinstance(smoothing, SmoothingConfig):
            raise TypeError(f"smoothing: expected a SmoothingConfig or None, got {type(smoothing).__name__}")
        if filter_factory is None:
            filter_factory = NoFilterFactory() if smoothing is None else smoothing.factory()
        elif not callable(getattr(filter_factory, "create_filter", None)):
            raise TypeError(
                "filter_factory: expected an object with create_filter(z0, angular), "
                f"got {type(filter_factory).__name__}"
            )
        self._labels: tuple[Hashable, ...] = tuple(labels)
        self._config = config
        self._factory = filter_factory
        self._tracks: list[_TrackState] = []
        self._next_id = 0
        self._frame = 0
        self._last_timestamp: float | None = None
        self._timed: bool | None = None
        self._last_confidence = np.zeros((0, len(labels)))
        self._last_yaw: float | None = None

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> TrackerConfig:
        return self._config

    @property
    def identities(self) -> tuple[Hashable, ...]:
        return self._labels

    @property
    def filter_factory(self) -> FilterFactory:
        return self._factory

    @property
    def frame_count(self) -> int:
        """The number of updates so far (the next update's frame index)."""
        return self._frame

    @property
    def next_id(self) -> int:
        """The id the next new track will get."""
        return self._next_id

    @property
    def track_ids(self) -> tuple[int, ...]:
        """Ids of the live tracks, increasing."""
        return tuple(t.id for t in self._tracks)

    @property
    def tracks(self) -> tuple[Track, ...]:
        """Snapshots of the live tracks as of the last update."""
        return tuple(self._snapshot(t, i) for i, t in enumerate(self._tracks))

    def confidence_matrix(self) -> tuple[tuple[int, ...], NDArray[np.float64]]:
        """``(track_ids, confidence)``: the live tracks' confidence matrix (Table I), a copy."""
        return self.track_ids, self._confidence()

    # ------------------------------------------------------------------ peeking
    def match(self, detections: Any) -> NDArray[np.int64]:
        """Which live track each detection would continue (``-1``: it would start one).

        Does not change the tracker: :meth:`update` with the same detections makes the same
        association. A pipeline uses it to decide which faces need an identity embedding
        before it calls :meth:`update` with the observations.
        """
        boxes = as_boxes(detections, "detections")
        out = np.full(boxes.shape[0], -1, dtype=np.int64)
        if self._tracks and boxes.shape[0]:
            t_idx, d_idx = associate(np.stack([t.box for t in self._tracks]), boxes, self._config.search_scale,
                                     self._config.max_size_ratio)
            out[d_idx] = [self._tracks[i].id for i in t_idx.tolist()]
        return out

    # ------------------------------------------------------------------ ego-motion
    def follow_turn(self, yaw: float, *, focal: float, centre: float) -> None:
        """With :attr:`TrackerConfig.ego_motion`, move the boxes by the camera's turn since the
        previous call: the robot's yaw ``yaw`` (rad) now, a pinhole camera of ``focal`` and
        principal column ``centre`` (pixels; :func:`~gazesel.tracking.egomotion.turn_boxes`).
        The first call only remembers the yaw."""
        from ..geometry import wrap_angle
        from .egomotion import turn_boxes

        last, self._last_yaw = self._last_yaw, float(yaw)
        if last is None or not self._config.ego_motion:
            return
        dyaw = float(wrap_angle(self._last_yaw - last))
        if dyaw != 0.0:
            self.move_boxes(lambda b: turn_boxes(b, dyaw, focal=focal, centre=centre))

    def move_boxes(self, motion: Any) -> None:
        """Move every live track's last box by the camera's own motion before the next update.

        ``motion`` is a callable mapping the live tracks' boxes ``(n, 4)`` ``xyxy`` (pixels,
        a copy) to where those faces will appear after the camera moved, another ``(n, 4)``
        array: e.g. the image shift of the robot's yaw change, which its camera model knows.
        Without it (the paper's tracker) a robot turning fast moves faces past the search
        area and their tracks restart. Only the boxes change (association); filters,
        identity windows and counters do not. Nothing passed in is modified.
        """
        if not callable(motion):
            raise TypeError(f"motion: expected a callable mapping boxes (n, 4) to (n, 4), got {type(motion).__name__}")
        if not self._tracks:
            return
        old = np.stack([t.box for t in self._tracks])
        new = as_boxes(motion(old.copy()), "motion(boxes)")
        if new.shape != old.shape:
            raise ValueError(f"motion(boxes): expected shape {old.shape} (one box per live track), got {new.shape}")
        for t, b in zip(self._tracks, new, strict=True):
            t.box = np.array(b, dtype=np.float64, copy=True)

    # ------------------------------------------------------------------ update
    def update(
        self,
        detections: Any,
        *,
        votes: Any = None,
        confidences: Any = None,
        observed: Any = None,
        poses: Any = None,
        thetas: Any = None,
        payloads: Sequence[Any] | None = None,
        timestamp: float | None = None,
    ) -> TrackUpdate:
        """Fold in one frame's detections and return the tracks after it.

        ``detections``: boxes ``(n, 4)`` ``xyxy`` in pixels, or an object with ``.xyxy``.
        Identity observations, one per detection (at most one of the two):

        * ``votes`` ``(n,)`` — the classifier's top identity index per detection, ``-1`` for
          unknown (the paper's counts);
        * ``confidences`` ``(n, K)`` — non-negative confidence per identity per detection.

        ``observed`` ``(n,)`` bool marks the detections that carry an observation this frame
        (default: all, when votes or confidences are given); the others leave their track's
        window unchanged. ``poses`` ``(n, 3)`` world face poses ``(x, y, yaw)`` and
        ``thetas`` ``(n,)`` gaze offsets (radians) feed the tracks' filters (either may
        also be a sequence of ``n`` entries with ``None`` where a detection has none, e.g.
        where head pose failed); ``payloads``
        (``n`` objects, e.g. ``(dx, dy, theta)``) are kept with their tracks. ``timestamp``
        (seconds, increasing) sets the filters' step; give it on every update or on none.
        Nothing passed in is modified.
        """
        boxes = as_boxes(detections, "detections")
        n = boxes.shape[0]
        obs_rows, obs_mask = self._check_observations(n, votes, confidences, observed)
        pose_arr, pose_ok = self._check_per_detection(poses, n, (3,), "poses")
        theta_arr, theta_ok = self._check_per_detection(thetas, n, (), "thetas")
        payload_list = self._check_payloads(payloads, n)
        dt = self._check_timestamp(timestamp)

        frame = self._frame
        for t in self._tracks:
            t.detection = None
            if t.pose_filter is not None:
                t.pose_filter.predict(dt)
            if t.theta_filter is not None:
                t.theta_filter.predict(dt)
        det_track, matched = self._associate(boxes, frame)
        removed = self._age_unmatched(matched)  # before creating new tracks
        created = self._create(boxes, det_track, frame)
        self._measure(obs_rows, obs_mask, pose_arr, pose_ok, theta_arr, theta_ok, payload_list)
        conf = self._identify()

        self._frame += 1
        snaps = tuple(self._snapshot(t, i, conf) for i, t in enumerate(self._tracks))
        removed_snaps = tuple(self._snapshot(t, None) for t in removed)
        return TrackUpdate(
            frame=frame,
            timestamp=None if timestamp is None else float(timestamp),
            tracks=snaps,
            removed=removed_snaps,
            created=tuple(created),
            detection_track=det_track,
            identities=self._labels,
            confidence=conf.copy(),
        )

    # ------------------------------------------------------------------ the steps of update
    def _associate(self, boxes: NDArray[np.float64], frame: int) -> tuple[NDArray[np.int64], set[int]]:
        """Continue the tracks that a detection matches; the track id of each detection (-1:
        none) and the ``id()`` of every track continued."""
        n = boxes.shape[0]
        det_track = np.full(n, -1, dtype=np.int64)
        matched: set[int] = set()
        if self._tracks and n:
            t_idx, d_idx = associate(np.stack([t.box for t in self._tracks]), boxes, self._config.search_scale,
                                     self._config.max_size_ratio)
            for ti, di in zip(t_idx.tolist(), d_idx.tolist(), strict=True):
                tr = self._tracks[ti]
                tr.detection = di
                tr.box = boxes[di].copy()
                tr.age += 1
                tr.hits += 1
                tr.hit_streak += 1
                tr.misses = 0
                tr.last_frame = frame
                det_track[di] = tr.id
                matched.add(id(tr))
        return det_track, matched

    def _age_unmatched(self, matched: set[int]) -> list[_TrackState]:
        """Age the tracks not continued and drop those missed ``remove_after`` times; the dropped."""
        removed: list[_TrackState] = []
        kept: list[_TrackState] = []
        for tr in self._tracks:
            if id(tr) not in matched:
                tr.age += 1
                tr.hit_streak = 0
                tr.misses += 1
                if tr.misses >= self._config.remove_after:
                    removed.append(tr)
                    continue
            kept.append(tr)
        self._tracks = kept
        return removed

    def _create(self, boxes: NDArray[np.float64], det_track: NDArray[np.int64], frame: int) -> list[int]:
        """A new track for every detection left unmatched (``det_track`` filled in); their ids."""
        created: list[int] = []
        for di in np.flatnonzero(det_track < 0).tolist():
            tr = _TrackState(
                id=self._next_id,
                box=boxes[di].copy(),
                window=IdentityWindow(self._config.window, len(self._labels)),
                first_frame=frame,
                last_frame=frame,
                detection=di,
            )
            self._next_id += 1
            det_track[di] = tr.id
            created.append(tr.id)
            self._tracks.append(tr)
        return created

    def _measure(self, obs_rows: Any, obs_mask: Any, pose_arr: Any, pose_ok: Any, theta_arr: Any, theta_ok: Any,
                 payload_list: Sequence[Any] | None) -> None:
        """Fold each detected track's measurements in: confirmation, identity window, filters, payload."""
        for tr in self._tracks:
            di = tr.detection
            if di is None:
                continue
            if tr.hit_streak >= self._config.confirm_after:
                tr.confirmed = True
            if obs_mask is not None and obs_rows is not None and obs_mask[di]:
                tr.window.add_confidences(obs_rows[di])
            if pose_arr is not None and pose_ok is not None and pose_ok[di]:
                if tr.pose_filter is None:
                    tr.pose_filter = self._factory.create_filter(pose_arr[di], _POSE_ANGULAR)
                else:
                    tr.pose_filter.update(pose_arr[di])
            if theta_arr is not None and theta_ok is not None and theta_ok[di]:
                z = theta_arr[di : di + 1]
                if tr.theta_filter is None:
                    tr.theta_filter = self._factory.create_filter(z, _THETA_ANGULAR)
                else:
                    tr.theta_filter.update(z)
            if payload_list is not None:
                tr.payload = payload_list[di]

    def _identify(self) -> NDArray[np.float64]:
        """The Hungarian step on the windows of all live tracks (Tables I-II); the confidence matrix."""
        conf = self._confidence()
        previous = np.array([t.identity_index for t in self._tracks], dtype=np.int64)
        cfg = self._config
        ident = match_identities(
            conf,
            min_confidence=cfg.min_identity_confidence,
            previous=previous,
            hysteresis=cfg.identity_hysteresis,
        )
        for tr, k in zip(self._tracks, ident.tolist(), strict=True):
            tr.identity_index = int(k)
            if k >= 0 and cfg.confirm_on_identity and tr.detection is not None:
                tr.confirmed = True
        self._last_confidence = conf
        return conf

    # ------------------------------------------------------------------ helpers
    def _confidence(self) -> NDArray[np.float64]:
        k = len(self._labels)
        if not self._tracks:
            return np.zeros((0, k), dtype=np.float64)
        return np.stack([t.window.total for t in self._tracks]).reshape(len(self._tracks), k)

    def _snapshot(self, t: _TrackState, row: int | None, conf: NDArray[np.float64] | None = None) -> Track:
        confidences = t.window.total if conf is None or row is None else conf[row].copy()
        k = t.identity_index
        return Track(
            id=t.id,
            detection=t.detection,
            box=t.box.copy(),
            age=t.age,
            hits=t.hits,
            hit_streak=t.hit_streak,
            misses=t.misses,
            confirmed=t.confirmed,
            identity=None if k < 0 else self._labels[k],
            identity_index=k,
            identity_confidence=0.0 if k < 0 else float(confidences[k]),
            confidences=confidences,
            observations=len(t.window),
            pose=None if t.pose_filter is None else np.asarray(t.pose_filter.estimate, dtype=np.float64).copy(),
            theta=None if t.theta_filter is None else float(np.asarray(t.theta_filter.estimate).reshape(-1)[0]),
            payload=t.payload,
            first_frame=t.first_frame,
            last_frame=t.last_frame,
        )

    def _check_observations(
        self, n: int, votes: Any, confidences: Any, observed: Any
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_] | None]:
        k = len(self._labels)
        if votes is not None and confidences is not None:
            raise ValueError("votes, confidences: give at most one kind of identity observation per update")
        if votes is None and confidences is None:
            if observed is not None:
                raise ValueError("observed: given without votes or confidences")
            return None, None
        if votes is not None:
            v = check_finite(as_real_array(votes, "votes"), "votes")
            if v.shape != (n,):
                raise ValueError(f"votes: expected shape ({n},), one identity index per detection, got {v.shape}")
            if np.any(v != np.round(v)) or np.any((v < -1) | (v >= k)):
                bad = int(np.flatnonzero((v != np.round(v)) | (v < -1) | (v >= k))[0])
                raise ValueError(
                    f"votes: expected identity indices in [-1, {k - 1}] (-1 = unknown), got {v[bad]:g} at index {bad}"
                )
            rows = np.zeros((n, k), dtype=np.float64)
            vi = v.astype(np.int64)
            has = np.flatnonzero(vi >= 0)
            rows[has, vi[has]] = 1.0
        else:
            rows = check_finite(as_real_array(confidences, "confidences"), "confidences")
            if rows.size == 0 and n == 0:
                rows = np.zeros((0, k))
            if rows.shape != (n, k):
                raise ValueError(
                    f"confidences: expected shape ({n}, {k}), one row per detection and one column per identity, "
                    f"got {rows.shape}"
                )
            if rows.size and rows.min() < 0.0:
                where = tuple(int(i) for i in np.unravel_index(int(np.argmin(rows)), rows.shape))
                raise ValueError(f"confidences: expected non-negative values, got {rows[where]:g} at index {where}")
        if observed is None:
            mask = np.ones(n, dtype=bool)
        else:
            m = np.asarray(observed)
            if m.dtype != bool or m.shape != (n,):
                raise ValueError(
                    f"observed: expected a boolean array of shape ({n},), got dtype {m.dtype} and shape {m.shape}"
                )
            mask = m.copy()
        return rows, mask

    @staticmethod
    def _check_per_detection(
        value: Any, n: int, tail: tuple[int, ...], name: str
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_] | None]:
        """An ``(n,) + tail`` array, or a sequence of ``n`` entries where ``None`` means "none"."""
        if value is None:
            return None, None
        what = {(3,): "(x, y, yaw) per detection", (): "one value per detection"}[tail]
        if isinstance(value, (list, tuple)) and any(v is None for v in value):
            if len(value) != n:
                raise ValueError(f"{name}: expected {n} entries, {what} or None, got {len(value)}")
            ok = np.array([v is not None for v in value], dtype=bool)
            arr = np.zeros((n,) + tail, dtype=np.float64)
            if ok.any():
                given = check_finite(as_real_array([value[i] for i in np.flatnonzero(ok)], name), name)
                if given.shape[1:] != tail:
                    raise ValueError(f"{name}: expected entries of shape {tail}, {what}, got {given.shape[1:]}")
                arr[ok] = given
            return arr, ok
        arr = check_finite(as_real_array(value, name), name)
        if arr.size == 0 and n == 0:
            return np.zeros((0,) + tail), np.zeros(0, dtype=bool)
        if arr.shape != (n,) + tail:
            raise ValueError(f"{name}: expected shape {(n,) + tail}, {what}, got {arr.shape}")
        return arr, np.ones(n, dtype=bool)

    @staticmethod
    def _check_payloads(payloads: Any, n: int) -> list[Any] | None:
        if payloads is None:
            return None
        if isinstance(payloads, (str, bytes)):
            raise TypeError("payloads: expected a sequence with one payload per detection, got a string")
        try:
            out = list(payloads)
        except TypeError:
            raise TypeError(
                f"payloads: expected a sequence with one payload per detection, got {type(payloads).__name__}"
            ) from None
        if len(out) != n:
            raise ValueError(f"payloads: expected {n} payloads, one per detection, got {len(out)}")
        return out

    def _check_timestamp(self, timestamp: Any) -> float | None:
        if timestamp is None:
            if self._timed:
                raise ValueError("timestamp: earlier updates had timestamps; give one on every update")
            self._timed = False
            return None
        if self._timed is False:
            raise ValueError("timestamp: earlier updates had none; give timestamps on every update or on none")
        if isinstance(timestamp, (bool, np.bool_)) or not isinstance(timestamp, (int, float, np.integer, np.floating)):
            raise TypeError(f"timestamp: expected a number of seconds, got {type(timestamp).__name__}")
        ts = float(timestamp)
        if not math.isfinite(ts):
            raise ValueError(f"timestamp: expected a finite number of seconds, got {timestamp!r}")
        if self._last_timestamp is not None and ts <= self._last_timestamp:
            raise ValueError(
                f"timestamp: expected a time after the previous update's {self._last_timestamp!r} s, got {ts!r}"
            )
        dt = None if self._last_timestamp is None else ts - self._last_timestamp
        self._last_timestamp = ts
        self._timed = True
        return dt
