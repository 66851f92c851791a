"""MCAP record and replay: the file is a valid JSON-schema MCAP; replays reproduce or diff."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gazesel.assign import DEFAULT_THRESHOLD
from gazesel.cli import main
from gazesel.fleet.messages import ScoreReport, SelectionUpdate
from gazesel.fleet.recording import Recorder, RecordingError, read_recording, replay
from gazesel.fleet.server import SelectionServer, ServerConfig

from paper_reference import IDENTITIES, ROBOTS, TABLE_III

SCORE = ServerConfig(decision="score")  # the score decision, whose mechanics these tests pin (belief: test_belief)


class Clock:
    t = 500.0

    def __call__(self):
        return self.t


def record_run(path, **kw):
    """A scripted run with liveliness, arrivals, an expiry and a re-join; returns the updates."""
    clock = Clock()
    srv = SelectionServer("lab", SCORE, clock=clock, liveliness=True, epoch=42, **kw)
    updates: list[SelectionUpdate] = []
    srv.add_listener(updates.append)
    with Recorder(path, srv):
        seq = 0
        for r in ROBOTS:
            srv.set_alive(r, True)
        for step in range(12):
            clock.t = 500.0 + 0.3 * step
            seq += 1
            for r in ROBOTS:
                if r == "robot_2" and 3 <= step < 9:
                    continue  # robot_2 falls silent: its report expires after the TTL
                table = np.array(TABLE_III[r], float)
                noisy = np.clip(table + np.where(table >= 0, step % 3, 0), -1, 100)
                srv.submit(ScoreReport("lab", r, seq, clock.t, tuple(ROBOTS), tuple(IDENTITIES), noisy, epoch=1))
            srv.tick()
        srv.set_alive("robot_1", False)
    return updates


def test_a_recording_replays_identically(tmp_path):
    path = tmp_path / "run.mcap"
    updates = record_run(path)
    assert len(updates) >= 4  # arrivals, robot_2 expiring, robot_2 back, robot_1 gone
    assert any("robot_2" not in u.alive for u in updates[3:])
    res = replay(path)
    assert res.ok, res.differences
    assert res.recorded_updates == res.replayed_updates == len(updates)
    assert res.reports == sum(1 for _ in range(12) for _ in ROBOTS) - 6


def test_the_file_is_json_schema_mcap(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    record_run(path)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/gazesel/lab/reports", "/gazesel/lab/alive", "/gazesel/lab/selection"}
        for ch in topics.values():
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema" and json.loads(schema.data)["type"] == "object"
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        assert json.loads(meta["gazesel.server"]["threshold"]) == DEFAULT_THRESHOLD
        for _s, _ch, msg in reader.iter_messages(topics=["/gazesel/lab/selection"]):
            obj = json.loads(msg.data)
            assert set(obj) == {"fleet", "epoch", "seq", "stamp", "selection", "alive"}
            break


def test_overrides_and_tampering_show_as_differences(tmp_path):
    path = tmp_path / "run.mcap"
    record_run(path)
    res = replay(path, threshold=99.0)
    assert not res.ok and res.differences
    # a recording whose selections were edited no longer matches its reports
    rec = read_recording(path)
    clock = Clock()
    srv = SelectionServer("lab", SCORE, clock=clock, liveliness=True, epoch=42)
    forged = tmp_path / "forged.mcap"
    with Recorder(forged, srv) as r:
        for kind, t, value in rec.events:
            clock.t = t
            if kind == "report":
                r._on_report(value, t)
            elif kind == "alive":
                r._on_alive(value[0], value[1], t)
            else:
                d = value.to_dict()
                for e in d["selection"]:
                    if e["identity"] == "Mary":
                        e["identity"], e["score"] = None, None
                r._write("selection", t, d)
    res = replay(forged)
    assert not res.ok and any("Mary" in d for d in res.differences)


def record_hysteresis_run(path, config, drop_settings=()):
    """Robot a's reports score a and b for Ann, crossing over: a run whose selections depend on
    the hysteresis (tests/test_server.py: 0 points and 10 points give different selections).
    ``drop_settings`` leaves settings out of the file, as a recording of an older server."""
    clock = Clock()
    srv = SelectionServer("lab", config, clock=clock, epoch=9)
    if drop_settings:
        full = srv.settings
        # an older server's recording: replace the method on this instance to leave the settings out
        def older() -> dict:
            return {k: v for k, v in full().items() if k not in drop_settings}

        srv.settings = older  # type: ignore[method-assign]  # the server plays an older one
    updates: list[SelectionUpdate] = []
    srv.add_listener(updates.append)
    with Recorder(path, srv):
        for k, (sa, sb) in enumerate([(80, 70), (74, 76), (72, 78), (70, 81), (56, 45), (45, 40)], start=1):
            clock.t = 500.0 + 0.1 * k
            srv.submit(ScoreReport("lab", "b", k, clock.t, (), (), np.zeros((0, 0))))
            srv.submit(ScoreReport("lab", "a", k, clock.t, ("a", "b"), ("Ann",), np.array([[sa], [sb]], float)))
    return [u.as_dict() for u in updates]


@pytest.mark.parametrize("config", [ServerConfig(threshold=50.0, decision="score"),
                                    ServerConfig(order="paper", threshold=50.0, hysteresis=0.0, decision="score"),
                                    ServerConfig(threshold=50.0, hysteresis=25.0, decision="score")],
                         ids=["gazesel", "paper", "h25"])
def test_the_recorded_server_config_is_rebuilt(tmp_path, config):
    path = tmp_path / "run.mcap"
    record_hysteresis_run(path, config)
    meta = read_recording(path).config
    assert (meta["order"], meta["threshold"], meta["hysteresis"]) == (config.order, config.threshold, config.hysteresis)
    res = replay(path)
    assert res.ok and res.recorded_updates >= 2, res.differences
    assert (res.config["order"], res.config["threshold"], res.config["hysteresis"]) == (
        config.order, config.threshold, config.hysteresis)
    if not config.hysteresis:  # at the memory-less run's update times, hysteresis would hold the pair
        assert not replay(path, hysteresis=10.0).ok


def test_a_recording_without_the_selection_settings_replays_as_the_memoryless_server_that_made_it(tmp_path):
    """Recordings carry order, threshold and hysteresis; one without them (an older server's)
    is rebuilt with that server's values (mask, 80, no hysteresis), not today's default of 10."""
    path = tmp_path / "old.mcap"
    memoryless = record_hysteresis_run(path, ServerConfig(hysteresis=0.0, decision="score"),
                                       drop_settings=("hysteresis", "order", "threshold"))
    hysteresis = record_hysteresis_run(tmp_path / "new.mcap", ServerConfig(decision="score"))
    assert memoryless != hysteresis  # today's default would select otherwise on these reports
    assert not {"hysteresis", "order", "threshold"} & set(read_recording(path).config)
    res = replay(path)
    assert res.ok and res.recorded_updates == len(memoryless) >= 2, res.differences
    assert (res.config["order"], res.config["threshold"], res.config["hysteresis"]) == ("mask", 80.0, 0.0)
    assert not replay(path, hysteresis=10.0).ok


def test_not_a_recording(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file")
    with pytest.raises(RecordingError, match="x.mcap"):
        read_recording(bad)
    with pytest.raises(RecordingError, match="cannot read"):
        read_recording(tmp_path / "missing.mcap")


def test_replay_cli(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    record_run(path)
    assert main(["replay", str(path)]) == 0
    assert "identical" in capsys.readouterr().out
    assert main(["replay", str(path), "--threshold", "99", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["identical"] is False and out["differences"]
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "cannot read" in capsys.readouterr().err


# ------------------------------------------------------------------ recordings cut short


@pytest.mark.parametrize("keep", [0.5, 0.8, 0.95])
def test_a_recording_cut_short_is_read_up_to_the_break(tmp_path, keep):
    whole = tmp_path / "run.mcap"
    record_run(whole)
    full = read_recording(whole)
    assert not full.truncated and full.note == ""
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    rec = read_recording(cut)
    assert rec.truncated and "cut short" in rec.note and "()" not in rec.note
    # what was read is exactly a prefix of the complete recording's events (in recorded order)
    assert len(rec.events) <= len(full.events)
    assert [(k, t) for k, t, _ in rec.events] == [(k, t) for k, t, _ in full.events[: len(rec.events)]]
    res = replay(cut)
    assert res.truncated and res.note == rec.note
    assert res.ok, res.differences  # a prefix replays identically


def test_a_recording_with_only_its_header_or_nothing_is_a_clear_error(tmp_path):
    whole = tmp_path / "run.mcap"
    record_run(whole)
    data = whole.read_bytes()
    for n in (0, 8, 20):  # empty, only the magic, the magic and part of the header
        p = tmp_path / f"cut{n}.mcap"
        p.write_bytes(data[:n])
        with pytest.raises(RecordingError, match="not a readable MCAP file"):
            read_recording(p)
