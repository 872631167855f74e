"""Bench: command lines per second the board decodes with pacing off (USB CDC), none lost.

Two measurements of the same thing:

* ``in-process``: ``Emulator.feed()`` (serial line + firmware decoder + command handling) on
  the CDC profile, ``--lines`` distinct ``C`` lines in 4 KB chunks, the board stepping 1 ms
  between chunks as the daemon would. Counts every decoded command and checks the last one.
* ``daemon``: the real ``esp32emu --pty`` on the CDC profile, a pyserial client writing the
  lines as fast as the pty takes them; timed until the daemon reports every byte delivered to
  the firmware (``state.serial.rx_delivered``), with no ``err`` event on the wire.

Floor measured in the same run: a bare Python loop that splits the same bytes into lines and
parses each ``C`` line's two integers (no decoder state, no board); the ratio is how many
times slower than that the board decodes.

Usage: ``python bench/bench_decode.py [--lines 500000] [--daemon-lines 300000]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time

import serial

from esp32emu import Emulator, VirtualClock, load_profile
from esp32emu.control.client import ControlClient

sys.path.insert(0, os.path.dirname(__file__))
from _installed import banner, esp32emu_command


def make_lines(n: int) -> list[bytes]:
    return [f"C{i % 1000},{i // 1000 % 1000}\n".encode() for i in range(n)]


def bench_in_process(n: int) -> float:
    emu = Emulator(load_profile("esp32s3-balance-cdc"), clock=VirtualClock(), seed=1)
    emu.run_for(1.2)
    decoded = 0
    errors = 0
    feed = emu.board.decoder.feed

    def counting_feed(data: bytes) -> list:  # type: ignore[type-arg]
        nonlocal decoded, errors
        out = feed(data)
        decoded += len(out)
        errors += sum(1 for item in out if not hasattr(item, "kind"))
        return out

    emu.board.decoder.feed = counting_feed  # type: ignore[method-assign]
    lines = make_lines(n)
    data = b"".join(lines)
    chunks = [data[i : i + 4096] for i in range(0, len(data), 4096)]
    t0 = time.perf_counter()
    for chunk in chunks:
        emu.feed(chunk)
        emu.run_for(0.001)
    dt = time.perf_counter() - t0
    assert decoded == n and errors == 0, (decoded, errors)
    last = lines[-1].decode()[1:].split(",")
    assert emu.board.jetson_drive == (int(last[0]), int(last[1]))
    return n / dt


def bench_floor(n: int) -> float:
    """Lines per second of a bare split-and-parse loop over the same bytes."""
    data = b"".join(make_lines(n))
    t0 = time.perf_counter()
    count = 0
    for line in data.split(b"\n"):
        if line[:1] == b"C":
            a, b = line[1:].split(b",")
            int(a)
            int(b)
            count += 1
    dt = time.perf_counter() - t0
    assert count == n
    return n / dt


def bench_daemon(n: int) -> tuple[float, float]:
    tmp = tempfile.mkdtemp(prefix="esp32emu-bench-")
    control = os.path.join(tmp, "c.sock")
    proc = subprocess.Popen(
        [*esp32emu_command(), "--pty", "--control", control, "--profile", "esp32s3-balance-cdc"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        port = serial.Serial(path, timeout=0.1)
        out: list[bytes] = []
        stop = threading.Event()

        def reader() -> None:
            while not stop.is_set():
                out.append(port.read(65536))

        rd = threading.Thread(target=reader)
        rd.start()
        time.sleep(1.2)
        data = b"".join(make_lines(n))
        with ControlClient(control) as ctl:
            before = ctl.request("state")["state"]["serial"]["rx_delivered"]
            cpu0 = _cpu(proc.pid)
            t0 = time.perf_counter()
            for i in range(0, len(data), 65536):
                port.write(data[i : i + 65536])
            while ctl.request("state")["state"]["serial"]["rx_delivered"] - before < len(data):
                time.sleep(0.005)
            dt = time.perf_counter() - t0
            cpu = _cpu(proc.pid) - cpu0
        time.sleep(0.2)
        stop.set()
        rd.join()
        port.close()
        assert b'"ev":"err"' not in b"".join(out)
        return n / dt, cpu / dt
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _cpu(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--lines", type=int, default=500_000)
    p.add_argument("--daemon-lines", type=int, default=300_000)
    args = p.parse_args()
    banner()
    floor = bench_floor(args.lines)
    rate = bench_in_process(args.lines)
    print(f"floor (bare split + int parse): {floor:,.0f} lines/s")
    print(
        f"in-process: {rate:,.0f} command lines/s decoded, {args.lines:,} of {args.lines:,} (none lost); "
        f"{floor / rate:.1f}x slower than the floor"
    )
    if args.daemon_lines:
        drate, cpu = bench_daemon(args.daemon_lines)
        print(
            f"daemon over a pty: {drate:,.0f} command lines/s, {args.daemon_lines:,} delivered, "
            f"no err; daemon CPU {cpu * 100:.0f} % of one core; {floor / drate:.1f}x slower than the floor"
        )


if __name__ == "__main__":
    main()
