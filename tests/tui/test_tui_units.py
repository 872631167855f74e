"""The TUI's pure parts without a terminal: keys, the model, frames, the terminal guard."""

from __future__ import annotations

import math
import os
import termios

import pytest
from rich.console import Console

from esp32emu.faults import FAULTS
from esp32emu.tui.keys import BINDINGS, QUIT, decode_keys, request_for
from esp32emu.tui.model import Model
from esp32emu.tui.panels import legend_lines, render, signed_bar
from esp32emu.tui.terminal import RawTerminal
from esp32emu.tui.trace import trace_lines


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _model() -> tuple[Model, FakeClock]:
    clock = FakeClock()
    m = Model(endpoint="/dev/pts/9", control_path="/tmp/x.sock", clock=clock)
    m.set_connected(True)
    m.on_state(
        {
            "profile": "esp32s3-balance",
            "uptime_ms": 5000,
            "st": "ARMING",
            "hold": 0.5,
            "heartbeat_age_ms": 100,
            "rc_age_ms": None,
            "rc_up": False,
            "rc_tx_channels": [1500, 1500, 988, 1500, 988, 2012] + [1500] * 10,
            "faults": {},
        }
    )
    return m, clock


def test_every_fault_has_a_key_and_keys_are_unique() -> None:
    keys = [b.key for b in BINDINGS]
    assert len(keys) == len(set(keys))
    assert set(FAULTS) <= {b.fault for b in BINDINGS}


def test_decode_keys() -> None:
    assert decode_keys(b"nq") == ["n", "q"]
    assert decode_keys(b"\x1b[A\x1b[B\x1b[C\x1b[D") == ["up", "down", "right", "left"]
    assert decode_keys(b"\x1b[1;5Cx") == ["x"]  # unbound sequences vanish
    assert decode_keys(b"x\x1b") == ["x", "esc"]  # a lone ESC leaves the serial console
    assert decode_keys(b"\tA1\x7f\r") == ["tab", "A", "1", "backspace", "enter"]
    assert decode_keys(b"\x03") == [QUIT]


def test_fault_keys_toggle_with_catalogue_defaults() -> None:
    assert request_for("n", {}, {}) == ("fault", {"name": "imu_nan", "params": {}})
    assert request_for("n", {}, {"imu_nan": {}}) == ("clear", {"name": "imu_nan"})
    # Same fault, other direction: switch direction rather than clear.
    on_rx = {"serial_drop": {"direction": "rx", "rate": 1.0}}
    assert request_for("D", {}, on_rx) == ("fault", {"name": "serial_drop", "params": {"direction": "tx"}})
    assert request_for("d", {}, on_rx) == ("clear", {"name": "serial_drop"})
    # Momentary faults fire every time.
    assert request_for("b", {}, {"brownout": {}})[0] == "fault"  # type: ignore[index]
    assert request_for("q", {}, {}) == QUIT
    assert request_for("#", {}, {}) is None


def test_rc_keys_follow_the_transmitter_state() -> None:
    state = {"rc_up": False, "rc_tx_channels": [1500, 1500, 988, 1500, 988, 2012] + [1500] * 10}
    assert request_for("r", state, {}) == ("rc", {"up": True})
    assert request_for("5", state, {}) == ("rc", {"channels": {"5": 2012}})
    assert request_for("6", state, {}) == ("rc", {"channels": {"6": 988}})
    assert request_for("up", state, {}) == ("rc", {"channels": {"2": 1600}})
    assert request_for("left", state, {}) == ("rc", {"channels": {"1": 1400}})
    top = {"rc_tx_channels": [1500, 2012] + [1500] * 14}
    assert request_for("up", top, {}) == ("rc", {"channels": {"2": 2012}})


def test_snapshots_are_immutable_and_timers_advance() -> None:
    m, clock = _model()
    snap = m.snapshot()
    with pytest.raises(TypeError):
        snap.state["st"] = "ARMED"  # type: ignore[index]
    clock.t += 0.25
    later = m.snapshot()
    assert snap.age_ms("heartbeat_age_ms") == pytest.approx(100)
    assert later.age_ms("heartbeat_age_ms") == pytest.approx(350)
    assert later.age_ms("rc_age_ms") is None
    m.on_message({"type": "telemetry", "t": 1, "data": {"st": "ARMED", "p": 1.0, "r": 0.0}})
    assert snap.trace == () and later.trace == ()
    assert m.snapshot().trace == ((1.0, 0.0),)


def test_control_messages_update_faults_at_once() -> None:
    m, _ = _model()
    m.on_message(
        {
            "type": "control",
            "t": 5,
            "data": {"action": "fault", "fault": "imu_nan", "set": True, "params": {}},
        }
    )
    assert "imu_nan" in m.snapshot().faults
    assert m.snapshot().log[-1].text.startswith("fault set imu_nan")
    m.on_message({"type": "control", "t": 6, "data": {"action": "fault", "fault": "imu_nan", "set": False}})
    assert "imu_nan" not in m.snapshot().faults
    m.on_message({"type": "telemetry", "t": 7, "data": {}, "dropped": 12})
    assert m.snapshot().dropped == 12


def _screen(m: Model, width: int, height: int) -> list[str]:
    console = Console(width=width, height=height, color_system=None, force_terminal=False)
    with console.capture() as cap:
        console.print(render(m.snapshot(fps=15), width, height), height=height)
    return cap.get().splitlines()


@pytest.mark.parametrize(("width", "height"), [(80, 24), (100, 30), (160, 50)])
def test_frame_fits_the_terminal(width: int, height: int) -> None:
    m, _ = _model()
    for i in range(500):
        p = 8 * math.sin(i / 30)
        m.on_message({"type": "telemetry", "t": i * 20, "data": {"st": "ARMED", "p": p, "r": p / 3, "ml": 200}})
        m.on_message({"type": "motor", "t": i * 20, "l": 200, "r": -300})
    for i in range(50):
        m.on_message({"type": "event", "t": i, "data": {"ev": "err", "why": "unknown_cmd"}})
    lines = _screen(m, width, height)
    assert len(lines) == height
    assert max(len(ln) for ln in lines) <= width
    text = "\n".join(lines)
    for needle in ("board", "motors", "events", "hold", "heartbeat", "rc age", "q quit", "imu_nan", "ch5"):
        assert needle in text, (needle, text)


def test_legend_highlights_active_faults() -> None:
    m, _ = _model()
    m.on_message({"type": "control", "t": 5, "data": {"action": "fault", "fault": "hangup", "set": True}})
    m.on_message(
        {"type": "control", "t": 5, "data": {"action": "fault", "fault": "motor_dead", "set": True,
                                               "params": {"side": "left"}}}
    )  # fmt: skip
    lines = legend_lines(m.snapshot(), 80)
    labels = {line.plain[sp.start : sp.end] for line in lines for sp in line.spans if "on red" in str(sp.style)}
    assert labels == {"motor_dead=left"}  # which motor is dead is shown


def test_the_world_keys_take_no_legend_line_of_their_own_at_80_columns() -> None:
    m, _ = _model()
    narrow = [line.plain for line in legend_lines(m.snapshot(), 80)]
    assert len(narrow) == 4 and not any("world" in line for line in narrow)
    assert any("f/j/e/L world" in line.plain for line in legend_lines(m.snapshot(), 120))
    m.on_message(
        {"type": "control", "t": 5, "data": {"action": "fault", "fault": "floor_slope", "set": True,
                                               "params": {"deg": 3.0, "cross_deg": 0.0}}}
    )  # fmt: skip
    active = legend_lines(m.snapshot(), 80)
    labels = {line.plain[sp.start : sp.end] for line in active for sp in line.spans if "on red" in str(sp.style)}
    assert labels == {"world"}  # an active one shows, whatever it costs


def test_bars_and_trace() -> None:
    assert signed_bar(0, 1000, 11).plain == "─────│─────"
    assert signed_bar(1000, 1000, 11).plain == "─────│█████"
    assert signed_bar(-500, 1000, 11).plain.count("█") == 2 or signed_bar(-500, 1000, 11).plain.count("█") == 3
    m, _ = _model()
    for p in (0.0, 10.0, -10.0):
        for _ in range(5):
            m.on_message({"type": "telemetry", "t": 0, "data": {"p": p, "r": None}})
    rows = trace_lines(m.snapshot(), 10, 5)
    assert len(rows) == 5 and all(len(r.plain) == 15 for r in rows)
    assert rows[0].plain[-1] == " " and rows[0].plain[-2] == "●"  # +10 one column before the newest
    assert rows[-1].plain[-1] == "●"  # the newest, -10, is low
    assert [r.plain[:4] for r in rows] == [" +10", "    ", "   0", "    ", " -10"]


def test_raw_terminal_restores_on_exception() -> None:
    master, slave = os.openpty()
    try:
        before = termios.tcgetattr(slave)
        with pytest.raises(RuntimeError), RawTerminal(slave, handle_signals=False):
            during = termios.tcgetattr(slave)
            assert not during[3] & termios.ICANON and not during[3] & termios.ECHO
            raise RuntimeError("boom")
        assert termios.tcgetattr(slave) == before
        with RawTerminal(slave, handle_signals=False) as term:
            os.write(master, b"n")
            assert term.read(1.0) == b"n"
            assert term.read(0.01) == b""
        assert termios.tcgetattr(slave) == before
    finally:
        os.close(master)
        os.close(slave)


def test_header_names_a_wrong_client_baud_and_the_board_baud() -> None:
    m, _ = _model()
    state = dict(m.snapshot().state)
    state["serial"] = {"baud_mismatch": True, "client_baud": None, "last_client_baud": 9600, "board_baud": 115200}
    m.on_state(state)
    console = Console(width=140, height=30, color_system=None, force_terminal=False)
    with console.capture() as cap:
        console.print(render(m.snapshot(fps=15), 140, 30), height=30)
    header = cap.get().splitlines()[0]
    assert "client 9600 baud != board 115200" in header
    state["serial"] = {"baud_mismatch": False, "client_baud": 115200, "last_client_baud": 115200, "board_baud": 115200}
    m.on_state(state)
    with console.capture() as cap:
        console.print(render(m.snapshot(fps=15), 140, 30), height=30)
    assert "baud" not in cap.get().splitlines()[0]
