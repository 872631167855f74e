"""The dashboard at 80×24 and 120×40 with ``imu_nan`` active and the serial console used.

The robot is armed, ``n`` injects ``imu_nan`` (the firmware disarms with ``imu_fault`` and the
robot falls), then the console sends ``A`` as the Jetson would (refused ``imu_fault``). The
screen must show the firmware's view and the physical truth side by side. The captured screens
are written to ``$ESP32EMU_TUI_CAPTURE_DIR`` when set (for people to read).
"""

from __future__ import annotations

import os
import re
import shlex
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.test_faults_harness import ESP32EMU, Jetson, calibrated_board
from tests.tui.tmux import Tmux

pytestmark = pytest.mark.tui


@pytest.fixture
def board() -> Iterator[tuple[BoardHandle, Jetson]]:
    with calibrated_board(seed=5) as pair:
        yield pair


def _keep(name: str, screen: str) -> None:
    out = os.environ.get("ESP32EMU_TUI_CAPTURE_DIR")
    if out:
        Path(out, name).write_text(screen)


def _wait_screen(t: Tmux, pred: object, timeout: float = 10.0) -> str:
    assert callable(pred)
    deadline = time.monotonic() + timeout
    screen = t.capture()
    while time.monotonic() < deadline:
        screen = t.capture()
        if pred(screen):
            return screen
        time.sleep(0.1)
    raise AssertionError(f"screen never matched:\n{screen}")


@pytest.mark.parametrize(("width", "height"), [(80, 24), (120, 40)])
def test_imu_nan_and_console_capture(board: tuple[BoardHandle, Jetson], width: int, height: int) -> None:
    d, j = board
    t = Tmux(f"{ESP32EMU} tui --control {shlex.quote(d.control_path)}", width=width, height=height)
    try:
        t.wait_for(r"connected to esp32emu", 15)
        j.send("H")
        j.send("A")
        j.wait_event("armed", 5)
        time.sleep(1.0)  # balancing
        mark = j.mark()
        t.send("p", "n")  # a shove, and the IMU returns NaN while the robot catches itself
        j.wait_event("disarmed", 5, mark=mark, why="imu_fault")
        # The robot falls; the firmware's pitch is null (NaN) while the truth is on the floor.
        t.wait_for(r"robot FALLEN", 10)
        t.send("Tab")
        t.wait_for(r"Enter sends", 5)
        t.send("A", "Enter")
        assert j.wait_event("arm_refused", 5, mark=mark)["why"] == "imu_fault"
        t.send("C", "2", "0", "0", ",", "0")  # being typed, not sent yet
        typing = _wait_screen(t, lambda s: "jetson>  C200,0" in s and "why=imu_fault" in s)
        _keep(f"tui-{width}x{height}-imu_nan-console-typing.txt", typing)
        for _ in range(6):
            t.send("BSpace")
        t.send("Escape")
        screen = _wait_screen(t, lambda s: "arm_refused src=jetson why=imu_fault" in s and "sent: A" in s)
        _keep(f"tui-{width}x{height}-imu_nan-console.txt", screen)
        lines = screen.splitlines()
        assert len(lines) <= height and max(len(ln) for ln in lines) <= width
        assert "IMU FAULT" in screen and "CAL 100%" not in screen and "cal  ██" not in screen
        m = re.search(r"pitch est +(\S+) true +([+-][\d.]+)°", screen)
        assert m, screen
        assert m[1] in ("null",) or abs(float(m[1].rstrip("°"))) < 20  # the estimate is stale or null
        assert abs(float(m[2])) > 60  # the truth: lying on the floor
        assert "imu_nan" in lines[0]  # the header shows the active fault
        assert "fault set imu_nan" in screen and "disarmed why=imu_fault" in screen
    finally:
        t.kill()
