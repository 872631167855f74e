"""What every stress script shares: a daemon subprocess, its RSS and fds, a stream oracle, a table."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from typing import Any


def proc_stats(pid: int) -> tuple[float, int]:
    """(RSS in MB, open fds) of a process."""
    rss_kb = 0
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                rss_kb = int(line.split()[1])
    return rss_kb / 1024.0, len(os.listdir(f"/proc/{pid}/fd"))


class StressDaemon:
    """``esp32emu --pty`` in a private temp dir; ``extra`` flags add transports."""

    def __init__(self, *extra: str, seed: int = 1) -> None:
        self.tmp = tempfile.mkdtemp(prefix="esp32emu-stress-")
        self.control = os.path.join(self.tmp, "c.sock")
        self.link = os.path.join(self.tmp, "esp32")
        cmd = [sys.executable, "-m", "esp32emu", "--pty", "--foreground", "--control", self.control,
               "--link", self.link, "--seed", str(seed), *extra]  # fmt: skip
        self.stderr_path = os.path.join(self.tmp, "stderr.txt")
        self._stderr = open(self.stderr_path, "w")  # noqa: SIM115 (open as long as the daemon)
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._stderr, text=True)
        assert self.proc.stdout is not None
        self.endpoints = [self.proc.stdout.readline().strip()]
        if not self.endpoints[0]:
            with open(self.stderr_path) as fh:
                raise RuntimeError(f"daemon did not start: {fh.read()}")
        for flag in extra:
            if flag in ("--tcp", "--rfc2217"):
                self.endpoints.append(self.proc.stdout.readline().strip())
        self.port = self.endpoints[0]
        wait_until(lambda: self.request("ping").get("pong") is True, 60)

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(30)
            s.connect(self.control)
            s.sendall(json.dumps({"cmd": cmd, **fields}).encode() + b"\n")
            buf = b""
            while not buf.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                buf += chunk
        reply: dict[str, Any] = json.loads(buf)
        return reply

    def ping_s(self) -> float:
        t0 = time.monotonic()
        self.request("ping")
        return time.monotonic() - t0

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stats(self) -> tuple[float, int]:
        return proc_stats(self.proc.pid)

    def stop(self) -> tuple[int | None, float, str]:
        """SIGTERM; returns (exit code or None if it had to be killed, seconds to exit, stderr)."""
        t0 = time.monotonic()
        rc: int | None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            rc = None
        took = time.monotonic() - t0
        self._stderr.close()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        with open(self.stderr_path) as fh:
            err = fh.read()
        leftovers = [p for p in (self.control, self.link) if os.path.lexists(p)]
        shutil.rmtree(self.tmp, ignore_errors=True)
        if leftovers:
            err += f"\nleft behind: {leftovers}"
        return rc, took, err


def wait_until(pred: Any, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            if pred():
                return
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise TimeoutError("condition not met")
        time.sleep(0.05)


@dataclass
class StreamOracle:
    """Subscribes to events and motor frames: counts arming and non-zero motor output."""

    control: str
    streams: tuple[str, ...] = ("event", "motor")
    events: dict[str, int] = field(default_factory=dict)
    nonzero_motor: int = 0
    motor_frames: int = 0
    dropped: int = 0

    def __post_init__(self) -> None:
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.connect(self.control)
        self._sock.sendall(json.dumps({"cmd": "subscribe", "streams": list(self.streams)}).encode() + b"\n")
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        buf = b""
        self._sock.settimeout(0.2)
        while not self._stop:
            try:
                chunk = self._sock.recv(1 << 20)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                msg = json.loads(line)
                self.dropped = max(self.dropped, int(msg.get("dropped", 0)))
                if msg.get("type") == "event":
                    ev = str(msg["data"].get("ev"))
                    self.events[ev] = self.events.get(ev, 0) + 1
                elif msg.get("type") == "motor":
                    self.motor_frames += 1
                    if msg.get("l") or msg.get("r"):
                        self.nonzero_motor += 1

    @property
    def spurious_arms(self) -> int:
        return self.events.get("arming", 0) + self.events.get("armed", 0)

    def close(self) -> None:
        time.sleep(0.3)
        self._stop = True
        self._thread.join(timeout=2)
        self._sock.close()


def print_table(title: str, rows: dict[str, Any]) -> None:
    rows = {k: v for k, v in rows.items() if not k.startswith("_")}  # "_" keys are for tests
    width = max(len(k) for k in rows)
    print(f"\n== {title}")
    for key, value in rows.items():
        print(f"  {key:<{width}}  {value}")
    sys.stdout.flush()
