"""The transport interface and its name -> class registry.

A transport only moves bytes between one client and the :class:`~esp32emu.serial_link.SerialLink`
and reports the client's baud where its medium carries one (termios on a pty, RFC 2217
negotiation). Everything that happens *on* the line — baud garbling, pacing, faults — is the
link's business, so every transport gets it for free and behaves the same.
"""

from __future__ import annotations

import abc
import importlib
import socket
from typing import TYPE_CHECKING, Any

from esp32emu.errors import TransportError

if TYPE_CHECKING:
    from esp32emu.runtime import Loop
    from esp32emu.serial_link import BoardPort, SerialLink

__all__ = [
    "BACKENDS",
    "DEFAULT_HOST",
    "LISTEN_BACKLOG",
    "READ_CHUNK",
    "Transport",
    "listen_tcp",
    "make_transport",
    "parse_address",
]

#: Transport name -> "module:Class", imported on demand so unused transports cost nothing.
BACKENDS: dict[str, str] = {
    "pty": "esp32emu.transports.pty:PtyTransport",
    "tcp": "esp32emu.transports.tcp:TcpTransport",
    "rfc2217": "esp32emu.transports.rfc2217:Rfc2217Transport",
    "loop": "esp32emu.transports.loop:LoopTransport",
}

#: Network transports listen here unless an address names another host: the emulated robot
#: must not become reachable from the network by accident.
DEFAULT_HOST = "127.0.0.1"
#: Largest read a transport makes at once.
READ_CHUNK = 65536
#: Connections the kernel completes and queues on a listening socket before the loop accepts
#: them. A client reconnecting in a tight loop (connect, close, connect ...) outruns the accept
#: on a busy host; once the queue is full the kernel drops the next SYN and that client waits a
#: whole second for its retry (with a queue of 4, every fifth fast reconnect did). No real
#: burst of reconnects comes near 128; the kernel caps it at ``net.core.somaxconn``.
LISTEN_BACKLOG = 128


def parse_address(text: str, *, default_host: str = DEFAULT_HOST) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` -> (host, port). Port 0 picks a free port.

    Raises:
        TransportError: when the port is not a number in 0..65535.
    """
    host, sep, port_text = str(text).rpartition(":")
    if not sep:
        host = ""
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise TransportError(f"address {text!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise TransportError(f"address {text!r}: port {port} out of range 0..65535")
    return host, port


def listen_tcp(host: str, port: int, what: str) -> socket.socket:
    """A non-blocking socket listening on ``host:port`` (port 0 picks a free one).

    Raises:
        TransportError: naming ``what`` (the option or transport) when the address is refused.
    """
    listener = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        listener.bind((host, port))
    except OSError as exc:
        listener.close()
        raise TransportError(f"{what}: cannot listen on {host}:{port}: {exc.strerror}") from None
    listener.listen(LISTEN_BACKLOG)
    listener.setblocking(False)
    return listener


class Transport(abc.ABC):
    """One way of exposing the board's serial port.

    Subclasses call ``self.serial.attach(self.write)`` when a client connects and
    ``self.serial.detach(self.write)`` when it goes (every transport's client is served at
    once), report the client's baud with :meth:`set_client_baud` where the medium has one, hand received bytes to
    :meth:`received`, and read no more than :meth:`read_budget` bytes at a time so a paced
    line can push back on the client.
    """

    name = "base"

    def __init__(self, serial: SerialLink, loop: Loop | None, **options: Any) -> None:
        #: The serial link this transport serves clients of (the emulator's ``serial``).
        self.serial = serial
        if serial.board is None:
            raise TransportError("a transport needs a serial line with a board behind it")
        #: The board behind the line, as narrow as a transport needs it (catch up, reset).
        self.board: BoardPort = serial.board
        self._loop = loop  # None only for the in-memory loop transport, which never waits on fds
        self.options = options

    @property
    def loop(self) -> Loop:
        """The daemon's selector loop (a TransportError for a transport made without one)."""
        if self._loop is None:
            raise TransportError(f"the {self.name} transport needs the daemon's selector loop")
        return self._loop

    def received(self, data: bytes) -> None:
        """Bytes from the client: catch the board up with the clock, then feed them."""
        self.board.sync()
        self.serial.from_client(data, self.write)

    def read_budget(self) -> int:
        """How many bytes to read now; 0 means pause (the paced CH343 is NAKing the host)."""
        return min(READ_CHUNK, self.serial.rx_room())

    def set_client_baud(self, baud: int | None) -> None:
        """Report the client's baud, if this transport's client is the one on the line."""
        self.serial.set_client_baud(self.write, baud)

    @abc.abstractmethod
    def start(self) -> str:
        """Open the transport; returns what a client opens (a path or a pyserial URL)."""

    @abc.abstractmethod
    def write(self, data: bytes) -> None:
        """Send board output to the connected client (drop if it cannot take it)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release every resource (fds, links, sockets)."""

    @property
    def connected(self) -> bool:
        """Whether this transport has a client connected to the line."""
        return self.serial.owns(self.write)


def make_transport(name: str, serial: SerialLink, loop: Loop | None, **options: Any) -> Transport:
    """Instantiate the transport registered as ``name``."""
    try:
        target = BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown transport {name!r} (known: {', '.join(BACKENDS)})") from None
    module, _, cls_name = target.partition(":")
    cls = getattr(importlib.import_module(module), cls_name)
    transport: Transport = cls(serial, loop, **options)
    return transport
