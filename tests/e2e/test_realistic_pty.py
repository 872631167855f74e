"""The realistic world as a Jetson reads it over the real pty: a robot that wobbles, and a slope.

The figures of docs/physical.md (60 s, five seeds) are bench/realistic_pty.py's; this checks
what a client of ``esp32emu --pty --profile realistic`` must see in a few seconds of board
time, judged in board time (the telemetry's ``t``), so a loaded machine only makes it slower.
"""

from __future__ import annotations

import statistics
from typing import Any

import pytest
import serial

from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import ev, lines, open_port, tel, wait_line, wait_state

pytestmark = pytest.mark.e2e

SETTLE_MS = 2_000  # the lean onto the IMU's offset and the first swings
ROLL_SETTLE_MS = 5_000  # the attitude filter's roll follows a new slope with a ~2 s time constant


def _window(port: serial.Serial, start_t: int, length_ms: int) -> list[dict[str, Any]]:
    """Telemetry lines from board time ``start_t`` for ``length_ms``, heartbeating all along."""
    got: list[dict[str, Any]] = []
    for line in lines(port, timeout=60.0, keepalive=b"H\n"):
        if isinstance(line, dict) and "st" in line and line["t"] >= start_t:
            got.append(line)
            if line["t"] >= start_t + length_ms:
                return got
    raise AssertionError(f"no {length_ms} ms of telemetry from t={start_t}: got {len(got)} lines")


def _armed(port: serial.Serial) -> int:
    """Arm and return the board time of the first telemetry line after the ``armed`` event."""
    port.write(b"H\nA\n")
    wait_line(port, ev("armed"))
    return int(wait_line(port, tel(st="ARMED"))["t"])


def test_a_realistic_robot_wobbles_and_works_its_motors(start_board: BoardFactory) -> None:
    board = start_board(profile="realistic", seed=3)
    wait_state(board, lambda s: s["cal"] == 1)
    with open_port(board) as port:
        window = _window(port, _armed(port) + SETTLE_MS, 6_000)
    assert {x["st"] for x in window} == {"ARMED"}, "the realistic robot balances"
    pitch = [x["p"] for x in window]
    motor = [(x["ml"] + x["mr"]) / 2 for x in window]
    # the ideal profile stands at 0.02 deg std with a motor command of about 1/1000; the ESC's
    # deadband, delay and filter and the floor make a limit cycle of about a degree
    assert statistics.pstdev(pitch) > 0.3, statistics.pstdev(pitch)
    assert statistics.fmean(m * m for m in motor) ** 0.5 >= 15, motor[:20]
    # odometry from Hall counts: the speed takes few distinct values, not a continuum
    assert len({x["v"] for x in window}) < len(window) / 2


def test_a_cross_slope_set_live_rolls_the_robot_and_clearing_it_gives_the_profile_floor(
    start_board: BoardFactory,
) -> None:
    board = start_board(profile="realistic", seed=1)
    wait_state(board, lambda s: s["cal"] == 1)
    with open_port(board) as port:
        before = _window(port, _armed(port) + SETTLE_MS, 2_000)
        board.fault("floor_slope", deg=0.0, cross_deg=6.0)
        tilted = _window(port, wait_line(port, tel())["t"] + ROLL_SETTLE_MS, 2_000)
        assert board.clear("floor_slope")
        after = _window(port, wait_line(port, tel())["t"] + ROLL_SETTLE_MS, 2_000)
    roll = [statistics.fmean(x["r"] for x in w) for w in (before, tilted, after)]
    # the profile's 1 deg cross slope, then the fault's 6, then the profile's again
    assert roll[1] - roll[0] == pytest.approx(5.0, abs=1.0), roll
    assert roll[2] == pytest.approx(roll[0], abs=0.5), roll
    assert {x["st"] for x in before + tilted + after} == {"ARMED"}
