"""The fault catalogue (SPEC §8): one definition shared by the control socket, the CLI,
scenarios, the TUI and the pytest plugin.

A fault has a name, typed parameters with allowed ranges and defaults, and the effect it has
on the emulator when set and when cleared, written next to it: adding a fault is one entry
here (plus a test). Parsing and validation happen here, before anything changes, so a bad
value is refused with the allowed range and the board is left untouched.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from esp32emu.errors import FaultError, did_you_mean

if TYPE_CHECKING:
    from esp32emu.emulator import Emulator
    from esp32emu.firmware.board import Board

#: What a fault does: called with the emulator, the fault's full parameters and whether it is
#: being set (True) or cleared (False; the parameters are those it was set with).
Effect = Callable[["Emulator", dict[str, Any], bool], None]
#: A fault that is the level of an input pin of the chip: sets that pin on a board (active or
#: not, at board time ms). The pin keeps its level across a reset, so every newly booted
#: firmware is handed it before it boots.
BoardPin = Callable[["Board", bool, int], None]

__all__ = ["FAULTS", "Effect", "FaultSpec", "Param", "describe_faults", "fault_spec", "validate_fault"]


@dataclass(frozen=True, slots=True)
class Param:
    """One fault parameter."""

    name: str
    kind: type
    default: Any
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    doc: str = ""

    def allowed(self) -> str:
        if self.choices:
            return " | ".join(self.choices)
        return f"{self.lo:g} to {self.hi:g}"

    def parse(self, fault: str, raw: Any) -> Any:
        """Check one value (a JSON scalar, a TOML value or a Python argument) and normalise it.

        A number must be a number: ``"5"`` is refused as every other control field refuses a
        string where a number goes (``hold`` with ``"deg": "5"``), so a typo in a client's
        JSON cannot pass as a different value. ``esp32emu ctl fault NAME key=value`` turns its
        words into numbers itself (:meth:`from_word`) before the request is sent.
        """
        where = f"{fault} {self.name}={raw!r}"
        if self.choices:
            if not isinstance(raw, str) or raw not in self.choices:
                raise FaultError(f"{where}: allowed {self.allowed()}")
            return raw
        try:
            if isinstance(raw, bool) or not isinstance(raw, (int, float)):
                raise ValueError
            value = self.kind(raw)
        except (TypeError, ValueError, OverflowError):
            raise FaultError(f"{where}: expected a number, allowed {self.allowed()}") from None
        if value != value or (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
            raise FaultError(f"{where}: out of range, allowed {self.allowed()}")
        return value

    def from_word(self, fault: str, word: str) -> Any:
        """A ``ctl`` word (``volts=4`` gives ``"4"``) as this parameter's JSON value.

        A number parameter's word becomes a float here, on the command line's side, so the
        socket can refuse strings where a number goes; a word that is no number is refused
        with the message :meth:`parse` gives. Other words stay strings for :meth:`parse`.
        """
        if self.choices:
            return word
        try:
            return float(word)
        except ValueError:
            raise FaultError(f"{fault} {self.name}={word!r}: expected a number, allowed {self.allowed()}") from None


def _no_effect(emu: Emulator, params: dict[str, Any], active: bool) -> None:
    """A fault that only marks itself active (another part of the board reads it)."""


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """A fault: its parameters and what it does (``effect``, applied on set and on clear)."""

    name: str
    doc: str
    params: tuple[Param, ...] = field(default=())
    momentary: bool = False  # happens once (a reset); ``clear`` is a harmless no-op
    effect: Effect = _no_effect
    board_pin: BoardPin | None = None  # an input pin of the chip: survives the board's resets

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)


# ---------------------------------------------------------------------- effects
def _rc_loss(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    emu.rc_frames_lost = active  # frames stay due but never reach the board


def _remote_estop_pin(board: Board, active: bool, t_ms: int) -> None:
    board.set_remote_estop(active, t_ms)


def _remote_estop(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    _remote_estop_pin(emu.board, active, emu.board_ms)
    emu.dispatch()  # the estop event goes out now, after the control message announcing its cause


def _imu_uncal_pin(board: Board, active: bool, t_ms: int) -> None:
    board.set_imu_uncal(active, t_ms)


def _imu_uncal(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    _imu_uncal_pin(emu.board, active, emu.board_ms)


def _imu_stuck(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    emu.imu.stuck = active


def _imu_nan(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    emu.imu.nan = active


def _imu_noise(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    emu.imu.noise_factor = p["factor"] if active else 1.0


def _gyro_bias(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    emu.imu.extra_gyro_bias_dps = p["dps"] if active else 0.0


def _battery_sag(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    emu.robot.sag_battery(p["volts"] if active else 0.0)  # at most the pack's voltage: never below 0 V


def _motor_dead(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    sides = {"left", "right"} if p["side"] == "both" else {p["side"]}
    emu.robot.motor_dead = sides if active else set()


def _brownout(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    if active:
        emu.brownout(p["ms"])


def _hangup(emu: Emulator, p: dict[str, Any], active: bool) -> None:
    if active:
        emu.serial.hangup(p["ms"] if p["ms"] >= 0 else emu.profile.serial.hangup_ms)


def _link_fault(what: str, key: str) -> Effect:
    """A ``serial_*`` fault: pushed to the serial link as the state of each direction."""

    def effect(emu: Emulator, p: dict[str, Any], active: bool) -> None:
        emu.serial.set_link_fault(what, p["direction"] if active else None, p[key] if active else 0.0)

    return effect


def _direction(default: str = "rx") -> Param:
    return Param("direction", str, default, choices=("rx", "tx", "both"), doc="rx: Jetson->board, tx: board->Jetson")


FAULTS: dict[str, FaultSpec] = {
    f.name: f
    for f in (
        FaultSpec(
            "rc_loss", "RC frames stop (transmitter out of range); the board's failsafe follows", effect=_rc_loss
        ),
        FaultSpec(
            "remote_estop",
            "remote e-stop input active: e-stop, arming blocked, Z refused",
            effect=_remote_estop,
            board_pin=_remote_estop_pin,
        ),
        FaultSpec(
            "imu_uncal",
            "gyro calibration lost; clearing it recalibrates",
            effect=_imu_uncal,
            board_pin=_imu_uncal_pin,
        ),
        FaultSpec("imu_stuck", "IMU repeats its last sample (detected: disarms with imu_fault)", effect=_imu_stuck),
        FaultSpec("imu_nan", "IMU returns NaN (detected: disarms with imu_fault)", effect=_imu_nan),
        FaultSpec(
            "imu_noise",
            "IMU noise multiplied by a factor",
            (Param("factor", float, 5.0, 0.0, 1000.0, doc="noise multiplier"),),
            effect=_imu_noise,
        ),
        FaultSpec(
            "gyro_bias",
            "gyro bias step after calibration",
            (Param("dps", float, 2.0, -500.0, 500.0, doc="bias in deg/s"),),
            effect=_gyro_bias,
        ),
        FaultSpec(
            "serial_drop",
            "bytes lost on the serial line",
            (_direction(), Param("rate", float, 1.0, 0.0, 1.0, doc="probability a byte is lost")),
            effect=_link_fault("drop", "rate"),
        ),
        FaultSpec(
            "serial_corrupt",
            "bit errors on the serial line",
            (_direction(), Param("rate", float, 0.01, 0.0, 1.0, doc="probability a byte gets a bit flipped")),
            effect=_link_fault("corrupt", "rate"),
        ),
        FaultSpec(
            "serial_latency",
            "serial bytes delayed",
            (_direction(), Param("ms", float, 100.0, 0.0, 10_000.0, doc="added delay in ms")),
            effect=_link_fault("latency_ms", "ms"),
        ),
        FaultSpec(
            "hangup",
            "cable pull: the port goes away and comes back after a delay",
            (Param("ms", float, -1.0, -1.0, 600_000.0, doc="time away in ms (-1: profile serial.hangup_ms)"),),
            momentary=True,
            effect=_hangup,
        ),
        FaultSpec(
            "brownout",
            "supply dip: the board resets (banner, boot, recalibration, state lost)",
            (Param("ms", float, 0.0, 0.0, 60_000.0, doc="time the board stays off before it boots"),),
            momentary=True,
            effect=_brownout,
        ),
        FaultSpec(
            "battery_sag",
            "battery voltage drops",
            (Param("volts", float, 3.0, 0.0, 100.0, doc="extra drop in volts (beyond the pack's voltage: 0 V)"),),
            effect=_battery_sag,
        ),
        FaultSpec(
            "motor_dead",
            "a wheel motor produces no torque",
            (Param("side", str, "left", choices=("left", "right", "both"), doc="which wheel"),),
            effect=_motor_dead,
        ),
    )
}


def fault_spec(name: str) -> FaultSpec:
    """The catalogue entry of ``name`` (FaultError with a suggestion when there is none)."""
    spec = FAULTS.get(name)
    if spec is None:
        raise FaultError(f"unknown fault {name!r}{did_you_mean(name, FAULTS)} (known: {', '.join(FAULTS)})")
    return spec


def validate_fault(name: str, params: dict[str, Any]) -> dict[str, Any]:
    """Check a fault name and its parameters; returns the full parameter dict with defaults."""
    spec = fault_spec(name)
    out: dict[str, Any] = {}
    for key, raw in params.items():
        param = spec.param(key)
        if param is None:
            allowed = ", ".join(p.name for p in spec.params) or "none"
            hint = did_you_mean(key, [p.name for p in spec.params])
            raise FaultError(f"fault {name} has no parameter {key!r}{hint} (parameters: {allowed})")
        out[key] = param.parse(name, raw)
    for param in spec.params:
        out.setdefault(param.name, param.default)
    return out


def describe_faults() -> list[dict[str, Any]]:
    """The catalogue as plain data (for ``ctl faults`` and the TUI legend)."""
    return [
        {
            "name": f.name,
            "doc": f.doc,
            "momentary": f.momentary,
            "params": [{"name": p.name, "default": p.default, "allowed": p.allowed(), "doc": p.doc} for p in f.params],
        }
        for f in FAULTS.values()
    ]
