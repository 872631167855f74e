"""The arming safety state machine (SPEC §5, §9).

It decides when motors may run. Inputs are requests (arm, disarm, e-stop, clear, RC kill) and,
every control tick, the arming conditions; outputs are events. It owns no timers other than
the hold start, and it never reads a clock: every call carries ``now_ms``.

Invariants kept here (and tested as properties):
- motors are enabled only when ``ARMED`` with no e-stop latch and no RC kill;
- ``ARMED`` is only ever entered from ``ARMING`` at least ``arm_hold_ms`` after the request;
- every arming condition held at the request and on every tick of the hold.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from esp32emu.config import EstopConfig, SafetyConfig

__all__ = ["ArmState", "Conditions", "Safety"]

Emit = Callable[[dict[str, Any]], None]


class ArmState(enum.Enum):
    """Arming states. ``CAL`` is shown on the wire while disarmed and uncalibrated."""

    DISARMED = "DISARMED"
    ARMING = "ARMING"
    ARMED = "ARMED"


@dataclass(frozen=True, slots=True)
class Conditions:
    """What the arming gates look at, sampled each control tick."""

    #: The gyro is calibrated and the IMU gives usable samples (no ``imu_uncal``, no IMU fault).
    imu_ready: bool
    pitch_deg: float
    roll_deg: float
    remote_estop: bool


class Safety:
    """Arming, disarming, e-stop latch and RC kill.

    Args:
        safety: hold time and tilt limits.
        estop: whether ``E`` disarms.
        emit: receives each event dict as it happens.
    """

    def __init__(self, safety: SafetyConfig, estop: EstopConfig, emit: Emit) -> None:
        self.cfg = safety
        self.estop_cfg = estop
        # Pays: read every armed tick; self.cfg.tilt_fault_deg there costs 203 instructions more, compiled (callgrind).
        self._tilt_fault_deg = float(safety.tilt_fault_deg)
        self._emit = emit
        self.state = ArmState.DISARMED
        self.estop_latched = False
        self.kill = False
        self.arm_src: str | None = None
        self.hold_start_ms: int | None = None
        self.armed_at_ms: int | None = None

    # ----------------------------------------------------------------- queries
    @property
    def motors_enabled(self) -> bool:
        """The gate of SPEC §5: ARMED, no latch, no kill."""
        return self.state is ArmState.ARMED and not self.estop_latched and not self.kill

    @property
    def active(self) -> bool:
        """ARMED or ARMING (what disarm-type events act on)."""
        return self.state is not ArmState.DISARMED

    def hold_progress(self, now_ms: int) -> float:
        """Fraction of the arming hold done (0 when not arming)."""
        if self.state is not ArmState.ARMING or self.hold_start_ms is None:
            return 0.0
        if self.cfg.arm_hold_ms == 0:
            return 1.0
        return min(1.0, (now_ms - self.hold_start_ms) / self.cfg.arm_hold_ms)

    def failing_condition(self, c: Conditions) -> str | None:
        """The first arming condition that does not hold, as a ``why`` value."""
        if c.remote_estop:
            return "remote_estop"
        if self.estop_latched:
            return "estop"
        if not c.imu_ready:
            return "uncalibrated"
        limit = self.cfg.arm_tilt_deg
        # Written so that NaN fails the check.
        if not (abs(c.pitch_deg) <= limit and abs(c.roll_deg) <= limit):
            return "tilt"
        return None

    # ----------------------------------------------------------------- requests
    def request_arm(self, src: str, now_ms: int, c: Conditions) -> bool:
        """``A`` or a CH5 rising edge. Returns True if the hold started."""
        if self.state is ArmState.ARMING or (self.state is ArmState.ARMED and not self.kill):
            self._emit({"ev": "arm_refused", "src": src, "why": "already_armed"})
            return False
        why = self.failing_condition(c)
        if why is not None:
            self._emit({"ev": "arm_refused", "src": src, "why": why})
            return False
        self.state = ArmState.ARMING
        self.arm_src = src
        self.hold_start_ms = now_ms
        self._emit({"ev": "arming", "src": src})
        return True

    def refuse_arm(self, src: str, why: str) -> None:
        """Refuse an arm request for a reason decided outside the gates (``rc_required``)."""
        self._emit({"ev": "arm_refused", "src": src, "why": why})

    def disarm(self, why: str) -> bool:
        """Go to DISARMED with ``disarmed``/``arm_aborted``; returns False if already disarmed."""
        if self.state is ArmState.DISARMED:
            return False
        if self.state is ArmState.ARMING:
            self._emit({"ev": "arm_aborted", "why": why})
        else:
            self._emit({"ev": "disarmed", "why": why})
        self.state = ArmState.DISARMED
        self.kill = False
        self.hold_start_ms = None
        self.armed_at_ms = None
        return True

    def estop(self, src: str) -> None:
        """``E`` or a remote e-stop: cut, latch, and (by default) disarm."""
        self.estop_latched = True
        self._emit({"ev": "estop", "src": src})
        if self.state is ArmState.ARMING or (self.estop_cfg.disarms and self.active):
            self.disarm("estop")

    def clear_estop(self, src: str, *, remote_active: bool) -> bool:
        """``Z``: clear the latch unless a remote e-stop holds it. Never arms."""
        if remote_active or not self.estop_latched:
            return False
        self.estop_latched = False
        self._emit({"ev": "estop_cleared", "src": src})
        return True

    def rc_kill(self, action: str) -> None:
        """CH5 falling edge while RC is live: kill (stay ARMED, motors cut) or disarm."""
        if self.state is ArmState.ARMING:
            self.disarm("rc_switch")
        elif self.state is ArmState.ARMED:
            if action == "disarm":
                self.disarm("rc_switch")
            elif not self.kill:
                self.kill = True
                self._emit({"ev": "estop", "src": "rc_kill"})

    # ----------------------------------------------------------------- every tick
    def tick(self, now_ms: int, c: Conditions) -> None:
        """Advance the hold and watch the armed robot's tilt."""
        if self.state is ArmState.ARMING:
            why = self.failing_condition(c)
            if why is not None:
                self.disarm(why)
            elif self.hold_start_ms is not None and now_ms - self.hold_start_ms >= self.cfg.arm_hold_ms:
                self.state = ArmState.ARMED
                self.kill = False
                self.armed_at_ms = now_ms
                self._emit({"ev": "armed", "src": self.arm_src})
        else:
            self.watch_tilt(c.pitch_deg)

    def watch_tilt(self, pitch_deg: float) -> None:
        """Armed: disarm (why ``tilt``) once ``|pitch|`` passes ``tilt_fault_deg``, or is NaN.

        The armed part of :meth:`tick`, which needs nothing but the pitch: the board calls it
        alone while armed rather than build a :class:`Conditions` every control tick.
        """
        if self.state is ArmState.ARMED and not abs(pitch_deg) <= self._tilt_fault_deg:
            self.disarm("tilt")
