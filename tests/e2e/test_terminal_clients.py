"""picocom, screen and minicom, typed at in a real terminal (tmux): the same checks as every client.

Each program runs the command line README's Clients section gives for it, word for word but
for the port and the baud (and minicom gets the ``C-a u`` the README says to press), driven
with tmux send-keys (Enter sends CR); what the terminal shows is read back (the programs' own
banners and status lines left out). The test names match test_clients.py
(``test_session[picocom]``), so the results read as one client x check table:

- ``test_each_line_starts_at_column_0``: every line the board sends starts at the left edge
  of the terminal, not where the last one ended (the board ends its lines with a bare ``\n``);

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

import contextlib
import itertools
import os
import re
import shlex
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.clients import need, port_holders, screen_json
from tests.e2e.conftest import BoardFactory
from tests.e2e.test_clients import STALL_S, check_session
from tests.e2e.wire import wait_state
from tests.tui.tmux import Tmux

pytestmark = pytest.mark.e2e

README = Path(__file__).resolve().parents[2] / "README.md"
#: The port and baud README's command lines name, replaced by the board's own.
README_PORT, README_BAUD = "/tmp/esp32", "115200"


def readme_clients() -> dict[str, tuple[str, str]]:
    """README's Clients block: program name -> (command line, its comment)."""
    text = README.read_text()
    block = re.search(r"\n## Clients\n.*?```sh\n(.*?)```", text, re.S)
    assert block, "README.md has no Clients section with a sh block"
    lines = {}
    for line in block.group(1).splitlines():
        command, _, comment = line.partition("  # ")
        program = command.split(" && ")[-1].split()[0]  # screen's line writes its rc file first
        lines[program] = (command.strip(), comment.strip())
    return lines


CLIENTS = {name: line for name, line in readme_clients().items() if name in ("picocom", "screen", "minicom")}


def after_start(client: str) -> tuple[str, ...]:
    """The keys README says to press once the program runs (its comment: ``then C-a u``), as tmux names them."""
    m = re.match(r"then C-a (\w)\b", CLIENTS[client][1])
    return ("C-a", m.group(1)) if m else ()


#: Rows a terminal program draws itself (banners, settings, status lines), not the board's.
CHROME = (
    "Welcome to minicom", "OPTIONS:", "Port /", "Press CTRL-A Z", "CTRL-A Z for help", "Add carriage return",
    "picocom v", "Type [C-a] [C-h]", "Terminal ready", "Terminating...", "Thanks for using picocom",
)  # fmt: skip
#: picocom's settings rows (``port is        : /tmp/...``): words, then a colon. A board row
#: never matches: its keys are quoted and it has no spaces.
SETTING_ROW = re.compile(r"[a-z_]+( [a-z_]+)* *:")


def board_text(screen: str) -> str:
    """What the board said, as the terminal shows it: the program's own rows left out."""
    rows = screen.splitlines()
    return "\n".join(r for r in rows if not any(mark in r for mark in CHROME) and not SETTING_ROW.match(r))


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


class ClientTerminal(Tmux):
    """A tmux pane running README's command line for ``client`` on ``link`` at ``baud``.

    screen's sessions get a directory of their own (``SCREENDIR``), so the session name the
    README line uses is this terminal's alone; :meth:`kill` ends the session too (a tmux
    that goes away only detaches screen).
    """

    def __init__(self, client: str, link: str, baud: int) -> None:
        command, _ = CLIENTS[client]
        for tool in (client, "socat") if " socat " in command else (client,):  # screen's filter is socat
            need(tool)
        assert command.count(README_PORT) >= 1 and command.count(README_BAUD) == 1, command
        command = command.replace(README_PORT, shlex.quote(link)).replace(README_BAUD, str(baud))
        self.screendir = tempfile.mkdtemp(prefix="esp32emu-screen-")  # mode 0700, as screen wants
        self.workdir = tempfile.mkdtemp(prefix="esp32emu-client-")  # where the line writes its files
        self.session = m.group(1) if (m := re.search(r"screen -S (\S+)", command)) else None
        super().__init__(f"cd {self.workdir}; export SCREENDIR={self.screendir}; {command}", width=200, height=ROWS)

    def kill(self) -> None:
        super().kill()
        if self.session is not None:
            env = {**os.environ, "SCREENDIR": self.screendir}
            subprocess.run(["screen", "-S", self.session, "-X", "quit"], env=env, capture_output=True, timeout=20)
        shutil.rmtree(self.screendir, ignore_errors=True)
        shutil.rmtree(self.workdir, ignore_errors=True)


def terminal(rboard: BoardHandle, client: str, baud: int = 115200) -> Tmux:
    term = ClientTerminal(client, rboard.link, baud)
    deadline = time.monotonic() + 30
    while not port_holders(rboard.port, exclude=(rboard.proc.pid,)):
        assert time.monotonic() < deadline, f"{client} never opened the port:\n{term.capture()}"
        time.sleep(0.05)
    term.send(*after_start(client))
    return term


def holders(rboard: BoardHandle) -> list[int]:
    pids = port_holders(rboard.port, exclude=(rboard.proc.pid,))
    assert pids, "the terminal program has the port open"
    return pids


def signal_all(pids: list[int], sig: int) -> None:
    """Signal each holder still there: a short-lived one (a helper the client started) may have
    exited since the port's holders were listed; a process that is gone reads nothing."""
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)


# ====================================================================== no staircase
def line_starts(screen: str) -> list[tuple[int, int]]:
    """(row, column) of every board line on the screen: each is one ``{"...`` object."""
    return [(y, m.start()) for y, row in enumerate(screen.splitlines()) for m in re.finditer(r'\{"', row)]


def test_readme_names_the_mapping_each_terminal_needs() -> None:
    assert "--imap lfcrlf" in CLIENTS["picocom"][0]
    assert "socat -u STDIN STDOUT,crlf" in CLIENTS["screen"][0]
    assert after_start("minicom") == ("C-a", "u") and after_start("picocom") == after_start("screen") == ()
    assert "picocom -b 115200 --imap lfcrlf /tmp/esp32" in README.read_text().split("## Clients")[0]  # quick start


@pytest.mark.parametrize("client", sorted(CLIENTS))
def test_each_line_starts_at_column_0(start_board: BoardFactory, client: str) -> None:
    """The board sends events only (nothing before minicom's C-a u); each typed line answers."""
    d = start_board(args=("--telemetry-hz", "0"))
    wait_state(d, lambda s: s["cal"] == 1, timeout=60)
    term = terminal(d, client)
    try:
        for line in ("H", "A", "D", "E", "Z", "A", "H"):  # jetson, arming, armed?, disarmed, estop ...
            type_line(term, line)
            time.sleep(0.25)
        deadline = time.monotonic() + 20
        while len(line_starts(board_text(term.history()))) < 6 and time.monotonic() < deadline:
            time.sleep(0.1)
        screen = board_text(term.history())
    finally:
        term.kill()
    starts = line_starts(screen)
    assert len(starts) >= 6, screen
    assert [col for _, col in starts] == [0] * len(starts), f"lines start mid-row (a staircase):\n{screen}"
    objs, bad = screen_json(screen)
    assert not bad and len(objs) >= 5, (bad[:3], screen)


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
#: screen's README line reads the port through a socat filter; stopped and resumed with it, it
#: showed one line cut short in about 1 run of 3 (README says so), so whole lines across a stall
#: are checked on the terminals that read the port themselves.
STALLED_WHOLE = sorted(c for c in CLIENTS if c != "screen")


@pytest.mark.parametrize("client", STALLED_WHOLE)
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
