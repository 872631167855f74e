"""A dashboard attached late, in a real terminal (tmux) at 80×24 and 120×40.

What happened before it attached is in its event log (the board's history since boot), a
robot standing still draws a flat pitch trace on the row labelled 0 between symmetric labels,
and fault actions are written in one casing.
"""

from __future__ import annotations

import re
import shlex
import time

import pytest

from tests.e2e.test_faults_harness import ESP32EMU, calibrated_board
from tests.tui.tmux import Tmux

pytestmark = pytest.mark.tui

_STAMP = r"\s+\d+\.\d{3} "  # board time in seconds, as the event log prints it


def _trace_rows(screen: str) -> list[str]:
    lines = screen.splitlines()
    top = next(i for i, ln in enumerate(lines) if ln.startswith("─ pitch"))
    bottom = next(i for i, ln in enumerate(lines) if ln.startswith("─ events"))
    return lines[top + 1 : bottom]


def _wait_trace(t: Tmux, marks: int, timeout: float = 20.0) -> str:
    """The screen once the trace shows at least ``marks`` pitch samples."""
    deadline = time.monotonic() + timeout
    screen = t.capture()
    while time.monotonic() < deadline:
        screen = t.capture()
        if "─ events" in screen and sum(row.count("●") for row in _trace_rows(screen)) >= marks:
            return screen
        time.sleep(0.2)
    raise AssertionError(f"the trace never showed {marks} samples:\n{screen}")


@pytest.mark.parametrize(("width", "height"), [(80, 24), (120, 40)])
def test_a_late_dashboard_shows_the_history_and_a_flat_trace(width: int, height: int) -> None:
    with calibrated_board(seed=6) as (d, _):
        d.fault("battery_sag")
        d.clear("battery_sag")
        t = Tmux(f"{ESP32EMU} tui --control {shlex.quote(d.control_path)}", width=width, height=height)
        try:
            t.wait_for(r"connected to esp32emu", 15)
            screen = t.capture()
            # the actions before the dashboard attached, with their board times, in order
            history = r"\n".join(
                [_STAMP + r"fault set battery_sag volts=3\.0\s*", _STAMP + r"fault clear battery_sag\s*"]
            )
            assert re.search(history + r"\n\s+· connected to esp32emu", screen), screen
            assert "SET" not in screen
            if height >= 40:  # tall enough for the whole history since boot
                assert re.search(_STAMP + r"boot fw=.*\n" + _STAMP + r"ready\s*\n", screen), screen

            screen = _wait_trace(t, marks=30)
            rows = _trace_rows(screen)
            labels = [row[:4].strip() for row in rows]
            assert len(rows) % 2 == 1, screen
            middle = len(rows) // 2
            assert (labels[0], labels[middle], labels[-1]) == ("+5", "0", "-5"), screen
            marks = [row.count("●") for row in rows]
            assert sum(marks) == marks[middle] >= 30, screen  # still robot: every sample on the 0 row
        finally:
            t.kill()
