"""What a robot reports: from its tracker's update to the score report's rows and positions.

A robot of the fleet (paper III, Fig. 1) scores, every frame, each confirmed track that
holds an identity and a world face pose for every robot of the fleet (Eqs 4-6) and sends
the world ``(x, y)`` of those identities with them. :class:`ScoreReporter` is that step,
shared by the simulation (:func:`gazesel.sim.run`) and real robots
(:class:`gazesel.robot.RobotLoop`, behind ``gazesel robot --camera/--video``), so both run
the same code. Between the tracker and the scores it can apply, per robot, three
corrections (:class:`ReportingConfig`; its defaults are gazesel's,
:data:`gazesel.methods.PAPER` has them all off, the paper's behaviour: each frame's track
poses as they are):

* ``hold_missed`` — a confirmed track missed in this frame reports its pose at its last
  detection, not the filter's prediction (a Kalman prediction coasts on its velocity, e.g.
  after a false positive pulled it); a person standing still is still there.
* ``max_jump`` (m) — with ``hold_missed``, a detected track whose pose moved more than this
  since its last accepted detection also reports that last pose, until the jump has held
  for ``jump_frames`` detections in a row (then it is a real move and is accepted): the
  mark of a false positive or a neighbour's face taking over the track for a frame.
* ``pose_average`` (s) — per identity (not per track, so it outlasts track restarts), an
  exponentially weighted mean of the reported face pose with this time constant (position
  and gaze direction as a unit vector), restarted when the identity was not reported for
  ``average_reset`` seconds. A head-pose error that drifts slowly is not removed by a
  frame-rate filter; a mean over seconds reduces the selection flicker in the simulation
  (docs/results.md). Its cost: after a gaze change the mean lags (about 2 s for a
  90 degree turn with 3 s).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import Range, check_ranges, ranged
from ..fleet.belief import DEFAULT_GAZE_STD

__all__ = ["ReportingConfig", "ReportFrame", "ScoreReporter", "identity_confidence", "VOTE_ACCURACY",
           "MAX_IDENTITY_CONFIDENCE"]

VOTE_ACCURACY = 0.966
"""The probability that one frame's identity vote names the person: gazesel's measured accuracy
on held-out 45 px faces (docs/accuracy.md, "Identity"; 100 % on native faces)."""

MAX_IDENTITY_CONFIDENCE = 0.9
"""The most a track's window of votes makes its identity sure: what the window cannot show (two
tracks' faces swapped, a look-alike that wins its votes) keeps at least 10 % doubt."""


def identity_confidence(votes: Any, index: int) -> float:
    """The probability that a track holds the right identity, from its window's votes (``votes``:
    the window's sum per identity, ``index``: the identity held, -1 none): each vote names the
    person with :data:`VOTE_ACCURACY` and someone else otherwise, so the log odds against the
    runner-up grow by ``log(VOTE_ACCURACY / (1 - VOTE_ACCURACY))`` per vote of lead, capped at
    :data:`MAX_IDENTITY_CONFIDENCE` (an even window: 1/2; none held: 0)."""
    if index < 0:
        return 0.0
    v = np.asarray(votes, dtype=np.float64)
    lead = float(v[index]) - (float(np.delete(v, index).max()) if v.size > 1 else 0.0)
    odds = lead * math.log(VOTE_ACCURACY / (1.0 - VOTE_ACCURACY))
    return min(MAX_IDENTITY_CONFIDENCE, 1.0 / (1.0 + math.exp(-max(min(odds, 50.0), -50.0))))


@dataclass(frozen=True)
class ReportingConfig:
    """The options of :class:`ScoreReporter` (see the module docstring); the defaults are gazesel's.

    ``hold_missed`` (bool, on; the paper: off); ``max_jump`` metres between a track's
    consecutive detections (0.6: a person does not move 0.6 m between two frames at 10 fps;
    ``inf``: no jump check; used only with ``hold_missed``); ``jump_frames`` detections a
    jump must hold to be accepted (3); ``pose_average`` seconds (3; 0: off, the paper);
    ``average_reset`` seconds without a report of an identity after which its mean restarts.
    Ranges (one each, declared on the field): ``max_jump`` (0, 1000] m or ``inf``,
    ``jump_frames`` 1 to 1,000,000, ``pose_average`` [0, 3600] s, ``average_reset`` (0, 3600] s.
    """

    hold_missed: bool = True
    max_jump: float = ranged(0.6, Range(0.0, 1000.0, low_open=True, inf=True, unit="metres"))
    jump_frames: int = ranged(3, Range(1, 1_000_000, integer=True))
    pose_average: float = ranged(3.0, Range(0.0, 3600.0, unit="seconds"))
    average_reset: float = ranged(1.0, Range(0.0, 3600.0, low_open=True, unit="seconds"))
    uncertainty: bool = False
    """Report each observation's uncertainty (:func:`gazesel.scoring.observation_std` per score,
    and :func:`identity_confidence` per identity): version-2 reports, weighed by a belief server.
    Off (the default, and the paper's): version-1 reports, and the server uses its own numbers
    (``ServerConfig.gaze_std``, ``identity_confidence``). Off measures better in the simulation,
    whose sensor does not make faces seen off-axis less accurate, as real data shows
    (docs/experiments/decisions-over-time.md)."""
    gaze_std: float = ranged(DEFAULT_GAZE_STD, Range(1e-3, math.pi, unit="radians"))
    """Sigma (rad) of the head's direction as where a person looks, the part of the error no image
    measurement shows: the paper's measured 12 deg mean error (IV-B) as a normal's sigma."""
    position_std: float = ranged(0.10, Range(0.0, 10.0, unit="metres"))
    """Sigma (m) of a face's world position (gazesel's measured location error, docs/accuracy.md):
    a robot's bearing from the face is uncertain by this over their distance."""

    def __post_init__(self) -> None:
        for name in ("hold_missed", "uncertainty"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name}: expected a bool, got {type(getattr(self, name)).__name__}")
        check_ranges(self)


@dataclass(frozen=True, eq=False)
class ReportFrame:
    """One frame's report content.

    ``robots`` / ``identities``: the row and column labels of ``scores``
    ``(len(robots), len(identities))`` (Eqs 4-6; ``-1`` for an identity not tracked);
    ``poses``: the reported world face pose ``(x, y, yaw)`` of each tracked identity (after
    the corrections), by identity; ``positions``: their ``(x, y)``, the ``ScoreReport``'s
    ``positions`` field. With ``ReportingConfig.uncertainty``: ``gaze_std`` (the shape of
    ``scores``, rad; pi where not tracked) and ``identity_confidence`` (per identity; 0 where
    not tracked), the report's fields of the same names; else ``None``.
    """

    robots: tuple[Hashable, ...]
    identities: tuple[Hashable, ...]
    scores: NDArray[np.float64]
    poses: dict[Hashable, NDArray[np.float64]] = field(default_factory=dict)
    gaze_std: NDArray[np.float64] | None = None
    identity_confidence: NDArray[np.float64] | None = None

    @property
    def positions(self) -> dict[str, tuple[float, float]]:
        return {str(h): (float(p[0]), float(p[1])) for h, p in self.poses.items()}

    def face(self, identity: Hashable, robot_pose: Any) -> tuple[float, float] | None:
        """The reported face of ``identity`` in the frame of a robot at ``robot_pose``
        (``(dx, dy)`` m, REP-103: x forward, y left), or ``None`` if it is not tracked."""
        p = self.poses.get(identity)
        if p is None:
            return None
        from ..geometry import relative_position

        fx, fy = relative_position(np.asarray(robot_pose, dtype=np.float64), p)
        return float(fx), float(fy)


class ScoreReporter:
    """One robot's reporting state: a tracker update in, a :class:`ReportFrame` out.

    ``identities``: the tracker's identity labels, the report's columns in this order.
    ``config``: a :class:`ReportingConfig` (default: gazesel's).
    Call :meth:`update` once per tracker update, with strictly increasing times.
    """

    def __init__(self, identities: Sequence[Hashable], config: ReportingConfig | None = None) -> None:
        if isinstance(identities, str) or not isinstance(identities, Sequence):
            raise TypeError(f"identities: expected a sequence of identity labels, got {type(identities).__name__}")
        ids = tuple(identities)
        if len(set(ids)) != len(ids):
            raise ValueError(f"identities: expected distinct labels, got {list(ids)!r}"[:200])
        if config is None:
            config = ReportingConfig()
        elif not isinstance(config, ReportingConfig):
            raise TypeError(f"config: expected a ReportingConfig, got {type(config).__name__}")
        self.identities = ids
        self.config = config
        self._column = {h: k for k, h in enumerate(ids)}
        self._seen: dict[int, NDArray[np.float64]] = {}  # track id -> last accepted detected pose
        self._suspect: dict[int, int] = {}  # track id -> detections in a row that jumped
        self._means: dict[Hashable, list[float]] = {}  # identity -> [x, y, cos, sin, t, weight]
        self._last_t: float | None = None

    def reset(self) -> None:
        """Forget every track and every mean (e.g. after the tracker was reset)."""
        self._seen.clear()
        self._suspect.clear()
        self._means.clear()
        self._last_t = None

    def update(self, update: Any, fleet_poses: Any, t: float, robots: Sequence[Hashable] | None = None) -> ReportFrame:
        """Turn ``update`` (a :class:`~gazesel.tracking.TrackUpdate`) into this frame's report.

        ``fleet_poses`` ``(R, 3)``: the world poses of the robots to score (``(0, 3)`` or
        ``None``: no rows; the poses and positions are still reported); ``t``: the frame's
        time in seconds; ``robots``: the row labels (default ``0 .. R-1``).
        """
        tt = float(t)
        if not math.isfinite(tt):
            raise ValueError(f"t: expected a finite time in seconds, got {t!r}")
        if self._last_t is not None and tt <= self._last_t:
            raise ValueError(f"t: expected a time after the previous update's {self._last_t!r} s, got {t!r}")
        fleet = np.zeros((0, 3)) if fleet_poses is None else np.asarray(fleet_poses, dtype=np.float64)
        if fleet.ndim != 2 or fleet.shape[1] != 3 or not np.all(np.isfinite(fleet)):
            raise ValueError(f"fleet_poses: expected finite (R, 3) robot poses (x, y, yaw), got shape {fleet.shape}")
        labels: tuple[Hashable, ...] = tuple(range(fleet.shape[0])) if robots is None else tuple(robots)
        if len(labels) != fleet.shape[0]:
            raise ValueError(f"robots: expected {fleet.shape[0]} labels (one per fleet pose), got {len(labels)}")
        self._last_t = tt
        cfg = self.config
        seen, suspect = self._seen, self._suspect
        for tr in update.tracks:
            if tr.detected and tr.pose is not None:
                prev = seen.get(tr.id)
                jump = prev is not None and math.hypot(*(tr.pose[:2] - prev[:2])) > cfg.max_jump
                n_sus = suspect.get(tr.id, 0) + 1 if jump else 0
                suspect[tr.id] = n_sus
                if n_sus == 0 or n_sus >= cfg.jump_frames:  # a jump that persists is a real move
                    seen[tr.id] = tr.pose
                    suspect[tr.id] = 0
        for tr in update.removed:
            seen.pop(tr.id, None)
            suspect.pop(tr.id, None)
        held = [tr for tr in update.tracks
                if tr.confirmed and tr.identity is not None and tr.pose is not None and tr.identity in self._column]
        scores = np.full((fleet.shape[0], len(self.identities)), -1.0)
        poses: dict[Hashable, NDArray[np.float64]] = {}
        ids: list[Hashable] = []
        fp = np.zeros((0, 3))
        if held:
            ids = [tr.identity for tr in held]
            fp = np.stack([seen.get(tr.id, tr.pose) if cfg.hold_missed and (not tr.detected or suspect.get(tr.id))
                           else tr.pose for tr in held]).astype(np.float64)
            if cfg.pose_average > 0.0:
                fp = self._average(ids, fp, tt)
        std = conf = None
        if cfg.uncertainty:
            std = np.full(scores.shape, math.pi)
            conf = np.zeros(len(self.identities))
        if ids:
            if fleet.shape[0]:
                from ..scoring import score_rows

                rows = score_rows(fp, fleet)
                for c, h in enumerate(ids):
                    scores[:, self._column[h]] = rows[:, c]
                if std is not None:
                    std[:, [self._column[h] for h in ids]] = self._std(held, fp, fleet)
            for c, h in enumerate(ids):
                poses[h] = fp[c]
            if conf is not None:
                for tr in held:
                    conf[self._column[tr.identity]] = identity_confidence(tr.confidences, tr.identity_index)
        return ReportFrame(labels, self.identities, scores, poses, std, conf)

    def _std(self, held: Sequence[Any], fp: NDArray[np.float64], fleet: NDArray[np.float64]) -> NDArray[np.float64]:
        """:func:`~gazesel.scoring.observation_std` of each robot (rows) and held track (columns):
        its off-axis angle to this camera and face width, the bearing from the face to the robot."""
        from ..scoring import observation_std

        theta = np.array([0.0 if tr.theta is None else float(tr.theta) for tr in held])
        px = np.array([float(tr.box[2] - tr.box[0]) for tr in held])
        dist = np.hypot(fleet[:, None, 0] - fp[None, :, 0], fleet[:, None, 1] - fp[None, :, 1])
        bearing = self.config.position_std / np.maximum(dist, 0.3)
        return observation_std(theta[None, :], px[None, :], self.config.gaze_std, bearing)

    def _average(self, identities: Sequence[Hashable], poses: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        """Per identity, the exponentially weighted mean (time constant ``pose_average``)."""
        cfg = self.config
        tau, reset_after = cfg.pose_average, cfg.average_reset
        out = np.array(poses, dtype=np.float64, copy=True)
        for c, h in enumerate(identities):
            x, y, yaw = (float(v) for v in poses[c])
            st = self._means.get(h)
            if st is None or t - st[4] > reset_after:
                st = [x, y, math.cos(yaw), math.sin(yaw), t, 1.0]
            else:
                # every sample's weight decays with age and the total weight normalises the
                # mean (no bias toward the first sample)
                w = st[5] * math.exp(-(t - st[4]) / tau) + 1.0
                a = 1.0 / w
                st = [st[0] + a * (x - st[0]), st[1] + a * (y - st[1]), st[2] + a * (math.cos(yaw) - st[2]),
                      st[3] + a * (math.sin(yaw) - st[3]), t, w]
            self._means[h] = st
            out[c] = (st[0], st[1], math.atan2(st[3], st[2]))
        return out
