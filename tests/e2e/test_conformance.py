"""``esp32emu conformance PORT`` against emulator daemons: right, wrong, and operated by a "person"."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from esp32emu.conformance import load_checks, run_checks
from tests.e2e.conftest import BoardFactory
from tests.e2e.tap_rig import patient_request, wait_calibrated


def _conformance(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "esp32emu", "conformance", *args],
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_the_whole_checklist_passes_against_the_emulator(tmp_path: Path, start_board: BoardFactory) -> None:
    board = start_board(seed=11)
    try:
        wait_calibrated(board)
        r = _conformance(board.link, "--junit", str(tmp_path / "c.xml"))  # the socket is found beside the link
    finally:
        board.stop()
    assert r.returncode == 0, r.stdout + r.stderr
    items = [line for line in r.stdout.splitlines() if line.startswith("  PASS") or line.startswith("  FAIL")]
    assert len(items) == 10 and all(line.startswith("  PASS") for line in items), r.stdout
    assert "Jetson can arm robot without RC" in r.stdout and "Arming hold timer (500ms) enforced" in r.stdout
    assert f"control socket {board.control_path}" in r.stdout
    junit = (tmp_path / "c.xml").read_text()
    assert 'tests="10"' in junit and 'failures="0"' in junit and 'skipped="0"' in junit


def test_a_wrong_board_fails_by_name(start_board: BoardFactory) -> None:
    board = start_board(profile="legacy-rc-only", seed=12)
    try:
        wait_calibrated(board)
        r = _conformance(board.link, "--check", "arm-without-rc", "--check", "rc-failsafe", "--check", "arm-hold")
    finally:
        board.stop()
    assert r.returncode == 1, r.stdout + r.stderr
    out = r.stdout
    assert "  FAIL  Jetson can arm robot without RC (send 'A' command)" in out
    assert "arm_refused src=jetson why=rc_required" in out, "the evidence shows what the board said"
    assert "  PASS  RC failsafe still works (500ms signal loss = disarm)" in out
    assert "  FAIL  Arming hold timer (500ms) enforced" in out
    assert "FAIL: 1 passed, 2 failed, 0 skipped" in out


def test_a_short_arming_hold_is_caught(tmp_path: Path, start_board: BoardFactory) -> None:
    profile = tmp_path / "short-hold.toml"
    profile.write_text('name = "short-hold"\nversion = 1\n[safety]\narm_hold_ms = 150\n')
    board = start_board(profile=str(profile), seed=13)
    try:
        wait_calibrated(board)
        r = _conformance(board.link, "--check", "arm-hold", "--check", "disarm-cmd")
    finally:
        board.stop()
    assert r.returncode == 1, r.stdout + r.stderr
    assert "  FAIL  Arming hold timer (500ms) enforced" in r.stdout
    assert "not armed during the hold: seen after" in r.stdout
    assert "  PASS  Robot disarms on Jetson 'D' command" in r.stdout


def test_without_a_socket_or_a_terminal_physical_checks_are_skipped(start_board: BoardFactory) -> None:
    board = start_board(seed=14)
    try:
        wait_calibrated(board)

        def run(*args: str) -> subprocess.CompletedProcess[str]:
            return subprocess.run([sys.executable, "-m", "esp32emu", "conformance", board.link, "--no-discover", *args],
                                  stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)  # fmt: skip

        physical = run("--check", "rc-kill", "--check", "imu-calibration")
        strict = run("--check", "rc-kill", "--strict")
        serial_only = run("--check", "arm-without-rc")
    finally:
        board.stop()
    assert physical.returncode == 0, physical.stdout + physical.stderr
    out = physical.stdout
    assert "  SKIP  RC kill switch (CH5 OFF)" in out and "needs a person to switch the RC transmitter on" in out
    assert "  SKIP  IMU calibration required before arm" in out and "press the board's reset (EN) button" in out
    assert "0 passed, 0 failed, 2 skipped (no control socket" in out
    assert strict.returncode == 1 and "1 skipped" in strict.stdout
    assert serial_only.returncode == 0 and "  PASS  Jetson can arm robot without RC" in serial_only.stdout


def test_a_person_at_the_terminal_does_the_rc_steps(start_board: BoardFactory) -> None:
    """The prompts go to a terminal; a helper "person" flips the switches (through ctl) and presses Enter."""
    board = start_board(seed=15)
    master, slave = os.openpty()
    stdin = os.fdopen(slave, "r")
    out = io.StringIO()
    seen: list[str] = []
    done = threading.Event()

    def person() -> None:
        answered = 0
        while not done.is_set():
            prompts = out.getvalue().count(">>>")
            if prompts > answered:
                text = out.getvalue().rsplit(">>>", 1)[1]
                seen.append(text.split(",  then")[0].strip())
                if "transmitter on" in text:
                    patient_request(board, "rc", up=True, channels={"5": 988, "6": 2012})
                elif "CH5 (arm switch) ON" in text:
                    patient_request(board, "rc", channels={"5": 2000})
                elif "CH5 (arm switch) OFF" in text:
                    patient_request(board, "rc", channels={"5": 988})
                os.write(master, b"\n")
                answered = prompts
            time.sleep(0.05)

    helper = threading.Thread(target=person, daemon=True)
    try:
        wait_calibrated(board)
        helper.start()
        results, ctl = run_checks(
            board.link, discover=False, checks=load_checks(["rc-kill"]), stdin=stdin, out=out, prompt_timeout_s=30
        )
    finally:
        done.set()
        if helper.is_alive():
            helper.join(timeout=5)
        stdin.close()
        os.close(master)
        board.stop()
    assert ctl is None
    assert [r.status for r in results] == ["pass"], out.getvalue()
    assert len(seen) == 3 and "Switch the RC transmitter on" in seen[0], seen
    assert "set CH6 (mode switch) AUTO" in seen[0]


def test_a_socket_of_another_board_is_refused(start_board: BoardFactory) -> None:
    a, b = start_board(seed=16), start_board(seed=17)  # each in its own directory
    try:
        r = _conformance(a.link, "--control", b.control_path, "--check", "arm-without-rc")
    finally:
        a.stop()
        b.stop()
    assert r.returncode == 2 and "is not the board behind" in r.stderr and "Traceback" not in r.stderr


def test_a_port_that_is_not_a_board_is_a_clear_error() -> None:
    master, slave = os.openpty()  # a silent device: nothing ever answers
    try:
        r = _conformance(os.ttyname(slave), "--no-discover", "--check", "disarm-cmd")
    finally:
        os.close(slave)
        os.close(master)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "no telemetry from" in r.stderr and "Traceback" not in r.stderr
