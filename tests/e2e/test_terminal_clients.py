"""picocom and screen, typed at in a real terminal (tmux): Enter sends CR, and the board obeys.

The README tells people to try the board with ``picocom -b 115200 /tmp/esp32``; this drives
exactly that (and ``screen``) with tmux send-keys, and checks what the board did over the
control socket. A wrong baud is named on the daemon's stderr.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.clients import need, read_stderr
from tests.e2e.daemon import Daemon
from tests.tui.tmux import Tmux

pytestmark = pytest.mark.e2e

CLIENTS = {
    "picocom": lambda link, baud: f"{need('picocom')} -q -b {baud} {link}",
    "screen": lambda link, baud: f"{need('screen')} {link} {baud}",
}


@pytest.fixture
def rboard(tmp_path: Path) -> Iterator[Daemon]:
    d = Daemon(tmp_path)
    d.wait_state(lambda s: s["cal"] == 1)
    yield d
    d.stop()


def type_line(term: Tmux, text: str) -> None:
    term.run("send-keys", "-t", "t", "-l", text)
    term.send("Enter")


@pytest.mark.parametrize("client", sorted(CLIENTS))
def test_terminal_session_typed_by_hand(rboard: Daemon, client: str) -> None:
    term = Tmux(CLIENTS[client](rboard.link, 115200), width=200, height=40)
    try:
        term.wait_for(r'"st":"DISARMED"', timeout=15)  # telemetry scrolls by
        type_line(term, "H")
        type_line(term, "A")
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and rboard.state()["st"] != "ARMED":
            type_line(term, "H")  # a person keeping the link alive
            time.sleep(0.15)
        assert rboard.state()["st"] == "ARMED"
        type_line(term, "E")
        rboard.wait_state(lambda s: s["es"] == 1, timeout=5)
        type_line(term, "Z")
        rboard.wait_state(lambda s: s["es"] == 0, timeout=5)
        type_line(term, "D")
        rboard.wait_state(lambda s: s["st"] == "DISARMED", timeout=5)
        assert rboard.state()["serial"]["err_suppressed"] == 0
    finally:
        term.kill()


@pytest.mark.parametrize("client", sorted(CLIENTS))
def test_terminal_at_the_wrong_baud_is_named_and_the_board_stays_safe(rboard: Daemon, client: str) -> None:
    read_stderr(rboard.proc)
    term = Tmux(CLIENTS[client](rboard.link, 9600), width=200, height=40)
    try:
        rboard.wait_state(lambda s: s["serial"]["client_baud"] == 9600, timeout=15)
        for _ in range(5):
            type_line(term, "H")
            type_line(term, "A")
            time.sleep(0.1)
        time.sleep(0.5)
        s = rboard.state()
        assert s["st"] == "DISARMED" and s["jet"] == 0
        assert s["serial"]["baud_mismatch"] is True
        assert '"st":' not in term.capture()  # garbage on screen, no telemetry
        deadline = time.monotonic() + 5
        err = ""
        while "9600" not in err and time.monotonic() < deadline:
            err += read_stderr(rboard.proc)
            time.sleep(0.05)
        assert any("9600" in line and "115200" in line for line in err.splitlines()), err
    finally:
        term.kill()
