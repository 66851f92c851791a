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
from gazesel.sim import PAPER_NOISE, SensorModel, paper_scenarios
from gazesel.tracking import FaceTracker

scenario = paper_scenarios()["a"]
me = 1  # this robot: robot_1, in the middle
robot_poses = np.asarray(scenario.robots)
fps = 10.0


def look(seed, show=False):
    """Three seconds of this robot's camera (the paper's noise, ``seed``) through its tracker;
    the confirmed tracks that hold an identity at the end, by identity."""
    camera = SensorModel(PAPER_NOISE, scenario.n_robots, len(scenario.people), fov=scenario.fov,
                         detection_range=scenario.detection_range, seed=seed)
    # gazesel's tracker and Kalman smoothing (FaceTracker's defaults; the paper's:
    # FaceTracker(ids, gazesel.methods.PAPER.tracker, smoothing=None))
    tracker = FaceTracker(list(scenario.identities))
    for k in range(30):
        t = k / fps
        faces = scenario.people_poses(robot_poses, t)  # the truth, only the camera sees it
        obs = camera.observe(me, robot_poses[me], faces, t)
        world = face_world_pose(robot_poses[me], obs.dx, obs.dy, obs.theta)
        update = tracker.update(obs.boxes, votes=obs.votes, poses=world, thetas=obs.theta, timestamp=t)
        held = [tr for tr in update.tracks if tr.confirmed and tr.identity is not None]
        if show and held and k % 5 == 4:
            scores = score_rows(np.stack([tr.pose for tr in held]), robot_poses)  # (robots, faces)
            line = ", ".join(
                f"{tr.identity}: " + "/".join(f"{s:.0f}" for s in scores[:, c]) for c, tr in enumerate(held)
            )
            print(f"t={t:.1f}s  scores for robot_0/1/2  {line}")
    return {tr.identity: tr for tr in update.tracks if tr.confirmed and tr.identity is not None}


final = look(seed=1, show=True)

# %%
# what holds for any run: each identity is held by one track at most, every score is in [0, 100]
assert set(final) <= set(scenario.identities), final
for name, tr in final.items():
    row = score_rows(tr.pose[None, :], robot_poses)[:, 0]
    assert np.all((row >= 0.0) & (row <= 100.0)), row
    print(f"{name}'s scores:", np.round(row, 1), f"gaze offset from robot_{me}", round(math.degrees(tr.theta), 1), "deg")

# %% [markdown]
# One look is noisy: with the paper's noise one robot's 3 s look ranks the right robot first
# for Andy (who looks at robot_1, in front of him) in only about 2 of 5 seeds, since his
# neighbours are just 16 degrees away. Over many looks his score for robot_1 is the highest
# of his row; the fleet's mean over robots is what makes the selection reliable.

# %%
rows = np.array([score_rows(f["Andy"].pose[None, :], robot_poses)[:, 0]
                 for f in map(look, range(40)) if "Andy" in f])
first = np.bincount(rows.argmax(axis=1), minlength=len(robot_poses))
print(f"Andy over {len(rows)} looks: mean scores", np.round(rows.mean(axis=0), 1), "ranked first", first.tolist())
assert len(rows) >= 30 and int(rows.mean(axis=0).argmax()) == 1, rows.mean(axis=0)
