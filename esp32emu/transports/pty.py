"""The board's serial port as a pseudo-terminal, opened by clients like ``/dev/ttyUSB0``.

Linux pty facts this module is built around (each measured):
- with no process holding the slave open, the master polls as POLLHUP continuously
  (hundreds of thousands of wake-ups a second), so a disconnected master is *not* watched by
  the selector; a cheap ``poll(0)`` every ``RECONNECT_POLL_S`` notices the next opener;
- bytes written to the master with no client are delivered to the next opener, and only a
  ``tcflush`` on a slave fd removes them, so nothing is written while disconnected and the
  slave input queue is flushed when a client arrives;
- termios settings (raw mode, baud) persist across client close/reopen, and ``tcgetattr``
  on the master reports the baud the client set on the slave;
- closing the master makes every open slave fd fail with EIO (pyserial raises
  ``SerialException``), exactly what a client sees when ``/dev/ttyACM0`` vanishes; the kernel
  may hand the next pair the same ``/dev/pts/N``, so clients should follow the ``--link``;
- a master that is not read fills the line discipline (~4 KB) and the client's ``write``
  blocks: that is how a paced line pushes back on a flooding client without losing a byte.

USB CDC re-enumeration (``serial.kind = "usb_cdc"``): a board reset closes the pair, removes
the link (udev removes ``/dev/serial/by-id/...`` too) and opens a fresh pair after
``serial.enumeration_ms``, pointing the link at it with an atomic rename.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import sys
import termios
import tty
from typing import Any

from esp32emu.owned_paths import OwnedSymlink, PathInUseError
from esp32emu.transports.base import Transport

__all__ = ["RECONNECT_POLL_S", "PtyTransport", "baud_from_termios"]

#: How often a disconnected pty is checked for a new client.
RECONNECT_POLL_S = 0.02

_SPEEDS = {getattr(termios, f"B{n}"): n for n in (
    50, 75, 110, 134, 150, 200, 300, 600, 1200, 1800, 2400, 4800, 9600, 19200, 38400, 57600,
    115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000, 1500000, 2000000,
    2500000, 3000000, 3500000, 4000000,
) if hasattr(termios, f"B{n}")}  # fmt: skip
_BY_RATE = {rate: code for code, rate in _SPEEDS.items()}


def baud_from_termios(fd: int) -> int | None:
    """The output baud rate set on a tty, in bits per second."""
    try:
        attrs = termios.tcgetattr(fd)
    except termios.error:
        return None
    return _SPEEDS.get(attrs[5])


def _set_raw(fd: int, baud: int) -> None:
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    code = _BY_RATE.get(baud, termios.B115200)
    attrs[4] = attrs[5] = code
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


class PtyTransport(Transport):
    """Serve the port on a pty pair; optionally maintain a symlink to the slave.

    Options:
        link: path of a symlink kept pointing at the current slave.
        on_path: called with the new slave path whenever the port (re)appears.
    """

    name = "pty"

    def __init__(self, line: Any, loop: Any, **options: Any) -> None:
        super().__init__(line, loop, **options)
        self.link_path: str | None = options.get("link")
        #: The --link symlink: only ever re-pointed or removed while it still points at our pty.
        self._link = OwnedSymlink(self.link_path) if self.link_path else None
        self._started = False
        self.on_path = options.get("on_path")
        self.master: int | None = None
        self.path = ""
        self._poller: select.poll | None = None
        self._away = False
        self._closed = False
        self._generation = 0  # bumps on every close, so stale timers do nothing
        self._paused = False
        self.opens = 0
        self.enumerations = 1
        self.write_drops = 0

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> str:
        self._open_pair()
        self.line.hangup_handlers.append(self.hangup)
        self.line.reset_handlers.append(self._board_reset)
        return self.path

    def _open_pair(self) -> None:
        master, slave = os.openpty()
        _set_raw(slave, self.line.emu.profile.serial.baud)
        self.path = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        self.master = master
        self._poller = select.poll()
        self._poller.register(master, select.POLLIN)
        if self._link is not None:
            try:
                self._link.point_at(self.path)
            except PathInUseError as exc:
                if not self._started:
                    os.close(master)
                    self.master = None
                    raise
                # someone put their own file there while the port was away: serve without the link
                print(f"esp32emu: {exc}; the port is {self.path}", file=sys.stderr, flush=True)
        self._started = True
        if self.on_path is not None:
            self.on_path(self.path)
        self._watch_for_client()

    def _close_pair(self) -> None:
        self._detach()
        self._generation += 1
        self._paused = False
        if self.master is not None:
            self.loop.remove_reader(self.master)
            os.close(self.master)
            self.master = None
        self._poller = None

    def close(self) -> None:
        self._closed = True
        self._away = True
        with contextlib.suppress(ValueError):
            self.line.hangup_handlers.remove(self.hangup)
        with contextlib.suppress(ValueError):
            self.line.reset_handlers.remove(self._board_reset)
        self._close_pair()
        if self._link is not None:
            with contextlib.suppress(OSError):
                self._link.remove()

    # ------------------------------------------------------------------ clients
    def _watch_for_client(self) -> None:
        if self._away or self._closed or self.master is None:
            return
        assert self._poller is not None
        events = self._poller.poll(0)
        hup = any(mask & select.POLLHUP for _, mask in events)
        if hup:
            self.loop.call_later(RECONNECT_POLL_S, self._watch_for_client)
        else:
            self._client_arrived()

    def _client_arrived(self) -> None:
        assert self.master is not None
        self.opens += 1
        self._flush_stale()
        self.line.attach(self.write)
        self.set_client_baud(baud_from_termios(self.master))
        self.line.baud_probe = self._termios_baud  # a tcsetattr counts from the next byte on
        self.loop.add_reader(self.master, self._readable)
        if self.line.emu.profile.serial.reset_on_open:
            # DTR/RTS auto-reset: the CH343 toggles EN when the port opens.
            self.line.emu.sync()
            self.line.emu.reset("poweron")

    def _flush_stale(self) -> None:
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return
        try:
            termios.tcflush(fd, termios.TCIFLUSH)
        finally:
            os.close(fd)

    def _termios_baud(self) -> int | None:
        return None if self.master is None else baud_from_termios(self.master)

    def _detach(self) -> None:
        self.line.detach(self.write)

    def _client_left(self) -> None:
        if self.master is not None:
            self.loop.remove_reader(self.master)
        self._paused = False
        self._detach()
        self._watch_for_client()

    def _resume(self, generation: int) -> None:
        if generation != self._generation or self.master is None or not self._paused:
            return
        self._paused = False
        self.loop.add_reader(self.master, self._readable)
        self._readable()

    def _pause(self) -> None:
        """The paced CH343 is NAKing the host: stop reading, so the client's write blocks."""
        assert self.master is not None
        self._paused = True
        self.loop.remove_reader(self.master)
        gen = self._generation
        self.loop.call_later(self.line.seconds_until_rx_room(), lambda: self._resume(gen))

    def _readable(self) -> None:
        if self.master is None or self._paused:
            return
        chunks: list[bytes] = []
        taken = 0
        gone = False
        while True:
            budget = self.read_budget() - taken
            if budget <= 0:
                self._pause()
                break
            try:
                data = os.read(self.master, budget)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                gone = True
                break
            if not data:
                gone = True
                break
            chunks.append(data)
            taken += len(data)
        if chunks:
            self.received(b"".join(chunks))  # the link asks termios for the baud first
        if gone:
            self._client_left()

    def write(self, data: bytes) -> None:
        if self.master is None:
            return
        try:
            n = os.write(self.master, data)
        except BlockingIOError:
            n = 0
        except OSError:
            n = 0
        if n < len(data):
            self.write_drops += len(data) - n

    # ------------------------------------------------------------------ port events
    def hangup(self, ms: float) -> None:
        """The cable is pulled: the device node goes away, comes back after ``ms``."""
        self._close_pair()
        if self._link is not None:
            with contextlib.suppress(OSError):
                self._link.remove()
        self._away = True
        gen = self._generation
        self.loop.call_later(ms / 1000.0, lambda: self._come_back(gen))

    def _come_back(self, generation: int) -> None:
        if self._closed or generation != self._generation:
            return  # closed meanwhile, or a later hangup owns the comeback
        self._away = False
        self.enumerations += 1
        self._open_pair()

    def _board_reset(self) -> None:
        """Native USB: the device drops off the bus and enumerates again after the delay.

        A reset while the port is already away restarts the delay (the host sees one new
        device, ``enumeration_ms`` after the last reset).
        """
        if self.line.emu.profile.serial.kind == "usb_cdc" and not self._closed:
            self.hangup(self.line.emu.profile.serial.enumeration_ms)
