"""A tap subprocess in front of some port, and a scripted Jetson session through it.

The tap is its own program (``esp32emu tap``), so it is started here; the board behind it is
a :class:`~esp32emu.testing.BoardHandle`.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import serial

from esp32emu.testing import BoardHandle


class TapProcess:
    """``esp32emu tap --port PORT --pty --link tmp/jetson --record FILE`` as a child process."""

    def __init__(
        self, tmp: Path, port: str, *args: str, record: str | None = "rec.jsonl", python: str = sys.executable
    ) -> None:
        self.link = str(tmp / "jetson")
        self.record = str(tmp / record) if record else None
        cmd = [python, "-m", "esp32emu", "tap", "--port", port, "--pty", "--link", self.link, *args]
        if self.record:
            cmd += ["--record", self.record]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.port = self.proc.stdout.readline().strip()
        assert self.port.startswith("/dev/pts/"), (self.port, self.proc.stderr.read() if self.proc.stderr else "")
        #: Everything the tap printed on stderr, once :meth:`stop` has returned.
        self.stderr_text: str | None = None

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            code = self.proc.wait(timeout=15)
            if self.proc.stderr is not None and self.stderr_text is None:
                self.stderr_text = self.proc.stderr.read()
            return code
        finally:
            for stream in (self.proc.stdout, self.proc.stderr):
                if stream is not None:
                    stream.close()


def jetson_session(port: str, *, legacy_safe: bool = False) -> None:
    """Heartbeats, arm, drive, disarm and one bad line: what a Jetson stack does in 4 s."""
    s = serial.Serial(port, 115200, timeout=0.05)

    def run(seconds: float, line: bytes = b"H\n", every: float = 0.1) -> None:
        end = time.monotonic() + seconds
        nxt = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= nxt:
                s.write(line)
                nxt = time.monotonic() + every
            s.read(4096)

    try:
        run(0.5)
        s.write(b"A\n")
        run(1.0)
        run(1.2, b"C300,0\n")
        s.write(b"D\n")
        run(0.5)
        s.write(b"X\n")
        run(0.3)
    finally:
        s.close()


def patient_request(board: BoardHandle, cmd: str, **fields: Any) -> dict[str, Any]:
    """One control request with a timeout a loaded machine can meet (the handle allows 60 s).

    Safe from a helper thread: the handle serialises its requests.
    """
    return board.request(cmd, **fields)


def wait_calibrated(board: BoardHandle, timeout: float = 60.0) -> None:
    """The board daemon has finished its IMU calibration (patient: a loaded machine is slow)."""
    from esp32emu.errors import ControlError

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if board.state()["cal"] == 1:
                return
        except ControlError:
            pass
        time.sleep(0.1)
    raise AssertionError("the board never finished calibrating")


def wait_path(path: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not os.path.exists(path):
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.02)
