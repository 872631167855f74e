"""Bench: a fleet of boards on one machine, read by one process.

Starts N ``esp32emu --pty`` daemons (seeds 1..N), opens every pty in this one reader process
(one ``select`` loop, a heartbeat ``H`` to each board every 200 ms, as a Jetson would) and for
``--seconds`` timestamps every telemetry line on arrival. Per fleet it reports

* the 50 Hz period error ``|interval - 20 ms|`` over all boards: p50 / p99 / max;
* each board's line rate (lowest and highest) and lines lost: a gap in the telemetry ``t``
  (the board's own clock) larger than one period;
* CPU per board (mean and highest, % of one core) and host stalls the boards reported.

Floor, measured in the same run with the same reader: N bare pty boards (:mod:`_floor`)
printing the same 50 Hz telemetry-length lines. Ratios are esp32emu / floor.

Usage: ``python bench/bench_fleet.py [--boards 8 24 48] [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import time
import tty
from dataclasses import dataclass, field

sys.path.insert(0, os.path.dirname(__file__))
import contextlib
import itertools

from _daemon import percentile as _percentile
from _floor import FloorBoard
from _installed import banner, esp32emu_command

PERIOD_MS = 20.0


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile; NaN when nothing arrived at all."""
    return _percentile(values, q) if values else float("nan")


@dataclass
class Fleet:
    """What one fleet run measured."""

    n: int
    arrivals: list[list[float]] = field(default_factory=list)
    board_t: list[list[int]] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    stalls: int = 0
    seconds: float = 0.0

    def period_errors(self) -> list[float]:
        out: list[float] = []
        for times in self.arrivals:
            out += [abs((b - a) * 1000.0 - PERIOD_MS) for a, b in itertools.pairwise(times)]
        return out

    def rates(self) -> list[float]:
        return [len(times) / self.seconds for times in self.arrivals]

    def lost(self) -> int:
        """Lines missing from the boards' own telemetry clocks (floor boards carry none)."""
        missing = 0
        for ts in self.board_t:
            missing += sum(max(0, round((b - a) / PERIOD_MS) - 1) for a, b in itertools.pairwise(ts))
        return missing


class _Board:
    def __init__(self, proc: subprocess.Popen[str], port: str, control: str | None) -> None:
        self.proc, self.port, self.control = proc, port, control

    def cpu_seconds(self) -> float:
        with open(f"/proc/{self.proc.pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_emulators(n: int, tmp: str) -> list[_Board]:
    procs = []
    for i in range(n):
        control = os.path.join(tmp, f"c{i}.sock")
        cmd = [*esp32emu_command(), "--pty", "--control", control, "--seed", str(i + 1)]
        procs.append((subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True), control))
    boards = []
    for proc, control in procs:
        assert proc.stdout is not None
        boards.append(_Board(proc, proc.stdout.readline().strip(), control))
    return boards


def start_floors(n: int) -> list[_Board]:
    boards = []
    for _ in range(n):
        f = FloorBoard()
        boards.append(_Board(f.proc, f.port, None))
    return boards


def stop(boards: list[_Board]) -> None:
    """SIGTERM every board; one that has not exited 20 s later is killed, so no daemon outlives the bench."""
    for b in boards:
        b.proc.terminate()
    for b in boards:
        try:
            b.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            print(f"bench_fleet: board {b.port} ignored SIGTERM for 20 s: killed", file=sys.stderr)
            b.proc.kill()
            b.proc.wait()


def measure(boards: list[_Board], seconds: float, settle: float) -> Fleet:
    """Read every board from this one process for ``seconds`` after ``settle``."""
    fds = []
    for b in boards:
        fd = os.open(b.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        fds.append(fd)
    index = {fd: i for i, fd in enumerate(fds)}
    bufs = [b""] * len(fds)
    fleet = Fleet(len(boards), [[] for _ in fds], [[] for _ in fds])
    t_settle = time.monotonic() + settle
    t_end = t_settle + seconds
    next_beat = 0.0
    cpu0: list[float] | None = None
    poller = select.epoll()
    for fd in fds:
        poller.register(fd, select.EPOLLIN)
    try:
        while True:
            now = time.monotonic()
            if now >= t_end:
                break
            if cpu0 is None and now >= t_settle:
                cpu0 = [b.cpu_seconds() for b in boards]
                for times, ts in zip(fleet.arrivals, fleet.board_t, strict=False):
                    times.clear()
                    ts.clear()
            if now >= next_beat:
                for fd in fds:
                    with contextlib.suppress(OSError):
                        os.write(fd, b"H\n")
                next_beat = now + 0.2
            for fd, _ in poller.poll(0.05):
                stamp = time.monotonic()
                i = index[fd]
                try:
                    data = os.read(fd, 65536)
                except BlockingIOError:
                    continue
                buf = bufs[i] + data
                *lines, bufs[i] = buf.split(b"\n")
                for line in lines:
                    if line.startswith(b'{"t":'):
                        fleet.arrivals[i].append(stamp)
                        if cpu0 is not None:
                            with contextlib.suppress(ValueError):
                                fleet.board_t[i].append(int(line[5 : line.index(b",")]))
        assert cpu0 is not None
        fleet.seconds = time.monotonic() - t_settle
        fleet.cpu = [(b.cpu_seconds() - c) / fleet.seconds for b, c in zip(boards, cpu0, strict=False)]
    finally:
        poller.close()
        for fd in fds:
            os.close(fd)
    return fleet


def stalls(boards: list[_Board]) -> int:
    from esp32emu.control.client import ControlClient

    total = 0
    for b in boards:
        if b.control is None:
            continue
        try:
            with ControlClient(b.control) as ctl:
                total += int(ctl.request("state")["state"].get("stalls", {}).get("count", 0))
        except Exception:
            pass
    return total


def row(name: str, f: Fleet) -> dict[str, float | int | str]:
    errs = f.period_errors()
    rates = f.rates()
    return {
        "fleet": name,
        "boards": f.n,
        "p50_ms": round(percentile(errs, 0.5), 3),
        "p99_ms": round(percentile(errs, 0.99), 3),
        "max_ms": round(max(errs, default=float("nan")), 3),
        "silent": sum(1 for r in rates if r == 0.0),
        "rate_min_hz": round(min(rates), 2),
        "rate_max_hz": round(max(rates), 2),
        "lost": f.lost(),
        "cpu_mean_pct": round(100 * sum(f.cpu) / len(f.cpu), 2),
        "cpu_max_pct": round(100 * max(f.cpu), 2),
        "stalls": f.stalls,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--boards", type=int, nargs="+", default=[8, 24, 48])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--json", action="store_true", help="one JSON object per fleet instead of a table")
    args = ap.parse_args()
    banner()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    for n in args.boards:
        floors = start_floors(n)
        try:
            floor = measure(floors, args.seconds, settle=1.0)
        finally:
            stop(floors)
        with tempfile.TemporaryDirectory(prefix="esp32emu-fleet-") as tmp:
            emus = start_emulators(n, tmp)
            try:
                emu = measure(emus, args.seconds, settle=2.0)
                emu.stalls = stalls(emus)
            finally:
                stop(emus)
        rows = [row("floor", floor), row("esp32emu", emu)]
        if args.json:
            for r in rows:
                print(json.dumps(r))
        else:
            print(f"\n{n} boards, {args.seconds:g} s, load average {os.getloadavg()[0]:.2f}")
            keys = list(rows[0])[2:]
            print(f"{'':10}" + "".join(f"{k:>13}" for k in keys))
            for r in rows:
                print(f"{r['fleet']:10}" + "".join(f"{r[k]!s:>13}" for k in keys))
            ratio = {
                k: (float(rows[1][k]) / float(rows[0][k]) if float(rows[0][k]) else float("nan"))
                for k in ("p50_ms", "p99_ms", "max_ms", "cpu_mean_pct")
            }
            print(f"{'ratio':10}" + "".join(f"{ratio[k]:>12.2f}x" if k in ratio else f"{'':>13}" for k in keys))


if __name__ == "__main__":
    main()
