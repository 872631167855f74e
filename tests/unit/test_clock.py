"""The emulator asks its clock what it needs (``stepped``, ``advance``) instead of checking its class."""

from __future__ import annotations

from esp32emu import Emulator, MonotonicClock, VirtualClock
from esp32emu.clock import Clock


class TenthsClock:
    """A stepped clock of the user's own that is not a VirtualClock: counts time in 0.1 ms ticks."""

    stepped = True

    def __init__(self) -> None:
        self.ticks = 0

    def now(self) -> float:
        return self.ticks / 10_000

    def advance(self, seconds: float) -> None:
        self.ticks += round(seconds * 10_000)


def test_a_stepped_clock_of_any_class_is_advanced_by_the_board_and_keeps_outputs() -> None:
    clock = TenthsClock()
    emu = Emulator(clock=clock, seed=2)
    assert emu.keep_outputs  # nobody listens in real time
    emu.run_for(0.25)
    assert clock.ticks == 2500 and emu.now_ms == 250
    assert emu.run_until(lambda e: e.now_ms >= 300, timeout=1.0)
    assert clock.ticks == 3000
    assert emu.due_steps() == 0  # the clock and the board agree
    assert emu.outputs  # the boot banner and events were kept


def test_the_shipped_clocks_say_whether_they_are_stepped() -> None:
    clocks: list[Clock] = [VirtualClock(), MonotonicClock(), TenthsClock()]
    assert [c.stepped for c in clocks] == [True, False, True]
    real = MonotonicClock()
    before = real.now()
    real.advance(100.0)  # the board does not move real time
    assert real.now() - before < 50.0
    assert not Emulator(clock=real).keep_outputs
