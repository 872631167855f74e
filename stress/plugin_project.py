"""By hand: a throwaway client project of 24 tests using the pytest fixture as the README shows.

    .venv/bin/python -m stress.plugin_project --runs 10 --workers 8 [--hogs 2]

It writes the project into a temp directory (a ``test_board.py`` and nothing else: the plugin
registers itself), runs ``pytest -n WORKERS`` on it RUNS times in a row, optionally with HOGS
busy processes (``while True: pass``) beside it, and prints one line per run (passed, failed,
wall time) and a summary. Exit status 0 when every run was green. This is what a user's CI
does with esp32emu as its backend; the figures show whether it flakes on a loaded machine.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass

#: The README's own example, then variations a client suite would have; 24 tests in all.
PROJECT = """
import pytest


def test_arms_and_drives(esp32emu):  # the README's example, verbatim
    with esp32emu.serial() as ser:
        esp32emu.wait_for("ready", timeout=10)
        ser.write(b"H\\nA\\n")
        esp32emu.wait_for("armed", src="jetson", timeout=3)
        esp32emu.rc(up=True, ch5=988)
        esp32emu.fault("serial_drop", direction="rx", rate=1.0)
        esp32emu.clear("serial_drop")
        esp32emu.push(2.0)
        assert esp32emu.state()["st"] == "ARMED"


def test_old_firmware(esp32emu_factory):
    board = esp32emu_factory(profile="legacy-rc-only", seed=3)
    board.send("A")
    assert board.wait_for("arm_refused", timeout=5)["why"] == "rc_required"


@pytest.mark.parametrize("round_", range(8))
def test_ready_is_never_missed(esp32emu, round_):
    assert esp32emu.wait_for("ready", timeout=10)["ev"] == "ready"


@pytest.mark.parametrize("round_", range(6))
def test_estop_cuts_and_clears(esp32emu, round_):
    with esp32emu.serial() as ser:
        esp32emu.wait_for("ready", timeout=10)
        ser.write(b"H\\nA\\n")
        esp32emu.wait_for("armed", timeout=3)
        ser.write(b"E\\n")
        assert esp32emu.wait_for("disarmed", timeout=3)["why"] == "estop"
        ser.write(b"Z\\n")
        esp32emu.wait_for("estop_cleared", timeout=3)


@pytest.mark.parametrize("round_", range(4))
def test_heartbeat_loss_is_reported(esp32emu, round_):
    with esp32emu.serial() as ser:
        esp32emu.wait_for("ready", timeout=10)
        ser.write(b"H\\n")
        esp32emu.wait_for("jetson", link="active", timeout=3)
        esp32emu.wait_for("jetson", link="lost", timeout=3)


@pytest.mark.parametrize("round_", range(4))
def test_rc_kill_cuts(esp32emu, round_):
    with esp32emu.serial() as ser:
        esp32emu.wait_for("ready", timeout=10)
        esp32emu.rc(up=True, ch5=988)
        ser.write(b"H\\nA\\n")
        esp32emu.wait_for("armed", timeout=3)
        esp32emu.rc(up=True, ch5=2012)  # ON while armed: a rising edge, already armed
        seen = len(esp32emu.telemetry)
        esp32emu.wait_for(lambda board: len(board.telemetry) >= seen + 10, timeout=3)  # 200 ms
        esp32emu.rc(up=True, ch5=988)  # CH5 falling edge: the RC kill
        assert esp32emu.wait_for("estop", timeout=3)["src"] == "rc_kill"
"""


@dataclass
class RunResult:
    passed: int
    failed: int
    errors: int
    seconds: float
    tail: str

    @property
    def green(self) -> bool:
        return self.failed == 0 and self.errors == 0 and self.passed == 24


def _count(pattern: str, text: str) -> int:
    m = re.search(rf"(\d+) {pattern}", text)
    return int(m.group(1)) if m else 0


@contextlib.contextmanager
def hogs(n: int) -> Iterator[None]:
    """``n`` busy processes, one per core a CI neighbour would take."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def run_once(project: str, workers: int) -> RunResult:
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", str(workers), project]
    proc = subprocess.run(cmd, cwd=project, capture_output=True, text=True, timeout=900)
    out = proc.stdout + proc.stderr
    summary = out.strip().splitlines()[-1] if out.strip() else ""
    return RunResult(_count("passed", summary), _count("failed", summary), _count("error", summary),
                     time.monotonic() - t0, "\n".join(out.strip().splitlines()[-15:]))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--workers", type=int, default=8)
    ap.add_argument("--hogs", type=int, default=0, help="busy processes beside the suite")
    args = ap.parse_args()
    project = tempfile.mkdtemp(prefix="esp32emu-client-project-")
    try:
        with open(os.path.join(project, "test_board.py"), "w") as fh:
            fh.write(PROJECT)
        results: list[RunResult] = []
        with hogs(args.hogs):
            for i in range(args.runs):
                r = run_once(project, args.workers)
                results.append(r)
                print(f"run {i + 1}: {r.passed} passed, {r.failed} failed, {r.errors} errors in {r.seconds:.1f} s "
                      f"(load {os.getloadavg()[0]:.1f})", flush=True)  # fmt: skip
                if not r.green:
                    print(r.tail, flush=True)
        green = sum(r.green for r in results)
        walls = sorted(r.seconds for r in results)
        print(f"{green}/{len(results)} runs green, -n {args.workers}, {args.hogs} hogs; "
              f"wall median {walls[len(walls) // 2]:.1f} s, max {walls[-1]:.1f} s")  # fmt: skip
        raise SystemExit(0 if green == len(results) else 1)
    finally:
        shutil.rmtree(project, ignore_errors=True)


if __name__ == "__main__":
    main()
