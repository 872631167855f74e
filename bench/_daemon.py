"""Shared bench helper: start a daemon subprocess and find its port."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from _installed import esp32emu_command


def process_cpu_seconds(pid: int, *, thread: int | None = None) -> float:
    """User + system CPU time of a process so far, from /proc (the daemons' CPU figure); of one
    of its threads alone with ``thread`` (a thread id; the main thread's is the pid)."""
    with open(f"/proc/{pid}/stat" if thread is None else f"/proc/{pid}/task/{thread}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class BenchDaemon:
    def __init__(self, *args: str, env: dict[str, str] | None = None) -> None:
        self.tmp = tempfile.mkdtemp(prefix="esp32emu-bench-")
        self.control = os.path.join(self.tmp, "c.sock")
        t0 = time.perf_counter()
        self.proc = subprocess.Popen(
            [*esp32emu_command(), "--pty", "--control", self.control, *args],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
        )  # fmt: skip
        assert self.proc.stdout is not None
        self.port = self.proc.stdout.readline().strip()
        self.startup_s = time.perf_counter() - t0

    def cpu_seconds(self) -> float:
        return process_cpu_seconds(self.proc.pid)

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=10)


def percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]
