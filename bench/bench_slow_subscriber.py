"""Bench: does a control client that never reads cost the board its output period?

Starts the real daemon, then for ``--seconds`` (default 10) keeps ``--stalled`` control clients
subscribed to every stream that never read a byte (their receive buffers shrunk, so the
server's queues fill quickly), optionally with a ``--flood`` client hammering requests that
generate stream traffic, and meanwhile measures arrival times of

* motor frames and telemetry on a second, well-behaved control subscriber, and
* telemetry lines on the pty (what the Jetson sees),

each by a dedicated blocking reader thread. The period error of each arrival is
``|interval - 20 ms|``; the report gives p50/p99/max, the daemon's CPU share and whether the
stalled clients were dropping (``dropped`` on their stream once they read again).

The subscriber-side numbers measure the daemon. The pty-side numbers add the kernel's tty
hop: pty output reaches the slave through a kworker (``flush_to_ldisc``), so on a loaded
machine they carry scheduling latency that is not the daemon's.

Usage: ``python bench/bench_slow_subscriber.py [--seconds 10] [--stalled 3] [--flood] [--rt]``
(``--rt``: SCHED_FIFO where permitted, so other load on the machine does not decide the numbers).
Floor measured in the same run: the same pty reader on a bare pty board (``_floor.py``) printing
50 Hz telemetry-length lines; ``pty_ratio_to_floor`` divides the pty-side percentiles by it.
These wall-clock figures are this bench's alone: ``tests/e2e/test_control_slow_subscriber.py``
checks what does not depend on the machine (every line and frame, one board period apart).
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Result", "main", "measure", "percentile"]

PERIOD_S = 0.020


def percentile(values: list[float], q: float) -> float:
    """The ``q`` quantile (0..1) by nearest rank; 0.0 for no values."""
    if not values:
        return 0.0
    ordered = sorted(values)
    k = min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))
    return ordered[k]


@dataclass
class Result:
    """What one run measured (errors in milliseconds)."""

    seconds: float
    telemetry_n: int = 0
    motor_n: int = 0
    pty_n: int = 0
    telemetry_err_ms: list[float] = field(default_factory=list)
    motor_err_ms: list[float] = field(default_factory=list)
    pty_err_ms: list[float] = field(default_factory=list)
    daemon_cpu: float = 0.0
    stalled_dropped: list[int] = field(default_factory=list)
    flood_requests: int = 0

    def summary(self) -> dict[str, Any]:
        def stats(xs: list[float]) -> dict[str, float]:
            return {
                "p50": round(percentile(xs, 0.5), 3),
                "p99": round(percentile(xs, 0.99), 3),
                "max": round(max(xs, default=0.0), 3),
            }

        return {
            "seconds": self.seconds,
            "telemetry_msgs": self.telemetry_n,
            "motor_frames": self.motor_n,
            "pty_lines": self.pty_n,
            "telemetry_period_err_ms": stats(self.telemetry_err_ms),
            "motor_period_err_ms": stats(self.motor_err_ms),
            "pty_telemetry_period_err_ms": stats(self.pty_err_ms),
            "daemon_cpu_percent": round(100 * self.daemon_cpu, 1),
            "stalled_dropped": self.stalled_dropped,
            "flood_requests": self.flood_requests,
        }


def _errors(times: list[float]) -> list[float]:
    return [abs((b - a) - PERIOD_S) * 1000 for a, b in itertools.pairwise(times)]


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pty_reader(port: str, stop: threading.Event, out: list[float]) -> None:
    """Timestamp every telemetry line on the pty (a raw fd: no pyserial overhead)."""
    import termios
    import tty

    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        attrs[4] = attrs[5] = termios.B115200
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        buf = b""
        while not stop.is_set():
            import select

            r, _, _ = select.select([fd], [], [], 0.2)
            if not r:
                continue
            chunk = os.read(fd, 4096)
            now = time.monotonic()
            buf += chunk
            while b"\n" in buf:
                line, _, buf = buf.partition(b"\n")
                if line.startswith(b'{"t":'):
                    out.append(now)
    finally:
        os.close(fd)


def _connect(control: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(control)
    return s


def _subscribe(s: socket.socket, streams: list[str] | None) -> None:
    req: dict[str, Any] = {"cmd": "subscribe"}
    if streams is not None:
        req["streams"] = streams
    s.sendall(json.dumps(req).encode() + b"\n")


def _stream_reader(control: str, stop: threading.Event, motor: list[float], tel: list[float]) -> None:
    s = _connect(control)
    s.settimeout(0.2)
    _subscribe(s, ["motor", "telemetry"])
    buf = b""
    try:
        while not stop.is_set():
            try:
                chunk = s.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                return
            now = time.monotonic()
            buf += chunk
            while b"\n" in buf:
                line, _, buf = buf.partition(b"\n")
                if line.startswith(b'{"type":"motor"'):
                    motor.append(now)
                elif line.startswith(b'{"type":"telemetry"'):
                    tel.append(now)
    finally:
        s.close()


def _flooder(control: str, stop: threading.Event, counter: list[int]) -> None:
    """Requests that make stream traffic (a ``send`` makes serial-in, err and serial-out)."""
    s = _connect(control)
    f = s.makefile("rb")
    try:
        while not stop.is_set():
            s.sendall(b'{"cmd":"send","line":"X"}\n' * 20)
            for _ in range(20):
                f.readline()
            counter[0] += 20
            time.sleep(0.002)
    finally:
        f.close()
        s.close()


def _drain_dropped(s: socket.socket) -> int:
    """Read what a stalled client has queued; the highest ``dropped`` count seen."""
    s.settimeout(0.5)
    buf = b""
    best = 0
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            chunk = s.recv(1 << 20)
        except TimeoutError:
            break
        if not chunk:
            break
        buf += chunk
        *lines, buf = buf.split(b"\n")
        for line in lines[-50:]:
            if b'"dropped"' in line:
                best = max(best, int(json.loads(line).get("dropped", 0)))
    return best


def _raise_priority(pid: int) -> str:
    """SCHED_FIFO if allowed, else nice -10, else nothing; returns what was applied."""
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(10))
        return "fifo"
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, pid, -10)
        return "nice"
    except OSError:
        return "none"


@contextlib.contextmanager
def boosted(pid: int) -> Iterator[str]:
    """Best effort real-time priority for the daemon's loop and this thread (the readers it
    starts inherit it); this thread is put back afterwards."""
    policy, nice = os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)
    how = _raise_priority(pid)
    _raise_priority(0)
    try:
        yield how
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, os.sched_param(0))
            os.setpriority(os.PRIO_PROCESS, 0, nice)


def measure(
    control: str, port: str, pid: int, *, seconds: float = 10.0, stalled: int = 1, flood: bool = False
) -> Result:
    """Measure output periods against a running daemon while ``stalled`` clients never read."""
    res = Result(seconds=seconds)
    stop = threading.Event()
    tel: list[float] = []
    mot: list[float] = []
    pty: list[float] = []
    readers = [
        threading.Thread(target=_pty_reader, args=(port, stop, pty), daemon=True),
        threading.Thread(target=_stream_reader, args=(control, stop, mot, tel), daemon=True),
    ]
    # Readers of this process share the GIL: hand it over quickly so one reader's wake-up is
    # not delayed by the other's (the default 5 ms would be the measurement's own jitter).
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(0.0002)
    for t in readers:
        t.start()
    time.sleep(1.0)  # readers settle; the first intervals are not measured
    sleepers = []
    for _ in range(stalled):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect(control)
        _subscribe(s, None)
        sleepers.append(s)
    counter = [0]
    flooder = None
    if flood:
        flooder = threading.Thread(target=_flooder, args=(control, stop, counter), daemon=True)
        flooder.start()
    t_start, n_tel, n_mot, n_pty = time.monotonic(), len(tel), len(mot), len(pty)
    cpu0 = _cpu_seconds(pid)
    time.sleep(seconds)
    cpu1 = _cpu_seconds(pid)
    t_end = time.monotonic()
    window_tel, window_mot, window_pty = tel[n_tel:], mot[n_mot:], pty[n_pty:]
    stop.set()
    for t in readers:
        t.join(3)
    sys.setswitchinterval(old_switch)
    if flooder is not None:
        flooder.join(3)
    res.daemon_cpu = (cpu1 - cpu0) / (t_end - t_start)
    res.telemetry_n, res.motor_n, res.pty_n = len(window_tel), len(window_mot), len(window_pty)
    res.telemetry_err_ms = _errors(window_tel)
    res.motor_err_ms = _errors(window_mot)
    res.pty_err_ms = _errors(window_pty)
    res.flood_requests = counter[0]
    res.stalled_dropped = [_drain_dropped(s) for s in sleepers]
    for s in sleepers:
        s.close()
    return res


#: Absolute targets on a quiet machine (reported here, asserted by no test).
TARGETS_MS = {"p99": 2.0, "max": 50.0}


def _verdict(summary: dict[str, Any]) -> dict[str, str]:
    """``{"telemetry_period_err_ms.p99": "0.8 <= 2.0 ok", ...}`` for the subscriber-side streams."""
    out: dict[str, str] = {}
    for stream in ("telemetry_period_err_ms", "motor_period_err_ms"):
        for stat, limit in TARGETS_MS.items():
            got = summary[stream][stat]
            verdict = f"<= {limit} ok" if got <= limit else f"> {limit} MISSED"
            out[f"{stream}.{stat}"] = f"{got} {verdict}"
    return out


def floor_pty_errors(seconds: float) -> list[float]:
    """Pty-side period errors of a bare pty board, read by the same reader."""
    sys.path.insert(0, os.path.dirname(__file__))
    from _floor import FloorBoard

    board = FloorBoard()
    stop = threading.Event()
    times: list[float] = []
    reader = threading.Thread(target=_pty_reader, args=(board.port, stop, times), daemon=True)
    try:
        reader.start()
        time.sleep(1.0)
        n = len(times)
        time.sleep(seconds)
        window = times[n:]
    finally:
        stop.set()
        reader.join(3)
        board.stop()
    return _errors(window)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--stalled", type=int, default=1)
    p.add_argument("--flood", action="store_true", help="also hammer the daemon with requests")
    p.add_argument("--rt", action="store_true", help="SCHED_FIFO (else nice -10) for daemon and readers")
    args = p.parse_args(argv)
    sys.path.insert(0, os.path.dirname(__file__))
    from _installed import banner, esp32emu_command

    banner()
    tag = uuid.uuid4().hex[:8]
    control = f"/tmp/esp32emu-bench-{tag}.sock"
    proc = subprocess.Popen(
        [*esp32emu_command(), "--pty", "--control", control, "--seed", "1"], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        port = proc.stdout.readline().strip()
        while not os.path.exists(control):
            time.sleep(0.01)
        with boosted(proc.pid) if args.rt else contextlib.nullcontext("none") as how:
            res = measure(control, port, proc.pid, seconds=args.seconds, stalled=args.stalled, flood=args.flood)
        floor = floor_pty_errors(args.seconds)
        summary = res.summary()
        fl = {"p50": percentile(floor, 0.5), "p99": percentile(floor, 0.99), "max": max(floor, default=0.0)}
        summary["floor_pty_period_err_ms"] = {k: round(v, 3) for k, v in fl.items()}
        summary["pty_ratio_to_floor"] = {
            k: round(summary["pty_telemetry_period_err_ms"][k] / fl[k], 2) if fl[k] else None for k in fl
        }
        print(json.dumps({"priority": how, **summary, "targets": _verdict(summary)}, indent=2))
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
