"""Wheel odometry from Hall-sensor counts, as a hoverboard ESC measures it.

A hub motor's three Hall sensors change state six times an electrical turn: 90 counts a wheel
turn for a 15-pole-pair hoverboard motor, 5.8 mm of travel a count on a 6.5-inch tyre. The ESC
reports the speed of the last count period (one count's travel over the time between the last
two edges) and, while no new edge comes, no more than one count over the time since the last
one: slow speeds read in coarse steps, and a stopped wheel reads zero only after
:data:`STOPPED_S` without an edge.
"""

from __future__ import annotations

import math
from typing import Final

#: A wheel with no Hall edge for this long reads 0 (the ESC's speed timeout), s.
STOPPED_S: Final = 0.5

__all__ = ["HallOdometry"]


class HallOdometry:
    """Both wheels' Hall-count speed, from the wheels' true speeds relative to the body.

    Args:
        counts_per_turn: Hall edges a wheel turn.
        wheel_radius_m: the tyre's radius.
    """

    def __init__(self, counts_per_turn: int, wheel_radius_m: float) -> None:
        self.metres_per_count = 2.0 * math.pi * wheel_radius_m / counts_per_turn
        self._travel = [0.0, 0.0]  # each wheel's travel relative to the body, m
        self._count = [0, 0]
        self._last_edge_s = [0.0, 0.0]
        self._speed = [0.0, 0.0]  # speed of the last count period, m/s
        self._t = 0.0

    @property
    def counts(self) -> tuple[int, int]:
        """The counters, left and right (+ forward)."""
        return (self._count[0], self._count[1])

    def read(self, true_speeds: tuple[float, float], dt: float) -> tuple[float, float]:
        """Advance ``dt`` seconds at ``true_speeds`` (m/s) and return the speeds the ESC reports."""
        self._t += dt
        out = []
        per = self.metres_per_count
        for side, v in enumerate(true_speeds):
            self._travel[side] += v * dt
            count = math.floor(self._travel[side] / per)
            edges = count - self._count[side]
            since = self._t - self._last_edge_s[side]
            if edges != 0:
                self._count[side] = count
                self._speed[side] = edges * per / since
                self._last_edge_s[side] = self._t
                out.append(self._speed[side])
                continue
            speed = self._speed[side]
            if since >= STOPPED_S:
                out.append(0.0)
                continue
            bound = per / since
            out.append(speed if abs(speed) <= bound else math.copysign(bound, speed))
        return (out[0], out[1])
