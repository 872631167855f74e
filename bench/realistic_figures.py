"""The realistic world's figures on the virtual clock, beside the ideal default's, same run.

What a Jetson reads (telemetry lines as the board emits them) unless a row says "truth":

* ``standstill``: 60 s armed at ``C0,0``, 5 seeds: ``p`` std, dominant frequency, motor RMS;
* ``long``: 10 minutes armed at standstill, one seed: stays ARMED, never past 20 deg (truth);
* ``step``: ``C500,0`` from standstill: peak of ``v`` over its settled value, and the time from
  the board's first new motor frame to the ESC's first new output (the modelled delay);
* ``yaw``: ``C0,1000``: the yaw rate's 10-90 % rise and overshoot, and how long the ESC takes
  to bring the differential command to 90 % of the board's;
* ``push``: the largest push at the centre of mass it recovers from (0.5 N*s steps), and a
  push past traction: how far odometry ``v`` and the true ground speed part;
* ``slope``: a 3 deg cross slope: truth roll and the board's ``r``;
* ``battery``: a 0.03 Ah pack at ``C500,0``: time to the ESC's cut-off against the time the
  pack's charge and curve predict, and the fall after it;
* ``fall``: motors cut at 2 deg, time to 35 deg (truth) against the pendulum integral.

Usage: ``python bench/realistic_figures.py [--rows standstill step ...] [--seeds 1 2 3 4 5]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import statistics
import sys
from pathlib import Path

import numpy as np

from esp32emu import Emulator, VirtualClock
from esp32emu.config import SupportConfig
from esp32emu.plant.battery import LIION_CELL_V
from esp32emu.plant.robot import GRAVITY, Robot
from esp32emu.profile import Profile, load_profile

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _installed import banner
from _spectrum import dominant_hz

PROFILES = ("esp32s3-balance", "realistic")


def with_keys(profile: Profile, **sections: dict[str, object]) -> Profile:
    return profile.replace(**{n: dataclasses.replace(getattr(profile, n), **k) for n, k in sections.items()})


def armed(profile: Profile, seed: int) -> Emulator:
    emu = Emulator(profile, clock=VirtualClock(), seed=seed)
    emu.run_for(1.5)
    emu.feed(b"H\nA\n")
    drive(emu, 3.0, b"H\n")
    return emu


def drive(emu: Emulator, seconds: float, line: bytes, watch=None) -> None:  # type: ignore[no-untyped-def]
    for k in range(round(seconds * 1000)):
        if k % 100 == 0:
            emu.feed(line)
        emu.run_for(emu.dt)
        if watch is not None:
            watch(k)


def telemetry(emu: Emulator, since_ms: int) -> list[dict[str, object]]:
    return [e.data for e in emu.outputs if e.kind == "telemetry" and e.t >= since_ms]


def row_standstill(seeds: list[int]) -> None:
    for name in PROFILES:
        for seed in seeds:
            emu = armed(load_profile(name), seed)
            t0 = emu.board_ms
            drive(emu, 60.0, b"C0,0\n")
            lines = telemetry(emu, t0)
            p = [float(m["p"]) for m in lines]  # type: ignore[arg-type]
            motor = [0.5 * (float(m["ml"]) + float(m["mr"])) for m in lines]  # type: ignore[arg-type]
            rms = math.sqrt(statistics.fmean(x * x for x in motor))
            print(f"standstill {name} seed {seed}: p std {statistics.pstdev(p):.3f} deg, peak {max(map(abs, p)):.2f}, "
                  f"dominant {dominant_hz(p, 50.0):.2f} Hz, motor RMS {rms:.1f}, "
                  f"armed {all(m['st'] == 'ARMED' for m in lines)}, drift {emu.robot.x_m:+.2f} m")  # fmt: skip


def row_long(seeds: list[int]) -> None:
    emu = armed(load_profile("realistic"), seeds[0])
    worst = [0.0]

    def watch(k: int) -> None:
        worst[0] = max(worst[0], abs(emu.robot.pitch_deg))

    drive(emu, 600.0, b"C0,0\n", watch)
    state = emu.board.telemetry()["st"]
    print(f"long realistic seed {seeds[0]}: 600 s, state {state}, worst |pitch| {worst[0]:.2f} deg, "
          f"soc {emu.world.battery.soc if emu.world and emu.world.battery else None}")  # fmt: skip


def _frames_and_wheels(profile: Profile, seed: int, line: bytes, seconds: float) -> list[tuple[object, object]]:
    """Each ms after arming: the board's motor frame and what the wheels get (the ESC's output)."""
    emu = armed(profile, seed)
    esc = emu.world.esc if emu.world is not None else None
    trace: list[tuple[object, object]] = []

    def watch(k: int) -> None:
        frame = emu.board.motor_sent
        trace.append((frame, esc.output if esc is not None else frame))

    drive(emu, seconds, line, watch)
    return trace


def first_response_ms(profile: Profile, seed: int, line: bytes) -> tuple[int, int]:
    """Against the same seed held at ``C0,0``: the ms the board's frames first differ, and the ms
    the wheels' commands first differ (the first wheel response to ``line``)."""
    step = _frames_and_wheels(profile, seed, line, 0.3)
    still = _frames_and_wheels(profile, seed, b"C0,0\n", 0.3)
    frame = next(k for k, (a, b) in enumerate(zip(step, still, strict=True)) if a[0] != b[0])
    wheel = next(k for k, (a, b) in enumerate(zip(step, still, strict=True)) if a[1] != b[1])
    return frame, wheel


def row_step(seeds: list[int]) -> None:
    for name in PROFILES:
        prof = load_profile(name)
        for seed in seeds:
            emu = armed(prof, seed)
            t0 = emu.board_ms
            drive(emu, 8.0, b"C500,0\n")
            v = [float(m["v"]) for m in telemetry(emu, t0)]  # type: ignore[arg-type]
            truth_settled = emu.robot.v_mps
            settled = statistics.fmean(v[-100:])
            frame, wheel = first_response_ms(prof, seed, b"C500,0\n")
            print(f"step {name} seed {seed}: v peak {max(v):.3f} settled {settled:.3f} ratio {max(v) / settled:.3f} "
                  f"(truth now {truth_settled:.3f}); first new frame {frame} ms after C500,0, first wheel response "
                  f"{wheel} ms after it, {wheel - frame} ms after the frame "
                  f"(esc.delay_ms {prof.esc.delay_ms:g})")  # fmt: skip


def rise_overshoot(t: list[float], y: list[float]) -> tuple[float, float]:
    final = statistics.fmean(y[-50:])
    t10 = next(a for a, b in zip(t, y, strict=True) if b >= 0.1 * final)
    t90 = next(a for a, b in zip(t, y, strict=True) if b >= 0.9 * final)
    return t90 - t10, max(y) / final - 1.0


def row_yaw(seeds: list[int]) -> None:
    for name in PROFILES:
        emu = armed(load_profile(name), seeds[0])
        ts: list[float] = []
        rates: list[float] = []
        diffs: list[tuple[float, float]] = []
        esc = emu.world.esc if emu.world is not None else None

        def watch(k: int, emu: Emulator = emu, esc=esc, ts=ts, rates=rates, diffs=diffs) -> None:  # type: ignore[no-untyped-def]
            ts.append(k / 1000.0)
            rates.append(emu.robot.yaw_rate_dps)
            left, right = emu.board.motor_sent
            out = esc.output if esc is not None else (left, right)
            diffs.append((0.5 * (right - left), 0.5 * (out[1] - out[0])))

        drive(emu, 3.0, b"C0,1000\n", watch)
        rise, over = rise_overshoot(ts, rates)
        board_final = statistics.fmean(d[0] for d in diffs[-50:])
        t_board = next(k for k, d in enumerate(diffs) if d[0] >= 0.9 * board_final)
        t_esc = next(k for k, d in enumerate(diffs) if d[1] >= 0.9 * board_final)
        print(f"yaw {name}: yaw rate 10-90 % {rise * 1000:.0f} ms, overshoot {over * 100:.1f} %, differential command "
              f"{board_final:.0f}: board frame at 90 % after {t_board} ms, wheels (ESC) after {t_esc} ms")  # fmt: skip


def recovers(profile: Profile, seed: int, ns: float) -> tuple[bool, float]:
    emu = armed(profile, seed)
    emu.push(ns)
    parted = [0.0]

    def watch(k: int) -> None:
        left, right = emu.robot.wheel_speeds()
        truth = emu.robot.v_mps - emu.robot.params.wheel_radius_m * math.radians(emu.robot.pitch_rate_dps)
        parted[0] = max(parted[0], abs(0.5 * (left + right) - truth))

    drive(emu, 4.0, b"C0,0\n", watch)
    return emu.board.telemetry()["st"] == "ARMED", parted[0]


def row_push(seeds: list[int]) -> None:
    for name in PROFILES:
        prof = load_profile(name)
        ns, tried = 0.5, []
        while ns <= 20.0:
            ok, parted = recovers(prof, seeds[0], ns)
            tried.append(f"{ns:g}:{'ok' if ok else 'fell'}/{parted:.2f}")
            if not ok:
                break
            ns += 0.5
        print(f"push {name} (N*s:outcome/largest |odometry v - truth| m/s): {' '.join(tried)}")


def row_slope(seeds: list[int]) -> None:
    for name in PROFILES:
        emu = armed(with_keys(load_profile(name), floor={"cross_slope_deg": 3.0}), seeds[0])
        drive(emu, 5.0, b"C0,0\n")
        r = [float(m["r"]) for m in telemetry(emu, emu.board_ms - 2000)]  # type: ignore[arg-type]
        mount = load_profile(name).imu.mount_roll_deg
        print(f"slope {name}: cross slope 3.0 deg, truth roll {emu.robot.roll_deg:.3f} deg, board r mean "
              f"{statistics.fmean(r):.2f} deg (IMU mounted at {mount:+.1f} deg of roll)")  # fmt: skip


def row_battery(seeds: list[int]) -> None:
    prof = with_keys(load_profile("realistic"), battery={"capacity_ah": 0.03})
    emu = armed(prof, seeds[0])
    assert emu.world is not None and emu.world.battery is not None and emu.world.esc is not None
    pack, esc = emu.world.battery, emu.world.esc
    amps: list[float] = []
    marks: dict[str, float] = {}

    def watch(k: int) -> None:
        left, right = emu.robot.current_a
        dl, dr = (emu.robot.clamp_duty(x / 1000.0) for x in esc.output)
        amps.append(dl * left + dr * right)
        if esc.cut_out and "cut" not in marks:
            marks["cut"] = k / 1000.0
            marks["soc"] = pack.soc
        if "cut" in marks and "fall" not in marks and abs(emu.robot.pitch_deg) > 60.0:
            marks["fall"] = k / 1000.0

    drive(emu, 1200.0, b"C500,0\n", watch)
    if "cut" not in marks:
        print("battery: no cut-off within 1200 s")
        return
    mean_a = statistics.fmean(amps[: round(marks["cut"] * 1000)])
    cells = prof.robot.battery_v / LIION_CELL_V[-1][1]
    cell_at_cut = (prof.esc.cutoff_v + mean_a * prof.robot.battery_r_ohm) / cells
    soc_cut = next(
        s0 + (s1 - s0) * (cell_at_cut - v0) / (v1 - v0)
        for (s0, v0), (s1, v1) in itertools.pairwise(LIION_CELL_V)
        if v0 <= cell_at_cut <= v1
    )
    predicted = (1.0 - soc_cut) * 0.03 * 3600.0 / mean_a
    print(f"battery: 0.03 Ah at C500,0, mean pack current {mean_a:.2f} A: cut-off after {marks['cut']:.1f} s at soc "
          f"{marks['soc']:.3f}; predicted {predicted:.1f} s "
          f"(soc {soc_cut:.3f} where OCV - I R = {prof.esc.cutoff_v} V); "
          f"fell {marks.get('fall', float('nan')) - marks['cut']:.2f} s after the cut-off")  # fmt: skip


def pendulum_integral(profile: Profile, start_deg: float, end_deg: float) -> float:
    """Time from ``start_deg`` at rest to ``end_deg`` on free frictionless wheels: energy and the
    travel momentum conserved, ``t = integral dtheta / theta'(theta)``."""
    p = profile.robot
    a11 = p.body_mass_kg + 2 * p.wheel_mass_kg + 2 * p.wheel_inertia_kgm2 / p.wheel_radius_m**2
    a22 = p.body_pitch_inertia_kgm2 + p.body_mass_kg * p.com_height_m**2
    ml = p.body_mass_kg * p.com_height_m
    th0, th1 = math.radians(start_deg), math.radians(end_deg)
    # theta = th0 + u^2 removes the square-root singularity at the start.
    u = np.linspace(0.0, math.sqrt(th1 - th0), 200_001)
    th = th0 + u * u
    m_eff = a22 - (ml * np.cos(th)) ** 2 / a11
    rate = np.sqrt(np.maximum(2.0 * ml * GRAVITY * (math.cos(th0) - np.cos(th)) / m_eff, 1e-300))
    start_rate_per_u = math.sqrt(2.0 * ml * GRAVITY * math.sin(th0) / (a22 - (ml * math.cos(th0)) ** 2 / a11))
    integrand = np.where(u > 0, 2.0 * u / rate, 2.0 / start_rate_per_u)
    return float(np.trapezoid(integrand, u) if hasattr(np, "trapezoid") else np.trapz(integrand, u))


def fall_time(profile: Profile, frictionless: bool) -> float:
    """Truth: seconds from 2 deg at rest to 35 deg with both motors cut, on the profile's floor."""
    params = profile.robot
    if frictionless:
        params = dataclasses.replace(params, bearing_friction_nms=0.0, rolling_resistance=0.0, yaw_friction_nms=0.0)
    robot = Robot(params, SupportConfig(start_held=True, start_angle_deg=2.0))
    robot.set_floor(profile.floor.slope_deg, profile.floor.cross_slope_deg)
    robot.set_traction(profile.floor.tyre_friction)
    robot.motor_dead = {"left", "right"}
    robot.release()
    t = 0.0
    while robot.pitch_deg < 35.0:
        robot.step(0.001, 0.0, 0.0)
        t += 0.001
    return t


def row_fall(seeds: list[int]) -> None:
    for name in PROFILES:
        prof = load_profile(name)
        level = with_keys(prof, floor={"slope_deg": 0.0, "cross_slope_deg": 0.0})
        exact = pendulum_integral(prof, 2.0, 35.0)
        bare = fall_time(level, True)
        print(f"fall {name}: 2 -> 35 deg, motors cut, level floor, frictionless wheels {bare:.3f} s against the "
              f"pendulum integral {exact:.3f} s ({(bare / exact - 1) * 100:+.1f} %); on the profile's floor "
              f"{fall_time(prof, True):.3f} s; with its bearing and rolling friction "
              f"{fall_time(prof, False):.3f} s")  # fmt: skip


ROWS = {
    "standstill": row_standstill,
    "long": row_long,
    "step": row_step,
    "yaw": row_yaw,
    "push": row_push,
    "slope": row_slope,
    "battery": row_battery,
    "fall": row_fall,
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    args = p.parse_args()
    banner()
    for row in args.rows:
        ROWS[row](args.seeds)
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
