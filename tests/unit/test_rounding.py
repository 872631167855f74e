"""round_decimals is round(x, n) for floats: the telemetry lines depend on it bit for bit."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from esp32emu.firmware.rounding import round_decimals


def _same_float(a: float, b: float) -> bool:
    """Equal as doubles, zero's sign included (NaN equals NaN)."""
    return struct.pack("<d", a) == struct.pack("<d", b)


@given(st.floats(allow_nan=True, allow_infinity=True), st.integers(-3, 17))
def test_round_decimals_is_round_for_any_float_and_digits(x: float, digits: int) -> None:
    assert _same_float(round_decimals(x, digits), round(x, digits)), (x, digits)


@given(st.integers(-(10**9), 10**9), st.integers(0, 6))
def test_round_decimals_near_decimal_ties_is_round(k: int, digits: int) -> None:
    """Decimal ties (k + 0.5) / 10**digits are never exact doubles, bar a few: the nearest
    doubles on each side, and their neighbours, round as ``round`` rounds them."""
    tie = (k + 0.5) / 10.0**digits
    below, above = math.nextafter(tie, -math.inf), math.nextafter(tie, math.inf)
    for x in (tie, below, above, math.nextafter(below, -math.inf), math.nextafter(above, math.inf), -tie):
        assert _same_float(round_decimals(x, digits), round(x, digits)), (x, digits)


@pytest.mark.parametrize(
    "x", [0.125, 0.295, 2.675, 1.005, -0.005, -0.001, -0.0, 0.0, 5e-324, 1e-300, 1e7 + 0.005, 12.345, 99.995, -23.455]
)
@pytest.mark.parametrize("digits", [0, 1, 2, 3])
def test_round_decimals_known_hard_cases(x: float, digits: int) -> None:
    assert _same_float(round_decimals(x, digits), round(x, digits)), (x, digits)
