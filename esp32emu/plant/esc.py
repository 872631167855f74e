"""The hoverboard ESC's input path: what happens to a motor frame between the board and the wheels.

A real balance board does not set a wheel's voltage directly: it sends a command over a UART to
a hoverboard ESC, which runs its own loop. This models the EFeru hoverboard FOC firmware's path
(``Inc/config.h``): the frame arrives ``delay_ms`` later; every ``loop_ms`` the ESC rate-limits
the last command it has (``rate_per_loop``), low-passes it (``filter``), and drives the motor
with it unless it is below the deadband, where the bridge is released (the wheel coasts, as
cogging and the input deadband make a real hub motor do). Below ``cutoff_v`` of filtered bus
voltage it stops both motors for good, as EFeru's ``BAT_DEAD`` does: the robot falls.

Only built when one of these is on (:func:`esc_is_ideal`): the default profile's commands go to
the wheels at once, as they always did.
"""

from __future__ import annotations

from collections import deque
from typing import Final

from esp32emu.config import EscConfig

__all__ = ["Esc", "esc_is_ideal"]

#: Time constant of the ESC's bus-voltage filter the cut-off compares, s (EFeru: 0.01 a 5 ms loop).
BUS_FILTER_S: Final = 0.5


def esc_is_ideal(params: EscConfig) -> bool:
    """Whether the ESC passes every frame to the wheels at once and unchanged (the default)."""
    return (
        params.delay_ms == 0.0
        and params.rate_per_loop == 0.0
        and params.filter == 1.0
        and params.deadband == 0.0
        and params.cutoff_v == 0.0
    )


class Esc:
    """Both wheels' ESC input path, in motor units (the board's ``motor.max`` scale).

    Args:
        params: the profile's ``[esc]`` table.
    """

    def __init__(self, params: EscConfig) -> None:
        self.params = params
        self._delay_us = round(params.delay_ms * 1000.0)
        #: Extra transport delay a live fault adds, µs (frames sent after it is set are late).
        self.extra_delay_us = 0
        self._loop_us = max(1, round(params.loop_ms * 1000.0))
        self._rate = params.rate_per_loop
        self._filter = params.filter
        self._deadband = params.deadband
        self._cutoff_v = params.cutoff_v
        self._in_flight: deque[tuple[int, float, float]] = deque()
        self._sent = (0.0, 0.0)
        self._arrived = (0.0, 0.0)
        self._limited = [0.0, 0.0]
        self._filtered = [0.0, 0.0]
        self._out = (0.0, 0.0)
        self._next_loop_us = 0
        self._bus_v: float | None = None
        #: The low-voltage cut-off tripped: both motors stopped until :meth:`reset_cutoff`.
        self.cut_out = False

    @property
    def output(self) -> tuple[float, float]:
        """What the motors are driven with now, motor units (0.0: bridge released)."""
        return self._out

    def reset_cutoff(self) -> None:
        """A fresh pack: the cut-off is re-armed and the voltage filter starts again."""
        self.cut_out = False
        self._bus_v = None

    def drive(self, us: int, left: float, right: float, bus_v: float, dt: float) -> tuple[float, float]:
        """The ESC at board time ``us`` with the board's frame ``(left, right)``: the commands the
        motors get for the next ``dt`` seconds, motor units."""
        if (left, right) != self._sent:
            self._sent = (left, right)
            self._in_flight.append((us + self._delay_us + self.extra_delay_us, left, right))
        queue = self._in_flight
        while queue and queue[0][0] <= us:
            _, al, ar = queue.popleft()
            self._arrived = (al, ar)
        self._watch_bus(bus_v, dt)
        if us >= self._next_loop_us:
            self._next_loop_us = us + self._loop_us
            self._loop()
        return self._out

    def _watch_bus(self, bus_v: float, dt: float) -> None:
        if self._cutoff_v <= 0.0 or self.cut_out:
            return
        v = bus_v if self._bus_v is None else self._bus_v + (bus_v - self._bus_v) * min(1.0, dt / BUS_FILTER_S)
        self._bus_v = v
        if v < self._cutoff_v:
            self.cut_out = True

    def _loop(self) -> None:
        """One ESC loop: rate limit, then low-pass (EFeru's order), then the deadband."""
        if self.cut_out:
            self._limited = [0.0, 0.0]
            self._filtered = [0.0, 0.0]
            self._out = (0.0, 0.0)
            return
        rate, k, band = self._rate, self._filter, self._deadband
        out = []
        for side, target in enumerate(self._arrived):
            limited = self._limited[side]
            step = target - limited
            if rate > 0.0 and step > rate:
                step = rate
            elif rate > 0.0 and step < -rate:
                step = -rate
            limited += step
            self._limited[side] = limited
            filtered = self._filtered[side] + k * (limited - self._filtered[side])
            self._filtered[side] = filtered
            out.append(0.0 if -band < filtered < band or filtered == 0.0 else filtered)
        self._out = (out[0], out[1])
