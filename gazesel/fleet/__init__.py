"""The fleet: score reports from every robot, one selection at a central server.

Modules (bottom to top):

- :mod:`~gazesel.fleet.messages`: the wire format (msgpack frames, HMAC tags), the values
  :class:`ScoreReport`, :class:`SelectionUpdate`, :class:`Assignment`;
- :mod:`~gazesel.fleet.transport`: endpoints that move frames (in process, Zenoh);
- :mod:`~gazesel.fleet.aggregate`: :class:`ScoreAggregator`, the server's per-robot score
  accumulators and their mean (numpy reference, compiled fast path ``_arith``);
- :mod:`~gazesel.fleet.belief`: the decision over time (:func:`gaze_evidence` of a report's
  scores, :class:`BeliefTable`: each person's belief over the robots and "none");
- :mod:`~gazesel.fleet.server`: :class:`SelectionServer` and :class:`ServerConfig` (latest
  reports -> evidence and belief, or the paper's mean and threshold -> optimal selection, no I/O);
- :mod:`~gazesel.fleet.nodes`: :class:`ServerNode` (with its :class:`ReportGate`: decoding and
  authentication) and :class:`RobotNode`, the two ends on a transport, and the robots' poses on
  it (:class:`PosePublisher`, :class:`NetworkPoseSource`);
- :mod:`~gazesel.fleet.recording`: recording a server's run to MCAP and replaying it;
- :mod:`~gazesel.fleet.report_files`: the JSON score-report files of ``gazesel select``.

A robot's own step (its loop, its reporter) is :mod:`gazesel.robot`, one layer up.
The wire format and the trust model are in ``docs/protocol.md``. Nothing here opens a
network connection at import; msgpack and Zenoh are imported when first used.
"""

from __future__ import annotations

from .aggregate import ScoreAggregator
from .belief import BeliefTable, gaze_evidence
from .messages import (
    Assignment,
    MessageError,
    PoseMessage,
    ScoreReport,
    SelectionUpdate,
    decode_pose,
    decode_report,
    decode_selection,
    encode_pose,
    encode_report,
    encode_selection,
    load_secret,
)
from .nodes import NetworkPoseSource, PosePublisher, ReportGate, RobotNode, ServerNode
from .server import Counters, SelectionServer, ServerConfig

__all__ = [
    "Assignment",
    "BeliefTable",
    "Counters",
    "MessageError",
    "ReportGate",
    "RobotNode",
    "ScoreAggregator",
    "ScoreReport",
    "SelectionServer",
    "SelectionUpdate",
    "ServerConfig",
    "ServerNode",
    "decode_report",
    "decode_selection",
    "encode_report",
    "encode_selection",
    "gaze_evidence",
    "load_secret",
    "PoseMessage",
    "decode_pose",
    "encode_pose",
    "NetworkPoseSource",
    "PosePublisher",
]
