"""The plant skips integrating while provably at rest, and that changes nothing.

A step with zero duties whose result equals its starting state bit for bit is a fixed point;
later steps with the same state and inputs are skipped. These tests compare a robot that
skips with one that always integrates, through held, pushed, lying and faulted phases.
"""

from __future__ import annotations

from esp32emu.config import RobotConfig, SupportConfig
from esp32emu.plant.robot import Robot

HELD = SupportConfig(start_held=True)


def pair() -> tuple[Robot, Robot]:
    """A robot that skips its rests and one that always integrates."""
    params = RobotConfig()
    return Robot(params, HELD), Robot(params, HELD, skip_rest=False)


def same(a: Robot, b: Robot) -> bool:
    return a._state_bytes() == b._state_bytes() and a.battery_v == b.battery_v and a.current_a == b.current_a


def run(robots: tuple[Robot, Robot], steps: int, dl: float = 0.0, dr: float = 0.0) -> None:
    for _ in range(steps):
        for r in robots:
            r.step(0.001, dl, dr)
        assert same(*robots)


def test_held_on_the_stand_is_at_rest_and_identical() -> None:
    robots = pair()
    run(robots, 5)
    assert robots[0].held and robots[0].at_rest


def test_every_phase_matches_an_always_integrating_robot() -> None:
    robots = pair()
    a = robots[0]
    run(robots, 50)
    run(robots, 30, 0.2, 0.2)  # wheels spin in the air: not at rest
    assert not a.at_rest
    run(robots, 200)
    for r in robots:
        r.release()
    run(robots, 300, 0.05, 0.05)
    for r in robots:
        r.push(2.0)
    run(robots, 3000)  # falls and lies on the floor
    for r in robots:
        r.battery_sag_v = 1.0
    run(robots, 50)
    for r in robots:
        r.hold(5.0)
    run(robots, 500)


def test_a_change_to_the_state_ends_the_rest() -> None:
    robot = Robot(RobotConfig(), HELD)
    for _ in range(3):
        robot.step(0.001, 0.0, 0.0)
    assert robot.at_rest
    robot._wl = 5.0  # poked from outside (as a test might): must be integrated
    robot.step(0.001, 0.0, 0.0)
    assert robot._wl != 5.0
    robot2 = Robot(RobotConfig(), HELD)
    for _ in range(3):
        robot2.step(0.001, 0.0, 0.0)
    robot2.battery_sag_v = 2.0  # an input changed
    robot2.step(0.001, 0.0, 0.0)
    assert robot2.battery_v == RobotConfig().battery_v - 2.0


def test_a_motor_fault_is_an_input_of_the_rest() -> None:
    """A step that integrates and proves a rest starts a new rest token; a skipped step keeps it.

    (The token is compared by identity, not patched in: a compiled build's methods cannot be.)
    """
    robot = Robot(RobotConfig(), HELD)
    tokens = []
    for _ in range(5):
        robot.step(0.001, 0.0, 0.0)
        tokens.append(robot.rest_token)
    assert tokens[0] is not None
    assert all(t is tokens[0] for t in tokens)  # the first step proved the rest, the next four were skipped
    robot.motor_dead = {"left"}
    robot.step(0.001, 0.0, 0.0)
    after_fault = robot.rest_token
    assert after_fault is not None and after_fault is not tokens[0]  # new inputs: integrated again
    robot.step(0.001, 0.0, 0.0)
    assert robot.rest_token is after_fault
    robot.step(0.002, 0.0, 0.0)  # another dt is another input
    assert robot.rest_token is not None and robot.rest_token is not after_fault


def test_the_supports_and_a_push_end_the_rest_they_write() -> None:
    """A skipped step compares values, which cannot see a zero's sign flip: the methods that
    write the state end the rest themselves, so the next step integrates and proves it again."""
    robots = pair()
    run(robots, 5)
    a = robots[0]
    for act in (Robot.stand, lambda r: r.hold(0.0), Robot.release):
        assert a.at_rest
        for r in robots:
            act(r)
        assert not a.at_rest
        # back at rest: on the stand, or (released exactly upright) nudged off its balance
        # point, fallen and lying still once its last speed has decayed to an exact zero
        run(robots, 3000 if act is not Robot.release else 15000)
    assert a.at_rest and not a.held
    for r in robots:
        r.push(0.0)  # no value changes; a -0.0 speed would become +0.0
    assert not a.at_rest
    run(robots, 5)
    assert a.at_rest
