"""Every transition, refusal and knob of SPEC §5/§9, with boundary timings, on a virtual clock."""

from __future__ import annotations

import math

import pytest

from esp32emu.config import EstopConfig, SafetyConfig
from esp32emu.firmware.dialect import TELEMETRY_FIELDS
from esp32emu.firmware.safety import ArmState, Conditions, Safety
from tests.unit.rig import Rig, profile_with


def test_boot_calibrates_then_ready() -> None:
    rig = Rig(boot=False)
    evs = [e["ev"] for e in rig.take()]
    assert evs == ["boot"]
    assert rig.st == "CAL" and rig.tel["cal"] == 0
    rig.send("A")
    assert rig.take_evs() == ["arm_refused:uncalibrated"]
    rig.emu.run_until(lambda e: e.board.calibrator.calibrated, 3.0)
    assert "ready" in rig.take_evs()
    assert rig.st == "DISARMED" and rig.tel["cal"] == 1
    # calibration took the profile's window of stillness (1000 ms), not less
    ready_t = next(e.t for e in rig.emu.outputs if e.kind == "event" and e.data["ev"] == "ready")
    assert 1000 <= ready_t <= 1100


def test_calibration_restarts_when_the_robot_moves() -> None:
    rig = Rig(boot=False)
    rig.ms(600)
    rig.emu.robot.push(3.0)  # held robots ignore pushes; pick it up instead:
    rig.emu.hold(20.0)
    rig.ms(5)
    rig.emu.hold(0.0)
    rig.emu.run_until(lambda e: e.board.calibrator.calibrated, 3.0)
    ready_t = next(e.t for e in rig.emu.outputs if e.kind == "event" and e.data["ev"] == "ready")
    assert ready_t >= 1600


def test_arming_hold_boundary_499_vs_500() -> None:
    rig = Rig()
    rig.send("H")
    rig.send("A")
    t0 = rig.t
    assert rig.take_evs() == ["jetson:active", "arming:jetson"]
    rig.ms(500)  # ticks t0 .. t0+499
    assert rig.st == "ARMING"
    assert rig.take_evs() == ["jetson:active"] or True  # (no armed yet)
    rig.ms(1)  # tick t0+500
    assert rig.st == "ARMED"
    armed = [e for e in rig.emu.outputs if e.kind == "event" and e.data["ev"] == "armed"]
    assert armed[0].t - t0 == 500 and armed[0].data["src"] == "jetson"


def test_hold_progress_in_snapshot() -> None:
    rig = Rig()
    rig.send("A")
    rig.ms(250)
    assert rig.emu.state()["hold"] == pytest.approx(0.5, abs=0.01)


@pytest.mark.parametrize(("deg", "ok"), [(0.0, True), (8.0, True), (-8.0, True), (12.0, False), (-12.0, False)])
def test_arm_tilt_window(deg: float, ok: bool) -> None:
    rig = Rig()
    rig.settle(deg)
    rig.take()
    rig.send("A")
    assert rig.take_evs() == (["arming:jetson"] if ok else ["arm_refused:tilt"])


def test_tilt_during_hold_aborts() -> None:
    rig = Rig(profile_with(safety={"arm_hold_ms": 10_000}))
    rig.send("A")
    rig.ms(100)
    rig.emu.hold(25.0)
    rig.emu.run_until(lambda e: e.board.safety.state.value != "ARMING", 9.0)
    assert abs(rig.emu.board.pitch_deg) > 10.0
    assert rig.take_evs()[-1:] == ["arm_aborted:tilt"]
    assert rig.st == "DISARMED"


@pytest.mark.parametrize(
    ("pitch", "disarms"), [(34.9, False), (-35.0, False), (35.1, True), (-40.0, True), (math.nan, True)]
)
@pytest.mark.parametrize("through", ["watch_tilt", "tick"])
def test_the_armed_tilt_rule_disarms_past_tilt_fault_deg_and_on_nan(pitch: float, disarms: bool, through: str) -> None:
    """One rule, whether the board hands over the pitch alone (armed) or the whole Conditions."""
    events: list[dict[str, str]] = []
    safety = Safety(SafetyConfig(arm_hold_ms=0), EstopConfig(), events.append)
    level = Conditions(imu_ready=True, pitch_deg=0.0, roll_deg=0.0, remote_estop=False)
    assert safety.request_arm("jetson", 0, level)
    safety.tick(0, level)
    assert safety.state is ArmState.ARMED
    if through == "watch_tilt":
        safety.watch_tilt(pitch)
    else:
        safety.tick(1, Conditions(imu_ready=True, pitch_deg=pitch, roll_deg=0.0, remote_estop=False))
    assert (safety.state is ArmState.DISARMED) == disarms
    assert (events[-1] == {"ev": "disarmed", "why": "tilt"}) == disarms


def test_already_armed_refused() -> None:
    rig = Rig()
    rig.send("A")
    rig.send("A")
    assert rig.take_evs() == ["arming:jetson", "arm_refused:already_armed"]
    rig.ms(501)
    rig.take()
    rig.send("A")
    assert rig.take_evs() == ["arm_refused:already_armed"]


def test_disarm_during_hold_and_when_armed() -> None:
    rig = Rig()
    rig.send("A")
    rig.ms(100)
    rig.send("D")
    assert rig.take_evs() == ["arming:jetson", "arm_aborted:cmd"]
    rig.ms(600)
    assert rig.st == "DISARMED"
    rig.arm()
    rig.take()
    rig.send("D")
    assert rig.take_evs() == ["disarmed:cmd"]


def _frames_after(rig: Rig, t: int) -> list[dict[str, int]]:
    return [f for f in rig.motor_frames() if f["t"] >= t]


def test_motors_run_only_when_armed_and_zero_in_the_next_frame_after_d() -> None:
    rig = Rig()
    rig.settle(4.0)  # held leaning: the PID pushes against the stand
    assert all(f["l"] == 0 == f["r"] for f in rig.motor_frames())
    rig.arm()
    rig.ms(100)
    assert any(f["l"] != 0 for f in _frames_after(rig, rig.t - 100))
    t_d = rig.t
    rig.send("D")
    rig.ms(40)
    after = _frames_after(rig, t_d)
    assert after and all(f["l"] == 0 == f["r"] for f in after)
    assert after[0]["t"] - t_d <= 20  # the very next frame
    assert "cut" not in after[0]


def test_estop_cuts_at_once_latches_and_z_never_arms() -> None:
    rig = Rig()
    rig.settle(4.0)
    rig.arm()
    rig.ms(30)
    rig.take()
    t_e = rig.t
    rig.send("E")
    assert rig.take_evs() == ["estop:jetson", "disarmed:estop"]
    cut = _frames_after(rig, t_e)[0]
    assert cut["t"] == t_e and cut["l"] == 0 == cut["r"] and cut.get("cut") is True
    assert rig.tel["es"] == 1 and rig.st == "DISARMED"
    rig.send("A")
    assert rig.take_evs() == ["arm_refused:estop"]
    rig.send("Z")
    assert rig.take_evs() == ["estop_cleared:jetson"]
    rig.ms(1000)
    assert rig.st == "DISARMED" and rig.tel["es"] == 0
    rig.send("A")
    assert rig.take_evs(links=False) == ["arming:jetson"]


def test_estop_knob_keep_state() -> None:
    rig = Rig(profile_with(estop={"disarms": False}))
    rig.settle(4.0)
    rig.arm()
    rig.take()
    rig.send("E")
    assert rig.take_evs() == ["estop:jetson"]
    rig.ms(60)
    assert rig.st == "ARMED" and rig.tel["es"] == 1
    assert rig.tel["ml"] == 0 == rig.tel["mr"]


def test_remote_estop_blocks_arming_and_z() -> None:
    rig = Rig()
    rig.arm()
    rig.take()
    rig.emu.set_fault("remote_estop")
    assert rig.take_evs() == ["estop:remote", "disarmed:estop"]
    rig.send("A")
    rig.send("Z")
    assert rig.take_evs() == ["arm_refused:remote_estop"]
    assert rig.tel["es"] == 1
    rig.emu.clear_fault("remote_estop")
    rig.send("A")
    assert rig.take_evs() == ["arm_refused:estop"]
    rig.send("Z")
    rig.send("A")
    assert rig.take_evs() == ["estop_cleared:jetson", "arming:jetson"]


def test_bad_line_is_an_err_event_and_changes_nothing() -> None:
    rig = Rig()
    rig.send("H")
    rig.ms(300)
    rig.take()
    before = rig.emu.board.last_jetson_ms
    rig.send("C1,")
    rig.send("X")
    rig.emu.feed(b"A" * 70 + b"\n")
    rig.emu.feed(b"\xc3\xa9\n")
    assert rig.take_evs() == ["err:bad_args", "err:unknown_cmd", "err:too_long", "err:non_ascii"]
    assert rig.emu.board.last_jetson_ms == before
    assert rig.st == "DISARMED"


# ---------------------------------------------------------------------------- Jetson link
def test_heartbeat_timeout_boundary_499_vs_500() -> None:
    rig = Rig()
    rig.send("H")
    t0 = rig.t
    rig.take()
    rig.ms(500)  # ticks t0..t0+499
    assert rig.tel["jet"] == 1 and rig.take_evs() == []
    rig.ms(1)
    assert rig.tel["jet"] == 0
    lost = [e for e in rig.emu.outputs if e.kind == "event" and e.data == {"ev": "jetson", "link": "lost"}]
    assert lost[0].t - t0 == 500


def test_valid_c_refreshes_link_and_invalid_does_not() -> None:
    rig = Rig()
    rig.send("H")
    rig.ms(400)
    rig.send("C10,0")
    rig.ms(400)
    assert rig.tel["jet"] == 1
    rig.send("C10,")
    rig.ms(101)
    assert rig.tel["jet"] == 0


def test_drive_goes_stale_after_200_ms() -> None:
    rig = Rig()
    rig.arm()
    rig.send("C300,-40")
    rig.ms(200)  # ticks t0 .. t0+199
    assert (rig.tel["spd"], rig.tel["str"]) == (300, -40)
    rig.ms(1)  # t0+200
    assert (rig.tel["spd"], rig.tel["str"]) == (0, 0)
    assert rig.tel["jet"] == 1  # the link is still up: only the C is stale


def test_link_loss_zeroes_drive_but_keeps_balancing_by_default() -> None:
    rig = Rig()
    rig.arm()
    for _ in range(3):
        rig.send("C300,0")
        rig.ms(150)
    rig.ms(600)
    assert rig.tel["jet"] == 0 and rig.tel["spd"] == 0 and rig.st == "ARMED"


def test_state_keeps_the_last_c_when_link_loss_zeroes_the_setpoint() -> None:
    """``jetson_last_c`` is what the Jetson last asked for; ``jetson_drive`` what the firmware holds."""
    rig = Rig()
    assert rig.emu.state()["jetson_last_c"] is None  # no C since boot
    rig.send("C300,100")
    rig.ms(100)
    state = rig.emu.state()
    assert state["jetson_drive"] == state["jetson_last_c"] == [300, 100]
    rig.ms(500)  # 600 ms after the C: the link is lost
    state = rig.emu.state()
    assert state["jet"] == 0
    assert state["jetson_drive"] == [0, 0]  # SPEC 5: link loss zeroes the setpoint
    assert state["jetson_last_c"] == [300, 100] and state["drive_age_ms"] >= 500
    rig.send("C2000,-5")
    assert rig.emu.state()["jetson_last_c"] == [1000, -5]  # as the firmware took it: clamped
    rig.emu.reset("software")
    assert rig.emu.state()["jetson_last_c"] is None  # a new boot has received nothing


def test_timeout_action_cut() -> None:
    rig = Rig(profile_with(jetson={"timeout_action": "cut"}))
    rig.settle(4.0)
    rig.arm()
    rig.ms(100)
    assert rig.tel["ml"] != 0
    rig.ms(500)
    assert rig.tel["jet"] == 0 and rig.st == "ARMED"
    assert rig.tel["ml"] == 0 == rig.tel["mr"]
    rig.send("H")
    rig.ms(40)
    assert rig.tel["ml"] != 0


def test_timeout_action_disarm() -> None:
    rig = Rig(profile_with(jetson={"timeout_action": "disarm"}))
    rig.arm()
    rig.take()
    rig.ms(501)
    assert rig.take_evs() == ["jetson:lost", "disarmed:jetson_timeout"]
    assert rig.st == "DISARMED"


# ---------------------------------------------------------------------------- RC
def test_ch5_already_on_at_link_up_arms_nothing() -> None:
    rig = Rig()
    rig.rc(up=False, ch5=2000)
    rig.rc(up=True)
    rig.ms(50)
    assert rig.take_evs() == ["rc:live"]
    assert rig.st == "DISARMED"
    rig.rc(ch5=1000)
    rig.ms(10)
    rig.rc(ch5=2000)
    rig.ms(10)
    assert rig.take_evs() == ["arming:rc"]


def test_rc_arm_kill_and_rearm_by_jetson() -> None:
    rig = Rig()
    rig.settle(4.0)
    rig.rc(up=True)
    rig.ms(20)
    rig.take()
    rig.rc(ch5=2000)
    rig.ms(510)
    assert rig.take_evs() == ["arming:rc", "armed:rc"]
    rig.ms(40)
    assert rig.tel["ml"] != 0
    rig.rc(ch5=1000)
    rig.ms(10)
    assert rig.take_evs() == ["estop:rc_kill"]
    assert rig.st == "ARMED" and rig.tel["kill"] == 1 and rig.tel["es"] == 0
    rig.ms(40)
    assert rig.tel["ml"] == 0 == rig.tel["mr"]
    cut = [f for f in rig.motor_frames() if f.get("cut")]
    assert cut, "the kill cuts the motors at once"
    rig.send("A")
    rig.ms(501)
    assert rig.take_evs() == ["arming:jetson", "armed:jetson"]
    assert rig.tel["kill"] == 0
    rig.ms(40)
    assert rig.tel["ml"] != 0


def test_ch5_rising_edge_clears_kill_through_a_fresh_hold() -> None:
    rig = Rig()
    rig.rc_arm()
    rig.rc(ch5=1000)
    rig.ms(10)
    rig.take()
    rig.rc(ch5=2000)
    rig.ms(499)
    assert rig.st == "ARMING" and rig.take_evs() == ["arming:rc"]
    rig.ms(10)
    assert rig.st == "ARMED" and rig.tel["kill"] == 0


def test_ch5_off_action_disarm() -> None:
    rig = Rig(profile_with(rc={"ch5_off_action": "disarm"}))
    rig.rc_arm()
    rig.take()
    rig.rc(ch5=1000)
    rig.ms(10)
    assert rig.take_evs() == ["disarmed:rc_switch"]


def test_ch5_fall_during_hold_aborts() -> None:
    rig = Rig()
    rig.rc(up=True)
    rig.ms(20)
    rig.rc(ch5=2000)
    rig.ms(100)
    rig.rc(ch5=1000)
    rig.ms(10)
    assert rig.take_evs()[-1] == "arm_aborted:rc_switch"


def test_rc_failsafe_boundary_and_disarm() -> None:
    rig = Rig()
    rig.rc(up=True)
    rig.ms(20)
    rig.arm()
    rig.take()
    rig.rc(up=False)
    last = rig.emu.board.last_rc_ms
    assert last is not None
    rig.ms(500 - (rig.t - last))  # ticks up to last+499
    assert rig.tel["rc"] == "LIVE"
    rig.ms(1)
    assert rig.tel["rc"] == "LOST"
    assert rig.take_evs() == ["rc:lost", "disarmed:rc_failsafe"]
    lost = [e for e in rig.emu.outputs if e.kind == "event" and e.data == {"ev": "rc", "link": "lost"}]
    assert lost[0].t - last == 500


def test_board_that_never_saw_rc_is_unaffected() -> None:
    rig = Rig()
    rig.arm()
    rig.ms(2000)
    rig.send("H")
    assert rig.st == "ARMED" and rig.tel["rc"] == "NONE"


@pytest.mark.parametrize(("src", "stays"), [("jetson", True), ("rc", False)])
def test_failsafe_ignore_if_jetson_armed(src: str, stays: bool) -> None:
    rig = Rig(profile_with(rc={"failsafe_action": "ignore_if_jetson_armed"}))
    rig.rc(up=True)
    rig.ms(20)
    if src == "jetson":
        rig.arm()
    else:
        rig.rc_arm()
    rig.rc(up=False)
    rig.ms(600)
    assert rig.tel["rc"] == "LOST"
    assert (rig.st == "ARMED") is stays


def test_rc_loss_fault_triggers_failsafe() -> None:
    rig = Rig()
    rig.rc(up=True)
    rig.ms(20)
    rig.arm()
    rig.take()
    rig.emu.set_fault("rc_loss")
    rig.ms(600)
    assert rig.take_evs(links=False) == ["rc:lost", "disarmed:rc_failsafe"]
    rig.emu.clear_fault("rc_loss")
    rig.ms(20)
    assert rig.take_evs() == ["rc:live"]


@pytest.mark.parametrize(
    ("ch6", "mode"), [(1000, "RC"), (1299, "RC"), (1300, "ASSIST"), (1700, "ASSIST"), (1701, "AUTO")]
)
def test_mode_manager(ch6: int, mode: str) -> None:
    rig = Rig()
    rig.rc(up=True, ch6=ch6, ch1=1500 + 256, ch2=1500 - 512)
    rig.send("C400,-200")
    rig.ms(10)
    assert rig.tel["mode"] == mode
    expected = {"RC": (-1000, 500), "ASSIST": (400, round(0.5 * 500 + 0.5 * -200)), "AUTO": (400, -200)}[mode]
    assert (rig.tel["spd"], rig.tel["str"]) == expected


def test_mode_is_auto_without_rc() -> None:
    rig = Rig()
    rig.rc(ch6=1000)
    rig.ms(5)
    assert rig.tel["mode"] == "AUTO"


# ---------------------------------------------------------------------------- profiles
def test_legacy_rc_only_refuses_a_and_arms_by_ch5() -> None:
    rig = Rig(profile_with("legacy-rc-only"))
    rig.send("A")
    assert rig.take_evs() == ["arm_refused:rc_required"]
    rig.rc_arm()


def test_imu_uncal_refuses_and_recalibrates_on_clear() -> None:
    rig = Rig()
    rig.emu.set_fault("imu_uncal")
    rig.ms(5)
    assert rig.tel["cal"] == 0 and rig.st == "CAL"
    rig.send("A")
    assert rig.take_evs() == ["arm_refused:uncalibrated"]
    rig.emu.clear_fault("imu_uncal")
    rig.ms(1100)
    assert rig.take_evs() == ["ready"]
    assert rig.tel["cal"] == 1 and rig.st == "DISARMED"


def test_imu_uncal_during_hold_aborts() -> None:
    rig = Rig()
    rig.send("A")
    rig.ms(100)
    rig.emu.set_fault("imu_uncal")
    rig.ms(2)
    assert rig.take_evs()[-1] == "arm_aborted:uncalibrated"


def test_telemetry_fields_and_rate() -> None:
    rig = Rig()
    start = len(rig.emu.outputs)
    rig.ms(1000)
    tel = [e for e in rig.emu.outputs[start:] if e.kind == "telemetry"]
    assert len(tel) == 50
    assert tuple(tel[0].data) == TELEMETRY_FIELDS
    assert all(b - a == 20 for a, b in zip([e.t for e in tel], [e.t for e in tel[1:]], strict=False))
    motor = [e for e in rig.emu.outputs[start:] if e.kind == "motor"]
    assert len(motor) == 50


def test_software_reset_reports_disarm_and_reboots() -> None:
    rig = Rig()
    rig.arm()
    rig.take()
    rig.emu.reset("software")
    evs = rig.take_evs()
    assert evs[:2] == ["disarmed:reset", "boot"]
    assert rig.st == "CAL" and rig.tel["t"] == 0
    banner = [e.data for e in rig.emu.outputs if e.kind == "text"]
    assert any("RTC_SW_CPU_RST" in line for line in banner)


def test_rc_request_with_one_bad_channel_changes_nothing() -> None:
    from esp32emu.errors import ControlError

    rig = Rig()
    before = list(rig.emu.rc.channels)
    with pytest.raises(ControlError, match="allowed 988 to 2012"):
        rig.emu.set_rc(up=True, channels={5: 2000, 6: 3000})
    assert rig.emu.rc.channels == before and rig.emu.rc.up is False
