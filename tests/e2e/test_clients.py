"""Clients nobody here wrote, against the real daemon: the port behaves like /dev/esp32 for all.

Every client gets the same four checks, one test function each, parametrized by client so the
results read as a client x check table (``test_session[socat]``, ``test_wrong_baud[c]``;
``stress/client_table.py`` prints it; picocom and screen are in test_terminal_clients.py):

- ``test_session``: H, A -> armed about 500 ms later (the hold, in board time), C, E, Z, D;
- ``test_reopen_no_stale_line``: a client leaves E/Z replies unread and closes; the next
  opener (which may not flush on open) reads nothing from before it opened;
- ``test_stall_then_read_whole_lines``: a client stops reading for 5 s while telemetry
  overflows the pty, then reads: only whole lines, and the daemon counted the dropped ones;
- ``test_wrong_baud``: the client at 9600 against the board's 115200 gets garbage, the board
  obeys none of it, and the daemon's stderr names both rates once.

Clients: a plain C termios program (what a C++ ROS node does: no flush on open), socat,
pyserial (flushes on open), pyserial-asyncio, and pyserial's ``socket://`` and ``rfc2217://``
URLs (the session; ``socket://`` carries no baud).
"""

from __future__ import annotations

import asyncio
import json
import os
import select
import signal
import subprocess
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import pytest
import serial

from esp32emu.testing import BoardHandle
from tests.e2e.clients import build_termios_client, json_lines, need, port_holders, run_c
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import JetsonPort, ev, lines, missing_lines, open_port, tel, wait_line, wait_state

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def cclient(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_termios_client(tmp_path_factory.mktemp("cc"))


@pytest.fixture
def rboard(start_board: BoardFactory) -> BoardHandle:
    d = start_board()
    wait_state(d, lambda s: s["cal"] == 1, timeout=60)
    return d


def session_steps() -> list[str]:
    beat = ["w:H", "r:150"]
    # The drive lasts 450 ms (a C counts for 200 ms, repeated with a heartbeat every 150 ms): a
    # host that stalls the daemon past its 100 ms bound decodes what arrived meanwhile at once,
    # so one C and the E that followed 150 ms later could act in the same step, leaving no
    # telemetry line that shows the drive.
    drive = ["w:H", "w:C200,0", "r:150"] * 3
    return ["w:H", "w:A", "r:150", *beat * 5, *drive, "w:E", "r:150", "w:Z", "r:150", "w:D", "r:300"]


def check_session(objs: list[dict[str, Any]]) -> None:
    evs = [o["ev"] for o in objs if "ev" in o]
    for name in ("arming", "armed", "estop", "estop_cleared", "disarmed"):
        assert name in evs, evs
    assert evs.index("arming") < evs.index("armed") < evs.index("estop") < evs.index("estop_cleared")
    tels = [o for o in objs if "st" in o]
    t_arming = next(o["t"] for o in tels if o["st"] == "ARMING")
    t_armed = next(o["t"] for o in tels if o["st"] == "ARMED")
    assert isinstance(t_arming, int) and isinstance(t_armed, int)
    assert 400 <= t_armed - t_arming <= 650  # the 500 ms hold, in board time
    assert any(o.get("st") == "ARMED" and o.get("spd", 0) != 0 for o in tels), "C drove while armed"


def run_steps(port: Any, steps: list[str]) -> bytes:
    """The C client's step language on a pyserial-like port (``write``/``read`` with a timeout)."""
    out = b""
    for step in steps:
        kind, arg = step.split(":", 1)
        if kind == "w":
            port.write(arg.encode() + b"\n")
        elif kind == "r":
            end = time.monotonic() + float(arg) / 1000
            while time.monotonic() < end:
                out += port.read(4096)
        elif kind == "s":
            time.sleep(float(arg) / 1000)
    return out


class SocatStdio:
    """``socat STDIO PORT,raw,echo=0,bBAUD``: we write its stdin and read its stdout."""

    def __init__(self, link: str, baud: int = 115200, *, unidirectional_out: bool = False) -> None:
        socat = need("socat")
        target = f"{link},raw,echo=0,b{baud}"
        argv = [socat, "-u", target, "STDOUT"] if unidirectional_out else [socat, "STDIO", target]
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        assert self.proc.stdout is not None
        os.set_blocking(self.proc.stdout.fileno(), False)
        self.out = b""
        # started and set up (socat sets raw mode and the baud right after its open): a loaded
        # machine may take a while to get there
        deadline = time.monotonic() + 30
        while self.proc.pid not in port_holders(link):
            assert self.proc.poll() is None and time.monotonic() < deadline, "socat never opened the port"
            time.sleep(0.02)

    def write(self, data: bytes) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(data)
        self.proc.stdin.flush()

    def read(self, n: int) -> bytes:
        assert self.proc.stdout is not None
        if select.select([self.proc.stdout], [], [], 0.05)[0]:
            try:
                return os.read(self.proc.stdout.fileno(), n)
            except BlockingIOError:
                return b""
        return b""

    def close(self) -> bytes:
        """Stop socat (it keeps reading a tty after its stdin ends); what it printed meanwhile."""
        self.proc.terminate()
        rest, _ = self.proc.communicate(timeout=15)
        return rest or b""


def _url_daemon(start_board: BoardFactory, scheme: str) -> tuple[BoardHandle, str]:
    d = start_board(args=("--tcp" if scheme == "socket" else "--rfc2217", "127.0.0.1:0"))
    url = d.url
    assert url is not None and url.startswith(f"{scheme}://"), url
    wait_state(d, lambda s: s["cal"] == 1, timeout=60)
    return d, url


# ====================================================================== the session
def _session_c(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    out = run_c(request.getfixturevalue("cclient"), rboard.link, 115200, *session_steps())
    objs, bad = json_lines(out)
    assert not bad, bad[:3]
    check_session(objs)


def _session_socat(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    socat = SocatStdio(rboard.link)
    try:
        out = run_steps(socat, session_steps())
    finally:
        out += socat.close()
    objs, bad = json_lines(out)
    assert not bad, bad[:3]
    check_session(objs)


def _session_pyserial(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    with serial.Serial(rboard.link, 115200, timeout=0.05) as port:
        out = run_steps(port, session_steps())
    objs, bad = json_lines(out)
    assert not bad, bad[:3]
    check_session(objs)


def _session_url(scheme: str) -> Callable[[Any, pytest.FixtureRequest], None]:
    def session(rboard: None, request: pytest.FixtureRequest) -> None:
        d, url = _url_daemon(request.getfixturevalue("start_board"), scheme)
        try:
            with serial.serial_for_url(url, baudrate=115200, timeout=0.05) as net, open_port(d) as local:
                out = run_steps(net, session_steps())
                assert b'"st":"DISARMED"' in local.read(65536), "the pty client is served beside it"
        finally:
            d.stop()
        objs, bad = json_lines(_after_open_artefact(scheme, out))
        assert not bad, bad[:3]
        check_session(objs)

    return session


def _after_open_artefact(scheme: str, out: bytes) -> bytes:
    """What a URL client read, less pyserial's own rfc2217 artefact at open.

    pyserial's rfc2217 client ends ``open()`` by emptying its own queue, byte by byte, while
    its reader thread is still filling it: what it reads first can start in the middle of a
    line the board sent whole. That one leading piece is dropped; the rest must be whole.
    """
    if scheme == "rfc2217" and not out.startswith(b"{"):
        return out.partition(b"\n")[2]
    return out


async def _asyncio_steps(reader: Any, writer: Any, steps: Iterable[str]) -> bytes:
    """``run_steps`` for a pyserial-asyncio stream pair: ``w:LINE`` writes, ``r:MS`` reads; closes the writer."""
    out = b""
    try:
        for step in steps:
            kind, arg = step.split(":", 1)
            if kind == "w":
                writer.write(arg.encode() + b"\n")
                continue
            end = time.monotonic() + float(arg) / 1000
            while (left := end - time.monotonic()) > 0:
                try:
                    out += await asyncio.wait_for(reader.read(4096), left)
                except asyncio.TimeoutError:
                    break
    finally:
        writer.close()
    return out


def _session_asyncio(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    import serial_asyncio

    async def session() -> bytes:
        reader, writer = await serial_asyncio.open_serial_connection(url=rboard.link, baudrate=115200)
        return await _asyncio_steps(reader, writer, session_steps())

    objs, bad = json_lines(asyncio.run(session()))
    assert not bad, bad[:3]
    check_session(objs)


SESSIONS: dict[str, Callable[[Any, pytest.FixtureRequest], None]] = {
    "c": _session_c,
    "socat": _session_socat,
    "pyserial": _session_pyserial,
    "pyserial-asyncio": _session_asyncio,
    "socket": _session_url("socket"),
    "rfc2217": _session_url("rfc2217"),
}


#: Clients served by a daemon of their own (a network transport beside the pty).
OWN_DAEMON = ("socket", "rfc2217")


@pytest.mark.smoke
@pytest.mark.parametrize("client", list(SESSIONS))
def test_session(client: str, request: pytest.FixtureRequest) -> None:
    board = None if client in OWN_DAEMON else request.getfixturevalue("rboard")
    SESSIONS[client](board, request)


def test_pyserial_session_with_cr_line_endings(rboard: BoardHandle) -> None:
    """Enter in a terminal program sends CR: the board takes it as a line ending."""
    with open_port(rboard) as port:
        port.write(b"H\rA\r")
        wait_line(port, ev("arming"), keepalive=b"H\r")
        wait_line(port, ev("armed"), keepalive=b"H\r")
        port.write(b"C100,0\r\nE\r")
        wait_line(port, ev("estop"), keepalive=b"H\r")
        port.write(b"Z\r")
        wait_line(port, ev("estop_cleared"), keepalive=b"H\r")
    assert rboard.state()["serial"]["rx_bytes"] > 0


# ====================================================================== no stale lines
STALE_EVENTS = ("estop", "estop_cleared", "jetson")


def _check_no_stale(objs: list[dict[str, Any]], t_open: int) -> None:
    assert objs, "the reopened client hears the board"
    assert not [o for o in objs if o.get("ev") in STALE_EVENTS], objs[:5]
    assert all(o["t"] >= t_open - 30 for o in objs if "t" in o), [o.get("t") for o in objs][:5]


def _left_unread(rboard: BoardHandle) -> None:
    """The first session's E and Z reached the board (their replies were left unread).

    Waited for, not read once: the client has exited, but on a loaded machine the kernel may
    not yet have moved its bytes from the slave to the master, where the board reads them.
    """
    wait_state(rboard, lambda s: s["es"] == 0 and s["serial"]["rx_bytes"] >= 4, timeout=20)


def _reopen_c(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    cclient = request.getfixturevalue("cclient")
    run_c(cclient, rboard.link, 115200, "w:H", "w:E", "w:Z", "s:300")  # reads nothing
    _left_unread(rboard)
    time.sleep(1.0)
    t_open = rboard.state()["t"]
    objs, bad = json_lines(run_c(cclient, rboard.link, 115200, "r:300"))
    assert not bad
    _check_no_stale(objs, t_open)


def _reopen_socat(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    socat = need("socat")
    subprocess.run(
        [socat, "-u", "STDIN", f"{rboard.link},raw,echo=0,b115200"], input=b"H\nE\nZ\n", timeout=20, check=True
    )  # fmt: skip
    _left_unread(rboard)
    time.sleep(1.0)
    t_open = rboard.state()["t"]
    reader = SocatStdio(rboard.link, unidirectional_out=True)
    time.sleep(0.5)
    objs, _ = json_lines(reader.close())
    _check_no_stale(objs, t_open)


def _reopen_pyserial(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    with serial.Serial(rboard.link, 115200, timeout=0.05) as port:
        port.write(b"H\nE\nZ\n")
        time.sleep(0.3)  # replies and telemetry pile up unread
    _left_unread(rboard)
    time.sleep(1.0)
    t_open = rboard.state()["t"]
    with serial.Serial(rboard.link, 115200, timeout=0.05) as port:
        out = run_steps(port, ["r:300"])
    objs, bad = json_lines(out)
    assert not bad
    _check_no_stale(objs, t_open)


def _reopen_asyncio(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    import serial_asyncio

    async def one(write: bytes, read_s: float) -> bytes:
        reader, writer = await serial_asyncio.open_serial_connection(url=rboard.link, baudrate=115200)
        out = b""
        try:
            writer.write(write)
            end = time.monotonic() + read_s
            while read_s and (left := end - time.monotonic()) > 0:
                try:
                    out += await asyncio.wait_for(reader.read(4096), left)
                except asyncio.TimeoutError:
                    break
            if not read_s:
                await asyncio.sleep(0.3)  # replies pile up in the port, unread
        finally:
            writer.close()
        return out

    asyncio.run(one(b"H\nE\nZ\n", 0))
    _left_unread(rboard)
    time.sleep(1.0)
    t_open = rboard.state()["t"]
    objs, bad = json_lines(asyncio.run(one(b"", 0.3)))
    assert not bad
    _check_no_stale(objs, t_open)


def _reopen_url(scheme: str) -> Callable[[Any, pytest.FixtureRequest], None]:
    """A network client leaves E/Z replies unread in its socket, disconnects, and connects again."""

    def reopen(rboard: None, request: pytest.FixtureRequest) -> None:
        d, url = _url_daemon(request.getfixturevalue("start_board"), scheme)
        try:
            with serial.serial_for_url(url, baudrate=115200, timeout=0.05) as net:
                net.write(b"H\nE\nZ\n")
                time.sleep(0.5)
            _left_unread(d)
            time.sleep(1.0)
            t_open = d.state()["t"]
            with serial.serial_for_url(url, baudrate=115200, timeout=0.05) as net:
                out = run_steps(net, ["r:300"])
        finally:
            d.stop()
        objs, bad = json_lines(_after_open_artefact(scheme, out))
        assert not bad
        _check_no_stale(objs, t_open)

    return reopen


REOPENS: dict[str, Callable[[Any, pytest.FixtureRequest], None]] = {
    "c": _reopen_c,
    "socat": _reopen_socat,
    "pyserial": _reopen_pyserial,
    "pyserial-asyncio": _reopen_asyncio,
    "socket": _reopen_url("socket"),
    "rfc2217": _reopen_url("rfc2217"),
}


@pytest.mark.parametrize("client", list(REOPENS))
def test_reopen_no_stale_line(client: str, request: pytest.FixtureRequest) -> None:
    board = None if client in OWN_DAEMON else request.getfixturevalue("rboard")
    REOPENS[client](board, request)


def test_raw_open_after_a_pyserial_session_sees_nothing_from_before(rboard: BoardHandle) -> None:
    with open_port(rboard) as port:
        port.write(b"E\nZ\n")
        time.sleep(0.3)  # replies and telemetry pile up unread
    time.sleep(1.0)
    fd = os.open(rboard.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        try:
            waiting = os.read(fd, 65536)
        except BlockingIOError:
            waiting = b""
    finally:
        os.close(fd)
    assert waiting == b""


def test_short_seeded_reopen_stress(rboard: BoardHandle) -> None:
    """The by-hand stress (stress/reopen_cycles.py), short: stale and torn lines, fds, RSS."""
    from stress._rig import Rig
    from stress.reopen_cycles import run

    rig = Rig.__new__(Rig)  # reuse this test's daemon
    rig.proc, rig.port, rig.control = rboard.proc, rboard.port, rboard.control_path
    rep = run(80, seed=7, rig=rig, gaps_ms=(0.0, 300.0))
    assert rep.raw_sessions > 20 and rep.pyserial_sessions > 20
    assert rep.torn_lines == 0
    # stale bytes are only possible when a client reopens before the daemon has seen the
    # last close (a millisecond or two on an idle machine); after a real pause there are none
    assert "after_300ms" not in rep.by_gap, rep.by_gap
    assert rep.fds[-1] <= rep.fds[0] + 1


# ====================================================================== whole lines only
#: How long a stalled client reads nothing: telemetry (~8 KB/s) overflows the pty's ~20 KB.
STALL_S = 5.0


def _check_stall(rboard: BoardHandle, before: dict[str, Any], out: bytes) -> None:
    after = rboard.state()["serial"]
    objs, bad = json_lines(out)
    assert not bad, bad[:3]
    assert len(objs) > 50, len(objs)
    dropped = after["tx_stall_lines"] - before["tx_stall_lines"]
    assert dropped > 0, "the stall overflowed the pty: lines were dropped, whole, and counted"
    assert after["tx_overflow_lines"] - before["tx_overflow_lines"] == dropped


def _stall_c(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    before = rboard.state()["serial"]
    out = run_c(request.getfixturevalue("cclient"), rboard.link, 115200, "r:100", f"s:{STALL_S * 1000:.0f}", "r:800")
    _check_stall(rboard, before, out)


def _stall_socat(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    before = rboard.state()["serial"]
    socat = SocatStdio(rboard.link, unidirectional_out=True)
    try:
        out = run_steps(socat, ["r:300"])
        socat.proc.send_signal(signal.SIGSTOP)  # socat reads nothing for a while
        time.sleep(STALL_S)
        socat.proc.send_signal(signal.SIGCONT)
        out += run_steps(socat, ["r:1000"])
    finally:
        out += socat.close()
    _check_stall(rboard, before, out)


def _stall_pyserial(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    before = rboard.state()["serial"]
    with serial.Serial(rboard.link, 115200, timeout=0.05) as port:
        out = run_steps(port, ["r:100", f"s:{STALL_S * 1000:.0f}", "r:800"])
    _check_stall(rboard, before, out)


STALLS = {"c": _stall_c, "socat": _stall_socat, "pyserial": _stall_pyserial}


@pytest.mark.parametrize("client", list(STALLS))
def test_stall_then_read_whole_lines(rboard: BoardHandle, client: str, request: pytest.FixtureRequest) -> None:
    STALLS[client](rboard, request)


@pytest.mark.parametrize("pace", [False, True])
def test_slow_reader_loses_whole_lines_counted_exactly(pace: bool) -> None:
    from stress.slow_reader import run

    rep = run(5.0, pace=pace, chunk=128, quiet_s=2.0)  # ~1.3 KB/s against ~8 KB/s of telemetry
    assert rep.torn == 0
    assert rep.stall_dropped > 0
    assert rep.released == rep.received + rep.stall_dropped, rep


# ====================================================================== wrong baud
WRONG_STEPS = ["r:200"] + ["w:H", "w:A", "r:100"] * 5


def while_at_9600(rboard: BoardHandle) -> dict[str, Any]:
    """The state once the daemon has seen the client's 9600 (from termios, when its bytes arrive)."""
    return wait_state(rboard, lambda s: s["serial"]["client_baud"] == 9600, timeout=30)


def check_wrong_baud(rboard: BoardHandle, out: bytes, seen: dict[str, Any] | None = None) -> None:
    """Garbage on the wire, a safe board, and one stderr line naming both rates.

    ``seen``: the state taken while the client was still open, for a client that puts the
    tty's settings back before it closes (socat restores the baud it found).
    """
    # lines sent before the client's baud took effect (between open() and tcsetattr(), or before
    # an RFC 2217 client's SET-BAUDRATE) arrive whole, as on a real tty
    while out.startswith(b'{"') and b"\n" in out:
        out = out.split(b"\n", 1)[1]
    assert out and b'{"t":' not in out  # garbage, as on a real UART
    # the daemon learns a client's baud from termios when its bytes arrive: patient on a loaded machine
    s = seen or wait_state(rboard, lambda s: s["serial"]["last_client_baud"] == 9600, timeout=30)
    assert s["st"] == "DISARMED" and s["jet"] == 0  # nothing the garbage said was obeyed
    assert s["serial"]["baud_mismatch"] is True
    deadline = time.monotonic() + 10
    err = ""
    while "9600" not in err and time.monotonic() < deadline:
        err = rboard.stderr_text()  # the whole daemon's life: startup says nothing of 9600
        time.sleep(0.05)
    notes = [line for line in err.splitlines() if "9600" in line]
    assert len(notes) == 1 and "115200" in notes[0], err  # once per change, naming both


def _baud_c(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    check_wrong_baud(rboard, run_c(request.getfixturevalue("cclient"), rboard.link, 9600, *WRONG_STEPS))


def _baud_socat(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    socat = SocatStdio(rboard.link, 9600)
    try:
        out = run_steps(socat, [*WRONG_STEPS, "r:200"])
        seen = while_at_9600(rboard)  # socat is still open: taken before it restores the old baud
    finally:
        out += socat.close()
    check_wrong_baud(rboard, out, seen)


def _baud_pyserial(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    with serial.Serial(rboard.link, 9600, timeout=0.05) as port:
        out = run_steps(port, WRONG_STEPS)
    check_wrong_baud(rboard, out)


def _baud_asyncio(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    import serial_asyncio

    async def session() -> bytes:
        reader, writer = await serial_asyncio.open_serial_connection(url=rboard.link, baudrate=9600)
        return await _asyncio_steps(reader, writer, WRONG_STEPS)

    check_wrong_baud(rboard, asyncio.run(session()))


def _baud_rfc2217(rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    """The baud an RFC 2217 client sets counts like a termios baud (``socket://`` has none: n/a)."""
    d, url = _url_daemon(request.getfixturevalue("start_board"), "rfc2217")
    try:
        with serial.serial_for_url(url, baudrate=9600, timeout=0.05) as net:
            out = run_steps(net, WRONG_STEPS)
        check_wrong_baud(d, out)
        with serial.serial_for_url(url, baudrate=115200, timeout=0.2) as net:  # the right baud fixes it
            net.write(b"H\nA\n")
            wait_line(net, ev("arming"))
    finally:
        d.stop()


BAUDS: dict[str, Callable[[Any, pytest.FixtureRequest], None]] = {
    "c": _baud_c,
    "socat": _baud_socat,
    "pyserial": _baud_pyserial,
    "pyserial-asyncio": _baud_asyncio,
    "rfc2217": _baud_rfc2217,
}


@pytest.mark.parametrize("client", list(BAUDS))
def test_wrong_baud(client: str, request: pytest.FixtureRequest) -> None:
    if client in OWN_DAEMON:
        BAUDS[client](None, request)
        return
    rboard: BoardHandle = request.getfixturevalue("rboard")
    BAUDS[client](rboard, request)
    with open_port(rboard) as port:  # the right baud fixes it
        port.write(b"H\nA\n")
        wait_line(port, ev("arming"))
    assert rboard.state()["serial"]["baud_mismatch"] is False


# ====================================================================== several transports
def _pty_telemetry(port: serial.Serial, board_ms: int) -> list[int]:
    """The ``t`` of the telemetry the port receives until it has shown ``board_ms`` of board time."""
    ts: list[int] = []
    for item in lines(port, 60.0):
        if isinstance(item, dict) and "st" in item:
            ts.append(int(item["t"]))
            if ts[-1] - ts[0] >= board_ms:
                return ts
    raise AssertionError(f"the pty client got {len(ts)} telemetry lines in 60 s")


def test_a_tcp_client_coming_and_going_never_silences_the_pty_client(start_board: BoardFactory) -> None:
    """Every telemetry line of the pty client's session arrives, one period after the last,
    while a TCP client connects, leaves, and comes back to talk beside it; a line may be missing
    only where the board counted a stall drop (this test process starved of CPU, not reading)."""
    import socket

    d = start_board(args=("--tcp", "127.0.0.1:0"))
    try:
        url = d.url
        assert url is not None
        host, port_no = url.removeprefix("socket://").rsplit(":", 1)
        wait_state(d, lambda s: s["cal"] == 1)
        with JetsonPort(d.link, 115200, timeout=0.1) as pty_client:
            stalls_before = d.state()["serial"]["tx_stall_lines"]
            across = _pty_telemetry(pty_client, 1000)
            socket.create_connection((host, int(port_no)), timeout=5).close()
            across += _pty_telemetry(pty_client, 1000)  # read on without a pause: one piece
            # both at once: each gets the board's lines, each one's commands count
            with serial.serial_for_url(url, timeout=0.2) as tcp_client:
                tcp_client.write(b"H\n")
                wait_line(tcp_client, tel(jet=1), keepalive=b"H\n")
                pty_client.write(b"E\n")
                wait_line(tcp_client, ev("estop"), keepalive=b"")
                wait_line(pty_client, tel(es=1), keepalive=b"")
            after = _pty_telemetry(pty_client, 1000)
            stall_drops = d.state()["serial"]["tx_stall_lines"] - stalls_before
        gaps = missing_lines(across, 20) + missing_lines(after, 20)
        assert gaps <= stall_drops, (gaps, stall_drops)  # each piece spans a second of board time
    finally:
        d.stop()


# ====================================================================== partial line, echo
def test_partial_line_outlives_a_client_unless_the_profile_clears_it(tmp_path: Path, start_board: BoardFactory) -> None:
    profile = tmp_path / "clear.toml"
    profile.write_text('name = "c"\nversion = 1\nextends = "esp32s3-balance"\n[serial]\nclear_partial_on_open = true\n')
    for prof, arms in (("esp32s3-balance", True), (str(profile), False)):
        d = start_board(profile=prof)
        try:
            wait_state(d, lambda s: s["cal"] == 1)
            fd = os.open(d.port, os.O_RDWR | os.O_NOCTTY)
            os.write(fd, b"H\nA")  # half a command, then the session ends
            wait_state(d, lambda s: s["serial"]["rx_delivered"] >= 3 and s["serial"]["connected"])
            os.close(fd)
            wait_state(d, lambda s: not s["serial"]["connected"])  # the board saw the session end
            fd = os.open(d.port, os.O_RDWR | os.O_NOCTTY)
            os.write(fd, b"\n")
            t_done = wait_state(d, lambda s: s["serial"]["rx_delivered"] >= 4)["t"]
            st = wait_state(d, lambda s: s["t"] >= t_done + 20)["st"]  # noqa: B023 - called at once; then the firmware has read the line
            os.close(fd)
            assert (st in ("ARMING", "ARMED")) is arms, st
        finally:
            d.stop()


def test_echo_left_on_is_answered_but_err_events_are_rate_limited(rboard: BoardHandle) -> None:
    """``stty sane; cat`` on the port: the tty echoes every board line back as a command.

    The limit is in board time, so it is checked against the stamps the event stream carries:
    replaying the firmware's windows over what it printed, no window holds more than
    ``serial.err_max_per_s`` (20) ``err`` events, a summary opening the next one.
    """
    from esp32emu.control.client import ControlClient

    errs: list[tuple[int, dict[str, object]]] = []
    with ControlClient(rboard.control_path) as sub:
        sub.request("subscribe", streams=["event"])
        tty = open(rboard.port, "rb")  # noqa: SIM115 - the shell's stdin for as long as it runs
        cat = subprocess.Popen(["sh", "-c", "stty sane; exec cat >/dev/null"], stdin=tty)
        tty.close()
        try:
            deadline = time.monotonic() + 60  # three windows with suppressions; only a dead loop runs this out
            sock = sub.sock
            buf = b""
            while sum("suppressed" in e for _, e in errs) < 3:
                assert time.monotonic() < deadline, f"{len(errs)} err events and too few summaries"
                if select.select([sock], [], [], 0.1)[0]:
                    buf += sock.recv(65536)
                *done, buf = buf.split(b"\n")
                for raw in done:
                    if b'"err"' in raw:
                        msg = json.loads(raw)
                        if msg.get("type") == "event" and msg["data"].get("ev") == "err":
                            errs.append((msg["t"], msg["data"]))
        finally:
            cat.terminate()
            cat.wait(timeout=10)
    window_start, in_window = None, 0
    for t, e in errs:
        if "suppressed" in e:
            assert isinstance(e["suppressed"], int) and e["suppressed"] > 0, e
            window_start, in_window = t, 1
            continue
        if window_start is None or t - window_start >= 1000:
            window_start, in_window = t, 0
        in_window += 1
        assert in_window <= 20, f"{in_window} err events in the board-time window from {window_start} ms"
    suppressed = sum(int(str(e["suppressed"])) for _, e in errs if "suppressed" in e)
    assert rboard.state()["serial"]["err_suppressed"] >= suppressed
    assert rboard.proc.poll() is None
