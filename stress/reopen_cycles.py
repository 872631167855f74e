"""By hand: many open/close cycles of pyserial and raw-open clients against the real daemon.

    .venv/bin/python -m stress.reopen_cycles --cycles 1000 --seed 1

Each cycle picks, from a seeded random source, a client kind (pyserial, which flushes on open,
or a raw ``os.open``, which does not), how long it stays (0-120 ms, reading or not), whether
it sends commands, and the gap before the next open (0, 1, 5 or 20 ms). It reports:

- stale bytes: what was already waiting in the port when a raw client opened (must be 0),
- stale lines: lines a raw client read whose board time is older than its open (must be 0),
- torn lines: received whole lines that are not valid JSON (must be 0),
- the daemon's open fds and RSS after warm-up and at the end (must stay flat).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import select
import time
from dataclasses import dataclass, field

import serial

from stress._rig import Rig, raw_open, whole_lines

GAPS_MS = (0.0, 1.0, 5.0, 20.0)


@dataclass
class Report:
    cycles: int = 0
    raw_sessions: int = 0
    pyserial_sessions: int = 0
    lines: int = 0
    stale_bytes: int = 0
    stale_sessions: int = 0
    stale_lines: int = 0
    torn_lines: int = 0
    fds: list[int] = field(default_factory=list)
    rss_kb: list[int] = field(default_factory=list)
    #: Raw sessions that found stale bytes, by how long the port had been closed before.
    by_gap: dict[str, int] = field(default_factory=dict)

    def ok(self) -> bool:
        return self.stale_bytes == 0 and self.stale_lines == 0 and self.torn_lines == 0


def _board_clock(rig: Rig) -> float:
    """monotonic() - board_ms/1000, from the quickest of a few state round trips."""
    best = (1e9, 0.0)
    for _ in range(5):
        t0 = time.monotonic()
        t = rig.state()["t"]
        t1 = time.monotonic()
        if t1 - t0 < best[0]:
            best = (t1 - t0, (t0 + t1) / 2 - t / 1000.0)
    return best[1]


def _read_for(fd: int, seconds: float) -> bytes:
    chunks: list[bytes] = []
    end = time.monotonic() + seconds
    while True:
        rest = end - time.monotonic()
        if rest <= 0:
            break
        ready, _, _ = select.select([fd], [], [], rest)
        if ready:
            with contextlib.suppress(BlockingIOError):
                chunks.append(os.read(fd, 65536))
    return b"".join(chunks)


def run(cycles: int, seed: int, rig: Rig | None = None, gaps_ms: tuple[float, ...] = GAPS_MS) -> Report:
    rng = random.Random(seed)
    own = rig is None
    rig = rig or Rig(seed=seed)
    rep = Report()
    try:
        rig.wait_ready()
        offset = _board_clock(rig)
        prev_gap = 1000.0  # before the first cycle the port had been closed for long
        for i in range(cycles):
            if i == min(100, cycles // 10):
                rep.fds.append(rig.fds())
                rep.rss_kb.append(rig.rss_kb())
            stay = rng.choice((0.0, 0.005, 0.03, 0.12))
            read = rng.random() < 0.7
            send = rng.random() < 0.3
            gap = rng.choice(gaps_ms)
            if rng.random() < 0.5:
                rep.raw_sessions += 1
                opened_board_ms = (time.monotonic() - offset) * 1000.0
                fd, waiting = raw_open(rig.port)
                try:
                    if waiting:
                        rep.stale_bytes += waiting
                        rep.stale_sessions += 1
                        key = f"after_{prev_gap:g}ms"
                        rep.by_gap[key] = rep.by_gap.get(key, 0) + 1
                    if send:
                        os.write(fd, b"H\n")
                    data = _read_for(fd, stay) if read else (time.sleep(stay) or b"")
                finally:
                    os.close(fd)
                got, torn = whole_lines(data)
                rep.torn_lines += torn
                rep.lines += len(got)
                for line in got:
                    if line.startswith(b'{"t":'):
                        t = json.loads(line)["t"]
                        if t < opened_board_ms - 5.0:  # 5 ms: the clock offset's uncertainty
                            rep.stale_lines += 1
            else:
                rep.pyserial_sessions += 1
                with serial.Serial(rig.port, 115200, timeout=0.01) as port:
                    if send:
                        port.write(b"H\n")
                    data = b""
                    end = time.monotonic() + stay
                    while read and time.monotonic() < end:
                        data += port.read(4096)
                    if not read:
                        time.sleep(stay)
                got, torn = whole_lines(data)
                rep.torn_lines += torn
                rep.lines += len(got)
            rep.cycles += 1
            time.sleep(gap / 1000.0)
            prev_gap = gap
        rep.fds.append(rig.fds())
        rep.rss_kb.append(rig.rss_kb())
    finally:
        if own:
            rig.stop()
    return rep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    t0 = time.monotonic()
    rep = run(args.cycles, args.seed)
    print(json.dumps(rep.__dict__, indent=1))
    print(f"{rep.cycles} cycles in {time.monotonic() - t0:.1f} s: {'OK' if rep.ok() else 'FAIL'}")
    raise SystemExit(0 if rep.ok() else 1)


if __name__ == "__main__":
    main()
