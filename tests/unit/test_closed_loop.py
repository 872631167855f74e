"""Each attitude filter judged in the closed loop of the real board: how well it balances and
how close its estimate stays to the true pitch, with and without a gyro bias step.

The board runs as it ships (boot calibration, ``A``, safety, 50 Hz motor frames) on a virtual
clock, with only ``imu.filter`` chosen; the SPEC-level acceptance tests (driving, pushes,
e-stops) are in ``test_closed_loop_emulator.py``.
"""

from __future__ import annotations

import dataclasses
import math
import statistics

import pytest

from esp32emu import Emulator, load_profile
from tests.unit.test_closed_loop_emulator import armed, drive, events

#: CPU-bound runs on the virtual clock: on a loaded CI machine (``-n 8`` beside busy processes)
#: they take many times their quiet duration, which is not a hang.
pytestmark = pytest.mark.timeout(900)


def balancing(filter_name: str, seed: int = 1) -> Emulator:
    """A board with ``filter_name`` as its attitude filter, armed and balancing."""
    p = load_profile()
    return armed(seed, p.replace(imu=dataclasses.replace(p.imu, filter=filter_name)))


def run_logged(emu: Emulator, seconds: float) -> dict[str, float]:
    """Run ``seconds`` with a Jetson heartbeat; the true pitch, the estimate's error and the drift."""
    pitch: list[float] = []
    err: list[float] = []
    x0 = emu.robot.x_m
    drift = [0.0]

    def probe(e: Emulator) -> None:
        pitch.append(e.robot.pitch_deg)
        err.append(e.robot.pitch_deg - e.board.pitch_deg)
        drift[0] = max(drift[0], abs(e.robot.x_m - x0))

    drive(emu, seconds, b"H\n", probe)
    return {
        "pitch_rms": math.sqrt(statistics.fmean(p * p for p in pitch)),
        "pitch_max": max(map(abs, pitch)),
        "err_rms": math.sqrt(statistics.fmean(e * e for e in err)),
        "drift": drift[0],
    }


@pytest.mark.parametrize("filter_name", ["complementary", "kalman"])
def test_each_filter_balances_in_place_60s(filter_name: str) -> None:
    emu = balancing(filter_name)
    st = run_logged(emu, 60.0)
    print(filter_name, st)
    assert not events(emu, "disarmed")
    assert st["pitch_rms"] < 0.5
    assert st["pitch_max"] < 2.0
    assert st["drift"] < 0.3
    assert st["err_rms"] < 0.5


@pytest.mark.parametrize("filter_name", ["complementary", "kalman"])
def test_a_gyro_bias_step_offsets_the_complementary_estimate_and_not_the_kalman(filter_name: str) -> None:
    """A 2 deg/s gyro bias step after calibration, for both filters.

    Both keep it up. The complementary filter's estimate is offset by bias x tau (the speed
    loop's integral leans the set-point to match, so the true pitch still sits at the balance
    point); the Kalman filter learns the bias and stays within a few hundredths.
    """
    emu = balancing(filter_name)
    emu.set_fault("gyro_bias", dps=2.0)
    drive(emu, 10.0, b"H\n")  # settled after the step
    st = run_logged(emu, 20.0)
    print(filter_name, st)
    assert not events(emu, "disarmed")
    assert st["pitch_rms"] < 0.5
    if filter_name == "kalman":
        assert st["err_rms"] < 0.2
    else:
        a = emu.profile.imu.alpha
        assert st["err_rms"] == pytest.approx(2.0 * emu.dt * a / (1 - a), rel=0.1)


def test_the_closed_loop_is_reproducible_from_its_seed() -> None:
    runs = {}
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        emu = balancing("complementary", seed)
        trace: list[tuple[float, float, float]] = []
        drive(emu, 1.0, b"H\n", lambda e, out=trace: out.append((e.robot.pitch_deg, e.board.pitch_deg, e.robot.x_m)))
        runs[name] = trace
    assert runs["a"] == runs["b"]
    assert runs["c"] != runs["a"]
