"""Closed loop on a bare harness: Robot + Imu + filter + controller, no board around them.

The loop is what the board does every tick (1 kHz control, 50 Hz zero-order-hold motor frames,
ideal boot calibration), so filters and tuning can be judged on their own. The SPEC-level
acceptance tests through the real firmware are in ``test_closed_loop_emulator.py``.
"""

from __future__ import annotations

import dataclasses
import math
import random
import statistics
from dataclasses import dataclass, field

import pytest

from esp32emu.firmware.attitude import accel_pitch_roll, make_attitude_filter
from esp32emu.firmware.balance import BalanceController
from esp32emu.plant.imu import Imu, ImuSample
from esp32emu.plant.robot import Robot
from esp32emu.profile import Profile, load_profile

#: CPU-bound runs on the virtual clock: on a loaded CI machine (``-n 8`` beside busy processes)
#: they take many times their quiet duration, which is not a hang.
pytestmark = pytest.mark.timeout(900)


@dataclass
class Harness:
    """The control loop of the board, minus protocol and safety (tilt cut-off kept)."""

    profile: Profile = field(default_factory=load_profile)
    seed: int = 1
    filter: str | None = None

    def __post_init__(self) -> None:
        p = self.profile
        imu_cfg = p.imu if self.filter is None else dataclasses.replace(p.imu, filter=self.filter)
        self.robot = Robot(p.robot, p.support)
        self.imu = Imu(imu_cfg, random.Random(self.seed))
        self.att = make_attitude_filter(imu_cfg)
        self.ctl = BalanceController(p.balance, motor_max=p.motor.max, drive_max=p.jetson.drive_max)
        self.dt = 1.0 / p.firmware.control_hz
        self.every = p.firmware.control_hz // p.firmware.motor_hz
        self.k = 0
        self.frame = (0, 0)
        self.armed = False
        self.drive = (0, 0)
        self.log: list[tuple[float, float, float, float]] = []  # t, true pitch, est pitch, x
        self.bias = self.imu.bias_dps  # an ideal boot calibration
        self.att.reset(*accel_pitch_roll(self.imu.sample(self.robot, self.dt)))

    def arm(self) -> None:
        self.ctl.reset()
        self.robot.release()
        self.armed = True

    def run(self, seconds: float) -> None:
        r, dt, bx, by, bz = self.robot, self.dt, *self.bias
        mmax = float(self.profile.motor.max)
        tilt = self.profile.safety.tilt_fault_deg
        for _ in range(round(seconds / dt)):
            s = self.imu.sample(r, dt)
            s = ImuSample(s.ax, s.ay, s.az, s.gx - bx, s.gy - by, s.gz - bz)
            self.att.update(s, dt)
            if self.armed and abs(self.att.pitch_deg) > tilt:
                self.armed = False
            out = (0, 0)
            if self.armed:
                wl, wr = r.wheel_speeds()
                out = self.ctl.update(
                    pitch_deg=self.att.pitch_deg,
                    pitch_rate_dps=self.att.pitch_rate_dps,
                    speed_mps=0.5 * (wl + wr),
                    yaw_rate_dps=s.gz,
                    drive_speed=self.drive[0],
                    drive_steer=self.drive[1],
                    dt=dt,
                )
            if self.k % self.every == 0:
                self.frame = out
            r.step(dt, self.frame[0] / mmax, self.frame[1] / mmax)
            self.k += 1
            self.log.append((self.k * dt, r.pitch_deg, self.att.pitch_deg, r.x_m))

    def stats(self, since: float) -> dict[str, float]:
        rows = [row for row in self.log if row[0] >= since]
        return {
            "pitch_rms": math.sqrt(statistics.fmean(p * p for _, p, _, _ in rows)),
            "pitch_max": max(abs(p) for _, p, _, _ in rows),
            "err_rms": math.sqrt(statistics.fmean((p - e) ** 2 for _, p, e, _ in rows)),
            "drift": max(abs(x) for *_, x in rows),
        }


def balancing(filter_name: str | None = None, seed: int = 1) -> Harness:
    h = Harness(filter=filter_name, seed=seed)
    h.run(0.5)
    h.arm()
    h.run(2.0)
    return h


@pytest.mark.parametrize("filter_name", ["complementary", "kalman"])
def test_balances_in_place_60s(filter_name: str) -> None:
    h = balancing(filter_name)
    t0 = h.k * h.dt
    h.run(60.0)
    st = h.stats(t0)
    print(filter_name, st)
    assert h.armed
    assert st["pitch_rms"] < 0.5
    assert st["pitch_max"] < 2.0
    assert st["drift"] < 0.3
    assert st["err_rms"] < 0.5


@pytest.mark.parametrize("filter_name", ["complementary", "kalman"])
@pytest.mark.parametrize("fault", ["noise5", "bias2"])
def test_still_balances_with_imu_faults(filter_name: str, fault: str) -> None:
    """``imu_noise`` x5 and a 2 deg/s gyro bias step after calibration, for both filters.

    Both keep it up. The complementary filter's estimate is offset by bias x tau (2 s: 4 deg;
    the speed loop's integral leans the set-point to match, so the true pitch still sits at the
    balance point); the Kalman filter learns the bias and stays within a few hundredths.
    """
    h = balancing(filter_name)
    if fault == "noise5":
        h.imu.noise_factor = 5.0
    else:
        h.imu.extra_gyro_bias_dps = 2.0
    t0 = h.k * h.dt
    h.run(30.0)
    st = h.stats(t0 + 10.0)  # settled after the step
    print(filter_name, fault, st)
    assert h.armed
    assert st["pitch_rms"] < 0.5
    assert st["pitch_max"] < 2.0
    if fault == "bias2":
        if filter_name == "kalman":
            assert st["err_rms"] < 0.2
        else:
            a = h.profile.imu.alpha
            assert st["err_rms"] == pytest.approx(2.0 * h.dt * a / (1 - a), rel=0.1)
    else:
        assert st["err_rms"] < 0.5


def test_push_1ns_recovered_within_2s() -> None:
    h = balancing()
    t0 = h.k * h.dt
    h.robot.push(1.0)
    h.run(4.0)
    late = [row for row in h.log if row[0] >= t0 + 2.0]
    assert h.armed
    assert max(abs(p) for _, p, _, _ in late) < 0.5


def test_reproducible_from_seed() -> None:
    a, b = balancing(seed=5), balancing(seed=5)
    a.run(1.0)
    b.run(1.0)
    assert a.log == b.log
    c = balancing(seed=6)
    c.run(1.0)
    assert c.log != a.log
