"""Rounding a float to a number of decimals as ``round(x, n)`` does, for less.

Every telemetry line rounds five readings to 1 or 2 decimals. ``round(x, n)`` prints ``x`` to
a decimal string and parses it back; :func:`round_decimals` scales, rounds and divides, and
keeps ``round`` for the values where that could differ (tested bit for bit against it).

Pure module: no I/O, no clock.
"""

from __future__ import annotations

import math
from typing import Final

__all__ = ["round_decimals"]


#: Scaled values below this are rounded here: a product's error (half an ulp, under 1.2e-7
#: of a unit here) is then far below :data:`_TIE_MARGIN`.
_SCALED_MAX: Final = 1e9
#: Scaled values this close to a tie (``k + 0.5``) go to ``round``, whose decimal
#: conversion sees the exact binary value; elsewhere the rounded product cannot cross the tie.
_TIE_MARGIN: Final = 1e-6
#: ``10**digits`` as exact doubles, for the digits rounded here.
_SCALES: Final[tuple[float, ...]] = tuple(10.0**d for d in range(16))


# Pays: round(x, n) instead costs 18 k instructions more a telemetry line, compiled (callgrind).
def round_decimals(x: float, digits: int) -> float:
    """``round(x, digits)``, bit for bit, zero's sign included (computed here for 0 to 15 digits).

    ``round`` returns the double nearest to ``N / 10**digits``, with ``N`` the exact value of
    ``x * 10**digits`` rounded to an integer, ties to even. Away from a tie, the computed
    product rounds to the same ``N``; ``N`` and ``10**digits`` are exact doubles, so one IEEE
    division gives that same nearest double.
    """
    if not 0 <= digits < len(_SCALES):
        return round(x, digits)
    scale = _SCALES[digits]
    y = x * scale
    if -_SCALED_MAX < y < _SCALED_MAX:
        low = math.floor(y)
        frac = y - low  # exact: y and its floor are doubles less than 1 apart
        if abs(frac - 0.5) > _TIE_MARGIN:
            n = low + 1 if frac > 0.5 else low
            return n / scale if n != 0 else math.copysign(0.0, x)
    return round(x, digits)
