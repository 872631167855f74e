"""Safety invariants as properties over random command, RC, fault and time sequences.

The invariants of :mod:`esp32emu.invariants` (the checker campaigns run too), checked at the
moment each output is produced (listeners run synchronously inside the step), and one more:
``Z`` never arms.
"""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from esp32emu.invariants import SafetyInvariants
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
        self.checker: SafetyInvariants | None = None

    @initialize(which=st.integers(0, len(PROFILES) - 1), seed=st.integers(0, 3))
    def boot(self, which: int, seed: int) -> None:
        self.rig = Rig(PROFILES[which], seed=seed)
        self.checker = SafetyInvariants.attach(self.rig.emu)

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
        broken = [str(v) for v in self.checker.violations] if self.checker else []
        assert not self.violations and not broken, self.violations + broken


SafetyMachine.TestCase.settings = settings(
    max_examples=60,
    stateful_step_count=30,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
test_safety_invariants = SafetyMachine.TestCase
