"""Talk to a running board like a Jetson: read its wire, run ``esp32emu ctl``, poll its state.

The boards themselves are :class:`esp32emu.testing.BoardHandle` (the pytest plugin's handle);
these are the wire-reading helpers the end-to-end tests add on top of it.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import serial

from esp32emu.testing import BoardHandle

#: How much longer than a board-time timeout a wait may take on the wall clock.
WALL_MARGIN = 4.0
#: The least wall time a wait on a daemon may take: a board starved of CPU (a load of 35 on two
#: cores ran one 20 times slower than real time) is judged by its own clock, within this.
WALL_FLOOR_S = 30.0


class BoardTimeBudget:
    """A wait's timeout in board time, read off the telemetry ``t`` of the lines it sees.

    The budget is spent once the wait has lasted ``timeout`` × ``WALL_MARGIN`` on the wall
    clock (what a wait allowed before) *and* the board's own clock has run ``timeout`` seconds
    plus ``BACKLOG_MS`` past the first telemetry line seen (lines queued in the port before the
    wait began carry older times). A board reset (``t`` back near 0) starts the count again;
    a stream without telemetry leaves only the wall limit.
    """

    BACKLOG_MS = 1000.0

    def __init__(self, timeout: float) -> None:
        self.limit_ms = timeout * 1000.0 + self.BACKLOG_MS
        self.wall_end = time.monotonic() + timeout * WALL_MARGIN
        self.first_ms: int | None = None
        self.board_done = False

    def spent(self, item: object) -> bool:
        if isinstance(item, dict) and "st" in item and isinstance(item.get("t"), int):
            t = item["t"]
            if self.first_ms is None or t < self.first_ms:
                self.first_ms = t
            self.board_done = self.board_done or t - self.first_ms >= self.limit_ms
        return self.board_done and time.monotonic() >= self.wall_end


def wall_limit(timeout: float) -> float:
    """The wall-clock cap on a wait whose board-time timeout is ``timeout``."""
    return max(timeout * WALL_MARGIN, WALL_FLOOR_S)


def ctl(board: BoardHandle, *args: str) -> subprocess.CompletedProcess[str]:
    """Run ``python -m esp32emu ctl --control <board's socket> ARGS`` (what a user at a shell does)."""
    return subprocess.run(
        [sys.executable, "-m", "esp32emu", "ctl", "--control", board.control_path, *args],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip


def wait_state(board: BoardHandle, pred: Callable[[dict[str, Any]], bool], timeout: float = 10.0) -> dict[str, Any]:
    """Poll the board's ``state`` snapshot until ``pred`` holds; fails with the last snapshot."""
    deadline = time.monotonic() + timeout
    while True:
        s = board.state()
        if pred(s):
            return s
        if time.monotonic() > deadline:
            raise AssertionError(f"state never matched; last: {s}")
        time.sleep(0.02)


class JetsonPort(serial.Serial):  # type: ignore[misc]  # pyserial ships no types
    """pyserial's ``Serial``, reading ahead in blocks for ``readline``.

    pyserial's ``readline`` asks the port for one byte per system call: 8.5 KB a second of
    telemetry is some 17 000 calls, more CPU than a test process gets on two cores at a load of
    ten. A client that slow fills the pty, and the board then drops whole lines (counted in
    ``tx_stall_lines``), such as the event a test waits for. A Jetson program reads in blocks;
    so does this one: ``read(1)`` takes everything waiting at once and serves it from memory.
    Larger reads, ``in_waiting`` and ``reset_input_buffer`` see that read-ahead as pyserial's
    own input buffer.
    """

    def __init__(self, *args: Any, **kw: Any) -> None:
        self._ahead = bytearray()
        super().__init__(*args, **kw)

    def read(self, size: int = 1) -> bytes:
        if size == 1 and not self._ahead:
            first = super().read(1)  # waits up to the timeout, as pyserial does
            self._ahead += first
            waiting = super().in_waiting if first else 0
            if waiting:
                self._ahead += super().read(waiting)
        taken = bytes(self._ahead[:size])
        del self._ahead[:size]
        if len(taken) < size:
            taken += super().read(size - len(taken))
        return taken

    @property
    def in_waiting(self) -> int:
        return len(self._ahead) + int(super().in_waiting)

    def reset_input_buffer(self) -> None:
        self._ahead.clear()
        super().reset_input_buffer()


def open_port(board: BoardHandle, baud: int = 115200, **kw: Any) -> serial.Serial:
    """The board's pty opened with pyserial like a Jetson client (read timeout 0.2 s by default).

    Unlike ``board.serial()`` it neither waits for the daemon to notice the opener nor is it
    tracked by the handle: these tests own the port, and close it themselves. It reads in
    blocks (:class:`JetsonPort`), so a test starved of CPU keeps up with the telemetry.
    """
    return JetsonPort(board.port, baud, timeout=kw.pop("timeout", 0.2), **kw)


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

    ``timeout`` is board time (:class:`BoardTimeBudget`), within :func:`wall_limit` on the wall
    clock, since a board starved of CPU on a loaded CI machine runs late. A match returns at
    once, so the margin costs time only when the test fails.
    """
    limit, budget = wall_limit(timeout), BoardTimeBudget(timeout)
    seen: list[Any] = []
    for item in lines(port, limit, keepalive):
        if isinstance(item, dict) and pred(item):
            return item
        seen.append(item)
        if budget.spent(item):
            break
    raise AssertionError(
        f"no matching line in {timeout} s of board time (wall limit {limit} s); last lines: {seen[-8:]}"
    )


def ask(
    port: serial.Serial,
    command: bytes,
    pred: Callable[[dict[str, Any]], bool],
    *,
    attempts: int = 5,
    timeout: float = 1.0,
) -> dict[str, Any]:
    """Write ``command`` and wait for its answer, writing it again if the answer does not come.

    For commands that may be repeated without changing anything (an ``A`` the board refuses).
    The board drops whole lines for a client that does not read, as the USB-serial bridge
    does; a test process starved of CPU for a moment on a loaded CI machine is such a client,
    and its answer would be lost with the telemetry around it.
    """
    for attempt in range(attempts):
        port.write(command)
        try:
            return wait_line(port, pred, timeout=timeout)
        except AssertionError:
            if attempt == attempts - 1:
                raise
    raise AssertionError("attempts must be at least 1")


def ev(name: str, **fields: Any) -> Callable[[dict[str, Any]], bool]:
    """Predicate: an event called ``name`` with these fields."""
    return lambda d: d.get("ev") == name and all(d.get(k) == v for k, v in fields.items())


def tel(**fields: Any) -> Callable[[dict[str, Any]], bool]:
    """Predicate: a telemetry line with these field values."""
    return lambda d: "st" in d and all(d.get(k) == v for k, v in fields.items())


def missing_lines(ts: Sequence[int], period_ms: int) -> int:
    """Lines missing from a stream the board stamps every ``period_ms`` of board time.

    ``ts`` are the ``t`` fields in arrival order. 0 means consecutive lines are exactly one
    period apart: nothing lost and no board time skipped, however late a loaded machine
    delivered them (the board halts through a host stall, so its clock has no jumps). A ``t``
    that goes back or leaves the period's grid is not a gap but a broken stream, and fails.
    """
    missing = 0
    for a, b in itertools.pairwise(ts):
        step = b - a
        assert step > 0 and step % period_ms == 0, f"board time went from {a} to {b} ms (period {period_ms} ms)"
        missing += step // period_ms - 1
    return missing


def run_board_for(
    board: BoardHandle, ms: int, meanwhile: Callable[[], object] | None = None, timeout: float = 60.0
) -> list[int]:
    """Wait until the board's own stream shows ``ms`` of board time go by; the telemetry ``t``
    of that time. ``meanwhile()`` is called in the loop (a client reading its port).

    The wall-clock ``timeout`` only ends a wait for a board that has stopped keeping time
    (a loop stuck for seconds per line): a board merely starved of CPU gets there late.
    """
    start, first = board.board_time_ms, len(board.telemetry)
    deadline = time.monotonic() + timeout
    while board.board_time_ms - start < ms:
        assert time.monotonic() < deadline, f"{board.board_time_ms - start} of {ms} board ms in {timeout:g} s"
        assert board.reader_alive, "the board's stream ended"
        if meanwhile is not None:
            meanwhile()
        else:
            time.sleep(0.02)
    return [int(d["t"]) for d in board.telemetry[first:]]


def process_cpu_seconds(pid: int) -> float:
    """User + system CPU seconds process ``pid`` has used so far (Linux ``/proc``)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks
