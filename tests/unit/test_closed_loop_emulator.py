"""SPEC §6 acceptance through the whole board: arming with ``A``, driving with ``C``, pushes,
``E``, IMU faults — the firmware, safety logic and physics together on a virtual clock."""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections.abc import Callable

import pytest

from esp32emu import Emulator, VirtualClock, load_profile
from esp32emu.profile import Profile

#: CPU-bound runs on the virtual clock: on a loaded CI machine (``-n 8`` beside busy processes)
#: they take many times their quiet duration, which is not a hang.
pytestmark = pytest.mark.timeout(900)


def armed(seed: int = 1, profile: Profile | None = None) -> Emulator:
    """Boot, calibrate, ``A``, wait out the arming hold: balancing, released by the arming."""
    emu = Emulator(profile or load_profile(), clock=VirtualClock(), seed=seed)
    assert emu.run_until(lambda e: e.board.calibrator.calibrated, 5.0)
    assert emu.robot.held
    emu.feed(b"A\n")
    assert emu.run_until(lambda e: any(ev.get("ev") == "armed" for ev in e.events()), 2.0)
    assert not emu.robot.held
    emu.run_for(1.0)
    return emu


def drive(
    emu: Emulator,
    seconds: float,
    command: bytes | None = None,
    probe: Callable[[Emulator], None] | None = None,
    every_ms: int = 100,
) -> None:
    """Run ``seconds``, repeating ``command`` every ``every_ms`` as a Jetson would."""
    for k in range(round(seconds * emu.control_hz)):
        if command is not None and k % every_ms == 0:
            emu.feed(command)
        emu.run_for(emu.dt)
        if probe is not None:
            probe(emu)


def events(emu: Emulator, name: str) -> list[dict[str, object]]:
    return [ev for ev in emu.events() if ev.get("ev") == name]


def test_balances_in_place_60s() -> None:
    emu = armed()
    pitch: list[float] = []
    err: list[float] = []

    def probe(e: Emulator) -> None:
        pitch.append(e.robot.pitch_deg)
        err.append(e.robot.pitch_deg - e.board.pitch_deg)

    x0 = emu.robot.x_m
    drive(emu, 60.0, b"H\n", probe)
    rms = math.sqrt(statistics.fmean(p * p for p in pitch))
    err_rms = math.sqrt(statistics.fmean(d * d for d in err))
    print(f"pitch rms {rms:.3f} max {max(map(abs, pitch)):.3f} err rms {err_rms:.3f} drift {emu.robot.x_m - x0:.4f} m")
    assert rms < 0.5
    assert max(map(abs, pitch)) < 2.0
    assert abs(emu.robot.x_m - x0) < 0.3
    assert err_rms < 0.5
    assert not events(emu, "disarmed")
    assert emu.board.telemetry()["st"] == "ARMED"


@pytest.mark.parametrize("speed", [500, -500])
def test_drive_forward_and_back_then_stop(speed: int) -> None:
    emu = armed()
    target = emu.profile.balance.speed_max_mps * speed / emu.profile.jetson.drive_max
    v: list[float] = []
    drive(emu, 2.0, f"C{speed},0\n".encode(), lambda e: v.append(e.robot.v_mps))
    reached = [k for k, x in enumerate(v) if x * math.copysign(1.0, target) >= 0.8 * abs(target)]
    print(
        f"C{speed}: 80 % of {target} m/s after {reached[0] if reached else None} ms, "
        f"telemetry v {emu.board.telemetry()['v']}"
    )
    assert reached, f"never reached 80 % of {target} m/s (best {max(v, key=abs):.3f})"
    assert v[-1] * math.copysign(1.0, target) >= 0.8 * abs(target)
    assert emu.board.telemetry()["v"] == pytest.approx(emu.robot.v_mps, abs=0.05)
    stop: list[float] = []
    drive(emu, 2.0, b"C0,0\n", lambda e: stop.append(e.robot.v_mps))
    moving = [k for k, x in enumerate(stop) if abs(x) > 0.05]
    print(f"C0,0: below 0.05 m/s from {moving[-1] + 1 if moving else 0} ms")
    assert abs(stop[-1]) < 0.05
    assert not moving or moving[-1] < 2000 - 200  # stopped, and stayed stopped
    assert not events(emu, "disarmed")


def test_turn_in_place_steady_yaw_rate() -> None:
    emu = armed()
    yaw: list[float] = []
    drive(emu, 4.0, b"C0,600\n", lambda e: yaw.append(e.robot.yaw_rate_dps))
    steady = yaw[2000:]
    target = emu.profile.balance.yaw_rate_max_dps * 0.6
    mean, sd = statistics.fmean(steady), statistics.pstdev(steady)
    print(f"C0,600: yaw rate {mean:.2f} +/- {sd:.2f} deg/s (target {target})")
    assert mean > 0  # + steer turns left
    assert mean == pytest.approx(target, rel=0.1)
    assert sd < 0.05 * mean
    assert emu.board.telemetry()["gz"] == pytest.approx(mean, abs=2.0)
    assert not events(emu, "disarmed")


def test_push_1ns_recovered_within_2s() -> None:
    emu = armed()
    emu.push(1.0)
    late: list[float] = []
    drive(emu, 2.0, b"H\n")
    drive(emu, 1.0, b"H\n", lambda e: late.append(e.robot.pitch_deg))
    assert max(map(abs, late)) < 0.5
    assert not events(emu, "disarmed")


def test_push_40ns_falls_tilt_disarm_and_zero_frames() -> None:
    emu = armed()
    emu.push(40.0)
    assert emu.run_until(lambda e: bool(events(e, "disarmed")), 2.0)
    assert events(emu, "disarmed")[0]["why"] == "tilt"
    t_cut = emu.board_ms
    emu.run_for(2.0)
    frames = [o.data for o in emu.outputs if o.kind == "motor" and o.t > t_cut]
    assert len(frames) >= 90
    assert all(f["l"] == 0 and f["r"] == 0 for f in frames)
    assert abs(emu.robot.pitch_deg) == pytest.approx(emu.profile.robot.fall_limit_deg, abs=0.1)  # floor


def test_estop_falls_past_35_deg_in_time() -> None:
    emu = armed()
    emu.feed(b"E\n")
    t0 = emu.now_ms
    assert emu.run_until(lambda e: abs(e.robot.pitch_deg) > 35.0, 3.0)
    fall_s = (emu.now_ms - t0) / 1000
    print(f"E: past 35 deg after {fall_s:.3f} s")
    assert 0.3 <= fall_s <= 2.0
    frames = [o.data for o in emu.outputs if o.kind == "motor" and o.t > t0 + 20]
    assert frames and all(f["l"] == 0 and f["r"] == 0 for f in frames)


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_estop_fall_time_other_seeds(seed: int) -> None:
    emu = armed(seed)
    emu.feed(b"E\n")
    t0 = emu.now_ms
    assert emu.run_until(lambda e: abs(e.robot.pitch_deg) > 35.0, 3.0)
    assert 0.3 <= (emu.now_ms - t0) / 1000 <= 2.0


@pytest.mark.parametrize("filter_name", ["complementary", "kalman"])
@pytest.mark.parametrize(("fault", "params"), [("imu_noise", {"factor": 5.0}), ("gyro_bias", {"dps": 2.0})])
def test_still_balances_with_imu_fault(filter_name: str, fault: str, params: dict[str, float]) -> None:
    p = load_profile()
    emu = armed(profile=p.replace(imu=dataclasses.replace(p.imu, filter=filter_name)))
    emu.set_fault(fault, **params)
    drive(emu, 10.0, b"H\n")
    pitch: list[float] = []
    err: list[float] = []

    def probe(e: Emulator) -> None:
        pitch.append(e.robot.pitch_deg)
        err.append(e.robot.pitch_deg - e.board.pitch_deg)

    drive(emu, 20.0, b"H\n", probe)
    rms = math.sqrt(statistics.fmean(x * x for x in pitch))
    err_rms = math.sqrt(statistics.fmean(x * x for x in err))
    print(f"{filter_name} {fault}: pitch rms {rms:.3f} max {max(map(abs, pitch)):.3f} err rms {err_rms:.3f}")
    assert not events(emu, "disarmed")
    assert rms < 0.5 and max(map(abs, pitch)) < 2.0


def test_battery_telemetry_sags_while_driving() -> None:
    emu = armed()
    rest = emu.board.telemetry()["bat"]
    low: list[tuple[float, float]] = []
    drive(emu, 1.0, b"C1000,0\n", lambda e: low.append((e.robot.battery_v, max(e.robot.current_a))))
    volts, _ = min(low)
    assert volts < rest - 0.02  # accelerating to 1 m/s at the ramp limit draws current
    assert max(amps for _, amps in low) > 0.5
    emu.set_fault("battery_sag", volts=2.0)
    drive(emu, 0.1, b"C0,0\n")
    assert emu.board.telemetry()["bat"] < rest - 1.5
