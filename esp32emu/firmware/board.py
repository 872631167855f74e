"""The firmware façade: everything the ESP32-S3 BALANCE board does, with no I/O.

``Board`` takes serial bytes (:meth:`feed`), CRSF frames (:meth:`rc_frame`) and one IMU sample
plus wheel odometry per control tick (:meth:`tick`), always with the board time in milliseconds
since boot. It produces :class:`Emission` values — wire lines, events, motor frames — that the
caller drains with :meth:`drain`. A board reset is a new ``Board``: nothing survives it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Final

from esp32emu.boundary import Emission, ImuSample
from esp32emu.fields import digits as _digits
from esp32emu.firmware.attitude import make_attitude_filter
from esp32emu.firmware.balance import BalanceController
from esp32emu.firmware.banner import ResetKind, boot_banner
from esp32emu.firmware.calibration import GyroCalibrator
from esp32emu.firmware.crsf import RC_CENTRE_US, RC_CHANNELS
from esp32emu.firmware.dialect import Dialect, make_dialect
from esp32emu.firmware.err_limit import ErrLimiter
from esp32emu.firmware.mode import blend_drive, select_mode, stick_to_drive
from esp32emu.firmware.protocol import Command, CommandKind, DecodeError
from esp32emu.firmware.rounding import round_decimals
from esp32emu.firmware.safety import ArmState, Conditions, Safety

if TYPE_CHECKING:
    from esp32emu.profile import Profile

__all__ = ["Board", "Emission", "RC_CHANNELS"]

_RC_DEFAULT_US = RC_CENTRE_US
_CH1_STEER, _CH2_SPEED, _CH5_ARM, _CH6_MODE = 0, 1, 4, 5
#: Decimals of the rounded telemetry readings. The keys and their order are the table's too:
#: tests/unit/test_docs.py holds the line built here against it, key by key.
_P_DIGITS: Final = _digits("p")
_R_DIGITS: Final = _digits("r")
_GZ_DIGITS: Final = _digits("gz")
_V_DIGITS: Final = _digits("v")
_BAT_DIGITS: Final = _digits("bat")


class Board:
    """The emulated firmware.

    Args:
        profile: the validated profile.
        reset: why the board booted (``poweron``, ``software``, ``brownout``, ``usb``).
    """

    def __init__(self, profile: Profile, *, reset: ResetKind = "poweron") -> None:
        self.profile = profile
        self.reset_reason = reset
        self.dialect: Dialect = make_dialect(profile.telemetry.dialect, profile.extra.get("dialect"))
        self.decoder = self.dialect.decoder(max_line=profile.serial.max_line, drive_max=profile.jetson.drive_max)
        self.err_limit = ErrLimiter(profile.serial.err_max_per_s)
        self.safety = Safety(profile.safety, profile.estop, self._event)
        self.calibrator = GyroCalibrator(window_ms=profile.imu.cal_ms, motion_dps=profile.imu.cal_motion_dps)
        self.attitude = make_attitude_filter(profile.imu)
        self.controller = BalanceController(
            profile.balance, motor_max=profile.motor.max, drive_max=profile.jetson.drive_max
        )
        self.now_ms = 0
        self._out: list[Emission] = []
        self._dt = 1.0 / profile.firmware.control_hz
        self._motor_every = profile.firmware.control_hz // profile.firmware.motor_hz
        self._telem_every = profile.firmware.control_hz // profile.telemetry.hz if profile.telemetry.hz else 0
        self._tick_count = 0
        self._acc_l = self._acc_r = self._acc_n = 0
        # Read every tick: looked up once here (a profile never changes under a board).
        # Pays: read through the profile instead, 1.1 k instructions an armed step more compiled (callgrind).
        self._cut_on_timeout = profile.jetson.timeout_action == "cut"
        self._drive_timeout_ms = profile.jetson.drive_timeout_ms
        self._heartbeat_timeout_ms = profile.jetson.heartbeat_timeout_ms
        self._stuck_ticks = profile.safety.imu_stuck_ms * profile.firmware.control_hz // 1000
        # sensors as the firmware sees them
        self.pitch_deg = 0.0
        self.roll_deg = 0.0
        self.yaw_rate_dps = 0.0
        self.speed_mps = 0.0
        self.battery_v = profile.robot.battery_v
        self.imu_fault = False
        self._last_sample: ImuSample | None = None
        self._same_samples = 0
        # faults the firmware can observe
        self.remote_estop = False
        self.imu_uncal = False
        # Jetson link
        self.jetson_active = False
        self.last_jetson_ms: int | None = None
        self.last_drive_ms: int | None = None
        self.jetson_drive = (0, 0)  # the setpoint: the last C, zeroed when the link goes lost
        self.jetson_last_c: tuple[int, int] | None = None  # the last C as received (clamped), kept
        # RC link
        self.rc_link = "NONE"
        self.last_rc_ms: int | None = None
        self.rc_channels = [_RC_DEFAULT_US] * RC_CHANNELS
        self._ch5_on: bool | None = None
        # output
        self.mode = "AUTO"
        self.drive = (0, 0)
        self.motor_cmd = (0, 0)
        self.motor_sent = (0, 0)
        self._was_enabled = False
        self._soft_stop = False
        self.booted = False

    # ================================================================== lifecycle
    def boot(self) -> None:
        """Print the banner and the ``boot`` event; calibration starts with the first tick."""
        name, version = self.profile.name, self.profile.firmware.version
        if self.profile.boot.banner:
            for line in boot_banner(self.reset_reason, version=version, profile=name, boot=self.profile.boot):
                self._out.append(Emission("text", self.now_ms, line, self.dialect.text(line)))
        self._event({"ev": "boot", "fw": version, "profile": name})
        self.booted = True

    def shutdown_notice(self) -> None:
        """A software reset: the firmware disarms (why ``reset``) before restarting."""
        self._soft_stop = False
        self.safety.disarm("reset")
        self._after_change()

    @property
    def pending(self) -> bool:
        """Whether anything waits to be drained."""
        return bool(self._out)

    def drain(self) -> list[Emission]:
        """Everything emitted since the last drain, in order."""
        out, self._out = self._out, []
        return out

    # ================================================================== inputs
    def feed(self, data: bytes, now_ms: int) -> None:
        """Bytes from the Jetson, at board time ``now_ms``."""
        self.now_ms = now_ms
        for item in self.decoder.feed(data):
            if isinstance(item, DecodeError):
                self._report_suppressed_errs(now_ms)
                if self.err_limit.allow(item.why, now_ms):
                    self._event({"ev": "err", "why": item.why})
            else:
                self._command(item)
        self._after_change()

    def rc_frame(self, now_ms: int, channels: Sequence[int]) -> None:
        """One CRSF channels frame (microseconds) from the receiver."""
        self.now_ms = now_ms
        self.last_rc_ms = now_ms
        fresh = self.rc_link != "LIVE"
        self.rc_channels = [int(c) for c in channels[:RC_CHANNELS]]
        ch5_on = self.rc_channels[_CH5_ARM] > self.profile.rc.ch5_on_us
        if fresh:
            self.rc_link = "LIVE"
            self._event({"ev": "rc", "link": "live"})
        elif self._ch5_on is not None and ch5_on != self._ch5_on:
            if ch5_on:
                self.safety.request_arm("rc", now_ms, self._conditions())
            elif self.safety.active:
                self.safety.rc_kill(self.profile.rc.ch5_off_action)
        self._ch5_on = ch5_on
        self._update_mode()
        self._after_change()

    def set_remote_estop(self, active: bool, now_ms: int) -> None:
        """The remote e-stop input (``safety_remote_estop_active()`` on the real board)."""
        self.now_ms = now_ms
        if active and not self.remote_estop:
            self.remote_estop = True
            self.safety.estop("remote")
        self.remote_estop = active
        self._after_change()

    def set_imu_uncal(self, active: bool, now_ms: int) -> None:
        """Calibration lost (fault ``imu_uncal``); clearing it starts a fresh calibration."""
        self.now_ms = now_ms
        self.imu_uncal = active
        self.calibrator.restart()

    # ================================================================== control tick
    def tick(self, now_ms: int, imu: ImuSample, wheels: tuple[float, float], battery_v: float) -> None:
        """One control period: attitude, link watchdogs, safety, controller, periodic output."""
        self.now_ms = now_ms
        self.battery_v = battery_v
        self._sense(imu, wheels)
        if self.rc_link == "LIVE":
            self._watch_rc(now_ms)
        if self.jetson_active:
            self._watch_jetson(now_ms)
        safety = self.safety
        if self.imu_fault and safety.active:
            safety.disarm("imu_fault")
        before = safety.state
        if before is ArmState.ARMED:
            # Pays: armed, only the tilt matters; a Conditions each tick costs 8.9 k instructions, compiled (callgrind).
            safety.watch_tilt(self.pitch_deg)
        elif before is ArmState.ARMING:  # the gates only matter while arming
            safety.tick(now_ms, self._conditions())
            if safety.state is ArmState.ARMED:
                self.controller.reset()
        self._update_mode()
        enabled = self._motors_enabled()
        if enabled:
            drive = self.drive
            self.motor_cmd = self.controller.update(
                self.pitch_deg,
                self.attitude.pitch_rate_dps,
                self.speed_mps,
                self.yaw_rate_dps,
                drive[0],
                drive[1],
                self._dt,
            )
        else:
            self.motor_cmd = (0, 0)
        # The motor frame carries the mean controller output over its period (a boxcar
        # decimator from 1 kHz to the ESC rate): sending the last sample instead lets the
        # pitch-rate term alias into a 25 Hz buzz on the frames after every transient.
        cmd = self.motor_cmd
        self._acc_l += cmd[0]
        self._acc_r += cmd[1]
        self._acc_n += 1
        if enabled != self._was_enabled:
            self._after_change()
        count = self._tick_count
        if count % self._motor_every == 0:
            n = self._acc_n
            self.motor_cmd = (round(self._acc_l / n), round(self._acc_r / n))
            self._acc_l = self._acc_r = 0
            self._acc_n = 0
            self._send_motor_frame(cut=False)
        if self._telem_every and count % self._telem_every == 0:
            self._send_telemetry()
        if self.err_limit.pending:
            self._report_suppressed_errs(now_ms)
        self._tick_count = count + 1

    # ================================================================== internals
    def _command(self, cmd: Command) -> None:
        kind, now = cmd.kind, self.now_ms
        if kind is CommandKind.HEARTBEAT or kind is CommandKind.DRIVE:
            self.last_jetson_ms = now
            if kind is CommandKind.DRIVE:
                self.last_drive_ms = now
                self.jetson_drive = self.jetson_last_c = (cmd.speed, cmd.steer)
            if not self.jetson_active:
                self.jetson_active = True
                self._event({"ev": "jetson", "link": "active"})
            self._update_mode()
        elif kind is CommandKind.ARM:
            if not self.profile.jetson.arm_allowed:
                self.safety.refuse_arm("jetson", "rc_required")
            elif self.imu_fault:
                self.safety.refuse_arm("jetson", "imu_fault")
            else:
                self.safety.request_arm("jetson", now, self._conditions())
        elif kind is CommandKind.DISARM:
            self._soft_stop = True
            self.safety.disarm("cmd")
        elif kind is CommandKind.ESTOP:
            self.safety.estop("jetson")
        elif kind is CommandKind.CLEAR_ESTOP:
            self.safety.clear_estop("jetson", remote_active=self.remote_estop)

    def _sense(self, s: ImuSample, wheels: tuple[float, float]) -> None:
        finite = s.is_finite()
        last = self._last_sample
        if last is not None and s == last:
            self._same_samples += 1
        else:
            self._same_samples = 0
        self._last_sample = s
        stuck_ticks = self._stuck_ticks
        self.imu_fault = not finite or (stuck_ticks > 0 and self._same_samples >= stuck_ticks)
        self.speed_mps = 0.5 * (wheels[0] + wheels[1])
        if not finite:
            return
        cal = self.calibrator
        if not cal.calibrated and not self.imu_uncal and cal.update(self.now_ms, s):
            self._calibration_finished()
        bx, by, bz = cal.bias if cal.calibrated else (0.0, 0.0, 0.0)
        gz = s.gz - bz
        attitude = self.attitude
        attitude.update(ImuSample(s.ax, s.ay, s.az, s.gx - bx, s.gy - by, gz), self._dt)
        self.pitch_deg = attitude.pitch_deg
        self.roll_deg = attitude.roll_deg
        self.yaw_rate_dps = gz

    def _calibration_finished(self) -> None:
        from esp32emu.firmware.attitude import accel_pitch_roll

        assert self._last_sample is not None
        self.attitude.reset(*accel_pitch_roll(self._last_sample))
        self._event({"ev": "ready"})

    def _watch_rc(self, now: int) -> None:
        if self.rc_link != "LIVE" or self.last_rc_ms is None:
            return
        if now - self.last_rc_ms < self.profile.rc.failsafe_ms:
            return
        self.rc_link = "LOST"
        self._ch5_on = None
        self._event({"ev": "rc", "link": "lost"})
        keep = self.profile.rc.failsafe_action == "ignore_if_jetson_armed" and self.safety.arm_src == "jetson"
        if self.safety.active and not keep:
            self.safety.disarm("rc_failsafe")

    def _watch_jetson(self, now: int) -> None:
        if not self.jetson_active or self.last_jetson_ms is None:
            return
        if now - self.last_jetson_ms < self._heartbeat_timeout_ms:
            return
        self.jetson_active = False
        self.jetson_drive = (0, 0)
        self._event({"ev": "jetson", "link": "lost"})
        if self.profile.jetson.timeout_action == "disarm" and self.mode != "RC" and self.safety.active:
            self.safety.disarm("jetson_timeout")

    def _jetson_setpoint(self) -> tuple[int, int]:
        if not self.jetson_active or self.last_drive_ms is None:
            return (0, 0)
        if self.now_ms - self.last_drive_ms >= self._drive_timeout_ms:
            return (0, 0)
        return self.jetson_drive

    def _update_mode(self) -> None:
        # Pays: without RC, select_mode() and blend_drive() each tick cost 2.4 k instructions more compiled (callgrind).
        if self.rc_link != "LIVE":  # the common case: it runs every control tick
            self.mode = "AUTO"
            self.drive = self._jetson_setpoint()
            return
        self.mode = select_mode(True, self.rc_channels[_CH6_MODE], self.profile.mode)
        dmax = self.profile.jetson.drive_max
        sticks = (
            stick_to_drive(self.rc_channels[_CH2_SPEED], dmax),
            stick_to_drive(self.rc_channels[_CH1_STEER], dmax),
        )
        self.drive = blend_drive(self.mode, jetson=self._jetson_setpoint(), rc_sticks=sticks, cfg=self.profile.mode)

    def _motors_enabled(self) -> bool:
        if not self.safety.motors_enabled:
            return False
        return not (self._cut_on_timeout and self.mode != "RC" and not self.jetson_active)

    def _after_change(self) -> None:
        """Cut the motors at once when the gate drops for a safety reason (not for ``D``)."""
        enabled = self._motors_enabled()
        if self._was_enabled and not enabled:
            self.motor_cmd = (0, 0)
            if not self._soft_stop:
                self._send_motor_frame(cut=True)
        self._was_enabled = enabled
        self._soft_stop = False

    def _gyro_calibrated(self) -> bool:
        """The gyro calibration finished and was not lost since (telemetry's ``cal``)."""
        return self.calibrator.calibrated and not self.imu_uncal

    def _imu_ready(self) -> bool:
        """A calibrated gyro and an IMU giving usable samples: what arming needs, and what keeps ``st`` off CAL."""
        return self._gyro_calibrated() and not self.imu_fault

    def _conditions(self) -> Conditions:
        return Conditions(
            imu_ready=self._imu_ready(),
            pitch_deg=self.pitch_deg,
            roll_deg=self.roll_deg,
            remote_estop=self.remote_estop,
        )

    def _report_suppressed_errs(self, now_ms: int) -> None:
        """Once a second while ``err`` events are being held back: how many were."""
        if self.err_limit.report_due(now_ms):
            why, n = self.err_limit.take_report(now_ms)
            self._event({"ev": "err", "why": why, "suppressed": n})

    def _event(self, ev: dict[str, Any]) -> None:
        self._out.append(Emission("event", self.now_ms, ev, self.dialect.event(ev)))

    def _send_motor_frame(self, *, cut: bool) -> None:
        self.motor_sent = self.motor_cmd if self._motors_enabled() else (0, 0)
        frame: dict[str, Any] = {"t": self.now_ms, "l": self.motor_sent[0], "r": self.motor_sent[1]}
        if cut:
            frame["cut"] = True
        self._out.append(Emission("motor", self.now_ms, frame, None))

    @property
    def wire_state(self) -> str:
        """``st`` as sent: ``CAL`` while disarmed and not calibrated."""
        if self.safety.state is ArmState.DISARMED and not self._imu_ready():
            return "CAL"
        # Pays: ``.value`` runs two Python frames, 1.2 k instructions a telemetry line more compiled (callgrind).
        return self.safety.state._value_  # the member's own attribute

    def telemetry(self) -> dict[str, Any]:
        """The telemetry fields of SPEC §4 in wire order, readings rounded as :data:`esp32emu.fields.TELEMETRY` says.

        A dict display rather than one built from the table's keys: 32.0 k instructions a call
        against 40.5 k through ``dict(zip(keys, readings))`` (callgrind, pure Python).
        """
        return {
            "t": self.now_ms,
            "st": self.wire_state,
            "es": int(self.safety.estop_latched),
            "kill": int(self.safety.kill),
            "p": _round(self.pitch_deg, _P_DIGITS),
            "r": _round(self.roll_deg, _R_DIGITS),
            "gz": _round(self.yaw_rate_dps, _GZ_DIGITS),
            "v": _round(self.speed_mps, _V_DIGITS),
            "ml": self.motor_sent[0],
            "mr": self.motor_sent[1],
            "spd": self.drive[0],
            "str": self.drive[1],
            "mode": self.mode,
            "rc": self.rc_link,
            "jet": int(self.jetson_active),
            "cal": int(self._gyro_calibrated()),
            "bat": _round(self.battery_v, _BAT_DIGITS),
        }

    def _send_telemetry(self) -> None:
        fields = self.telemetry()
        self._out.append(Emission("telemetry", self.now_ms, fields, self.dialect.telemetry(fields)))

    def snapshot(self) -> dict[str, Any]:
        """Telemetry plus the timers and inputs a dashboard shows."""
        now = self.now_ms
        snap = self.telemetry()
        snap.update(
            hold=round(self.safety.hold_progress(now), 3),
            cal_progress=round(self.calibrator.progress(now), 3),
            arm_src=self.safety.arm_src if self.safety.active else None,
            heartbeat_age_ms=None if self.last_jetson_ms is None else now - self.last_jetson_ms,
            drive_age_ms=None if self.last_drive_ms is None else now - self.last_drive_ms,
            rc_age_ms=None if self.last_rc_ms is None else now - self.last_rc_ms,
            rc_channels=list(self.rc_channels),
            jetson_drive=list(self.jetson_drive),
            jetson_last_c=None if self.jetson_last_c is None else list(self.jetson_last_c),
            remote_estop=self.remote_estop,
            imu_fault=self.imu_fault,
            motor_cmd=list(self.motor_cmd),
        )
        return snap


def _round(x: float, nd: int) -> float | None:
    """JSON has no NaN: a non-finite reading is sent as null."""
    return round_decimals(x, nd) + 0.0 if x - x == 0.0 else None  # x - x is NaN for NaN and +/-inf
