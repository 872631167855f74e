"""Every field of a telemetry line and of a motor frame, defined once: key, type, unit, rounding, meaning.

A telemetry line (SPEC §4) and a motor frame are flat objects whose keys clients parse. The
board builds them in this order and rounds each reading as given here; the recording schemas
(:mod:`esp32emu.topics`), the reference tables of ``docs/`` (:mod:`esp32emu.docgen`), replay's
comparison, scenario conditions and the TUI read the same rows, so a field added or changed
here is added or changed everywhere at once.

Pure data: no I/O, importable by the firmware.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["MOTOR_FRAME", "MOTOR_FRAME_KEYS", "TELEMETRY", "TELEMETRY_KEYS", "Field", "digits", "field"]


@dataclass(frozen=True)
class Field:
    """One key of a telemetry line or motor frame.

    Attributes:
        key: the name on the wire (an interface: clients parse it).
        type: the Python type of its value: ``int``, ``float``, ``str`` or ``bool``.
        unit: its unit, or the values it takes.
        meaning: what it says, for the reference docs.
        digits: decimals a float reading is rounded to (half to even, as ``round``); a
            non-finite reading is sent as ``null``, since JSON has no NaN. None: sent as is.
        tolerance: how far an emulated value may differ from a real board's in ``esp32emu
            replay`` by default (0: must be equal); None: not compared by value.
        sample: a representative value, to try a dialect template's format spec on.
    """

    key: str
    type: type
    unit: str
    meaning: str
    digits: int | None = None
    tolerance: float | None = None
    sample: Any = 0

    @property
    def json_type(self) -> str:
        """The JSON-schema type of the value."""
        return _JSON_TYPES[self.type]

    @property
    def rounding(self) -> str:
        """How the value is rounded on the wire, in words (for the docs)."""
        if self.digits is None:
            return "-"
        return f"{self.digits} decimal{'s' if self.digits != 1 else ''}, non-finite as null"


_JSON_TYPES = {int: "integer", float: "number", str: "string", bool: "boolean"}
_MOTOR_RANGE = "-1000 to 1000"
_FLAG = "0 / 1"

#: Telemetry fields in wire order.
TELEMETRY: tuple[Field, ...] = (
    Field("t", int, "ms", "board time since the last boot (restarts at 0 after every reset)", sample=12345),
    Field("st", str, "CAL, DISARMED, ARMING, ARMED", "arming state (see the state machine)", tolerance=0,
          sample="ARMED"),
    Field("es", int, _FLAG, "e-stop latch: set by `E`, a remote e-stop; cleared by `Z`", tolerance=0),
    Field("kill", int, _FLAG, "RC kill: still ARMED but motors cut by CH5 going OFF", tolerance=0),
    Field("p", float, "degrees", "pitch as the firmware estimates it, + leaning forward (frozen at its last value "
          "while the IMU gives NaN)", digits=2, tolerance=3.0, sample=0.42),
    Field("r", float, "degrees", "roll as the firmware estimates it (frozen while the IMU gives NaN)", digits=2,
          tolerance=3.0, sample=-0.1),
    Field("gz", float, "deg/s", "yaw rate from the bias-corrected gyro, + turning left", digits=1, tolerance=20.0,
          sample=0.0),
    Field("v", float, "m/s", "measured speed: mean of the two wheels' odometry, + forward", digits=2,
          tolerance=0.25, sample=0.01),
    Field("ml", int, _MOTOR_RANGE, "left motor command sent to the ESC; +/-1000 is full duty (`motor.max`); "
          "replay compares it as gating only", sample=103),
    Field("mr", int, _MOTOR_RANGE, "right motor command sent to the ESC; +/-1000 is full duty (`motor.max`); "
          "replay compares it as gating only", sample=97),
    Field("spd", int, _MOTOR_RANGE, "speed setpoint in effect (Jetson `C`, or RC stick); 1000 = "
          "`balance.speed_max_mps` (1 m/s)", tolerance=0, sample=250),
    Field("str", int, _MOTOR_RANGE, "steer setpoint in effect, + left; 1000 = `balance.yaw_rate_max_dps` "
          "(90 deg/s)", tolerance=0),
    Field("mode", str, "AUTO, ASSIST, RC", "who drives: AUTO (Jetson), ASSIST (Jetson speed, blended steer), RC "
          "(sticks)", tolerance=0, sample="AUTO"),
    Field("rc", str, "NONE (never seen), LIVE, LOST", "ELRS receiver link", tolerance=0, sample="NONE"),
    Field("jet", int, _FLAG, "Jetson link active (an `H` or `C` within the last 500 ms)", tolerance=0, sample=1),
    Field("cal", int, _FLAG, "gyro calibrated (1 s of stillness after boot)", tolerance=0, sample=1),
    Field("bat", float, "volts", "battery voltage at the motor controllers (sags under load)", digits=2,
          tolerance=1.0, sample=24.62),
)  # fmt: skip

#: Motor frame fields (the board -> ESC frame; not on the Jetson's serial line), in order.
MOTOR_FRAME: tuple[Field, ...] = (
    Field("t", int, "ms", "board time of the frame"),
    Field("l", int, _MOTOR_RANGE, "left motor command; +/-1000 is full duty (`motor.max`)"),
    Field("r", int, _MOTOR_RANGE, "right motor command; +/-1000 is full duty (`motor.max`)"),
    Field("cut", bool, "true (absent otherwise)", "the extra frame sent at once when a safety reason cuts the "
          "motors, between two control ticks", sample=True),
)  # fmt: skip

TELEMETRY_KEYS: tuple[str, ...] = tuple(f.key for f in TELEMETRY)
MOTOR_FRAME_KEYS: tuple[str, ...] = tuple(f.key for f in MOTOR_FRAME)
_BY_KEY = {f.key: f for f in TELEMETRY}


def field(key: str) -> Field:
    """The telemetry field ``key`` (a ``KeyError`` for a key that is not one)."""
    return _BY_KEY[key]


def digits(key: str) -> int:
    """The decimals the telemetry reading ``key`` is rounded to (a ``ValueError`` for one sent as is)."""
    d = _BY_KEY[key].digits
    if d is None:
        raise ValueError(f"telemetry field {key!r} is not rounded")
    return d
