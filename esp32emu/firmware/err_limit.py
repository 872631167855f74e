"""Rate limit for ``err`` events on the wire, so an echo loop cannot flood the Jetson.

A client that leaves echo on (``stty sane; cat`` on the port) sends every line the board
prints straight back as a command; each is invalid, each earns an ``err`` event, which is
echoed again: thousands of ``err`` lines a second drown the telemetry. The firmware still
answers every line as it always does (an invalid line changes nothing); only the ``err``
*reports* are coalesced: at most ``serial.err_max_per_s`` per one-second window, and when a
window in which some were held back ends, one ``err`` event carrying ``"suppressed": n``.

Board time only (pure firmware logic, no wall clock).
"""

from __future__ import annotations

__all__ = ["ErrLimiter"]

WINDOW_MS = 1000


class ErrLimiter:
    """Decides which ``err`` events are printed and when the suppressed count is reported.

    Args:
        max_per_s: ``err`` events allowed per window; 0 means no limit.
    """

    def __init__(self, max_per_s: int) -> None:
        self.max_per_s = max_per_s
        self._window_start: int | None = None
        self._in_window = 0
        #: Suppressed in the current window, not yet reported.
        self.pending = 0
        #: The ``why`` of the last suppressed event (the report carries it).
        self.pending_why = "unknown_cmd"
        #: Suppressed since boot.
        self.total = 0

    def allow(self, why: str, now_ms: int) -> bool:
        """True if this ``err`` is printed; False: it is counted instead."""
        if self.max_per_s <= 0:
            return True
        if self._window_start is None or now_ms - self._window_start >= WINDOW_MS:
            self._window_start = now_ms
            self._in_window = 0
        if self._in_window < self.max_per_s:
            self._in_window += 1
            return True
        self.pending += 1
        self.pending_why = why
        self.total += 1
        return False

    def report_due(self, now_ms: int) -> bool:
        """Whether the window with held-back events has ended (checked every control tick)."""
        return self.pending > 0 and self._window_start is not None and now_ms - self._window_start >= WINDOW_MS

    def take_report(self, now_ms: int) -> tuple[str, int]:
        """The summary to print now: (why, count). Opens a fresh window that it counts in."""
        why, n = self.pending_why, self.pending
        self.pending = 0
        self._window_start = now_ms
        self._in_window = 1
        return why, n
