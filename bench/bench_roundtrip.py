"""Event round trip over the pty: write ``E``, ``readline`` until the ``estop`` line.

Floor measured in the same run, with the same pyserial ``readline`` client: a bare Python pty
board (:mod:`_floor`) that prints 50 Hz telemetry-length lines and answers ``E`` with a line
as long as the ``estop`` event. The ratio is what esp32emu adds over a program that only moves
the same bytes. Targets (issue 12): p50 ≤ 1.5× the floor, p99 ≤ 1 ms.

Usage: ``python bench/bench_roundtrip.py [--n 400]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import serial

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import BenchDaemon, percentile
from _floor import FloorBoard


def roundtrips(port: serial.Serial, n: int) -> list[float]:
    """Milliseconds from writing ``E`` to reading the line that answers it."""
    out = []
    for _ in range(n):
        port.reset_input_buffer()
        t0 = time.perf_counter()
        port.write(b"E\n")
        while b'"estop"' not in port.readline():
            pass
        out.append((time.perf_counter() - t0) * 1000)
        time.sleep(0.002 + 0.003 * (len(out) % 7) / 7)  # spread over the telemetry phase
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=400)
    args = ap.parse_args()
    floor = FloorBoard()
    try:
        with serial.Serial(floor.port, 115200, timeout=1) as p:
            time.sleep(0.3)
            ref = roundtrips(p, args.n)
    finally:
        floor.stop()
    d = BenchDaemon()
    try:
        with serial.Serial(d.port, 115200, timeout=1) as p:
            time.sleep(1.5)
            emu = roundtrips(p, args.n)
    finally:
        d.stop()
    for name, v in (("floor (bare pty board)", ref), ("esp32emu E->estop", emu)):
        print(f"{name:24s} p50 {percentile(v, 0.5):.3f} ms  p99 {percentile(v, 0.99):.3f} ms  max {max(v):.3f} ms")
    p50 = percentile(emu, 0.5) / percentile(ref, 0.5)
    p99 = percentile(emu, 0.99) / percentile(ref, 0.99)
    print(f"ratio to floor: p50 {p50:.2f}x  p99 {p99:.2f}x")


if __name__ == "__main__":
    main()
