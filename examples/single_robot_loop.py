# %% [markdown]
# # A single robot's perception loop, frame by frame
#
# What runs on one robot (paper III-A to III-C): detections -> tracker with identity
# windows -> world face poses (Eqs 1-3) -> a score for every robot (Eqs 4-6). Here the
# camera is gazesel's simulated one (`gazesel.sim.SensorModel`); a real camera gives the
# tracker the same things (boxes, votes, (dx, dy, theta) from the vision layer).

# %%
import math

import numpy as np

from gazesel.geometry import face_world_pose
from gazesel.scoring import score_rows
from gazesel.sim import PAPER, SensorModel, paper_scenarios
from gazesel.tracking import FaceTracker, KalmanFilterFactory

scenario = paper_scenarios()["a"]
me = 1  # this robot: robot_1, in the middle
robot_poses = np.asarray(scenario.robots)
# With the paper's noise one robot's 3 s look ranks the right robot first for Andy in 14 of
# seeds 0-39 (its neighbours are 16 degrees away); seed 1 is one of them. The fleet's mean
# over robots is what makes the selection reliable.
camera = SensorModel(PAPER, scenario.n_robots, len(scenario.people), fov=scenario.fov,
                     detection_range=scenario.detection_range, seed=1)
tracker = FaceTracker(list(scenario.identities), filter_factory=KalmanFilterFactory(dt=0.1))

# %%
fps = 10.0
for k in range(30):  # three seconds
    t = k / fps
    faces = scenario.people_poses(robot_poses, t)  # the truth, only the camera sees it
    obs = camera.observe(me, robot_poses[me], faces, t)
    world = face_world_pose(robot_poses[me], obs.dx, obs.dy, obs.theta)
    update = tracker.update(obs.boxes, votes=obs.votes, poses=world, thetas=obs.theta, timestamp=t)
    held = [tr for tr in update.tracks if tr.confirmed and tr.identity is not None]
    if held and k % 5 == 4:
        scores = score_rows(np.stack([tr.pose for tr in held]), robot_poses)  # (robots, faces)
        line = ", ".join(
            f"{tr.identity}: " + "/".join(f"{s:.0f}" for s in scores[:, c]) for c, tr in enumerate(held)
        )
        print(f"t={t:.1f}s  scores for robot_0/1/2  {line}")

# %%
final = {tr.identity: tr for tr in update.tracks if tr.confirmed and tr.identity is not None}
assert set(final) == {"Mary", "Andy", "Bill"}, final
# Andy, in front of this robot, looks at it: his score for robot_1 is the highest of his row
andy = score_rows(final["Andy"].pose[None, :], robot_poses)[:, 0]
print("Andy's scores:", np.round(andy, 1), "gaze error", round(math.degrees(abs(final["Andy"].theta)), 1), "deg")
assert int(andy.argmax()) == 1, andy
