"""The control actions catalogue: one definition every surface validates and dispatches through.

The socket, ``ctl``, scenarios, the TUI keys and the pytest handle must agree on every verb,
its limits and its messages; these tests check that they read the same catalogue and that a
verb added to it reaches them all.
"""

from __future__ import annotations

from typing import Any

import pytest

from esp32emu import Emulator, VirtualClock, commands
from esp32emu.argspec import ArgSpec
from esp32emu.cli import _ctl_parser, _ctl_request
from esp32emu.commands import HOLD_LIMIT_DEG, PUSH_LIMIT_NS, RESET_KINDS, Command
from esp32emu.control import actions
from esp32emu.control.actions import ACTIONS
from esp32emu.control.protocol import COMMANDS, handle_request, parse_request
from esp32emu.errors import ControlError
from esp32emu.scenario.model import ACTIONS as STEP_ACTIONS
from esp32emu.scenario.model import parse_scenario
from esp32emu.tui.keys import RcThresholds, request_for


def _emu() -> Emulator:
    return Emulator(clock=VirtualClock(), seed=1)


def test_every_verb_of_the_socket_is_in_the_catalogue_and_every_ctl_verb_is_in_the_help() -> None:
    assert tuple(ACTIONS) == COMMANDS
    assert {"ping", "state", "profile", "faults", "fault", "clear", "rc", "hold", "stand", "release", "push"} <= set(
        COMMANDS
    )
    assert {"reset", "send", "subscribe", "shutdown"} <= set(COMMANDS)
    epilog = _ctl_parser().epilog or ""
    for verb in actions.ctl_verbs():
        assert f"\n  {verb}" in epilog, verb
    assert "\n  ping " in epilog  # ping is a ctl verb; it used to be missing from --help
    assert "subscribe" not in actions.ctl_verbs()  # ctl watch is its form


def test_limits_are_defined_once_and_enforced_by_every_surface() -> None:
    emu = _emu()
    pitch = emu.robot.pitch_deg
    too_far = HOLD_LIMIT_DEG + 1
    socket = handle_request(emu, {"cmd": "hold", "deg": too_far})
    assert socket == {"ok": False, "error": "hold deg=91: out of range, allowed -90 to 90 degrees"}
    with pytest.raises(ControlError, match="out of range, allowed -90 to 90 degrees"):
        emu.hold(too_far)
    with pytest.raises(ControlError, match="allowed -1000 to 1000 N·s"):
        actions.build_request("push", ns=PUSH_LIMIT_NS * 2)
    with pytest.raises(Exception, match="hold: deg=91: out of range, allowed -90 to 90 degrees"):
        parse_scenario(f"[[step]]\nhold = {too_far:g}\n", path="s.toml")
    assert emu.robot.pitch_deg == pitch and emu.outputs[-1].kind != "control"  # refused, nothing changed
    for kind in RESET_KINDS:
        assert handle_request(emu, {"cmd": "reset", "kind": kind})["ok"]
    assert handle_request(emu, {"cmd": "reset", "kind": "hard"})["error"] == (
        "reset kind='hard': allowed software | poweron | usb"
    )


def test_socket_messages_name_the_field_and_the_value() -> None:
    emu = _emu()
    cases: list[tuple[dict[str, Any], str]] = [
        ({"cmd": "push", "ns": "x"}, "push ns='x': expected a number, allowed -1000 to 1000 N·s"),
        ({"cmd": "push"}, "push: 'ns' is missing, allowed -1000 to 1000 N·s"),
        ({"cmd": "rc", "up": "yes"}, "rc: 'up' must be true or false, got 'yes'"),
        ({"cmd": "rc", "channels": {"x": 1}}, "rc: channel 'x': expected a channel number like 5 or ch5"),
        ({"cmd": "rc", "channels": {"5": 3000}}, "ch5=3000: allowed 988 to 2012 µs"),
        ({"cmd": "send", "line": 5}, "send: 'line' must be a string, got 5"),
        ({"cmd": "fault", "name": 3}, "fault: 'name' must be a fault name (string), got 3"),
        ({"cmd": "fault", "name": "imu_nan", "params": []}, "fault: 'params' must be an object"),
        ({"cmd": "clear", "name": "imu_nna"}, "unknown fault 'imu_nna' (did you mean 'imu_nan'?)"),
    ]
    for req, message in cases:
        reply = handle_request(emu, req)
        assert reply["ok"] is False and reply["error"].startswith(message), (req, reply)
    assert emu.faults == {} and emu.rc.up is False
    with pytest.raises(ControlError, match=r"unknown cmd 'warp' \(known: ping, state"):
        parse_request(b'{"cmd":"warp"}')


def test_ctl_words_become_the_same_requests_the_socket_takes() -> None:
    assert _ctl_request("ping", []) == ("ping", {})
    assert _ctl_request("hold", ["5"]) == ("hold", {"deg": 5.0})
    assert _ctl_request("reset", []) == ("reset", {})
    assert _ctl_request("reset", ["usb"]) == ("reset", {"kind": "usb"})
    assert _ctl_request("send", ["C200,0", "x"]) == ("send", {"line": "C200,0 x"})
    assert _ctl_request("rc", ["up", "ch5=2000"]) == ("rc", {"up": True, "channels": {"ch5": 2000}})
    assert _ctl_request("fault", ["imu_noise", "factor=3"]) == (
        "fault",
        {"name": "imu_noise", "params": {"factor": 3.0}},
    )
    assert _ctl_request("fault", ["serial_drop", "direction=tx", "rate=0.5"]) == (
        "fault",
        {"name": "serial_drop", "params": {"direction": "tx", "rate": 0.5}},
    )
    # an unknown fault or parameter goes to the daemon as written, for it to name
    assert _ctl_request("fault", ["nope", "x=1"]) == ("fault", {"name": "nope", "params": {"x": "1"}})
    assert _ctl_request("fault", ["hangup", "secs=3"]) == ("fault", {"name": "hangup", "params": {"secs": "3"}})
    with pytest.raises(ControlError, match=r"^imu_noise factor='abc': expected a number, allowed 0 to 1000$"):
        _ctl_request("fault", ["imu_noise", "factor=abc"])
    for verb, words, usage in (
        ("push", [], "push NS"),
        ("hold", ["1", "2"], "hold [DEG]"),
        ("reset", ["a", "b"], "reset [software|poweron|usb]"),
    ):
        with pytest.raises(ControlError, match=rf"usage: esp32emu ctl {__import__('re').escape(usage)}$"):
            _ctl_request(verb, words)
    with pytest.raises(ControlError, match=r"^push ns='hard': expected a number, allowed -1000 to 1000 N·s$"):
        _ctl_request("push", ["hard"])
    emu = _emu()
    cmd, fields = _ctl_request("rc", ["up", "ch5=2000"])
    assert handle_request(emu, {"cmd": cmd, **fields})["channels"][4] == 2000


def test_scenario_steps_are_the_catalogue_s_scenario_verbs() -> None:
    assert set(actions.scenario_verbs()) >= {
        "send",
        "fault",
        "clear",
        "rc",
        "push",
        "hold",
        "stand",
        "release",
        "reset",
    }
    assert set(STEP_ACTIONS) == {*actions.scenario_verbs(), "wait", "heartbeat", "expect", "expect_not"}
    sc = parse_scenario(
        "[[step]]\nsend = ['H', 'A']\n[[step]]\nrc = { up = true, ch5 = 2000 }\n[[step]]\nreset = 'usb'\n"
        "[[step]]\nstand = true\n",
        path="s.toml",
    )
    assert [s.requests for s in sc.steps] == [
        (("send", {"line": "H"}), ("send", {"line": "A"})),
        (("rc", {"up": True, "channels": {5: 2000}}),),
        (("reset", {"kind": "usb"}),),
        (("stand", {}),),
    ]


def test_tui_keys_read_the_rc_thresholds_of_the_profile() -> None:
    state = {"rc_up": True, "rc_tx_channels": [1500, 1500, 988, 1500, 988, 1250] + [1500] * 10}
    assert request_for("6", state, {}) == ("rc", {"channels": {"6": 1500}})  # 1250 < 1300: RC -> ASSIST
    low = RcThresholds.from_profile({"mode": {"rc_below_us": 1200, "auto_above_us": 1400}, "rc": {"ch5_on_us": 1700}})
    assert request_for("6", state, {}, low) == ("rc", {"channels": {"6": 2012}})  # 1250 is ASSIST here: -> AUTO
    state["rc_tx_channels"][4] = 1600  # ON for the shipped profile, OFF with CH5 on above 1700
    assert request_for("5", state, {}) == ("rc", {"channels": {"5": 988}})
    assert request_for("5", state, {}, low) == ("rc", {"channels": {"5": 2012}})
    assert RcThresholds.from_profile(_emu().profile.to_dict()) == RcThresholds()


def test_a_verb_added_to_the_catalogue_reaches_socket_ctl_and_scenarios(monkeypatch: pytest.MonkeyPatch) -> None:
    """The promise of the catalogue: one entry, and every surface knows the verb."""
    tilt = Command(
        "tilt",
        "lean the robot on its stand",
        (ArgSpec("deg", "number", "pitch", "DEG", -5.0, 5.0, "degrees", required=True),),
        apply=lambda emu, f: (emu.hold(f["deg"]), {"tilted": f["deg"]})[1],
    )
    monkeypatch.setitem(commands.COMMANDS, "tilt", tilt)  # the core's catalogue, and nothing else
    emu = _emu()
    assert handle_request(emu, parse_request(b'{"cmd":"tilt","deg":3}')) == {"ok": True, "tilted": 3.0}
    assert emu.robot.held
    assert (
        handle_request(emu, {"cmd": "tilt", "deg": 9})["error"] == "tilt deg=9: out of range, allowed -5 to 5 degrees"
    )
    assert _ctl_request("tilt", ["2"]) == ("tilt", {"deg": 2.0})
    assert "tilt DEG" in actions.ctl_help()
    step = parse_scenario("[[step]]\ntilt = 4\n", path="s.toml").steps[0]
    assert step.requests == (("tilt", {"deg": 4.0}),)


# ------------------------------------------------------------------ send, numbers and strings over the socket
def _wire_events(emu: Emulator, start: int) -> list[dict[str, Any]]:
    return [e.data for e in emu.outputs[start:] if e.kind == "event"]


@pytest.mark.parametrize("line", ["H\nA", "A\r", "H\r\nA", "\nA", "A\n"])
def test_send_refuses_a_line_with_a_newline_or_return_and_sends_nothing(line: str) -> None:
    emu = _emu()
    emu.run_for(1.5)  # calibrated: an 'A' that got through would start arming
    start, state = len(emu.outputs), emu.board.snapshot()["st"]
    reply = handle_request(emu, {"cmd": "send", "line": line})
    assert reply["ok"] is False
    assert reply["error"].startswith("send: 'line' must be one line, without \\n or \\r, got ")
    emu.run_for(0.6)
    assert [e["ev"] for e in _wire_events(emu, start)] == []  # no command at all, not even an err
    assert emu.board.snapshot()["st"] == state
    with pytest.raises(ControlError, match="must be one line"):
        actions.build_request("send", line=line)  # the pytest handle and the TUI check the same


@pytest.mark.parametrize("text", ["\u20ac", "\u00e9", "C2\u00b2,0", "A\u00ff"])
def test_send_gives_what_the_same_text_typed_into_the_serial_port_gives(text: str) -> None:
    by_socket, by_serial = _emu(), _emu()
    for emu in (by_socket, by_serial):
        emu.run_for(1.5)
    start = len(by_socket.outputs)
    assert handle_request(by_socket, {"cmd": "send", "line": text})["ok"]
    by_socket.run_for(0.1)
    by_serial.feed(text.encode("utf-8") + b"\n")  # what a terminal sends for the typed text
    by_serial.run_for(0.1)
    got = _wire_events(by_socket, start)
    assert got == _wire_events(by_serial, start) == [{"ev": "err", "why": "non_ascii"}]


def test_a_number_too_long_is_refused_plainly() -> None:
    from esp32emu.control.protocol import MAX_INT_DIGITS

    for digits in ("9" * 5000, "-" + "9" * 5000, "1" * (MAX_INT_DIGITS + 1)):
        with pytest.raises(ControlError) as info:
            parse_request(b'{"cmd":"ping","n":' + digits.encode() + b"}")
        message = str(info.value)
        assert message.startswith("number too long: ") and f"allowed at most {MAX_INT_DIGITS}" in message
        assert "set_int_max_str_digits" not in message
    assert parse_request(b'{"cmd":"ping","n":' + b"9" * MAX_INT_DIGITS + b"}")["n"] == int("9" * MAX_INT_DIGITS)
    emu = _emu()
    reply = handle_request(emu, parse_request(b'{"cmd":"hold","deg":' + b"1" * MAX_INT_DIGITS + b"}"))
    assert reply["ok"] is False and "out of range" in reply["error"]  # converts to a float, then refused


def test_fault_params_refuse_strings_as_hold_does() -> None:
    emu = _emu()
    cases = [
        ({"cmd": "hold", "deg": "5"}, "hold deg='5': expected a number, allowed -90 to 90 degrees"),
        ({"cmd": "fault", "name": "imu_noise", "params": {"factor": "5"}}, "imu_noise factor='5': expected a number"),
        ({"cmd": "fault", "name": "battery_sag", "params": {"volts": "4"}}, "battery_sag volts='4': expected a number"),
        ({"cmd": "fault", "name": "gyro_bias", "params": {"dps": True}}, "gyro_bias dps=True: expected a number"),
    ]
    for req, message in cases:
        reply = handle_request(emu, req)
        assert reply["ok"] is False and reply["error"].startswith(message), (req, reply)
    assert emu.faults == {}
    ok = handle_request(emu, {"cmd": "fault", "name": "imu_noise", "params": {"factor": 5}})
    assert ok == {"ok": True, "fault": "imu_noise", "params": {"factor": 5.0}}
