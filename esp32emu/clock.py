"""Injected time: one ``Clock`` protocol, a monotonic clock and a virtual clock.

The emulator never reads the wall clock itself; it asks its clock, and never asks which kind
of clock it was given: the protocol says what differs. Tests pass a ``VirtualClock`` and step
the board faster than real time with no sleeps.
"""

from __future__ import annotations

import time
from typing import Protocol

__all__ = ["Clock", "MonotonicClock", "VirtualClock"]


class Clock(Protocol):
    """Source of monotonic time in seconds, and how it relates to the board's steps.

    Attributes:
        stepped: True when time moves only as the emulator steps (a virtual clock): a blocking
            read must run the board itself to see an answer, and outputs are kept by default
            because nobody listens in real time. False for a clock that moves by itself.
    """

    stepped: bool

    def now(self) -> float:
        """Return the current time in seconds (arbitrary origin, never decreasing)."""
        ...

    def advance(self, seconds: float) -> None:
        """The emulator ran ``seconds`` of board time: a stepped clock moves to match; a real one
        moves by itself and ignores it."""
        ...


class MonotonicClock:
    """The real clock: ``time.monotonic``."""

    stepped = False

    def now(self) -> float:
        return time.monotonic()

    def advance(self, seconds: float) -> None:
        """Real time is not moved by the board; the daemon waits for it instead."""


class VirtualClock:
    """A clock that only moves when told to.

    Args:
        start: initial time in seconds.
    """

    stepped = True

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (must not be negative)."""
        if seconds < 0:
            raise ValueError(f"a clock cannot go backwards (advance by {seconds})")
        self._t += seconds
