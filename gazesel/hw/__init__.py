"""Robots: the robot interface, the iRobot Create driver, a simulated twin, pose sources
and the selection feedback (speech, overlay, approach).

Layer: ``hw`` imports only the mathematics (:mod:`gazesel.geometry`) and the standard
library at import; pyserial, Zenoh and OpenCV load when an object that needs them is
used (``pip install 'gazesel[hw]'`` / ``'gazesel[fleet]'`` / ``'gazesel[vision]'``).

* :mod:`gazesel.hw.base` - :class:`Robot` (its public hooks and the command watchdog),
  :class:`Limits`, :class:`DriveCommand`, :class:`SensorState` and the errors;
* :mod:`gazesel.hw.drivers` - the driver registry (a driver's module loads when it is made):
  :func:`~gazesel.hw.drivers.register_driver`, :func:`~gazesel.hw.drivers.make_driver`,
  :func:`~gazesel.hw.drivers.load_driver` (a name, or ``"module:Class"``);
* :mod:`gazesel.hw.oi` - Open Interface bytes (pure functions);
* :mod:`gazesel.hw.create` - :class:`CreateRobot` (original Create and Create 2);
* :mod:`gazesel.hw.twin` - :class:`SimRobot`, the simulated twin of the drivers;
* :mod:`gazesel.hw.ros2_base` - :class:`Ros2Base` (any ROS 2 base: ``/cmd_vel``, ``/odom``);
* :mod:`gazesel.hw.pose` - :class:`PoseSource` and its static and simulated kinds (the fleet's
  network poses are :class:`gazesel.fleet.nodes.NetworkPoseSource`);
* :mod:`gazesel.hw.approach` - :class:`ApproachController`;
* :mod:`gazesel.hw.feedback` - :class:`Speaker`, :func:`draw_selection`,
  :class:`SelectionFeedback`.

The command-line options that build these for ``gazesel robot`` are in
:mod:`gazesel.cli.hw_options`.
"""

from __future__ import annotations

from .approach import ApproachCommand, ApproachConfig, ApproachController, ApproachState
from .base import (
    DriveCommand,
    Limits,
    NotConnectedError,
    Robot,
    RobotConnectionError,
    RobotError,
    SensorState,
)
from .create import CreateRobot, CreateSerialError, SafetyStopError, create_limits
from .drivers import DRIVERS, DriverLoadError, DriverRegistry, DriverSpec, load_driver, make_driver, register_driver
from .feedback import FeedbackStep, SelectionFeedback, Speaker, SpeechResult, draw_selection
from .pose import (
    PoseSource,
    PoseUnavailableError,
    SimPoseSource,
    StalePoseError,
    StampedPose,
    StaticPoseSource,
)
from .ros2_base import OdomPoseSource, Ros2Base, Ros2BaseError  # cyclonedds loads at connect()
from .twin import CREATE_LIKE_LIMITS, SimRobot

__all__ = [
    "ApproachCommand",
    "ApproachConfig",
    "ApproachController",
    "ApproachState",
    "CREATE_LIKE_LIMITS",
    "CreateRobot",
    "CreateSerialError",
    "DriveCommand",
    "FeedbackStep",
    "Limits",
    "NotConnectedError",
    "PoseSource",
    "PoseUnavailableError",
    "Robot",
    "RobotConnectionError",
    "RobotError",
    "Ros2Base",
    "Ros2BaseError",
    "OdomPoseSource",
    "SafetyStopError",
    "SelectionFeedback",
    "SensorState",
    "SimPoseSource",
    "SimRobot",
    "Speaker",
    "SpeechResult",
    "StalePoseError",
    "StampedPose",
    "StaticPoseSource",
    "create_limits",
    "draw_selection",
    "DRIVERS",
    "DriverLoadError",
    "DriverRegistry",
    "DriverSpec",
    "load_driver",
    "make_driver",
    "register_driver",
]
