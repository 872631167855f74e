"""Event round trip over the pty: write ``E``, ``readline`` until the ``estop`` line.

Floor measured in the same run, with the same pyserial ``readline`` client: a bare Python pty
board (:mod:`_floor`) that prints 50 Hz telemetry-length lines and answers ``E`` with a line
as long as the ``estop`` event. The ratio is what esp32emu adds over a program that only moves
the same bytes. Targets (issue 12): p50 ≤ 1.5× the floor, p99 ≤ 1 ms.

Each figure is also split by what the client read first. The board decodes a command after
the steps that were due before it, so a telemetry line that falls due between the client's
``E`` and the reply leaves first, and pyserial's ``readline`` reads it byte by byte (about
15 µs a byte on a 2-core VM) before it reaches the reply. The share of such round trips is about the
board's reaction time over the 20 ms telemetry period; once it passes 1 %, it is what the p99
measures. The floor answers a command before a line that is due, so few of its replies
have a line in front.

Usage: ``python bench/bench_roundtrip.py [--n 400]``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import serial

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import BenchDaemon, percentile
from _floor import FloorBoard
from _installed import banner


def roundtrips(port: serial.Serial, n: int) -> tuple[list[float], list[bool]]:
    """Milliseconds from writing ``E`` to reading the line that answers it, and for each
    whether another line was read in front of the reply."""
    out: list[float] = []
    behind: list[bool] = []
    for _ in range(n):
        port.reset_input_buffer()
        t0 = time.perf_counter()
        port.write(b"E\n")
        lines = 1
        while b'"estop"' not in port.readline():
            lines += 1
        out.append((time.perf_counter() - t0) * 1000)
        behind.append(lines > 1)
        time.sleep(0.002 + 0.003 * (len(out) % 7) / 7)  # spread over the telemetry phase
    return out, behind


def report(name: str, times: list[float], behind: list[bool]) -> None:
    first = [t for t, b in zip(times, behind, strict=True) if not b]
    share = 100 * sum(behind) / len(behind)
    print(
        f"{name:24s} p50 {percentile(times, 0.5):.3f} ms  p99 {percentile(times, 0.99):.3f} ms  "
        f"max {max(times):.3f} ms  | behind a line: {share:.1f} %  reply first: p99 "
        f"{percentile(first, 0.99) if first else math.nan:.3f} ms"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=400)
    args = ap.parse_args()
    banner()
    floor = FloorBoard()
    try:
        with serial.Serial(floor.port, 115200, timeout=1) as p:
            time.sleep(0.3)
            ref, ref_behind = roundtrips(p, args.n)
    finally:
        floor.stop()
    d = BenchDaemon()
    try:
        with serial.Serial(d.port, 115200, timeout=1) as p:
            time.sleep(1.5)
            emu, emu_behind = roundtrips(p, args.n)
    finally:
        d.stop()
    report("floor (bare pty board)", ref, ref_behind)
    report("esp32emu E->estop", emu, emu_behind)
    p50 = percentile(emu, 0.5) / percentile(ref, 0.5)
    p99 = percentile(emu, 0.99) / percentile(ref, 0.99)
    print(f"ratio to floor: p50 {p50:.2f}x  p99 {p99:.2f}x")


if __name__ == "__main__":
    main()
