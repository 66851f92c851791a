"""One rule for robot ids and one for identity names, the same at every entry.

What one command accepts, the next one accepts too: a report file, the wire, a pose key, the
gallery, enrolment and the CLI arguments all refuse the same names with the same words.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gazesel._validate import IDENTITY_RULE, MAX_IDENTITY, ROBOT_ID_RULE, check_identity, check_robot_id
from gazesel.cli import main
from gazesel.fleet.messages import ScoreReport, decode_report, encode_report
from gazesel.fleet.report_files import ReportError, parse_report
from gazesel.fleet.transport import pose_key

BAD_IDS = ["robot 1", "-evil", ".hidden", "a/b", "r*", "", "r" * 65, "ro\nbot"]
GOOD_IDS = ["robot_0", "r", "0", "create-2.lab", "R" * 64]
BAD_NAMES = ["", " Mary", "Mary ", "Ma\x00ry", "Ma\nry", "x" * (MAX_IDENTITY + 1)]
GOOD_NAMES = ["Mary", "Mary Ann", "Zoë", "李", "x" * MAX_IDENTITY, "O'Neil-2"]


def _report(robot="r0", robots=("r0",), identities=("Mary",)):
    return {"robot": robot, "robots": list(robots), "identities": list(identities),
            "scores": [[50.0] * len(identities) for _ in robots]}


@pytest.mark.parametrize("bad", BAD_IDS)
def test_a_bad_robot_id_is_refused_with_one_message_everywhere(bad, capsys, tmp_path):
    words = f"expected a robot id ({ROBOT_ID_RULE})"
    with pytest.raises(ValueError) as exc:
        check_robot_id(bad, "robot")
    assert str(exc.value).startswith(f"robot: {words}")
    for fn in (lambda: ScoreReport("lab", bad, 1, 0.0, (), (), np.zeros((0, 0))),
               lambda: ScoreReport("lab", "r0", 1, 0.0, ("r0", bad), (), np.zeros((2, 0))),
               lambda: pose_key("lab", bad)):
        with pytest.raises(ValueError) as e:
            fn()
        assert words in str(e.value)
    for obj in (_report(robot=bad, robots=(bad,)), _report(robots=("r0", bad))):
        with pytest.raises(ReportError) as e:
            parse_report(obj, "f.json")
        assert words in str(e.value)
    # the CLI: `gazesel select` refuses the file, `gazesel robot --id` the argument, in the same words
    f = tmp_path / "r.json"
    f.write_text(json.dumps(_report(robot=bad, robots=(bad,))))
    assert main(["select", str(f)]) == 2
    assert words in capsys.readouterr().err
    if bad and not bad.startswith("-"):  # argparse would take '-evil' for an option
        assert main(["robot", "--id", bad, "--connect", "tcp/127.0.0.1:9", "--replay", str(f)]) == 2
        assert words in capsys.readouterr().err


@pytest.mark.parametrize("good", GOOD_IDS)
def test_a_good_robot_id_passes_every_entry(good):
    assert check_robot_id(good, "robot") == good
    rep = ScoreReport("lab", good, 1, 0.0, (good,), ("Mary",), np.array([[50.0]]))
    assert decode_report(encode_report(rep)) == rep
    assert parse_report(_report(robot=good, robots=(good,)), "f.json").robot == good
    assert pose_key("lab", good).endswith("/" + good)


@pytest.mark.parametrize("bad", BAD_NAMES)
def test_a_bad_identity_name_is_refused_with_one_message_everywhere(bad, capsys, tmp_path):
    from gazesel.vision.identity import IdentityGallery

    words = f"expected an identity name ({IDENTITY_RULE})"
    for fn in (lambda: check_identity(bad, "name"),
               lambda: ScoreReport("lab", "r0", 1, 0.0, ("r0",), (bad,), np.array([[1.0]])),
               lambda: IdentityGallery().enroll(bad, np.eye(128)[0])):
        with pytest.raises(ValueError) as e:
            fn()
        assert words in str(e.value)
    with pytest.raises(ReportError) as e:
        parse_report(_report(identities=(bad,)), "f.json")
    assert words in str(e.value)
    f = tmp_path / "r.json"
    f.write_text(json.dumps(_report(identities=(bad,))))
    assert main(["select", str(f)]) == 2
    assert words in capsys.readouterr().err
    if bad and not bad.startswith(" "):
        assert main(["enroll", "--gallery", str(tmp_path / "g.npz"), bad, str(f)]) == 2
        assert words in capsys.readouterr().err


@pytest.mark.parametrize("good", GOOD_NAMES)
def test_a_good_identity_name_passes_every_entry(good):
    from gazesel.vision.identity import IdentityGallery

    rep = ScoreReport("lab", "r0", 1, 0.0, ("r0",), (good,), np.array([[50.0]]))
    assert decode_report(encode_report(rep)) == rep
    assert parse_report(_report(identities=(good,)), "f.json").identities == (good,)
    g = IdentityGallery()
    g.enroll(good, np.eye(128)[0])
    assert g.names == (good,)
