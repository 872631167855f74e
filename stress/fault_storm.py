"""Fault storm: a fault set or cleared every tick for an hour; the daemon's memory must stay flat.

    python -m stress.fault_storm --virtual --minutes 60      # in-process, virtual clock: traced KiB
    python -m stress.fault_storm --minutes 15                # a real daemon: RSS every minute

Every tick (100 ms by default) the storm toggles one fault of the catalogue (set when it is
clear, cleared when it is set; ``hangup`` and ``brownout`` are momentary and short), now and
then brings the RC link up or down, and the Jetson side sends ``H`` and ``A`` so the board
keeps arming, disarming and reporting. Seeded: the same seed gives the same storm.

``--virtual`` runs the board as the daemon does (no kept outputs, a serial client attached, the
control server listening to every emission) on a virtual clock, with the requests going through
the control server's own dispatch, and prints per minute the memory Python holds (tracemalloc,
after a collection) and the size of the control server's event history. An hour of board time
takes minutes. Without it, a real ``esp32emu --pty`` daemon is driven over its control socket
(the requests ``esp32emu ctl`` sends) while a termios client reads the pty, and its RSS is
printed every minute. The figures show whether anything grows with the number of faults: the
line's ``slope`` is the growth per minute over the second half of the run.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import random
import select
import threading
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import esp32emu
from esp32emu.faults import FAULTS

#: Parameters that keep each fault short or mild enough to toggle ten times a second.
STORM_PARAMS: dict[str, dict[str, Any]] = {
    "hangup": {"ms": 200},
    "brownout": {"ms": 50},
    "serial_latency": {"direction": "both", "ms": 20},
    "serial_drop": {"direction": "rx", "rate": 0.2},
    "serial_corrupt": {"direction": "both", "rate": 0.01},
}
#: Bytes the Jetson side sends every tick: heartbeat and arm, so the board arms and disarms.
JETSON_TICK = b"H\nA\n"


class Storm:
    """The storm's requests, tick by tick, from one seeded generator."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(f"fault-storm:{seed}")
        self.names = sorted(FAULTS)
        self.active: set[str] = set()
        self.requests = 0

    def tick(self) -> list[dict[str, Any]]:
        """The control requests of one tick."""
        name = self.rng.choice(self.names)
        if name in self.active:
            self.active.discard(name)
            reqs: list[dict[str, Any]] = [{"cmd": "clear", "name": name}]
        else:
            if not FAULTS[name].momentary:
                self.active.add(name)
            reqs = [{"cmd": "fault", "name": name, "params": dict(STORM_PARAMS.get(name, {}))}]
        if self.rng.random() < 0.05:
            reqs.append({"cmd": "rc", "up": self.rng.random() < 0.5})
        self.requests += len(reqs)
        return reqs


@dataclass
class Sample:
    """One minute of the storm: memory and the control server's history."""

    minute: float
    memory_kib: float  # traced (virtual) or RSS (daemon)
    #: Virtual only: the part of ``memory_kib`` allocated by esp32emu's own code (not the
    #: interpreter's, not another thread's, such as a test runner's).
    esp32emu_kib: float = 0.0
    history_lines: int = 0
    history_bytes: int = 0
    history_total: int = 0


@dataclass
class StormResult:
    samples: list[Sample] = field(default_factory=list)
    requests: int = 0

    def slope_kib_per_minute(self) -> float:
        """Growth per minute between the middle sample and the last one."""
        if len(self.samples) < 2:
            return 0.0
        a, b = self.samples[len(self.samples) // 2], self.samples[-1]
        return (b.memory_kib - a.memory_kib) / max(b.minute - a.minute, 1e-9)


#: Where esp32emu's own code lives, for telling its allocations from anyone else's.
_ESP32EMU_FILES = os.path.join(os.path.dirname(os.path.abspath(esp32emu.__file__)), "*")


class _NoLoop:
    """The control server's loop with nothing behind it: no sockets in the virtual storm."""

    def add_reader(self, fd: int, cb: Any, **kw: Any) -> None: ...
    def remove_reader(self, fd: int) -> None: ...
    def add_writer(self, fd: int, cb: Any) -> None: ...
    def remove_writer(self, fd: int) -> None: ...
    def call_later(self, delay: float, cb: Callable[[], None]) -> None: ...


def run_virtual(
    minutes: float,
    *,
    seed: int = 1,
    tick_ms: float = 100.0,
    trace_from: float = 0.0,
    sample_s: float = 60.0,
    on_sample: Callable[[Sample], None] | None = None,
) -> StormResult:
    """The storm on a virtual clock against the daemon's board and control server, in this process.

    A sample is taken every ``sample_s`` of board time. Memory is traced from board minute
    ``trace_from`` on (``memory_kib`` is what was allocated since then and is still held), so a
    caller can skip the warm-up at full speed.
    """
    from esp32emu import Emulator, VirtualClock, load_profile
    from esp32emu.control.protocol import handle_request
    from esp32emu.control.server import ControlServer

    emu = Emulator(load_profile("esp32s3-balance"), clock=VirtualClock(), seed=seed)
    emu.keep_outputs = False  # as the daemon runs it
    server = ControlServer(emu, _NoLoop(), "/nonexistent")  # type: ignore[arg-type]
    emu.add_listener(server._on_emission)  # what start() does, without binding a socket
    emu.serial.attach(lambda data: None, probe=lambda: emu.profile.serial.baud)
    storm = Storm(seed)
    result = StormResult()
    ticks_per_sample = round(sample_s * 1000 / tick_ms)
    handle_request(emu, {"cmd": "ping"})  # the request vocabulary is imported now, not traced
    tracing = False
    try:
        for period in range(round(minutes * 60 / sample_s)):
            if not tracing and period * sample_s >= trace_from * 60:
                gc.collect()
                tracemalloc.start()
                tracing = True
            for _ in range(ticks_per_sample):
                for req in storm.tick():
                    handle_request(emu, req)
                emu.feed(JETSON_TICK)
                emu.run_for(tick_ms / 1000)
            if tracing:
                gc.collect()
                ours = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(True, _ESP32EMU_FILES)])
                sample = Sample(
                    (period + 1) * sample_s / 60,
                    tracemalloc.get_traced_memory()[0] / 1024,
                    sum(stat.size for stat in ours.statistics("filename")) / 1024,
                    len(server.history),
                    server.history_bytes,
                    server.history_total,
                )
                result.samples.append(sample)
                if on_sample is not None:
                    on_sample(sample)
    finally:
        if tracing:
            tracemalloc.stop()
    result.requests = storm.requests
    return result


def run_daemon(minutes: float, *, seed: int = 1, tick_ms: float = 100.0) -> StormResult:
    """The storm against a real daemon over its control socket; RSS sampled every minute."""
    from esp32emu.control.client import ControlClient
    from stress._common import StressDaemon
    from stress.pty_fuzz import _open_raw

    d = StressDaemon(seed=seed)
    storm = Storm(seed)
    result = StormResult()
    stop = threading.Event()
    fd = _open_raw(d.port)

    def jetson() -> None:  # a termios client: reads everything, heartbeat and arm every tick
        nxt = 0.0
        while not stop.is_set():
            now = time.monotonic()
            if now >= nxt:
                with contextlib.suppress(OSError):
                    os.write(fd, JETSON_TICK)
                nxt = now + tick_ms / 1000
            if select.select([fd], [], [], 0.02)[0]:
                with contextlib.suppress(OSError):
                    os.read(fd, 1 << 16)

    reader = threading.Thread(target=jetson, daemon=True)
    reader.start()
    client = ControlClient(d.control, timeout=60)
    t0 = time.monotonic()
    next_sample = t0
    try:
        while (now := time.monotonic()) < t0 + minutes * 60 + 1:
            if now >= next_sample:
                rss, _fds = d.stats()
                sample = Sample(round((now - t0) / 60, 2), rss * 1024)
                result.samples.append(sample)
                print(f"minute {sample.minute:5.2f}: RSS {rss:.1f} MB", flush=True)
                next_sample += 60
            for req in storm.tick():
                with contextlib.suppress(Exception):  # a refused request is fine; a dead daemon shows below
                    client.request(req["cmd"], **{k: v for k, v in req.items() if k != "cmd"})
            time.sleep(max(0.0, tick_ms / 1000 - (time.monotonic() - now)))
        figures = client.request("state")["state"].get("control", {})
        print(f"control socket figures at the end: {figures}", flush=True)
    finally:
        stop.set()
        reader.join(timeout=5)
        client.close()
        os.close(fd)
        rc, _took, err = d.stop()
        if rc != 0:
            print(f"daemon exit {rc}:\n{err}", flush=True)
    result.requests = storm.requests
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--tick-ms", type=float, default=100.0, help="one fault toggled every this many ms")
    p.add_argument("--virtual", action="store_true", help="in-process on a virtual clock (tracemalloc)")
    args = p.parse_args(argv)
    if args.virtual:

        def show(s: Sample) -> None:
            print(
                f"board minute {s.minute:4.1f}: traced {s.memory_kib:8.1f} KiB ({s.esp32emu_kib:.1f} by esp32emu), "
                f"history {s.history_lines} lines "
                f"({s.history_bytes} B) of {s.history_total} kept so far",
                flush=True,
            )

        res = run_virtual(args.minutes, seed=args.seed, tick_ms=args.tick_ms, on_sample=show)
        unit = "KiB traced"
    else:
        res = run_daemon(args.minutes, seed=args.seed, tick_ms=args.tick_ms)
        unit = "KiB RSS"
    print(f"{res.requests} requests; slope over the second half: {res.slope_kib_per_minute():+.1f} {unit} per minute")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
