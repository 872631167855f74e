"""CPU of the two ways esp32emu runs where Linux's pty and inotify are not all there, each beside
a same-run reference.

* ``esp32emu:// board``: a Python process that opens ``serial.serial_for_url("esp32emu://")``
  and reads every line (50 Hz telemetry) for the whole run: the board, its loop thread and the
  client in one process. Reference: the same client, a separate process, reading a daemon's
  pty (``esp32emu --pty``), the two processes' CPU added.
* ``pty polling``: a daemon with nobody connected and ``ESP32EMU_NO_INOTIFY=1`` (its watch
  looks every 50 ms, what macOS gets). Reference: the same daemon with inotify.

Each line prints the share of one core and the ratio to its reference.

Usage: ``python bench/bench_portable.py [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import BenchDaemon, process_cpu_seconds
from _installed import CHILD_CWD, banner

_READER = r"""
import sys, time, serial
import esp32emu.urlhandler
url, seconds = sys.argv[1], float(sys.argv[2])
port = serial.serial_for_url(url, 115200, timeout=0.2)
print("open", flush=True)
sys.stdin.readline()  # measuring from here
end = time.monotonic() + seconds
lines = 0
while time.monotonic() < end:
    if port.readline():
        lines += 1
port.close()
print(lines, flush=True)
"""


def client_share(url: str, seconds: float, others: list[int]) -> tuple[float, int]:
    """CPU share of a reading client process (plus the processes ``others``) over ``seconds``."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _READER, url, str(seconds)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=CHILD_CWD,
    )  # fmt: skip
    assert proc.stdin is not None and proc.stdout is not None
    assert proc.stdout.readline().strip() == "open"
    time.sleep(1.5)  # past calibration and start-up
    pids = [proc.pid, *others]
    c0, t0 = sum(process_cpu_seconds(p) for p in pids), time.perf_counter()
    proc.stdin.write("\n")
    proc.stdin.flush()
    time.sleep(seconds)
    c1, t1 = sum(process_cpu_seconds(p) for p in pids), time.perf_counter()
    lines = int(proc.stdout.readline())
    proc.wait(timeout=30)
    return 100.0 * (c1 - c0) / (t1 - t0), lines


def idle_share(seconds: float, env: dict[str, str]) -> float:
    daemon = BenchDaemon(env=env)
    try:
        time.sleep(2.0)
        c0, t0 = daemon.cpu_seconds(), time.perf_counter()
        time.sleep(seconds)
        return 100.0 * (daemon.cpu_seconds() - c0) / (time.perf_counter() - t0)
    finally:
        daemon.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    banner()
    inproc, inproc_lines = client_share("esp32emu://", args.seconds, [])
    daemon = BenchDaemon()
    try:
        via_pty, pty_lines = client_share(daemon.port, args.seconds, [daemon.proc.pid])
    finally:
        daemon.stop()
    print(
        f"esp32emu:// board      {inproc:5.2f} % of a core ({inproc_lines} lines read)   "
        f"daemon + pty client {via_pty:5.2f} % ({pty_lines} lines)   ratio {inproc / via_pty:4.2f}"
    )
    env = {k: v for k, v in os.environ.items() if k != "ESP32EMU_NO_INOTIFY"}
    with_inotify = idle_share(args.seconds, env)
    polling = idle_share(args.seconds, {**env, "ESP32EMU_NO_INOTIFY": "1"})
    print(
        f"pty polling, no client {polling:5.2f} % of a core   "
        f"with inotify {with_inotify:5.2f} %   ratio {polling / with_inotify:4.2f}"
    )


if __name__ == "__main__":
    main()
