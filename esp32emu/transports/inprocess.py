"""The board's port handed to a client on another thread of the same process.

The board and its serial line live on the real-time loop's thread (:class:`~esp32emu.runtime.Loop`),
the client (a pyserial ``Serial`` of :mod:`esp32emu.urlhandler`) on its own. Between them sit
two byte buffers under one lock, the two halves of what a pty's kernel queues are to a pty
client:

- **input** (board -> client): every line the board prints, as the line delivers it (garbled
  by a wrong client baud, late under ``serial_latency``). A client that stops reading fills it
  to :data:`INPUT_BUFFER` bytes, about what a pty's slave queue holds; from then on the board's
  lines are dropped whole and counted (``tx_stall_lines``), as on the pty;
- **output** (client -> board): what the client wrote and the line has not taken yet. The loop
  takes it at its next wake-up (the write wakes it at once), at most what the line accepts
  (``rx_room``: a paced CH343 NAKs the host); beyond :data:`OUTPUT_BUFFER` bytes waiting, the
  client's ``write`` blocks, as on a pty whose line discipline is full, so nothing is lost.

A hangup fault, or the USB re-enumeration of a ``usb_cdc`` board's reset, takes the port away
for its length: the client stays open, reads nothing and its bytes go nowhere, and it is
served again when the port is back (a pty client would have to reopen the link instead).

DTR and RTS drive the auto-reset circuit as over RFC 2217: EN is held low while RTS is
asserted and DTR is not, and its release boots the board (:func:`en_held_low`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from esp32emu.transports.base import Transport

if TYPE_CHECKING:
    from esp32emu.runtime import Loop
    from esp32emu.serial_link import SerialLink

__all__ = ["INPUT_BUFFER", "OUTPUT_BUFFER", "InProcessTransport", "PortGone", "en_held_low"]

#: Bytes of board output the client may leave unread before whole lines are dropped (a pty's
#: slave queue holds about 20 KB: the line discipline's 4 KB and the tty flip buffers).
INPUT_BUFFER = 20 * 1024
#: Bytes a client's writes may have waiting for the line before ``write`` blocks (a pty's
#: line discipline holds 4 KB).
OUTPUT_BUFFER = 4096


def en_held_low(dtr: bool, rts: bool) -> bool:
    """The CH343 auto-reset circuit holds the chip's EN pin low: RTS asserted, DTR not."""
    return rts and not dtr


class PortGone(Exception):
    """The board behind the port stopped (closed, shut down, or its loop failed)."""


class InProcessTransport(Transport):
    """One client on another thread; its methods say which thread calls them."""

    name = "inprocess"

    def __init__(self, line: SerialLink, loop: Loop | None, **options: Any) -> None:
        super().__init__(line, loop, **options)
        self.endpoint: str = options.get("endpoint", "esp32emu://")
        self.cond = threading.Condition()
        self._input = bytearray()  # guarded by cond, like everything below it
        self._output = bytearray()
        self._take_scheduled = False
        self._read_cancelled = False
        self._write_cancelled = False
        self._gone: str | None = None  # why the board stopped
        self._dtr = self._rts = False  # the lines of a closed port
        self._away_generation = 0
        self.away = False
        self.resets = 0  # boots caused by DTR/RTS

    # ================================================================== the loop's thread
    def start(self) -> str:
        self.serial.hangup_handlers.append(self._hangup)
        self.serial.reset_handlers.append(self._board_reset)
        self.serial.attach(self.write)
        return self.endpoint

    def write(self, data: bytes) -> None:
        """One line of board output into the client's input, or dropped whole if it is full."""
        with self.cond:
            if len(self._input) + len(data) > INPUT_BUFFER:
                self.serial.count_stall_drop(len(data))
                return
            self._input += data
            self.cond.notify_all()

    def _take_output(self) -> None:
        """What the client wrote, as much as the line accepts now, to the board."""
        with self.cond:
            self._take_scheduled = False
            if self.away:
                self._output.clear()
            budget = self.read_budget()
            chunk = bytes(self._output[:budget])
            del self._output[:budget]
            more = bool(self._output)
            if more:
                self._take_scheduled = True
            self.cond.notify_all()
        if chunk:
            self.received(chunk)
        if more:  # the paced line is NAKing: look again once half its window has drained
            self.loop.call_later(self.serial.seconds_until_rx_room(), self._take_output)

    def _set_baud(self, baud: int) -> None:
        self.board.sync()
        self.set_client_baud(baud)

    def _set_lines(self, dtr: bool, rts: bool) -> None:
        was_low = en_held_low(self._dtr, self._rts)
        self._dtr, self._rts = dtr, rts
        if was_low and not en_held_low(dtr, rts):
            self.resets += 1
            self.board.sync()
            self.board.reset("poweron")

    def _hangup(self, ms: float) -> None:
        """The port goes away for ``ms``: nothing crosses it either way meanwhile."""
        self.serial.detach(self.write)
        self.away = True
        self._away_generation += 1
        generation = self._away_generation
        self.loop.call_later(ms / 1000.0, lambda: self._come_back(generation))

    def _come_back(self, generation: int) -> None:
        if generation == self._away_generation and self._gone is None:
            self.away = False
            self.serial.attach(self.write)

    def _board_reset(self) -> None:
        """Native USB: a board reset drops the port off the bus until it enumerates again."""
        if self.serial.config.kind == "usb_cdc":
            self._hangup(self.serial.config.enumeration_ms)

    def stopped(self, why: str) -> None:
        """The board stopped: wake every waiting client call, which then raises :class:`PortGone`."""
        with self.cond:
            self._gone = why
            self.cond.notify_all()

    def close(self) -> None:
        self.stopped("the port is closed")
        if self._hangup in self.serial.hangup_handlers:
            self.serial.hangup_handlers.remove(self._hangup)
        if self._board_reset in self.serial.reset_handlers:
            self.serial.reset_handlers.remove(self._board_reset)
        self.serial.detach(self.write)

    # ================================================================== the client's thread
    def _check(self) -> None:
        if self._gone is not None:
            raise PortGone(self._gone)

    def read(self, size: int, wait: Any) -> bytes:
        """Up to ``size`` bytes, waiting for them while ``wait()`` gives seconds left (None: no
        limit; 0: stop). A :meth:`cancel_read` returns what is there at once; one that came
        while no read waited ends the next one (a posix port's cancel pipe keeps its byte too)."""
        with self.cond:
            while len(self._input) < size:
                self._check()
                if self._read_cancelled:  # one cancel ends one read, even one not begun yet (as on posix)
                    self._read_cancelled = False
                    break
                left = wait()
                if left == 0:
                    break
                self.cond.wait(left)
            self._check()
            out = bytes(self._input[:size])
            del self._input[:size]
            return out

    def send(self, data: bytes, wait: Any) -> int:
        """Queue ``data`` for the board; returns how much was queued before ``wait()`` said stop
        (0 seconds left) or a :meth:`cancel_write`."""
        done = 0
        with self.cond:
            while done < len(data):
                self._check()
                room = OUTPUT_BUFFER - len(self._output)
                if room > 0:
                    self._output += data[done : done + room]
                    done += min(room, len(data) - done)
                    if not self._take_scheduled:
                        self._take_scheduled = True
                        self.loop.call_soon_threadsafe(self._take_output)
                    continue
                if self._write_cancelled:
                    self._write_cancelled = False
                    break
                left = wait()
                if left == 0:
                    break
                self.cond.wait(left)
        return done

    def drain(self, wait: Any) -> bool:
        """Wait until the line has taken everything written; False if ``wait()`` ran out first."""
        with self.cond:
            while self._output:
                self._check()
                left = wait()
                if left == 0:
                    return False
                self.cond.wait(left)
            return True

    @property
    def in_waiting(self) -> int:
        with self.cond:
            return len(self._input)

    @property
    def out_waiting(self) -> int:
        with self.cond:
            return len(self._output)

    def clear_input(self) -> None:
        with self.cond:
            self._input.clear()

    def clear_output(self) -> None:
        with self.cond:
            self._output.clear()
            self.cond.notify_all()

    def cancel_read(self) -> None:
        with self.cond:
            self._read_cancelled = True
            self.cond.notify_all()

    def cancel_write(self) -> None:
        with self.cond:
            self._write_cancelled = True
            self.cond.notify_all()

    def change_baud(self, baud: int) -> None:
        """The client set its baud: it counts from the next byte, like a termios baud."""
        self._on_loop(lambda: self._set_baud(baud))

    def change_lines(self, dtr: bool, rts: bool) -> None:
        """The client set DTR/RTS (see :func:`en_held_low`)."""
        self._on_loop(lambda: self._set_lines(dtr, rts))

    def _on_loop(self, action: Callable[[], None]) -> None:
        """Run ``action`` on the loop's thread and return once it has run: a setting takes
        effect before the call that made it returns, as ``tcsetattr`` and a modem ioctl do."""
        self._check()
        done = threading.Event()

        def run() -> None:
            try:
                action()
            finally:
                done.set()

        self.loop.call_soon_threadsafe(run)
        while not done.wait(0.25):
            with self.cond:
                self._check()
