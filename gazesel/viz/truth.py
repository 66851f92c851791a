"""A simulation's true world as a scene (the ``"truth"`` layer, beside the server's belief).

:func:`scene_from_frame` builds a :class:`~gazesel.viz.scene.Scene` from what
:func:`gazesel.sim.run` hands its ``on_frame`` hook after every frame, and the trial's
:class:`~gazesel.sim.world.Scenario`; nothing of it comes from the server:

* each robot at its true pose (``info["poses"]``), drawn with the scenario's cameras (its field
  of view ``Scenario.fov`` to its ``detection_range``);
* each person at their true position, with their true gaze direction (``info["faces"]``, the
  poses the simulated camera measures with noise; :meth:`Scenario.people_poses` when absent);
* the *intent*: who truly looks at which robot (:meth:`Scenario.expected`, from
  :meth:`Person.target_at`), drawn as the layer's "selection": a robot someone looks at is
  ``selected_by`` them, that person has it as ``selected``, and a :class:`SelectionLine` joins
  them, with the pair's true face score (``100 - |theta deg|``, theta between the true gaze and
  the ray to the robot; 100 for a person looking straight at it).

A person's ``gaze_score`` is their best true face score over the robots (how directly they look
at the robot nearest their gaze). The scene's ``layer`` is :data:`TRUTH_LAYER`, so a viewer
keeps it apart from the server's (:class:`~gazesel.viz.foxglove.FoxgloveView` puts it on
``/gazesel/truth/scene``). Plain values: no viewer, no import of :mod:`gazesel.sim` needed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._validate import check_real
from ..scoring import face_score
from .scene import PersonView, RobotView, Scene, SelectionLine

__all__ = ["TRUTH_LAYER", "scene_from_frame"]

TRUTH_LAYER = "truth"
"""The layer name of a simulation's true world (its topic: ``/gazesel/truth/scene``)."""


def _array(value: Any, rows: int, what: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (rows, 3):
        raise ValueError(f"info[{what!r}]: expected shape ({rows}, 3) (x, y, yaw), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"info[{what!r}]: expected finite numbers, got {a.tolist()}")
    return a


def scene_from_frame(info: Mapping[str, Any], scenario: Any) -> Scene:
    """The true world of one simulated frame: ``info`` is the dict :func:`gazesel.sim.run`
    passes ``on_frame`` (``"t"``, ``"poses"``, ``"faces"``; ``"faces"`` may be left out),
    ``scenario`` the :class:`~gazesel.sim.world.Scenario` being run. Every robot and person of
    the scenario is in the scene, at its true place (see the module docstring); the layer is
    :data:`TRUTH_LAYER`. ``ValueError`` names a missing key or an array of the wrong shape."""
    for key in ("t", "poses"):
        if key not in info:
            raise ValueError(f"info: expected the on_frame dict of gazesel.sim.run, with {key!r}; got keys "
                             f"{sorted(info)}")
    t = check_real(info["t"], "t", unit="seconds")
    names = list(scenario.robot_names)
    ids = list(scenario.identities)
    poses = _array(info["poses"], len(names), "poses")
    faces_in = info.get("faces")
    faces = _array(scenario.people_poses(poses, t) if faces_in is None else faces_in, len(ids), "faces")
    intent = {r: j for r, j in scenario.expected(t).items() if j is not None}  # robot index -> person index
    looks = {j: r for r, j in intent.items()}
    # true face scores[person, robot]: the angle between each person's gaze and the ray to each robot
    rays = np.arctan2(poses[None, :, 1] - faces[:, None, 1], poses[None, :, 0] - faces[:, None, 0])
    scores = np.asarray(face_score(faces[:, 2:3] - rays), dtype=float).reshape(len(ids), len(names))
    fov, reach = float(scenario.fov), float(scenario.detection_range)
    robots = tuple(
        RobotView(names[i], float(poses[i, 0]), float(poses[i, 1]), float(math.remainder(poses[i, 2], 2 * math.pi)),
                  alive=True, selected_by=ids[intent[i]] if i in intent else None, fov_rad=min(fov, 2 * math.pi),
                  range_m=reach)
        for i in range(len(names)))
    people = tuple(
        PersonView(ids[j], float(faces[j, 0]), float(faces[j, 1]),
                   gaze_yaw=float(math.remainder(faces[j, 2], 2 * math.pi)),
                   selected=names[looks[j]] if j in looks else None,
                   gaze_score=float(scores[j].max()) if len(names) else None)
        for j in range(len(ids)))
    lines = tuple(SelectionLine(names[r], ids[j], float(min(max(scores[j, r], 0.0), 100.0)))
                  for r, j in sorted(intent.items()))
    return Scene(t, robots, people, lines, layer=TRUTH_LAYER)
