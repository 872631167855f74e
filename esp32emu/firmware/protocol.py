"""The Jetson -> board line protocol (SPEC §3): a strict, incremental line decoder.

Lines are ASCII ending in ``\\n``, ``\\r`` or ``\\r\\n`` — one line, not two: terminal programs
(picocom, screen, minicom) send ``\\r`` on Enter, C and Python programs ``\\n``, Windows-minded
ones ``\\r\\n`` — and blank lines are ignored.
Every invalid line produces exactly one :class:`DecodeError` and nothing else, so a corrupted
command can never be half-applied.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass

__all__ = ["Command", "CommandKind", "DecodeError", "LineDecoder", "ERR_REASONS"]


class CommandKind(enum.Enum):
    """The commands of SPEC §3."""

    ARM = "A"
    DISARM = "D"
    ESTOP = "E"
    CLEAR_ESTOP = "Z"
    HEARTBEAT = "H"
    DRIVE = "C"


@dataclass(frozen=True, slots=True)
class Command:
    """A valid command line. ``speed``/``steer`` are already clamped (``DRIVE`` only)."""

    kind: CommandKind
    speed: int = 0
    steer: int = 0


#: The ``why`` values of an ``err`` event.
ERR_REASONS = ("unknown_cmd", "bad_args", "too_long", "non_ascii")


@dataclass(frozen=True, slots=True)
class DecodeError:
    """An invalid line: ``why`` is one of :data:`ERR_REASONS`."""

    why: str
    line: bytes


_SINGLE = {k.value.encode(): k for k in CommandKind if k is not CommandKind.DRIVE}
_DRIVE_RE = re.compile(rb"C([+-]?[0-9]+),([+-]?[0-9]+)")


class LineDecoder:
    """Incremental decoder: feed it any chunks of bytes, get back whole commands or errors.

    Args:
        max_line: longest accepted line in bytes, not counting the line ending.
        drive_max: ``C`` arguments are clamped to +/- this.
    """

    def __init__(self, *, max_line: int = 64, drive_max: int = 1000) -> None:
        self.max_line = max_line
        self.drive_max = drive_max
        self._buf = bytearray()
        self._discarding = False
        self._after_cr = False  # the last byte seen was a '\r': a '\n' now is the same ending

    def reset(self) -> None:
        """Forget any partial line (board reset)."""
        self._buf.clear()
        self._discarding = False
        self._after_cr = False

    def _one_ending(self, data: bytes) -> bytes:
        """Every line ending as one ``\\n``, also when ``\\r`` and ``\\n`` arrive in two chunks."""
        if self._after_cr and data[:1] == b"\n":
            data = data[1:]
        if b"\r" not in data:
            self._after_cr = False
            return data
        self._after_cr = data.endswith(b"\r")
        return data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")

    def feed(self, data: bytes) -> list[Command | DecodeError]:
        """Decode ``data``; returns the commands and errors of every line it completes."""
        out: list[Command | DecodeError] = []
        data = self._one_ending(data)
        start = 0
        while True:
            nl = data.find(b"\n", start)
            chunk = data[start:] if nl < 0 else data[start:nl]
            if self._discarding:
                if nl >= 0:
                    self._discarding = False
            else:
                self._buf += chunk
                if len(self._buf) > self.max_line:
                    out.append(DecodeError("too_long", bytes(self._buf[: self.max_line])))
                    self._buf.clear()
                    self._discarding = nl < 0
                elif nl >= 0:
                    line = bytes(self._buf)
                    self._buf.clear()
                    result = self._decode_line(line)
                    if result is not None:
                        out.append(result)
            if nl < 0:
                return out
            start = nl + 1

    def _decode_line(self, line: bytes) -> Command | DecodeError | None:
        if not line:
            return None
        if any(b < 0x20 or b > 0x7E for b in line):
            return DecodeError("non_ascii", line)
        single = _SINGLE.get(line)
        if single is not None:
            return Command(single)
        if line[:1] == b"C":
            m = _DRIVE_RE.fullmatch(line)
            if m is None:
                return DecodeError("bad_args", line)
            return Command(CommandKind.DRIVE, self._clamp(int(m[1])), self._clamp(int(m[2])))
        if line[:1] in _SINGLE:
            return DecodeError("bad_args", line)
        return DecodeError("unknown_cmd", line)

    def _clamp(self, value: int) -> int:
        return max(-self.drive_max, min(self.drive_max, value))
