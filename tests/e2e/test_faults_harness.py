"""Harness for end-to-end fault and control-plane tests: a real daemon, a pyserial "Jetson".

The daemon is the shipped :class:`~esp32emu.testing.BoardHandle` (``esp32emu --pty`` as a
subprocess, its stderr in a file); it is terminated at the end of the block, which then checks
that it exited 0 and removed its link and control socket, so a test that leaks fails. The
Jetson side is a pyserial client read by a thread that timestamps every line, because the
assertions are about what a client on the port sees, and when.

The module is named ``test_*`` only so it falls under the fault-test ownership glob; it holds a
couple of self-checks of the harness itself. ``tests/tui`` imports it too.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import serial

from esp32emu.control.client import ControlClient
from esp32emu.testing import BoardHandle
from tests.e2e.wire import WALL_MARGIN

__all__ = ["ESP32EMU", "Jetson", "Line", "StreamTap", "calibrated_board", "start_daemon"]

ESP32EMU = str(Path(sys.executable).with_name("esp32emu"))


@dataclass(frozen=True)
class Line:
    """One line the Jetson received, with its arrival time (``time.monotonic``)."""

    t: float
    raw: bytes
    msg: dict[str, Any] | None

    @property
    def ev(self) -> str | None:
        return None if self.msg is None else self.msg.get("ev")


@contextlib.contextmanager
def start_daemon(
    *, seed: int = 1, extra: tuple[str, ...] = (), control: str | None = None, watch: bool = False
) -> Iterator[BoardHandle]:
    """A board for the block; fails if the daemon exits unclean or leaves its link or socket.

    ``extra`` are raw daemon flags; ``control`` a socket path of its own (a restart on the same
    path). No stream subscription by default: these tests watch the port through a
    :class:`Jetson` and the control streams through a :class:`StreamTap`, and some count the
    daemon's sockets or measure its CPU, which the handle's own subscriber would add to.
    """
    board = BoardHandle(seed=seed, args=extra, control=control, watch=watch).start()
    try:
        yield board
    finally:
        rc = board.stop()
        board.close()
        assert rc == 0, f"daemon exit status {rc}: {board.stderr_text()[-2000:]}"
        assert not board.leftover_paths, f"daemon left {board.leftover_paths} behind"


@contextlib.contextmanager
def calibrated_board(*, seed: int) -> Iterator[tuple[BoardHandle, Jetson]]:
    """A daemon whose calibration is done, and a Jetson on its port."""
    with start_daemon(seed=seed) as d:
        j = Jetson(d.port)
        try:
            j.wait_state("DISARMED", 10)
            yield d, j
        finally:
            j.close()


class Jetson:
    """A pyserial client on the board's port; a thread timestamps every received line."""

    def __init__(self, port: str, *, baud: int = 115200) -> None:
        self.port = port
        self.baud = baud
        self.lines: list[Line] = []
        self.error: BaseException | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.ser = serial.Serial(port, baud, timeout=0.05)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        buf = b""
        ser = self.ser
        while not self._stop.is_set():
            try:
                chunk = ser.read(ser.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                self.error = exc
                return
            if not chunk:
                continue
            now = time.monotonic()
            buf += chunk
            while b"\n" in buf:
                raw, _, buf = buf.partition(b"\n")
                msg: dict[str, Any] | None = None
                if raw.startswith(b"{"):
                    with contextlib.suppress(ValueError):
                        parsed = json.loads(raw)
                        msg = parsed if isinstance(parsed, dict) else None
                with self._lock:
                    self.lines.append(Line(now, raw, msg))

    def send(self, line: str) -> None:
        self.ser.write(line.encode() + b"\n")
        self.ser.flush()

    def mark(self) -> int:
        with self._lock:
            return len(self.lines)

    def since(self, mark: int = 0) -> list[Line]:
        with self._lock:
            return self.lines[mark:]

    def events(self, mark: int = 0) -> list[dict[str, Any]]:
        return [ln.msg for ln in self.since(mark) if ln.msg is not None and "ev" in ln.msg]

    def telemetry(self, mark: int = 0) -> list[dict[str, Any]]:
        return [ln.msg for ln in self.since(mark) if ln.msg is not None and "st" in ln.msg]

    def last_telemetry(self) -> dict[str, Any]:
        tel = self.telemetry()
        assert tel, "no telemetry received"
        return tel[-1]

    def wait_for(
        self, pred: Callable[[dict[str, Any]], bool], timeout: float = 5.0, *, mark: int = 0
    ) -> dict[str, Any]:
        """The first message since ``mark`` satisfying ``pred`` (fails the test on timeout).

        ``timeout`` is what the board needs; the wait lasts ``WALL_MARGIN`` times as long on the
        wall clock (a board starved of CPU runs late). A match returns at once.
        """
        deadline = time.monotonic() + timeout * WALL_MARGIN
        seen = mark
        while True:
            lines = self.since(seen)
            seen += len(lines)
            for ln in lines:
                if ln.msg is not None and pred(ln.msg):
                    return ln.msg
            if time.monotonic() > deadline:
                tail = [ln.raw for ln in self.since(max(mark, seen - 8))]
                events = self.events(mark)[-12:]
                raise AssertionError(
                    f"timed out after {timeout}s (x{WALL_MARGIN:g}); events since the mark: {events}; "
                    f"last lines: {tail}"
                )
            time.sleep(0.01)

    def wait_event(self, ev: str, timeout: float = 5.0, *, mark: int = 0, **fields: Any) -> dict[str, Any]:
        return self.wait_for(
            lambda m: m.get("ev") == ev and all(m.get(k) == v for k, v in fields.items()), timeout, mark=mark
        )

    def wait_state(self, st: str, timeout: float = 5.0, *, mark: int = 0) -> dict[str, Any]:
        return self.wait_for(lambda m: m.get("st") == st, timeout, mark=mark)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        with contextlib.suppress(Exception):
            self.ser.close()


class StreamTap:
    """A well-behaved control-stream subscriber collecting messages with arrival times."""

    def __init__(self, control: str, streams: list[str] | None = None) -> None:
        self.client = ControlClient(control, timeout=5.0)
        self.client.subscribe(streams)
        self.client.sock.settimeout(0.2)  # so close() is noticed promptly by the reader
        self.msgs: list[tuple[float, dict[str, Any]]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        from esp32emu.errors import ControlError

        while not self._stop.is_set():
            try:
                msg = self.client._readline()
            except ControlError as exc:
                if "in time" in str(exc):
                    continue
                return
            with self._lock:
                self.msgs.append((time.monotonic(), msg))

    def of(self, kind: str) -> list[tuple[float, dict[str, Any]]]:
        with self._lock:
            return [(t, m) for t, m in self.msgs if m.get("type") == kind]

    def wait_for(self, pred: Callable[[dict[str, Any]], bool], timeout: float = 5.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout * WALL_MARGIN  # as Jetson.wait_for
        while time.monotonic() < deadline:
            with self._lock:
                for _, m in self.msgs:
                    if pred(m):
                        return m
            time.sleep(0.01)
        raise AssertionError(f"no matching stream message in {timeout}s (x{WALL_MARGIN:g})")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.client.close()


# ---------------------------------------------------------------------- self-checks
def test_harness_daemon_stops_cleanly() -> None:
    with start_daemon() as d:
        assert os.path.realpath(d.link) == d.endpoints[0]
        assert d.state()["profile"] == "esp32s3-balance"
        assert d.reader_alive is False  # watch=False: no subscriber of its own


def test_harness_jetson_sees_telemetry() -> None:
    with start_daemon() as d:
        j = Jetson(d.port)
        try:
            j.wait_for(lambda m: "st" in m, 5)
        finally:
            j.close()


@pytest.fixture
def daemon() -> Iterator[BoardHandle]:
    with start_daemon() as d:
        yield d
