"""`usv log` on files that are not what it expects: an answer and an exit status, no traceback,
and nothing left behind that a retry would trip over (found by the audit of the log tools)."""

from __future__ import annotations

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
