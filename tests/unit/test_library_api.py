"""The library API of the README: the board faster than real time from Python, no fds."""

from __future__ import annotations

import json
import time

from esp32emu import Emulator, VirtualClock


def test_readme_example() -> None:
    emu = Emulator(clock=VirtualClock(), seed=1)
    emu.run_for(1.5)  # boot and gyro calibration
    emu.feed(b"H\nA\n")  # heartbeat and arm, as the Jetson would
    emu.run_for(0.6)  # the 500 ms arming hold
    assert emu.events()[-1] == {"ev": "armed", "src": "jetson"}
    for _ in range(20):  # drive: a C every 100 ms
        emu.feed(b"C400,0\n")
        emu.run_for(0.1)
    assert emu.state()["robot"]["v"] > 0.2
    emu.set_fault("rc_loss")  # faults by catalogue name, as over the socket
    emu.clear_fault("rc_loss")
    emu.push(20.0)  # shove it over
    assert emu.run_until(lambda e: e.board.telemetry()["st"] == "DISARMED", timeout=3.0)
    assert {"ev": "disarmed", "why": "tilt"} in emu.events()
    emu.run_for(0.05)  # the next telemetry line reports it
    lines = [json.loads(x) for x in emu.wire_bytes().splitlines() if x.startswith(b"{")]
    assert [x for x in lines if "st" in x][-1]["st"] == "DISARMED"  # the bytes a Jetson would have read


def test_same_seed_same_bytes() -> None:
    def run(seed: int) -> bytes:
        emu = Emulator(seed=seed)
        emu.run_for(1.5)
        emu.feed(b"H\nA\n")
        emu.run_for(1.0)
        return emu.wire_bytes()

    assert run(4) == run(4)
    assert run(4) != run(5)


def test_sixty_seconds_of_board_time_faster_than_real_time() -> None:
    """60 s balancing with telemetry encoded, faster than real time: what the test's name says.

    The target on a quiet machine (≤ 1.2 s, 50× real time) is ``bench/bench_virtual_clock.py``'s
    to report; an absolute bound here failed on a shared, loaded CI machine (7.1 s against 6 s
    under ``pytest -n 8`` beside two busy processes), and so did 30 s of wall time at a load of
    14 on two cores. So the bound is on this process's own CPU time, which a crowded machine
    does not stretch the way it stretches the wall clock: the test fails only if 60 s of board
    time cost more than 30 s of CPU.
    """
    emu = Emulator(clock=VirtualClock(), seed=1)
    t0 = time.process_time()
    emu.run_for(1.5)
    emu.feed(b"H\nA\n")
    emu.run_for(0.6)
    for i in range(579):
        emu.feed(b"C200,0\n" if (i // 50) % 2 == 0 else b"C-200,100\n")
        emu.run_for(0.1)
    cpu = time.process_time() - t0
    assert emu.now_ms == 60_000
    assert emu.board.telemetry()["st"] == "ARMED"  # balanced the whole minute
    assert sum(1 for e in emu.outputs if e.kind == "telemetry") == 3000
    print(f"60 s of board time in {cpu:.3f} s of CPU ({60 / cpu:.0f}x real time)")
    assert cpu < 30.0
