"""The dashboard in a real terminal (tmux): what it shows, what its keys do, how it ends.

Each test runs the real daemon as a subprocess and the TUI inside a private tmux server at a
fixed size, presses keys with ``send-keys``, reads the screen with ``capture-pane`` and checks
the effect where the Jetson would see it: on the pty, with pyserial.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.test_faults_harness import ESP32EMU, Jetson, calibrated_board, start_daemon
from tests.tui.tmux import Tmux

pytestmark = pytest.mark.tui


@pytest.fixture
def board() -> Iterator[tuple[BoardHandle, Jetson]]:
    """A calibrated board and a Jetson on its port."""
    with calibrated_board(seed=3) as pair:
        yield pair


@pytest.fixture
def tui(board: tuple[BoardHandle, Jetson]) -> Iterator[Tmux]:
    d, _ = board
    t = Tmux(f"{ESP32EMU} tui --control {shlex.quote(d.control_path)}", width=80, height=24)
    try:
        t.wait_for(r"connected to esp32emu", 15)
        yield t
    finally:
        t.kill()


def _faults(d: BoardHandle) -> dict[str, dict[str, object]]:
    faults: dict[str, dict[str, object]] = d.state()["faults"]
    return faults


def _wait(pred: object, timeout: float = 5.0) -> None:
    assert callable(pred)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError("condition not reached")


@pytest.mark.smoke
def test_80x24_shows_state_and_changes(board: tuple[BoardHandle, Jetson], tui: Tmux) -> None:
    _, j = board
    screen = tui.capture()
    lines = screen.splitlines()
    assert len(lines) <= 24 and max(len(ln) for ln in lines) <= 80
    for text in ("esp32s3-balance", "DISARMED", "board", "motors", "pitch", "events", "heartbeat", "q quit"):
        assert text in screen, f"{text!r} missing at 80x24:\n{screen}"
    for name in ("rc_loss", "remote_estop", "imu_nan", "serial_drop", "hangup", "brownout", "motor_dead"):
        assert name in screen, f"legend lacks {name}"
    assert "fps" in lines[0]
    j.send("H")
    tui.wait_for(r"jetson link=active", 5)  # (three event lines at 80x24: before arming pushes it up)
    j.send("A")
    tui.wait_for(r"armed src=jetson", 10)
    tui.wait_for(r"ARMED ", 5)
    # Heartbeat age is a live timer: it counts up between polls.
    first = _heartbeat_ms(tui.wait_for(r"heartbeat (\d+(?:\.\d)?)(ms|s)"))
    time.sleep(0.6)
    second = _heartbeat_ms(tui.wait_for(r"heartbeat (\d+(?:\.\d)?)(ms|s)"))
    assert second > first + 300, (first, second)
    # The frame rate is drawn in the header and the screen keeps redrawing. Its speed is a
    # bench matter: on a loaded CI machine a floor of a few frames a second is what holds.
    time.sleep(2.5)
    fps = int(tui.wait_for(r"(\d+)fps").group(1))
    assert fps >= 3, tui.capture()


def _heartbeat_ms(m: re.Match[str]) -> float:
    return float(m.group(1)) * (1000.0 if m.group(2) == "s" else 1.0)


def test_keys_inject_faults_seen_on_the_pty(board: tuple[BoardHandle, Jetson], tui: Tmux) -> None:
    d, j = board
    j.send("A")
    j.wait_event("armed", 5)
    mark = j.mark()
    tui.send("n")  # imu_nan
    j.wait_event("disarmed", 5, mark=mark, why="imu_fault")
    tui.wait_for(r"fault set imu_nan", 5)
    assert "imu_nan" in _faults(d)
    # The active fault is highlighted (white on red) in the legend.
    assert re.search(r"\x1b\[[0-9;]*41m[^\x1b]*imu_nan", tui.capture_escapes())
    tui.send("n")  # again: clear
    _wait(lambda: "imu_nan" not in _faults(d))
    tui.wait_for(r"fault clear imu_nan", 5)

    mark = j.mark()
    tui.send("x")  # remote e-stop
    j.wait_event("estop", 5, mark=mark, src="remote")
    j.send("Z")
    j.send("A")
    assert j.wait_event("arm_refused", 5, mark=mark)["why"] == "remote_estop"
    tui.send("x")
    _wait(lambda: "remote_estop" not in _faults(d))

    tui.send("d")  # serial_drop rx: the Jetson's commands vanish
    _wait(lambda: _faults(d).get("serial_drop", {}).get("direction") == "rx")
    mark = j.mark()
    j.send("Z")
    j.send("A")
    time.sleep(0.8)
    assert not [e for e in j.events(mark) if e["ev"] in ("arming", "estop_cleared", "arm_refused")]
    tui.send("d")
    _wait(lambda: "serial_drop" not in _faults(d))

    mark = j.mark()
    tui.send("r")  # RC link up
    j.wait_event("rc", 5, mark=mark, link="live")
    tui.send("l")  # rc_loss
    j.wait_event("rc", 5, mark=mark, link="lost")
    mark = j.mark()  # before the key: the board may answer before a mark taken after it
    tui.send("l")
    j.wait_event("rc", 5, mark=mark, link="live")

    before = j.last_telemetry()["bat"]
    tui.send("v")  # battery_sag
    j.wait_for(lambda m: "bat" in m and m["bat"] < before - 2.0, 5, mark=j.mark())
    tui.send("v")

    mark = j.mark()
    tui.send("b")  # brownout
    j.wait_event("boot", 5, mark=mark)
    j.wait_event("ready", 10, mark=mark)
    tui.wait_for(r"boot fw=", 5)


def test_every_fault_key_sets_and_clears(board: tuple[BoardHandle, Jetson], tui: Tmux) -> None:
    d, _ = board
    toggles = {"l": "rc_loss", "u": "imu_uncal", "k": "imu_stuck", "z": "imu_noise", "g": "gyro_bias",
               "c": "serial_corrupt", "C": "serial_corrupt", "t": "serial_latency", "T": "serial_latency",
               "D": "serial_drop"}  # fmt: skip
    for key, name in toggles.items():
        tui.send(key)
        _wait(lambda name=name: name in _faults(d))
        tui.send(key)
        _wait(lambda name=name: name not in _faults(d))
    # m cycles the dead motor: left, right, both, none; the legend says which
    for side in ("left", "right", "both"):
        tui.send("m")
        _wait(lambda side=side: _faults(d).get("motor_dead", {}).get("side") == side)
        tui.wait_for(f"motor_dead={side}", 5)
    tui.send("m")
    _wait(lambda: "motor_dead" not in _faults(d))
    # RC transmitter keys: ch5 toggles the arm switch, ch6 cycles the mode, arrows move sticks.
    tui.send("5")
    _wait(lambda: d.state()["rc_tx_channels"][4] > 1500)
    tui.send("6")  # AUTO -> RC -> ASSIST
    _wait(lambda: d.state()["rc_tx_channels"][5] < 1300)
    tui.send("6")
    _wait(lambda: 1300 <= d.state()["rc_tx_channels"][5] <= 1700)
    tui.send("Up", "Up", "Right")
    _wait(lambda: d.state()["rc_tx_channels"][1] == 1700 and d.state()["rc_tx_channels"][0] == 1600)
    tui.send("Space")
    _wait(lambda: d.state()["rc_tx_channels"][:2] == [1500, 1500])
    tui.send("H")
    tui.wait_for(r"hold deg=0", 5)
    tui.send("S")
    tui.wait_for(r"› stand", 5)
    _wait(lambda: d.state()["robot"]["held"])
    tui.send("R")
    tui.wait_for(r"release", 5)
    _wait(lambda: not d.state()["robot"]["held"])


def test_hangup_key_pulls_the_cable(board: tuple[BoardHandle, Jetson], tui: Tmux) -> None:
    d, j = board
    tui.send("w")  # wire pull (not h, beside H)
    _wait(lambda: j.error is not None, 5)
    _wait(lambda: os.path.exists(d.link), 10)
    tui.wait_for(r"fault set hangup", 5)


def test_q_quits_the_tui_and_never_the_daemon(board: tuple[BoardHandle, Jetson], tui: Tmux) -> None:
    d, j = board
    tui.send("q")
    assert tui.wait_exit(10) == 0
    time.sleep(0.5)
    assert d.returncode is None
    assert d.state()["st"] == "DISARMED"
    mark = j.mark()
    j.send("A")
    j.wait_event("arming", 5, mark=mark)


def test_resize_relayouts(board: tuple[BoardHandle, Jetson], tui: Tmux) -> None:
    tui.resize(132, 40)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        lines = tui.capture().splitlines()
        if len(lines) >= 38 and max(len(ln.rstrip()) for ln in lines) > 100:
            break
        time.sleep(0.1)
    else:
        raise AssertionError(tui.capture())
    tui.resize(80, 24)
    tui.wait_for(r"q quit", 5)
    lines = tui.capture().splitlines()
    assert max(len(ln.rstrip()) for ln in lines) <= 80


@pytest.mark.smoke
def test_sigterm_restores_the_terminal(board: tuple[BoardHandle, Jetson], tmp_path: Path) -> None:
    d, _ = board
    before, after = tmp_path / "before", tmp_path / "after"
    control = shlex.quote(d.control_path)
    script = f"stty -g > {before}; {ESP32EMU} tui --control {control}; echo TUI_EXIT=$?; stty -g > {after}"
    t = Tmux(f"sh -c {shlex.quote(script)}")
    try:
        t.wait_for(r"connected to esp32emu", 15)
        os.kill(t.find_process(ESP32EMU, "tui"), signal.SIGTERM)
        t.wait_for(r"TUI_EXIT=143", 10)
        _wait(lambda: after.exists() and after.read_text().strip() != "", 5)
        assert after.read_text() == before.read_text(), "terminal attributes not restored after SIGTERM"
        assert d.returncode is None
    finally:
        t.kill()


def test_combined_pty_tui_mode_q_stops_its_daemon(tmp_path: Path) -> None:
    tag = os.urandom(4).hex()
    control, link = f"/tmp/esp32emu-tc-{tag}.sock", f"/tmp/esp32emu-tc-{tag}.tty"
    t = Tmux(f"{ESP32EMU} --pty --tui --control {control} --link {link} --seed 2", width=80, height=24)
    try:
        t.wait_for(r"connected to esp32emu", 15)
        _wait(lambda: os.path.exists(link), 5)
        t.wait_for(r"/dev/pts/\d+", 5)  # the port is in the header
        j = Jetson(link)
        try:
            j.wait_state("DISARMED", 10)
            mark = j.mark()
            t.send("x")
            j.wait_event("estop", 5, mark=mark, src="remote")
            t.wait_for(r"estop src=remote", 5)
        finally:
            j.close()
        t.send("q")  # asks first: quitting stops this board
        t.wait_for(r"quit stops the board too", 5)
        assert os.path.exists(control)
        t.send("n")
        t.wait_for(r"quit cancelled", 5)
        t.send("q")
        t.send("y")
        assert t.wait_exit(10) == 0
        assert not os.path.lexists(link), "the combined mode left its link"
        assert not os.path.exists(control), "the combined mode left its control socket"
    finally:
        t.kill()
        for p in (control, link):
            if os.path.lexists(p):
                os.unlink(p)


def test_combined_mode_sigterm_restores_terminal_and_cleans_up(tmp_path: Path) -> None:
    tag = os.urandom(4).hex()
    control, link = f"/tmp/esp32emu-tc-{tag}.sock", f"/tmp/esp32emu-tc-{tag}.tty"
    before, after = tmp_path / "before", tmp_path / "after"
    script = (
        f"stty -g > {before}; {ESP32EMU} --pty --tui --control {control} --link {link}; "
        f"echo TUI_EXIT=$?; stty -g > {after}"
    )
    t = Tmux(f"sh -c {shlex.quote(script)}")
    try:
        t.wait_for(r"connected to esp32emu", 15)
        os.kill(t.find_process(ESP32EMU, "--pty"), signal.SIGTERM)
        t.wait_for(r"TUI_EXIT=0", 10)  # the daemon's clean exit on SIGTERM
        _wait(lambda: after.exists() and after.read_text().strip() != "", 5)
        assert after.read_text() == before.read_text(), "terminal attributes not restored"
        assert not os.path.lexists(link) and not os.path.exists(control)
    finally:
        t.kill()
        for p in (control, link):
            if os.path.lexists(p):
                os.unlink(p)


def test_tui_survives_its_daemon_going_away_and_reattaches(tmp_path: Path) -> None:
    with start_daemon(seed=4) as first:
        control = first.control_path
        t = Tmux(f"{ESP32EMU} tui --control {shlex.quote(control)}")
        try:
            t.wait_for(r"connected to esp32emu", 15)
            first.stop()
            t.wait_for(r"DISCONNECTED", 10)
            t.send("n")  # a key while disconnected: refused on screen, no crash
            with start_daemon(seed=4, control=control) as second:
                t.wait_for(r"DISARMED|CAL", 15)
                t.send("x")
                _wait(lambda: "remote_estop" in second.state()["faults"], 5)
            t.send("q")
            assert t.wait_exit(10) == 0
        finally:
            t.kill()
