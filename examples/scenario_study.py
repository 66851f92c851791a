# %% [markdown]
# # A custom scenario study: four robots, three people, one robot that sees nobody
#
# Build a `Scenario`, run gazesel's method and the paper's over a few seeds, and plot one
# run top-down plus the success summary. Figures go to `./scenario_study_out/`.

# %%
import math
import os
from pathlib import Path

from gazesel.methods import GAZESEL, PAPER
from gazesel.sim import Person, Scenario, run
from gazesel.sim.plot import plot_run, plot_summary

out = Path(os.environ.get("GAZESEL_EXAMPLE_OUT", "scenario_study_out"))
out.mkdir(parents=True, exist_ok=True)

study = Scenario(
    robots=[(0.0, 0.9, 0.0), (0.0, 0.3, 0.0), (0.0, -0.3, 0.0), (0.0, -0.9, -math.pi / 2)],
    people=[
        Person("Ann", (1.6, 0.6), looks_at=0),
        # Ben looks at no robot: 31 deg beside robot_0 (a score of about 69, under the threshold
        # of 80), so he should select nobody; with the paper's noise his score sometimes crosses it
        Person("Ben", (1.6, 0.0), looks_at=None, heading=math.radians(120)),
        Person("Cat", (1.6, -0.6), looks_at=3),  # robot_3 is turned away: it cannot see her
    ],
    name="study",
    duration=20.0,
)
print("unseen (robot, person) pairs:", study.unseen_targets())

# %%
seeds = range(2)
results = {m.name: {"study": [run(study, seed=s, method=m) for s in seeds]} for m in (PAPER, GAZESEL)}
print("expected selection:", results["gazesel"]["study"][0].expected)
for name, per in results.items():
    runs = per["study"]
    first = [None if o.time_to_first_correct is None else round(o.time_to_first_correct, 1) for o in runs]
    print(f"{name:8s} success {sum(o.success for o in runs)}/{len(runs)}, first correct {first} s, "
          f"flicker {[o.flicker for o in runs]}")
    for o in runs:  # the server's final selection, and the robots that did not end at the right person
        not_there = [r for r, ok in zip(o.expected, o.robot_ok) if not ok]
        print(f"  seed {o.seed}: final selection {o.selection}, robots not at the right person: "
              f"{not_there or 'none'}")

# %%
plot_run(study, results["gazesel"]["study"][0], out / "study_gazesel.png")
plot_summary(results, out / "study_summary.png")
print("wrote", sorted(p.name for p in out.glob("*.png")))
