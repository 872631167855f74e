"""The realistic world's effects, each on the virtual clock: ESC path, slip, Hall odometry,
floor, IMU errors, the pack and its cut-off, and the `realistic` profile balancing under all of it."""

from __future__ import annotations

import dataclasses
import itertools
import math
import random
import statistics

import pytest

from esp32emu import Emulator, VirtualClock
from esp32emu.config import BatteryConfig, EscConfig, FloorConfig, ImuConfig, RobotConfig, SupportConfig
from esp32emu.errors import ProfileError
from esp32emu.firmware.attitude import accel_pitch_roll
from esp32emu.plant.battery import Battery
from esp32emu.plant.esc import Esc
from esp32emu.plant.floor import Floor
from esp32emu.plant.hall import STOPPED_S, HallOdometry
from esp32emu.plant.imu import Imu
from esp32emu.plant.robot import Robot
from esp32emu.profile import Profile, load_profile, profile_from_dict

FREE = SupportConfig(start_held=False)
HELD = SupportConfig(start_held=True)


def _with(profile: Profile, **sections: dict[str, object]) -> Profile:
    return profile.replace(
        **{name: dataclasses.replace(getattr(profile, name), **keys) for name, keys in sections.items()}
    )


def _esc_run(
    esc: Esc, commands: list[tuple[int, float]], until_us: int, step_us: int = 1000
) -> list[tuple[int, float]]:
    """Step ``esc`` every ``step_us``; ``commands`` are (from_us, command) for both wheels."""
    out = []
    command = 0.0
    pending = list(commands)
    for us in range(0, until_us, step_us):
        while pending and pending[0][0] <= us:
            command = pending.pop(0)[1]
        left, _ = esc.drive(us, command, command, 25.0, step_us / 1e6)
        out.append((us, left))
    return out


# ------------------------------------------------------------------ the ESC
def test_first_wheel_command_comes_no_earlier_than_the_delay() -> None:
    esc = Esc(EscConfig(delay_ms=30.0, loop_ms=1.0))
    trace = _esc_run(esc, [(100_000, 400.0)], 200_000)
    first = next(us for us, v in trace if v != 0.0)
    assert first >= 100_000 + 30_000
    assert first <= 100_000 + 30_000 + 1_000  # and at the next loop after it arrives


def test_rate_limit_takes_the_modelled_time_to_full_scale() -> None:
    """EFeru's default: 30 units a 5 ms loop, so 0 -> 1000 takes 34 loops (>= 167 ms)."""
    esc = Esc(EscConfig(loop_ms=5.0, rate_per_loop=30.0))
    trace = _esc_run(esc, [(0, 1000.0)], 400_000)
    steps = [b - a for (_, a), (_, b) in itertools.pairwise(trace)]
    assert max(steps) == pytest.approx(30.0)
    full = next(us for us, v in trace if v == 1000.0)
    assert full == 33 * 5000  # loop 0 gives 30, loop 33 the last 10
    loops_on_the_way = sum(1 for us, v in trace if us % 5000 == 0 and 0.0 < v < 1000.0)
    assert (loops_on_the_way + 1) * 5.0 >= 167.0  # 34 loops of 5 ms to reach full scale


def test_filter_is_first_order_per_loop() -> None:
    esc = Esc(EscConfig(loop_ms=5.0, filter=0.1))
    trace = dict(_esc_run(esc, [(0, 100.0)], 20_000))
    assert trace[0] == pytest.approx(10.0)
    assert trace[5000] == pytest.approx(19.0)
    assert trace[4000] == trace[0]  # held between loops


def test_deadband_releases_the_bridge_below_it() -> None:
    esc = Esc(EscConfig(loop_ms=1.0, deadband=20.0))
    assert _esc_run(esc, [(0, 15.0)], 5000)[-1][1] == 0.0
    esc = Esc(EscConfig(loop_ms=1.0, deadband=20.0))
    assert _esc_run(esc, [(0, -25.0)], 5000)[-1][1] == -25.0


def test_cut_off_latches_below_the_filtered_bus_voltage() -> None:
    esc = Esc(EscConfig(loop_ms=1.0, cutoff_v=20.0))
    for k in range(100):
        assert esc.drive(k * 1000, 300.0, 300.0, 24.0, 0.001) == (300.0, 300.0)
    k = 100
    while not esc.cut_out:
        esc.drive(k * 1000, 300.0, 300.0, 19.0, 0.001)
        k += 1
    # the 0.5 s filter: 24 -> below 20 V takes 0.5 ln(5/1) = 0.8 s of 19 V
    assert 700 <= k - 100 <= 900
    assert esc.drive(k * 1000 + 1000, 300.0, 300.0, 25.0, 0.001) == (0.0, 0.0)


# ------------------------------------------------------------------ traction
def _drive_robot(robot: Robot, seconds: float, duty: float) -> list[tuple[float, float, bool]]:
    trace = []
    for _ in range(round(seconds * 1000)):
        robot.step(0.001, duty, duty)
        left, right = robot.wheel_speeds()
        trace.append(
            (
                0.5 * (left + right),
                robot.v_mps - robot.params.wheel_radius_m * math.radians(robot.pitch_rate_dps),
                robot.slipping,
            )
        )
    return trace


def test_past_the_traction_limit_the_wheels_spin_and_odometry_leaves_the_truth() -> None:
    slippery = Robot(RobotConfig(), FREE)
    slippery.set_traction(0.15)
    trace = _drive_robot(slippery, 0.2, 1.0)
    assert any(s for _, _, s in trace)
    odometry, truth, _ = trace[-1]
    assert odometry - truth > 0.2  # the wheels spin faster than the robot moves


def test_without_a_traction_limit_odometry_is_the_truth() -> None:
    grippy = Robot(RobotConfig(), FREE)
    trace = _drive_robot(grippy, 0.2, 1.0)
    assert not any(s for _, _, s in trace)
    assert all(o == pytest.approx(t, abs=1e-9) for o, t, _ in trace)


def test_slipping_wheels_grip_again_once_the_drive_stops() -> None:
    robot = Robot(RobotConfig(), FREE)
    robot.set_traction(0.15)
    _drive_robot(robot, 0.1, 1.0)
    assert robot.slipping
    _drive_robot(robot, 0.3, 0.0)
    assert not robot.slipping


# ------------------------------------------------------------------ Hall odometry
def test_hall_odometry_reads_in_counts_and_stops_reading_after_the_timeout() -> None:
    hall = HallOdometry(90, 0.0825)
    per = hall.metres_per_count
    assert per == pytest.approx(2 * math.pi * 0.0825 / 90)
    reads = [hall.read((0.1, -0.1), 0.001)[0] for _ in range(1000)]
    assert hall.counts == (17, -18)  # 0.1 m in 5.76 mm counts (the right one floors below 0)
    settled = [v for v in reads[200:] if v != 0.0]
    assert all(abs(v - 0.1) < 0.02 for v in settled)
    for v in settled:  # one count's travel over a whole number of 1 ms reads
        periods = per / v / 0.001
        assert periods == pytest.approx(round(periods), abs=1e-6)
    for _ in range(round(STOPPED_S * 1000) + 1):
        still = hall.read((0.0, 0.0), 0.001)
    assert still == (0.0, 0.0)


# ------------------------------------------------------------------ the floor
def test_cross_slope_rolls_the_body_and_the_board_reads_it() -> None:
    profile = _with(load_profile(), floor={"cross_slope_deg": 3.0})
    emu = Emulator(profile, clock=VirtualClock(), seed=2)
    assert emu.robot.roll_deg == pytest.approx(3.0)
    emu.run_for(2.0)
    assert emu.board.snapshot()["r"] == pytest.approx(3.0, abs=0.3)
    level = Emulator(clock=VirtualClock(), seed=2)
    level.run_for(2.0)
    assert abs(level.board.snapshot()["r"]) < 0.3


def test_slope_along_rolls_a_free_robot_downhill() -> None:
    robot = Robot(RobotConfig(), FREE)
    robot.motor_dead = {"left", "right"}
    robot.set_floor(5.0, 0.0)
    for _ in range(300):
        robot.step(0.001, 0.0, 0.0)
    assert robot.v_mps < -0.1


def test_turning_on_a_slope_turns_it_into_roll() -> None:
    robot = Robot(RobotConfig(), FREE)
    robot.set_floor(4.0, 0.0)
    assert robot.roll_deg == pytest.approx(0.0)
    robot._psi = math.pi / 2  # facing left of the start: the rise is now on the right
    robot.set_floor(4.0, 0.0)
    assert robot.roll_deg == pytest.approx(-4.0)


def _bumped(seed: int) -> tuple[int, list[float]]:
    robot = Robot(RobotConfig(), FREE)
    floor = Floor(FloorConfig(bump_ns=0.2, bump_hz=20.0), random.Random(f"floor:{seed}"))
    pitches = []
    for _ in range(2000):
        robot.step(0.001, 0.0, 0.0)
        floor.tick(robot, 0.001)
        pitches.append(robot.pitch_deg)
    return floor.bumps, pitches


def test_seeded_bumps_are_reproducible_and_another_seed_differs() -> None:
    count, pitches = _bumped(4)
    assert 20 <= count <= 60  # Poisson at 20/s over 2 s
    assert _bumped(4) == (count, pitches)
    assert _bumped(5)[1] != pitches


def test_a_high_step_stops_a_slow_robot_and_a_low_one_is_climbed() -> None:
    for height, climbs in ((0.05, False), (0.005, True)):
        robot = Robot(RobotConfig(), FREE)
        robot.hold(0.0, instant=True)
        robot.release()
        robot._v = 0.4
        floor = Floor(FloorConfig(step_x_m=0.05, step_height_m=height), random.Random(0))
        for _ in range(300):
            robot.step(0.001, 0.0, 0.0)
            floor.tick(robot, 0.001)
        assert floor.on_step is climbs
        assert (floor.step_stops > 0) is not climbs
        if climbs:
            assert robot.v_mps < 0.4 * (0.0825 - 0.005) / 0.0825 + 1e-6  # lost speed at the edge
        else:
            assert robot.position_xy[0] < 0.06


def test_a_bad_world_value_names_the_key_and_its_range() -> None:
    with pytest.raises(ProfileError, match=r"esc\.filter = 0\.0: out of range, allowed 0\.001 to 1\.0"):
        profile_from_dict({"esc": {"filter": 0.0}})
    with pytest.raises(ProfileError, match=r"floor\.tyre_friction"):
        profile_from_dict({"floor": {"tyre_friction": -1.0}})
    with pytest.raises(ProfileError, match=r"battery\.curve"):
        profile_from_dict({"battery": {"curve": "lead"}})


# ------------------------------------------------------------------ the IMU
def test_a_misaligned_imu_reads_a_standing_pitch_and_roll() -> None:
    robot = Robot(RobotConfig(), HELD)
    imu = Imu(
        ImuConfig(mount_pitch_deg=2.0, mount_roll_deg=-1.0, accel_noise_mps2=0.0, gyro_noise_dps=0.0), random.Random(1)
    )
    pitch, roll = accel_pitch_roll(imu.sample(robot, 0.001))
    assert pitch == pytest.approx(2.0, abs=1e-6)
    assert roll == pytest.approx(-1.0, abs=1e-6)


def test_accel_bias_and_bias_instability_come_from_their_own_source() -> None:
    params = ImuConfig(accel_bias_mps2=0.3, gyro_bias_instability_dps=0.05, gyro_bias_tau_s=1.0)
    robot = Robot(RobotConfig(), HELD)
    plain = Imu(ImuConfig(), random.Random(1))
    imperfect = Imu(params, random.Random(1), world_rng=random.Random(9))
    assert plain.bias_dps == imperfect.bias_dps  # the IMU's own stream is untouched
    assert any(abs(b) > 0.01 for b in imperfect.accel_bias_mps2)
    wander = [imperfect.sample(robot, 0.001).gy - plain.sample(robot, 0.001).gy for _ in range(3000)]
    assert statistics.pstdev(wander) > 0.01


def test_noise_density_sets_the_per_sample_sigma() -> None:
    imu = Imu(ImuConfig(gyro_noise_density=0.005), random.Random(1), sample_hz=1000.0)
    assert imu._gyro_noise_dps == pytest.approx(0.005 * math.sqrt(500.0))


# ------------------------------------------------------------------ the pack
def test_charge_falls_with_the_current_and_the_curve_follows() -> None:
    pack = Battery(BatteryConfig(capacity_ah=1.0), 25.2)
    assert pack.open_circuit_v() == pytest.approx(25.2)
    pack.draw(3.6, 500.0)  # 0.5 Ah
    assert pack.soc == pytest.approx(0.5)
    assert pack.open_circuit_v() == pytest.approx(25.2 * 3.80 / 4.2)
    pack.draw(36.0, 1000.0)
    assert pack.soc == 0.0 and pack.open_circuit_v() == pytest.approx(25.2 * 3.0 / 4.2)


def test_the_pack_runs_down_to_the_cut_off_the_motors_stop_and_the_robot_falls() -> None:
    profile = _with(
        load_profile(),
        battery={"capacity_ah": 0.004, "start_soc": 0.2},
        esc={"cutoff_v": 20.2},
    )
    emu = Emulator(profile, clock=VirtualClock(), seed=3)
    emu.run_for(1.5)
    emu.feed(b"H\nA\n")
    fell_at = None
    for k in range(120_000):
        if k % 100 == 0:
            emu.feed(b"C600,0\n")
        emu.run_for(emu.dt)
        if emu.world is not None and emu.world.esc is not None and emu.world.esc.cut_out and fell_at is None:
            cut_at = k
            fell_at = -1
        if fell_at == -1 and abs(emu.robot.pitch_deg) > 60:
            fell_at = k
            break
    assert fell_at is not None and fell_at > 0, "the ESC never cut out, or the robot stayed up"
    assert emu.world is not None and emu.world.battery is not None
    assert emu.world.battery.soc < 0.2
    assert emu.state()["robot"]["esc_cut_out"] is True
    assert emu.world.esc is not None and emu.world.esc.output == (0.0, 0.0)
    assert fell_at - cut_at < 3000


# ------------------------------------------------------------------ the whole world
def _armed(profile: Profile, seed: int) -> Emulator:
    emu = Emulator(profile, clock=VirtualClock(), seed=seed)
    emu.run_for(1.5)
    emu.feed(b"H\nA\n")
    emu.run_for(1.5)
    return emu


def test_default_profile_builds_no_world() -> None:
    assert Emulator(clock=VirtualClock()).world is None
    assert Emulator(load_profile("realistic"), clock=VirtualClock()).world is not None


@pytest.mark.timeout(300)
def test_realistic_balances_20_s_with_a_wobble_and_a_working_motor_command() -> None:
    emu = _armed(load_profile("realistic"), seed=11)
    pitches, motors = [], []
    for k in range(20_000):
        if k % 100 == 0:
            emu.feed(b"H\n")
        emu.run_for(emu.dt)
        assert abs(emu.robot.pitch_deg) < 20.0, f"fell at {k} ms"
        if k % 20 == 0:
            pitches.append(emu.robot.pitch_deg)
            left, right = emu.board.motor_sent
            motors.append(0.5 * (left + right))
    assert emu.board.snapshot()["st"] == "ARMED"
    assert 0.3 <= statistics.pstdev(pitches) <= 3.0
    assert math.sqrt(statistics.fmean(m * m for m in motors)) >= 15.0
    assert abs(emu.robot.x_m) < 2.0


# ------------------------------------------------------------------ live faults
def test_floor_slope_fault_rolls_the_robot_and_clearing_restores_the_profile_floor() -> None:
    emu = Emulator(clock=VirtualClock(), seed=1)
    emu.set_fault("floor_slope", deg=0.0, cross_deg=2.5)
    assert emu.state()["robot"]["roll"] == pytest.approx(2.5)
    emu.clear_fault("floor_slope")
    assert emu.state()["robot"]["roll"] == 0.0


def test_bump_fault_strikes_the_axle_once() -> None:
    emu = _armed(load_profile(), seed=1)
    before = emu.robot.v_mps
    emu.set_fault("bump", ns=2.0)
    assert emu.robot.v_mps > before + 0.05
    assert "bump" not in emu.faults  # momentary


def test_esc_latency_fault_delays_the_wheels_on_the_ideal_profile_and_clears() -> None:
    emu = _armed(load_profile(), seed=1)
    emu.set_fault("esc_latency", ms=40.0)
    assert emu.world is not None and emu.world.esc is not None
    esc = emu.world.esc
    frame_at = output_at = None
    frame, output = emu.board.motor_sent, esc.output
    for k in range(300):
        if k % 100 == 0:
            emu.feed(b"C800,0\n")
        emu.run_for(emu.dt)
        if frame_at is None and emu.board.motor_sent != frame:
            frame_at = k
            output = esc.output
        if frame_at is not None and output_at is None and esc.output != output:
            output_at = k
    assert frame_at is not None and output_at is not None
    assert output_at - frame_at >= 40  # ms: the frame reached the wheels 40 ms after it was sent
    emu.clear_fault("esc_latency")
    assert esc.extra_delay_us == 0


def test_esc_latency_steps_the_time_to_the_first_wheel_response() -> None:
    esc = Esc(EscConfig(delay_ms=10.0, loop_ms=1.0))
    esc.extra_delay_us = 30_000
    first = next(us for us, v in _esc_run(esc, [(0, 400.0)], 100_000) if v != 0.0)
    assert first >= 40_000


def test_battery_low_fault_drops_the_voltage_and_clearing_gives_the_pack_back() -> None:
    emu = Emulator(clock=VirtualClock(), seed=1)
    emu.run_for(0.1)
    full = emu.robot.battery_v
    emu.set_fault("battery_low", soc=0.05)
    emu.run_for(0.1)
    assert emu.state()["robot"]["soc"] == pytest.approx(0.05)
    assert emu.robot.battery_v == pytest.approx(25.2 * 3.30 / 4.2, abs=0.05)
    emu.clear_fault("battery_low")
    emu.run_for(0.1)
    assert emu.state()["robot"]["soc"] is None
    assert emu.robot.battery_v == full


def test_battery_low_on_a_draining_pack_restores_its_own_charge() -> None:
    emu = Emulator(load_profile("realistic"), clock=VirtualClock(), seed=1)
    emu.run_for(0.1)
    assert emu.world is not None and emu.world.battery is not None
    before = emu.world.battery.soc
    emu.set_fault("battery_low", soc=0.01)
    emu.set_fault("battery_low", soc=0.02)  # set again: the charge to restore is still the first
    emu.clear_fault("battery_low")
    assert emu.world.battery.soc == before
