"""How often can ANY method be right after T seconds? An information bound for the sim's noise.

The issue asks, with the paper's noise, for the first correct selection within 1 s of the
start of gazing in (nearly) every trial. This script measures what the sensor model
(gazesel.sim.sensor, preset ``--noise``) allows at all: robots stand still at their
starts, every detection of every robot from 0 to ``T`` seconds is pooled per person with
its TRUE identity (no identity errors, no tracker, no false positives: optimistic), the
pooled world face pose (mean position, mean gaze direction as a unit vector) is scored
for every robot (Eqs 4-6) and gazesel's selection (threshold 80, masked) is made once, at
``T``. The fraction of trials in which that selection is entirely correct bounds what a
method that decides at ``T`` from the same observations can reach (up to the luck of a
better nonlinear estimator, which the white/AR(1) Gaussian errors give no room for).

    nice -n 10 .venv/bin/python benchmarks/sim_bound.py --seeds 200 --times 0.5 1 2 3 5 10 20

Prints one line per T: correct trials / trials with the 95 % Wilson interval, per scenario.
Each trial's noise is that of ``gazesel.sim.run`` for the same scenario and seed
(``gazesel.sim.streams.trial_seed``).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def pooled_selection(key: str, seed: int, noise: str, times: list[float], fps: float = 10.0,
                     correlated: float | None = None) -> dict[float, bool]:
    from gazesel.assign import select
    from gazesel.geometry import face_world_pose
    from gazesel.scoring import score_rows
    from gazesel.sim import SensorModel, get_noise, paper_scenarios
    from gazesel.sim.streams import trial_seed

    sc = paper_scenarios()[key]
    nz = get_noise(noise)
    if correlated is not None:  # a sensitivity study only: the presets stay as they are
        nz = nz.with_(name=f"{nz.name}-corr{correlated:g}", correlated_fraction=correlated)
    n_r, n_p = sc.n_robots, len(sc.people)
    # the streams gazesel.sim.run gives this trial (seed and scenario)
    sensor = SensorModel(nz, n_r, n_p, fov=sc.fov, detection_range=sc.detection_range, seed=trial_seed(sc, seed))
    poses = np.array(sc.robots, dtype=float)
    exp = sc.expected()
    acc = np.zeros((n_p, 5))  # sum x, sum y, sum cos, sum sin, count
    out: dict[float, bool] = {}
    todo = sorted(times)
    k = 0
    while todo:
        t = k / fps
        faces = sc.people_poses(poses, t)
        for i in range(n_r):
            obs = sensor.observe(i, poses[i], faces, t)
            if not len(obs):
                continue
            world = face_world_pose(poses[i], obs.dx, obs.dy, obs.theta)
            for d, j in enumerate(obs.truth.tolist()):
                if j >= 0:
                    acc[j] += (world[d, 0], world[d, 1], math.cos(world[d, 2]), math.sin(world[d, 2]), 1.0)
        while todo and t >= todo[0] - 1e-9:
            seen = acc[:, 4] > 0
            scores = np.full((n_r, n_p), -1.0)
            if seen.any():
                fp = np.column_stack([acc[seen, 0] / acc[seen, 4], acc[seen, 1] / acc[seen, 4],
                                      np.arctan2(acc[seen, 3], acc[seen, 2])])
                scores[:, seen] = score_rows(fp, poses)
            sel = select(scores, threshold=80.0, order="mask")
            got = {p.robot: p.identity for p in sel.pairs}
            want = {r: j for r, j in exp.items() if j is not None}
            out[todo.pop(0)] = got == want
        k += 1
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--noise", default="paper", choices=["paper", "measured"])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--times", type=float, nargs="+", default=[0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0])
    ap.add_argument("--scenarios", default="abcdef")
    ap.add_argument("--correlated-fraction", type=float, default=None,
                    help="sensitivity study: replace the preset's correlated_fraction (0: white noise)")
    a = ap.parse_args(argv)
    from gazesel.sim.stats import format_interval, wilson_interval

    rows: dict[float, dict[str, int]] = {t: {} for t in a.times}
    for key in a.scenarios:
        for seed in range(a.seeds):
            for t, ok in pooled_selection(key, seed, a.noise, a.times, correlated=a.correlated_fraction).items():
                rows[t][key] = rows[t].get(key, 0) + int(ok)
    n = a.seeds * len(a.scenarios)
    for t in a.times:
        tot = sum(rows[t].values())
        per = " ".join(f"{k}:{rows[t].get(k, 0)} ({format_interval(rows[t].get(k, 0), a.seeds)})" for k in a.scenarios)
        lo, hi = wilson_interval(tot, n)
        print(f"T = {t:5.1f} s: {tot}/{n} correct ({100.0 * tot / n:.1f} %, 95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)"
              f"  [{per} of {a.seeds} each]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
