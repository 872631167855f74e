"""``esp32emu scenario --virtual``: seed ranges and numeric profile keys in ``--matrix``, a fault
schedule laid over the steps (``--inject``), and the safety invariants (``--invariants``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from esp32emu.errors import FaultError
from esp32emu.scenario import EXIT_BAD_FILE, EXIT_FAILED, EXIT_PASS, main
from esp32emu.scenario.schedule import ScheduledFault, parse_injection
from esp32emu.scenario.suite import parse_matrix

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ARM_HOLD = str(EXAMPLES / "checklist_arm_hold.toml")
ARM_SHORT = str(EXAMPLES / "campaign_arm.toml")


def test_seed_ranges_and_numeric_profile_keys_expand_in_the_matrix() -> None:
    assert [v["seed"] for v in parse_matrix(["seed=1..3,7"])] == ["1", "2", "3", "7"]
    assert [v["safety.arm_tilt_deg"] for v in parse_matrix(["safety.arm_tilt_deg=5..15/3"])] == ["5", "10", "15"]
    assert [v["safety.arm_tilt_deg"] for v in parse_matrix(["safety.arm_tilt_deg=2.5,4"])] == ["2.5", "4"]
    assert [v["safety.arm_hold_ms"] for v in parse_matrix(["safety.arm_hold_ms=100..200/3"])] == ["100", "150", "200"]
    assert len(parse_matrix(["seed=1..10000", "profile=esp32s3-balance,legacy-rc-only"])) == 20_000


@pytest.mark.parametrize(
    ("item", "words"),
    [
        ("seed=5..1", "ends before it starts"),
        ("seed=1..x", "whole numbers or a range"),
        ("safety.arm_tilt_deg=5..15", "A..B/N"),
        ("safety.arm_tilt_deg=5..15/0", "A..B/N"),
        ("safety.arm_hold_ms=1..2/3", "takes whole numbers"),
        ("safety.nope=1", "numeric profile key"),
        ("estop.disarms=1", "numeric profile key"),  # a flag, not a number
    ],
)
def test_bad_ranges_and_keys_are_clear_errors(item: str, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_matrix([item])


def test_a_profile_key_changes_the_board_and_needs_the_virtual_clock(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([ARM_HOLD, "--virtual", "--matrix", "safety.arm_hold_ms=500"]) == EXIT_PASS
    # a 2 s hold: the "armed within 300 ms" step after the 400 ms wait fails
    assert main([ARM_HOLD, "--virtual", "--matrix", "safety.arm_hold_ms=2000"]) == EXIT_FAILED
    assert "step #5 failed" in capsys.readouterr().out
    assert main([ARM_HOLD, "--matrix", "safety.arm_hold_ms=2000"]) == EXIT_BAD_FILE
    assert "needs --virtual" in capsys.readouterr().err


def test_a_profile_key_the_profile_refuses_stops_before_any_run(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([ARM_HOLD, "--virtual", "--matrix", "safety.arm_tilt_deg=10,50"]) == EXIT_BAD_FILE
    captured = capsys.readouterr()
    assert "must not exceed safety.tilt_fault_deg" in captured.err
    assert "scenario checklist-arm-hold" not in captured.out  # nothing ran, not even the good value


def test_an_injection_round_trips_through_its_text() -> None:
    f = parse_injection("gyro_bias:dps=3.25@500..2500")
    assert f == ScheduledFault("gyro_bias", (("dps", 3.25),), 500.0, 2500.0)
    assert str(f) == "gyro_bias:dps=3.25@500..2500"
    assert parse_injection(str(f)) == f
    assert str(parse_injection("brownout@900")) == "brownout@900"
    assert parse_injection("serial_drop:direction=both,rate=0.5@1.5..2").params == (
        ("direction", "both"),
        ("rate", 0.5),
    )


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("nope@1", "unknown fault"),
        ("gyro_bias:dps=900@1", "out of range"),
        ("gyro_bias:volts=1@1", "no parameter 'volts'"),
        ("brownout@1..5", "momentary"),
        ("imu_nan@500..100", "before it is set"),
        ("imu_nan", "expected FAULT"),
    ],
)
def test_bad_injections_are_refused(text: str, words: str) -> None:
    with pytest.raises(FaultError, match=words):
        parse_injection(text)


def test_an_injected_fault_acts_at_its_time_and_clears(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([ARM_HOLD, "--virtual"]) == EXIT_PASS
    capsys.readouterr()
    # NaN from the IMU during the arming hold (1000..1500 ms): the hold aborts, "armed" never comes
    assert main([ARM_HOLD, "--virtual", "--inject", "imu_nan@1200..1300"]) == EXIT_FAILED
    out = capsys.readouterr().out
    assert "1200 ms  arm_aborted why=imu_fault" in out
    assert "step #5 failed" in out
    # the same fault after the run's last arming matters to no step
    assert main([ARM_HOLD, "--virtual", "--inject", "imu_nan@3100..3200"]) == EXIT_PASS
    assert main([ARM_HOLD, "--inject", "imu_nan@3100..3200"]) == EXIT_BAD_FILE
    assert "--inject needs --virtual" in capsys.readouterr().err


def _plant_short_hold(monkeypatch: pytest.MonkeyPatch, hold_ms: int = 100) -> None:
    """A firmware bug: the board's arming hold is shorter than its profile says."""
    from esp32emu.scenario import drivers

    real = drivers.VirtualDriver.__init__

    def init(self: drivers.VirtualDriver, **kw: object) -> None:
        real(self, **kw)  # type: ignore[arg-type]
        safety = self.emu.board.safety
        safety.cfg = dataclasses.replace(safety.cfg, arm_hold_ms=hold_ms)

    monkeypatch.setattr(drivers.VirtualDriver, "__init__", init)


def test_invariants_fail_the_run_at_the_step_where_the_board_broke_one(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _plant_short_hold(monkeypatch)
    assert main([ARM_HOLD, "--virtual"]) == EXIT_FAILED  # this scenario's own step sees "armed" early
    assert main([ARM_SHORT, "--virtual"]) == EXIT_PASS  # this one does not look
    capsys.readouterr()
    assert main([ARM_SHORT, "--virtual", "--invariants"]) == EXIT_FAILED
    out = capsys.readouterr().out
    # armed 100 ms after the arming at 1001 ms, while step #3 waits for it
    assert (
        "FAIL  #3 expect event armed src=jetson within 700 ms  (safety invariant arm_hold broken at board 1101 ms"
        in out
    )
