"""An in-memory transport: the serial port without any file descriptor, for tests.

``LoopTransport`` exposes the board through the same :class:`~.base.Transport` interface as the
pty, TCP and RFC 2217 transports — same :class:`~esp32emu.serial_link.SerialLink`, so baud
garbling, pacing and faults behave identically — and hands out :class:`LoopPort` clients with
the slice of pyserial's ``Serial`` API that Jetson code uses (``write``, ``read``,
``readline``, ``in_waiting``, ``baudrate``, ``reset_input_buffer``, ``close``).

Time: on an emulator with a :class:`~esp32emu.clock.VirtualClock`, a blocking read *runs the
board* one control period at a time until data arrives or ``timeout`` virtual seconds pass, so
a test written against a real port runs unchanged, deterministically and faster than real
time. On a real clock a read just returns what is there (the daemon's loop drives time).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import serial

from esp32emu.transports.base import Transport

if TYPE_CHECKING:
    from esp32emu.runtime import Loop
    from esp32emu.serial_link import SerialLink

__all__ = ["LoopPort", "LoopTransport"]


class LoopTransport(Transport):
    """The board's port as an in-process object; :meth:`open` plays the client opening it."""

    name = "loop"

    def __init__(self, serial: SerialLink, loop: Loop | None = None, **options: Any) -> None:
        super().__init__(serial, loop, **options)
        self.client: LoopPort | None = None
        self.opens = 0

    def start(self) -> str:
        return "loop://"

    def open(self, *, baudrate: int | None = None, timeout: float | None = 1.0) -> LoopPort:
        """Connect a client (replacing any previous one) and return it.

        Args:
            baudrate: the client's baud (default: the profile's); counts like a termios baud.
            timeout: seconds a read waits (virtual seconds on a ``VirtualClock``); None: forever
                would hang a test, so it means 60 s.
        """
        if self.client is not None:
            self.client.close()
        port = LoopPort(self, baudrate or self.serial.config.baud, timeout)
        self.client = port
        self.opens += 1
        self.serial.attach(self.write)
        self.set_client_baud(port.baudrate)
        if self.serial.config.reset_on_open:
            self.board.reset("poweron")
        return port

    def write(self, data: bytes) -> None:
        if self.client is not None:
            self.client._buf += data

    def _client_closed(self, port: LoopPort) -> None:
        if self.client is port:
            self.client = None
            self.serial.detach(self.write)

    def close(self) -> None:
        if self.client is not None:
            self.client.close()


class LoopPort:
    """A client of :class:`LoopTransport`, shaped like ``serial.Serial``."""

    def __init__(self, transport: LoopTransport, baudrate: int, timeout: float | None) -> None:
        self._transport = transport
        self._baudrate = baudrate
        self.timeout = timeout
        self._buf = bytearray()
        self.is_open = True

    # ------------------------------------------------------------------ settings
    @property
    def baudrate(self) -> int:
        return self._baudrate

    @baudrate.setter
    def baudrate(self, value: int) -> None:
        self._baudrate = int(value)
        if self.is_open:
            self._transport.set_client_baud(self._baudrate)

    # ------------------------------------------------------------------ I/O
    def write(self, data: bytes) -> int:
        """Send bytes to the board now (they cross the serial line like any client's)."""
        self._check_open()
        self._transport.received(bytes(data))
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self._buf)

    def reset_input_buffer(self) -> None:
        self._buf.clear()

    def read(self, size: int = 1) -> bytes:
        """Up to ``size`` bytes, waiting for the first one up to ``timeout``."""
        self._wait(lambda: len(self._buf) >= size)
        out = bytes(self._buf[:size])
        del self._buf[:size]
        return out

    def read_until(self, expected: bytes = b"\n") -> bytes:
        """Bytes up to and including ``expected``; what arrived so far on timeout."""
        self._wait(lambda: expected in self._buf)
        idx = self._buf.find(expected)
        end = len(self._buf) if idx < 0 else idx + len(expected)
        out = bytes(self._buf[:end])
        del self._buf[:end]
        return out

    def readline(self) -> bytes:
        return self.read_until(b"\n")

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            self._transport._client_closed(self)

    def __enter__(self) -> LoopPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ time
    def _wait(self, ready: Any) -> None:
        self._check_open()
        if ready():
            return
        emu = self._transport.board
        if not emu.clock.stepped:  # real time: the daemon's loop runs the board
            return
        timeout = 60.0 if self.timeout is None else self.timeout
        emu.run_until(lambda _emu: bool(ready()), timeout)

    def _check_open(self) -> None:
        if not self.is_open:
            raise serial.SerialException("port not open")
