"""Bench: CH343 pacing (``serial.pace``) — throughput, losslessness and the daemon's CPU.

* ``virtual``: an in-process board on a ``VirtualClock``, a client writing ``C`` lines whenever
  the paced line accepts more, for ``--seconds`` of board time: bytes per second delivered to
  the firmware (target baud/10 = 11 520 at 115200) and a byte-for-byte order check.
* ``daemon``: the real daemon with a paced profile, a pyserial client flooding the pty for
  ``--seconds``: delivered bytes per second of board time, every byte delivered, and the
  daemon's CPU while flooding and while idle (a paced line must not cost a busy loop).

Floors in the same run: the wire itself (baud/10 bytes/s, printed as a ratio), and for the
idle CPU a bare pty board (``_floor.py``) printing 50 Hz telemetry-length lines to a reader.

Usage: ``python bench/bench_pacing.py [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import threading
import time

import serial

from esp32emu import Emulator, VirtualClock, load_profile
from esp32emu.control.client import ControlClient
from esp32emu.transports.base import make_transport
from esp32emu.transports.loop import LoopTransport

sys.path.insert(0, os.path.dirname(__file__))
from _installed import banner, esp32emu_command

BAUD = 115200


def flood(n: int) -> bytes:
    return b"".join(f"C{i % 1000},{i // 1000}\n".encode() for i in range(n))


def bench_virtual(seconds: float) -> tuple[float, bool]:
    p = load_profile()
    emu = Emulator(p.replace(serial=dataclasses.replace(p.serial, pace=True)), clock=VirtualClock(), seed=1)
    transport = make_transport("loop", emu.serial, None)
    assert isinstance(transport, LoopTransport)
    port = transport.open()
    emu.run_for(1.2)
    got: list[bytes] = []
    emu.serial.board_taps.append(got.append)
    stream = flood(int(seconds * 2000))
    sent = 0
    t_start = emu.now_us
    for _ in range(int(seconds * 1000)):
        room = emu.serial.rx_room()
        if room:
            port.write(stream[sent : sent + room])
            sent += min(room, len(stream) - sent)
        emu.run_for(0.001)
    delivered = b"".join(got)
    return len(delivered) / ((emu.now_us - t_start) / 1e6), stream.startswith(delivered)


def _cpu(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_daemon(seconds: float) -> dict[str, float]:
    tmp = tempfile.mkdtemp(prefix="esp32emu-bench-")
    profile = os.path.join(tmp, "paced.toml")
    with open(profile, "w") as fh:
        fh.write('name = "paced"\nversion = 1\nextends = "esp32s3-balance"\n[serial]\npace = true\n')
    control = os.path.join(tmp, "c.sock")
    proc = subprocess.Popen(
        [*esp32emu_command(), "--pty", "--control", control, "--profile", profile],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert proc.stdout is not None
        port = serial.Serial(proc.stdout.readline().strip(), BAUD, timeout=0.1)
        stop = threading.Event()

        def reader() -> None:
            while not stop.is_set():
                port.read(65536)

        rd = threading.Thread(target=reader)
        rd.start()
        time.sleep(1.5)
        cpu0, t0 = _cpu(proc.pid), time.monotonic()
        time.sleep(3.0)
        idle_cpu = (_cpu(proc.pid) - cpu0) / (time.monotonic() - t0)
        data = flood(int(seconds * 3000))
        written = 0
        with ControlClient(control) as ctl:
            s0 = ctl.request("state")["state"]
            cpu0, t0 = _cpu(proc.pid), time.monotonic()
            while time.monotonic() - t0 < seconds:
                port.write(data[written : written + 256])
                written += 256
            s1 = ctl.request("state")["state"]
            flood_cpu = (_cpu(proc.pid) - cpu0) / (time.monotonic() - t0)
            while ctl.request("state")["state"]["serial"]["rx_delivered"] - s0["serial"]["rx_delivered"] < written:
                time.sleep(0.02)
        stop.set()
        rd.join()
        port.close()
        rate = (s1["serial"]["rx_delivered"] - s0["serial"]["rx_delivered"]) / (
            (s1["uptime_ms"] - s0["uptime_ms"]) / 1000
        )
        return {"rate": rate, "idle_cpu": idle_cpu, "flood_cpu": flood_cpu, "written": written}
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def floor_idle_cpu() -> float:
    """CPU share of a bare pty board with a reader, over 3 s."""
    sys.path.insert(0, os.path.dirname(__file__))
    from _floor import FloorBoard

    board = FloorBoard()
    try:
        port = serial.Serial(board.port, BAUD, timeout=0.1)
        stop = threading.Event()

        def reader() -> None:
            while not stop.is_set():
                port.read(65536)

        rd = threading.Thread(target=reader)
        rd.start()
        time.sleep(1.0)
        cpu0, t0 = _cpu(board.proc.pid), time.monotonic()
        time.sleep(3.0)
        share = (_cpu(board.proc.pid) - cpu0) / (time.monotonic() - t0)
        stop.set()
        rd.join()
        port.close()
        return share
    finally:
        board.stop()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args()
    banner()
    target = BAUD / 10
    rate, ordered = bench_virtual(args.seconds)
    print(f"virtual: {rate:,.0f} B/s delivered (target {target:,.0f}, {100 * (rate / target - 1):+.2f} %), "
          f"in order and complete: {ordered}")  # fmt: skip
    r = bench_daemon(args.seconds)
    floor = floor_idle_cpu()
    err = 100 * (r["rate"] / target - 1)
    print(f"daemon: {r['rate']:,.0f} B/s delivered (target {target:,.0f}, {err:+.2f} %), "
          f"all {int(r['written']):,} bytes delivered; CPU idle {100 * r['idle_cpu']:.1f} %, "
          f"flooding {100 * r['flood_cpu']:.1f} % of one core")  # fmt: skip
    print(f"ratios: delivered / wire {r['rate'] / target:.4f}; idle CPU / bare pty board "
          f"({100 * floor:.2f} %) {r['idle_cpu'] / max(floor, 1e-9):.1f}x")  # fmt: skip


if __name__ == "__main__":
    main()
