"""A scenario's windows are board time: a board that runs late (starved of CPU) is not a failure.

On a loaded CI machine the real daemon can get no CPU for a while and then catch up; its
output then arrives later than the wall clock says it should. The runner keeps an ``expect``
window open until the board's own output has shown the window go by, so the verdict is the
board's, not the machine's. Here a virtual-clock driver plays that board: scenario time runs on
while the board stands still, from 2000 to 2600 ms, and the board is 600 ms late from then on.
"""

from __future__ import annotations

import io
import time

from esp32emu.scenario import EXIT_FAILED, EXIT_PASS, parse_scenario
from esp32emu.scenario.drivers import VirtualDriver
from esp32emu.scenario.runner import run_scenario

STALL_FROM_MS, STALL_MS = 2000.0, 600.0


class _StarvedDriver(VirtualDriver):
    """Scenario time is the wall clock; the board gets none of it during the stall."""

    def __init__(self, *, dies_at_ms: float | None = None, **kw: object) -> None:
        super().__init__(**kw)  # type: ignore[arg-type]
        self.scenario_ms = 0.0
        self.dies_at_ms = dies_at_ms

    def alive(self) -> bool:
        return self.dies_at_ms is None or self.scenario_ms < self.dies_at_ms

    def now_ms(self) -> float:
        return self.scenario_ms

    def board_time_ms(self) -> float:
        return float(self.emu.now_ms)

    def advance_to(self, ms: float) -> None:
        self.scenario_ms = max(self.scenario_ms, ms)
        s = self.scenario_ms
        board = s if s < STALL_FROM_MS else (STALL_FROM_MS if s < STALL_FROM_MS + STALL_MS else s - STALL_MS)
        if not self.alive():  # the daemon is gone: its time stops where it died
            board = min(board, float(self.emu.now_ms))
        super().advance_to(board)


def _scenario(expectation: str) -> str:
    return f"""
[scenario]
name = "starved"
seed = 1

[[step]]
at = 1900
send = "H"

[[step]]
at = 2000
send = "A"

[[step]]
{expectation}
"""


def _run(expectation: str, *, dies_at_ms: float | None = None) -> tuple[int, str]:
    out = io.StringIO()
    res = run_scenario(
        parse_scenario(_scenario(expectation), path="starved.toml"),
        _StarvedDriver(profile="esp32s3-balance", seed=1, dies_at_ms=dies_at_ms),
        out=out,
    )
    return res.exit_code, out.getvalue()


def test_an_event_the_late_board_sends_inside_its_window_passes() -> None:
    # armed comes 500 ms of board time after A: scenario time 3100, past a 1000 ms wall window
    code, out = _run('expect = { event = "armed", src = "jetson" }\nwithin = 1000')
    assert code == EXIT_PASS, out


def test_a_window_the_board_really_lets_pass_still_fails() -> None:
    code, out = _run('expect = { event = "armed", src = "jetson" }\nwithin = 300')
    assert code == EXIT_FAILED, out
    assert "not seen in 300 ms" in out


def test_expect_not_is_not_passed_by_the_stall() -> None:
    # the board arms 500 ms (its time) after A: inside a 900 ms window, however late it runs
    code, out = _run('expect_not = { event = "armed" }\nwithin = 900')
    assert code == EXIT_FAILED, out


def test_a_board_that_dies_in_the_window_fails_it_at_once() -> None:
    """Its time stops at the stall: the window would wait out its cap (2 x 5 s + 30 s) unless
    the runner sees the board is gone. Process time bounds the wait, load or not."""
    t0 = time.process_time()
    code, out = _run('expect = { event = "armed", src = "jetson" }\nwithin = 5000', dies_at_ms=2300.0)
    assert code == EXIT_FAILED, out
    assert "not seen in 5000 ms (the board stopped: its stream ended)" in out
    assert time.process_time() - t0 < 20.0


def test_expect_not_is_not_passed_by_a_board_that_died() -> None:
    code, out = _run('expect_not = { event = "armed" }\nwithin = 5000', dies_at_ms=2300.0)
    assert code == EXIT_FAILED, out
    assert "the board stopped in the window: its stream ended" in out
