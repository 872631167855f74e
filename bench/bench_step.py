"""Bench: microseconds per full control step and virtual-clock speed versus real time.

Three loops of the same length, all measured in this run so the numbers can be compared on
any machine:

* ``reference``: a bare Python loop doing a handful of float operations per iteration (what
  "one step of nothing" costs here);
* ``plant+fw-core``: plant (Robot), IMU, attitude filter and balance controller at 1 kHz with a
  50 Hz motor frame, the physics/control share of a step;
* ``emulator``: ``Emulator.step()`` (the whole board: protocol, safety, mode, telemetry,
  plant), balancing armed, when ``esp32emu.emulator`` is importable.

Each is run ``--repeat`` times and the best is kept (the least disturbed by other load).
Usage: ``python bench/bench_step.py [--seconds 20] [--repeat 3] [--filter kalman]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import random
import sys
import time

from esp32emu.firmware.attitude import accel_pitch_roll, make_attitude_filter
from esp32emu.firmware.balance import BalanceController
from esp32emu.plant.imu import Imu, ImuSample
from esp32emu.plant.robot import Robot
from esp32emu.profile import load_profile

sys.path.insert(0, os.path.dirname(__file__))
from _installed import banner


def bench_reference(steps: int) -> float:
    """Seconds for a bare loop of ``steps`` iterations with a few float operations."""
    x = 0.0
    v = 0.001
    t0 = time.perf_counter()
    for i in range(steps):
        x = x * 0.999 + v
        v = -v if i & 1 else v
    dt = time.perf_counter() - t0
    assert x == x
    return dt


def bench_core(steps: int, filter_name: str | None) -> float:
    """Seconds for ``steps`` ticks of plant + IMU + filter + controller, balancing."""
    prof = load_profile()
    imu_cfg = prof.imu if filter_name is None else dataclasses.replace(prof.imu, filter=filter_name)
    robot = Robot(prof.robot, dataclasses.replace(prof.support, start_held=False))
    imu = Imu(imu_cfg, random.Random(1))
    filt = make_attitude_filter(imu_cfg)
    ctl = BalanceController(prof.balance, motor_max=prof.motor.max, drive_max=prof.jetson.drive_max)
    filt.reset(*accel_pitch_roll(imu.sample(robot, 0.001)))
    bx, by, bz = imu.bias_dps
    dt = 1.0 / prof.firmware.control_hz
    every = prof.firmware.control_hz // prof.firmware.motor_hz
    mmax = float(prof.motor.max)
    frame = (0, 0)
    t0 = time.perf_counter()
    for k in range(steps):
        s = imu.sample(robot, dt)
        filt.update(ImuSample(s.ax, s.ay, s.az, s.gx - bx, s.gy - by, s.gz - bz), dt)
        wl, wr = robot.wheel_speeds()
        out = ctl.update(
            pitch_deg=filt.pitch_deg,
            pitch_rate_dps=filt.pitch_rate_dps,
            speed_mps=0.5 * (wl + wr),
            yaw_rate_dps=s.gz - bz,
            drive_speed=0,
            drive_steer=0,
            dt=dt,
        )
        if k % every == 0:
            frame = out
        robot.step(dt, frame[0] / mmax, frame[1] / mmax)
    el = time.perf_counter() - t0
    if abs(robot.pitch_deg) > 5.0:
        raise SystemExit(f"bench robot fell over (pitch {robot.pitch_deg:.1f})")
    return el


def bench_emulator(steps: int, filter_name: str | None) -> float | None:
    """Seconds for ``steps`` calls of ``Emulator.step()`` while armed and balancing."""
    try:
        from esp32emu.clock import VirtualClock
        from esp32emu.emulator import Emulator
    except ImportError:
        return None
    prof = load_profile()
    if filter_name is not None:
        prof = prof.replace(imu=dataclasses.replace(prof.imu, filter=filter_name))
    emu = Emulator(profile=prof, clock=VirtualClock(), seed=1)
    emu.keep_outputs = False
    emu.run_for(1.5)
    emu.feed(b"A\n")
    emu.run_for(1.0)
    t0 = time.perf_counter()
    for _ in range(steps):
        emu.step()
    el = time.perf_counter() - t0
    if abs(emu.robot.pitch_deg) > 5.0:
        raise SystemExit(f"bench emulator robot fell over (pitch {emu.robot.pitch_deg:.1f})")
    return el


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="virtual seconds per loop")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--filter", choices=("complementary", "kalman"), default=None)
    a = ap.parse_args(argv)
    banner()
    hz = load_profile().firmware.control_hz
    steps = round(a.seconds * hz)
    ref = min(bench_reference(steps) for _ in range(a.repeat))
    rows: list[tuple[str, float]] = [("reference (bare loop)", ref)]
    rows.append(("plant+imu+filter+pid", min(bench_core(steps, a.filter) for _ in range(a.repeat))))
    emu_runs = [bench_emulator(steps, a.filter) for _ in range(a.repeat)]
    if all(r is not None for r in emu_runs):
        rows.append(("emulator full step", min(r for r in emu_runs if r is not None)))
    print(
        f"{steps} steps at {hz} Hz ({a.seconds:g} s virtual), best of {a.repeat}, "
        f"filter {a.filter or 'profile default'}"
    )
    print(f"{'loop':24} {'us/step':>9} {'x real time':>12} {'x reference':>12}")
    for name, el in rows:
        us = el / steps * 1e6
        print(f"{name:24} {us:9.2f} {a.seconds / el:12.1f} {el / ref:12.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
