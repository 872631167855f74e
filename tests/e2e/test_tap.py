"""``esp32emu tap`` in front of real processes: a plain echo, socat, and a second esp32emu board."""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial

from esp32emu.record import read_recording
from esp32emu.transports.pty import baud_from_termios
from esp32emu.transports.tty_watch import NO_INOTIFY_ENV
from tests.e2e.conftest import BoardFactory
from tests.e2e.fsize import EFBIG, limited_python
from tests.e2e.tap_rig import TapProcess, jetson_session, patient_request, wait_calibrated, wait_path


class Echo:
    """A "board" that echoes every byte: a pty pair whose master side this thread serves."""

    def __init__(self) -> None:
        self.master, slave = os.openpty()
        self.path = os.ttyname(slave)
        import tty

        tty.setraw(slave)
        self._slave = slave  # kept open so the master never sees a hangup between clients
        self.bauds: list[int | None] = []
        self._stop = False
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while not self._stop:
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if ready:
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    return
                self.bauds.append(baud_from_termios(self.master))
                os.write(self.master, data)

    def say(self, data: bytes) -> None:
        os.write(self.master, data)

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=2)
        os.close(self.master)
        os.close(self._slave)


@pytest.fixture
def echo() -> Iterator[Echo]:
    e = Echo()
    yield e
    e.close()


def _read_until(port: serial.Serial, want: bytes, timeout: float = 10.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout
    while want not in got and time.monotonic() < deadline:
        got += port.read(4096)
    return got


@pytest.mark.parametrize("suffix", ["jsonl", "mcap"])
def test_echo_through_the_tap_both_ways_recorded_with_direction(tmp_path: Path, echo: Echo, suffix: str) -> None:
    tap = TapProcess(tmp_path, echo.path, record=f"rec.{suffix}")
    try:
        assert os.path.realpath(tap.link) == tap.port
        with serial.Serial(tap.link, 115200, timeout=0.05) as jetson:
            jetson.write(b"hello board\n")
            assert b"hello board\n" in _read_until(jetson, b"hello board\n")
    finally:
        assert tap.stop() == 0
    assert not os.path.lexists(tap.link), "the link is removed at exit"
    recs = list(read_recording(tap.record))  # type: ignore[arg-type]
    assert recs[0].stream == "meta" and recs[0].data["source"] == "tap"
    ins = "".join(r.data for r in recs if r.stream == "serial" and r.dir == "in")
    outs = "".join(r.data for r in recs if r.stream == "serial" and r.dir == "out")
    assert ins == "hello board\n" and outs == "hello board\n"
    assert [r.data["line"] if isinstance(r.data, dict) else r.data for r in recs if r.stream == "text"] == [
        "hello board"
    ]


def test_a_recording_that_cannot_be_written_stops_and_the_tap_forwards_on(tmp_path: Path, echo: Echo) -> None:
    limit = 8000
    tap = TapProcess(tmp_path, echo.path, python=limited_python(tmp_path, limit))
    try:
        with serial.Serial(tap.link, 115200, timeout=0.05) as jetson:
            for n in range(200):  # some 5 KB each way, recorded 3 times over: more than the file may hold
                jetson.write(b"line %03d of a long session\n" % n)
                assert b"line %03d" % n in _read_until(jetson, b"line %03d of a long session\n" % n)
            jetson.write(b"still forwarded\n")
            assert b"still forwarded\n" in _read_until(jetson, b"still forwarded\n")
    finally:
        assert tap.stop() == 0
    assert tap.stderr_text is not None
    assert [ln for ln in tap.stderr_text.splitlines() if "--record" in ln] == [
        f"esp32emu tap: --record {tap.record} stopped: {EFBIG}; the tap forwards on, "
        "and the file reads back up to the error"
    ]
    assert 0 < os.path.getsize(tap.record) <= limit  # type: ignore[arg-type]
    recs = list(read_recording(tap.record, warn=lambda _: None))  # type: ignore[arg-type]
    ins = "".join(r.data for r in recs if r.stream == "serial" and r.dir == "in")
    assert ins.startswith("line 000 of a long session\nline 001")


def test_baud_follows_the_jetson_and_a_plain_termios_client_works(tmp_path: Path, echo: Echo) -> None:
    import termios

    tap = TapProcess(tmp_path, echo.path)
    try:
        fd = os.open(tap.port, os.O_RDWR | os.O_NOCTTY)  # no pyserial: raw termios, like picocom
        try:
            attrs = termios.tcgetattr(fd)
            attrs[4] = attrs[5] = termios.B9600
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
            os.write(fd, b"x\n")
            got = b""
            deadline = time.monotonic() + 10
            while b"x\n" not in got and time.monotonic() < deadline:
                if select.select([fd], [], [], 0.1)[0]:
                    got += os.read(fd, 100)
            assert got == b"x\n"
        finally:
            os.close(fd)
        deadline = time.monotonic() + 15  # control records are flushed as they happen
        while '"state":"closed"' not in Path(tap.record).read_text():  # type: ignore[arg-type]
            assert time.monotonic() < deadline, "the client's close was never recorded"
            time.sleep(0.05)
    finally:
        tap.stop()
    assert echo.bauds and echo.bauds[-1] == 9600, "the board port was switched to the Jetson's baud"
    controls = [r.data for r in read_recording(tap.record) if r.stream == "control"]  # type: ignore[arg-type]
    assert {"action": "baud", "baud": 9600, "applied": True} in controls
    assert [c["state"] for c in controls if c["action"] == "client"][:2] == ["open", "closed"]
    # a pty has no modem lines: the tap tried (raise on open, drop on close) and says it did not take
    assert [(c["dtr"], c["rts"], c["applied"]) for c in controls if c["action"] == "modem"][:2] == [
        (True, True, False),
        (False, False, False),
    ]


def test_board_output_without_a_jetson_is_recorded_not_queued(tmp_path: Path, echo: Echo) -> None:
    tap = TapProcess(tmp_path, echo.path)
    try:
        echo.say(b"said to nobody\n")
        time.sleep(0.5)
        fd = os.open(tap.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)  # a reader that never flushes
        try:
            time.sleep(0.5)
            echo.say(b"now\n")
            got = b""
            deadline = time.monotonic() + 10
            while b"now\n" not in got and time.monotonic() < deadline:
                if select.select([fd], [], [], 0.1)[0]:
                    got += os.read(fd, 100)
            assert got == b"now\n", "no stale bytes from before the client opened"
        finally:
            os.close(fd)
    finally:
        tap.stop()
    outs = "".join(r.data for r in read_recording(tap.record) if r.stream == "serial" and r.dir == "out")  # type: ignore[arg-type]
    assert outs == "said to nobody\nnow\n"


@pytest.mark.skipif(shutil.which("socat") is None, reason="socat is installed by .ci/run")
def test_tap_in_front_of_socat(tmp_path: Path) -> None:
    board = str(tmp_path / "socat-board")
    socat = subprocess.Popen(["socat", f"PTY,link={board},raw,echo=0", "EXEC:cat"], stderr=subprocess.PIPE)
    try:
        wait_path(board)
        tap = TapProcess(tmp_path, board)
        try:
            with serial.Serial(tap.port, 115200, timeout=0.05) as jetson:
                for i in range(20):
                    jetson.write(f"C{i},0\n".encode())
                want = b"".join(f"C{i},0\n".encode() for i in range(20))
                assert _read_until(jetson, want) == want
        finally:
            assert tap.stop() == 0
    finally:
        socat.terminate()
        socat.wait(timeout=10)
        assert socat.stderr is not None
        socat.stderr.close()


def test_tap_cli_refuses_a_missing_port_cleanly(tmp_path: Path) -> None:
    rec = tmp_path / "never.jsonl"
    r = subprocess.run([sys.executable, "-m", "esp32emu", "tap", "--port", str(tmp_path / "nope"), "--pty",
                        "--record", str(rec)], capture_output=True, text=True, timeout=30)  # fmt: skip
    assert r.returncode == 2 and "cannot open" in r.stderr and "Traceback" not in r.stderr
    assert not rec.exists(), "nothing is created when the tap cannot start"
    r = subprocess.run([sys.executable, "-m", "esp32emu", "tap", "--pty"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "--port" in r.stderr


# ---------------------------------------------------------------------- in front of a board
def _replay(record: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "esp32emu", "replay", record, "--time-tol", "250", *args],
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def test_session_through_the_tap_replays_in_agreement_and_diverges_on_legacy(
    tmp_path: Path, start_board: BoardFactory
) -> None:
    board = start_board(seed=5)
    try:
        wait_calibrated(board)
        tap = TapProcess(tmp_path, board.link)
        try:
            jetson_session(tap.port)
        finally:
            tap.stop()
    finally:
        board.stop()
    assert tap.record is not None
    events = [r.data["ev"] for r in read_recording(tap.record) if r.stream == "event"]
    assert "armed" in events and "disarmed" in events, events

    same = _replay(tap.record, "--seed", "5")
    assert same.returncode == 0, same.stdout + same.stderr
    assert "AGREE" in same.stdout and "events       PASS" in same.stdout

    legacy = _replay(tap.record, "--seed", "5", "--profile", "legacy-rc-only", "--junit", str(tmp_path / "r.xml"))
    assert legacy.returncode == 1, legacy.stdout + legacy.stderr
    out = legacy.stdout
    assert "events       FAIL" in out and "real arming, emulator arm_refused why=rc_required" in out
    assert "real board" in out and "| emulator" in out, "a window of both sides"
    assert "motor gating FAIL" in out
    junit = (tmp_path / "r.xml").read_text()
    assert 'failures="4"' in junit and "arm_refused" in junit


def test_board_unplug_is_survived_and_recorded(tmp_path: Path, start_board: BoardFactory) -> None:
    board = start_board(seed=2)
    try:
        wait_calibrated(board)
        tap = TapProcess(tmp_path, board.link, "--reconnect-ms", "50")
        try:
            with serial.Serial(tap.port, 115200, timeout=0.1) as jetson:
                assert b'"st"' in _read_until(jetson, b'"st"')
                patient_request(board, "fault", name="hangup", params={"ms": 3000})
                # the board port is gone for 3 s (long enough for the H below to be said while it
                # is away, even by a test starved of CPU); then telemetry flows through the tap again
                time.sleep(0.3)
                jetson.write(b"H\n")  # said while the board is away: never reaches it
                time.sleep(0.7)
                jetson.reset_input_buffer()
                got = _read_until(jetson, b'"st"', timeout=15)
                assert b'"st"' in got, "traffic resumes through the same Jetson pty after the unplug"
        finally:
            assert tap.stop() == 0
    finally:
        board.stop()
    recs = list(read_recording(tap.record))  # type: ignore[arg-type]
    port = [(r.ts, r.data["state"]) for r in recs if r.stream == "control" and r.data.get("action") == "port"]
    assert [s for _, s in port][:2] == ["lost", "back"], port
    lost, back = port[0][0], port[1][0]  # the tap's wall clock: their order, not their distance
    assert any(r.stream == "telemetry" and r.ts > back for r in recs), "recording continues after the comeback"
    dropped = [r for r in recs if r.stream == "control" and r.data.get("action") == "dropped"]
    assert [d.data["data"] for d in dropped] == ["H\n"] and lost < dropped[0].ts < back
    assert not any(r.stream == "serial" and r.dir == "in" and lost < r.ts < back for r in recs)


def test_tap_recording_reads_like_an_emulator_recording(tmp_path: Path, start_board: BoardFactory) -> None:
    board = start_board(seed=1)
    try:
        wait_calibrated(board)
        tap = TapProcess(tmp_path, board.link)
        try:
            with serial.Serial(tap.port, 115200, timeout=0.1) as jetson:
                jetson.write(b"H\n")
                _read_until(jetson, b'"jetson"')
        finally:
            tap.stop()
    finally:
        board.stop()
    lines = Path(tap.record).read_text().splitlines()  # type: ignore[arg-type]
    first = json.loads(lines[0])
    assert first["stream"] == "meta" and first["data"]["format"] == "esp32emu-recording"
    tel = [json.loads(x) for x in lines if '"stream":"telemetry"' in x]
    assert tel and all(set(t) == {"ts", "stream", "t", "data"} and t["t"] == t["data"]["t"] for t in tel[:5])
    assert {"ev": "jetson", "link": "active"} in [r.data for r in read_recording(tap.record) if r.stream == "event"]  # type: ignore[arg-type]


# ---------------------------------------------------------------------- the Jetson side's client semantics
def _raw_read(fd: int, seconds: float) -> bytes:
    got = b""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if select.select([fd], [], [], 0.05)[0]:
            with contextlib.suppress(BlockingIOError):
                got += os.read(fd, 65536)
    return got


def _wait_recorded(tap: TapProcess, text: str, count: int, timeout: float = 30.0) -> None:
    """The tap has recorded ``text`` ``count`` times (control records are written as they happen)."""
    deadline = time.monotonic() + timeout
    while Path(tap.record).read_text().count(text) < count:  # type: ignore[arg-type]
        assert time.monotonic() < deadline, f"the tap never recorded {text} x{count}"
        time.sleep(0.02)


def _raw_read_until(fd: int, want: bytes, timeout: float = 30.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout
    while not got.endswith(want) and time.monotonic() < deadline:
        got += _raw_read(fd, 0.1)
    return got


def _tap_summary(tap: TapProcess) -> dict[str, int]:
    recs = [r.data for r in read_recording(tap.record) if r.stream == "control"]  # type: ignore[arg-type]
    stopped = [c for c in recs if c.get("action") == "tap" and c.get("state") == "stopped"]
    assert len(stopped) == 1, recs[-3:]
    return stopped[0]


@pytest.mark.parametrize("watch", ["inotify", "polling"])
def test_a_raw_client_reopening_gets_no_stale_line(
    tmp_path: Path, echo: Echo, watch: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A client that does not flush on open reads nothing the board said to the one before it,
    also where the tap's watch polls for opens and closes (no inotify: macOS)."""
    if watch == "polling":
        monkeypatch.setenv(NO_INOTIFY_ENV, "1")  # the tap inherits it
    tap = TapProcess(tmp_path, echo.path)
    try:
        fd = os.open(tap.link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)  # like a C program: no tcflush
        _wait_recorded(tap, '"state":"open"', 1)
        echo.say(b'{"ev":"estop","why":"jetson"}\n')  # the reply this client leaves unread
        _wait_recorded(tap, "estop", 1)  # it went to the client (the recording follows the write)
        os.close(fd)
        _wait_recorded(tap, '"state":"closed"', 1)
        fd = os.open(tap.link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            stale = _raw_read(fd, 0.5)  # reads at once, before anything new is said
            _wait_recorded(tap, '"state":"open"', 2)
            echo.say(b"fresh\n")
            fresh = _raw_read_until(fd, b"fresh\n")
        finally:
            os.close(fd)
    finally:
        assert tap.stop() == 0
    assert stale == b"", "a line from the previous session reached the next opener"
    assert fresh == b"fresh\n", "the reopened client still hears the board"
    said_polling = "esp32emu tap: pty: ESP32EMU_NO_INOTIFY is set; clients are noticed by looking every 50 ms"
    assert (said_polling in (tap.stderr_text or "")) is (watch == "polling")
    summary = _tap_summary(tap)
    assert summary["stale_flushed_bytes"] == len(b'{"ev":"estop","why":"jetson"}\n')
    controls = [r.data for r in read_recording(tap.record) if r.stream == "control"]  # type: ignore[arg-type]
    assert [c["state"] for c in controls if c["action"] == "client"] == ["open", "closed", "open", "closed"]


def test_an_open_and_close_beside_the_jetson_leaves_it_connected(tmp_path: Path, echo: Echo) -> None:
    """``stty -F`` beside a Jetson client (opened as it starts, closed after): the client stays
    connected and hears the board; counting inotify events took it for gone."""
    tap = TapProcess(tmp_path, echo.path)
    try:
        for cycle in range(5):
            stty = os.open(tap.port, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
            fd = os.open(tap.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            os.close(stty)
            try:
                _wait_recorded(tap, '"state":"open"', cycle + 1)
                echo.say(b"to the client %d\n" % cycle)
                heard = _raw_read_until(fd, b"to the client %d\n" % cycle, timeout=10)
            finally:
                os.close(fd)
            assert heard.endswith(b"to the client %d\n" % cycle), (cycle, heard)
            _wait_recorded(tap, '"state":"closed"', cycle + 1)
    finally:
        assert tap.stop() == 0
    controls = [r.data for r in read_recording(tap.record) if r.stream == "control"]  # type: ignore[arg-type]
    assert [c["state"] for c in controls if c["action"] == "client"] == ["open", "closed"] * 5


def test_a_stalled_client_then_reading_sees_only_whole_lines_dropped_ones_counted(tmp_path: Path, echo: Echo) -> None:
    """The board talks 300 KB while the Jetson reads nothing; then it reads: whole lines only."""
    tap = TapProcess(tmp_path, echo.path)
    lines = [json.dumps({"t": i, "st": "DISARMED", "pad": "x" * (40 + i % 37)}).encode() + b"\n" for i in range(3000)]
    try:
        fd = os.open(tap.link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            _wait_recorded(tap, '"state":"open"', 1)
            blob = b"".join(lines)
            for i in range(0, len(blob), 997):  # chunks cut mid-line, as a UART delivers them
                echo.say(blob[i : i + 997])
                time.sleep(0.0005)
            time.sleep(1.0)
            got = _raw_read(fd, 2.0)  # the stall is over
            echo.say(b'{"t":99999,"st":"DISARMED"}\n')
            got += _raw_read_until(fd, b'{"t":99999,"st":"DISARMED"}\n')
        finally:
            os.close(fd)
    finally:
        assert tap.stop() == 0
    received = got.split(b"\n")
    assert received[-1] == b"", "the last byte read ends a line"
    received = received[:-1]
    bad = [r for r in received if r + b"\n" not in lines and r != b'{"t":99999,"st":"DISARMED"}']
    assert not bad, bad[:3]
    assert received[-1] == b'{"t":99999,"st":"DISARMED"}', "lines after the stall arrive"
    ts = [json.loads(r)["t"] for r in received[:-1]]
    assert ts == sorted(ts) and len(ts) < len(lines), "some lines were dropped, the rest in order"
    summary = _tap_summary(tap)
    assert summary["out_stall_lines"] == len(lines) - len(ts), "every dropped line is counted"
    assert summary["out_stall_bytes"] == sum(len(x) for x in lines) - sum(len(r) + 1 for r in received[:-1])
    assert tap.stderr_text is not None and f"dropped {summary['out_stall_lines']} whole lines" in tap.stderr_text
