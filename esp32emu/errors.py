"""The small exception tree of esp32emu.

Every error carries the offending name and value so a message can say exactly what was wrong.
Malformed serial input never raises: it becomes an ``err`` event on the wire instead.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "EmuError", "ProfileError", "TransportError", "ControlError", "ControlUnreachable", "ControlTimeout",
    "ControlRefused", "FaultError", "did_you_mean",
]  # fmt: skip


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest known name, or ``""`` when none is close."""
    import difflib  # only a bad name needs it: not imported while the daemon starts

    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class EmuError(Exception):
    """Base of every error esp32emu raises on purpose."""


class ProfileError(EmuError):
    """A profile file or value is invalid.

    Attributes:
        key: dotted key that was wrong (``serial.baud``), or ``""`` for a whole-file problem.
        value: the offending value, if any.
    """

    def __init__(self, message: str, *, key: str = "", value: object = None) -> None:
        super().__init__(message)
        self.key = key
        self.value = value


class TransportError(EmuError):
    """A transport could not be opened or served."""


class ControlError(EmuError):
    """A control request failed: the base of the three ways it can (catch this for any of them)."""


class ControlUnreachable(ControlError):
    """No daemon to talk to: nothing listens at the socket, or the connection went away."""


class ControlTimeout(ControlError):
    """The daemon did not answer in time (it may still be there: a starved machine)."""


class ControlRefused(ControlError):
    """The request was refused: unknown verb or name, a bad value, or the board said no.

    The connection is fine; the same request will be refused again.
    """


class FaultError(ControlRefused):
    """A fault name or parameter is invalid."""
