"""picocom, screen and minicom, typed at in a real terminal (tmux): the same four checks as every client.

The README tells people to try the board with ``picocom -b 115200 /tmp/esp32``; this drives
exactly that (and ``screen``, and ``minicom -o -w``: no modem init, wrap long lines) with tmux
send-keys (Enter sends CR), and reads what the terminal shows (minicom's welcome banner and
status line left out). The test names match test_clients.py (``test_session[picocom]``), so the
results read as one client x check table:

- ``test_session``: H, A -> armed about 500 ms later, C, E, Z, D, typed; the events and the
  hold are read off the screen;
- ``test_reopen_no_stale_line``: the program is frozen (SIGSTOP: it reads nothing), the board
  answers an E and a Z sent over the control socket into its unread queue, the program is
  killed without reading them, and a fresh one started in a fresh terminal must not show them;
- ``test_stall_then_read_whole_lines``: the program is frozen for 5 s while telemetry
  overflows the pty, then resumes: every line on the screen is whole, the dropped ones counted;
- ``test_wrong_baud``: at 9600 the screen shows garbage, the board stays safe, the daemon's
  stderr names both rates.
"""

from __future__ import annotations

import itertools
import os
import signal
import time

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.clients import need, port_holders, screen_json
from tests.e2e.conftest import BoardFactory
from tests.e2e.test_clients import STALL_S, check_session
from tests.e2e.wire import wait_state
from tests.tui.tmux import Tmux

pytestmark = pytest.mark.e2e

CLIENTS = {
    "picocom": lambda link, baud: f"{need('picocom')} -q -b {baud} {link}",
    "screen": lambda link, baud: f"{need('screen')} {link} {baud}",
    "minicom": lambda link, baud: f"{need('minicom')} -o -w -b {baud} -D {link}",
}
#: Rows a terminal program draws itself (minicom's banner and status line), not the board's.
CHROME = ("Welcome to minicom", "OPTIONS:", "Port /", "Press CTRL-A Z", "CTRL-A Z for help")


def board_text(screen: str) -> str:
    """What the board said, as the terminal shows it: the program's own rows left out."""
    return "\n".join(row for row in screen.splitlines() if not any(mark in row for mark in CHROME))


#: Rows enough to keep every line of a check on screen (screen keeps no tmux history).
ROWS = 400


@pytest.fixture
def rboard(start_board: BoardFactory) -> BoardHandle:
    d = start_board()
    wait_state(d, lambda s: s["cal"] == 1, timeout=60)
    return d


def type_line(term: Tmux, text: str) -> None:
    term.run("send-keys", "-t", "t", "-l", text)
    term.send("Enter")


def terminal(rboard: BoardHandle, client: str, baud: int = 115200) -> Tmux:
    term = Tmux(CLIENTS[client](rboard.link, baud), width=200, height=ROWS)
    deadline = time.monotonic() + 30
    while not port_holders(rboard.port, exclude=(rboard.proc.pid,)):
        assert time.monotonic() < deadline, f"{client} never opened the port:\n{term.capture()}"
        time.sleep(0.05)
    return term


def holders(rboard: BoardHandle) -> list[int]:
    pids = port_holders(rboard.port, exclude=(rboard.proc.pid,))
    assert pids, "the terminal program has the port open"
    return pids


def signal_all(pids: list[int], sig: int) -> None:
    for pid in pids:
        os.kill(pid, sig)


# ====================================================================== the session
@pytest.mark.parametrize("client", sorted(CLIENTS))
def test_session(rboard: BoardHandle, client: str) -> None:
    term = terminal(rboard, client)
    try:
        term.wait_for(r'"st":"DISARMED"', timeout=30)  # telemetry scrolls by
        type_line(term, "H")
        type_line(term, "A")
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and rboard.state()["st"] != "ARMED":
            type_line(term, "H")  # a person keeping the link alive
            time.sleep(0.15)
        assert rboard.state()["st"] == "ARMED"
        type_line(term, "C200,0")
        time.sleep(0.2)
        type_line(term, "E")
        wait_state(rboard, lambda s: s["es"] == 1, timeout=10)
        type_line(term, "Z")
        wait_state(rboard, lambda s: s["es"] == 0, timeout=10)
        type_line(term, "D")
        wait_state(rboard, lambda s: s["st"] == "DISARMED", timeout=10)
        time.sleep(0.3)
        objs, bad = screen_json(board_text(term.history()))
        assert not bad, bad[:3]
        check_session(objs)  # what the person saw: the events, the 500 ms hold, the drive
        assert rboard.state()["serial"]["err_suppressed"] == 0
    finally:
        term.kill()


# ====================================================================== no stale lines
@pytest.mark.parametrize("client", sorted(CLIENTS))
def test_reopen_no_stale_line(rboard: BoardHandle, client: str) -> None:
    first = terminal(rboard, client)
    try:
        first.wait_for(r'"st":"DISARMED"', timeout=30)
        pids = holders(rboard)
        signal_all(pids, signal.SIGSTOP)  # it reads nothing from now on
        time.sleep(0.3)
        before = rboard.state()["serial"]
        rboard.request("send", line="E")
        wait_state(rboard, lambda s: s["es"] == 1, timeout=10)
        rboard.request("send", line="Z")
        wait_state(rboard, lambda s: s["es"] == 0, timeout=10)
        time.sleep(0.3)
        after = rboard.state()["serial"]
        # the replies went into the program's queue (not dropped): the check below can fail
        assert after["tx_stall_lines"] == before["tx_stall_lines"] and after["connected"] is True
        assert after["tx_lines"] > before["tx_lines"]
        shown, _ = screen_json(board_text(first.history()))
        assert not [o for o in shown if "ev" in o], "the frozen program read nothing of it"
        signal_all(pids, signal.SIGKILL)  # quits without reading what waits for it
        wait_state(rboard, lambda s: not s["serial"]["connected"], timeout=15)
    finally:
        first.kill()
    time.sleep(1.0)
    t_open = rboard.state()["t"]
    second = terminal(rboard, client)
    try:
        second.wait_for(r'"st":"DISARMED"', timeout=30)
        time.sleep(0.5)
        screen = board_text(second.history())
    finally:
        second.kill()
    objs, bad = screen_json(screen)  # a line may wrap anywhere: look at the parsed lines, not the text
    assert not bad and objs, (bad[:3], screen[-500:])
    stale = [o for o in objs if o.get("ev") in ("estop", "estop_cleared")]
    assert not stale, f"a reply from the previous session reached the next one: {stale}"
    assert all(o["t"] >= t_open - 30 for o in objs if "t" in o), [o.get("t") for o in objs][:5]


# ====================================================================== whole lines only
@pytest.mark.parametrize("client", sorted(CLIENTS))
def test_stall_then_read_whole_lines(rboard: BoardHandle, client: str) -> None:
    term = terminal(rboard, client)
    try:
        term.wait_for(r'"st":"DISARMED"', timeout=30)
        pids = holders(rboard)
        before = rboard.state()["serial"]
        signal_all(pids, signal.SIGSTOP)
        time.sleep(STALL_S)  # ~40 KB of telemetry against a ~20 KB pty
        signal_all(pids, signal.SIGCONT)
        after = rboard.state()["serial"]
        deadline = time.monotonic() + 30
        while True:  # the queued burst, then live telemetry after the gap the drops left
            objs, bad = screen_json(board_text(term.history()))
            ts = [o["t"] for o in objs if "st" in o]
            gaps = [b - a for a, b in itertools.pairwise(ts) if b - a > 100]
            if bad or (gaps and len(ts) > 50) or time.monotonic() > deadline:
                break
            time.sleep(0.2)
    finally:
        term.kill()
    assert not bad, bad[:3]
    dropped = after["tx_stall_lines"] - before["tx_stall_lines"]
    assert dropped > 0, "the stall overflowed the pty: lines were dropped, whole, and counted"
    assert ts == sorted(ts) and len(ts) > 50
    assert gaps, "the dropped lines are a gap in the telemetry on screen (the burst before it is whole)"


# ====================================================================== wrong baud
@pytest.mark.parametrize("client", sorted(CLIENTS))
def test_wrong_baud(rboard: BoardHandle, client: str) -> None:
    term = terminal(rboard, client, 9600)
    try:
        wait_state(rboard, lambda s: s["serial"]["client_baud"] == 9600, timeout=30)
        for _ in range(5):
            type_line(term, "H")
            type_line(term, "A")
            time.sleep(0.1)
        time.sleep(0.5)
        s = rboard.state()
        assert s["st"] == "DISARMED" and s["jet"] == 0
        assert s["serial"]["baud_mismatch"] is True
        screen = board_text(term.capture())
        assert '"st":' not in screen and screen.strip(), "garbage on screen, no telemetry"
        deadline = time.monotonic() + 10
        err = ""
        while "9600" not in err and time.monotonic() < deadline:
            err = rboard.stderr_text()  # the whole daemon's life: startup says nothing of 9600
            time.sleep(0.05)
        notes = [line for line in err.splitlines() if "9600" in line]
        assert len(notes) == 1 and "115200" in notes[0], err
    finally:
        term.kill()
