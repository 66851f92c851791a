"""A user's script, type-checked from the outside by tests/test_typing.py (mypy, strict).

It composes the public API the way docs/tutorial.md does: a method and a variant of it, a
server behind its node on the in-process bus, robot loops of simulated robots, one frame.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from gazesel.fleet import ServerConfig
from gazesel.fleet.nodes import RobotNode, ServerNode
from gazesel.fleet.transport import InProcessBus
from gazesel.hw.feedback import Speaker
from gazesel.hw.twin import SimRobot
from gazesel.methods import GAZESEL, PAPER, Method, load_method
from gazesel.robot import FleetPoses, PerceptionSource, ReportingNode, RobotLoop, RobotStep
from gazesel.sim import SensorModel, SensorPerception, paper_scenarios
from gazesel.sim.sensor import Observation
from gazesel.tracking import SmoothingConfig, TrackerConfig


class Poses:
    """A user's own pose source: satisfies FleetPoses structurally."""

    def __init__(self, poses: dict[str, NDArray[np.float64]]) -> None:
        self.poses = poses

    def get(self, robot: str) -> NDArray[np.float64]:
        return self.poses[robot]


def variant() -> Method:
    m = GAZESEL.replace(name="slow", server=ServerConfig(hysteresis=0.0),
                        tracker=dataclasses.replace(TrackerConfig(), window=9),
                        smoothing=SmoothingConfig(angle_std=0.1))
    assert Method.from_dict(m.to_dict()) == m
    return m


def one_frame(method: Method) -> list[RobotStep]:
    scenario = paper_scenarios()["a"]
    names = list(scenario.robot_names or ())
    sensor = SensorModel("measured", len(names), len(scenario.identities), fov=scenario.fov,
                         detection_range=scenario.detection_range, seed=0)
    poses = Poses({r: np.asarray(p, dtype=np.float64) for r, p in zip(names, scenario.robots, strict=True)})
    source: FleetPoses = poses
    steps: list[RobotStep] = []
    with InProcessBus() as bus:
        server = method.build_server("typed")
        with ServerNode(server, bus.server("typed")):
            loops: list[RobotLoop] = []
            opened: list[RobotNode] = []
            for r in names:
                robot_node = RobotNode(r, bus.robot("typed", r), fleet="typed")
                robot_node.open()
                opened.append(robot_node)
                node: ReportingNode = robot_node
                perception: PerceptionSource = SensorPerception(sensor, list(scenario.identities), method)
                loops.append(RobotLoop(node, perception, source, robots=names, reporting=method.reporting,
                                       speaker=Speaker("silent")))
            faces = scenario.people_poses(np.stack([poses.get(r) for r in names]), 0.0)
            for i, loop in enumerate(loops):
                obs: Observation = sensor.observe(i, poses.get(names[i]), faces, 0.0)
                steps.append(loop.step(obs))
            for robot_node in opened:
                robot_node.close()
    return steps


def main() -> None:
    for m in (PAPER, GAZESEL, variant()):
        steps = one_frame(m)
        scores: NDArray[np.float64] = steps[0].report.scores
        print(m.name, scores.shape, [s.identity for s in steps])
    robot = SimRobot((0.0, 0.0, 0.0), name="r")
    print(robot.name, load_method.__name__)


if __name__ == "__main__":
    main()
