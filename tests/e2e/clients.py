"""Real serial clients for the end-to-end tests: a C termios program, socat, tmux-driven terminals.

The tests fail, never skip, when a tool is missing: ``.ci/run`` installs socat, picocom,
screen and a C compiler.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

C_SOURCE = Path(__file__).resolve().parent.parent / "clients" / "termios_client.c"


def need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} is required for the serial-client tests (.ci/run installs it with apt-get)")
    return path


def build_termios_client(out_dir: Path) -> str:
    """Compile tests/clients/termios_client.c with the system's cc; returns the binary."""
    cc = shutil.which("cc") or need("gcc")
    binary = out_dir / "termios_client"
    subprocess.run([cc, "-O1", "-Wall", "-o", str(binary), str(C_SOURCE)], check=True, timeout=120)
    return str(binary)


def run_c(binary: str, port: str, baud: int, *steps: str, timeout: float = 60) -> bytes:
    r = subprocess.run([binary, port, str(baud), *steps], capture_output=True, timeout=timeout)
    assert r.returncode == 0, r.stderr.decode(errors="replace")
    return r.stdout


def json_lines(data: bytes) -> tuple[list[dict[str, Any]], list[bytes]]:
    """Whole lines received: (the JSON objects, the lines that are not valid JSON)."""
    good: list[dict[str, Any]] = []
    bad: list[bytes] = []
    for raw in data.split(b"\n")[:-1]:  # the last piece may be cut by the client closing
        line = raw.rstrip(b"\r")
        if not line:
            continue
        try:
            obj = json.loads(line)
        except ValueError:
            bad.append(line)
            continue
        if isinstance(obj, dict):
            good.append(obj)
        else:
            bad.append(line)
    return good, bad


def read_stderr(proc: subprocess.Popen[str]) -> str:
    """What the daemon has printed on stderr so far (non-blocking)."""
    assert proc.stderr is not None
    fd = proc.stderr.fileno()
    os.set_blocking(fd, False)
    chunks = []
    while True:
        try:
            data = os.read(fd, 65536)
        except BlockingIOError:
            break
        if not data:
            break
        chunks.append(data)
    return b"".join(chunks).decode(errors="replace")
