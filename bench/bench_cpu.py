"""CPU share of one daemon in three situations, each beside a same-run floor.

* ``armed``: a client heartbeats (``H`` at 10 Hz) and reads every line while the board
  balances, armed;
* ``disarmed``: the same client, the board disarmed (held on its stand);
* ``no client``: nobody has the port open, the board disarmed on its stand.

Floor: a bare Python pty board (:mod:`_floor`) printing 50 Hz telemetry-length lines, read by
the same client (for ``no client``: with nobody reading). Targets (issue 12): armed ≤ 1.5 %,
disarmed ≤ 1 %, no client ≤ 0.5 % of a core.

Usage: ``python bench/bench_cpu.py [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable

import serial

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import BenchDaemon
from _floor import FloorBoard


def with_client(port_path: str, cpu: Callable[[], float], seconds: float, *, arm: bool) -> tuple[float, int]:
    """CPU share of the process behind ``port_path`` while a heartbeat client reads it."""
    with serial.Serial(port_path, 115200, timeout=0.05) as port:
        time.sleep(1.5)
        port.write(b"H\nA\n" if arm else b"H\n")
        time.sleep(1.0)
        c0, t0 = cpu(), time.perf_counter()
        lines = 0
        next_hb = 0.0
        while time.perf_counter() - t0 < seconds:
            if time.perf_counter() >= next_hb:
                port.write(b"H\n")
                next_hb = time.perf_counter() + 0.1
            lines += len(port.read(port.in_waiting or 1).splitlines())
        return (cpu() - c0) / (time.perf_counter() - t0), lines


def alone(cpu: Callable[[], float], seconds: float) -> float:
    time.sleep(1.0)
    c0, t0 = cpu(), time.perf_counter()
    time.sleep(seconds)
    return (cpu() - c0) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    rows = []
    for name, arm, client in (("armed", True, True), ("disarmed", False, True), ("no client", False, False)):
        floor = FloorBoard()
        try:
            ref = (
                with_client(floor.port, floor.cpu_seconds, args.seconds, arm=False)[0]
                if client
                else alone(floor.cpu_seconds, args.seconds)
            )
        finally:
            floor.stop()
        d = BenchDaemon()
        try:
            if client:
                share, lines = with_client(d.port, d.cpu_seconds, args.seconds, arm=arm)
            else:
                share, lines = alone(d.cpu_seconds, args.seconds), 0
        finally:
            d.stop()
        rows.append((name, share, ref, lines))
    print(f"{'situation':12} {'esp32emu':>10} {'floor':>8} {'ratio':>7}  lines read")
    for name, share, ref, lines in rows:
        print(f"{name:12} {share * 100:9.2f}% {ref * 100:7.2f}% {share / max(ref, 1e-9):6.1f}x  {lines}")


if __name__ == "__main__":
    main()
