"""The RC side of the world: an ELRS transmitter and receiver producing CRSF channel frames.

The firmware only ever sees frames; a link that is down simply produces none, and the board's
own failsafe timer notices. Channels are in microseconds (988..2012, centre 1500).
"""

from __future__ import annotations

from esp32emu.firmware.crsf import RC_CENTRE_US, RC_CHANNELS, RC_MAX_US, RC_MIN_US

__all__ = ["RcLink", "RC_MIN_US", "RC_MAX_US", "DEFAULT_CHANNELS"]

#: Sticks centred, throttle low, CH5 (arm) OFF, CH6 (mode) high = AUTO: with RC up and nothing
#: else touched, the transmitter is a pure kill switch and the Jetson keeps driving.
DEFAULT_CHANNELS = (
    RC_CENTRE_US, RC_CENTRE_US, RC_MIN_US, RC_CENTRE_US, RC_MIN_US, RC_MAX_US, *([RC_CENTRE_US] * (RC_CHANNELS - 6)),
)  # fmt: skip


class RcLink:
    """Transmitter state plus the frame schedule of the receiver.

    Args:
        frame_hz: CRSF frame rate while the link is up.
    """

    def __init__(self, frame_hz: int) -> None:
        self.frame_us = max(1, round(1_000_000 / frame_hz))
        self.up = False
        self.channels = list(DEFAULT_CHANNELS)
        self._next_us: int | None = None

    def set_up(self, up: bool, now_us: int) -> None:
        """Bring the link up (frames start now) or down (frames stop)."""
        if up and not self.up:
            self._next_us = now_us
        self.up = up
        if not up:
            self._next_us = None

    @staticmethod
    def check_channel(number: int, us: int) -> None:
        """Raise ValueError naming the allowed range if ``ch<number>=<us>`` is not valid."""
        if not 1 <= number <= RC_CHANNELS:
            raise ValueError(f"channel ch{number}: allowed ch1 to ch{RC_CHANNELS}")
        if not RC_MIN_US <= us <= RC_MAX_US:
            raise ValueError(f"ch{number}={us}: allowed {RC_MIN_US} to {RC_MAX_US} µs")

    def set_channel(self, number: int, us: int) -> None:
        """Set channel ``number`` (1-based) to ``us`` microseconds."""
        self.check_channel(number, us)
        self.channels[number - 1] = us

    def frames_due(self, now_us: int) -> int:
        """How many frames are due up to ``now_us`` (and consume them)."""
        if not self.up or self._next_us is None:
            return 0
        n = 0
        while self._next_us <= now_us:
            n += 1
            self._next_us += self.frame_us
        return n
