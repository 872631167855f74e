"""The pack's state of charge and the open-circuit voltage it gives.

The charge falls with the current the ESC bridges draw from the pack (``duty * winding
current`` a motor); the open-circuit voltage follows a Li-ion cell's discharge curve, scaled
so that a full pack is ``robot.battery_v``. The bus voltage the board and the ESC's cut-off
see then sags below it through ``robot.battery_r_ohm`` under load, as the robot model solves.
"""

from __future__ import annotations

import bisect
from typing import Final

from esp32emu.config import BatteryConfig

__all__ = ["Battery", "LIION_CELL_V"]

#: A Li-ion (NMC) cell's open-circuit voltage against its state of charge, at 0.2 C.
LIION_CELL_V: Final = (
    (0.0, 3.00),
    (0.05, 3.30),
    (0.10, 3.45),
    (0.20, 3.60),
    (0.30, 3.68),
    (0.40, 3.74),
    (0.50, 3.80),
    (0.60, 3.86),
    (0.70, 3.93),
    (0.80, 4.00),
    (0.90, 4.08),
    (1.00, 4.20),
)
_SOC: Final = [s for s, _ in LIION_CELL_V]
_FULL_CELL_V: Final = LIION_CELL_V[-1][1]


class Battery:
    """A pack that empties.

    Args:
        params: the profile's ``[battery]`` table.
        full_v: the full pack's open-circuit voltage (``robot.battery_v``).
    """

    def __init__(self, params: BatteryConfig, full_v: float) -> None:
        self._capacity_as = params.capacity_ah * 3600.0
        self._flat = params.curve == "flat"
        self._full_v = full_v
        #: State of charge, 0 (empty) to 1 (full).
        self.soc = params.start_soc
        #: Charge drawn so far, A*h.
        self.drawn_ah = 0.0

    def open_circuit_v(self) -> float:
        """The pack's voltage with no load at the present state of charge."""
        if self._flat:
            return self._full_v
        soc = min(1.0, max(0.0, self.soc))
        i = min(len(_SOC) - 1, max(1, bisect.bisect_left(_SOC, soc)))
        (s0, v0), (s1, v1) = LIION_CELL_V[i - 1], LIION_CELL_V[i]
        cell = v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
        return self._full_v * cell / _FULL_CELL_V

    def draw(self, amps: float, dt: float) -> None:
        """``amps`` from the pack for ``dt`` seconds (a capacity of 0 never empties)."""
        if self._capacity_as <= 0.0:
            return
        self.drawn_ah += amps * dt / 3600.0
        self.soc = max(0.0, self.soc - amps * dt / self._capacity_as)
