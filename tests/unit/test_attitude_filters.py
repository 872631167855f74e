"""Attitude filters: accelerometer geometry, convergence, bias handling, purity, lazy filterpy."""

from __future__ import annotations

import ast
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest

from esp32emu.config import ImuConfig
from esp32emu.firmware import attitude
from esp32emu.firmware.attitude import (
    ComplementaryFilter,
    KalmanFilter,
    accel_pitch_roll,
    make_attitude_filter,
)
from esp32emu.plant.imu import ImuSample

#: CPU-bound runs on the virtual clock: on a loaded CI machine (``-n 8`` beside busy processes)
#: they take many times their quiet duration, which is not a hang.
pytestmark = pytest.mark.timeout(900)

G = 9.80665


def still(pitch_deg: float, roll_deg: float = 0.0, gy: float = 0.0) -> ImuSample:
    """The sample of a robot at rest at that attitude (pitch about y, then roll about x)."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    c = math.cos(p)
    return ImuSample(-G * math.sin(p), G * c * math.sin(r), G * c * math.cos(r), 0.0, gy, 0.0)


@pytest.mark.parametrize("pitch", [-30.0, -5.0, 0.0, 2.5, 40.0])
def test_accel_pitch_roll_geometry(pitch: float) -> None:
    p, r = accel_pitch_roll(still(pitch, 3.0))
    assert p == pytest.approx(pitch)
    assert r == pytest.approx(3.0)


def test_leaning_forward_is_positive_pitch() -> None:
    # Leaning forward: gravity's reaction has a negative body-x component.
    assert accel_pitch_roll(ImuSample(-1.0, 0.0, 9.7, 0, 0, 0))[0] > 0


@pytest.mark.parametrize("kind", ["complementary", "kalman"])
def test_converges_to_accelerometer_angle(kind: str) -> None:
    f = make_attitude_filter(dataclasses.replace(ImuConfig(), filter=kind))
    f.reset(0.0, 0.0)
    for _ in range(20000):
        f.update(still(5.0, -2.0), 0.001)
    assert f.pitch_deg == pytest.approx(5.0, abs=0.05)
    assert f.roll_deg == pytest.approx(-2.0, abs=0.05)


def test_complementary_follows_gyro_fast() -> None:
    """A 100 deg/s rotation for 50 ms is tracked by the gyro, not lagged by the accelerometer."""
    f = ComplementaryFilter(0.998)
    f.reset(0.0, 0.0)
    for k in range(50):
        f.update(still(0.1 * (k + 1), gy=100.0), 0.001)
    assert f.pitch_deg == pytest.approx(5.0, abs=0.1)
    assert f.pitch_rate_dps == 100.0


def test_kalman_learns_gyro_bias() -> None:
    f = KalmanFilter(ImuConfig())
    f.reset(0.0, 0.0)
    for _ in range(20000):
        f.update(still(0.0, gy=2.0), 0.001)
    assert f.bias_dps == pytest.approx(2.0, abs=0.1)
    assert f.pitch_rate_dps == pytest.approx(0.0, abs=0.1)
    assert abs(f.pitch_deg) < 0.05
    alpha = ImuConfig().alpha
    c = ComplementaryFilter(alpha)
    c.reset(0.0, 0.0)
    for _ in range(40000):
        c.update(still(0.0, gy=2.0), 0.001)
    # the complementary filter is offset by bias * tau (tau = dt alpha / (1 - alpha) = 2 s)
    assert c.pitch_deg == pytest.approx(2.0 * 0.001 * alpha / (1 - alpha), rel=0.02)


@pytest.mark.parametrize("kind", ["complementary", "kalman"])
def test_nan_sample_propagates_then_recovers(kind: str) -> None:
    f = make_attitude_filter(dataclasses.replace(ImuConfig(), filter=kind))
    f.reset(0.0, 0.0)
    nan = float("nan")
    f.update(ImuSample(nan, nan, nan, nan, nan, nan), 0.001)
    assert math.isnan(f.pitch_deg) and math.isnan(f.pitch_rate_dps)
    f.update(still(7.0), 0.001)
    assert f.pitch_deg == pytest.approx(7.0, abs=0.01)  # restarted from the accelerometer


def test_attitude_module_is_pure() -> None:
    tree = ast.parse(Path(attitude.__file__).with_name("attitude.py").read_text())
    banned = {"os", "socket", "threading", "select", "selectors", "time"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names = {(node.module or "").split(".")[0]}
        else:
            continue
        assert not names & banned, f"attitude imports {names & banned}"


def test_filterpy_imported_only_for_kalman() -> None:
    code = (
        "import sys\n"
        "from esp32emu.config import ImuConfig\n"
        "from esp32emu.firmware.attitude import make_attitude_filter\n"
        "make_attitude_filter(ImuConfig())\n"
        "assert 'filterpy' not in sys.modules and 'scipy' not in sys.modules, 'eager import'\n"
        "import dataclasses\n"
        "make_attitude_filter(dataclasses.replace(ImuConfig(), filter='kalman'))\n"
        "assert 'filterpy' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
