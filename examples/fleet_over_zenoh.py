# %% [markdown]
# # Three robots and a selection server on one machine, over Zenoh
#
# A real Zenoh session for the server (listening on 127.0.0.1 only) and one client
# session per robot. Each robot sends its row block of the paper's Table III as a signed
# score report; the server averages (Table IV) and selects (Table V), and tells each robot.

# %%
import socket
import time
from pathlib import Path

from gazesel.fleet.report_files import load_report
from gazesel.fleet.server import SelectionServer
from gazesel.fleet.nodes import RobotNode, ServerNode
from gazesel.fleet.transport.zenoh_transport import ZenohConfig, ZenohTransport


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


endpoint = f"tcp/127.0.0.1:{free_port()}"
secret = b"an example secret of 32 bytes..."  # len 32; real fleets: a random key, --secret-file
here = Path(__file__).resolve().parent / "paper_table3"
reports = [load_report(here / f"robot_{i}.json") for i in range(3)]

# %%
server_session = ZenohTransport(ZenohConfig.for_server(endpoint))
robot_sessions = [ZenohTransport(ZenohConfig.for_robot(endpoint)) for _ in reports]
server_session.open(wait=5.0)
for s in robot_sessions:
    s.open(wait=5.0)
server = SelectionServer("demo", liveliness=True)
node = ServerNode(server, server_session.server("demo"), secret=secret)
node.open()
robots = [RobotNode(r.robot, s.robot("demo", r.robot), fleet="demo", secret=secret)
          for r, s in zip(reports, robot_sessions)]
for r in robots:
    r.open()

# %%
deadline = time.monotonic() + 10.0  # bounded: give up after 10 s
selection = {}
while time.monotonic() < deadline and len(selection) < 3:
    for r, rep in zip(robots, reports):
        r.report(rep.robots, rep.identities, rep.scores)
    node.step(0.05)
    for r in robots:
        r.poll(0.05)
        if r.assignment is not None and r.assignment.identity is not None:
            selection[r.robot] = r.assignment.identity
print("each robot was told:", selection)

# %%
for r in robots:
    r.close()
node.close()
for s in robot_sessions + [server_session]:
    s.close()
assert selection == {"robot_0": "Mary", "robot_1": "Bill", "robot_2": "Andy"}, selection
