"""A TUI in a real terminal: a private tmux server per test, driven with send-keys/capture-pane.

The tests fail, never skip, when tmux is missing: ``.ci/run`` installs it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
import uuid

import pytest

__all__ = ["Tmux", "tmux_binary"]


def tmux_binary() -> str:
    path = shutil.which("tmux") or ("/usr/bin/tmux" if os.path.exists("/usr/bin/tmux") else None)
    if path is None:
        pytest.fail("tmux is required for the TUI tests (apt-get install -y tmux; .ci/run does this)")
    return path


class Tmux:
    """One detached tmux session on a private server (``tmux -L``), killed by :meth:`kill`."""

    def __init__(self, command: str, *, width: int = 80, height: int = 24) -> None:
        command = f"{command}; echo EXIT=$?; sleep 120"  # the pane stays to be read
        self.bin = tmux_binary()
        self.server = f"esp32emu-{uuid.uuid4().hex[:8]}"
        env = {k: v for k, v in os.environ.items() if k not in ("TMUX", "COLUMNS", "LINES")}
        env["TERM"] = "xterm-256color"
        self._env = env
        # remain-on-exit: the pane (and its exit status) stays after the program ends.
        self.run(
            "new-session", "-d", "-x", str(width), "-y", str(height), "-s", "t", command,
            ";", "set-option", "-t", "t", "remain-on-exit", "on",
        )  # fmt: skip

    def run(self, *args: str) -> str:
        r = subprocess.run(
            [self.bin, "-L", self.server, *args], capture_output=True, text=True, env=self._env, timeout=20
        )
        if r.returncode != 0:
            raise AssertionError(f"tmux {' '.join(args)} failed: {r.stderr.strip()}")
        return r.stdout

    def send(self, *keys: str) -> None:
        """Keys as tmux names them (``q``, ``Up``, ``Space``); one at a time, in order."""
        for key in keys:
            self.run("send-keys", "-t", "t", key)

    def capture(self) -> str:
        return self.run("capture-pane", "-p", "-t", "t")

    def history(self) -> str:
        """Everything the pane shows and has scrolled away (a full-screen program keeps no history)."""
        return self.run("capture-pane", "-p", "-t", "t", "-S", "-", "-E", "-")

    def capture_escapes(self) -> str:
        """The screen with colour escapes (to see what is highlighted)."""
        return self.run("capture-pane", "-p", "-e", "-t", "t")

    def wait_for(self, pattern: str, timeout: float = 10.0) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        screen = ""
        while time.monotonic() < deadline:
            screen = self.capture()
            m = re.search(pattern, screen)
            if m:
                return m
            time.sleep(0.1)
        raise AssertionError(f"{pattern!r} not on screen after {timeout}s:\n{screen}")

    def pane_pid(self) -> int:
        return int(self.run("display-message", "-p", "-t", "t", "#{pane_pid}").strip())

    def wait_exit(self, timeout: float = 10.0) -> int:
        """The program's exit status, printed by the ``; echo EXIT=$?`` every command ends with."""
        return int(self.wait_for(r"EXIT=(\d+)", timeout).group(1))

    def find_process(self, *argv_tail: str) -> int:
        """Pid of the descendant of the pane whose argv ends with ``argv_tail`` prefix words."""
        todo = [self.pane_pid()]
        while todo:
            pid = todo.pop()
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    argv = [a.decode() for a in f.read().split(b"\0") if a]
                with open(f"/proc/{pid}/task/{pid}/children") as f:
                    todo += [int(c) for c in f.read().split()]
            except OSError:
                continue
            if len(argv) > len(argv_tail) and argv[1 : 1 + len(argv_tail)] == list(argv_tail):
                return pid
        raise AssertionError(f"no process {argv_tail} under the pane")

    def resize(self, width: int, height: int) -> None:
        self.run("resize-window", "-t", "t", "-x", str(width), "-y", str(height))

    def kill(self) -> None:
        subprocess.run([self.bin, "-L", self.server, "kill-server"], capture_output=True, env=self._env, timeout=20)
