"""The fault catalogue (SPEC §8): data the core owns, shared by every surface.

A fault has a name, its parameters (:class:`~esp32emu.argspec.ArgSpec`, the type every command
argument uses too) and the effect it has when set and when cleared, written next to it: adding
a fault, or a parameter to one, is one entry here (plus a test); the control socket, ``ctl``,
scenarios, the TUI, the pytest handle and the docs tables read it from here. Validation happens
before anything changes, so a bad value is refused with the allowed range and the board is
left untouched.

An effect reaches the emulator only through :class:`FaultTarget`, the few parts a fault can
act on (the IMU, the robot, the serial line, the board's input pins, the RC frames, the
supply), never through the control plane; the emulator sets and clears faults through its
command entry point (:meth:`esp32emu.emulator.Emulator.apply`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from esp32emu.argspec import ArgSpec
from esp32emu.errors import ControlRefused, FaultError, did_you_mean

if TYPE_CHECKING:
    from esp32emu.firmware.board import Board
    from esp32emu.plant.imu import Imu
    from esp32emu.plant.robot import Robot
    from esp32emu.plant.world import World
    from esp32emu.profile import Profile
    from esp32emu.serial_link import SerialLink


class FaultTarget(Protocol):
    """What a fault's effect may act on: the emulator, seen through the parts faults touch."""

    profile: Profile
    board: Board
    imu: Imu
    robot: Robot
    serial: SerialLink
    #: RC frames fall due but never reach the board (``rc_loss``).
    rc_frames_lost: bool

    @property
    def board_ms(self) -> int: ...

    def dispatch(self) -> None: ...

    def brownout(self, off_ms: float) -> None: ...

    def ensure_world(self) -> World: ...

    def set_state_of_charge(self, soc: float | None) -> None: ...


#: What a fault does: called with the emulator, the fault's full parameters and whether it is
#: being set (True) or cleared (False; the parameters are those it was set with).
Effect = Callable[[FaultTarget, dict[str, Any], bool], None]
#: A fault that is the level of an input pin of the chip: sets that pin on a board (active or
#: not, at board time ms). The pin keeps its level across a reset, so every newly booted
#: firmware is handed it before it boots.
BoardPin = Callable[["Board", bool, int], None]

__all__ = ["FAULTS", "Effect", "FaultSpec", "FaultTarget", "describe_faults", "fault_spec", "validate_fault"]


def _no_effect(emu: FaultTarget, params: dict[str, Any], active: bool) -> None:
    """A fault that only marks itself active (another part of the board reads it)."""


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """A fault: its parameters and what it does (``effect``, applied on set and on clear)."""

    name: str
    doc: str
    params: tuple[ArgSpec, ...] = field(default=())
    momentary: bool = False  # happens once (a reset); ``clear`` is a harmless no-op
    effect: Effect = _no_effect
    board_pin: BoardPin | None = None  # an input pin of the chip: survives the board's resets

    def param(self, name: str) -> ArgSpec | None:
        return next((p for p in self.params if p.name == name), None)


# ---------------------------------------------------------------------- effects
def _rc_loss(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    emu.rc_frames_lost = active  # frames stay due but never reach the board


def _remote_estop_pin(board: Board, active: bool, t_ms: int) -> None:
    board.set_remote_estop(active, t_ms)


def _remote_estop(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    _remote_estop_pin(emu.board, active, emu.board_ms)
    emu.dispatch()  # the estop event goes out now, after the control message announcing its cause


def _imu_uncal_pin(board: Board, active: bool, t_ms: int) -> None:
    board.set_imu_uncal(active, t_ms)


def _imu_uncal(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    _imu_uncal_pin(emu.board, active, emu.board_ms)


def _imu_stuck(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    emu.imu.stuck = active


def _imu_nan(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    emu.imu.nan = active


def _imu_noise(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    emu.imu.noise_factor = p["factor"] if active else 1.0


def _gyro_bias(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    emu.imu.extra_gyro_bias_dps = p["dps"] if active else 0.0


def _battery_sag(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    emu.robot.sag_battery(p["volts"] if active else 0.0)  # at most the pack's voltage: never below 0 V


def _motor_dead(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    sides = {"left", "right"} if p["side"] == "both" else {p["side"]}
    emu.robot.motor_dead = sides if active else set()


def _brownout(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    if active:
        emu.brownout(p["ms"])


def _hangup(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    if active:
        emu.serial.hangup(p["ms"] if p["ms"] >= 0 else emu.profile.serial.hangup_ms)


def _floor_slope(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    floor = emu.profile.floor
    if active:
        emu.robot.set_floor(p["deg"], p["cross_deg"])
    else:
        emu.robot.set_floor(floor.slope_deg, floor.cross_slope_deg)


def _bump(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    if active:
        emu.robot.strike(p["ns"])


def _esc_latency(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    emu.ensure_world().ensure_esc().extra_delay_us = round(p["ms"] * 1000.0) if active else 0


def _battery_low(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
    emu.set_state_of_charge(p["soc"] if active else None)


def _link_fault(what: str, key: str) -> Effect:
    """A ``serial_*`` fault: pushed to the serial link as the state of each direction."""

    def effect(emu: FaultTarget, p: dict[str, Any], active: bool) -> None:
        emu.serial.set_link_fault(what, p["direction"] if active else None, p[key] if active else 0.0)

    return effect


def _direction() -> ArgSpec:
    return ArgSpec(
        "direction", "choice", "rx: Jetson->board, tx: board->Jetson", choices=("rx", "tx", "both"), default="rx"
    )


def _number(name: str, default: float, lo: float, hi: float, doc: str) -> ArgSpec:
    return ArgSpec(name, "number", doc, lo=lo, hi=hi, default=default)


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
            (_number("factor", 5.0, 0.0, 1000.0, "noise multiplier"),),
            effect=_imu_noise,
        ),
        FaultSpec(
            "gyro_bias",
            "gyro bias step after calibration",
            (_number("dps", 2.0, -500.0, 500.0, "bias in deg/s"),),
            effect=_gyro_bias,
        ),
        FaultSpec(
            "serial_drop",
            "bytes lost on the serial line",
            (_direction(), _number("rate", 1.0, 0.0, 1.0, "probability a byte is lost")),
            effect=_link_fault("drop", "rate"),
        ),
        FaultSpec(
            "serial_corrupt",
            "bit errors on the serial line",
            (_direction(), _number("rate", 0.01, 0.0, 1.0, "probability a byte gets a bit flipped")),
            effect=_link_fault("corrupt", "rate"),
        ),
        FaultSpec(
            "serial_latency",
            "serial bytes delayed",
            (_direction(), _number("ms", 100.0, 0.0, 10_000.0, "added delay in ms")),
            effect=_link_fault("latency_ms", "ms"),
        ),
        FaultSpec(
            "hangup",
            "cable pull: the port goes away and comes back after a delay",
            (_number("ms", -1.0, -1.0, 600_000.0, "time away in ms (-1: profile serial.hangup_ms)"),),
            momentary=True,
            effect=_hangup,
        ),
        FaultSpec(
            "brownout",
            "supply dip: the board resets (banner, boot, recalibration, state lost)",
            (_number("ms", 0.0, 0.0, 60_000.0, "time the board stays off before it boots"),),
            momentary=True,
            effect=_brownout,
        ),
        FaultSpec(
            "battery_sag",
            "battery voltage drops",
            (_number("volts", 3.0, 0.0, 100.0, "extra drop in volts (beyond the pack's voltage: 0 V)"),),
            effect=_battery_sag,
        ),
        FaultSpec(
            "floor_slope",
            "the floor tilts under the robot (clearing it restores the profile's floor)",
            (
                _number("deg", 3.0, -20.0, 20.0, "rise toward the start heading, degrees"),
                _number("cross_deg", 0.0, -20.0, 20.0, "rise to the left of it, degrees (rolls the body)"),
            ),
            effect=_floor_slope,
        ),
        FaultSpec(
            "bump",
            "the wheels hit a bump: a horizontal impulse at the axle",
            (_number("ns", 1.0, -100.0, 100.0, "impulse in N*s, + forward"),),
            momentary=True,
            effect=_bump,
        ),
        FaultSpec(
            "esc_latency",
            "motor frames reach the ESC later (sent from now on)",
            (_number("ms", 30.0, 0.0, 1000.0, "added transport delay in ms"),),
            effect=_esc_latency,
        ),
        FaultSpec(
            "battery_low",
            "the pack is nearly empty: its charge drops to soc (clearing it restores the charge and the ESC)",
            (_number("soc", 0.05, 0.0, 1.0, "state of charge, 0 empty to 1 full"),),
            effect=_battery_low,
        ),
        FaultSpec(
            "motor_dead",
            "a wheel motor produces no torque",
            (ArgSpec("side", "choice", "which wheel", choices=("left", "right", "both"), default="left"),),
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
        try:
            out[key] = param.check(name, raw)
        except ControlRefused as exc:
            raise FaultError(str(exc)) from None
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
