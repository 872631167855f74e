"""``esp32emu ctl``: every action, and bad input refused with a message and the board untouched."""

from __future__ import annotations

import json

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.wire import ctl, wait_state

pytestmark = pytest.mark.e2e


@pytest.mark.smoke
def test_state_prints_json(ready_board: BoardHandle) -> None:
    out = ctl(ready_board, "state")
    assert out.returncode == 0
    state = json.loads(out.stdout)
    assert state["st"] == "DISARMED" and state["profile"] == "esp32s3-balance"


@pytest.mark.smoke
def test_actions_change_the_board(ready_board: BoardHandle) -> None:
    b = ready_board
    assert ctl(b, "rc", "up").returncode == 0
    assert ctl(b, "rc", "ch6=1000", "ch2=1800").returncode == 0
    s = wait_state(b, lambda s: s["rc"] == "LIVE" and s["mode"] == "RC")
    assert s["rc_channels"][5] == 1000
    assert ctl(b, "rc", "down").returncode == 0
    assert ctl(b, "hold", "5").returncode == 0
    assert wait_state(b, lambda s: abs(s["robot"]["pitch"] - 5.0) < 0.01)["robot"]["held"] is True
    assert ctl(b, "release").returncode == 0
    assert ctl(b, "push", "0.5").returncode == 0
    assert ctl(b, "fault", "battery_sag", "volts=4").returncode == 0
    assert wait_state(b, lambda s: "battery_sag" in s["faults"])["faults"]["battery_sag"]["volts"] == 4.0
    assert ctl(b, "clear", "battery_sag").returncode == 0
    assert ctl(b, "send", "H").returncode == 0
    # the link is active for 500 ms of board time after the H, which a ctl process exiting on
    # a loaded machine can outlast: the event says it happened, whenever this test looks
    assert b.wait_for("jetson", link="active", timeout=10) == {"ev": "jetson", "link": "active"}
    boots = b.state()["boots"]
    assert ctl(b, "reset").returncode == 0
    assert b.state()["boots"] == boots + 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("fault", "warp_drive"), "unknown fault"),
        (("fault", "imu_noise", "factor=lots"), "expected a number"),
        (("fault", "imu_noise", "factor=-1"), "allowed 0 to 1000"),
        (("fault", "serial_drop", "direction=up"), "allowed rx | tx | both"),
        (("fault", "imu_noise", "colour=red"), "no parameter"),
        (("fault", "imu_noise", "factor"), "key=value"),
        (("rc", "ch5=3000"), "allowed 988 to 2012"),
        (("rc", "ch17=1500"), "ch1 to ch16"),
        (("rc", "ch5=high"), "whole microseconds"),
        (("push", "hard"), "expected a number"),
        (("hold", "120"), "allowed -90 to 90"),
        (("clear", "nothing"), "unknown fault"),
        (("teleport",), "unknown action"),
        (("reset", "hard"), "allowed software | poweron | usb"),
    ],
)
def test_bad_input_is_refused_and_changes_nothing(
    ready_board: BoardHandle, args: tuple[str, ...], message: str
) -> None:
    before = ready_board.state()
    out = ctl(ready_board, *args)
    assert out.returncode != 0
    assert message in out.stderr
    after = ready_board.state()
    for key in ("st", "es", "faults", "rc_tx_channels", "boots", "rc_up"):
        assert after[key] == before[key], key
    assert after["robot"]["held"] == before["robot"]["held"]


def test_ctl_without_a_daemon_says_so(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "esp32emu", "ctl", "--control", str(tmp_path / "none.sock"), "state"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert out.returncode == 1 and "cannot reach esp32emu" in out.stderr


def test_malformed_control_requests_get_error_replies(ready_board: BoardHandle) -> None:
    import socket

    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5)
    s.connect(ready_board.control_path)
    try:
        s.sendall(b'not json\n{"cmd": 5}\n{"cmd":"warp"}\n{"cmd":"ping"}\n')
        buf = b""
        while buf.count(b"\n") < 4:
            buf += s.recv(4096)
        replies = [json.loads(x) for x in buf.splitlines()]
        assert [r["ok"] for r in replies] == [False, False, False, True]
        assert "unknown cmd" in replies[2]["error"]
    finally:
        s.close()
    assert ready_board.state()["st"] == "DISARMED"


@pytest.mark.parametrize("text", ["\u20ac", "\u00e9"])
def test_ctl_send_gives_the_err_the_same_bytes_on_the_pty_give(ready_board: BoardHandle, text: str) -> None:
    b = ready_board
    assert ctl(b, "send", text).returncode == 0
    by_ctl = b.wait_for("err")
    with b.serial() as ser:
        ser.write(text.encode("utf-8") + b"\n")  # what a terminal sends for the typed text
        by_pty = b.wait_for("err")
    assert by_ctl["why"] == by_pty["why"] == "non_ascii"


def test_a_send_of_two_lines_is_refused_over_the_socket_and_arms_nothing(ready_board: BoardHandle) -> None:
    import socket

    b = ready_board
    before = b.state()
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5)
    s.connect(b.control_path)
    try:
        s.sendall(
            b'{"cmd":"send","line":"H\\nA"}\n{"cmd":"send","line":"A\\r"}\n'
            b'{"cmd":"ping","n":' + b"9" * 5000 + b"}\n"
            b'{"cmd":"fault","name":"imu_noise","params":{"factor":"5"}}\n{"cmd":"ping"}\n'
        )
        buf = b""
        while buf.count(b"\n") < 5:
            buf += s.recv(4096)
    finally:
        s.close()
    replies = [json.loads(x) for x in buf.splitlines()]
    assert [r["ok"] for r in replies] == [False, False, False, False, True]
    assert "must be one line, without \\n or \\r" in replies[0]["error"]
    assert "must be one line" in replies[1]["error"]
    assert replies[2]["error"] == "number too long: 5000 digits, allowed at most 64"
    assert replies[3]["error"].startswith("imu_noise factor='5': expected a number")
    after = b.state()
    for key in ("st", "jet", "faults", "boots"):
        assert after[key] == before[key], key
    assert b.events_named("arming") == [] and b.events_named("err") == []
