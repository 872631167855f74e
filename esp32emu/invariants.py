"""The firmware's safety invariants, checked on every output a board produces.

One checker shared by the property tests (random command, RC, fault and time sequences), by
``esp32emu scenario --virtual --invariants`` and by every run of ``esp32emu campaign``. It is an
emulator listener, so it runs synchronously inside the control step at the moment each motor
frame, event or telemetry line is produced, with the board's state of that instant:

- ``motor_output``: a non-zero motor frame only while ARMED, with no e-stop latch and no RC kill;
- ``arm_hold``: ``armed`` never sooner than ``safety.arm_hold_ms`` after the ``arming`` that led
  to it (and never without one since the board booted);
- ``arm_window``: never ARMING or ``armed`` outside the arming tilt window
  (``safety.arm_tilt_deg`` on pitch and roll) or while the gyro is uncalibrated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from esp32emu.boundary import Emission

if TYPE_CHECKING:
    from esp32emu.emulator import Emulator

__all__ = ["INVARIANTS", "SafetyInvariants", "Violation"]

#: The invariants by name, with what each one promises (the names reports use).
INVARIANTS: dict[str, str] = {
    "motor_output": "no motor output unless ARMED and neither e-stopped nor killed",
    "arm_hold": "no armed before a full safety.arm_hold_ms after the arming that led to it",
    "arm_window": "never arming or armed while uncalibrated or outside the tilt window",
}


@dataclass(frozen=True)
class Violation:
    """One broken invariant: which, when (emulator ms since start, and board ms) and what was seen."""

    invariant: str
    now_ms: int
    board_ms: int
    message: str

    def __str__(self) -> str:
        return f"safety invariant {self.invariant} broken at board {self.board_ms} ms: {self.message}"


class SafetyInvariants:
    """A listener on an :class:`~esp32emu.emulator.Emulator` recording every :class:`Violation`."""

    def __init__(self, emu: Emulator) -> None:
        self.emu = emu
        self.violations: list[Violation] = []
        self._arming_t: int | None = None
        safety = emu.profile.safety
        self._hold_ms = safety.arm_hold_ms
        self._tilt = safety.arm_tilt_deg

    @classmethod
    def attach(cls, emu: Emulator) -> SafetyInvariants:
        """A checker listening to ``emu`` from now on."""
        checker = cls(emu)
        emu.add_listener(checker)
        return checker

    @property
    def first(self) -> Violation | None:
        """The first violation, or None while every invariant held."""
        return self.violations[0] if self.violations else None

    def __call__(self, item: Emission) -> None:
        kind = item.kind
        if kind == "motor":
            if item.data["l"] or item.data["r"]:
                s = self.emu.board.safety
                if not (s.state.value == "ARMED" and not s.estop_latched and not s.kill):
                    self._broken(
                        "motor_output", f"motor frame {item.data} while {s.state} es={s.estop_latched} kill={s.kill}"
                    )
        elif kind == "event":
            ev = item.data["ev"]
            if ev == "boot":  # a new board (a brownout): its arming starts afresh
                self._arming_t = None
            elif ev == "arming":
                self._arming_t = item.t
                self._check_window(item, "arming")
            elif ev == "armed":
                if self._arming_t is None or item.t - self._arming_t < self._hold_ms:
                    self._broken("arm_hold", f"armed at {item.t} after arming at {self._arming_t}")
                self._check_window(item, "armed")
        elif kind == "telemetry" and item.data["st"] == "ARMING":
            self._check_window(item, "arming telemetry")

    def _check_window(self, item: Emission, what: str) -> None:
        b = self.emu.board
        if not (abs(b.pitch_deg) <= self._tilt and abs(b.roll_deg) <= self._tilt):
            self._broken("arm_window", f"{what} at {item.t} with pitch {b.pitch_deg:.2f} roll {b.roll_deg:.2f}")
        if not b.calibrator.calibrated or b.imu_uncal:
            self._broken("arm_window", f"{what} at {item.t} while uncalibrated")

    def _broken(self, invariant: str, message: str) -> None:
        self.violations.append(Violation(invariant, self.emu.now_ms, self.emu.board_ms, message))
