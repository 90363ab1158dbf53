"""What ``auvmj campaign`` writes into ``--out`` is whole or absent: a disk that fills while the
report is written stops with one line naming the file, and leaves no half-written file behind."""

from __future__ import annotations

from conftest import one_error_line

from auvmj.cli import main

TINY = """
[campaign]
name = "tiny"
controllers = ["pd_i", "i_1st"]
samples = 1
seed = 1
[base]
mode = "realistic"
duration_s = 2.0
[axes]
"servo.lag_s" = [0.05, 0.1]
[criteria]
overshoot_pct = { max = 5.0 }
"""
PNG_END = b"IEND\xaeB`\x82"


def test_a_full_disk_during_the_report_leaves_only_whole_files(tmp_path, full_disk, monkeypatch, capsys):
    # 64 KiB hold the rows, the summary and the first figure, not the second. In this process (what
    # is written is the question, not the process; tests/test_cli.py has the exit status of a real one).
    (tmp_path / "tiny.toml").write_text(TINY)
    monkeypatch.chdir(tmp_path)
    assert main(["campaign", "tiny.toml", "--out", "small/c", "--workers", "1"]) == 2
    line = one_error_line(capsys.readouterr().err, "campaign")
    assert "No space left on device" in line and "small/c/" in line, line
    out = full_disk / "c"
    assert (out / "summary.json").is_file()
    assert sorted(p.name for p in out.rglob(".*")) == []  # no temporary file left
    for png in out.glob("*.png"):
        assert png.read_bytes().endswith(PNG_END), f"{png.name} is half-written"
