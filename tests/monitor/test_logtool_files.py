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
