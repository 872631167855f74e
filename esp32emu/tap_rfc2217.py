"""The tap's Jetson side over RFC 2217 (``esp32emu tap ... --rfc2217 HOST:PORT``): baud, DTR and RTS pass.

A pty cannot carry the Jetson's modem lines: Linux answers ``TIOCMSET``/``TIOCMBIS``/``TIOCMGET``
on either end of a pty with ``ENOTTY`` (pyserial's ``port.dtr = False`` raises
``OSError(25, 'Inappropriate ioctl for device')``), so software that toggles DTR/RTS (an ESP32
auto-reset, esptool's reset sequence) cannot reach the board through the pty. pyserial's
``rfc2217://HOST:PORT`` URL carries them: the Jetson software opens that URL instead of the
pty, and every SET-BAUDRATE, SET-CONTROL (DTR/RTS) and PURGE it sends is applied to the real
board port (``serial.Serial`` ``baudrate``/``dtr``/``rts``) and recorded.

Built on pyserial's server-side state machine, :class:`serial.rfc2217.PortManager`, as the
emulator's own RFC 2217 transport is: every byte off the socket goes through
``PortManager.filter()``, and a Telnet or RFC 2217 sequence it chokes on (a truncated
subnegotiation, an unknown parity code) ends only that client's connection, with one line on
stderr; the tap and the pty client carry on. A baud outside
:data:`~esp32emu.uart.MIN_CLIENT_BAUD`..:data:`~esp32emu.uart.MAX_CLIENT_BAUD` is refused
(``PortManager`` answers with the rate kept).

One network client at a time; a newcomer replaces the old one (a Jetson that rebooted without
closing its socket must not lock the port). Board output reaches it by whole lines
(:class:`~esp32emu.line_gate.LineGate`), like the pty's, Telnet-escaped (``IAC`` doubled).
"""

from __future__ import annotations

import contextlib
import select
import socket
import sys
from typing import Any, Protocol

from serial import rfc2217 as _rfc2217

from esp32emu.line_gate import LineGate
from esp32emu.transports.base import listen_tcp, parse_address
from esp32emu.transports.rfc2217 import bad_sequence_reason
from esp32emu.uart import MAX_CLIENT_BAUD, MIN_CLIENT_BAUD

__all__ = ["JetsonPort", "TapRfc2217Server"]

_IAC = b"\xff"
_CHUNK = 65536


class BoardSide(Protocol):
    """What the server needs of the tap."""

    baud: int

    def jetson_baud(self, baud: int, source: str) -> bool: ...

    def jetson_modem(self, dtr: bool | None, rts: bool | None, source: str) -> None: ...

    def to_board(self, data: bytes) -> None: ...

    def net_client(self, state: str, **info: Any) -> None: ...


class JetsonPort:
    """The serial-port attributes ``PortManager`` reads and writes, mapped onto the real board port."""

    def __init__(self, tap: BoardSide) -> None:
        self._tap = tap
        self.bytesize = 8
        self.parity = "N"
        self.stopbits = 1
        self.xonxoff = False
        self.rtscts = False
        self.break_condition = False
        self._dtr = True  # what a port's open raises
        self._rts = True
        self.cts = True
        self.dsr = True
        self.ri = False
        self.cd = False

    @property
    def baudrate(self) -> int:
        return self._tap.baud

    @baudrate.setter
    def baudrate(self, value: int) -> None:
        if not MIN_CLIENT_BAUD <= value <= MAX_CLIENT_BAUD:  # PortManager keeps the old rate
            raise ValueError(f"baud rate {value!r} outside {MIN_CLIENT_BAUD}..{MAX_CLIENT_BAUD}")
        if not self._tap.jetson_baud(int(value), "rfc2217"):
            raise ValueError(f"the board port refused {value} baud")

    @property
    def dtr(self) -> bool:
        return self._dtr

    @dtr.setter
    def dtr(self, value: bool) -> None:
        self._dtr = bool(value)
        self._tap.jetson_modem(self._dtr, None, "rfc2217")

    @property
    def rts(self) -> bool:
        return self._rts

    @rts.setter
    def rts(self, value: bool) -> None:
        self._rts = bool(value)
        self._tap.jetson_modem(None, self._rts, "rfc2217")

    def reset_input_buffer(self) -> None:
        """PURGE receive buffer: nothing is queued in the tap towards the client."""

    def reset_output_buffer(self) -> None:
        """PURGE transmit buffer: the tap forwards at once, nothing waits towards the board."""


class _Connection:
    """What ``PortManager`` writes its Telnet replies to (small; sent at once)."""

    def __init__(self, server: TapRfc2217Server) -> None:
        self._server = server

    def write(self, data: bytes) -> None:
        self._server.send_raw(bytes(data))


class TapRfc2217Server:
    """A listening socket and at most one RFC 2217 client, driven by the tap's poll loop."""

    def __init__(self, tap: BoardSide, address: str) -> None:
        self._tap = tap
        host, port = parse_address(address)
        listener = listen_tcp(host, port, "--rfc2217")
        self.listener = listener
        self.host = host
        self.port = listener.getsockname()[1]
        self.conn: socket.socket | None = None
        self.manager: _rfc2217.PortManager | None = None
        self.gate = LineGate(self._send)
        self.clients = 0
        self.bad_sequences = 0

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"rfc2217://{host}:{self.port}"

    # ------------------------------------------------------------------ the poll loop
    def register(self, poller: Any) -> None:
        poller.register(self.listener.fileno(), select.POLLIN)
        if self.conn is not None:
            poller.register(self.conn.fileno(), select.POLLIN | (select.POLLOUT if self.gate.pending else 0))

    def handle(self, fd: int, mask: int) -> bool:
        """Serve ``fd`` if it is one of ours; False when it is not."""
        if fd == self.listener.fileno():
            self._accept()
            return True
        if self.conn is not None and fd == self.conn.fileno():
            if mask & select.POLLOUT:
                self.gate.finish()
            if mask & (select.POLLIN | select.POLLHUP | select.POLLERR):
                self._readable()
            return True
        return False

    def _accept(self) -> None:
        try:
            conn, peer = self.listener.accept()
        except OSError:
            return
        if self.conn is not None:
            self.drop("replaced by a new client")
        conn.setblocking(False)
        with contextlib.suppress(OSError):
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = conn
        self.clients += 1
        self._tap.net_client("open", peer=f"{peer[0]}:{peer[1]}")
        self.gate.attach()
        # PortManager sends its option requests from its constructor, over the new connection.
        self.manager = _rfc2217.PortManager(JetsonPort(self._tap), _Connection(self))

    def drop(self, why: str) -> None:
        conn, self.conn = self.conn, None
        self.manager = None
        if conn is None:
            return
        self.gate.detach()
        conn.close()
        self._tap.net_client("closed", why=why)

    def _readable(self) -> None:
        conn, manager = self.conn, self.manager
        if conn is None or manager is None:
            return
        try:
            data = conn.recv(_CHUNK)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self.drop("disconnected")
            return
        chunks: list[bytes] = []
        try:
            for chunk in manager.filter(data):
                chunks.append(chunk)
        except Exception as exc:  # pyserial's state machine trusts its peer; the tap cannot
            self.bad_sequences += 1
            print(
                "esp32emu tap: rfc2217: closing the client connection after a bad Telnet/RFC 2217 sequence: "
                f"{bad_sequence_reason(manager.suboption, exc)}",
                file=sys.stderr,
                flush=True,
            )
            self.drop("bad telnet sequence")
            return
        payload = b"".join(chunks)
        if payload:
            self._tap.to_board(payload)

    # ------------------------------------------------------------------ output
    def feed(self, data: bytes) -> None:
        """Board output for the network client (whole lines, Telnet-escaped)."""
        self.gate.feed(data.replace(_IAC, _IAC + _IAC))  # with no client it only follows the line boundaries

    def _send(self, data: bytes) -> int:
        conn = self.conn
        if conn is None:
            return 0
        try:
            return conn.send(data)
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError:
            return 0  # the reset shows up as a read error next

    def send_raw(self, data: bytes) -> None:
        """A Telnet reply: tiny and rare; a client too stalled to take it misses it."""
        self._send(data)

    def close(self) -> None:
        self.drop("tap stopped")
        self.listener.close()
