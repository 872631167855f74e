"""Real serial clients for the end-to-end tests: a C termios program, socat, tmux-driven terminals.

The tests fail, never skip, when a tool is missing: ``.ci/run`` installs socat, picocom,
screen, minicom and a C compiler.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TypeVar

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
    lines = (raw.rstrip(b"\r") for raw in data.split(b"\n")[:-1])  # the last may be cut by the close
    return _json_objects(line for line in lines if line)


def screen_json(screen: str) -> tuple[list[dict[str, Any]], list[str]]:
    """The board's lines as a terminal shows them: (JSON objects, pieces that are not JSON).

    A terminal in raw mode moves down on ``\\n`` without returning (a staircase) and wraps long
    lines, so one board line spans rows at any column. The board's lines hold no spaces and
    each is one ``{...}`` object: the rows' text, stripped and joined, is the lines back to back
    (``}{`` between two), and a torn line shows as a piece that does not parse. The screen must
    hold the terminal's whole output (a fresh terminal, rows to spare): the first piece counts
    (a stale or torn line is most likely there); the last may be the line in progress and is
    left out.
    """
    text = "".join(row.strip() for row in screen.splitlines())
    pieces = text.split("}{")
    return _json_objects((piece if i == 0 else "{" + piece) + "}" for i, piece in enumerate(pieces[:-1]))


def port_holders(path: str, *, exclude: tuple[int, ...] = ()) -> list[int]:
    """Pids of the processes that have the tty ``path`` open (a terminal program, screen's server)."""
    target = os.path.realpath(path)
    pids: list[int] = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) in exclude:
            continue
        try:
            fds = os.listdir(f"/proc/{entry}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(f"/proc/{entry}/fd/{fd}") == target:
                    pids.append(int(entry))
                    break
            except OSError:
                continue
    return pids


_Text = TypeVar("_Text", str, bytes)


def _json_objects(lines: Iterable[_Text]) -> tuple[list[dict[str, Any]], list[_Text]]:
    """Split lines into the JSON objects they hold and the ones that are not a JSON object."""
    good: list[dict[str, Any]] = []
    bad: list[_Text] = []
    for line in lines:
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
