"""What every name on the wire and on the control socket means, in one place.

The firmware and the control socket define their vocabularies as code (events in
:mod:`esp32emu.firmware.dialect`, faults in :mod:`esp32emu.faults`, control requests in
:mod:`esp32emu.control.protocol`); this module holds the meaning of each name. Telemetry and
motor frame fields carry their meaning and unit in their own table, :mod:`esp32emu.fields`.
:mod:`esp32emu.docgen` turns both into the tables of ``docs/``, and a test fails when a name is
added to the code without an entry here, so the reference cannot fall behind the product.
"""

from __future__ import annotations

__all__ = [
    "COMMAND_DOCS",
    "EVENT_DOCS",
    "SRC_DOCS",
    "STATE_DOCS",
    "WHY_DOCS",
]

#: Jetson -> board command lines: syntax -> what the board does.
COMMAND_DOCS: dict[str, str] = {
    "H": "heartbeat: keeps the Jetson link active (it goes `lost` 500 ms after the last `H` or `C`)",
    "A": "arm request: starts the 500 ms arming hold if every arming condition holds, else `arm_refused`",
    "D": "disarm: `disarmed` why `cmd` (or `arm_aborted` during the hold); motors stop on the next frame",
    "E": "emergency stop: latches `es` 1, cuts the motors at once and disarms (why `estop`)",
    "Z": "clear the e-stop latch (`estop_cleared`); never arms; ignored while a remote e-stop is active",
    "C<speed>,<steer>": "drive setpoint, integers clamped to +/-1000; also a heartbeat; stale after 200 ms",
}

#: Event name -> when it is sent.
EVENT_DOCS: dict[str, str] = {
    "boot": "the firmware started (after the ROM banner); `fw` version, `profile` name",
    "ready": "gyro calibration finished: the board can arm",
    "arming": "an arm request was accepted; the hold runs (`src` jetson or rc)",
    "armed": "the hold completed: motors enabled; the stand releases the robot",
    "arm_refused": "an arm request was refused; `why` says which condition failed",
    "arm_aborted": "the arming hold was interrupted; `why` as for `disarmed`",
    "disarmed": "the board left ARMED; `why` says what did it",
    "estop": "an emergency stop: `src` jetson (`E`), remote (remote e-stop input) or rc_kill (CH5 OFF)",
    "estop_cleared": "the e-stop latch was cleared by `Z`",
    "jetson": "the Jetson link changed: `link` active (first `H`/`C`) or lost (500 ms without one)",
    "rc": "the RC link changed: `link` live (first frame) or lost (failsafe: 500 ms without a frame)",
    "err": "a line that is not a valid command; nothing else happens",
}

#: Event name -> its ``why`` values -> meaning.
WHY_DOCS: dict[str, dict[str, str]] = {
    "arm_refused": {
        "already_armed": "arming or armed already (an RC-killed board may be re-armed)",
        "remote_estop": "the remote e-stop input is active",
        "estop": "the e-stop latch is set: send `Z` first",
        "uncalibrated": "gyro calibration has not finished (or was lost)",
        "tilt": "|pitch| or |roll| above `safety.arm_tilt_deg` (10 deg): stand the robot up",
        "imu_fault": "the IMU gives NaN or stuck samples",
        "rc_required": "this profile arms from RC only (`jetson.arm_allowed = false`)",
    },
    "disarmed": {
        "cmd": "`D` from the Jetson",
        "estop": "`E` or a remote e-stop",
        "tilt": "|pitch| above `safety.tilt_fault_deg` (35 deg) while armed: the robot fell",
        "imu_fault": "the IMU gives NaN or stuck samples",
        "rc_failsafe": "the RC link was lost while armed",
        "rc_switch": "CH5 OFF with `rc.ch5_off_action = disarm`",
        "jetson_timeout": "Jetson link lost with `jetson.timeout_action = disarm`",
        "reset": "a software reset (`ctl reset`); a brownout says nothing",
    },
    "err": {
        "unknown_cmd": "not a command letter",
        "bad_args": "a command letter with wrong arguments (`A1`, `C1`, `C1,x`)",
        "too_long": "longer than `serial.max_line` (64) bytes",
        "non_ascii": "a control character or a byte above 0x7e",
    },
}
WHY_DOCS["arm_aborted"] = {
    **WHY_DOCS["disarmed"],
    "rc_switch": "CH5 OFF during the hold (whatever `rc.ch5_off_action` says)",
    "tilt": "|pitch| or |roll| left the arming window (10 deg) during the hold",
    "remote_estop": "the remote e-stop input became active during the hold",
    "uncalibrated": "calibration was lost (`imu_uncal`) during the hold",
}

#: ``src`` values -> meaning.
SRC_DOCS: dict[str, str] = {
    "jetson": "a command line from the Jetson",
    "rc": "the RC transmitter (CH5 rising edge)",
    "remote": "the remote e-stop input",
    "rc_kill": "CH5 falling edge while armed (kill: motors cut, still ARMED)",
}

#: ``st`` values -> meaning.
STATE_DOCS: dict[str, str] = {
    "CAL": "disarmed and not calibrated (boot, `imu_uncal`, IMU fault): arming is refused",
    "DISARMED": "motors off, ready to arm",
    "ARMING": "the arming hold (500 ms): every condition is checked on every tick",
    "ARMED": "motors enabled unless `es` or `kill` is 1",
}
