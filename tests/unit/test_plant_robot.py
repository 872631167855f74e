"""Physics of the robot checked against theory and against the conventions of the interface."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from esp32emu.config import RobotConfig, SupportConfig
from esp32emu.plant.robot import GRAVITY, Robot

FREE = SupportConfig(start_held=False)
#: No friction of any kind: what the conservation tests need.
FRICTIONLESS = dataclasses.replace(
    RobotConfig(), bearing_friction_nms=0.0, rolling_resistance=0.0, yaw_friction_nms=0.0
)


def free_robot(params: RobotConfig = FRICTIONLESS, *, contact: bool = True) -> Robot:
    robot = Robot(params, FREE, contact=contact)
    robot.motor_dead = {"left", "right"}
    return robot


def run(robot: Robot, seconds: float, dl: float = 0.0, dr: float = 0.0, dt: float = 0.001) -> None:
    for _ in range(round(seconds / dt)):
        robot.step(dt, dl, dr)


def analytic_free_lambda(p: RobotConfig) -> float:
    """Growth rate of the small-angle fall on free wheels: lambda^2 = M g l a11 / det."""
    a11 = p.body_mass_kg + 2 * p.wheel_mass_kg + 2 * p.wheel_inertia_kgm2 / p.wheel_radius_m**2
    a22 = p.body_pitch_inertia_kgm2 + p.body_mass_kg * p.com_height_m**2
    ml = p.body_mass_kg * p.com_height_m
    return math.sqrt(ml * GRAVITY * a11 / (a11 * a22 - ml * ml))


# ------------------------------------------------------------------ theory
@pytest.mark.parametrize("integrator", ["rk2", "rk4"])
def test_energy_conserved_motors_off_no_friction(integrator: str) -> None:
    """Motors off, no friction, no ground: a large swing through the bottom and back, 5 s."""
    robot = free_robot(dataclasses.replace(FRICTIONLESS, integrator=integrator), contact=False)
    robot.hold(20.0, instant=True)
    robot.release()
    robot._psid = 1.0  # also spin and roll: exercises the pitch/yaw/travel coupling terms
    robot._v = 0.5
    e0 = robot.energy_j()
    worst = 0.0
    for _ in range(5000):
        robot.step(0.001, 0.0, 0.0)
        worst = max(worst, abs(robot.energy_j() - e0))
    assert abs(robot.pitch_deg) > 0  # it did move
    assert worst / abs(e0) < 0.005, f"energy drift {worst / abs(e0):.4%}"


def test_small_angle_fall_time_matches_analytic() -> None:
    """Free wheels: theta(t) = theta0 cosh(lambda t); time from 0.1 deg to 2 deg within 5 %."""
    robot = free_robot()
    robot.hold(0.1, instant=True)
    robot.release()
    t = 0.0
    while robot.pitch_deg < 2.0:
        robot.step(0.001, 0.0, 0.0)
        t += 0.001
    expected = math.acosh(2.0 / 0.1) / analytic_free_lambda(FRICTIONLESS)
    assert t == pytest.approx(expected, rel=0.05)


def _numeric_jacobian(params: RobotConfig) -> np.ndarray:
    """d(state)/dt of the nonlinear model, by finite differences, around upright at rest."""
    eps, h = 1e-6, 1e-7

    def deriv(x: np.ndarray) -> np.ndarray:
        robot = Robot(params, FREE)
        robot._s, robot._th, robot._v, robot._thd = (float(v) for v in x)
        robot._substep(h, 0.0, 0.0)
        return np.array([robot._v, robot._thd, (robot._v - x[2]) / h, (robot._thd - x[3]) / h])

    base = deriv(np.zeros(4))
    cols = []
    for i in range(4):
        dx = np.zeros(4)
        dx[i] = eps
        cols.append((deriv(dx) - base) / eps)
    return np.array(cols).T


def test_linearised_eigenvalues_match_analytic() -> None:
    """Free wheels: eigenvalues {0, 0, +lambda, -lambda}; with motors (duty 0, short-brake ESC)
    the hand-derived linear model matches the nonlinear model's numerical Jacobian."""
    free = dataclasses.replace(FRICTIONLESS, motor_kt_nm_a=1e-9, motor_ke_vs=1e-9)
    lam = analytic_free_lambda(free)
    a, _ = Robot(free, FREE).linearized()
    eig = sorted(np.linalg.eigvals(np.array(a)).real)
    assert eig == pytest.approx([-lam, 0.0, 0.0, lam], abs=1e-6)

    braked = dataclasses.replace(RobotConfig(), esc_zero_coasts=False, rolling_resistance=0.0)
    a_lin = np.array(Robot(braked, FREE).linearized()[0])
    a_num = _numeric_jacobian(braked)
    assert a_num == pytest.approx(a_lin, rel=1e-3, abs=1e-3)
    ev_lin = np.sort_complex(np.linalg.eigvals(a_lin))
    ev_num = np.sort_complex(np.linalg.eigvals(a_num))
    assert ev_num == pytest.approx(ev_lin, rel=1e-3, abs=1e-3)
    assert max(ev_lin.real) > 0  # the upright is unstable without control


# ------------------------------------------------------------------ conventions
def test_forward_duty_drives_forward_and_pitches_back() -> None:
    robot = Robot(RobotConfig(), FREE)
    run(robot, 0.05, 0.5, 0.5)
    assert robot.v_mps > 0 and robot.x_m > 0
    assert robot.pitch_rate_dps < 0  # reaction torque tips the body backwards
    wl, wr = robot.wheel_speeds()
    assert wl > 0 and wr > 0


def test_right_wheel_faster_turns_left() -> None:
    robot = Robot(RobotConfig(), FREE)
    for _ in range(300):
        robot.step(0.001, -0.2, 0.2)
        robot._th = robot._thd = 0.0  # keep it upright: only yaw matters here
    assert robot.yaw_rate_dps > 0
    assert robot.heading_deg > 0
    wl, wr = robot.wheel_speeds()
    assert wr > wl


def test_accel_upright_and_tilted() -> None:
    robot = Robot(RobotConfig(), SupportConfig(start_held=True))
    ax, ay, az = robot.accel_body
    assert (ax, ay, az) == pytest.approx((0.0, 0.0, GRAVITY))
    robot.hold(10.0, instant=True)
    ax, ay, az = robot.accel_body
    assert ax == pytest.approx(-GRAVITY * math.sin(math.radians(10)))
    assert az == pytest.approx(GRAVITY * math.cos(math.radians(10)))


def test_gyro_body_projects_yaw() -> None:
    robot = Robot(RobotConfig(), SupportConfig(start_held=True, start_angle_deg=30.0))
    robot.release()
    robot._psid = math.radians(10.0)
    gx, _, gz = robot.gyro_body
    assert gz == pytest.approx(10.0 * math.cos(math.radians(30)))
    assert gx == pytest.approx(-10.0 * math.sin(math.radians(30)))


# ------------------------------------------------------------------ ground and supports
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_fallen_robot_rests_at_limit_and_never_spins_through(side: float) -> None:
    robot = Robot(RobotConfig(), FREE)
    robot.hold(side * 5.0, instant=True)
    robot.release()
    run(robot, 3.0)
    limit = RobotConfig().fall_limit_deg
    assert robot.pitch_deg == pytest.approx(side * limit)
    assert robot.pitch_rate_dps == 0.0
    assert robot.on_ground
    # Driving "into" the floor keeps it there: the floor holds the pitch.
    run(robot, 1.0, -side, -side)
    assert abs(robot.pitch_deg) <= limit + 1e-9


def test_held_robot_does_not_move_and_wheels_spin_free() -> None:
    robot = Robot(RobotConfig(), SupportConfig(start_held=True, start_angle_deg=3.0))
    run(robot, 1.0, 1.0, 1.0)
    assert robot.held
    assert robot.pitch_deg == pytest.approx(3.0)
    assert robot.x_m == 0.0
    wl, _ = robot.wheel_speeds()
    p = RobotConfig()
    # No-load speed: V = ke w + cb R w / kt (bearing drag is the only load; V sags a little)
    w = robot.battery_v / (p.motor_ke_vs + p.bearing_friction_nms * p.motor_r_ohm / p.motor_kt_nm_a)
    assert wl == pytest.approx(w * p.wheel_radius_m, rel=0.01)
    robot.release()
    assert not robot.held
    assert robot.wheel_speeds() == (0.0, 0.0)
    robot.push(5.0)  # free now: a push moves it
    assert robot.v_mps != 0.0


def test_push_solves_the_mass_matrix() -> None:
    p = RobotConfig()
    robot = Robot(p, FREE)
    robot.push(2.0)
    m, h = p.body_mass_kg, p.com_height_m
    a11 = m + 2 * p.wheel_mass_kg + 2 * p.wheel_inertia_kgm2 / p.wheel_radius_m**2
    a22 = p.body_pitch_inertia_kgm2 + m * h * h
    v, w = robot.v_mps, math.radians(robot.pitch_rate_dps)
    assert a11 * v + m * h * w == pytest.approx(2.0)
    assert m * h * v + a22 * w == pytest.approx(2.0 * h)
    assert w > 0  # a push at the CoM tips the body forward


def test_held_robot_ignores_push() -> None:
    robot = Robot(RobotConfig(), SupportConfig())
    robot.push(10.0)
    assert robot.v_mps == 0.0 and robot.pitch_rate_dps == 0.0


# ------------------------------------------------------------------ motors and battery
def test_battery_sags_under_load_and_fault() -> None:
    p = RobotConfig()
    robot = Robot(p, SupportConfig(start_held=True))
    robot.step(0.001, 0.0, 0.0)
    assert robot.battery_v == pytest.approx(p.battery_v)
    robot.step(0.001, 1.0, 1.0)  # wheels at rest: stall current, clamped by the ESC
    assert robot.current_a == pytest.approx((p.motor_i_max_a, p.motor_i_max_a))
    assert robot.battery_v == pytest.approx(p.battery_v - p.battery_r_ohm * 2 * p.motor_i_max_a)
    robot.battery_sag_v = 3.0
    robot.step(0.001, 0.0, 0.0)
    assert robot.battery_v == pytest.approx(p.battery_v - 3.0)


def test_a_sag_beyond_the_pack_empties_it_and_no_further() -> None:
    p = RobotConfig()
    robot = Robot(p, SupportConfig(start_held=True))
    robot.sag_battery(100.0)
    assert robot.battery_sag_v == p.battery_v
    robot.step(0.001, 0.0, 0.0)
    assert robot.battery_v == 0.0  # was 25.2 - 100 = -74.8
    robot.sag_battery(2.0)
    assert robot.battery_sag_v == 2.0
    robot.sag_battery(0.0)
    robot.step(0.001, 0.0, 0.0)
    assert robot.battery_v == p.battery_v


def test_dead_motor_gives_no_torque() -> None:
    robot = Robot(RobotConfig(), SupportConfig(start_held=True))
    robot.motor_dead = {"left"}
    run(robot, 0.2, 1.0, 1.0)
    wl, wr = robot.wheel_speeds()
    assert wl == 0.0 and wr > 1.0
    assert robot.current_a[0] == 0.0


def test_zero_command_coasts_nonzero_brakes() -> None:
    """A zero command free-wheels (no back-EMF current); a tiny command already brakes."""
    robot = Robot(FRICTIONLESS, SupportConfig(start_held=True))
    run(robot, 0.5, 1.0, 1.0)
    w0 = robot.wheel_speeds()[0]
    run(robot, 0.5, 0.0, 0.0)
    assert robot.wheel_speeds()[0] == pytest.approx(w0)
    run(robot, 0.5, 1e-6, 1e-6)
    assert robot.wheel_speeds()[0] < 0.1 * w0


def test_substeps_for_long_steps() -> None:
    a = Robot(RobotConfig(), FREE)
    b = Robot(RobotConfig(), FREE)
    a.hold(2.0, instant=True)
    a.release()
    b.hold(2.0, instant=True)
    b.release()
    a.step(0.01, 0.1, 0.1)
    run(b, 0.01, 0.1, 0.1)
    assert a.pitch_deg == pytest.approx(b.pitch_deg, rel=1e-9)


def test_duties_are_clamped() -> None:
    a = Robot(RobotConfig(), SupportConfig())
    b = Robot(RobotConfig(), SupportConfig())
    a.step(0.01, 5.0, -5.0)
    b.step(0.01, 1.0, -1.0)
    assert a.wheel_speeds() == b.wheel_speeds()


@pytest.mark.parametrize("integrator", ["rk2", "rk4"])
@pytest.mark.parametrize("impulse", [5.0, 20.0, -40.0])
def test_fast_fall_lands_exactly_on_the_floor(integrator: str, impulse: float) -> None:
    """A hard push: the body hits the floor at speed and stops there (no hovering short of it)."""
    p = dataclasses.replace(RobotConfig(), integrator=integrator)
    robot = Robot(p, FREE)
    robot.push(impulse)
    run(robot, 1.5)
    assert abs(robot.pitch_deg) == pytest.approx(p.fall_limit_deg)
    assert math.copysign(1.0, robot.pitch_deg) == math.copysign(1.0, impulse)
    assert robot.pitch_rate_dps == 0.0
    assert robot.on_ground


def test_hold_turns_the_body_at_hand_speed() -> None:
    """hold(30) from upright: the body turns at hold_rate_dps, the gyro can see it."""
    sup = SupportConfig()
    robot = Robot(RobotConfig(), sup)
    robot.hold(30.0)
    assert robot.pitch_deg == 0.0
    robot.step(0.001, 0.0, 0.0)
    assert robot.pitch_rate_dps == pytest.approx(sup.hold_rate_dps)
    run(robot, 30.0 / sup.hold_rate_dps + 0.01)
    assert robot.pitch_deg == pytest.approx(30.0)
    assert robot.pitch_rate_dps == 0.0
    robot.hold(-5.0, instant=True)
    assert robot.pitch_deg == pytest.approx(-5.0)
