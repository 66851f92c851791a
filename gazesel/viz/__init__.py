"""The fleet as a 3D scene for a viewer: the scene model (:mod:`gazesel.viz.scene`, plain values,
no viewer needed; :mod:`gazesel.viz.truth`: a simulation's true world as a scene) and its
Foxglove view (:mod:`gazesel.viz.foxglove`, the ``viz`` extra: ``pip install 'gazesel[viz]'``),
live over Foxglove's WebSocket protocol and into MCAP.

The viewer attaches to a :class:`~gazesel.fleet.server.SelectionServer` through its public
hooks and accessors only; the selection logic knows nothing of it. See docs/visualisation.md.
"""

from __future__ import annotations

from .scene import (
    DEFAULT_FOV_RAD,
    DEFAULT_RANGE_M,
    ROSTER_GAP,
    WORLD_FRAME,
    PersonView,
    RobotView,
    Scene,
    SelectionLine,
    scene_from_server,
    scores_json,
    selection_json,
)
from .truth import TRUTH_LAYER, scene_from_frame

__all__ = ["DEFAULT_FOV_RAD", "DEFAULT_RANGE_M", "PersonView", "ROSTER_GAP", "RobotView", "Scene", "SelectionLine",
           "TRUTH_LAYER", "WORLD_FRAME", "scene_from_frame", "scene_from_server", "scores_json", "selection_json"]
