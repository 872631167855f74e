"""USB CDC re-enumeration through the real daemon, seen by a client polling the link path.

On native USB a board reset drops the device off the bus: ``/dev/ttyACM0`` disappears, the
open fd fails with EIO, and a new device node appears once the host has enumerated it again.
A Jetson client therefore loops "open the path, read until an error, retry". That loop must
recover once the port is back, and the port must stay away for ``serial.enumeration_ms``
(800 in the CDC profile) after the last reset. The daemon times that delay on the wall clock,
as a USB host does; a timer never fires early, so the lower bound holds on any machine. How
soon after the delay a client gets its first line is the machine's business, not asserted.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial

from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import ctl

pytestmark = pytest.mark.e2e

ENUMERATION_S = 0.8
POLL_S = 0.01
WAIT_S = 30.0  # for what must happen: only a board that never does it runs this out


def reopen(path: str, deadline: float) -> serial.Serial:
    """What a Jetson does after EIO: poll for the device node and open it again."""
    while True:
        try:
            return serial.Serial(path, 115200, timeout=0.05)
        except (serial.SerialException, OSError):
            if time.monotonic() > deadline:
                raise
            time.sleep(POLL_S)


def read_until_error(port: serial.Serial, trigger: Callable[[], object], timeout: float = WAIT_S) -> float:
    """Read until the port fails; returns when the failure was seen. Calls ``trigger()`` once."""
    deadline = time.monotonic() + timeout
    triggered = False
    while time.monotonic() < deadline:
        try:
            port.read(4096)
        except serial.SerialException:
            return time.monotonic()
        if not triggered:
            trigger()
            triggered = True
    raise AssertionError("the port never failed")


def first_line(port: serial.Serial, timeout: float = WAIT_S) -> bytes:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line: bytes = port.readline()
        if line.endswith(b"\n"):
            return line
    raise AssertionError("no line after reopening")


@pytest.fixture
def cdc(start_board: BoardFactory) -> Iterator[BoardHandle]:
    d = start_board(profile="esp32s3-balance-cdc")
    yield d
    assert d.stop() == 0
    assert not os.path.lexists(d.link)


@pytest.mark.parametrize("how", ["ctl reset", "brownout"])
def test_a_board_reset_re_enumerates_and_a_polling_client_recovers_in_time(cdc: BoardHandle, how: str) -> None:
    port = reopen(cdc.link, time.monotonic() + WAIT_S)
    first_line(port)
    off_s = 0.0 if how == "ctl reset" else 0.2  # a brownout's supply dip comes on top
    asked: list[float] = []

    def trigger() -> None:
        asked.append(time.monotonic())  # before the request: the board resets after this
        if how == "ctl reset":
            assert ctl(cdc, "reset").returncode == 0
        else:
            cdc.request("fault", name="brownout", params={"ms": off_s * 1000})

    failed = read_until_error(port, trigger)
    port.close()
    port = reopen(cdc.link, failed + WAIT_S)
    opened = time.monotonic()
    try:
        first_line(port)
        print(f"{how}: port away {opened - failed:.3f} s, first line after {time.monotonic() - failed:.3f} s")
        # it really was gone for the delay: counted from before the reset was asked for, as the
        # moment this client noticed the failure can be late on a loaded machine
        assert opened - asked[0] >= off_s + ENUMERATION_S - 0.1
        assert cdc.state()["boots"] == 2
        assert os.path.realpath(cdc.link).startswith("/dev/pts/")
    finally:
        port.close()


def test_the_link_is_missing_while_away_and_the_new_board_reports_ready(cdc: BoardHandle) -> None:
    port = reopen(cdc.link, time.monotonic() + WAIT_S)
    first_line(port)
    failed = read_until_error(port, lambda: cdc.request("reset", kind="software"))
    port.close()
    assert not os.path.lexists(cdc.link)  # like /dev/serial/by-id/... while off the bus
    port = reopen(cdc.link, failed + WAIT_S)
    try:
        deadline = time.monotonic() + WAIT_S
        while b'{"ev":"ready"}' not in port.readline():
            assert time.monotonic() < deadline, "the re-enumerated board never reported ready"
    finally:
        port.close()


def test_resets_in_quick_succession_bring_back_one_port(tmp_path: Path, start_board: BoardFactory) -> None:
    """A reset while the port is away restarts the delay: one new port, the delay after the last.

    A 2 s delay here, so that the second reset is sure to come while the port is still away
    even from a test process starved of CPU for a moment (checked, not assumed).
    """
    prof = tmp_path / "slow-enumeration.toml"
    prof.write_text('extends = "esp32s3-balance-cdc"\nname = "slow-enumeration"\n[serial]\nenumeration_ms = 2000\n')
    cdc = start_board(profile=str(prof))
    port = reopen(cdc.link, time.monotonic() + WAIT_S)
    first_line(port)
    failed = read_until_error(port, lambda: cdc.request("reset", kind="software"))
    port.close()
    assert not os.path.lexists(cdc.link), "the port came back before the second reset: no test"
    t_second = time.monotonic()  # before the request: the delay starts over after this
    cdc.request("reset", kind="software")  # while enumerating
    port = reopen(cdc.link, failed + WAIT_S)
    try:
        assert time.monotonic() - t_second >= 2.0 - 0.1
        first_line(port)
        assert cdc.state()["boots"] == 3
    finally:
        port.close()
    assert cdc.stop() == 0
    assert not os.path.lexists(cdc.link)
