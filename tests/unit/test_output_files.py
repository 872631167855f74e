"""``--record`` writes only to a new file, an empty one, or an earlier esp32emu recording.

A rerun of the same command replaces its own recording; a user's file, a directory or any
symlink at the path is refused, named in the error, and left as it was.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from esp32emu import Emulator
from esp32emu.record import RecordError, open_recorder, read_recording


def _record(path: Path, seconds: float = 0.05) -> None:
    emu = Emulator(seed=1)
    with open_recorder(path, emu):
        emu.run_for(seconds)


@pytest.mark.parametrize("suffix", [".jsonl", ".mcap"])
def test_a_rerun_replaces_its_own_recording(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"run{suffix}"
    _record(path, 0.5)
    first = path.stat().st_size
    _record(path, 0.05)
    assert 0 < path.stat().st_size < first  # replaced, not appended to
    assert next(iter(read_recording(path))).stream == "meta"


def test_an_empty_file_is_written_into(tmp_path: Path) -> None:
    path = tmp_path / "made-by-mktemp.jsonl"
    path.touch()
    _record(path)
    assert next(iter(read_recording(path))).stream == "meta"


@pytest.mark.parametrize(
    ("content", "what"),
    [
        (b"my notes\n", "a regular file"),
        (b'{"ts":0,"stream":"telemetry","t":0,"data":{}}\n', "a regular file"),
        (b"\x89MCAP0\r\n" + b"\x00" * 40, "a regular file"),
    ],
)
def test_a_file_esp32emu_did_not_write_is_refused_untouched(tmp_path: Path, content: bytes, what: str) -> None:
    path = tmp_path / ("x.mcap" if content.startswith(b"\x89") else "x.jsonl")
    path.write_bytes(content)
    with pytest.raises(
        RecordError, match=re.escape(f"--record {path}: {what} is already there and esp32emu did not write it")
    ):
        _record(path)
    assert path.read_bytes() == content


def test_a_symlink_is_never_followed_even_to_a_recording(tmp_path: Path) -> None:
    real = tmp_path / "real.jsonl"
    _record(real)
    before = real.read_bytes()
    link = tmp_path / "link.jsonl"
    link.symlink_to(real)
    with pytest.raises(RecordError, match=r"a symlink to .* is already there"):
        _record(link)
    assert real.read_bytes() == before and os.readlink(link) == str(real)


def test_a_missing_directory_is_named(tmp_path: Path) -> None:
    path = tmp_path / "no" / "such" / "x.jsonl"
    with pytest.raises(
        RecordError, match=re.escape(f"cannot create the file: no directory {tmp_path / 'no' / 'such'}")
    ):
        _record(path)
    assert not (tmp_path / "no").exists()


# ---------------------------------------------------------------------- --junit
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _scenario(tmp_path: Path, *extra: str) -> int:
    from esp32emu.scenario import main

    quick = tmp_path / "quick.toml"
    if not quick.exists():
        quick.write_text("[[step]]\nwait = 0.1\n")
    return main([str(quick), "--virtual", *extra])


def test_a_junit_directory_is_refused_before_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    reports = tmp_path / "reports"
    reports.mkdir()
    assert _scenario(tmp_path, "--junit", str(reports)) == 2
    out = capsys.readouterr()
    assert f"--junit {reports}: a directory is already there" in out.err and "Traceback" not in out.err
    assert "PASS" not in out.out  # refused before the board ran
    assert list(reports.iterdir()) == []


def test_a_junit_rerun_replaces_its_own_report_and_not_a_users_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    report = tmp_path / "out" / "junit.xml"  # the missing directory is created
    assert _scenario(tmp_path, "--junit", str(report)) == 0
    assert _scenario(tmp_path, "--junit", str(report)) == 0  # an earlier report of ours: replaced
    again = report.read_bytes()
    assert again.count(b"<testsuites ") == 1 and again.count(b"</testsuites>") == 1  # not appended to
    assert b'name="esp32emu"' in again[again.index(b"<testsuites ") : again.index(b">", again.index(b"<testsuites "))]
    mine = tmp_path / "mine.xml"
    mine.write_bytes(b"<?xml version='1.0'?>\n<testsuites name=\"pytest\"></testsuites>\n")
    capsys.readouterr()
    assert _scenario(tmp_path, "--junit", str(mine)) == 2
    assert "a regular file is already there and esp32emu did not write it" in capsys.readouterr().err
    assert mine.read_bytes().startswith(b"<?xml version='1.0'?>\n<testsuites name=\"pytest\">")


def test_a_scenario_record_in_a_missing_directory_is_exit_2_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = tmp_path / "no" / "x.jsonl"
    assert _scenario(tmp_path, "--record", str(rec)) == 2
    err = capsys.readouterr().err
    assert f"--record {rec}: cannot create the file: no directory {tmp_path / 'no'}" in err
    assert "Traceback" not in err


def test_replay_refuses_a_users_junit_file_before_replaying(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from esp32emu.replay import main

    rec = tmp_path / "run.jsonl"
    _record(rec, 0.5)
    mine = tmp_path / "notes.xml"
    mine.write_text("my notes\n")
    assert main([str(rec), "--junit", str(mine)]) == 2
    out = capsys.readouterr()
    assert f"--junit {mine}: a regular file is already there and esp32emu did not write it" in out.err
    assert "AGREE" not in out.out and mine.read_text() == "my notes\n"
