"""The dashboard tells the truth: estimate beside physics, IMU faults named, boots marked,
safer keys (stand, motor_dead cycle, wire pull), a serial console and a quit that asks."""

from __future__ import annotations

from typing import Any

from rich.console import Console

from esp32emu import Emulator
from esp32emu.tui.app import TuiApp
from esp32emu.tui.keys import BINDINGS, QUIT, request_for
from esp32emu.tui.model import Model
from esp32emu.tui.panels import render


def _state(**over: Any) -> dict[str, Any]:
    state: dict[str, Any] = {
        "profile": "esp32s3-balance",
        "ports": ["/tmp/esp32", "/dev/pts/7"],
        "uptime_ms": 9000,
        "boots": 1,
        "st": "CAL",
        "cal": 1,
        "cal_progress": 1.0,
        "imu_fault": False,
        "p": 0.07,
        "v": 0.0,
        "robot": {"pitch": -75.0, "v": 0.0, "held": False},
        "faults": {},
        "rc_tx_channels": [1500] * 16,
    }
    state.update(over)
    return state


def _screen(m: Model, width: int = 80, height: int = 24) -> str:
    console = Console(width=width, height=height, color_system=None, force_terminal=False)
    with console.capture() as cap:
        console.print(render(m.snapshot(fps=15), width, height), height=height)
    return cap.get()


def test_imu_nan_shows_the_estimate_beside_the_fallen_robot() -> None:
    m = Model()
    m.set_connected(True)
    m.on_state(_state(imu_fault=True, faults={"imu_nan": {}}))
    screen = _screen(m)
    assert "IMU FAULT" in screen and "100%" not in screen  # not "CAL 100%"
    assert "pitch est  +0.07° true  -75.0°" in screen
    assert "robot FALLEN" in screen
    assert "/tmp/esp32" in screen.splitlines()[0]  # the header names the port


def test_truth_that_disagrees_is_highlighted() -> None:
    m = Model()
    m.set_connected(True)
    m.on_state(_state(st="DISARMED", imu_fault=False, p=None))
    console = Console(width=80, height=24, color_system="truecolor", force_terminal=True)
    with console.capture() as cap:
        console.print(render(m.snapshot(), 80, 24), height=24)
    assert "null" in _screen(m)
    assert "\x1b[1;37;41m -75.0°" in cap.get()  # bold white on red: the estimate is wrong


def test_arm_hold_is_not_the_robot_hold() -> None:
    m = Model()
    m.set_connected(True)
    m.on_state(_state(st="ARMING", hold=0.5, robot={"pitch": 0.0, "v": 0.0, "held": True}))
    screen = _screen(m)
    assert "arm hold" in screen and "50%" in screen
    assert "robot held" in screen
    labels = {b.key: b.label for b in BINDINGS}
    assert labels["H"] == "hold robot" and labels["S"] == "stand"


def test_the_last_c_survives_the_jetson_link_loss() -> None:
    """0.6 s after ``C300,100`` the link is lost and the setpoint zeroed; "last C" still says 300,100."""
    emu = Emulator(seed=1)
    emu.run_for(1.5)  # calibrated
    emu.feed(b"C300,100\n")
    emu.run_for(0.6)
    state = emu.state()
    assert state["jet"] == 0 and state["jetson_drive"] == [0, 0]
    m = Model()
    m.set_connected(True)
    m.on_state(state)
    screen = _screen(m)
    assert "drive +0,+0  last C +300,+100" in screen
    m.on_state(Emulator(seed=1).state())  # a board that never received a C
    assert "last C none" in _screen(m)


def test_boots_are_marked_in_the_event_log() -> None:
    m = Model()
    m.set_connected(True)
    m.on_state(_state())
    m.on_message({"type": "control", "t": 8000, "data": {"action": "fault", "fault": "brownout", "set": True}})
    m.on_message({"type": "event", "t": 0, "data": {"ev": "boot", "fw": "x", "profile": "p"}})
    texts = [line.text for line in m.snapshot().log]
    assert texts[-3].startswith("fault set brownout")
    assert texts[-2] == "──── boot 2: board time restarts at 0 ────"
    assert texts[-1].startswith("boot fw=x")


def test_keys_that_were_confusing() -> None:
    keys = {b.key: b for b in BINDINGS}
    assert keys["w"].fault == "hangup" and "h" not in keys  # no cable pull next to H
    assert "M" not in keys
    # m cycles the dead motor: left, right, both, then clears
    assert request_for("m", {}, {}) == ("fault", {"name": "motor_dead", "params": {"side": "left"}})
    seq = {"left": "right", "right": "both"}
    for side, nxt in seq.items():
        assert request_for("m", {}, {"motor_dead": {"side": side}}) == (
            "fault",
            {"name": "motor_dead", "params": {"side": nxt}},
        )
    assert request_for("m", {}, {"motor_dead": {"side": "both"}}) == ("clear", {"name": "motor_dead"})
    assert request_for("S", {}, {}) == ("stand", {})


def _app(confirm: bool) -> TuiApp:
    return TuiApp("/nonexistent.sock", confirm_quit=confirm, handle_signals=False)


def test_q_asks_before_it_stops_the_board() -> None:
    app = _app(confirm=True)
    assert app.press("q") is True  # asks
    assert "stops the board" in app.model.snapshot().status
    assert app.press("x") is True  # anything else: stay
    assert "cancelled" in app.model.snapshot().status
    assert app._keys.empty()  # the cancelling key did not inject a fault
    assert app.press("q") is True
    assert app.press("y") is False  # confirmed
    plain = _app(confirm=False)
    assert plain.press("q") is False  # esp32emu tui: the board keeps running, no question
    assert plain.press(QUIT) is False


def test_serial_console_sends_lines_as_the_jetson() -> None:
    app = _app(confirm=True)
    app.press("tab")
    assert app.model.snapshot().console_active
    for key in ("q", "A", "x", "backspace", "enter"):  # q is just a letter in the console
        assert app.press(key) is True
    assert app._keys.get_nowait() == ("send", {"line": "qA"})
    for key in ("C", "2", "0", "0", ",", "0", "enter"):
        app.press(key)
    assert app._keys.get_nowait() == ("send", {"line": "C200,0"})
    snap = app.model.snapshot()
    assert snap.console_sent == ("qA", "C200,0") and snap.console_text == ""
    screen = _screen(app.model)
    assert "jetson>" in screen
    app.press("esc")
    assert not app.model.snapshot().console_active
    app.press("n")  # keys are fault keys again
    assert app._keys.get_nowait() == "n"


def _ev(t: int, ev: str, **fields: Any) -> dict[str, Any]:
    return {"type": "event", "t": t, "data": {"ev": ev, **fields}}


def _fault(t: int, name: str, on: bool) -> dict[str, Any]:
    return {"type": "control", "t": t, "data": {"action": "fault", "fault": name, "set": on, "params": {}}}


_HISTORY = [
    _ev(0, "boot", fw="x", profile="p"),
    {"type": "text", "t": 0, "data": "banner"},
    _ev(1000, "ready"),
    _fault(2000, "imu_nan", True),
    _fault(2100, "imu_nan", False),
    _fault(2500, "brownout", True),
    _ev(0, "boot", fw="x", profile="p"),
    _ev(1000, "ready"),
]


def _subscribed(history: list[dict[str, Any]], *, lost: int = 0, **state: Any) -> dict[str, Any]:
    replay = [{**msg, "history": True} for msg in history]
    return {"ok": True, "state": _state(**state), "history": {"replayed": len(replay), "lost": lost}}


def _texts(m: Model) -> list[str]:
    return [line.text for line in m.snapshot().log]


def test_the_event_log_starts_at_boot_however_late_the_dashboard_attached() -> None:
    m = Model()
    m.on_subscribed(_subscribed(_HISTORY, boots=2), [{**msg, "history": True} for msg in _HISTORY])
    m.set_connected(True)
    assert _texts(m) == [
        "boot fw=x profile=p",
        "ready",
        "fault set imu_nan",
        "fault clear imu_nan",
        "fault set brownout",
        "──── boot 2: board time restarts at 0 ────",
        "boot fw=x profile=p",
        "ready",
        "connected to esp32emu",
    ]
    assert [line.t for line in m.snapshot().log][:3] == [0, 1000, 2000]
    assert m.snapshot().faults == {}  # the reply's faults: the replayed imu_nan was cleared long ago
    m.on_message(_ev(0, "boot", fw="x", profile="p"))
    assert _texts(m)[-2] == "──── boot 3: board time restarts at 0 ────"


def test_a_history_that_lost_its_start_numbers_boots_from_the_current_one() -> None:
    m = Model()
    tail = _HISTORY[3:]
    m.on_subscribed(_subscribed(tail, lost=3, boots=5), tail)
    assert "──── boot 5: board time restarts at 0 ────" in _texts(m)


def test_a_reconnect_to_the_same_daemon_shows_nothing_twice() -> None:
    m = Model()
    first = _HISTORY[:4]
    m.on_subscribed(_subscribed(first, boots=1), first)
    m.set_connected(True)
    m.on_message(_HISTORY[4])  # live, after the replay
    m.set_connected(False, "closed")
    later = _HISTORY  # the same daemon's history, grown while the dashboard was away
    m.on_subscribed(_subscribed(later, boots=2), later)
    m.set_connected(True)
    texts = _texts(m)
    assert texts.count("fault set imu_nan") == 1 and texts.count("fault clear imu_nan") == 1
    assert texts[-6:] == [
        "lost esp32emu: closed",
        "fault set brownout",
        "──── boot 2: board time restarts at 0 ────",
        "boot fw=x profile=p",
        "ready",
        "connected to esp32emu",
    ]


def test_a_reconnect_to_another_daemon_shows_its_whole_history() -> None:
    m = Model()
    m.on_subscribed(_subscribed(_HISTORY, boots=2), _HISTORY)
    m.set_connected(True)
    m.set_connected(False, "closed")
    fresh = _HISTORY[:3]  # a new daemon on the same socket: its own boot and ready
    m.on_subscribed(_subscribed(fresh, boots=1), fresh)
    m.set_connected(True)
    assert _texts(m)[-4:] == ["lost esp32emu: closed", "boot fw=x profile=p", "ready", "connected to esp32emu"]
