"""Hostile files and arguments get one clear line, never a traceback (issue 17, items 6 and 8).

JSON with a 400-digit integer or nested 100,000 levels deep, through every JSON entry point
(report files of ``gazesel select``, recordings of ``gazesel replay``, ``--poses`` files,
pose payloads); recorded messages with a bad robot id or a ``received_at`` of ``"NaN"``;
absurd shapes for ``select_sparse``; a gallery saved onto a directory; a damaged video.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gazesel._json import MAX_DEPTH, MAX_INT_DIGITS, parse_json, read_json_file
from gazesel.cli import main
from gazesel.fleet.messages import ScoreReport
from gazesel.fleet.report_files import ReportError, load_report
from gazesel.fleet.server import SelectionServer

from paper_reference import IDENTITIES, ROBOTS, TABLE_III

REPO = Path(__file__).resolve().parents[1]
BIG = "1" * 400  # an integer literal of 400 digits
DEEP = "[" * 100_000 + "]" * 100_000  # nested 100,000 levels deep
BIG_FAULT = f"an integer literal of 400 digits (at most {MAX_INT_DIGITS} are accepted)"
DEEP_FAULT = f"arrays or objects nested more than {MAX_DEPTH} levels deep"


def _report_text(score: str = "95") -> str:
    return ('{"robot": "robot_0", "robots": ["robot_0"], "identities": ["Mary", "Andy"], '
            f'"scores": [[{score}, 20]]}}')


def _one_error_line(capsys, command: str) -> str:
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"gazesel {command}: error: ")
    return lines[0]


# ---------------------------------------------------------------------- the one JSON reader


def test_parse_json_limits_at_both_ends():
    assert parse_json("1" * MAX_INT_DIGITS, "s") == int("1" * MAX_INT_DIGITS)
    assert parse_json("-" + "9" * MAX_INT_DIGITS, "s") == -int("9" * MAX_INT_DIGITS)
    for text in ("1" * (MAX_INT_DIGITS + 1), "-" + "1" * (MAX_INT_DIGITS + 1), "9" * 5000):
        digits = len(text.lstrip("-"))
        with pytest.raises(ValueError, match=rf"^s: an integer literal of {digits} digits \(at most {MAX_INT_DIGITS}"):
            parse_json(text, "s")
    assert parse_json("[" * MAX_DEPTH + "]" * MAX_DEPTH, "s") is not None
    assert parse_json('{"a": ' * MAX_DEPTH + "1" + "}" * MAX_DEPTH, "s") is not None
    for text in ("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1),  # walked after decoding
                 '{"a": ' * (MAX_DEPTH + 1) + "1" + "}" * (MAX_DEPTH + 1),
                 DEEP):  # past the decoder's own recursion limit
        with pytest.raises(ValueError, match=rf"^s: arrays or objects nested more than {MAX_DEPTH} levels deep$"):
            parse_json(text, "s")
    # brackets inside strings (with escaped quotes) are not nesting
    inside = "\\\"" + "[" * (MAX_DEPTH + 1) + "}" * 3
    assert parse_json(json.dumps({"a": [inside] * 100}), "s") == {"a": [inside] * 100}
    deep = json.dumps([inside])
    for _ in range(MAX_DEPTH):
        deep = f'[{deep}, "]]]"]'
    with pytest.raises(ValueError, match="nested more than"):
        parse_json(deep, "s")  # MAX_DEPTH + 1 levels, strings full of closing brackets
    assert parse_json(deep[1:-8], "s")  # one level less: accepted
    # floats keep Python's meaning (the formats' validators refuse what is not finite)
    assert parse_json("[1e400, 2.5]", "s") == [float("inf"), 2.5]
    with pytest.raises(ValueError, match=r"^s: not valid JSON: Expecting value at line 1 column 2$"):
        parse_json("[", "s")
    with pytest.raises(ValueError, match=r"^s: not UTF-8 text$"):
        parse_json(b"\xff", "s")


def test_read_json_file_names_the_file_and_the_error_type(tmp_path):
    p = tmp_path / "x.json"
    p.write_text(BIG)
    with pytest.raises(ReportError, match=f"^{re.escape(f'{p}: {BIG_FAULT}')}$"):
        read_json_file(p, ReportError)
    with pytest.raises(ValueError, match="cannot read: no such poses file"):
        read_json_file(tmp_path / "none.json", what="poses file")
    with pytest.raises(ValueError, match="cannot read: a directory, not a JSON file"):
        read_json_file(tmp_path)
    p.write_text("[1, 2]")
    with pytest.raises(ValueError, match="larger than 4 bytes"):
        read_json_file(p, max_bytes=4)
    assert read_json_file(p, max_bytes=6) == [1, 2]


# ---------------------------------------------------------------------- gazesel select


@pytest.mark.parametrize("text, fault", [
    (_report_text(BIG), BIG_FAULT),
    (_report_text("-" + BIG), BIG_FAULT),
    (DEEP, DEEP_FAULT),
    (_report_text("[" * 500 + "1" + "]" * 500), DEEP_FAULT),
])
def test_select_refuses_hostile_json_in_one_line(tmp_path, capsys, text, fault):
    good = tmp_path / "good.json"
    good.write_text(_report_text().replace("robot_0", "robot_1", 1).replace('["robot_0"]', '["robot_1"]'))
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    assert main(["select", str(good), str(bad)]) == 2
    assert _one_error_line(capsys, "select") == f"gazesel select: error: {bad}: {fault}"
    with pytest.raises(ReportError, match=f"^{re.escape(f'{bad}: {fault}')}$"):
        load_report(bad)


def test_parse_report_refuses_integers_beyond_the_float_range():
    """The library entry (decoded objects, not files): compared, never converted (no OverflowError)."""
    from gazesel.fleet.report_files import parse_report

    for v in (10**400, -(10**400)):
        with pytest.raises(ReportError, match=r"^r: scores\[0\]\[0\] must be a finite number, got -?1000.*"
                                              r"\(40[12] characters\)$"):
            parse_report({"robot": "robot_0", "robots": ["robot_0"], "identities": ["Mary"], "scores": [[v]]}, "r")


def test_the_console_scripts_show_no_traceback(tmp_path):
    """The installed entry point (not only main()): exit 2, one line, for select and replay."""
    bad = tmp_path / "bad.json"
    bad.write_text(_report_text(BIG))
    deep = tmp_path / "deep.mcap"
    _write_recording(deep, [("alive", 1.0, DEEP.encode())])
    for argv, line in (
        (["select", str(bad)], f"gazesel select: error: {bad}: {BIG_FAULT}"),
        (["replay", str(deep)], f"gazesel replay: error: {deep}: message 1 (log time 1.000 s, channel "
                                f"/gazesel/lab/alive): {DEEP_FAULT}"),
    ):
        proc = subprocess.run([sys.executable, "-m", "gazesel", *argv], capture_output=True, text=True,
                              timeout=120, cwd=str(REPO))
        assert proc.returncode == 2 and proc.stdout == ""
        assert proc.stderr.strip() == line, proc.stderr[-2000:]


# ---------------------------------------------------------------------- gazesel replay


def _write_recording(path, messages, settings=None):
    """An MCAP file in the layout of gazesel serve --record, with the messages given:
    ``(channel, t, obj_or_bytes)``; ``settings`` replace recorded settings (JSON text)."""
    from mcap.writer import Writer

    meta = {k: json.dumps(v) for k, v in SelectionServer("lab").settings().items()}
    meta.update(settings or {})
    meta.update(epoch="7", format="1")
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        ch = {}
        for topic in ("reports", "alive", "selection"):
            sid = w.register_schema(f"gazesel.{topic}", "jsonschema", b"{}")
            ch[topic] = w.register_channel(f"/gazesel/lab/{topic}", "json", sid)
        w.add_metadata("gazesel.server", meta)
        for i, (topic, t, obj) in enumerate(messages):
            data = obj if isinstance(obj, bytes) else json.dumps(obj).encode()
            w.add_message(ch[topic], log_time=int(t * 1e9), data=data, publish_time=int(t * 1e9), sequence=i + 1)
        w.finish()


def _report_msg(t, received_at=None, seq=1):
    return {"fleet": "lab", "robot": "robot_0", "epoch": 1, "seq": seq, "stamp": t,
            "received_at": t if received_at is None else received_at, "pose": None,
            "robots": ROBOTS, "identities": IDENTITIES, "scores": TABLE_III["robot_0"]}


_ALIVE = ("alive", 1.0, {"robot": "robot_0", "alive": True, "t": 1.0})


def test_a_recording_of_an_earlier_server_with_its_retired_settings_off_replays(tmp_path, capsys):
    """Servers before the experiment options left the library recorded dwell, first_dwell,
    release_dwell and self_weight: at their 'off' values such a file replays; on, it says so."""
    old = {"dwell": "0.0", "first_dwell": "0.0", "release_dwell": "0.0", "self_weight": "1.0"}
    p = tmp_path / "old.mcap"
    _write_recording(p, [_ALIVE, ("reports", 1.1, _report_msg(1.1))], settings=old)
    assert main(["replay", "--json", str(p)]) == 0
    assert json.loads(capsys.readouterr().out)["reports"] == 1
    _write_recording(p, [_ALIVE, ("reports", 1.1, _report_msg(1.1))], settings={**old, "dwell": "0.5"})
    assert main(["replay", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "recorded with dwell=0.5, a server setting this version no longer has" in err


def test_a_well_formed_crafted_recording_replays(tmp_path, capsys):
    """The crafted layout is a valid recording: the faults below are the only difference."""
    p = tmp_path / "ok.mcap"
    _write_recording(p, [_ALIVE, ("reports", 1.1, _report_msg(1.1))])
    assert main(["replay", "--json", str(p)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["reports"] == 1 and doc["messages"] == 2 and doc["truncated"] is False


@pytest.mark.parametrize("messages, settings, where, fault", [
    # item 8: an alive message whose robot id breaks the rule (was: a bad "recorded setting")
    ([("alive", 1.0, {"robot": "-evil", "alive": True, "t": 1.0})], None,
     "message 1 (log time 1.000 s, channel /gazesel/lab/alive)", "robot: expected "),  # the id rule's words
    ([("alive", 1.0, {"robot": "robot_0", "alive": "yes", "t": 1.0})], None,
     "message 1 (log time 1.000 s, channel /gazesel/lab/alive)", 'alive: expected true or false, got "yes"'),
    # item 8: received_at "NaN" (a string) was accepted as a float
    ([_ALIVE, ("reports", 1.1, _report_msg(1.1, received_at="NaN"))], None,
     "message 2 (log time 1.100 s, channel /gazesel/lab/reports)",
     'received_at: expected a finite number of seconds, got "NaN"'),
    ([_ALIVE, ("reports", 1.1, b'{"received_at": NaN}')], None,
     "message 2 (log time 1.100 s, channel /gazesel/lab/reports)",
     "received_at: expected a finite number of seconds, got nan"),
    ([_ALIVE, ("alive", 2.0, {"robot": "robot_0", "alive": False, "t": "NaN"})], None,
     "message 2 (log time 2.000 s, channel /gazesel/lab/alive)", 't: expected a finite number of seconds, got "NaN"'),
    # item 6: hostile JSON in a message and in a recorded setting
    ([_ALIVE, ("reports", 1.1, json.dumps(_report_msg(1.1)).replace('"seq": 1', f'"seq": {BIG}').encode())], None,
     "message 2 (log time 1.100 s, channel /gazesel/lab/reports)", BIG_FAULT),
    ([_ALIVE, ("selection", 1.2, DEEP.encode())], None,
     "message 2 (log time 1.200 s, channel /gazesel/lab/selection)",
     DEEP_FAULT),
    ([_ALIVE], {"ttl": BIG}, "recorded setting 'ttl'", BIG_FAULT),
    ([_ALIVE], {"threshold": DEEP}, "recorded setting 'threshold'",
     DEEP_FAULT),
])
def test_replay_names_the_faulty_message_and_field(tmp_path, capsys, messages, settings, where, fault):
    p = tmp_path / "run.mcap"
    _write_recording(p, messages, settings)
    assert main(["replay", str(p)]) == 2
    line = _one_error_line(capsys, "replay")
    assert line.startswith(f"gazesel replay: error: {p}: {where}: {fault}"), line
    if fault == "robot: expected ":
        assert line.endswith("got '-evil'")
    assert "recorded settings:" not in line


def test_a_chunk_that_decompresses_beyond_the_limit_is_refused_before_decompressing(tmp_path, capsys):
    """A zstd bomb (80 MiB of zeros in a few KB): refused from the sizes it declares; read in
    full it would take 80 MiB and tens of millions of empty records to walk."""
    import zstandard
    from mcap.data_stream import RecordBuilder
    from mcap.records import Chunk

    from gazesel.fleet.recording import MAX_CHUNK_BYTES, Recorder

    p = tmp_path / "bomb.mcap"
    rec = Recorder(p, SelectionServer("lab"))
    rec.open()
    start = p.read_bytes()  # header and settings, as a recorder killed at once leaves them
    rec.close()
    size = MAX_CHUNK_BYTES + (16 << 20)
    comp = zstandard.ZstdCompressor().compressobj(size=size)
    zeros = bytes(1 << 20)
    frame = b"".join(comp.compress(zeros) for _ in range(size >> 20)) + comp.flush()
    assert len(frame) < 100_000 and zstandard.frame_content_size(frame) == size
    builder = RecordBuilder()
    faults = {size: f"it declares {size} bytes decompressed, more than {MAX_CHUNK_BYTES} (the recorder writes "
                    "chunks of about 256 KiB)",
              1000: f"its zstd frame holds {size} bytes, the chunk declares 1000"}
    for declared, fault in faults.items():  # the chunk's own field, then the frame's header alone says it
        Chunk(compression="zstd", data=frame, message_end_time=0, message_start_time=0, uncompressed_crc=0,
              uncompressed_size=declared).write(builder)
        p.write_bytes(start + builder.end())
        assert main(["replay", str(p)]) == 3  # a damaged chunk, skipped (then the file ends: cut short)
        out, err = capsys.readouterr()
        assert err.strip().splitlines() == [
            f"gazesel replay: error: {p}: chunk 1 (at byte {len(start)}) is damaged: {fault}; its messages were "
            "skipped, the reading went on after it",
            f"gazesel replay: warning: {p}: the recording is cut short (it ends without its summary and footer: the "
            "recorder never closed it, e.g. it was killed); read up to the break: 0 messages were recovered"]


def test_a_damaged_last_chunk_is_named_and_the_exit_status_says_so(tmp_path, capsys):
    from gazesel.fleet.recording import Recorder

    p = tmp_path / "run.mcap"
    t = [10.0]
    srv = SelectionServer("lab", clock=lambda: t[0])
    with Recorder(p, srv, flush_interval=3600) as rec:
        for i in range(3):
            t[0] = 10.0 + i
            report = ScoreReport("lab", "robot_0", i + 1, t[0], ("robot_0",), ("Mary",), np.array([[90.0]]))
            srv.submit(report, now=t[0])
            rec.flush()  # one chunk per report
    data = bytearray(p.read_bytes())
    frames = [i for i in range(len(data)) if data[i:i + 4] == b"\x28\xb5\x2f\xfd"]
    assert len(frames) == 3
    data[frames[2] + 12:frames[2] + 20] = b"\xff" * 8  # inside the third chunk's compressed data
    p.write_bytes(bytes(data))
    status = main(["replay", "--json", str(p)])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and status == 3  # the file is complete: a damaged chunk, not a cut
    doc = json.loads(out)
    assert doc["truncated"] is False and doc["reports"] == 2 and doc["identical"] is True
    assert len(doc["damaged"]) == 1 and doc["damaged"][0].startswith(f"{p}: chunk 3 (at byte ")
    assert err.strip() == f"gazesel replay: error: {doc['damaged'][0]}"


# ---------------------------------------------------------------------- --poses and pose payloads


@pytest.mark.parametrize("text, fault", [
    ('{"robot_0": [0, 0, ' + BIG + "]}", BIG_FAULT),
    (DEEP, DEEP_FAULT),
])
def test_robot_poses_file_refuses_hostile_json(tmp_path, capsys, text, fault):
    from fleet_helpers import endpoint, free_port

    video = tmp_path / "v.mp4"
    video.write_bytes(b"not a video")
    poses = tmp_path / "poses.json"
    poses.write_text(text)
    assert main(["robot", "--connect", endpoint(free_port()), "--id", "robot_0", "--video", str(video),
                 "--poses", str(poses)]) == 2
    assert _one_error_line(capsys, "robot") == f"gazesel robot: error: --poses: {poses}: {fault}"


def test_a_deeply_nested_zenoh_config_is_refused_before_zenoh_parses_it(tmp_path):
    """Zenoh's JSON5 parser dies with SIGSEGV at 100,000 levels; serve and robot refuse the file
    in one line (real processes: a regression must fail this test, not kill the test run)."""
    deep = tmp_path / "deep.json5"
    deep.write_text("{a: " + DEEP + "} // ]]]")
    report = tmp_path / "robot_0.json"
    report.write_text(json.dumps({"robot": "robot_0", "robots": ROBOTS, "identities": IDENTITIES,
                                        "scores": TABLE_III["robot_0"]}))
    line = f"config_file: cannot use {deep}: {DEEP_FAULT}"
    for argv in (["serve", "--zenoh-config", str(deep), "--duration", "1"],
                 ["robot", "--id", "robot_0", "--connect", "tcp/127.0.0.1:9", "--replay", str(report),
                  "--zenoh-config", str(deep), "--count", "1"]):
        proc = subprocess.run([sys.executable, "-m", "gazesel", *argv], capture_output=True, text=True,
                              timeout=120, cwd=str(REPO))
        assert proc.returncode == 2, (proc.returncode, proc.stderr[-500:])
        assert proc.stderr.strip() == f"gazesel {argv[0]}: error: {line}"


def test_json5_nesting_check_skips_strings_and_comments(tmp_path):
    from gazesel._json import check_json5_file

    p = tmp_path / "c.json5"
    inside = "[" * (MAX_DEPTH + 1)
    for text in ("[" * MAX_DEPTH + "]" * MAX_DEPTH, f'{{a: "{inside}"}}', f"{{a: '{inside}\\'x'}}",
                 f"// {inside}\n{{}}", f"/* {inside} */ {{}}", '{a: "\\"' + inside + '"}'):
        p.write_text(text)
        check_json5_file(p)  # nothing to refuse
    for text in ("[" * (MAX_DEPTH + 1), '{a: "x"} ' + inside, "/* */" + inside):
        p.write_text(text)
        with pytest.raises(ValueError, match=f"^{re.escape(f'{p}: {DEEP_FAULT}')}$"):
            check_json5_file(p)
    check_json5_file(tmp_path / "missing.json5")  # left to Zenoh, whose message names the file


# ---------------------------------------------------------------------- select_sparse shapes


@pytest.mark.parametrize("shape, which", [((2**62, 2**62), "n_robots"), ((10**7, 10**7), "n_robots"),
                                          ((3, 10**7), "n_identities"), ((10**7, 3), "n_robots")])
def test_select_sparse_refuses_shapes_far_beyond_its_entries(shape, which):
    from gazesel.assign import select_sparse

    with pytest.raises(ValueError, match=rf"^shape: {which} = {max(shape) if which == 'n_robots' else shape[1]} "
                                         r"is far beyond the 2 entries given"):
        select_sparse([0, 1], [1, 0], [90.0, 85.0], shape)


def test_select_sparse_shape_limit_at_both_ends():
    from gazesel.assign import select_sparse
    from gazesel.assign._select import SPARSE_SPARE

    n = 2 + SPARSE_SPARE  # entries + spare: accepted, every extra robot listed as unselected
    sel = select_sparse([0, 1], [1, 0], [90.0, 85.0], (n, 2), threshold=50)
    assert [(p.robot, p.identity) for p in sel.pairs] == [(0, 1), (1, 0)]
    assert len(sel.unselected_robots) == n - 2 and sel.unselected_robots[-1] == n - 1
    with pytest.raises(ValueError, match="n_robots"):
        select_sparse([0, 1], [1, 0], [90.0, 85.0], (n + 1, 2))
    with pytest.raises(ValueError, match="n_identities"):
        select_sparse([0, 1], [1, 0], [90.0, 85.0], (2, n + 1))
    # labels given: their length is the shape (the caller's own list), no spare limit
    labels = [f"r{i}" for i in range(3)]
    assert select_sparse([], [], [], (3, 1), robots=labels).unselected_robots == tuple(labels)


# ---------------------------------------------------------------------- IdentityGallery.save


def test_gallery_save_onto_a_directory_names_the_path(tmp_path):
    from gazesel.vision.identity import EMBEDDING_SIZE, IdentityGallery

    g = IdentityGallery()
    e = np.zeros(EMBEDDING_SIZE)
    e[0] = 1.0
    g.enroll("ann", e)
    with pytest.raises(IsADirectoryError, match=f"path: '{tmp_path}' is a directory; expected the gallery's file name"):
        g.save(tmp_path)
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind
    g.save(tmp_path / "people.npz")
    assert IdentityGallery.load(tmp_path / "people.npz").names == ("ann",)


# ---------------------------------------------------------------------- gazesel track on a damaged video


def _small_video(path, frames=60):
    cv2 = pytest.importorskip("cv2")
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (64, 48))
    assert w.isOpened()
    for i in range(frames):
        img = np.full((48, 64, 3), (i * 4) % 255, np.uint8)
        cv2.putText(img, str(i), (5, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
        w.write(img)
    w.release()
    return path


def _damage(src, dst, at):
    """Overwrite 2000 bytes of the video data at fraction ``at`` of the 'mdat' box (fixed bytes)."""
    data = bytearray(src.read_bytes())
    start, end = data.find(b"mdat") + 4, data.find(b"moov")
    assert 0 < start < end
    a = start + int((end - start) * at)
    data[a:a + 2000] = np.random.default_rng(0).bytes(2000)
    dst.write_bytes(bytes(data))
    return dst


def test_track_says_how_much_of_a_damaged_video_it_read_and_fails(tmp_path, capsys):
    pytest.importorskip("dlib")
    cv2 = pytest.importorskip("cv2")
    good = _small_video(tmp_path / "good.mp4")
    cap = cv2.VideoCapture(str(good))
    assert cap.get(cv2.CAP_PROP_FRAME_COUNT) == 60
    n = 0
    while n < 100 and cap.read()[0]:
        n += 1
    cap.release()
    assert n == 60  # the undamaged video decodes whole
    bad = _damage(good, tmp_path / "bad.mp4", 0.2)
    status = main(["track", str(bad), "--quiet"])
    out, err = capsys.readouterr()
    read = int(out.split()[0])
    assert 0 < read < 30, out  # decoding stops at the damage, well before the end
    assert status == 1 and out.startswith(f"{read} frames (of the 60 its container claims), ")
    lines = [s for s in err.splitlines() if s.startswith("gazesel track")]
    assert lines == [f"gazesel track: error: VIDEO_OR_CAMERA_INDEX: decoding {str(bad)!r} stopped after {read} "
                     f"frames of the 60 its container claims (an estimate): the video is damaged or cut short; "
                     f"the {read} frames read were processed"]
    assert "Traceback" not in err


def test_frame_count_tolerance():
    from gazesel.cli.track_cmd import FRAME_COUNT_TOLERANCE, _cut_short

    assert not _cut_short(10, None)  # a container without a count
    assert not _cut_short(18, 20) and _cut_short(17, 20)  # at least 2 frames of tolerance
    assert not _cut_short(57, 60) and _cut_short(56, 60)  # 5 % of 60: 3 frames
    claimed = 1000
    slack = int(FRAME_COUNT_TOLERANCE * claimed)
    assert not _cut_short(claimed - slack, claimed) and _cut_short(claimed - slack - 1, claimed)
    assert not _cut_short(claimed + 5, claimed)
