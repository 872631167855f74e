"""Latency the tap adds: a line's round trip through ``esp32emu tap`` to an echo, beside a bare one.

Reference measured in the same run: the same echo (a child process reading its pty master and
writing the bytes back) opened directly. The tap path crosses the tap twice (Jetson -> board
and back), so the tap's added latency per direction is half the round-trip difference. Rounds
alternate between the two paths in batches, so both see the same machine load. The tap
records to a JSONL file meanwhile, as it would in use. Target (issue 15): added ≤ 1 ms p99.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import serial

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import percentile
from _installed import banner, esp32emu_command

#: A bare echo on a pty: what the tap stands in front of, and the same-run floor without it.
#: It holds its own slave open, so its master never reports a hang-up between clients.
ECHO = r"""
import os, select, sys, tty
m, s = os.openpty(); tty.setraw(s); print(os.ttyname(s), flush=True)
while True:
    select.select([m], [], [])
    try:
        data = os.read(m, 4096)
    except OSError:
        continue
    os.write(m, data)
"""

ROUNDS = 8
PER_ROUND = 100
LINE = b"C123,-45\n"


def _echo() -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    return proc, proc.stdout.readline().strip()


def _roundtrips(port: serial.Serial, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        port.write(LINE)
        buf = b""
        while not buf.endswith(LINE):
            buf += port.read(port.in_waiting or 1)
        out.append((time.perf_counter() - t0) * 1000)
        time.sleep(0.002)
    return out


def main() -> None:
    banner()
    bare_echo, bare_port = _echo()
    tap_echo, tap_board = _echo()
    tmp = tempfile.mkdtemp(prefix="esp32emu-bench-tap-")
    record = os.path.join(tmp, "tap.jsonl")
    tap = subprocess.Popen(
        [*esp32emu_command(), "tap", "--port", tap_board, "--pty", "--record", record],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    assert tap.stdout is not None
    tap_port = tap.stdout.readline().strip()
    bare: list[float] = []
    tapped: list[float] = []
    try:
        with serial.Serial(bare_port, 115200, timeout=1) as b, serial.Serial(tap_port, 115200, timeout=1) as t:
            time.sleep(0.3)
            _roundtrips(b, 20)  # warm both paths up
            _roundtrips(t, 20)
            for _ in range(ROUNDS):
                bare += _roundtrips(b, PER_ROUND)
                tapped += _roundtrips(t, PER_ROUND)
    finally:
        for proc in (tap, bare_echo, tap_echo):
            proc.terminate()
            proc.wait()
    with open(record) as f:
        n_in = sum(1 for line in f if '"dir":"in"' in line)
    b50, b99 = percentile(bare, 0.50), percentile(bare, 0.99)
    t50, t99 = percentile(tapped, 0.50), percentile(tapped, 0.99)
    print(f"round trip of {LINE!r}, {len(bare)} each, rounds interleaved (machine shared, numbers noisy)")
    print(f"  bare pty echo        p50 {b50:.3f} ms  p99 {b99:.3f} ms")
    print(f"  through the tap      p50 {t50:.3f} ms  p99 {t99:.3f} ms  (recording: {n_in} Jetson chunks)")
    print(f"  ratio tap/bare       p50 {t50 / b50:.2f}x  p99 {t99 / b99:.2f}x")
    print(f"  added per direction  p50 {(t50 - b50) / 2:.3f} ms  p99 {(t99 - b99) / 2:.3f} ms  (target p99 <= 1 ms)")


if __name__ == "__main__":
    main()
