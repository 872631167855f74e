"""IMU sensor model: what it reads, its noise, bias and faults, all reproducible from a seed."""

from __future__ import annotations

import dataclasses
import math
import random
import statistics

import pytest

from esp32emu.config import ImuConfig, RobotConfig, SupportConfig
from esp32emu.plant.imu import Imu, ImuSample
from esp32emu.plant.robot import GRAVITY, Robot

#: CPU-bound runs on the virtual clock: on a loaded CI machine (``-n 8`` beside busy processes)
#: they take many times their quiet duration, which is not a hang.
pytestmark = pytest.mark.timeout(900)


def held(angle: float = 0.0) -> Robot:
    return Robot(RobotConfig(), SupportConfig(start_held=True, start_angle_deg=angle))


def samples(imu: Imu, robot: Robot, n: int) -> list[ImuSample]:
    return [imu.sample(robot, 0.001) for _ in range(n)]


def test_reads_gravity_and_bias_with_noise() -> None:
    cfg = ImuConfig()
    imu = Imu(cfg, random.Random(3))
    ss = samples(imu, held(), 20000)
    az = [s.az for s in ss]
    gy = [s.gy for s in ss]
    assert statistics.fmean(az) == pytest.approx(GRAVITY, abs=0.005)
    assert statistics.pstdev(az) == pytest.approx(cfg.accel_noise_mps2, rel=0.05)
    assert statistics.fmean(gy) == pytest.approx(imu.bias_dps[1], abs=0.005)
    assert statistics.pstdev(gy) == pytest.approx(cfg.gyro_noise_dps, rel=0.05)


def test_tilt_shows_in_accelerometer() -> None:
    imu = Imu(dataclasses.replace(ImuConfig(), accel_noise_mps2=0.0), random.Random(1))
    s = imu.sample(held(10.0), 0.001)
    assert s.ax == pytest.approx(-GRAVITY * math.sin(math.radians(10.0)))


def test_seeded_and_per_boot_bias() -> None:
    a = Imu(ImuConfig(), random.Random(7))
    b = Imu(ImuConfig(), random.Random(7))
    robot = held()
    assert samples(a, robot, 100) == samples(b, robot, 100)
    first = a.bias_dps
    assert any(abs(x) > 0 for x in first)
    a.reboot()
    assert a.bias_dps != first
    assert Imu(ImuConfig(), random.Random(8)).bias_dps != first


def test_noise_is_each_blocks_seeded_normals_in_order() -> None:
    """The noise comes in chunks, but it is the stream of whole blocks: block i's numbers are
    numpy's ``standard_normal`` from a generator seeded with the board's i-th 64-bit draw, so a
    seeded run reads what it read when each block was drawn at once."""
    from numpy.random import default_rng

    block = 4096 * 6
    cfg = dataclasses.replace(ImuConfig(), accel_noise_mps2=1.0, gyro_noise_dps=1.0, gyro_drift_dps_per_s=0.0)
    imu = Imu(cfg, random.Random(5))
    imu.bias_dps = (0.0, 0.0, 0.0)  # every axis but az then reads exactly its noise number
    got = samples(imu, held(), 10_000)
    shadow = random.Random(5)
    for _ in range(3):  # the boot bias, drawn as Imu.reboot draws it
        shadow.gauss(0.0, 1.0)
    expected: list[float] = []
    while len(expected) < 6 * len(got):
        expected += default_rng(shadow.getrandbits(64)).standard_normal(block).tolist()
    for i, s in enumerate(got):
        n = expected[6 * i : 6 * i + 6]
        assert (s.ax, s.ay, s.gx, s.gy, s.gz) == (n[0], n[1], n[3], n[4], n[5]), f"sample {i}"


def test_bias_sigma_matches_config() -> None:
    rng = random.Random(11)
    cfg = ImuConfig()
    imu = Imu(cfg, rng)
    draws: list[float] = []
    for _ in range(2000):
        imu.reboot()
        draws.extend(imu.bias_dps)
    assert statistics.pstdev(draws) == pytest.approx(cfg.gyro_bias_dps, rel=0.08)


def test_drift_is_a_random_walk() -> None:
    cfg = dataclasses.replace(ImuConfig(), gyro_noise_dps=0.0, gyro_drift_dps_per_s=0.1)
    finals = []
    for seed in range(60):
        imu = Imu(cfg, random.Random(seed))
        b = imu.bias_dps[1]
        for _ in range(1000):
            s = imu.sample(held(), 0.001)
        finals.append(s.gy - b)
    # after 1 s a random walk of 0.1 deg/s/sqrt(s) has spread 0.1 deg/s
    assert statistics.pstdev(finals) == pytest.approx(0.1, rel=0.3)


def test_fault_knobs() -> None:
    imu = Imu(ImuConfig(), random.Random(1))
    robot = held()
    base = statistics.pstdev(s.az for s in samples(imu, robot, 5000))
    imu.noise_factor = 5.0
    assert statistics.pstdev(s.az for s in samples(imu, robot, 5000)) == pytest.approx(5 * base, rel=0.1)
    imu.noise_factor = 1.0
    imu.extra_gyro_bias_dps = 2.0
    mean_gy = statistics.fmean(s.gy for s in samples(imu, robot, 5000))
    assert mean_gy == pytest.approx(imu.bias_dps[1] + 2.0, abs=0.01)
    imu.stuck = True
    last = imu.sample(robot, 0.001)
    assert imu.sample(robot, 0.001) is last
    imu.stuck = False
    imu.nan = True
    s = imu.sample(robot, 0.001)
    assert not s.is_finite() and all(math.isnan(v) for v in (s.ax, s.ay, s.az, s.gx, s.gy, s.gz))
    imu.nan = False
    assert imu.sample(robot, 0.001).is_finite()


def test_turning_shows_in_gyro_and_centripetal_accel() -> None:
    robot = Robot(RobotConfig(), SupportConfig(start_held=False))
    robot._v, robot._psid = 1.0, math.radians(30.0)
    imu = Imu(dataclasses.replace(ImuConfig(), gyro_noise_dps=0.0, accel_noise_mps2=0.0), random.Random(1))
    s = imu.sample(robot, 0.001)
    assert s.gz - imu.bias_dps[2] == pytest.approx(30.0)
    assert s.ay == pytest.approx(math.radians(30.0))  # v * yaw rate, towards the turn (left)
