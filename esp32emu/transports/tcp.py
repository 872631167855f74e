"""The board's serial port over raw TCP, for pyserial ``socket://HOST:PORT`` clients.

One client at a time. **A second client replaces the first**: the older connection is closed
(it reads EOF) and the newcomer gets the port. Refusing instead would lock the robot out
whenever a Jetson rebooted or lost Wi-Fi without closing its socket — the half-open old
connection would hold the port until a keepalive noticed, minutes later. A serial port has
no owner either: whoever opens it last is talking to the board.

``socket://`` carries no baud rate or modem lines, so the client's baud never garbles anything
and opening never resets the board here (use RFC 2217 for both).

A cable pull (``hangup`` fault) or, on a USB CDC profile, a board reset takes the serial device
away: the client's connection is closed and the port refuses connections until the device is
back (``ms`` / ``serial.enumeration_ms``), as a serial server does when its USB device goes.

Board output the kernel cannot take at once is buffered up to
:data:`OUT_LIMIT` bytes, then dropped and counted (``write_drops``): a stalled client must
never stall the board.
"""

from __future__ import annotations

import contextlib
import errno
import socket
from typing import Any

from esp32emu.transports.base import Transport, listen_tcp, parse_address

__all__ = ["OUT_LIMIT", "TcpTransport"]

#: Board output buffered for a slow TCP client before bytes are dropped.
OUT_LIMIT = 256 * 1024


class TcpTransport(Transport):
    """Serve the port on a listening TCP socket.

    Options:
        address: ``HOST:PORT``, ``:PORT`` or ``PORT`` (host defaults to 127.0.0.1; port 0
            picks a free one, reported in the returned URL).
    """

    name = "tcp"
    scheme = "socket"

    def __init__(self, serial: Any, loop: Any, **options: Any) -> None:
        super().__init__(serial, loop, **options)
        self.host, self.port = parse_address(options.get("address") or "0")
        self.listener: socket.socket | None = None
        self.conn: socket.socket | None = None
        self._out = bytearray()
        self._paused = False
        self._generation = 0  # bumps per dropped connection, so stale resume timers do nothing
        self._away_generation = 0  # bumps per hangup, so only the latest comeback reopens
        self._closed = False
        self.accepted = 0
        self.replaced = 0
        self.write_drops = 0

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> str:
        self._listen()
        self.serial.hangup_handlers.append(self.hangup)
        self.serial.reset_handlers.append(self._board_reset)
        return self.url

    def _listen(self) -> None:
        listener = listen_tcp(self.host, self.port, self.name)
        self.listener = listener
        self.port = listener.getsockname()[1]  # fixed from now on, also across hangups
        self.loop.add_reader(listener.fileno(), self._accept)

    @property
    def url(self) -> str:
        """What a pyserial client opens."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"

    def close(self) -> None:
        self._closed = True
        with contextlib.suppress(ValueError):
            self.serial.hangup_handlers.remove(self.hangup)
        with contextlib.suppress(ValueError):
            self.serial.reset_handlers.remove(self._board_reset)
        self._drop_client()
        self._stop_listening()

    def _stop_listening(self) -> None:
        if self.listener is not None:
            self.loop.remove_reader(self.listener.fileno())
            self.listener.close()
            self.listener = None

    # ------------------------------------------------------------------ port events
    def hangup(self, ms: float) -> None:
        """The serial device went away: drop the client, refuse connections for ``ms``."""
        self._drop_client()
        self._stop_listening()
        self._away_generation += 1
        gen = self._away_generation
        self.loop.call_later(ms / 1000.0, lambda: self._come_back(gen))

    def _come_back(self, generation: int) -> None:
        if self._closed or generation != self._away_generation or self.listener is not None:
            return
        self._listen()

    def _board_reset(self) -> None:
        if self.serial.config.kind == "usb_cdc" and not self._closed:
            self.hangup(self.serial.config.enumeration_ms)

    # ------------------------------------------------------------------ clients
    def _accept(self) -> None:
        assert self.listener is not None
        try:
            conn, _ = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return  # e.g. ECONNABORTED: the client gave up before we got to it
        if self.conn is not None:
            self.replaced += 1
            self._drop_client()
        self.accepted += 1
        conn.setblocking(False)
        with contextlib.suppress(OSError):
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
        self.conn = conn
        self._out.clear()
        self.loop.add_reader(conn.fileno(), self._readable)
        self.serial.attach(self.write)
        self.serial.client_baud = None
        self._client_started()

    def _client_started(self) -> None:
        """Hook for protocols layered on the connection (RFC 2217 negotiation)."""

    def _client_stopped(self) -> None:
        """Hook: the connection is gone."""

    def _drop_client(self) -> None:
        conn = self.conn
        if conn is None:
            return
        self.conn = None
        self._generation += 1
        self._paused = False
        self.loop.remove_reader(conn.fileno())
        self.loop.remove_writer(conn.fileno())
        self.serial.detach(self.write)
        self._out.clear()
        conn.close()
        self._client_stopped()

    def _readable(self) -> None:
        conn = self.conn
        if conn is None or self._paused:
            return
        budget = self.read_budget()
        if budget <= 0:
            self._pause()
            return
        try:
            data = conn.recv(budget)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop_client()
            return
        self._incoming(data)

    def _pause(self) -> None:
        """The paced line is full: stop reading, so TCP flow control pushes back on the client."""
        assert self.conn is not None
        self._paused = True
        self.loop.remove_reader(self.conn.fileno())
        gen = self._generation
        self.loop.call_later(self.serial.seconds_until_rx_room(), lambda: self._resume(gen))

    def _resume(self, generation: int) -> None:
        if generation != self._generation or self.conn is None or not self._paused:
            return
        self._paused = False
        self.loop.add_reader(self.conn.fileno(), self._readable)
        self._readable()

    def _incoming(self, data: bytes) -> None:
        """Bytes off the socket (RFC 2217 filters its Telnet commands out here)."""
        self.received(data)

    # ------------------------------------------------------------------ output
    def write(self, data: bytes) -> None:
        self.send_raw(data)

    def send_raw(self, data: bytes) -> None:
        """Queue bytes for the socket without blocking; drop beyond :data:`OUT_LIMIT`."""
        conn = self.conn
        if conn is None or not data:
            return
        if not self._out:
            try:
                sent = conn.send(data)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError as exc:
                if exc.errno not in (errno.EPIPE, errno.ECONNRESET):
                    raise
                self._drop_client()
                return
            data = data[sent:]
            if not data:
                return
            self.loop.add_writer(conn.fileno(), self._writable)
        if len(self._out) + len(data) > OUT_LIMIT:
            self.write_drops += len(data)  # whole chunks, so the client never sees a torn line
            return
        self._out += data

    def _writable(self) -> None:
        conn = self.conn
        if conn is None:
            return
        try:
            sent = conn.send(self._out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop_client()
            return
        del self._out[:sent]
        if not self._out:
            self.loop.remove_writer(conn.fileno())
