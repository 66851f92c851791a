"""A robot's step: camera frames in, score reports out, selections back, feedback driven.

The room of one robot of the fleet (paper III, Fig. 3, steps 1-7 on one robot):

- :mod:`~gazesel.robot.ports`: what the step needs of each part it drives (perception, fleet
  node, pose source, feedback, speaker, publishers), each a :class:`typing.Protocol` checked
  once, at construction (:func:`check_port`);
- :mod:`~gazesel.robot.reporter`: :class:`ScoreReporter`, the only scorer: from the tracker's
  update to the report's score rows (Eqs 1-6) and positions, with :class:`ReportingConfig`;
- :mod:`~gazesel.robot.loop`: :class:`RobotLoop`, one frame -> perception -> report ->
  selection -> feedback, and :class:`RobotStep`, what one step did;
- :mod:`~gazesel.robot.poses`: :func:`load_fleet_poses` and :class:`FleetPoseSource`;
- :mod:`~gazesel.robot.compose`: :func:`build_robot_loop`, the one composition (what
  :meth:`gazesel.methods.Method.build_robot_loop`, ``gazesel robot`` and the simulation use).

It sits above ``vision``, ``hw`` and ``fleet`` and imports none of the heavy libraries at load.
Bringing your own base, bus and camera: docs/embedding.md.
"""

from __future__ import annotations

from .compose import build_feedback, build_robot_loop
from .loop import RobotLoop, RobotStep
from .ports import *  # noqa: F403  (the ports, each listed in ports.__all__)
from .ports import __all__ as _ports
from .poses import FleetPoseSource, load_fleet_poses
from .reporter import ReportFrame, ReportingConfig, ScoreReporter, identity_confidence

__all__ = [
    *_ports,
    "ReportFrame",
    "ReportingConfig",
    "RobotLoop",
    "RobotStep",
    "ScoreReporter",
    "FleetPoseSource",
    "build_feedback",
    "build_robot_loop",
    "identity_confidence",
    "load_fleet_poses",
]
