"""A daemon under test and a raw client, shared by the stress scripts.

The raw client is what a C termios program does: ``os.open`` the port, no flush, read what
arrives. Whatever was in the port's queue at the moment of opening was written before this
client existed: that is what "stale" means here, measured with ``FIONREAD`` right after open.
"""

from __future__ import annotations

import array
import fcntl
import json
import os
import subprocess
import sys
import tempfile
import termios
import time
from pathlib import Path
from typing import Any

from esp32emu.control.client import ControlClient
from esp32emu.errors import ControlError


class Rig:
    """``esp32emu --pty`` in a temp dir, with its control socket.

    ``user``: run the daemon as this user (``setpriv``, the caller being root) with ``python``,
    an interpreter that user can run; the repository and this venv's packages are put on its
    ``PYTHONPATH``, and the temp dir is given to the user, who creates the socket there.
    """

    def __init__(self, *args: str, seed: int = 1, user: str | None = None, python: str = sys.executable) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix="esp32emu-stress-"))
        self.control = str(self.tmp / "c.sock")
        cmd = [python, "-m", "esp32emu", "--pty", "--control", self.control, "--seed", str(seed), *args]
        env = None
        if user is not None:
            import pwd

            entry = pwd.getpwnam(user)
            os.chown(self.tmp, entry.pw_uid, entry.pw_gid)
            cmd = ["setpriv", f"--reuid={entry.pw_uid}", f"--regid={entry.pw_gid}", "--clear-groups", *cmd]
            env = {**os.environ, "PYTHONPATH": os.pathsep.join(_import_roots())}
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
        assert self.proc.stdout is not None
        self.port = self.proc.stdout.readline().strip()
        assert self.port.startswith("/dev/pts/"), self.port

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        with ControlClient(self.control) as client:
            return client.request(cmd, **fields)

    def state(self) -> dict[str, Any]:
        state: dict[str, Any] = self.request("state")["state"]
        return state

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                if self.state()["cal"] == 1:
                    return
            except ControlError:
                pass  # a heavily loaded machine: the daemon is still starting
            if time.monotonic() > deadline:
                raise RuntimeError("the board never finished calibrating")
            time.sleep(0.05)

    def fds(self) -> int:
        return len(os.listdir(f"/proc/{self.proc.pid}/fd"))

    def rss_kb(self) -> int:
        with open(f"/proc/{self.proc.pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
        return 0

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        finally:
            if self.proc.stdout is not None:
                self.proc.stdout.close()


def _import_roots() -> list[str]:
    """Where esp32emu and its dependencies are imported from here (the repo, site-packages)."""
    import numpy
    import serial

    import esp32emu

    return [str(Path(m.__file__ or "").resolve().parents[1]) for m in (esp32emu, numpy, serial)]


def raw_open(port: str) -> tuple[int, int]:
    """Open like a C program (no flush); returns (fd, bytes already waiting at open)."""
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    buf = array.array("i", [0])
    fcntl.ioctl(fd, termios.FIONREAD, buf)
    return fd, buf[0]


def whole_lines(data: bytes) -> tuple[list[bytes], int]:
    """Split received bytes into whole lines; returns (lines, torn), ignoring a final partial.

    A torn line is a newline-terminated line that is not one JSON object or known text line:
    what a client sees when the port hands it half a line.
    """
    parts = data.split(b"\n")[:-1]
    torn = 0
    out: list[bytes] = []
    for raw in parts:
        line = raw.rstrip(b"\r")
        if not line:
            continue
        out.append(line)
        if line.startswith(b"{"):
            try:
                json.loads(line)
            except ValueError:
                torn += 1
        else:
            torn += 1  # the default profile prints only JSON after its boot banner
    return out, torn
