"""Each fault carries its own effect: set does it, clear undoes it, and the serial line gets typed state."""

from __future__ import annotations

from typing import Any

import pytest

from esp32emu import Emulator, VirtualClock
from esp32emu.faults import FAULTS, _no_effect
from esp32emu.serial_link import LineFaults


def _emu() -> Emulator:
    emu = Emulator(clock=VirtualClock(), seed=3)
    emu.run_for(1.5)  # calibrated: imu_uncal has something to lose
    return emu


def _observable(emu: Emulator) -> dict[str, Any]:
    """Everything a fault's effect may change, outside the fault table itself."""
    imu, robot, board = emu.imu, emu.robot, emu.board
    return {
        "imu": (imu.stuck, imu.nan, imu.noise_factor, imu.extra_gyro_bias_dps),
        "robot": (robot.battery_sag_v, set(robot.motor_dead)),
        "rc_frames_lost": emu.rc_frames_lost,
        "line": dict(emu.serial.line_faults),
        "board": {k: board.snapshot()[k] for k in ("remote_estop", "cal")},
        "world": (robot.floor_slope_deg, robot.battery_v, _esc_extra_delay_us(emu)),
    }


def _esc_extra_delay_us(emu: Emulator) -> int:
    esc = emu.world.esc if emu.world is not None else None
    return 0 if esc is None else esc.extra_delay_us


def test_every_fault_has_an_effect_of_its_own() -> None:
    assert all(spec.effect is not _no_effect for spec in FAULTS.values())


@pytest.mark.parametrize("name", [n for n, f in FAULTS.items() if not f.momentary])
def test_set_changes_the_board_and_clear_restores_it(name: str) -> None:
    emu = _emu()
    before = _observable(emu)
    emu.set_fault(name)
    emu.run_for(0.002)
    assert _observable(emu) != before, f"{name} had no visible effect"
    emu.clear_fault(name)
    emu.run_for(1.5)  # a fault whose clearing recalibrates (imu_uncal) is calibrated again by then
    assert _observable(emu) == before


def test_serial_faults_reach_the_link_as_state_per_direction() -> None:
    emu = _emu()
    emu.set_fault("serial_drop", direction="tx", rate=0.5)
    assert emu.serial.line_faults == {"rx": LineFaults(), "tx": LineFaults(drop=0.5)}
    emu.set_fault("serial_drop", direction="rx", rate=0.25)  # a new direction replaces the old one
    emu.set_fault("serial_latency", direction="both", ms=20.0)
    assert emu.serial.line_faults == {
        "rx": LineFaults(drop=0.25, latency_ms=20.0),
        "tx": LineFaults(latency_ms=20.0),
    }
    emu.clear_fault("serial_drop")
    emu.clear_fault("serial_latency")
    assert emu.serial.line_faults == {"rx": LineFaults(), "tx": LineFaults()}


def test_momentary_faults_act_once_and_stay_out_of_the_table() -> None:
    emu = _emu()
    boots = emu.boots
    emu.set_fault("brownout", ms=0.0)
    assert emu.boots == boots + 1 and "brownout" not in emu.faults
    assert emu.clear_fault("brownout") is False


#: What each input-line fault shows in the board snapshot, and the level it shows while set.
_PIN_SHOWS = {"remote_estop": ("remote_estop", True), "imu_uncal": ("cal", 0)}


@pytest.mark.parametrize("name", sorted(_PIN_SHOWS))
@pytest.mark.parametrize("kind", ["software", "poweron", "usb"])
def test_an_input_line_fault_survives_a_reset_of_the_board(name: str, kind: str) -> None:
    key, level = _PIN_SHOWS[name]
    emu = _emu()
    emu.set_fault(name)
    emu.reset(kind)
    emu.run_for(1.5)  # long enough for the new firmware to calibrate, were it not held uncalibrated
    assert emu.board.snapshot()[key] == level, f"{name} was lost by a {kind} reset"
    emu.clear_fault(name)
    emu.reset(kind)
    emu.run_for(1.5)
    assert emu.board.snapshot()[key] != level, f"{name} outlived its clearing across a {kind} reset"


def test_the_input_line_faults_are_the_chip_inputs() -> None:
    assert sorted(n for n, f in FAULTS.items() if f.board_pin is not None) == sorted(_PIN_SHOWS)


def _last_bat(emu: Emulator) -> float:
    return float(next(e.data["bat"] for e in reversed(emu.outputs) if e.kind == "telemetry"))


@pytest.mark.parametrize("volts", [25.2, 30.0, 100.0])
def test_a_battery_sag_beyond_the_pack_leaves_it_at_zero_volts_not_below(volts: float) -> None:
    emu = _emu()
    pack = emu.profile.robot.battery_v
    assert volts >= pack
    emu.set_fault("battery_sag", volts=volts)
    assert emu.faults["battery_sag"] == {"volts": volts}  # the fault reads as it was set
    assert emu.robot.battery_sag_v == pack
    emu.run_for(0.2)
    assert _last_bat(emu) == 0.0 and emu.robot.battery_v == 0.0  # it was -74.80 at volts=100
    emu.clear_fault("battery_sag")
    emu.run_for(0.2)
    assert _last_bat(emu) == pytest.approx(pack, abs=0.01)


def test_a_battery_sag_within_the_pack_is_applied_as_given() -> None:
    emu = _emu()
    emu.set_fault("battery_sag", volts=4.0)
    emu.run_for(0.2)
    assert emu.robot.battery_sag_v == 4.0
    assert _last_bat(emu) == pytest.approx(emu.profile.robot.battery_v - 4.0, abs=0.01)


@pytest.mark.parametrize(("name", "params"), [("imu_noise", {"factor": "5"}), ("battery_sag", {"volts": "4"})])
def test_a_number_parameter_given_as_a_string_is_refused_and_changes_nothing(name: str, params: dict[str, Any]) -> None:
    from esp32emu.errors import FaultError

    emu = _emu()
    before = _observable(emu)
    key, raw = next(iter(params.items()))
    with pytest.raises(FaultError, match=rf"^{name} {key}='{raw}': expected a number, allowed "):
        emu.set_fault(name, **params)
    assert emu.faults == {} and _observable(emu) == before
