"""The pitch trace's scale: a still robot draws a flat line, and every label names its row."""

from __future__ import annotations

import random

import pytest
from rich.console import Console

from esp32emu.tui.model import Model
from esp32emu.tui.panels import render, trace_rows
from esp32emu.tui.trace import MIN_FULL_SCALE_DEG, TraceScale, trace_lines, trace_scale

SIZES = [(80, 24), (100, 30), (120, 40), (160, 50)]


def _model(pitch: list[float], roll: list[float]) -> Model:
    m = Model()
    m.set_connected(True)
    m.on_state({"profile": "esp32s3-balance", "uptime_ms": 9000, "boots": 1, "st": "ARMED", "faults": {}})
    for i, (p, r) in enumerate(zip(pitch, roll, strict=True)):
        m.on_message({"type": "telemetry", "t": i * 20, "data": {"p": p, "r": r}})
    return m


def _trace_on_screen(m: Model, width: int, height: int) -> list[str]:
    """The rows between the trace's title and the event log's, as a terminal shows them."""
    console = Console(width=width, height=height, color_system=None, force_terminal=False)
    with console.capture() as cap:
        console.print(render(m.snapshot(fps=15), width, height), height=height)
    lines = cap.get().splitlines()
    top = next(i for i, ln in enumerate(lines) if ln.startswith("─ pitch"))
    bottom = next(i for i, ln in enumerate(lines) if ln.startswith("─ events"))
    return lines[top + 1 : bottom]


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_a_still_robot_draws_a_flat_trace_at_every_size(width: int, height: int) -> None:
    """A pitch estimate wobbling by hundredths of a degree around 0° stays on the 0 row.

    With two rows labelled +5 and -5 (80x24) it jumped between them, a ±5° swing to the eye.
    """
    rnd = random.Random(25)
    noise = [rnd.uniform(-0.05, 0.05) for _ in range(1500)]
    rows = _trace_on_screen(_model(noise, [n / 2 for n in noise]), width, height)
    assert len(rows) % 2 == 1 and len(rows) >= 3, rows
    middle = len(rows) // 2
    labels = [row[:4].strip() for row in rows]
    assert labels[middle] == "0"
    assert labels[0].startswith("+") and labels[-1] == "-" + labels[0][1:], labels
    marks = [row.count("●") for row in rows]
    assert marks[middle] >= width - 10 and sum(marks) == marks[middle], rows  # flat: one row only


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_a_swinging_robot_is_drawn_within_its_labels(width: int, height: int) -> None:
    pitch = [12.0 * (1 if (i // 40) % 2 else -1) for i in range(1500)]  # a square wave, ±12°
    rows = _trace_on_screen(_model(pitch, [0.0] * len(pitch)), width, height)
    labelled = {y: float(row[:4]) for y, row in enumerate(rows) if row[:4].strip()}
    marked = [y for y, row in enumerate(rows) if "●" in row]
    full = labelled[0]
    assert labelled[len(rows) - 1] == -full and full >= 12.0
    step = full / (len(rows) // 2)
    # +12° and -12° land on the rows nearest them, mirror images about the 0 row
    assert marked == sorted({round(len(rows) // 2 - v / step) for v in (12.0, -12.0)})
    assert len(marked) == 2 and marked[0] + marked[1] == len(rows) - 1


@pytest.mark.parametrize("rows", range(3, 16))
@pytest.mark.parametrize("peak", [0.0, 0.3, 4.9, 5.0, 7.0, 12.0, 45.0, 90.0, 179.0])
def test_every_label_names_the_row_its_value_is_drawn_on(rows: int, peak: float) -> None:
    scale = trace_scale(peak, rows)
    assert scale.rows % 2 == 1 and scale.rows in (rows, rows - 1)
    assert scale.full >= max(peak, MIN_FULL_SCALE_DEG)
    labels = {y: scale.label(y) for y in range(scale.rows) if scale.label(y)}
    assert (labels[0], labels[scale.half], labels[scale.rows - 1]) == (f"+{scale.full:g}", "0", f"-{scale.full:g}")
    for y, text in labels.items():
        value = float(text)
        assert scale.value_of(y) == value and scale.row_of(value) == y
        # drawn: a trace holding exactly that value (and the peak, which fixes the scale)
        m = _model([peak] * 5 + [value] * 5, [None] * 10)  # type: ignore[list-item]
        drawn = trace_lines(m.snapshot(), 2, rows)
        assert drawn[y].plain[:4].strip() == text and drawn[y].plain[-1] == "●"


@pytest.mark.parametrize(
    ("peak", "rows", "step"),
    [
        (0.0, 3, 5.0),  # 80x24: +5 / 0 / -5
        (0.0, 13, 1.0),  # a tall trace: 1° a row, ±6°
        (5.5, 3, 10.0),
        (6.5, 13, 2.0),
        (30.0, 5, 20.0),
        (90.0, 3, 100.0),
        (170.0, 13, 50.0),
    ],
)
def test_the_step_is_the_smallest_of_1_2_5_that_holds_the_peak(peak: float, rows: int, step: float) -> None:
    assert trace_scale(peak, rows) == TraceScale(rows, step)


def test_an_even_number_of_rows_loses_its_last_one_and_too_few_draw_nothing() -> None:
    m = _model([0.0] * 20, [0.0] * 20)
    drawn = trace_lines(m.snapshot(), 4, 4)
    assert [ln.plain for ln in drawn] == ["  +5     ", "   0 ●●●●", "  -5     ", "         "]
    assert [ln.plain for ln in trace_lines(m.snapshot(), 4, 2)] == ["         "] * 2


def test_non_numbers_are_not_drawn() -> None:
    m = _model([0.0, float("nan"), float("inf")] * 5, [0.0] * 15)
    m.on_message({"type": "telemetry", "t": 0, "data": {"p": None, "r": True}})
    assert trace_scale(float("inf"), 3) == TraceScale(3, 5.0)
    drawn = trace_lines(m.snapshot(), 16, 3)
    assert "●" not in drawn[0].plain + drawn[2].plain


@pytest.mark.parametrize("spare", range(4, 60))
def test_the_dashboard_gives_the_trace_an_odd_number_of_rows(spare: int) -> None:
    rows = trace_rows(spare)
    assert rows % 2 == 1 and 3 <= rows <= 13
    if spare >= 6:
        assert spare - (1 + rows) >= 2  # the event log keeps its title and a line
