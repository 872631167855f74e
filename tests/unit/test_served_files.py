"""A write error ends one file, never its writer: the daemon's message stream and the recorder.

``/dev/full`` fails every write with ``ENOSPC``; a removed file is one ``unlink`` away. The
daemon end to end (a full tmpfs, ``RLIMIT_FSIZE``) is in tests/e2e/test_write_errors.py.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

import pytest

from esp32emu import Emulator
from esp32emu.record import Recorder, RecordWriteError, open_recorder, read_recording
from esp32emu.served_files import REMOVED, MessageStream, ServedFiles, write_error_text


def test_the_message_stream_writes_whole_lines(tmp_path: Path) -> None:
    path = tmp_path / "log"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    try:
        out = MessageStream(fd)
        print("one", "line", file=out)
        out.write("half ")
        assert path.read_text() == "one line\n"  # print writes "one line" and "\n" apart: one write
        out.write("and the rest\nand a tail")
        assert path.read_text() == "one line\nhalf and the rest\n"
        out.flush()
        assert path.read_text() == "one line\nhalf and the rest\nand a tail"
    finally:
        os.close(fd)


def test_a_write_error_ends_the_message_stream_once_and_raises_nothing() -> None:
    fd = os.open("/dev/full", os.O_WRONLY)
    try:
        errors: list[str] = []
        out = MessageStream(fd)
        out.on_error = errors.append
        print("esp32emu: host stalled 412 ms", file=out, flush=True)
        assert errors == ["No space left on device (ENOSPC)"] and out.dead
        assert out.write("more\n") == 5  # accepted and dropped: whoever prints carries on
        print("and more", file=out, flush=True)
        assert errors == ["No space left on device (ENOSPC)"]
    finally:
        os.close(fd)


def test_without_a_handler_the_stream_ends_in_silence() -> None:
    fd = os.open("/dev/full", os.O_WRONLY)
    try:
        out = MessageStream(fd)
        print("lost", file=out, flush=True)
        assert out.dead
    finally:
        os.close(fd)


def test_a_removed_log_ends_at_the_next_line_or_check(tmp_path: Path) -> None:
    for when in ("write", "check"):
        path = tmp_path / f"log-{when}"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        try:
            errors: list[str] = []
            out = MessageStream(fd)
            out.watch_removal, out.on_error = True, errors.append
            print("kept", file=out)
            out.check()
            assert errors == []
            text = path.read_text()
            os.unlink(path)
            if when == "write":
                print("lost", file=out)
            else:
                out.check()
            assert errors == [REMOVED] and text == "kept\n"
        finally:
            os.close(fd)


def test_write_errors_are_named_by_their_words_and_errno() -> None:
    assert write_error_text(OSError(27, "File too large")) == "File too large (EFBIG)"
    assert write_error_text(OSError(5, "Input/output error")) == "Input/output error (EIO)"


def _removed_mid_recording(
    tmp_path: Path, on_error: Callable[[str], None] | None = None
) -> tuple[Emulator, Path, Recorder]:
    path = tmp_path / "run.jsonl"
    emu = Emulator(seed=1)
    rec = open_recorder(path, emu, on_error=on_error)
    emu.run_for(0.5)
    os.unlink(path)
    return emu, path, rec


def test_a_recorder_without_a_handler_raises_the_write_error(tmp_path: Path) -> None:
    emu, path, _rec = _removed_mid_recording(tmp_path)
    with pytest.raises(RecordWriteError, match=re.escape(f"--record {path}: {REMOVED}")):
        emu.hold(10)  # a control record is written at once, and the flush finds the file gone


def test_a_recorder_with_a_handler_stops_and_the_board_runs_on(tmp_path: Path) -> None:
    errors: list[str] = []
    emu, _path, rec = _removed_mid_recording(tmp_path, on_error=errors.append)
    emu.hold(10)
    assert errors == [REMOVED] and rec.error == REMOVED
    count, t0 = rec.count, emu.board_ms
    emu.run_for(1.0)
    emu.release()
    assert emu.board_ms == t0 + 1000 and rec.count == count and errors == [REMOVED]
    rec.close()
    assert errors == [REMOVED]  # closing a stopped recorder writes nothing and says nothing more


def test_served_files_says_a_stop_once_on_the_control_stream_and_in_state(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    emu = Emulator(seed=1)
    emu.keep_outputs = True
    files = ServedFiles(emu)
    files.add("record", "run.jsonl")
    assert emu.state()["files"] == {"record": {"path": "run.jsonl", "state": "writing", "error": None}}
    emu.run_for(0.2)
    files.stopped("record", "No space left on device (ENOSPC)")
    files.stopped("record", "Input/output error (EIO)")  # a second error of a stopped file is no news
    stops = [e.data for e in emu.outputs if e.kind == "control"]
    assert stops == [
        {"action": "file_stopped", "file": "record", "path": "run.jsonl", "error": "No space left on device (ENOSPC)"}
    ]
    entry = emu.state()["files"]["record"]
    assert entry == {"path": "run.jsonl", "state": "stopped", "error": "No space left on device (ENOSPC)",
                     "stopped_at_ms": emu.now_ms}  # fmt: skip
    assert capsys.readouterr().err.splitlines() == [
        "esp32emu: --record run.jsonl stopped: No space left on device (ENOSPC); "
        "the board serves on, and the file reads back up to the error"
    ]


def test_a_recording_stops_only_when_its_last_name_is_removed(tmp_path: Path) -> None:
    path, kept = tmp_path / "run.jsonl", tmp_path / "kept.jsonl"
    emu = Emulator(seed=1)
    errors: list[str] = []
    rec = open_recorder(path, emu, on_error=errors.append)
    emu.run_for(0.5)
    os.link(path, kept)  # a second name (as a rename leaves one): still reachable, so written on
    os.unlink(path)
    emu.hold(5)
    assert errors == []
    assert [r.data["action"] for r in read_recording(kept) if r.stream == "control"] == ["hold"]
    os.unlink(kept)
    emu.release()
    assert errors == [REMOVED]
    rec.close()
