"""``esp32emu tap --rfc2217``: the Jetson side over RFC 2217, so baud, DTR and RTS reach the board port.

A pty cannot carry modem lines (Linux answers TIOCMSET on a pty with ENOTTY); pyserial's
``rfc2217://`` URL can. The board here is a plain pty echo (termios baud is visible on it; DTR
and RTS are not, so the tap records that the port did not take them), and in-process a fake
``serial.Serial`` that keeps what was set on it.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path
from typing import Any

import pytest
import serial
from serial import rfc2217 as r2217

from esp32emu.record import read_recording
from esp32emu.tap import Tap, TapOptions
from esp32emu.tap_rfc2217 import TapRfc2217Server
from esp32emu.transports.rfc2217 import port_manager
from tests.e2e.tap_rig import TapProcess
from tests.e2e.test_tap import Echo, _read_until, echo  # noqa: F401 - the fixture

pytestmark = pytest.mark.e2e


def _url(tap: TapProcess) -> str:
    assert tap.proc.stdout is not None
    url = tap.proc.stdout.readline().strip()
    assert url.startswith("rfc2217://127.0.0.1:"), url
    return url


def _controls(tap: TapProcess) -> list[dict[str, Any]]:
    return [r.data for r in read_recording(tap.record) if r.stream == "control"]  # type: ignore[arg-type]


def test_a_pty_has_no_modem_lines_enotty() -> None:
    """The measured reason the pty cannot pass DTR/RTS (what docs/hardware.md states)."""
    master, slave = os.openpty()
    try:
        for fd in (master, slave):
            for request in (termios.TIOCMSET, termios.TIOCMBIS, termios.TIOCMGET):
                with pytest.raises(OSError) as info:
                    fcntl.ioctl(fd, request, struct.pack("I", termios.TIOCM_DTR))
                assert info.value.errno == errno.ENOTTY
    finally:
        os.close(master)
        os.close(slave)


def test_rfc2217_client_through_the_tap_data_baud_and_modem_lines(tmp_path: Path, echo: Echo) -> None:  # noqa: F811
    tap = TapProcess(tmp_path, echo.path, "--rfc2217", "127.0.0.1:0")
    try:
        url = _url(tap)
        with serial.serial_for_url(url, baudrate=115200, timeout=0.1) as jetson:
            jetson.write(b"hello over telnet \xff\n")  # IAC in the data is escaped both ways
            assert _read_until(jetson, b"telnet \xff\n").endswith(b"hello over telnet \xff\n")
            jetson.baudrate = 9600
            jetson.write(b"at 9600\n")
            assert b"at 9600\n" in _read_until(jetson, b"at 9600\n")
            jetson.dtr = False
            jetson.rts = True
            jetson.rts = False
            time.sleep(0.5)
        time.sleep(0.5)
    finally:
        assert tap.stop() == 0
    assert 9600 in echo.bauds, "the network client's baud was set on the board port"
    controls = _controls(tap)
    assert {"action": "baud", "baud": 9600, "applied": True, "source": "rfc2217"} in controls
    modem = [c for c in controls if c["action"] == "modem" and c.get("source") == "rfc2217"]
    # every change arrived, in order; a pty board port cannot take them (ENOTTY), which is recorded
    assert [(c.get("dtr"), c.get("rts")) for c in modem][-3:] == [(False, None), (None, True), (None, False)]
    assert all(c["applied"] is False for c in modem)
    clients = [c for c in controls if c["action"] == "client" and c.get("via") == "rfc2217"]
    assert [c["state"] for c in clients] == ["open", "closed"]
    ins = "".join(r.data for r in read_recording(tap.record) if r.stream == "serial" and r.dir == "in")  # type: ignore[arg-type]
    assert ins == "hello over telnet \xff\nat 9600\n", "the payload, without the Telnet commands"


def test_a_bad_telnet_sequence_ends_only_that_connection(tmp_path: Path, echo: Echo) -> None:  # noqa: F811
    tap = TapProcess(tmp_path, echo.path, "--rfc2217", "127.0.0.1:0")
    try:
        host, port = _url(tap).removeprefix("rfc2217://").rsplit(":", 1)
        with serial.Serial(tap.link, 115200, timeout=0.1) as pty_client:
            bad = socket.create_connection((host, int(port)), timeout=10)
            try:  # SET-PARITY with a code RFC 2217 does not have: pyserial's parser raises on it
                bad.sendall(r2217.IAC + r2217.SB + r2217.COM_PORT_OPTION + r2217.SET_PARITY + b"\x09"
                            + r2217.IAC + r2217.SE)  # fmt: skip
                bad.settimeout(10)
                got = b""
                while True:
                    chunk = bad.recv(4096)
                    if not chunk:
                        break
                    got += chunk
            finally:
                bad.close()
            pty_client.write(b"still here\n")
            assert b"still here\n" in _read_until(pty_client, b"still here\n"), "the pty client carries on"
            with serial.serial_for_url(f"rfc2217://{host}:{port}", timeout=0.1) as good:
                good.write(b"next client\n")
                assert b"next client\n" in _read_until(good, b"next client\n"), "and the next network client works"
    finally:
        assert tap.stop() == 0
    assert tap.stderr_text is not None and "bad Telnet/RFC 2217 sequence" in tap.stderr_text
    assert "Traceback" not in tap.stderr_text
    said = [line for line in tap.stderr_text.splitlines() if "closing the client connection" in line]
    assert said == [
        "esp32emu tap: rfc2217: closing the client connection after a bad Telnet/RFC 2217 sequence: "
        "SET-PARITY with value 9, which RFC 2217 does not define"
    ], "named in protocol terms, not as a Python KeyError(9)"
    closed = [c for c in _controls(tap) if c["action"] == "client" and c.get("via") == "rfc2217"]
    assert {"action": "client", "state": "closed", "via": "rfc2217", "why": "bad telnet sequence"} in closed


class FakeBoardPort:
    """A ``serial.Serial`` stand-in that has modem lines: keeps every DTR/RTS/baud set on it."""

    def __init__(self) -> None:
        self.sets: list[tuple[str, Any]] = []

    def __setattr__(self, name: str, value: Any) -> None:
        if name in ("dtr", "rts", "baudrate"):
            self.sets.append((name, value))
        object.__setattr__(self, name, value)


def test_rfc2217_requests_reach_the_real_port_object() -> None:
    """PortManager parses the client's SET-CONTROL / SET-BAUDRATE; the tap sets them on the board port."""
    tap = Tap(TapOptions(port="unused"))
    board = FakeBoardPort()
    tap.board = board
    server = TapRfc2217Server(tap, "127.0.0.1:0")  # the owner of the client's port: the tap's board port
    manager = port_manager(server, dtr=True, rts=True)

    def sub(option: bytes, value: bytes) -> bytes:
        return r2217.IAC + r2217.SB + r2217.COM_PORT_OPTION + option + value + r2217.IAC + r2217.SE

    stream = (
        b"ab"
        + sub(r2217.SET_CONTROL, r2217.SET_CONTROL_DTR_OFF)
        + sub(r2217.SET_CONTROL, r2217.SET_CONTROL_RTS_ON)
        + b"c"
        + sub(r2217.SET_BAUDRATE, struct.pack("!I", 57600))
        + sub(r2217.SET_CONTROL, r2217.SET_CONTROL_RTS_OFF)
        + sub(r2217.SET_BAUDRATE, struct.pack("!I", 10_000_000))  # out of range: refused, rate kept
    )
    payload = b"".join(manager.filter(stream))
    assert payload == b"abc"
    assert board.sets == [("dtr", False), ("rts", True), ("baudrate", 57600), ("rts", False)]
    assert tap.baud == 57600
    server.close()
    tap.close()


def test_tap_rfc2217_bad_address_is_a_clean_error(tmp_path: Path, echo: Echo) -> None:  # noqa: F811
    r = subprocess.run([sys.executable, "-m", "esp32emu", "tap", "--port", echo.path, "--pty",
                        "--rfc2217", "127.0.0.1:notaport"], capture_output=True, text=True, timeout=30)  # fmt: skip
    assert r.returncode == 2 and "notaport" in r.stderr and "Traceback" not in r.stderr
