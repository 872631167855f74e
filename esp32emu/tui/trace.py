"""The pitch/roll trace: a vertical scale whose labels name what each row shows.

A trace drawn in an even number of rows has no row for 0°: a robot standing still at 0° then
lands on the row above or below the middle as its estimate wobbles by hundredths of a degree,
and looks as if it swung between the top and bottom labels. So the trace always has an odd
number of rows with 0° on the middle one, every row is a whole number of degrees from the next
(1, 2 or 5 times a power of ten), and a sample is drawn on the row nearest its value. The full
scale never shrinks below :data:`MIN_FULL_SCALE_DEG`, so sensor noise on a still robot stays on
the zero row however tall the trace is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rich.text import Text

from esp32emu.tui.model import Snapshot

__all__ = [
    "LABEL_WIDTH",
    "MIN_FULL_SCALE_DEG",
    "MIN_TRACE_ROWS",
    "TRACE_DECIMATE",
    "TraceScale",
    "trace_lines",
    "trace_scale",
]

#: Telemetry samples per trace column (50 Hz / 5 = 10 columns a second).
TRACE_DECIMATE = 5
#: The smallest full scale (degrees either side of 0): a still robot's noise stays on the zero row.
MIN_FULL_SCALE_DEG = 5.0
#: Fewest rows a trace is drawn in: +full scale, 0 and -full scale.
MIN_TRACE_ROWS = 3
#: Mantissas of the degrees-per-row step, tried in order within each power of ten.
_STEP_MANTISSAS = (1, 2, 5)
#: Characters of the scale labels at the left of each row.
LABEL_WIDTH = 4


@dataclass(frozen=True, slots=True)
class TraceScale:
    """``rows`` (odd) rows, ``step`` degrees apart, 0° on the middle one."""

    rows: int
    step: float

    @property
    def half(self) -> int:
        """Rows above (and below) the zero row."""
        return self.rows // 2

    @property
    def full(self) -> float:
        """Degrees on the top row (and, negated, on the bottom one)."""
        return self.step * self.half

    def value_of(self, row: int) -> float:
        """The degrees row ``row`` (0 at the top) stands for."""
        return (self.half - row) * self.step

    def row_of(self, deg: float) -> int:
        """The row nearest ``deg``; a value beyond the full scale sits on the edge row."""
        return max(0, min(self.rows - 1, round(self.half - deg / self.step)))

    def label(self, row: int) -> str:
        """The scale label of ``row``: on the top, zero and bottom rows, and halfway between
        them when that is a row of its own; blank elsewhere."""
        labelled = {0, self.half}
        if self.half >= 4 and self.half % 2 == 0:
            labelled.add(self.half // 2)
        if abs(self.half - row) not in labelled:
            return ""
        value = self.value_of(row)
        return "0" if value == 0 else f"{value:+g}"


def trace_scale(peak: float, rows: int) -> TraceScale:
    """The scale for a trace of at most ``rows`` rows whose largest magnitude is ``peak``°.

    An even ``rows`` loses its last row (0° needs a middle row); the step is the smallest of
    1, 2, 5, 10, 20, ... degrees whose full scale holds both ``peak`` and
    :data:`MIN_FULL_SCALE_DEG`.
    """
    rows = max(MIN_TRACE_ROWS, rows if rows % 2 else rows - 1)
    half = rows // 2
    need = max(MIN_FULL_SCALE_DEG, peak if math.isfinite(peak) else 0.0)
    decade = 1
    while True:
        for mantissa in _STEP_MANTISSAS:
            step = mantissa * decade
            if step * half >= need:
                return TraceScale(rows, float(step))
        decade *= 10


def _degrees(value: object) -> float | None:
    """A sample's value, or None for a missing (null: the firmware's NaN) or non-numeric one."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    return None


def trace_lines(s: Snapshot, cols: int, rows: int) -> list[Text]:
    """Pitch (●) and roll (·) over time, newest at the right, zero row dim, labels at the left.

    Returns ``rows`` lines; below :data:`MIN_TRACE_ROWS` they are blank (no scale fits), and an
    even ``rows`` leaves its last line blank.
    """
    if rows < MIN_TRACE_ROWS:
        return [Text(" " * (LABEL_WIDTH + 1 + cols)) for _ in range(max(0, rows))]
    samples = s.trace[-cols * TRACE_DECIMATE :][::-1][::TRACE_DECIMATE][::-1]
    values = [d for pr in samples for v in pr if (d := _degrees(v)) is not None]
    scale = trace_scale(max(map(abs, values), default=0.0), rows)
    grid = [[(" ", "")] * cols for _ in range(scale.rows)]
    grid[scale.half] = [("─", "grey23")] * cols
    offset = cols - len(samples)
    for i, (p, r) in enumerate(samples):
        for value, mark, style in ((r, "·", "magenta"), (p, "●", "bold cyan")):  # pitch on top of roll
            deg = _degrees(value)
            if deg is not None:
                grid[scale.row_of(deg)][offset + i] = (mark, style)
    out = []
    for y, row in enumerate(grid):
        line = Text(f"{scale.label(y):>{LABEL_WIDTH}} ", "grey50")
        for ch, style in row:
            line.append(ch, style)
        out.append(line)
    out += [Text(" " * (LABEL_WIDTH + 1 + cols)) for _ in range(rows - scale.rows)]
    return out
