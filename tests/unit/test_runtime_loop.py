"""The real-time loop's order of work after it wakes: notices that must not wait come first."""

from __future__ import annotations

import os
from types import SimpleNamespace
from typing import Any

from esp32emu.runtime import Loop


class _Board:
    """Just what the loop asks of an emulator; ``sync`` stands for the steps due after a sleep."""

    def __init__(self, order: list[str]) -> None:
        self.order = order
        self.profile = SimpleNamespace(firmware=SimpleNamespace(stall_halt_ms=100.0))
        self.clock = SimpleNamespace(now=lambda: 0.0)

    def resume_clock(self) -> None:
        pass

    def seconds_to_next_output(self) -> float:
        return 0.5

    def sync(self) -> int:
        self.order.append("steps")
        return 0


def _one_wake(register: Any) -> list[str]:
    order: list[str] = []
    loop = Loop(_Board(order))  # type: ignore[arg-type]
    r, w = os.pipe()
    try:
        register(loop, r, lambda: (order.append("reader"), os.read(r, 16)))
        loop.on_tick.append(loop.stop)
        os.write(w, b"x")
        loop.run()
    finally:
        loop.close()
        os.close(r)
        os.close(w)
    return order


def test_a_before_steps_reader_runs_before_the_catch_up() -> None:
    order = _one_wake(lambda loop, fd, cb: loop.add_reader(fd, cb, before_steps=True))
    assert order == ["reader", "steps"]


def test_an_ordinary_reader_runs_at_board_time_after_the_catch_up() -> None:
    order = _one_wake(lambda loop, fd, cb: loop.add_reader(fd, cb))
    assert order == ["steps", "reader"]


def test_re_adding_a_reader_without_the_flag_drops_it() -> None:
    def register(loop: Loop, fd: int, cb: Any) -> None:
        loop.add_reader(fd, cb, before_steps=True)
        loop.add_reader(fd, cb)

    assert _one_wake(register) == ["steps", "reader"]
