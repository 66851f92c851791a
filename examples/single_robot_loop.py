# %% [markdown]
# # A single robot's step, frame by frame
#
# What runs on one robot (paper III-A to III-C): detections -> tracker with identity
# windows -> world face poses (Eqs 1-3) -> a score for every robot (Eqs 4-6) -> the report the
# robot sends -> the selection it gets back. The robot is composed as every gazesel robot is
# (`Method.build_robot_loop`, the one composition that `gazesel robot` and the simulation use);
# its camera is gazesel's simulated one (`gazesel.sim.SensorPerception` in place of
# `gazesel.vision.Perception`), and its fleet is an in-process bus with a real server.

# %%
import numpy as np

from gazesel.fleet import RobotNode, ServerNode
from gazesel.fleet.transport import InProcessBus
from gazesel.methods import GAZESEL
from gazesel.sim import PAPER_NOISE, SensorModel, SensorPerception, paper_scenarios

scenario = paper_scenarios()["a"]
me = 1  # this robot: robot_1, in the middle
robots = [f"robot_{i}" for i in range(scenario.n_robots)]
robot_poses = np.asarray(scenario.robots)
fps = 10.0


class FixedPoses:
    """The fleet's poses (a pose source is anything with get(robot))."""

    def get(self, robot):
        return robot_poses[robots.index(robot)]


class Clock:
    now = 0.0

    def __call__(self):
        return self.now


def look(seed, show=False):
    """Three seconds of robot_1's camera (the paper's noise, ``seed``) through its robot step;
    the last report's score rows for every robot, by identity."""
    clock, bus = Clock(), InProcessBus()
    server = ServerNode(GAZESEL.build_server("lab", clock=clock), bus.server("lab"), republish=None)
    node = RobotNode(robots[me], bus.robot("lab", robots[me]), fleet="lab", clock=clock)
    camera = SensorModel(PAPER_NOISE, scenario.n_robots, len(scenario.people), fov=scenario.fov,
                         detection_range=scenario.detection_range, seed=seed)
    perception = SensorPerception(camera, list(scenario.identities), GAZESEL)
    loop = GAZESEL.build_robot_loop(node, perception, FixedPoses(), robots=robots, clock=clock)
    with server, node:
        for k in range(30):
            clock.now = k / fps
            faces = scenario.people_poses(robot_poses, clock.now)  # the truth, only the camera sees it
            step = loop.step(camera.observe(me, robot_poses[me], faces, clock.now))
            server.step(0.0)
            if show and k % 5 == 4:
                rows = ", ".join(f"{name}: " + "/".join(f"{s:.0f}" for s in step.report.scores[:, c])
                                 for c, name in enumerate(step.report.identities) if step.report.scores[0, c] >= 0)
                print(f"t={clock.now:.1f}s  sent for {'/'.join(step.report.robots)}  {rows or 'nobody yet'}  "
                      f"selected: {step.identity}")
    rep = step.report
    return {name: rep.scores[:, c] for c, name in enumerate(rep.identities) if rep.scores[0, c] >= 0}


final = look(seed=1, show=True)

# %%
# what holds for any run: only identities of the gallery, every reported score in [0, 100]
assert set(final) <= set(scenario.identities), final
for name, row in final.items():
    assert np.all((row >= 0.0) & (row <= 100.0)), row
    print(f"{name}'s scores for robot_0/1/2:", np.round(row, 1))

# %% [markdown]
# Alone, a robot's selection can be wrong: here only robot_1 reports, and with its camera's
# noise the server may give it someone who looks at a neighbour. In a fleet every robot's
# reports meet at the server (examples/fleet_over_zenoh.py, `gazesel demo`).
#
# One look is noisy: with the paper's noise one robot's 3 s look ranks the right robot first
# for Andy (who looks at robot_1, in front of him) in only some seeds, since his neighbours are
# just 16 degrees away. Over many looks his score for robot_1 is the highest of his row; the
# fleet's evidence over robots and time is what makes the selection reliable.

# %%
rows = np.array([f["Andy"] for f in map(look, range(40)) if "Andy" in f])
first = np.bincount(rows.argmax(axis=1), minlength=len(robot_poses))
print(f"Andy over {len(rows)} looks: mean scores", np.round(rows.mean(axis=0), 1), "ranked first", first.tolist())
assert len(rows) >= 30 and int(rows.mean(axis=0).argmax()) == 1, rows.mean(axis=0)
