"""Balance PID cascade: signs, clamps, anti-windup, reset, steering."""

from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import pytest

from esp32emu.config import BalanceConfig
from esp32emu.firmware import balance
from esp32emu.firmware.balance import BalanceController


def ctl(**gains: float) -> BalanceController:
    return BalanceController(dataclasses.replace(BalanceConfig(), **gains), motor_max=1000, drive_max=1000)


def tick(c: BalanceController, **kw: float) -> tuple[int, int]:
    args: dict[str, float] = dict(
        pitch_deg=0.0,
        pitch_rate_dps=0.0,
        speed_mps=0.0,
        yaw_rate_dps=0.0,
        drive_speed=0,
        drive_steer=0,
        dt=0.001,
    )
    args.update(kw)
    return c.update(**args)  # type: ignore[arg-type]


def test_lean_forward_drives_forward() -> None:
    c = ctl()
    left, right = tick(c, pitch_deg=2.0)
    assert left == right > 0
    assert tick(ctl(), pitch_deg=-2.0)[0] < 0
    assert tick(ctl(), pitch_rate_dps=10.0)[0] > 0


def test_output_is_int_and_clamped() -> None:
    c = ctl()
    left, right = tick(c, pitch_deg=30.0, pitch_rate_dps=300.0)
    assert (left, right) == (1000, 1000)
    assert isinstance(left, int)
    assert tick(ctl(), pitch_deg=-40.0) == (-1000, -1000)


def test_speed_setpoint_asks_for_forward_lean() -> None:
    c = ctl()
    for _ in range(200):
        tick(c, drive_speed=500)
    assert c.target_pitch_deg > 0
    assert c.target_speed_mps == pytest.approx(0.2 * BalanceConfig().accel_max_mps2)  # ramping
    for _ in range(1000):
        tick(c, drive_speed=500)
    assert c.target_speed_mps == pytest.approx(0.5)  # speed_max_mps 1.0 at 1000
    assert c.target_pitch_deg <= BalanceConfig().max_tilt_deg


def test_steering_is_differential_right_faster_for_left_turn() -> None:
    c = ctl()
    left, right = tick(c, drive_steer=600)
    assert right > left
    assert right == -left  # balanced, at rest: pure differential
    assert c.target_yaw_rate_dps == pytest.approx(54.0)
    left2, right2 = tick(ctl(), drive_steer=600, yaw_rate_dps=54.0)
    assert right2 - left2 < right - left  # already turning: less correction


def test_integrators_clamped_and_reset() -> None:
    c = ctl(ki=50.0, integral_limit=100.0)
    for _ in range(100_000):
        tick(c, pitch_deg=1.0, pitch_rate_dps=0.0)
    assert c._i_pitch * 50.0 == pytest.approx(100.0)
    assert abs(c._i_speed * c.gains.speed_ki) <= c.gains.max_tilt_deg + 1e-9
    c.reset()
    assert c._i_pitch == 0.0 and c._i_speed == 0.0
    assert tick(c) == (0, 0)


def test_speed_integral_only_near_setpoint() -> None:
    c = ctl()
    for _ in range(1000):
        tick(c, speed_mps=0.5)  # far from 0: conditional integration holds the integral
    assert c._i_speed == 0.0
    for _ in range(1000):
        tick(c, speed_mps=0.05)
    assert c._i_speed == pytest.approx(-0.05, rel=1e-6)


def test_gain_schedule_raises_gain_with_speed() -> None:
    a = tick(ctl(schedule_mps=1.0), pitch_deg=1.0, speed_mps=1.0)
    b = tick(ctl(), pitch_deg=1.0, speed_mps=1.0)
    assert a[0] > b[0]


def test_nan_input_gives_zero() -> None:
    assert tick(ctl(), pitch_deg=math.nan) == (0, 0)


def test_balance_module_is_pure() -> None:
    tree = ast.parse(Path(balance.__file__).with_name("balance.py").read_text())
    banned = {"os", "socket", "threading", "select", "selectors", "time"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            assert not {m.split(".")[0] for m in mods} & banned
