# %% [markdown]
# # The paper's worked tables, composed by hand
#
# Tables I-II (a robot's identity matching) and Tables III-V (the server's aggregation and
# selection) of *Optimal Robot Selection By Gaze Direction*, computed with gazesel's library
# functions. Run it as a script or cell by cell (`# %%` cells work in VS Code and Jupytext).

# %%
from pathlib import Path

import numpy as np

from gazesel.assign import select
from gazesel.fleet.report_files import combine_reports, load_report
from gazesel.scoring import aggregate
from gazesel.tracking import match_identities

# %% [markdown]
# ## Tables I and II: five-frame identity windows matched by the Hungarian algorithm

# %%
identities = ["Mary", "Andy", "Bill"]
table_1 = np.array([[3, 1, 1],   # tracker A: how often the classifier named each identity
                    [1, 3, 1],   # tracker B
                    [1, 0, 4]])  # tracker C
match = match_identities(table_1)
table_2 = {identities[k]: tracker for tracker, k in zip("ABC", match.tolist())}
print("Table II:", table_2)
assert table_2 == {"Mary": "A", "Andy": "B", "Bill": "C"}

# %% [markdown]
# ## Tables III-V: each robot's report, the server's mean, the optimal selection

# %%
here = Path(__file__).resolve().parent / "paper_table3"
reports = [load_report(here / f"robot_{i}.json") for i in range(3)]
robots, ids, stack = combine_reports(reports)
table_4 = aggregate(stack)  # mean of the non-negative scores (-1 = not tracked)
print("Table IV (server):")
print("          " + "  ".join(f"{h:>5}" for h in ids))
for r, row in zip(robots, table_4):
    print(f"{r:>9} " + "  ".join(f"{v:5.0f}" for v in row))
assert np.allclose(table_4, [[94, 22, 71], [71, 49, 89], [16, 92, 42]])

# %%
table_5 = select(table_4, robots=robots, identities=ids)
print("Table V:", {p.identity: p.robot for p in table_5})
assert table_5.as_dict() == {"robot_0": "Mary", "robot_1": "Bill", "robot_2": "Andy"}
