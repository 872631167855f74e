"""A write error on ``--record`` or ``--log`` stops that file, never the board.

A full disk, a file size limit, an I/O error or a file removed while it is written: the board
keeps serving its port and its control socket, the file stops with one line on stderr, ``ctl
state``'s ``files`` says so and a ``file_stopped`` message goes out on the control stream; the
file keeps what was written before the error and reads back up to there.

Write errors are made with ``RLIMIT_FSIZE`` in the daemon (:mod:`tests.e2e.fsize`: ``EFBIG`` once
the file reaches the limit, any user, any filesystem) and, for root, with a real full
filesystem (a small tmpfs).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from esp32emu.control.client import ControlClient
from esp32emu.errors import ControlError
from esp32emu.record import read_recording
from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory
from tests.e2e.fsize import EFBIG, limited_python

pytestmark = pytest.mark.e2e

ENOSPC = "No space left on device (ENOSPC)"


class _Client:
    """A Jetson-like client on the pty that reads every line, in a thread of its own (so the
    test's requests and stalls never keep it from reading), and the board times ``t`` of the
    telemetry it got."""

    def __init__(self, port: str, state: Callable[[], dict[str, Any]]) -> None:
        import serial

        self._state = state
        self._dropped0 = state()["serial"]["tx_stall_lines"]
        self.port = serial.Serial(port, 115200, timeout=0.1)
        self.ts: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            raw = self.port.readline()
            if raw.startswith(b'{"t":'):
                self.ts.append(json.loads(raw)["t"])

    def until(self, done: Callable[[], object], *, after: int, timeout: float = 60.0) -> None:
        """Read until ``done()`` holds, then ``after`` telemetry lines more (the generous
        ``timeout`` only ends a wait that would hang)."""
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, f"waited {timeout} s; telemetry so far: {self.ts[-5:]}"
            time.sleep(0.05)
        want = len(self.ts) + after
        while len(self.ts) < want:
            assert time.monotonic() < deadline, f"waited {timeout} s; telemetry so far: {self.ts[-5:]}"
            time.sleep(0.02)

    def assert_continuous(self) -> None:
        """Every line the board sent is here, 20 ms of board time apart (a host stall pauses the
        board's clock, so it shows up as no gap here either), but for lines the port itself
        counts as dropped because this client was not reading (a host so loaded that the test
        process got no CPU for seconds): a write error loses none, and never resets the board."""
        ts = list(self.ts)
        steps = [b - a for a, b in itertools.pairwise(ts)]
        assert all(step > 0 and step % 20 == 0 for step in steps), f"telemetry steps {sorted(set(steps))}"
        lost = sum(step // 20 - 1 for step in steps)
        dropped = self._state()["serial"]["tx_stall_lines"] - self._dropped0
        assert lost <= dropped, f"{lost} telemetry lines lost over {len(ts)}, the port dropped {dropped}"

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.port.close()


@contextlib.contextmanager
def _client(port: str, state: Callable[[], dict[str, Any]]) -> Iterator[_Client]:
    client = _Client(port, state)
    try:
        yield client
    finally:
        client.close()


def _stops(board: BoardHandle, name: str) -> list[dict[str, Any]]:
    return [c for c in board.control_log if c.get("action") == "file_stopped" and c.get("file") == name]


def _open_files(pid: int) -> list[str]:
    out = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        with contextlib.suppress(OSError):
            out.append(os.readlink(f"/proc/{pid}/fd/{fd}"))
    return out


@pytest.mark.parametrize(("suffix", "limit"), [(".jsonl", 60_000), (".mcap", 12_000)])
def test_a_recording_that_cannot_be_written_stops_and_the_board_serves_on(
    tmp_path: Path, start_board: BoardFactory, suffix: str, limit: int
) -> None:
    rec = tmp_path / f"run{suffix}"
    d = start_board(python=limited_python(tmp_path, limit), record=rec)
    with _client(d.port, d.state) as client:
        client.until(lambda: _stops(d, "record"), after=100)
        client.assert_continuous()  # across the write error: no line lost, the board never paused
    (stop,) = _stops(d, "record")
    assert stop == {"action": "file_stopped", "file": "record", "path": str(rec), "error": EFBIG}
    state = d.state()
    entry = state["files"]["record"]
    assert (entry["state"], entry["error"], entry["path"]) == ("stopped", EFBIG, str(rec))
    assert 0 < entry["stopped_at_ms"] <= state["uptime_ms"]
    assert d.request("ping")["pong"] is True  # the control socket serves on
    assert d.proc is not None and not any(p.startswith(str(rec)) for p in _open_files(d.proc.pid))
    size = rec.stat().st_size
    assert 0 < size <= limit
    lines = [ln for ln in d.stderr_text().splitlines() if "--record" in ln]
    assert lines == [
        f"esp32emu: --record {rec} stopped: {EFBIG}; the board serves on, and the file reads back up to the error"
    ]
    warnings: list[str] = []
    recs = list(read_recording(rec, warn=warnings.append))
    assert recs[0].stream == "meta"
    assert len(warnings) <= 1 and all("a full disk" in w for w in warnings), warnings  # stops early, or at a line end
    telemetry = [r for r in recs if r.stream == "telemetry"]
    assert len(telemetry) >= 10  # what was on disk before the error
    assert telemetry[-1].ts <= entry["stopped_at_ms"]
    assert telemetry[-1].ts >= entry["stopped_at_ms"] - 1500  # lost at most the unflushed half second
    assert d.stop() == 0
    assert rec.stat().st_size == size  # nothing written after the error, not even at exit


def test_a_recording_removed_while_it_is_written_stops(start_board: BoardFactory, tmp_path: Path) -> None:
    """Removed: no directory entry leads to the file any more (``rm``, or another file moved
    over it). Writing on would fill the disk with data nobody can reach, so the recorder stops
    and closes the file (its space is freed); a file only renamed is still written."""
    rec, moved = tmp_path / "run.jsonl", tmp_path / "kept.jsonl"
    d = start_board(record=rec)
    d.wait_for(lambda _: any(t["t"] >= 500 for t in d.telemetry), timeout=30)
    assert d.state()["files"]["record"] == {"path": str(rec), "state": "writing", "error": None}
    os.rename(rec, moved)
    size = moved.stat().st_size
    d.wait_for(lambda _: moved.stat().st_size > size + 1000, timeout=30)  # a rename: written on
    assert not _stops(d, "record")
    os.unlink(moved)
    d.wait_for(lambda _: _stops(d, "record"), timeout=30)
    (stop,) = _stops(d, "record")
    assert stop["error"] == "the file was removed (no directory entry leads to it any more)"
    assert d.proc is not None
    assert not [p for p in _open_files(d.proc.pid) if p.startswith(str(moved))]  # closed: the disk space is free
    assert d.state()["files"]["record"]["state"] == "stopped"
    t0 = d.telemetry[-1]["t"]
    d.wait_for(lambda _: d.telemetry[-1]["t"] >= t0 + 1000, timeout=30)  # the board runs on
    assert d.stop() == 0


# ---------------------------------------------------------------------- --log
class _Detached:
    """A daemon started as ``PORT=$(esp32emu --pty --log LOG | head -1)`` starts it: detached."""

    def __init__(self, tmp_path: Path, log: Path, *, python: str = sys.executable, record: Path | None = None):
        self.control, self.link, self.log = tmp_path / "c.sock", tmp_path / "esp32", log
        cmd = [python, "-m", "esp32emu", "--pty", "--control", str(self.control), "--link", str(self.link)]
        cmd += ["--log", str(log), *(["--record", str(record)] if record else [])]
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        assert proc.stdout is not None
        self.port = proc.stdout.readline().decode().strip()
        proc.stdout.close()  # the reader of the port line has gone: the daemon detaches
        assert proc.wait(timeout=30) == 0 and self.port.startswith("/dev/pts/")
        self.pid = self._detached_pid()

    def _detached_pid(self) -> int:
        deadline = time.monotonic() + 30
        while True:
            text = self.log.read_text() if self.log.exists() else ""
            if "(pid " in text:
                return int(text.split("(pid ")[1].split(")")[0])
            assert time.monotonic() < deadline, f"no 'detached' line in {self.log}: {text!r}"
            time.sleep(0.05)

    def state(self) -> dict[str, Any]:
        with ControlClient(str(self.control)) as c:
            return c.request("state")["state"]

    def control_history(self) -> list[dict[str, Any]]:
        with ControlClient(str(self.control)) as c:
            reply = c.subscribe(["control"], history=True)
            messages = c.messages()
            return [next(messages)["data"] for _ in range(reply["history"]["replayed"])]

    def stall(self) -> None:
        """Stop the daemon for 0.25 s: a host stall (over the profile's 100 ms), which it
        reports in one line (to the log)."""
        os.kill(self.pid, signal.SIGSTOP)
        time.sleep(0.25)
        os.kill(self.pid, signal.SIGCONT)

    def shutdown(self) -> None:
        with contextlib.suppress(ControlError), ControlClient(str(self.control)) as c:
            c.request("shutdown")
        deadline = time.monotonic() + 20
        while os.path.exists(f"/proc/{self.pid}") and time.monotonic() < deadline:
            time.sleep(0.05)
        if os.path.exists(f"/proc/{self.pid}"):
            os.kill(self.pid, signal.SIGKILL)
            raise AssertionError("the detached daemon did not stop on shutdown")


@contextlib.contextmanager
def _detached(tmp_path: Path, log: Path, **kw: Any) -> Iterator[_Detached]:
    d = _Detached(tmp_path, log, **kw)
    try:
        yield d
    finally:
        d.shutdown()


def _log_stopped_within(d: _Detached, error: str) -> None:
    """Read the port until the log stops, stalling the daemon every 0.2 s meanwhile (each stall
    is one line for the log); the telemetry read on the way must be continuous."""
    with _client(d.port, d.state) as client:
        stalls = 0

        def stopped() -> bool:
            nonlocal stalls
            if d.state().get("files", {}).get("log", {}).get("state") == "stopped":
                return True
            stalls += 1
            assert stalls <= 100, f"the log never stopped: {d.state()['files']}"
            d.stall()
            time.sleep(0.2)
            return False

        client.until(stopped, after=50)
        client.assert_continuous()
    entry = d.state()["files"]["log"]
    assert (entry["state"], entry["error"], entry["path"]) == ("stopped", error, str(d.log))


def test_a_log_that_cannot_be_written_stops_and_the_board_serves_on(tmp_path: Path) -> None:
    log = tmp_path / "daemon.log"
    log.write_text("an earlier run's line\n")  # a log is appended to
    limit = len(log.read_bytes()) + 120  # room for the 'detached' line, not for a stall report
    with _detached(tmp_path, log, python=limited_python(tmp_path, limit)) as d:
        _log_stopped_within(d, EFBIG)
        history = d.control_history()
        assert {"action": "file_stopped", "file": "log", "path": str(log), "error": EFBIG} in history
        assert os.readlink(f"/proc/{d.pid}/fd/2") == os.devnull  # the log is let go of
        assert str(log) not in _open_files(d.pid)
        d.stall()  # a message after the stop is dropped, not an error
        assert d.state()["files"]["log"]["state"] == "stopped"
    text = log.read_bytes()
    assert text.startswith(b"an earlier run's line\nesp32emu: detached (pid ") and len(text) <= limit


ROOT_ONLY = "mounts a tmpfs, which needs root (CI runs as root); the RLIMIT_FSIZE tests cover every user"


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path]:
    """A 512 KiB tmpfs, filled but for 40 KiB: a disk that fills within seconds of recording."""
    if os.geteuid() != 0:
        pytest.skip(ROOT_ONLY)
    mnt = tmp_path / "disk"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if res.returncode != 0:
        pytest.fail(f"running as root, but cannot mount a tmpfs to fill: {res.stderr.strip()}")
    try:
        (mnt / "filler").write_bytes(b"\0" * (512 - 40) * 1024)
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=True)


@pytest.mark.root
def test_a_full_disk_stops_the_recording_and_the_log_and_the_board_serves_on(tmp_path: Path, full_disk: Path) -> None:
    rec, log = full_disk / "run.jsonl", full_disk / "daemon.log"
    # tmpfs gives a file its space a page at a time: an earlier run's log that ends just short
    # of a page boundary leaves no room past the 'detached' line (at most 63 bytes), so the
    # first message after the disk filled up needs space that is not there
    log.write_bytes(b"x" * (os.sysconf("SC_PAGE_SIZE") - 64 - 1) + b"\n")
    with _detached(tmp_path, log, record=rec) as d:
        _log_stopped_within(d, ENOSPC)  # the recording fills the disk; the next log line does not fit
        files = d.state()["files"]
        assert (files["record"]["state"], files["record"]["error"]) == ("stopped", ENOSPC)
        stops = [m for m in d.control_history() if m.get("action") == "file_stopped"]
        assert [(m["file"], m["error"]) for m in stops] == [("record", ENOSPC), ("log", ENOSPC)]
        assert not [p for p in _open_files(d.pid) if p.startswith(str(full_disk))]
    warnings: list[str] = []
    recs = list(read_recording(rec, warn=warnings.append))
    assert recs[0].stream == "meta" and sum(r.stream == "telemetry" for r in recs) >= 10
    assert b"\nesp32emu: detached (pid " in log.read_bytes()
