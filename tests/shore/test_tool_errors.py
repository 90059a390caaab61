"""The tools' answers to what cannot work: a message and an exit status, never a traceback or a
loop (a review's list: `usv watch --period 0` printed forever, `usv log summary` of a text file
exited 0, missing files and bad key expressions gave tracebacks). In process, no router: each
case fails before a session would be opened."""

from __future__ import annotations

import pytest

from services.monitor import logtool
from usv import cli
from usv.shore import status, watch


def _exit(fn, argv: list[str]) -> int:
    try:
        return fn(argv)
    except SystemExit as exc:  # argparse's usage errors
        return int(exc.code or 0)


@pytest.mark.parametrize("argv", [["--period", "0"], ["--period", "-5"],
                                  ["--duration", "-1"]])
def test_watch_refuses_a_period_it_cannot_keep(argv, capsys) -> None:
    assert _exit(watch.main, argv) == 2
    assert "must be" in capsys.readouterr().err


def test_status_refuses_bad_arguments(capsys) -> None:
    assert _exit(status.main, ["--wait", "-1"]) == 2
    assert _exit(status.main, ["-e", "bogus:x"]) == 2
    assert "is not a Zenoh endpoint" in capsys.readouterr().err


def test_log_summary_says_what_is_not_a_recording(tmp_path, capsys) -> None:
    text = tmp_path / "planner.log"
    text.write_text("INFO planner ready\n")
    assert logtool.main(["summary", str(text)]) == 1
    assert "not a readable MCAP recording" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert logtool.main(["summary", str(tmp_path / "empty")]) == 2
    assert "no .mcap files" in capsys.readouterr().err


def test_log_replay_refuses_a_key_that_is_not_an_expression(capsys) -> None:
    assert logtool.main(["replay", "x.mcap", "--keys", "usv/a*"]) == 2
    assert "not a key expression" in capsys.readouterr().err


def test_a_missing_file_is_a_message_and_status_2(tmp_path, capsys) -> None:
    assert cli.main(["log", "summary", str(tmp_path / "none.mcap")]) == 2
    assert cli.main(["log", "recover", str(tmp_path / "none.mcap"), str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("usv log: [Errno 2] No such file or directory") == 2


def test_ctrl_c_in_a_tool_is_status_130_without_a_traceback(monkeypatch) -> None:
    def interrupted(argv: list[str]) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(status, "main", interrupted)
    assert cli.main(["status"]) == 130
