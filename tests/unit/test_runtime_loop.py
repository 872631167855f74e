"""The real-time loop: its order of work after it wakes (notices that must not wait come first),
and how long it sleeps (to the next output, or longer while nobody is connected)."""

from __future__ import annotations

import os
import threading
import time
from types import SimpleNamespace
from typing import Any

from esp32emu.clock import MonotonicClock
from esp32emu.emulator import Emulator
from esp32emu.plant.imu import preload_noise
from esp32emu.runtime import KEEP_UP_S, QUIET_SLEEP_S, Loop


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

    def sync(self, planned_s: float = 0.0) -> int:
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


def test_an_after_input_reader_runs_after_the_other_readers_of_its_wake_up() -> None:
    """A control request found with port input in one wake-up is answered after that input."""
    order: list[str] = []
    loop = Loop(_Board(order))  # type: ignore[arg-type]
    pipes = [os.pipe() for _ in range(3)]
    try:
        # registered first, so the selector would hand it over first
        loop.add_reader(pipes[0][0], lambda: (order.append("control"), os.read(pipes[0][0], 16)), after_input=True)
        loop.add_reader(pipes[1][0], lambda: (order.append("port"), os.read(pipes[1][0], 16)))
        loop.add_reader(pipes[2][0], lambda: (order.append("tcp"), os.read(pipes[2][0], 16)))
        loop.on_tick.append(loop.stop)
        for _, w in pipes:
            os.write(w, b"x")
        loop.run()
    finally:
        loop.close()
        for r, w in pipes:
            os.close(r)
            os.close(w)
    assert order[0] == "steps" and order[-1] == "control"
    assert sorted(order[1:3]) == ["port", "tcp"]


def test_re_adding_a_reader_without_the_flag_drops_it() -> None:
    def register(loop: Loop, fd: int, cb: Any) -> None:
        loop.add_reader(fd, cb, before_steps=True)
        loop.add_reader(fd, cb)

    assert _one_wake(register) == ["steps", "reader"]


class _PacedBoard(_Board):
    """Records the lag each catch-up was told was planned (the sleep before it)."""

    def __init__(self) -> None:
        super().__init__([])
        self.planned: list[float] = []
        self.serial = SimpleNamespace(seconds_to_next_release=lambda: 1.0)

    def seconds_to_next_output(self) -> float:
        return 0.020

    def sync(self, planned_s: float = 0.0) -> int:
        self.planned.append(planned_s)
        return 0


def _sleeps(quiet: bool) -> tuple[list[float], list[float]]:
    """Three turns of the loop, without sleeping: the timeouts it waited with, and the lags
    it then told the board were planned."""
    board = _PacedBoard()
    loop = Loop(board)  # type: ignore[arg-type]
    waits: list[float] = []
    loop._wait = lambda timeout: (waits.append(timeout), [])[1]  # type: ignore[method-assign]
    loop.quiet = lambda: quiet
    loop.on_tick.append(lambda: len(waits) >= 3 and loop.stop())
    try:
        loop.run()
    finally:
        loop.close()
    return waits, board.planned


def test_with_someone_connected_the_loop_wakes_for_the_next_output() -> None:
    waits, planned = _sleeps(quiet=False)
    assert waits == [0.020] * 3 and KEEP_UP_S > 0.020
    assert planned == waits  # the sleep is no stall


def test_with_nobody_connected_the_loop_sleeps_longer_and_says_so() -> None:
    waits, planned = _sleeps(quiet=True)
    assert waits == [QUIET_SLEEP_S] * 3 and QUIET_SLEEP_S > KEEP_UP_S
    assert planned == waits


def test_a_quiet_board_wakes_less_and_input_finds_it_caught_up() -> None:
    """In real time: nobody connected, the loop wakes once per quiet sleep (not 50 times a second), and an
    fd that becomes ready is handled with the board already caught up to the moment it was
    written (the backlog of up to 100 ms runs first). Both hold on a loaded machine: a late
    loop only wakes less, and catches up further."""
    preload_noise()  # as the daemon does: numpy's import in the first step would be a stall
    emu = Emulator(clock=MonotonicClock(), seed=1)
    loop = Loop(emu)
    loop.quiet = lambda: True
    wakes = [0]
    loop.on_tick.append(lambda: wakes.__setitem__(0, wakes[0] + 1))
    r, w = os.pipe()
    board_ms_at_read: list[float] = []

    def readable() -> None:
        os.read(r, 16)
        board_ms_at_read.append(emu.now_us / 1000.0)

    loop.add_reader(r, readable)
    runner = threading.Thread(target=loop.run)
    try:
        runner.start()
        time.sleep(2.0)
        written_ms = (emu.clock.now() - emu._t0) * 1000.0  # board time the byte arrives at
        os.write(w, b"x")
        time.sleep(0.3)
    finally:
        loop.stop()
        runner.join(10)
        loop.close()
        os.close(r)
        os.close(w)
    # Each wake not caused by the fd follows a QUIET_SLEEP_S sleep, which never ends early, and
    # moves the board on by at least that (a late wake runs late or halts; it never runs
    # less): so in board time, not the machine's, at most one wake per quiet sleep, plus the
    # fd's. 50 Hz pacing would be 50 a second.
    board_s = emu.now_us / 1_000_000
    assert 1 <= wakes[0] <= board_s / QUIET_SLEEP_S + 2, (wakes[0], board_s)
    assert len(board_ms_at_read) == 1
    assert board_ms_at_read[0] >= written_ms - 1.0  # caught up first (to within a step)


def test_a_callback_handed_over_by_another_thread_wakes_the_loop_and_runs_after_the_catch_up() -> None:
    order: list[str] = []
    board = _Board(order)
    board.seconds_to_next_output = lambda: 3600.0  # type: ignore[method-assign]  # nothing due: it would sleep
    loop = Loop(board)  # type: ignore[arg-type]
    loop.max_sleep_s = 3600.0

    def hand_over() -> None:
        loop.call_soon_threadsafe(lambda: order.append("first"))
        loop.call_soon_threadsafe(lambda: (order.append("second"), loop.stop()))

    other = threading.Thread(target=hand_over)
    try:
        other.start()
        loop.run()  # returns only if the hand-over woke it
    finally:
        other.join()
        loop.close()
    assert [what for what in order if what != "steps"] == ["first", "second"]
    assert order[order.index("first") - 1] == "steps"  # the board caught up before it ran
