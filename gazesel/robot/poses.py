"""Where a robot's step gets the fleet's poses: a static poses file and a chain of pose sources.

:func:`load_fleet_poses` reads the ``--poses`` file; :class:`FleetPoseSource` asks several
sources (:class:`~gazesel.robot.ports.FleetPoses`) in order, e.g. this robot's own localisation,
the file's fixed robots, then the fleet's pose messages on the network.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from .ports import FleetPoses, check_port

__all__ = ["load_fleet_poses", "FleetPoseSource"]


def load_fleet_poses(path: str | Path) -> dict[str, tuple[float, float, float]]:
    """Read a static poses file: ``{"robot_0": [x, y, yaw], ...}``.

    ``x``, ``y`` in metres and ``yaw`` in **radians** (REP-103 world frame, as on the pose
    network payload); an entry may also be an object ``{"x": .., "y": .., "yaw": ..}`` or
    ``{"x": .., "y": .., "yaw_deg": ..}`` (degrees, named so). Raises ``ValueError``
    naming the file and the entry when anything is wrong.
    """
    from .._json import read_json_file

    p = Path(path)
    obj = read_json_file(p, ValueError, what="poses file")
    if not isinstance(obj, dict) or not obj:
        raise ValueError(f"{p}: expected a non-empty JSON object {{robot: [x, y, yaw]}}, got {type(obj).__name__}")
    from ..fleet.messages import check_name

    out: dict[str, tuple[float, float, float]] = {}
    for name, v in obj.items():
        try:
            check_name(name, "robot")
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{p}: {exc}") from None
        if isinstance(v, dict):
            keys = set(v)
            if keys == {"x", "y", "yaw"}:
                vals, deg = [v["x"], v["y"], v["yaw"]], False
            elif keys == {"x", "y", "yaw_deg"}:
                vals, deg = [v["x"], v["y"], v["yaw_deg"]], True
            else:
                raise ValueError(f"{p}: {name}: expected keys x, y and yaw (rad) or yaw_deg, got {sorted(keys)}")
        elif isinstance(v, list) and len(v) == 3:
            vals, deg = v, False
        else:
            raise ValueError(f"{p}: {name}: expected [x, y, yaw] (m, m, rad), got {v!r}"[:200])
        if not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in vals):
            raise ValueError(f"{p}: {name}: expected three finite numbers, got {vals!r}"[:200])
        x, y, yaw = (float(a) for a in vals)
        out[name] = (x, y, math.radians(yaw) if deg else yaw)
    return out


class FleetPoseSource:
    """Several pose sources asked in order; the first that knows a robot answers.

    E.g. ``FleetPoseSource(sim_poses, StaticPoseSource(file_poses), network_poses)``: this
    robot's live pose from its own localisation, the fixed robots from a file, the rest
    from ``gazesel/<fleet>/pose/<robot>``. Opens and closes every source it holds
    (``close`` is idempotent). When none knows the robot, the first source's error
    (:class:`~gazesel.hw.pose.PoseUnavailableError` or ``StalePoseError``) is raised.
    """

    def __init__(self, *sources: Any) -> None:
        if not sources:
            raise ValueError("sources: expected at least one pose source")
        for i, s in enumerate(sources):
            check_port(s, FleetPoses, f"sources[{i}]")
        self.sources = tuple(sources)

    def open(self) -> None:
        opened = []
        try:
            for s in self.sources:
                if callable(getattr(s, "open", None)):
                    s.open()
                opened.append(s)
        except BaseException:
            for s in reversed(opened):
                if callable(getattr(s, "close", None)):
                    s.close()
            raise

    def close(self) -> None:
        for s in reversed(self.sources):
            if callable(getattr(s, "close", None)):
                s.close()

    def __enter__(self) -> FleetPoseSource:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def get(self, robot: str) -> Any:
        first: LookupError | None = None
        for s in self.sources:
            try:
                return s.get(robot)
            except LookupError as exc:
                first = first or exc
        raise first if first is not None else LookupError(f"no pose for robot {robot!r}")

    def pose(self, robot: str) -> Any:
        return self.get(robot).pose
