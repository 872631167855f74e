"""USB CDC re-enumeration through the real daemon, seen by a client polling the link path.

On native USB a board reset drops the device off the bus: ``/dev/ttyACM0`` disappears, the
open fd fails with EIO, and a new device node appears once the host has enumerated it again.
A Jetson client therefore loops "open the path, read until an error, retry". That loop must
recover within ``serial.enumeration_ms`` (800 in the CDC profile) + 200 ms.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator

import pytest
import serial

from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import ctl

pytestmark = pytest.mark.e2e

ENUMERATION_S = 0.8
SLACK_S = 0.2
POLL_S = 0.01


def reopen(path: str, deadline: float) -> serial.Serial:
    """What a Jetson does after EIO: poll for the device node and open it again."""
    while True:
        try:
            return serial.Serial(path, 115200, timeout=0.05)
        except (serial.SerialException, OSError):
            if time.monotonic() > deadline:
                raise
            time.sleep(POLL_S)


def read_until_error(port: serial.Serial, trigger: Callable[[], object], timeout: float = 5.0) -> float:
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


def first_line(port: serial.Serial, timeout: float = 5.0) -> bytes:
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
    port = reopen(cdc.link, time.monotonic() + 5)
    first_line(port)
    # baseline, on this machine now: close, reopen and read a first line with no reset at all
    port.close()
    t0 = time.monotonic()
    port = reopen(cdc.link, t0 + 5)
    first_line(port)
    baseline = time.monotonic() - t0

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
    port = reopen(cdc.link, failed + 5)
    opened = time.monotonic()
    try:
        first_line(port)
        recovered = time.monotonic()
        away = recovered - failed
        print(f"{how}: port away {opened - failed:.3f} s, first line after {away:.3f} s")
        assert away <= off_s + ENUMERATION_S + SLACK_S + 4 * baseline, f"{away:.3f} s; reopen alone {baseline:.3f} s"
        # it really was gone for the delay: counted from before the reset was asked for, as the
        # moment this client noticed the failure can be late on a loaded machine
        assert opened - asked[0] >= off_s + ENUMERATION_S - 0.1
        assert cdc.state()["boots"] == 2
        assert os.path.realpath(cdc.link).startswith("/dev/pts/")
    finally:
        port.close()


def test_the_link_is_missing_while_away_and_the_new_board_reports_ready(cdc: BoardHandle) -> None:
    port = reopen(cdc.link, time.monotonic() + 5)
    first_line(port)
    failed = read_until_error(port, lambda: cdc.request("reset", kind="software"))
    port.close()
    assert not os.path.lexists(cdc.link)  # like /dev/serial/by-id/... while off the bus
    port = reopen(cdc.link, failed + 5)
    try:
        deadline = time.monotonic() + 3
        while b'{"ev":"ready"}' not in port.readline():
            assert time.monotonic() < deadline, "the re-enumerated board never reported ready"
    finally:
        port.close()


def test_resets_in_quick_succession_bring_back_one_port(cdc: BoardHandle) -> None:
    port = reopen(cdc.link, time.monotonic() + 5)
    first_line(port)
    failed = read_until_error(port, lambda: cdc.request("reset", kind="software"))
    port.close()
    time.sleep(0.3)
    t_second = time.monotonic()  # before the request: the delay starts over after this
    cdc.request("reset", kind="software")  # while enumerating
    port = reopen(cdc.link, failed + 5)
    try:
        assert time.monotonic() - t_second >= ENUMERATION_S - 0.1
        first_line(port)
        assert cdc.state()["boots"] == 3
    finally:
        port.close()
