"""A seeded 60 s virtual-clock run that exercises most of the board, and digests of its outputs.

The run boots on the stand, calibrates, arms with ``A`` and balances; drives with ``C`` lines;
takes a push; sees IMU noise, a gyro bias step, battery sag and a corrupted serial line; is
e-stopped, falls and lies still; is picked up, re-armed by RC (CH5), switched to RC mode and
driven with the sticks; loses RC; browns out and reboots. Every emission is hashed (wire bytes,
events, motor frames, telemetry values), so any change to what the board does on a virtual
clock shows up as a different digest.

``python -m tests.unit.golden_run`` prints the digests (to update them after an intended change).
"""

from __future__ import annotations

import hashlib
import json

from esp32emu import Emulator, VirtualClock

__all__ = ["SEED", "digests", "run_golden"]

SEED = 7


def _drive(emu: Emulator, seconds: float, line: bytes | None, every_ms: int = 100) -> None:
    for k in range(round(seconds * emu.control_hz)):
        if line is not None and k % every_ms == 0:
            emu.feed(line)
        emu.run_for(emu.dt)


def run_golden(seed: int = SEED) -> Emulator:
    """The scripted 60 s run (board time), on a fresh virtual-clock emulator."""
    emu = Emulator(clock=VirtualClock(), seed=seed)
    emu.run_for(1.5)  # on the stand: boot banner, calibration
    emu.feed(b"H\nA\n")
    _drive(emu, 2.5, b"H\n")  # arming hold, released, balancing
    _drive(emu, 4.0, b"C300,0\n")  # forward
    _drive(emu, 3.0, b"C-200,400\n")  # back, turning
    emu.push(1.5)
    _drive(emu, 3.0, b"C0,0\n")
    emu.set_fault("imu_noise", factor=4.0)
    _drive(emu, 3.0, b"H\n")
    emu.clear_fault("imu_noise")
    emu.set_fault("gyro_bias", dps=1.0)
    emu.set_fault("battery_sag", volts=2.0)
    _drive(emu, 3.0, b"C100,-100\n")
    emu.clear_fault("gyro_bias")
    emu.clear_fault("battery_sag")
    emu.set_fault("serial_corrupt", rate=0.05, direction="rx")
    _drive(emu, 2.0, b"C50,0\n", every_ms=20)
    emu.clear_fault("serial_corrupt")
    emu.feed(b"X\nC9999\n")  # malformed: err events
    _drive(emu, 1.0, b"H\n")
    emu.feed(b"E\n")  # e-stop: motors cut, the robot falls and lies still
    _drive(emu, 4.0, b"H\n")
    emu.feed(b"Z\n")
    emu.hold(0.0)  # picked up and held upright
    _drive(emu, 2.0, b"H\n")
    emu.set_rc(up=True)
    _drive(emu, 1.0, b"H\n")
    emu.set_rc(channels={5: 2012})  # CH5 on: RC arms
    _drive(emu, 2.0, b"H\n")
    emu.set_rc(channels={6: 988, 2: 1700, 1: 1400})  # RC mode, sticks
    _drive(emu, 4.0, None)
    emu.set_rc(channels={6: 1500})  # assist
    _drive(emu, 2.0, b"C200,0\n")
    emu.set_fault("rc_loss")  # failsafe disarms
    _drive(emu, 2.0, b"H\n")
    emu.clear_fault("rc_loss")
    emu.set_rc(up=False)
    emu.set_fault("brownout", ms=300)
    _drive(emu, 2.5, b"H\n")  # reboots on the ground, calibrates
    emu.feed(b"A\n")  # lying down: the tilt gate refuses
    _drive(emu, 1.0, b"H\n")
    emu.hold(3.0)
    _drive(emu, 1.5, b"H\n")
    emu.feed(b"A\n")
    _drive(emu, 2.0, b"C-100,0\n")
    emu.reset("software")
    _drive(emu, 60.0 - emu.now_ms / 1000.0, None)
    return emu


def digests(emu: Emulator) -> dict[str, str]:
    """SHA-256 (first 16 hex digits) of each output stream, plus counts."""
    wire = hashlib.sha256()
    events = hashlib.sha256()
    motor = hashlib.sha256()
    telemetry = hashlib.sha256()
    control = hashlib.sha256()
    counts = {"event": 0, "motor": 0, "telemetry": 0, "text": 0, "control": 0}
    for e in emu.outputs:
        counts[e.kind] = counts.get(e.kind, 0) + 1
        if e.wire is not None:
            wire.update(e.wire)
        row = (repr((e.t, e.data)) + "\n").encode()
        if e.kind == "event":
            events.update(row)
        elif e.kind == "motor":
            motor.update(row)
        elif e.kind == "telemetry":
            telemetry.update(row)
        elif e.kind == "control":
            control.update(row)
    robot = emu.robot
    final = json.dumps([emu.now_us, robot.pitch_deg, robot.x_m, robot.heading_deg, robot.battery_v]).encode()
    return {
        "wire": wire.hexdigest()[:16],
        "events": events.hexdigest()[:16],
        "motor": motor.hexdigest()[:16],
        "telemetry": telemetry.hexdigest()[:16],
        "control": control.hexdigest()[:16],
        "final": hashlib.sha256(final).hexdigest()[:16],
        "counts": json.dumps(counts, sort_keys=True),
    }


if __name__ == "__main__":
    for key, value in digests(run_golden()).items():
        print(f"{key!r}: {value!r},")
