"""The reference document's Testing Checklist, end to end over the real pty with pyserial."""

from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import WALL_MARGIN, ask, ctl, ev, lines, open_port, tel, wait_line, wait_state

pytestmark = [pytest.mark.e2e, pytest.mark.smoke]  # the checklist on every Python and build


def test_boot_then_imu_calibration_required_before_arm(tmp_path: Path, start_board: BoardFactory) -> None:
    # A 10 s calibration (instead of 1 s), so that a loaded machine that takes seconds to start
    # the daemon and open the port still reaches the board while it calibrates.
    prof = tmp_path / "slow-cal.toml"
    prof.write_text('extends = "esp32s3-balance"\nname = "slow-cal"\n[imu]\ncal_ms = 10000\n')
    board = start_board(profile=str(prof))
    try:
        with open_port(board) as port:
            port.write(b"A\n")
            refused = wait_line(port, ev("arm_refused"), keepalive=b"", timeout=30)
            first = board.state()
            assert first["cal"] == 0, f"the board calibrated before the test reached it: {first}"
            assert refused["why"] == "uncalibrated"
            wait_line(port, ev("ready"), timeout=60)
            wait_line(port, tel(st="DISARMED", cal=1))
    finally:
        board.stop()


def test_jetson_arms_without_rc_after_the_500ms_hold(ready_board: BoardHandle) -> None:
    with open_port(ready_board) as port:
        port.write(b"H\nA\n")
        arming = wait_line(port, ev("arming", src="jetson"))
        t_arming = wait_line(port, tel())["t"]
        armed = wait_line(port, ev("armed", src="jetson"))
        t_armed = wait_line(port, tel(st="ARMED"))["t"]
        assert arming and armed
        assert 480 <= t_armed - t_arming <= 560  # board time: the hold, give or take a telemetry period
        s = ready_board.state()
        assert s["st"] == "ARMED" and s["rc"] == "NONE"


def test_motors_respond_to_drive_and_d_disarms(ready_board: BoardHandle) -> None:
    with open_port(ready_board) as port:
        port.write(b"H\nA\n")
        wait_line(port, ev("armed"))
        seen = None
        for item in lines(port, 2.0, keepalive=b"C400,0\n"):
            if isinstance(item, dict) and item.get("spd") == 400:
                seen = item
        assert seen is not None and seen["st"] == "ARMED"
        assert seen["ml"] != 0 and seen["mr"] != 0
        port.write(b"D\n")
        assert wait_line(port, ev("disarmed"))["why"] == "cmd"
        zero = wait_line(port, tel(st="DISARMED"))
        assert zero["ml"] == 0 == zero["mr"]


def test_rc_kill_switch_estops_without_disarming_and_jetson_rearms(ready_board: BoardHandle) -> None:
    b = ready_board
    with open_port(b) as port:
        # through the control socket, not a `ctl` subprocess: while a loaded machine starts one,
        # nobody reads the port and its lines are lost, as on a real UART nobody reads
        b.request("rc", up=True)
        wait_line(port, ev("rc", link="live"))
        port.write(b"H\nA\n")
        wait_line(port, ev("armed"))
        b.request("rc", channels={"5": 2000})
        time.sleep(0.05)
        b.request("rc", channels={"5": 1000})
        kill = wait_line(port, ev("estop"))
        assert kill["src"] == "rc_kill"
        line = wait_line(port, tel(kill=1))
        assert line["st"] == "ARMED" and line["ml"] == 0 == line["mr"]
        b.request("hold", deg=0.0)  # the robot falls once its motors are cut: catch it
        port.write(b"A\n")
        wait_line(port, ev("arming", src="jetson"))
        wait_line(port, ev("armed", src="jetson"))
        assert wait_line(port, tel(st="ARMED"))["kill"] == 0


def _event_board_t(board: BoardHandle, name: str, **fields: Any) -> int:
    """Board time of the latest event ``name`` with ``fields``, as the board's control stream
    stamps it (waiting for it, generously, if it is not there yet)."""
    board.wait_for(name, timeout=10, **fields)
    stamped = list(zip(board.event_times, board.events, strict=False))
    return int(next(t for t, e in reversed(stamped) if ev(name, **fields)(e)))


def test_rc_failsafe_disarms_after_500ms_of_lost_signal(ready_board: BoardHandle) -> None:
    b = ready_board
    with open_port(b) as port:
        b.request("rc", up=True)  # the socket, not a `ctl` subprocess (see the kill switch test)
        wait_line(port, ev("rc", link="live"))
        port.write(b"H\nA\n")
        wait_line(port, ev("armed"))
        t_before = b.state()["t"]
        b.request("rc", up=False)  # the last CRSF frame was at most one frame period (6.7 ms) ago
        t_after = b.state()["t"]
        assert wait_line(port, ev("rc", link="lost"))
        assert wait_line(port, ev("disarmed"))["why"] == "rc_failsafe"
    # board time: lost 500 ms (rc.failsafe_ms) after the last frame, disarmed at that moment
    t_lost = _event_board_t(b, "rc", link="lost")
    assert t_before + 500 - 7 <= t_lost <= t_after + 500 + 1, (t_before, t_after, t_lost)
    assert _event_board_t(b, "disarmed", why="rc_failsafe") == t_lost


def test_heartbeat_timeout_zeroes_the_drive(ready_board: BoardHandle) -> None:
    with open_port(ready_board) as port:
        port.write(b"H\nA\n")
        wait_line(port, ev("armed"))
        t_before = ready_board.state()["t"]
        port.write(b"C300,0\n")  # the last heartbeat: nothing is written after it
        t_seen = wait_line(port, tel(spd=300), keepalive=b"", timeout=5.0)["t"]
        wait_line(port, ev("jetson", link="lost"), keepalive=b"")
        line = wait_line(port, tel(), keepalive=b"")
        assert line["jet"] == 0 and line["spd"] == 0
    # board time: the C arrived after t_before and before the line that showed it (t_seen);
    # the link goes lost 500 ms (jetson.heartbeat_timeout_ms) after it
    t_lost = _event_board_t(ready_board, "jetson", link="lost")
    assert t_before + 500 <= t_lost <= t_seen + 500, (t_before, t_seen, t_lost)


def test_emergency_stop_latch_and_clear(ready_board: BoardHandle) -> None:
    with open_port(ready_board) as port:
        port.write(b"H\nA\n")
        wait_line(port, ev("armed"))
        port.write(b"E\n")
        assert wait_line(port, ev("estop"))["src"] == "jetson"
        assert wait_line(port, ev("disarmed"))["why"] == "estop"
        port.write(b"A\n")
        assert wait_line(port, ev("arm_refused"))["why"] == "estop"
        port.write(b"Z\n")
        wait_line(port, ev("estop_cleared"))
        line = wait_line(port, tel(es=0))
        assert line["st"] == "DISARMED"


def test_bad_lines_are_err_events(ready_board: BoardHandle) -> None:
    with open_port(ready_board) as port:
        port.write(b"C1,\nhello\n" + b"A" * 80 + b"\n")
        whys = [wait_line(port, ev("err"), keepalive=b"")["why"] for _ in range(3)]
        assert whys == ["bad_args", "unknown_cmd", "too_long"]
        assert ready_board.state()["st"] == "DISARMED"


def _ctl_reading(b: BoardHandle, port: object, pred: Callable[[dict[str, Any]], bool], *args: str) -> dict[str, Any]:
    """Run ``esp32emu ctl ARGS`` while reading the port; returns the first line matching ``pred``.

    A `ctl` subprocess can take seconds to start on a loaded machine. The port is read, and
    heartbeats sent, until it has exited, as a Jetson would go on reading: a client that
    stops reading fills the pty's buffer (about 20 KB, 2.5 s of telemetry), and the board then
    drops whole lines, such as the event the test's next command causes.
    """
    done: list[int] = []
    runner = threading.Thread(target=lambda: done.append(ctl(b, *args).returncode))
    runner.start()
    found: dict[str, Any] | None = None
    seen: list[Any] = []
    try:
        for item in lines(port, 60 * WALL_MARGIN, keepalive=b"H\n"):
            if found is None and isinstance(item, dict) and pred(item):
                found = item
            elif found is None:
                seen.append(item)
            if found is not None and not runner.is_alive():
                break
    finally:
        runner.join(60)
    assert done == [0], f"esp32emu ctl {' '.join(args)} exited {done}"
    assert found is not None, f"no matching line while esp32emu ctl {' '.join(args)} ran; last lines: {seen[-8:]}"
    return found


def test_remote_estop_and_imu_uncal_through_ctl(ready_board: BoardHandle) -> None:
    b = ready_board
    with open_port(b) as port:
        assert _ctl_reading(b, port, ev("estop"), "fault", "remote_estop")["src"] == "remote"
        assert ask(port, b"A\n", ev("arm_refused"))["why"] == "remote_estop"
        _ctl_reading(b, port, lambda d: d.get("es") == 1 or "ev" not in d, "clear", "remote_estop")
        port.write(b"Z\n")
        wait_line(port, ev("estop_cleared"))
        assert _ctl_reading(b, port, tel(cal=0), "fault", "imu_uncal")["st"] == "CAL"
        assert ask(port, b"A\n", ev("arm_refused"))["why"] == "uncalibrated"
        _ctl_reading(b, port, ev("ready"), "clear", "imu_uncal")


def test_reset_on_open_profile_prints_banner_and_recalibrates(tmp_path: Path, start_board: BoardFactory) -> None:
    prof = tmp_path / "reset.toml"
    prof.write_text('extends = "esp32s3-balance"\nname = "reset-on-open"\n[serial]\nreset_on_open = true\n')
    d = start_board(profile=str(prof))
    try:
        wait_state(d, lambda s: s["cal"] == 1)
        with open_port(d) as port:
            seen = [item for item in lines(port, 3.0) if item]
        texts = [x for x in seen if isinstance(x, str)]
        events = [x["ev"] for x in seen if isinstance(x, dict) and "ev" in x]
        assert any(t.startswith("ESP-ROM:esp32s3") for t in texts)
        assert any("rst:0x1 (POWERON)" in t for t in texts)
        assert events[:2] == ["boot", "ready"]
        first_tel = next(x for x in seen if isinstance(x, dict) and "st" in x)
        assert first_tel["st"] == "CAL" and first_tel["t"] < 200
    finally:
        d.stop()


def test_reset_on_open_banner_comes_after_a_client_flushes_its_input(tmp_path: Path, start_board: BoardFactory) -> None:
    """pyserial sets DTR/RTS and flushes its input right after open; the chip boots only then.

    A raw client that flushes 10 ms after its open stands in for a slow pyserial open: the
    banner must still reach it, as it would from the real board's ROM.
    """
    prof = tmp_path / "reset.toml"
    prof.write_text('extends = "esp32s3-balance"\nname = "reset-on-open"\n[serial]\nreset_on_open = true\n')
    d = start_board(profile=str(prof))
    try:
        wait_state(d, lambda s: s["cal"] == 1)
        fd = os.open(d.port, os.O_RDWR | os.O_NOCTTY)
        try:
            tty.setraw(fd)
            time.sleep(0.01)
            termios.tcflush(fd, termios.TCIFLUSH)
            got = b""
            end = time.monotonic() + 3.0 * WALL_MARGIN
            while b"ESP-ROM:esp32s3" not in got and time.monotonic() < end:
                if select.select([fd], [], [], 0.2)[0]:
                    got += os.read(fd, 65536)
        finally:
            os.close(fd)
        assert b"ESP-ROM:esp32s3" in got, got[:300]
        assert got.startswith(b"ESP-ROM"), got[:200]  # nothing of the board before its reset
    finally:
        d.stop()
