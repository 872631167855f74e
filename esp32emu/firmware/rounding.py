"""Rounding a float to the nearest int, ties to even: what ``round(x)`` does.

The board rounds its motor commands twice per control tick. ``round()`` is a generic call in
the compiled build (``esp32emu.build``: mypyc has no native ``round``), where this function
compiles to a few machine instructions. It returns the same int as ``round(x)`` for every
finite float (tested against it over random and boundary values); like ``round`` it raises
for NaN and infinity.

Pure module: no I/O, no clock.
"""

from __future__ import annotations

import math

__all__ = ["round_even"]


def round_even(x: float) -> int:
    """``round(x)`` for a finite float: the nearest int, and the even one of two at a tie."""
    low = math.floor(x)
    # low + 0.5 is exact below 2**52; above, every float is an integer and x == low.
    half = low + 0.5
    if x > half or (x == half and low % 2 == 1):
        return low + 1
    return low
