"""Every fault of SPEC §8, injected into a running daemon, observed as the Jetson sees it.

Each test starts the real daemon, opens its pty with pyserial, injects through the control
socket or ``esp32emu ctl`` and asserts on the lines that arrive on the port. Timings use wide
margins: CI is a loaded 2-core machine.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from esp32emu.errors import ControlError
from esp32emu.faults import FAULTS
from esp32emu.testing import BoardHandle
from tests.e2e.test_faults_harness import Jetson, StreamTap, calibrated_board, start_daemon
from tests.e2e.wire import ctl

pytestmark = pytest.mark.e2e


@pytest.fixture
def rig() -> Iterator[tuple[BoardHandle, Jetson]]:
    """A calibrated board and a Jetson on its port."""
    with calibrated_board(seed=7) as pair:
        yield pair


def arm(j: Jetson) -> None:
    mark = j.mark()
    j.send("A")
    j.wait_event("armed", 5, mark=mark)


def hold_upright(d: BoardHandle, j: Jetson) -> None:
    """Hold the robot at 0 deg and wait until the firmware believes it is upright.

    Its attitude filter takes a moment to follow the robot back from the floor. A fixed pause
    on the wall clock is not that moment on a loaded machine: a board starved of CPU may take
    the hold and the next ``A`` in one go, and refuse the ``A`` for tilt. Only a line the board
    wrote after the hold counts, judged by its board time: under load the reader is behind,
    and a line written before (while a fault now cleared still held) would let the ``A`` reach
    the board before its next tick has looked at the IMU again.
    """
    mark = j.mark()
    d.request("hold", deg=0)
    held_at = int(d.state()["t"])
    j.wait_for(lambda m: "st" in m and m["t"] > held_at and abs(m["p"]) < 1.0 and abs(m["r"]) < 1.0, 5, mark=mark)


def ok_ctl(d: BoardHandle, *args: str) -> str:
    r = ctl(d, *args)
    assert r.returncode == 0, r.stderr
    return r.stdout


# ---------------------------------------------------------------------- serial faults
def test_serial_drop_rx_commands_have_no_effect(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    ok_ctl(d, "fault", "serial_drop", "direction=rx", "rate=1.0")
    mark = j.mark()
    for _ in range(5):
        j.send("H")
        j.send("A")
        time.sleep(0.1)
    time.sleep(0.5)
    assert not [e for e in j.events(mark) if e["ev"] in ("arming", "jetson", "err")]
    assert all(t["st"] == "DISARMED" and t["jet"] == 0 for t in j.telemetry(mark))
    ok_ctl(d, "clear", "serial_drop")
    mark = j.mark()
    j.send("A")
    j.wait_event("arming", 5, mark=mark)


def test_serial_drop_tx_silences_the_port(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    ok_ctl(d, "fault", "serial_drop", "direction=tx", "rate=1.0")
    time.sleep(0.3)
    mark = j.mark()
    time.sleep(1.0)
    assert len(j.since(mark)) <= 1  # at most a line that was in flight
    ok_ctl(d, "clear", "serial_drop")
    j.wait_for(lambda m: "st" in m, 5, mark=mark)


def test_serial_corrupt_rx_garbles_commands(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    ok_ctl(d, "fault", "serial_corrupt", "direction=rx", "rate=1.0")
    mark = j.mark()
    for _ in range(40):
        j.send("A")
    j.wait_event("err", 5, mark=mark)
    time.sleep(0.3)
    assert not [e for e in j.events(mark) if e["ev"] == "arming"]


def test_serial_corrupt_tx_garbles_output(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    mark = j.mark()
    time.sleep(0.5)
    clean = j.since(mark)
    assert clean and all(ln.msg is not None for ln in clean)
    ok_ctl(d, "fault", "serial_corrupt", "direction=tx", "rate=0.05")
    time.sleep(0.2)
    mark = j.mark()
    time.sleep(1.0)
    lines = j.since(mark)
    bad = [ln for ln in lines if ln.msg is None]
    assert len(bad) > len(lines) // 2, f"{len(bad)} of {len(lines)} lines garbled"


def _board_times_of_a_bad_line(d: BoardHandle, j: Jetson, tap: StreamTap) -> tuple[int, int, int]:
    """Board ms at which an ``X`` crossed the port in, its ``err`` was raised, and the ``err``
    line crossed the port out: the board's own stamps on its ``serial`` and ``event`` streams."""

    def first(pred: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
        deadline = time.monotonic() + 30  # for what the board has stamped already: only a hang fails
        while True:
            hit = next((m for _, m in list(tap.msgs) if pred(m)), None)
            if hit is not None:
                return hit
            assert time.monotonic() < deadline, f"not on the streams: {tap.msgs[-5:]}"
            time.sleep(0.01)

    floor = d.state()["t"]
    mark = j.mark()
    j.send("X")  # unknown command: an err event, a reply with no side effects
    j.wait_event("err", 5, mark=mark)  # the Jetson gets its reply
    t_in = first(lambda m: m["type"] == "serial" and m["dir"] == "in" and m["data"] == "X\n" and m["t"] >= floor)["t"]
    t_err = first(lambda m: m["type"] == "event" and m["data"].get("ev") == "err" and m["t"] >= t_in)["t"]
    t_out = first(lambda m: m["type"] == "serial" and m["dir"] == "out" and '"err"' in m["data"] and m["t"] >= t_err)
    return t_in, t_err, t_out["t"]


@pytest.mark.parametrize("direction", ["rx", "tx"])
def test_serial_latency_delays_the_reply(rig: tuple[BoardHandle, Jetson], direction: str) -> None:
    """400 ms of ``serial_latency`` one way: the line is held that long in board time, on the
    way in (``rx``: the firmware raises its ``err`` 400 ms after the ``X`` arrived) or out
    (``tx``: the ``err`` line leaves 400 ms after it was raised); without it, not."""
    d, j = rig
    tap = StreamTap(d.control_path, ["serial", "event"])
    try:
        t_in, t_err, t_out = _board_times_of_a_bad_line(d, j, tap)
        assert t_err - t_in < 400 and t_out - t_err < 400, (t_in, t_err, t_out)
        d.request("fault", name="serial_latency", params={"direction": direction, "ms": 400})
        t_in, t_err, t_out = _board_times_of_a_bad_line(d, j, tap)
        held = t_err - t_in if direction == "rx" else t_out - t_err
        other = t_out - t_err if direction == "rx" else t_err - t_in
        assert held >= 400 and other < 400, (direction, t_in, t_err, t_out)
        d.request("clear", name="serial_latency")
    finally:
        tap.close()


def test_hangup_read_fails_then_port_returns_at_link(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    t_before = j.last_telemetry()["t"]
    ok_ctl(d, "fault", "hangup", "ms=1000")
    deadline = time.monotonic() + 3
    while j.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert j.error is not None, "the client's read did not fail on hangup"
    # The device node is gone while the cable is out...
    assert not os.path.exists(d.link)
    # ...and comes back at the --link path, where a fresh open works.
    deadline = time.monotonic() + 10
    while not os.path.exists(d.link) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert os.path.exists(d.link), "the port did not come back"
    j2 = Jetson(d.link)
    try:
        tel = j2.wait_for(lambda m: "st" in m, 5)
        assert tel["t"] > t_before  # the board kept running: not a reset
        mark = j2.mark()
        j2.send("A")
        j2.wait_event("arming", 5, mark=mark)
    finally:
        j2.close()
    assert d.returncode is None


# ---------------------------------------------------------------------- power
def test_brownout_reboots_boot_cal_ready_disarmed(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    arm(j)
    mark = j.mark()
    ok_ctl(d, "fault", "brownout", "ms=200")
    boot = j.wait_event("boot", 5, mark=mark)
    assert boot["profile"] == "esp32s3-balance"
    j.wait_state("CAL", 5, mark=mark)
    j.wait_event("ready", 10, mark=mark)
    tel = j.wait_state("DISARMED", 5, mark=mark)
    assert tel["t"] < 5000  # board time restarted: state lost
    assert d.state()["boots"] == 2
    # ROM banner text appears before the boot event, as on a real ESP32-S3.
    raw = [ln.raw for ln in j.since(mark)]
    assert any(b"rst:" in r for r in raw)


def test_battery_sag_drops_bat(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    before = j.last_telemetry()["bat"]
    ok_ctl(d, "fault", "battery_sag", "volts=4")
    mark = j.mark()
    time.sleep(0.3)
    sagged = j.wait_for(lambda m: "bat" in m, 5, mark=mark)["bat"]
    assert before - sagged == pytest.approx(4.0, abs=0.5)
    ok_ctl(d, "clear", "battery_sag")
    time.sleep(0.3)
    assert j.last_telemetry()["bat"] == pytest.approx(before, abs=0.3)


def test_battery_sag_beyond_the_pack_reads_zero_volts_never_negative(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    before = j.last_telemetry()["bat"]
    mark = j.mark()
    ok_ctl(d, "fault", "battery_sag", "volts=100")  # allowed 0 to 100; the pack is 25.2 V
    j.wait_for(lambda m: m.get("bat") == 0.0, 5, mark=mark)  # it read -74.80
    time.sleep(0.3)
    assert min(m["bat"] for m in j.telemetry(mark)) == 0.0
    ok_ctl(d, "clear", "battery_sag")
    time.sleep(0.3)
    assert j.last_telemetry()["bat"] == pytest.approx(before, abs=0.3)


# ---------------------------------------------------------------------- motors, IMU
def _drive(j: Jetson, seconds: float) -> list[dict[str, Any]]:
    """Drive forward as the Jetson would (C at 10 Hz); returns the telemetry meanwhile."""
    mark = j.mark()
    for _ in range(round(seconds * 10)):
        j.send("C400,0")
        time.sleep(0.1)
    return j.telemetry(mark)


def test_motor_dead_left_robot_yaws_and_the_log_shows_it(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    tap = StreamTap(d.control_path, ["control", "event"])
    try:
        arm(j)
        time.sleep(0.5)
        calm = max(abs(t["gz"] or 0.0) for t in _drive(j, 1.0))
        d.request("fault", name="motor_dead", params={"side": "left"})
        # Only the right wheel pushes: the robot turns left (+ yaw rate) as it drives.
        yaw = max(t["gz"] or 0.0 for t in _drive(j, 2.0))
        assert calm < 10.0
        assert yaw > 20.0, f"peak yaw rate {yaw} deg/s with the left motor dead"
        logged = tap.wait_for(lambda m: m.get("type") == "control" and m["data"].get("fault") == "motor_dead")
        assert logged["data"]["set"] is True and logged["data"]["params"] == {"side": "left"}
    finally:
        tap.close()


@pytest.mark.parametrize("fault", ["imu_nan", "imu_stuck"])
def test_detectable_imu_fault_disarms_with_imu_fault(rig: tuple[BoardHandle, Jetson], fault: str) -> None:
    d, j = rig
    arm(j)
    mark = j.mark()
    d.request("fault", name=fault)
    j.wait_event("disarmed", 3, mark=mark, why="imu_fault")
    mark = j.mark()
    j.send("A")
    refused = j.wait_event("arm_refused", 3, mark=mark)
    assert refused["why"] in ("imu_fault", "uncalibrated")
    d.request("clear", name=fault)
    hold_upright(d, j)
    mark = j.mark()
    j.send("A")
    j.wait_event("armed", 5, mark=mark)


def test_imu_uncal_blocks_arming_and_clear_recalibrates(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    ok_ctl(d, "fault", "imu_uncal")
    mark = j.mark()
    tel = j.wait_for(lambda m: "st" in m, 3, mark=mark)
    assert tel["st"] == "CAL" and tel["cal"] == 0
    j.send("A")
    assert j.wait_event("arm_refused", 3, mark=mark)["why"] == "uncalibrated"
    mark = j.mark()
    ok_ctl(d, "clear", "imu_uncal")
    j.wait_event("ready", 10, mark=mark)
    assert j.wait_state("DISARMED", 3, mark=mark)["cal"] == 1


def _gz(j: Jetson, seconds: float) -> list[float]:
    mark = j.mark()
    time.sleep(seconds)
    return [t["gz"] for t in j.telemetry(mark) if t["gz"] is not None]


def test_imu_noise_makes_gyro_noisy(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    quiet = statistics.pstdev(_gz(j, 1.0))
    ok_ctl(d, "fault", "imu_noise", "factor=60")
    noisy = statistics.pstdev(_gz(j, 1.0))
    assert quiet < 0.3
    assert noisy > 1.0, f"gz std {noisy} with 60x noise"


def test_gyro_bias_shows_in_yaw_rate(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    ok_ctl(d, "fault", "gyro_bias", "dps=20")
    time.sleep(0.1)
    biased = statistics.mean(_gz(j, 0.6))
    assert biased == pytest.approx(20.0, abs=2.0)
    ok_ctl(d, "clear", "gyro_bias")
    time.sleep(0.1)
    assert abs(statistics.mean(_gz(j, 0.6))) < 1.0


# ---------------------------------------------------------------------- RC and e-stop
def test_rc_loss_triggers_failsafe(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    mark = j.mark()
    ok_ctl(d, "rc", "up")
    j.wait_event("rc", 3, mark=mark, link="live")
    arm(j)
    mark = j.mark()
    ok_ctl(d, "fault", "rc_loss")
    j.wait_event("rc", 3, mark=mark, link="lost")
    j.wait_event("disarmed", 3, mark=mark, why="rc_failsafe")
    assert j.wait_for(lambda m: "st" in m, 3, mark=j.mark())["rc"] == "LOST"
    mark = j.mark()
    ok_ctl(d, "clear", "rc_loss")
    j.wait_event("rc", 3, mark=mark, link="live")


def test_remote_estop(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    arm(j)
    mark = j.mark()
    ok_ctl(d, "fault", "remote_estop")
    j.wait_event("estop", 3, mark=mark, src="remote")
    j.wait_event("disarmed", 3, mark=mark, why="estop")
    mark = j.mark()
    j.send("Z")
    j.send("A")
    assert j.wait_event("arm_refused", 3, mark=mark)["why"] == "remote_estop"
    time.sleep(0.2)
    assert not [e for e in j.events(mark) if e["ev"] == "estop_cleared"], "Z cleared a remote e-stop"
    assert j.last_telemetry()["es"] == 1
    ok_ctl(d, "clear", "remote_estop")
    mark = j.mark()
    j.send("Z")
    j.wait_event("estop_cleared", 3, mark=mark)
    hold_upright(d, j)
    j.send("A")
    j.wait_event("armed", 5, mark=mark)


# ---------------------------------------------------------------------- the control plane
def test_every_set_and_clear_is_a_control_event() -> None:
    with start_daemon() as d:
        tap = StreamTap(d.control_path, ["control"])
        try:
            for name, spec in FAULTS.items():
                params = {"ms": 0} if name == "hangup" else {}
                d.request("fault", name=name, params=params)
                d.request("clear", name=name)
                if name == "hangup":
                    time.sleep(0.1)
                seen = [m["data"] for m in (m for _, m in tap.of("control")) if m["data"].get("fault") == name]
                deadline = time.monotonic() + 3
                while len(seen) < 2 and time.monotonic() < deadline:
                    time.sleep(0.02)
                    seen = [m["data"] for _, m in tap.of("control") if m["data"].get("fault") == name]
                assert [s["set"] for s in seen] == [True, False], (name, seen)
                assert seen[0]["params"] == {p.name: (0 if name == "hangup" else p.default) for p in spec.params}
        finally:
            tap.close()


@pytest.mark.parametrize(
    ("args", "allowed"),
    [
        (["serial_drop", "rate=2"], "allowed 0 to 1"),
        (["serial_latency", "direction=up"], "allowed rx | tx | both"),
        (["motor_dead", "side=middle"], "allowed left | right | both"),
        (["imu_noise", "factor=abc"], "allowed 0 to 1000"),
        (["battery_sag", "volts=-1"], "allowed 0 to 100"),
        (["gyro_bias", "dps=nan"], "allowed -500 to 500"),
        (["hangup", "secs=3"], "parameters: ms"),
        (["no_such_fault"], "known: rc_loss"),
    ],
)
def test_bad_values_are_refused_with_the_range(rig: tuple[BoardHandle, Jetson], args: list[str], allowed: str) -> None:
    d, _ = rig
    before = d.state()
    r = ctl(d, "fault", *args)
    assert r.returncode != 0
    assert allowed in r.stderr
    with pytest.raises(ControlError, match=r"allowed|parameters|known"):
        key, _, value = (args[1:] or ["x=1"])[0].partition("=")
        d.request("fault", name=args[0], params={key: value})
    after = d.state()
    assert after["faults"] == before["faults"] == {}
    assert after["boots"] == 1 and after["st"] == before["st"]
    assert d.returncode is None
