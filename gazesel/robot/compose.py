"""The one composition of a robot's step: a :class:`~gazesel.robot.RobotLoop` from its parts and configs.

``gazesel robot``, the simulation (:func:`gazesel.sim.run`), the tutorial and the examples all
build their loops here (through :meth:`gazesel.methods.Method.build_robot_loop`, which passes a
method's reporting and approach), so a robot runs the same code wherever it runs.
"""

from __future__ import annotations

from typing import Any

from .loop import RobotLoop
from .reporter import ReportingConfig

__all__ = ["build_feedback", "build_robot_loop"]


def build_feedback(robot: Any, approach: Any = None, *, speaker: Any = None, **options: Any) -> Any:
    """A :class:`~gazesel.hw.feedback.SelectionFeedback` that drives ``robot`` (a
    :class:`~gazesel.hw.base.Robot`) with an :class:`~gazesel.hw.approach.ApproachController`
    of ``approach`` (an :class:`~gazesel.hw.approach.ApproachConfig`; default gazesel's) and says
    each new selection's name with ``speaker`` (default ``Speaker("auto")``); ``options`` are
    the feedback's other arguments."""
    from ..hw.approach import ApproachConfig, ApproachController
    from ..hw.feedback import SelectionFeedback

    if approach is None:
        approach = ApproachConfig()
    elif not isinstance(approach, ApproachConfig):
        raise TypeError(f"approach: expected a gazesel.hw.approach.ApproachConfig, got {type(approach).__name__}")
    return SelectionFeedback(robot, speaker=speaker, controller=ApproachController(approach), **options)


def build_robot_loop(node: Any, perception: Any, poses: Any, *, reporting: ReportingConfig | None = None,
                     approach: Any = None, robot: Any = None, speaker: Any = None, sim: Any = None,
                     **options: Any) -> RobotLoop:
    """One robot's :class:`~gazesel.robot.RobotLoop`.

    ``node``, ``perception`` and ``poses`` are its ports (:mod:`gazesel.robot.ports`);
    ``reporting`` its :class:`~gazesel.robot.ReportingConfig` (default gazesel's). With ``robot``
    (a :class:`~gazesel.hw.base.Robot`) the loop drives it through :func:`build_feedback` with
    ``approach`` and ``speaker``; without, ``speaker`` alone says each new selection's name.
    ``sim`` (a :class:`~gazesel.robot.ports.ClockedRobot`, e.g. the same
    :class:`~gazesel.hw.twin.SimRobot`) is advanced to the loop's clock before each step; leave it
    out when something else advances the simulation (:func:`gazesel.sim.run` does).
    ``options`` are the loop's other arguments (``robots=``, ``clock=``, ``publisher=``, ``ros2=``).
    """
    feedback = None
    if robot is not None:
        feedback = build_feedback(robot, approach, speaker=speaker)
    return RobotLoop(node, perception, poses, reporting=reporting, feedback=feedback,
                     speaker=None if robot is not None else speaker, sim=sim, **options)

