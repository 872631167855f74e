"""Safety invariants as properties over random command, RC, fault and time sequences.

Checked at the moment each output is produced (listeners run synchronously inside the step):
- a non-zero motor frame only while ARMED with no e-stop latch and no RC kill;
- ``armed`` never sooner than ``arm_hold_ms`` after the ``arming`` that led to it;
- never ARMING/ARMED-by-hold outside the tilt window or uncalibrated;
- ``Z`` never arms.
"""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from esp32emu.emulator import Emission
from tests.unit.rig import Rig, profile_with

#: CPU-bound runs on the virtual clock: on a loaded CI machine (``-n 8`` beside busy processes)
#: they take many times their quiet duration, which is not a hang.
pytestmark = pytest.mark.timeout(900)

LINES = st.sampled_from(["A", "A", "A", "D", "E", "Z", "Z", "H", "H", "C300,0", "C-200,50", "X", "C1,", "A "])
FAULTS = st.sampled_from(["remote_estop", "imu_uncal", "imu_nan", "imu_stuck", "rc_loss"])
PROFILES = [
    profile_with(),
    profile_with(estop={"disarms": False}, rc={"failsafe_action": "ignore_if_jetson_armed"}),
    profile_with(jetson={"timeout_action": "cut"}, rc={"ch5_off_action": "disarm"}),
]


class SafetyMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.rig: Rig | None = None
        self.violations: list[str] = []
        self.arming_t: int | None = None

    @initialize(which=st.integers(0, len(PROFILES) - 1), seed=st.integers(0, 3))
    def boot(self, which: int, seed: int) -> None:
        self.rig = Rig(PROFILES[which], seed=seed)
        self.hold_ms = self.rig.emu.profile.safety.arm_hold_ms
        self.tilt = self.rig.emu.profile.safety.arm_tilt_deg
        self.rig.emu.add_listener(self._check)

    # ------------------------------------------------------------------ checks
    def _check(self, item: Emission) -> None:
        rig = self.rig
        assert rig is not None
        b = rig.emu.board
        if item.kind == "motor" and (item.data["l"] or item.data["r"]):
            s = b.safety
            if not (s.state.value == "ARMED" and not s.estop_latched and not s.kill):
                self.violations.append(f"motor frame {item.data} while {s.state} es={s.estop_latched} kill={s.kill}")
        elif item.kind == "event":
            ev = item.data
            if ev["ev"] == "arming":
                self.arming_t = item.t
                self._check_window(item, "arming")
            elif ev["ev"] == "armed":
                if self.arming_t is None or item.t - self.arming_t < self.hold_ms:
                    self.violations.append(f"armed at {item.t} after arming at {self.arming_t}")
                self._check_window(item, "armed")
        elif item.kind == "telemetry" and item.data["st"] == "ARMING":
            self._check_window(item, "arming telemetry")

    def _check_window(self, item: Emission, what: str) -> None:
        b = self.rig.emu.board  # type: ignore[union-attr]
        if not (abs(b.pitch_deg) <= self.tilt and abs(b.roll_deg) <= self.tilt):
            self.violations.append(f"{what} at {item.t} with pitch {b.pitch_deg:.2f} roll {b.roll_deg:.2f}")
        if not b.calibrator.calibrated or b.imu_uncal:
            self.violations.append(f"{what} at {item.t} while uncalibrated")

    # ------------------------------------------------------------------ rules
    @rule(line=LINES)
    def send(self, line: str) -> None:
        rig = self.rig
        assert rig is not None
        before = rig.emu.board.safety.state
        rig.send(line)
        if line == "Z" and before.value == "DISARMED" and rig.emu.board.safety.state.value != "DISARMED":
            self.violations.append("Z armed the board")

    @rule(ms=st.integers(480, 620), clear=st.booleans())
    def try_to_arm(self, ms: int, clear: bool) -> None:
        """What a Jetson does: clear the latch, heartbeat, arm, wait out the hold."""
        rig = self.rig
        assert rig is not None
        if clear:
            rig.send("Z")
        rig.send("H")
        rig.send("A")
        rig.ms(ms // 2)
        rig.send("H")
        rig.ms(ms - ms // 2)

    @rule(ms=st.integers(1, 700))
    def wait(self, ms: int) -> None:
        self.rig.ms(ms)  # type: ignore[union-attr]

    @rule(deg=st.floats(-30, 30, allow_nan=False))
    def hold(self, deg: float) -> None:
        self.rig.emu.hold(deg)  # type: ignore[union-attr]

    @rule(
        up=st.booleans(),
        ch5=st.sampled_from([988, 2012, None]),
        ch6=st.sampled_from([1000, 1500, 2000, None]),
    )
    def rc(self, up: bool, ch5: int | None, ch6: int | None) -> None:
        channels: dict[str, Any] = {}
        if ch5 is not None:
            channels["ch5"] = ch5
        if ch6 is not None:
            channels["ch6"] = ch6
        self.rig.rc(up=up, **channels)  # type: ignore[union-attr]

    @rule(name=FAULTS, on=st.booleans())
    def fault(self, name: str, on: bool) -> None:
        emu = self.rig.emu  # type: ignore[union-attr]
        if on:
            emu.set_fault(name)
        else:
            emu.clear_fault(name)

    @invariant()
    def no_violation(self) -> None:
        assert not self.violations, self.violations


SafetyMachine.TestCase.settings = settings(
    max_examples=60,
    stateful_step_count=30,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
test_safety_invariants = SafetyMachine.TestCase
