"""Start the real ``esp32emu`` daemon as a subprocess and talk to it like a Jetson."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import serial

from esp32emu.control.client import ControlClient

#: How much longer than a board-time timeout a wait may take on the wall clock.
WALL_MARGIN = 4.0


class Daemon:
    """A running ``esp32emu --pty`` with its control socket and link in ``tmp``."""

    def __init__(self, tmp: Path, *args: str, seed: int = 1) -> None:
        self.control = str(tmp / "c.sock")
        self.link = str(tmp / "esp32")
        cmd = [sys.executable, "-m", "esp32emu", "--pty", "--control", self.control, "--link", self.link,
               "--seed", str(seed), *args]  # fmt: skip
        self.started = time.monotonic()
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.port = self.proc.stdout.readline().strip()
        self.startup_s = time.monotonic() - self.started
        assert self.port.startswith("/dev/pts/"), (
            self.port,
            self.proc.stderr.read() if self.proc.stderr else "",
        )

    def ctl(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "esp32emu", "ctl", "--control", self.control, *args],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        with ControlClient(self.control) as client:
            return client.request(cmd, **fields)

    def state(self) -> dict[str, Any]:
        state: dict[str, Any] = self.request("state")["state"]
        return state

    def wait_state(self, pred: Callable[[dict[str, Any]], bool], timeout: float = 10.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            s = self.state()
            if pred(s):
                return s
            if time.monotonic() > deadline:
                raise AssertionError(f"state never matched; last: {s}")
            time.sleep(0.02)

    def open(self, baud: int = 115200, **kw: Any) -> serial.Serial:
        return serial.Serial(self.port, baud, timeout=kw.pop("timeout", 0.2), **kw)

    def stop(self, sig: int = signal.SIGTERM) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError("daemon did not stop on signal") from None
        finally:
            for stream in (self.proc.stdout, self.proc.stderr):
                if stream is not None:
                    stream.close()


def lines(port: serial.Serial, timeout: float, keepalive: bytes = b"") -> Iterator[dict[str, Any] | str]:
    """Decoded lines (JSON objects, or text) until ``timeout`` seconds pass.

    ``keepalive`` is written every 0.2 s meanwhile (a Jetson's heartbeat).
    """
    deadline = time.monotonic() + timeout
    next_beat = 0.0
    while time.monotonic() < deadline:
        if keepalive and time.monotonic() >= next_beat:
            port.write(keepalive)
            next_beat = time.monotonic() + 0.2
        raw = port.readline()
        if not raw:
            continue
        text = raw.decode("ascii", "replace").strip()
        if text.startswith("{"):
            try:
                yield json.loads(text)
                continue
            except ValueError:
                pass
        yield text


def wait_line(
    port: serial.Serial,
    pred: Callable[[dict[str, Any]], bool],
    timeout: float = 5.0,
    keepalive: bytes = b"H\n",
) -> dict[str, Any]:
    """The first JSON line matching ``pred``; fails with what was seen. Heartbeats meanwhile.

    ``timeout`` is what the board needs; the wait lasts ``WALL_MARGIN`` times as long on the
    wall clock, since a board starved of CPU on a loaded CI machine runs late. A match returns
    at once, so the margin costs time only when the test fails.
    """
    limit = timeout * WALL_MARGIN
    seen: list[Any] = []
    for item in lines(port, limit, keepalive):
        if isinstance(item, dict) and pred(item):
            return item
        seen.append(item)
    raise AssertionError(f"no matching line within {limit}s ({timeout}s x {WALL_MARGIN:g}); last lines: {seen[-8:]}")


def ev(name: str, **fields: Any) -> Callable[[dict[str, Any]], bool]:
    """Predicate: an event called ``name`` with these fields."""
    return lambda d: d.get("ev") == name and all(d.get(k) == v for k, v in fields.items())


def tel(**fields: Any) -> Callable[[dict[str, Any]], bool]:
    """Predicate: a telemetry line with these field values."""
    return lambda d: "st" in d and all(d.get(k) == v for k, v in fields.items())


def process_cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks
