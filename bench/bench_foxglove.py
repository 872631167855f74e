"""The board's CPU share with the live Foxglove server (``--foxglove``) and 0, 1 and 4 viewers.

Each row is one daemon with an armed Jetson client heartbeating and reading every line (as in
``bench_cpu.py``'s ``armed``); the viewers are ``websockets`` clients subscribed to every
channel (tests/clients/foxglove_viewer.py), each in its own process, so only the board's share
is the daemon's. Two same-run references:

* ``floor``: a bare Python pty board (:mod:`_floor`) printing 50 Hz lines to the same client;
* ``no --foxglove``: the same daemon without the server, what the rows above it add to.

``process`` is the daemon's whole CPU (the SDK's sending threads included); ``loop`` its main
thread alone, the board's loop, which is what a viewer could slow.

Usage: ``python bench/bench_foxglove.py [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import BenchDaemon, process_cpu_seconds
from _floor import FloorBoard
from _installed import banner, esp32emu_command
from bench_cpu import with_client

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VIEWER = os.path.join(ROOT, "tests", "clients", "foxglove_viewer.py")


def _url(d: BenchDaemon) -> str:
    for _ in range(100):
        ctl = [*esp32emu_command(), "ctl", "--control", d.control, "state"]
        r = subprocess.run(ctl, capture_output=True, text=True)
        if r.returncode == 0:
            return str(json.loads(r.stdout)["foxglove"]["url"])
        time.sleep(0.1)
    raise SystemExit("bench: the daemon's control socket never answered")


def _thread_cpu_seconds(pid: int) -> float:
    """CPU time of a process's main thread alone: the board's loop, without the SDK's threads."""
    return process_cpu_seconds(pid, thread=pid)


def _row(viewers: int | None, seconds: float) -> tuple[float, float, int, list[dict[str, int]]]:
    """(CPU share of the process, of its loop thread, lines the serial client read, what each viewer received)."""
    # --foreground: a daemon that may still detach starts its Foxglove server only once detached
    d = BenchDaemon("--foreground") if viewers is None else BenchDaemon("--foreground", "--foxglove", "127.0.0.1:0")
    procs: list[subprocess.Popen[str]] = []
    try:
        if viewers:
            url = _url(d)
            for _ in range(viewers):  # each reads for the measured run plus the client's 2.5 s settling
                p = subprocess.Popen([sys.executable, VIEWER, url, str(seconds + 4)], stdout=subprocess.PIPE, text=True)
                assert p.stdout is not None and p.stdout.readline().startswith("subscribed")
                procs.append(p)
        marks: list[tuple[float, float]] = []  # (loop thread CPU, wall) at the client's two readings

        def cpu() -> float:
            marks.append((_thread_cpu_seconds(d.proc.pid), time.perf_counter()))
            return d.cpu_seconds()

        share, lines = with_client(d.port, cpu, seconds, arm=True)
        (loop0, t0), (loop1, t1) = marks[0], marks[-1]
        loop_share = (loop1 - loop0) / (t1 - t0)
        received = [json.loads(p.communicate(timeout=30)[0].splitlines()[-1]) for p in procs]
        return share, loop_share, lines, received
    finally:
        for p in procs:
            p.kill()
            p.wait()
        d.stop()


def _floor_share(seconds: float) -> float:
    """CPU share of the bare pty board read by the same client."""
    floor = FloorBoard()
    try:
        return with_client(floor.port, floor.cpu_seconds, seconds, arm=False)[0]
    finally:
        floor.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    banner()
    ref = _floor_share(args.seconds)
    base, base_loop, base_lines, _ = _row(None, args.seconds)
    rows = [(f"--foxglove, {n} viewer{'s' if n != 1 else ''}", *_row(n, args.seconds)) for n in (0, 1, 4)]
    print(f"{'situation':24} {'process':>8} {'/floor':>7} {'/no fox':>8} {'loop':>7} {'/no fox':>8}  lines read"
          "  telemetry per viewer")  # fmt: skip
    print(f"{'floor (bare pty board)':24} {ref * 100:7.2f}% {1.0:6.1f}x")
    print(f"{'no --foxglove':24} {base * 100:7.2f}% {base / max(ref, 1e-9):6.1f}x {1.0:7.2f}x "
          f"{base_loop * 100:6.2f}% {1.0:7.2f}x  {base_lines:10}")  # fmt: skip
    for name, share, loop_share, lines, received in rows:
        tel = ",".join(str(r.get("/esp32emu/telemetry", 0)) for r in received) or "-"
        print(
            f"{name:24} {share * 100:7.2f}% {share / max(ref, 1e-9):6.1f}x {share / max(base, 1e-9):7.2f}x "
            f"{loop_share * 100:6.2f}% {loop_share / max(base_loop, 1e-9):7.2f}x  {lines:10}  {tel}"
        )


if __name__ == "__main__":
    main()
