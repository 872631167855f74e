"""CPU share of one daemon in three situations, each beside a same-run floor.

* ``armed``: a client heartbeats (``H`` at 10 Hz) and reads every line while the board
  balances, armed;
* ``disarmed``: the same client, the board disarmed (held on its stand);
* ``no client``: nobody has the port open, the board disarmed on its stand.

Two same-run references for each:

* ``floor``: a bare Python pty board (:mod:`_floor`) printing 50 Hz telemetry-length lines,
  read by the same client (for ``no client``: with nobody reading);
* ``steps``: the emulator's own control steps in a child process, with no port and no loop
  (its lines go to a function that drops them), in the daemon's rhythm: 20 steps then a
  20 ms sleep while a client reads 50 Hz telemetry, 250 steps then 250 ms with nobody
  connected (``runtime.QUIET_SLEEP_S``).
  What the daemon costs above it is its shell (loop, port, control server); the rest is the
  steps themselves, which cost more after each sleep than in a tight loop (the ``burst``
  lines print by how much on this machine).

The ``wake`` line is a property of the machine, not of esp32emu: what a call to an empty
Python function costs right after a 20 ms sleep, over what it costs the next time. On a
virtual machine whose caches are cold after every sleep, all the code a wake-up runs pays
that factor, so the daemon's 50 wake-ups a second cost several times their instructions.

Targets (issue 12): armed ≤ 1.5 %, disarmed ≤ 1 %, no client ≤ 0.5 % of a core.

Usage: ``python bench/bench_cpu.py [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

import serial

from esp32emu import Emulator, VirtualClock

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import BenchDaemon, process_cpu_seconds
from _floor import FloorBoard
from _installed import CHILD_CWD, banner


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


_STEPS_CHILD = r"""
import sys, time
from esp32emu import Emulator, VirtualClock
from esp32emu.runtime import QUIET_SLEEP_S
arm, client = sys.argv[1] == "1", sys.argv[2] == "1"
emu = Emulator(clock=VirtualClock(), seed=1)
if client:
    emu.serial.attach(lambda line: None, probe=lambda: 115200)
emu.run_for(1.5)
emu.feed(b"H\nA\n" if arm else b"H\n")
batch = 20 if client else round(QUIET_SLEEP_S * 1000)
print("ready", flush=True)
k = 0
while True:
    for _ in range(batch):
        emu.step()
    k += batch
    if client and k % 100 == 0:
        emu.feed(b"H\n")  # the client's 10 Hz heartbeat
    time.sleep(batch / 1000)
"""


def steps_alone(seconds: float, *, arm: bool, client: bool) -> float:
    """CPU share of the emulator's steps alone, in the daemon's rhythm (module docstring)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _STEPS_CHILD, str(int(arm)), str(int(client))],
        stdout=subprocess.PIPE,
        text=True,
        cwd=CHILD_CWD,
    )
    try:
        assert proc.stdout is not None
        proc.stdout.readline()
        return alone(lambda: process_cpu_seconds(proc.pid), seconds)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def burst_penalty(work: Callable[[], object], batch: int) -> float:
    """Thread CPU per call of ``work`` in batches of ``batch`` calls, each followed by a
    ``batch`` ms sleep (the sleeps not counted), over its cost in a tight loop.

    The tight loop's cost is the least of five runs: on a shared machine the same loop runs
    at up to half speed in some runs, and the ratio is to the machine at full speed.
    """
    for _ in range(200):
        work()
    hot = math.inf
    for _ in range(5):
        c0 = time.thread_time()
        for _ in range(1000):
            work()
        hot = min(hot, (time.thread_time() - c0) / 1000)
    rounds = max(1, 3000 // batch)
    spent = 0.0
    for _ in range(rounds):
        c0 = time.thread_time()
        for _ in range(batch):
            work()
        spent += time.thread_time() - c0
        time.sleep(batch / 1000)
    return spent / (rounds * batch) / hot


def wake_penalty(rounds: int = 200) -> tuple[float, float]:
    """Median wall time of an empty call right after a 20 ms sleep, and of the next call (s)."""
    pc = time.perf_counter
    cold, hot = [], []

    def nothing() -> None:
        return None

    for _ in range(rounds):
        time.sleep(0.02)
        t0 = pc()
        nothing()
        t1 = pc()
        nothing()
        t2 = pc()
        cold.append(t1 - t0)
        hot.append(t2 - t1)
    return statistics.median(cold), statistics.median(hot)


def alone(cpu: Callable[[], float], seconds: float) -> float:
    time.sleep(1.0)
    c0, t0 = cpu(), time.perf_counter()
    time.sleep(seconds)
    return (cpu() - c0) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    banner()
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
        steps = steps_alone(args.seconds, arm=arm, client=client)
        rows.append((name, share, ref, steps, lines))
    print(f"{'situation':12} {'esp32emu':>10} {'floor':>8} {'ratio':>7} {'steps':>8} {'ratio':>7}  lines read")
    for name, share, ref, steps, lines in rows:
        print(
            f"{name:12} {share * 100:9.2f}% {ref * 100:7.2f}% {share / max(ref, 1e-9):6.1f}x "
            f"{steps * 100:7.2f}% {share / max(steps, 1e-9):6.1f}x  {lines}"
        )
    cold, hot = wake_penalty()
    print(
        f"wake: an empty Python call right after a 20 ms sleep {cold * 1e6:.1f} us, "
        f"the next one {hot * 1e6:.1f} us ({cold / max(hot, 1e-9):.0f}x)"
    )
    step = _armed_steps()
    for batch in (20, 250):
        print(
            f"burst: {batch} steps then {batch} ms asleep: CPU per step "
            f"{burst_penalty(step, batch):.2f}x a tight loop's"
        )


def _armed_steps() -> Callable[[], None]:
    """One control step of a balancing board on a virtual clock, a client attached and
    heartbeating at 10 Hz, as in the armed daemon."""
    emu = Emulator(clock=VirtualClock(), seed=1)
    emu.serial.attach(lambda line: None, probe=lambda: 115200)
    emu.run_for(1.5)
    emu.feed(b"H\nA\n")
    emu.run_for(1.0)
    count = 0

    def step() -> None:
        nonlocal count
        count += 1
        if count % 100 == 0:
            emu.feed(b"H\n")
        emu.step()

    return step


if __name__ == "__main__":
    main()
