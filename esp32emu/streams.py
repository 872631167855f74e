"""The names of esp32emu's output streams and emission kinds, defined once.

Their values are the wire strings (``"telemetry"``, ``"event"`` ...) that appear in control
stream messages, recordings and scenario conditions, so a member compares equal to, hashes
like and serialises as its string: code can switch on the type while every file and socket
keeps the text users script against.
"""

from __future__ import annotations

from enum import Enum
from typing import Literal

__all__ = ["EmissionKind", "RECORDED", "SUBSCRIBABLE", "Stream"]


class _WireStr(str, Enum):
    """A ``str`` enum whose ``str()`` and format are the wire value (``enum.StrEnum`` is 3.11+)."""

    def __str__(self) -> str:
        return str.__str__(self)

    def __format__(self, spec: str) -> str:
        return str.__format__(self, spec)

    def __hash__(self) -> int:  # Enum hashes the member name: "event" in {Stream.EVENT} must hold
        return str.__hash__(self)


class Stream(_WireStr):
    """A stream of the control socket or of a recording."""

    TELEMETRY = "telemetry"
    EVENT = "event"
    MOTOR = "motor"
    SERIAL = "serial"
    CONTROL = "control"
    #: Recording only: banner lines, the recording's header, the physical robot beside the firmware.
    TEXT = "text"
    META = "meta"
    TRUTH = "truth"


#: What the board (or the control plane) emitted: the ``kind`` of an ``Emission``. A Literal, not
#: an enum: the firmware builds thousands a second and its outputs are hashed byte for byte.
EmissionKind = Literal["telemetry", "event", "motor", "text", "control"]


#: What a control-socket subscriber can ask for, in the order the docs list them.
SUBSCRIBABLE: tuple[Stream, ...] = (Stream.TELEMETRY, Stream.EVENT, Stream.MOTOR, Stream.SERIAL, Stream.CONTROL)
#: What a recording holds.
RECORDED: tuple[Stream, ...] = (
    Stream.META, Stream.TELEMETRY, Stream.EVENT, Stream.TEXT, Stream.MOTOR, Stream.CONTROL, Stream.SERIAL, Stream.TRUTH,
)  # fmt: skip
