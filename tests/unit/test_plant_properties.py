"""Properties of the plant under arbitrary inputs: it stays physical whatever it is told."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from esp32emu.config import RobotConfig, SupportConfig
from esp32emu.plant.robot import Robot
from esp32emu.profile import load_profile

#: CPU-bound runs on the virtual clock: on a loaded CI machine (``-n 8`` beside busy processes)
#: they take many times their quiet duration, which is not a hang.
pytestmark = pytest.mark.timeout(900)

duty = st.floats(min_value=-1.5, max_value=1.5, allow_nan=False)
action = st.one_of(
    st.tuples(st.just("drive"), duty, duty, st.integers(1, 200)),
    st.tuples(st.just("push"), st.floats(-60.0, 60.0), st.just(0.0), st.just(0)),
    st.tuples(st.just("hold"), st.floats(-90.0, 90.0), st.just(0.0), st.just(0)),
    st.tuples(st.just("release"), st.just(0.0), st.just(0.0), st.just(0)),
    st.tuples(st.just("dead"), st.sampled_from([0.0, 1.0, 2.0, 3.0]), st.just(0.0), st.just(0)),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(action, min_size=1, max_size=25))
def test_never_through_the_floor_and_always_finite(actions: list[tuple[str, float, float, int]]) -> None:
    p = RobotConfig()
    robot = Robot(p, SupportConfig(start_held=False))
    sides = [set(), {"left"}, {"right"}, {"left", "right"}]
    for kind, a, b, n in actions:
        if kind == "drive":
            for _ in range(n):
                robot.step(0.001, a, b)
                if not robot.held:
                    assert abs(robot.pitch_deg) <= p.fall_limit_deg + 1e-9
        elif kind == "push":
            robot.push(a)
        elif kind == "hold":
            robot.hold(a)
        elif kind == "release":
            robot.release()
        else:
            robot.motor_dead = sides[int(a)]
        values = (
            robot.pitch_deg,
            robot.pitch_rate_dps,
            robot.v_mps,
            robot.x_m,
            robot.yaw_rate_dps,
            robot.battery_v,
            *robot.accel_body,
            *robot.wheel_speeds(),
        )
        assert all(math.isfinite(v) for v in values)
        # The pack never reads above open circuit by more than regen can lift it, nor below zero.
        assert 0.0 < robot.battery_v < 2 * p.battery_v


@settings(max_examples=30, deadline=None)
@given(st.floats(-30.0, 30.0), st.floats(-2.0, 2.0))
def test_passive_with_friction_energy_never_grows(angle: float, v0: float) -> None:
    """Motors open-circuit (dead), friction on: the mechanical energy can only go down."""
    robot = Robot(RobotConfig(), SupportConfig(start_held=False), contact=False)
    robot.motor_dead = {"left", "right"}
    robot.hold(angle, instant=True)
    robot.release()
    robot._v = v0
    e = robot.energy_j()
    for _ in range(300):
        robot.step(0.001, 0.0, 0.0)
        e_new = robot.energy_j()
        assert e_new <= e + 1e-6 * max(1.0, abs(e))
        e = e_new


def test_shipped_profile_matches_documented_defaults() -> None:
    """The profile's [robot]/[imu]/[balance]/[support] tables and the dataclass defaults agree,
    so the numbers documented in the TOML are the ones a bare ``RobotConfig()`` uses."""
    prof = load_profile()
    for section in ("robot", "imu", "balance", "support"):
        cfg = getattr(prof, section)
        assert cfg == type(cfg)(), f"[{section}] differs from {type(cfg).__name__}() defaults"
    assert dataclasses.asdict(prof.robot)
