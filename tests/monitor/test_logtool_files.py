"""`usv log` on files that are not what it expects: an answer and an exit status, no traceback,
and nothing left behind that a retry would trip over (found by the audit of the log tools)."""

from __future__ import annotations

import json
from pathlib import Path

from usv import cli


def test_recover_of_a_missing_file_leaves_no_output(tmp_path: Path, capsys) -> None:
    out = tmp_path / "fixed.mcap"
    assert cli.main(["log", "recover", str(tmp_path / "none.mcap"), str(out)]) == 2
    assert "No such file" in capsys.readouterr().err
    assert not out.exists()  # was left, 43 bytes, and the retry then said "File exists"


def test_recover_of_what_is_not_a_recording_is_status_1_without_output(tmp_path: Path,
                                                                        capsys) -> None:
    for name, body in (("notes.mcap", b"INFO planner ready\n"), ("empty.mcap", b"")):
        src, out = tmp_path / name, tmp_path / f"fixed-{name}"
        src.write_bytes(body)
        assert cli.main(["log", "recover", str(src), str(out)]) == 1  # was 0, "0 messages"
        assert "not a readable MCAP recording" in capsys.readouterr().err
        assert not out.exists()


def test_summary_leaves_out_alerts_the_schema_refuses(tmp_path: Path, capsys) -> None:
    # a traceback before (JSONDecodeError; KeyError: 'stamp_ns' when printing)
    from mcap.writer import Writer

    from schemas.registry import example

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("usv/monitor/alerts", "json",
                                w.register_schema("usv.monitor_alert", "jsonschema", b"{}"))
        for i, data in enumerate([json.dumps(example("monitor_alert")).encode(), b"\xff",
                                  b'{"level": "info"}']):
            w.add_message(ch, i, data, i)
        w.finish()
    assert cli.main(["log", "summary", str(path)]) == 0
    assert "alerts: 1 (2 more that the schema refuses, left out)" in capsys.readouterr().out


def test_replay_refuses_a_speed_below_0_or_nan(capsys) -> None:
    from services.monitor import logtool

    for speed in ("-1", "nan"):  # both replayed as fast as possible before, without a word
        assert logtool.main(["replay", "x.mcap", "--speed", speed, "-e", "tcp/127.0.0.1:1"]) == 2
        assert "--speed must be a number >= 0" in capsys.readouterr().err


def test_summary_alert_times_count_from_the_first_sensor_stamp(tmp_path: Path, capsys) -> None:
    # a journey on a real receiver: alerts printed as t=1534758457.697 s, and one raised before
    # any sensor time (stamped 0) as t=0.000 s, as if at the run's start
    from mcap.writer import Writer

    from schemas.registry import example

    t0 = 1_534_758_450_000_000_000
    path = tmp_path / "boat.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        gps = w.register_channel("usv/sensors/gps", "json",
                                 w.register_schema("usv.gps_fix", "jsonschema", b"{}"))
        al = w.register_channel("usv/monitor/alerts", "json",
                                w.register_schema("usv.monitor_alert", "jsonschema", b"{}"))
        early = dict(example("monitor_alert"), stamp_ns=0, reason="early")
        late = dict(example("monitor_alert"), stamp_ns=t0 + 7_500_000_000, reason="late")
        w.add_message(al, 1, json.dumps(early).encode(), 0)
        w.add_message(gps, 2, json.dumps(dict(example("gps_fix"), stamp_ns=t0)).encode(), t0)
        w.add_message(al, 3, json.dumps(late).encode(), t0 + 7_500_000_000)
        w.finish()
    assert cli.main(["log", "summary", str(path)]) == 0
    out = capsys.readouterr().out
    assert "t=     7.500 s" in out and "t=      none" in out and "early" in out


def test_replay_refuses_a_bad_mode_or_endpoint(capsys, monkeypatch) -> None:
    # zenoh.open refused them: exit 5, "cannot connect", as for a vessel out of reach
    from services.monitor import logtool

    assert logtool.main(["replay", "x.mcap", "-e", "127.0.0.1:1"]) == 2
    assert "connect endpoint '127.0.0.1:1' is not a Zenoh endpoint" in capsys.readouterr().err
    monkeypatch.setenv("USV_ZENOH_MODE", "clinet")
    assert logtool.main(["replay", "x.mcap", "-e", "tcp/127.0.0.1:1"]) == 2
    assert "Zenoh mode 'clinet'" in capsys.readouterr().err


def test_a_part_cut_before_its_first_flush_is_a_recording_with_no_messages(tmp_path: Path,
                                                                            capsys) -> None:
    # SIGKILL within a part's first flush period (any kill in the first second of a run, or
    # of a part after a rotation): the file holds the MCAP header and the "usv" metadata, its
    # first chunk was not written yet. It is a recording cut off, not "not a readable MCAP
    # recording": `usv log summary DIR` exited 1 after nearly every crash under rotation.
    from services.monitor.recorder import Recorder, RecorderConfig

    logs = tmp_path / "logs"
    rec = Recorder(RecorderConfig(log_dir=str(logs), fsync=False), lambda _n: {},
                   metadata={"namespace": ""})
    assert rec.open()
    rec.write("usv/sensors/imu", "usv.imu_sample", b'{"stamp_ns":1}', 1, 1)  # in the open chunk
    [path] = logs.glob("*.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes())  # the file as a SIGKILL leaves it
    rec.close()
    assert cli.main(["log", "summary", str(cut)]) == 0
    assert "0 messages, cut off" in capsys.readouterr().out
    out = tmp_path / "fixed.mcap"
    assert cli.main(["log", "recover", str(cut), str(out)]) == 0
    assert "0 messages" in capsys.readouterr().out
    from mcap.reader import make_reader

    with open(out, "rb") as f:  # a complete, indexed file
        assert list(make_reader(f).iter_messages()) == []
