"""round_even is round() for floats: the motor commands depend on it bit for bit."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from esp32emu.firmware.rounding import round_even


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_same_as_round_for_any_finite_float(x: float) -> None:
    assert round_even(x) == round(x)


@given(st.integers(-(2**53), 2**53))
def test_ties_and_their_neighbours_round_as_round_does(k: int) -> None:
    tie = k + 0.5
    for x in (tie, math.nextafter(tie, -math.inf), math.nextafter(tie, math.inf), float(k)):
        assert round_even(x) == round(x), x


@pytest.mark.parametrize("x", [0.5, 1.5, 2.5, -0.5, -1.5, -2.5, 0.49999999999999994, -0.0, 2.0**52 + 1, 1e300])
def test_boundary_values(x: float) -> None:
    assert round_even(x) == round(x)


@pytest.mark.parametrize(
    ("x", "error"), [(math.nan, ValueError), (math.inf, OverflowError), (-math.inf, OverflowError)]
)
def test_non_finite_raises_like_round(x: float, error: type[Exception]) -> None:
    with pytest.raises(error):
        round(x)
    with pytest.raises(error):
        round_even(x)
