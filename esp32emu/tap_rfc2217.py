"""The tap's Jetson side over RFC 2217 (``esp32emu tap ... --rfc2217 HOST:PORT``): baud, DTR and RTS pass.

A pty cannot carry the Jetson's modem lines: Linux answers ``TIOCMSET``/``TIOCMBIS``/``TIOCMGET``
on either end of a pty with ``ENOTTY`` (pyserial's ``port.dtr = False`` raises
``OSError(25, 'Inappropriate ioctl for device')``), so software that toggles DTR/RTS (an ESP32
auto-reset, esptool's reset sequence) cannot reach the board through the pty. pyserial's
``rfc2217://HOST:PORT`` URL carries them: the Jetson software opens that URL instead of the
pty, and every SET-BAUDRATE, SET-CONTROL (DTR/RTS) and PURGE it sends is applied to the real
board port (``serial.Serial`` ``baudrate``/``dtr``/``rts``) and recorded.

The port object is the emulator's own RFC 2217 transport's
(:class:`esp32emu.transports.rfc2217.VirtualPort`, with this server as its owner), on pyserial's
server-side state machine, :class:`serial.rfc2217.PortManager`: every byte off the socket goes through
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
from typing import Any, Protocol

from serial import rfc2217 as _rfc2217

from esp32emu.line_gate import LineGate
from esp32emu.transports.base import listen_tcp, parse_address
from esp32emu.transports.rfc2217 import filter_client_bytes, port_manager, telnet_escape

__all__ = ["TapRfc2217Server"]

_CHUNK = 65536


class BoardSide(Protocol):
    """What the server needs of the tap."""

    baud: int

    def jetson_baud(self, baud: int, source: str) -> bool: ...

    def jetson_modem(self, dtr: bool | None, rts: bool | None, source: str) -> None: ...

    def to_board(self, data: bytes) -> None: ...

    def net_client(self, state: str, **info: Any) -> None: ...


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
        self.manager = port_manager(self, dtr=True, rts=True)  # the levels a port's open raises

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
        payload = filter_client_bytes(manager, data, "esp32emu tap")
        if payload is None:
            self.bad_sequences += 1
            self.drop("bad telnet sequence")
        elif payload:
            self._tap.to_board(payload)

    # ------------------------------------------------------------------ the port owner
    def current_baud(self) -> int:
        return self._tap.baud

    def apply_baud(self, baud: int) -> bool:
        return self._tap.jetson_baud(baud, "rfc2217")

    def modem_changed(self, dtr: bool, rts: bool, moved: str) -> None:
        self._tap.jetson_modem(dtr if moved == "dtr" else None, rts if moved == "rts" else None, "rfc2217")

    def purge(self, direction: str) -> None:
        """Nothing to discard: the tap forwards both ways at once, nothing is queued in it."""

    # ------------------------------------------------------------------ output
    def feed(self, data: bytes) -> None:
        """Board output for the network client (whole lines, Telnet-escaped)."""
        self.gate.feed(telnet_escape(data))  # with no client it only follows the line boundaries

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
