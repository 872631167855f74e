"""Bench: 60 s of board time on a virtual clock, balancing and driving, telemetry encoded.

The library promise (``from esp32emu import Emulator, VirtualClock``) is "faster than real
time"; the target (issue 12) is ≥ 200× (60 s of board time in ≤ 0.3 s of wall time). Floor
measured in the same run: a bare Python loop of the same number of iterations doing a few
float operations each; the ratio says how many bare iterations one board millisecond costs. The run is
what a test would do: boot and calibrate, heartbeat + arm, then drive with a ``C`` every
100 ms while the board sends telemetry at 50 Hz (JSON lines, kept in ``emu.outputs``) and
motor frames at 50 Hz. ``--profile`` prints where the time goes (cProfile, by own time).

Usage: ``python bench/bench_virtual_clock.py [--seconds 60] [--repeat 3] [--profile]``.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

from esp32emu import Emulator, VirtualClock

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _installed import banner

__all__ = ["run_once"]


def run_once(seconds: float, seed: int = 1) -> tuple[float, Emulator]:
    """Wall seconds for ``seconds`` of board time; returns the emulator for checks."""
    emu = Emulator(clock=VirtualClock(), seed=seed)
    t0 = time.perf_counter()
    emu.run_for(1.5)  # boot + gyro calibration
    emu.feed(b"H\nA\n")
    emu.run_for(0.6)  # arming hold
    left = seconds - 2.1
    tick = 0
    while left > 1e-9:
        step = min(0.1, left)
        emu.feed(b"C200,0\n" if (tick // 50) % 2 == 0 else b"C-200,100\n")  # 5 s out, 5 s back
        emu.run_for(step)
        left -= step
        tick += 1
    return time.perf_counter() - t0, emu


def bare_loop(steps: int) -> float:
    """Wall seconds for ``steps`` iterations of a loop doing a few float operations."""
    x, v = 0.0, 0.001
    t0 = time.perf_counter()
    for i in range(steps):
        x = x * 0.999 + v
        v = -v if i & 1 else v
    assert x == x
    return time.perf_counter() - t0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--profile", action="store_true", help="cProfile one run, top 20 by own time")
    args = p.parse_args()
    banner()
    best = float("inf")
    emu: Emulator | None = None
    for _ in range(args.repeat):
        wall, emu = run_once(args.seconds)
        best = min(best, wall)
    assert emu is not None
    steps = round(args.seconds * emu.control_hz)
    floor = min(bare_loop(steps) for _ in range(args.repeat))
    tel = emu.board.telemetry()
    n_tel = sum(1 for e in emu.outputs if e.kind == "telemetry")
    speed = args.seconds / best
    print(f"{args.seconds:g} s of board time: best {best:.3f} s wall of {args.repeat} ({speed:.0f}x real time)")
    print(f"  floor: {steps} bare float-loop iterations in {floor * 1000:.1f} ms; one board step = "
          f"{best / floor:.0f}x a bare iteration")  # fmt: skip
    wire = len(emu.wire_bytes())
    print(f"  final state {tel['st']}, pitch {tel['p']} deg, {n_tel} telemetry lines, {wire} wire bytes")
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        run_once(args.seconds)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)
    return 0


if __name__ == "__main__":
    sys.exit(main())
