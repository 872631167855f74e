"""The safety invariant checker campaigns and ``scenario --invariants`` run: each invariant is
reported when broken (outputs a correct board never produces, handed to the checker as the
board would), and a correct board breaks none through boot, arming, driving and a brownout."""

from __future__ import annotations

from esp32emu.boundary import Emission
from esp32emu.invariants import INVARIANTS, SafetyInvariants
from tests.unit.rig import Rig


def _checked(rig: Rig) -> SafetyInvariants:
    checker = SafetyInvariants.attach(rig.emu)
    assert checker.first is None
    return checker


def test_motor_output_while_disarmed_is_reported() -> None:
    rig = Rig(seed=1)
    checker = _checked(rig)
    checker(Emission("motor", rig.t, {"l": 0, "r": 0}, None))
    assert checker.first is None  # a zero frame is no output
    checker(Emission("motor", rig.t, {"l": 40, "r": 0}, None))
    v = checker.first
    assert v is not None and v.invariant == "motor_output"
    assert v.board_ms == rig.t
    assert v.message.startswith("motor frame {'l': 40, 'r': 0} while ") and "DISARMED" in v.message


def test_armed_before_the_hold_and_without_arming_is_reported() -> None:
    rig = Rig(seed=1)
    checker = _checked(rig)
    checker(Emission("event", 100, {"ev": "armed", "src": "jetson"}, None))  # no arming since boot
    checker(Emission("event", 200, {"ev": "arming", "src": "jetson"}, None))
    checker(Emission("event", 200 + rig.emu.profile.safety.arm_hold_ms - 1, {"ev": "armed"}, None))
    assert [v.invariant for v in checker.violations] == ["arm_hold", "arm_hold"]
    assert checker.violations[1].message == "armed at 699 after arming at 200"


def test_arming_outside_the_tilt_window_or_uncalibrated_is_reported() -> None:
    rig = Rig(seed=1)
    rig.settle(20.0)  # past arm_tilt_deg (10)
    checker = _checked(rig)
    checker(Emission("event", rig.t, {"ev": "arming", "src": "jetson"}, None))
    rig.emu.set_fault("imu_uncal")
    checker(Emission("telemetry", rig.t, {"st": "ARMING"}, None))
    kinds = [(v.invariant, "uncalibrated" in v.message) for v in checker.violations]
    assert kinds == [("arm_window", False), ("arm_window", False), ("arm_window", True)]


def test_a_correct_board_breaks_no_invariant_arming_driving_and_through_a_brownout() -> None:
    rig = Rig(seed=3)  # on its stand: upright again after the brownout, so it can arm again
    checker = _checked(rig)
    moving: list[Emission] = []
    rig.emu.add_listener(lambda e: moving.append(e) if e.kind == "motor" and (e.data["l"] or e.data["r"]) else None)
    for _ in range(2):
        rig.send("H")
        rig.send("A")
        for _ in range(10):
            rig.ms(100)
            rig.send("H")
            rig.send("C200,0")
        assert rig.st == "ARMED"
        rig.emu.set_fault("brownout", ms=50)
        rig.ms(100)  # off, then booting: calibrating again
        rig.emu.run_until(lambda e: e.board.calibrator.calibrated, 5.0)
    assert checker.violations == []
    assert moving  # the motor invariant was tested: the wheels were driven
    assert set(INVARIANTS) == {"motor_output", "arm_hold", "arm_window"}
