"""Hostile RFC 2217 / Telnet clients: one bad sequence ends that connection, never the daemon.

pyserial's ``PortManager`` trusts its peer: a stray ``IAC SE``, a truncated SET-BAUDRATE, an
unknown parity or stop-bit code raise inside it. Each such packet must close only the client
that sent it (with a line on stderr), and the board keeps serving the next client. A client
asking for an absurd baud is refused (the reply carries the rate kept) instead of making the
board model a 4-gigabaud receiver. That the loop stays responsive is checked in board time:
the board keeps its clock (2 s of it pass, every telemetry line a period after the last) and
answers requests; how fast a ping comes back is the bench's business.
"""

from __future__ import annotations

import contextlib
import re
import socket
import struct
import time
from collections.abc import Callable

import pytest
import serial

from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import missing_lines, run_board_for

pytestmark = [pytest.mark.e2e, pytest.mark.filterwarnings("ignore::DeprecationWarning:serial.rfc2217")]

BAD_PACKETS = {
    "stray IAC SE": bytes.fromhex("fff0"),
    "short SET-BAUDRATE": bytes.fromhex("fffa2c010001fff0"),
    "parity code 9": bytes.fromhex("fffa2c0309fff0"),
    "stop-bit code 9": bytes.fromhex("fffa2c0409fff0"),
    "empty SET-DATASIZE": bytes.fromhex("fffa2c02fff0"),
}


def _rfc2217_daemon(start_board: BoardFactory) -> tuple[BoardHandle, str, int]:
    d = start_board(args=("--rfc2217", "0"))
    url = d.url
    assert url is not None
    host, port = url.removeprefix("rfc2217://").rsplit(":", 1)
    return d, host, int(port)


def _closed_by_peer(sock: socket.socket, timeout: float = 30.0) -> bool:
    sock.settimeout(0.2)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if sock.recv(65536) == b"":
                return True
        except TimeoutError:
            continue
        except ConnectionResetError:
            return True
    return False


def _keeps_time(d: BoardHandle, meanwhile: Callable[[], object] | None = None) -> None:
    """The loop still serves: requests are answered and 2 s of board time pass, no line missing."""
    assert d.request("ping")["pong"] is True
    telemetry = run_board_for(d, 2000, meanwhile)
    assert len(telemetry) >= 2000 // 20 - 1 and missing_lines(telemetry, 20) == 0, telemetry[:5]


def test_each_bad_telnet_sequence_closes_only_that_connection(start_board: BoardFactory) -> None:
    d, host, port = _rfc2217_daemon(start_board)
    try:
        for name, packet in BAD_PACKETS.items():
            with socket.create_connection((host, port), timeout=5) as sock:
                sock.sendall(packet)
                assert _closed_by_peer(sock), f"{name}: connection not closed"
            assert d.returncode is None, f"{name}: the daemon died"
            assert d.request("ping")["pong"] is True
        _keeps_time(d)
        # a good client still gets the port afterwards
        with serial.serial_for_url(f"rfc2217://{host}:{port}", baudrate=115200, timeout=0.3) as port_:
            port_.reset_input_buffer()
            got = b""
            deadline = time.monotonic() + 30
            while b'"st"' not in got and time.monotonic() < deadline:
                got += port_.read(4096)
            assert b'"st"' in got
    finally:
        assert d.stop() == 0


def test_a_bad_sequence_writes_one_stderr_line_and_no_traceback(start_board: BoardFactory) -> None:
    d, host, port = _rfc2217_daemon(start_board)
    with socket.create_connection((host, port), timeout=5) as sock:
        sock.sendall(BAD_PACKETS["parity code 9"])
        assert _closed_by_peer(sock)
    assert d.stop() == 0
    err = d.stderr_text()
    assert "Traceback" not in err
    assert sum("rfc2217: closing the client connection" in line for line in err.splitlines()) == 1, err


def test_an_absurd_baud_is_refused_and_the_loop_stays_responsive(start_board: BoardFactory) -> None:
    d, host, port = _rfc2217_daemon(start_board)
    try:
        with socket.create_connection((host, port), timeout=5) as sock:
            sock.sendall(
                b"\xff\xfa\x2c\x01" + struct.pack("!I", 4294967295).replace(b"\xff", b"\xff\xff") + b"\xff\xf0"
            )
            sock.settimeout(0.2)
            got = b""
            reply = b"\xff\xfa\x2c\x65" + struct.pack("!I", 115200)  # SERVER-SET-BAUDRATE, rate kept
            deadline = time.monotonic() + 30
            while reply not in got and time.monotonic() < deadline:
                with contextlib.suppress(TimeoutError):
                    got += sock.recv(65536)
            assert reply in got, got[:200]
            assert d.state()["serial"]["client_baud"] in (None, 115200)
            _keeps_time(d)
        assert d.stop() == 0  # within the handle's SIGTERM grace; a daemon it had to kill is not 0
    finally:
        d.stop()


@pytest.mark.parametrize("baud", [4_000_000])
def test_a_fast_rfc2217_client_does_not_starve_the_loop(baud: int, start_board: BoardFactory) -> None:
    d, host, port = _rfc2217_daemon(start_board)
    try:
        with serial.serial_for_url(f"rfc2217://{host}:{port}", baudrate=baud, timeout=0.05) as client:
            assert d.state()["serial"]["client_baud"] == baud
            _keeps_time(d, meanwhile=lambda: client.read(65536))  # it once made a ping time out at 10 s
    finally:
        assert d.stop() == 0


#: What the stderr line says of each bad packet: what the client sent, in protocol terms.
BAD_PACKET_REASONS = {
    "stray IAC SE": "an end of subnegotiation (IAC SE) with none begun",
    "short SET-BAUDRATE": "SET-BAUDRATE cut short (2 of its 4 value bytes)",
    "parity code 9": "SET-PARITY with value 9, which RFC 2217 does not define",
    "stop-bit code 9": "SET-STOPSIZE with value 9, which RFC 2217 does not define",
    "empty SET-DATASIZE": "SET-DATASIZE cut short (0 of its 1 value bytes)",
}
#: Python's own text: an exception's repr (``KeyError(9)``, ``error('unpack requires ...')``).
PYTHON_TEXT = re.compile(r"\b\w*(Error|error|Exception)\b|\w\(\S*\)|'")


def test_each_bad_sequence_is_named_in_a_sentence_without_python_text(start_board: BoardFactory) -> None:
    d, host, port = _rfc2217_daemon(start_board)
    for packet in BAD_PACKETS.values():
        with socket.create_connection((host, port), timeout=5) as sock:
            sock.sendall(packet)
            assert _closed_by_peer(sock)
    assert d.stop() == 0
    lines = [line for line in d.stderr_text().splitlines() if "rfc2217: closing the client connection" in line]
    prefix = "esp32emu: rfc2217: closing the client connection after a bad Telnet/RFC 2217 sequence: "
    assert lines == [prefix + reason for reason in BAD_PACKET_REASONS.values()]
    for line in lines:
        assert not PYTHON_TEXT.search(line), line
